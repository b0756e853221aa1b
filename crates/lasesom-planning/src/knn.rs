//! Exact k-nearest-neighbour search in latent (or feature) space.
//!
//! [`KnnIndex`] picks a backend from the data's size and dimension:
//! * for `d ≤ 16` the crate's own balanced KD-tree (`kdtree.rs`: points stored in
//!   leaf order, coordinate-major leaves, exact monotone pruning; codes are
//!   zero-padded to the next width 1, 2, 3, 4, 6, 8, 12 or 16, which leaves distances
//!   unchanged). Self-queries run in leaf order, so consecutive queries share the
//!   tree's cache lines. The `kiddo` immutable KD-tree stays available as
//!   [`KnnBackend::Kiddo`] (an independent implementation with the same results);
//!   the own tree is the default because it measured faster in every case of the
//!   bench `kdtree_vs_kiddo` (the two alternating run by run in one window,
//!   identical neighbours checked first; the table is in `docs/benchmarks.md`,
//!   results in `benches/results/kdtree_vs_kiddo.jsonl`);
//! * brute force otherwise: a direct scan for small problems, and for large ones
//!   single-precision candidate proposals — for self-queries on CPUs with SIMD
//!   (AVX-512, AVX2+FMA, NEON: one portable `pulp` source) a kernel over the
//!   symmetric half of the distance matrix (each pair computed once and offered to
//!   both rows, `self_knn.rs`), otherwise blocked `gemm` products — of `k + 8` candidates per query, re-ranked with exact `f64`
//!   distances. A certificate (the `(k+8)`-th proposal minus a rigorous bound of the
//!   `f32` error exceeds the exact k-th distance) proves the result exact; rows that
//!   fail it are rescanned exactly, so every backend returns the same neighbours.
//!
//! Neighbours come nearest first; points at equal distance are ordered by index
//! (scikit-learn's convention for brute force).

use kiddo::immutable::float::kdtree::ImmutableKdTree;
use kiddo::SquaredEuclidean;
use lasesom_core::{CoreError, Mat};
use lasesom_kernels::gemm::{gemm, View};
use rayon::prelude::*;
use std::num::NonZero;

use crate::error::{check_finite, param, PlanningError, Result};
use crate::kdtree::{to_input_order, KdTree};
use crate::self_knn;

const BUCKET: usize = 32;

/// Neighbours of a batch of queries.
///
/// # Shapes
/// `indices` and `distances` are row-major `queries × k`: row `i` holds the `k`
/// nearest points of query `i`, nearest first (ties by index). Distances are
/// Euclidean (not squared).
#[derive(Clone, Debug, PartialEq)]
pub struct Neighbors {
    /// Neighbours per query.
    pub k: usize,
    /// Point indices, `queries × k`.
    pub indices: Vec<u32>,
    /// Euclidean distances, `queries × k`.
    pub distances: Vec<f64>,
}

impl Neighbors {
    /// Number of queries.
    pub fn len(&self) -> usize {
        self.indices.len().checked_div(self.k).unwrap_or(0)
    }

    /// True when there are no queries.
    pub fn is_empty(&self) -> bool {
        self.indices.is_empty()
    }

    /// Indices and distances of query `i`'s neighbours.
    pub fn row(&self, i: usize) -> (&[u32], &[f64]) {
        let r = i * self.k..(i + 1) * self.k;
        (&self.indices[r.clone()], &self.distances[r])
    }
}

/// Which search structure a [`KnnIndex`] uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum KnnBackend {
    /// KD-tree for `d ≤ 16` and at least 128 points, brute force otherwise.
    #[default]
    Auto,
    /// Always the crate's own balanced KD-tree (fails for `d > 16`).
    KdTree,
    /// The `kiddo` immutable KD-tree (fails for `d > 16`); same results, slower on
    /// large self-queries (kept as an independent cross-check).
    Kiddo,
    /// Always brute force.
    Brute,
}

macro_rules! kd_variants {
    ($($v:ident = $k:literal),*) => {
        enum KdAny { $($v(Box<ImmutableKdTree<f64, u32, $k, BUCKET>>)),* }

        impl KdAny {
            fn build(points: &[f64], n: usize, d: usize) -> Option<Self> {
                $(if d <= $k { return Some(KdAny::$v(Box::new(build_tree::<$k>(points, n, d)))); })*
                None
            }

            fn query(&self, q: &[f64], qty: usize) -> Vec<(f64, u32)> {
                match self { $(KdAny::$v(t) => query_tree::<$k>(t, q, qty)),* }
            }

            fn within(&self, q: &[f64], r2: f64, n: usize) -> Vec<(f64, u32)> {
                match self { $(KdAny::$v(t) => within_tree::<$k>(t, q, r2, n)),* }
            }
        }
    };
}

kd_variants!(D2 = 2, D3 = 3, D4 = 4, D6 = 6, D8 = 8, D12 = 12, D16 = 16);

macro_rules! tree_variants {
    ($($v:ident = $k:literal),*) => {
        enum TreeAny { $($v(Box<KdTree<$k>>)),* }

        impl TreeAny {
            fn build(points: &[f64], n: usize, d: usize) -> Option<Self> {
                $(if d <= $k { return Some(TreeAny::$v(Box::new(KdTree::<$k>::new(points, n, d)))); })*
                None
            }

            fn self_knn(&self, k: usize) -> (Vec<u32>, Vec<f64>) {
                match self { $(TreeAny::$v(t) => t.self_knn(k)),* }
            }

            fn query(&self, q: &[f64], d: usize, order: &[u32], k: usize) -> (Vec<u32>, Vec<f64>) {
                match self { $(TreeAny::$v(t) => t.query(q, d, order, k)),* }
            }
        }
    };
}

tree_variants!(
    T1 = 1,
    T2 = 2,
    T3 = 3,
    T4 = 4,
    T6 = 6,
    T8 = 8,
    T12 = 12,
    T16 = 16
);

fn pad<const K: usize>(q: &[f64]) -> [f64; K] {
    let mut a = [0.0; K];
    a[..q.len()].copy_from_slice(q);
    a
}

fn build_tree<const K: usize>(
    points: &[f64],
    n: usize,
    d: usize,
) -> ImmutableKdTree<f64, u32, K, BUCKET> {
    let padded: Vec<[f64; K]> = (0..n)
        .map(|i| pad::<K>(&points[i * d..(i + 1) * d]))
        .collect();
    ImmutableKdTree::new_from_slice(&padded)
}

fn query_tree<const K: usize>(
    t: &ImmutableKdTree<f64, u32, K, BUCKET>,
    q: &[f64],
    qty: usize,
) -> Vec<(f64, u32)> {
    let qq = pad::<K>(q);
    t.nearest_n::<SquaredEuclidean>(&qq, NonZero::new(qty).expect("qty >= 1"))
        .into_iter()
        .map(|nb| (nb.distance, nb.item))
        .collect()
}

fn within_tree<const K: usize>(
    t: &ImmutableKdTree<f64, u32, K, BUCKET>,
    q: &[f64],
    r2: f64,
    n: usize,
) -> Vec<(f64, u32)> {
    let qq = pad::<K>(q);
    t.nearest_n_within::<SquaredEuclidean>(&qq, r2, NonZero::new(n.max(1)).expect("n >= 1"), true)
        .into_iter()
        .map(|nb| (nb.distance, nb.item))
        .collect()
}

enum Backend {
    Tree(TreeAny),
    Kd(KdAny),
    Brute,
}

/// An exact nearest-neighbour index over `n` points in `R^d`.
///
/// # Example
/// ```
/// use lasesom_core::{CoreError, Mat};
/// use lasesom_planning::KnnIndex;
/// let pts = Mat::from_rows(&[vec![0.0, 0.0], vec![1.0, 0.0], vec![3.0, 0.0]]);
/// let index = KnnIndex::new(&pts).unwrap();
/// let nb = index.query(&Mat::from_rows(&[vec![0.9, 0.0]]), 2).unwrap();
/// assert_eq!(nb.row(0).0, &[1, 0]);
/// ```
pub struct KnnIndex {
    n: usize,
    dim: usize,
    points: Vec<f64>,
    backend: Backend,
}

impl std::fmt::Debug for KnnIndex {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("KnnIndex")
            .field("n", &self.n)
            .field("dim", &self.dim)
            .field(
                "backend",
                &match self.backend {
                    Backend::Tree(_) => "kd-tree",
                    Backend::Kd(_) => "kiddo",
                    Backend::Brute => "brute",
                },
            )
            .finish()
    }
}

impl KnnIndex {
    /// Builds an index over the rows of `points` with the automatic backend.
    ///
    /// # Shapes
    /// `points` is `n × d`.
    ///
    /// # Errors
    /// [`PlanningError::Empty`] for no points or zero columns,
    /// [`PlanningError::NonFinite`] for NaN/inf, [`PlanningError::Param`] for more
    /// than `u32::MAX` points.
    pub fn new(points: &Mat) -> Result<Self> {
        Self::with_backend(points, KnnBackend::Auto)
    }

    /// Builds an index with a chosen backend.
    ///
    /// # Errors
    /// As [`KnnIndex::new`]; also [`PlanningError::Param`] when the KD-tree is asked
    /// for `d > 16`.
    pub fn with_backend(points: &Mat, backend: KnnBackend) -> Result<Self> {
        let (n, d) = (points.rows, points.cols);
        if n == 0 || d == 0 {
            return Err(PlanningError::Empty(format!("kNN points ({n} × {d})")));
        }
        if points.data.len() != n * d {
            return Err(CoreError::Dim {
                what: "kNN points data length".into(),
                expected: n * d,
                got: points.data.len(),
            }
            .into());
        }
        if n > u32::MAX as usize {
            return Err(param(
                "points",
                format!("{n} points exceed the u32 index range"),
            ));
        }
        check_finite("kNN points", &points.data)?;
        if matches!(backend, KnnBackend::KdTree | KnnBackend::Kiddo) && d > 16 {
            return Err(param(
                "backend",
                format!("the KD-trees support d <= 16, the points have d = {d}"),
            ));
        }
        let backend = match backend {
            KnnBackend::Auto if d <= 16 && n >= 128 => {
                Backend::Tree(TreeAny::build(&points.data, n, d).expect("d <= 16"))
            }
            KnnBackend::KdTree => {
                Backend::Tree(TreeAny::build(&points.data, n, d).expect("d <= 16"))
            }
            KnnBackend::Kiddo => Backend::Kd(KdAny::build(&points.data, n, d).expect("d <= 16")),
            KnnBackend::Auto | KnnBackend::Brute => Backend::Brute,
        };
        Ok(Self {
            n,
            dim: d,
            points: points.data.clone(),
            backend,
        })
    }

    /// Number of indexed points.
    pub fn len(&self) -> usize {
        self.n
    }

    /// Always false: an index holds at least one point.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// Dimension of the points.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// The `k` nearest indexed points of each query row.
    ///
    /// # Shapes
    /// `queries` is `m × d`; the result holds `m × k` neighbours.
    ///
    /// # Errors
    /// [`CoreError::Dim`] when the query width differs from the index's,
    /// [`PlanningError::Param`] when `k` is 0 or exceeds the number of points,
    /// [`PlanningError::NonFinite`] for NaN/inf queries.
    pub fn query(&self, queries: &Mat, k: usize) -> Result<Neighbors> {
        if queries.cols != self.dim {
            return Err(CoreError::Dim {
                what: "kNN query width".into(),
                expected: self.dim,
                got: queries.cols,
            }
            .into());
        }
        if k == 0 || k > self.n {
            return Err(param(
                "k",
                format!(
                    "must be in 1..={} (the number of indexed points), got {k}",
                    self.n
                ),
            ));
        }
        check_finite("kNN queries", &queries.data)?;
        Ok(self.search(&queries.data, queries.rows, k, false))
    }

    /// The `k` nearest other points of every indexed point (each point excluded from
    /// its own list), as scikit-learn's `kneighbors(None)`.
    ///
    /// # Shapes
    /// The result holds `n × k` neighbours.
    ///
    /// # Errors
    /// [`PlanningError::Param`] when `k` is 0 or `k ≥ n`.
    pub fn query_self(&self, k: usize) -> Result<Neighbors> {
        if k == 0 || k >= self.n {
            return Err(param(
                "k",
                format!(
                    "must be in 1..={} (points minus one), got {k}",
                    self.n.saturating_sub(1)
                ),
            ));
        }
        Ok(self.search(&self.points, self.n, k, true))
    }

    fn search(&self, queries: &[f64], m: usize, k: usize, exclude_self: bool) -> Neighbors {
        let (indices, d2) = match &self.backend {
            Backend::Tree(tree) => {
                if exclude_self {
                    tree.self_knn(k)
                } else {
                    let order = spatial_order(queries, m, self.dim);
                    tree.query(queries, self.dim, &order, k)
                }
            }
            Backend::Kd(tree) => self.search_kd(tree, queries, m, k, exclude_self),
            Backend::Brute => {
                if self.dim >= 12 && self.n * m >= 1 << 22 && self.n >= k + 64 {
                    brute_gemm(&self.points, self.n, self.dim, queries, m, k, exclude_self)
                } else {
                    brute_direct(&self.points, self.n, self.dim, queries, m, k, exclude_self)
                }
            }
        };
        Neighbors {
            k,
            indices,
            distances: d2.into_iter().map(f64::sqrt).collect(),
        }
    }

    fn search_kd(
        &self,
        tree: &KdAny,
        queries: &[f64],
        m: usize,
        k: usize,
        excl: bool,
    ) -> (Vec<u32>, Vec<f64>) {
        let d = self.dim;
        let extra = usize::from(excl);
        // visit queries in a spatially coherent order: consecutive queries walk the
        // same part of the tree, which keeps it in cache (≈2–3× on large batches)
        let order = spatial_order(queries, m, d);
        let mut idx_o = vec![0u32; m * k];
        let mut dist_o = vec![0.0f64; m * k];
        idx_o
            .par_chunks_mut(k)
            .zip(dist_o.par_chunks_mut(k))
            .zip(order.par_iter())
            .with_min_len(256)
            .for_each(|((ir, dr), &qi)| {
                let i = qi as usize;
                let q = &queries[i * d..(i + 1) * d];
                let qty = (k + extra + 1).min(self.n);
                let mut res = tree.query(q, qty);
                finish_row(&mut res, i, k, excl);
                // a tie across the k-th place: fetch every point at that distance
                if res.len() > k && res[k].0 == res[k - 1].0 {
                    res = tree.within(q, res[k - 1].0, self.n);
                    finish_row(&mut res, i, k, excl);
                }
                for (j, &(dd, ii)) in res.iter().take(k).enumerate() {
                    ir[j] = ii;
                    dr[j] = dd;
                }
            });
        to_input_order(&order, k, &idx_o, &dist_o)
    }
}

/// A permutation of the rows of `x` (`m × d`) in which nearby positions are nearby
/// in space: recursive median splits along the widest coordinate.
fn spatial_order(x: &[f64], m: usize, d: usize) -> Vec<u32> {
    fn split(x: &[f64], d: usize, ids: &mut [u32]) {
        if ids.len() <= 32 {
            return;
        }
        let mut best = (0, f64::NEG_INFINITY);
        for c in 0..d {
            let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
            for &i in ids.iter().step_by((ids.len() / 64).max(1)) {
                let v = x[i as usize * d + c];
                lo = lo.min(v);
                hi = hi.max(v);
            }
            if hi - lo > best.1 {
                best = (c, hi - lo);
            }
        }
        let c = best.0;
        let mid = ids.len() / 2;
        ids.select_nth_unstable_by(mid, |&a, &b| {
            x[a as usize * d + c].total_cmp(&x[b as usize * d + c])
        });
        let (l, r) = ids.split_at_mut(mid);
        if l.len() > 8192 {
            rayon::join(|| split(x, d, l), || split(x, d, r));
        } else {
            split(x, d, l);
            split(x, d, r);
        }
    }
    let mut ids: Vec<u32> = (0..m as u32).collect();
    split(x, d, &mut ids);
    ids
}

/// Sorts by (distance, index) and removes the query itself when `excl`.
fn finish_row(res: &mut Vec<(f64, u32)>, i: usize, k: usize, excl: bool) {
    res.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    if excl {
        if let Some(p) = res.iter().position(|&(_, j)| j as usize == i) {
            res.remove(p);
        } else if res.len() > k {
            // more than `qty` duplicates of the query: drop one of them
            res.pop();
        }
    }
}

#[inline]
fn sq_dist(a: &[f64], b: &[f64]) -> f64 {
    let mut s = 0.0;
    for (x, y) in a.iter().zip(b) {
        let t = x - y;
        s += t * t;
    }
    s
}

/// A bounded list of the smallest `(value, index)` pairs, sorted ascending.
struct TopK<T: Copy + PartialOrd> {
    cap: usize,
    items: Vec<(T, u32)>,
}

impl<T: Copy + PartialOrd> TopK<T> {
    fn new(cap: usize) -> Self {
        Self {
            cap,
            items: Vec::with_capacity(cap + 1),
        }
    }

    /// Worst kept value once full (candidates must be strictly smaller).
    #[inline]
    fn bound(&self, inf: T) -> T {
        if self.items.len() < self.cap {
            inf
        } else {
            self.items[self.cap - 1].0
        }
    }

    /// Inserts assuming indices arrive in increasing order (equal values keep the
    /// earlier index first).
    #[inline]
    fn push(&mut self, v: T, j: u32) {
        let mut pos = self.items.len();
        while pos > 0 && self.items[pos - 1].0 > v {
            pos -= 1;
        }
        if pos >= self.cap {
            return;
        }
        self.items.insert(pos, (v, j));
        self.items.truncate(self.cap);
    }
}

fn brute_direct(
    points: &[f64],
    n: usize,
    d: usize,
    queries: &[f64],
    m: usize,
    k: usize,
    excl: bool,
) -> (Vec<u32>, Vec<f64>) {
    let mut idx = vec![0u32; m * k];
    let mut dist = vec![0.0f64; m * k];
    idx.par_chunks_mut(k)
        .zip(dist.par_chunks_mut(k))
        .enumerate()
        .with_min_len(16)
        .for_each(|(i, (ir, dr))| {
            let q = &queries[i * d..(i + 1) * d];
            let top = exact_scan(points, n, d, q, k, if excl { Some(i) } else { None });
            for (j, &(dd, ii)) in top.items.iter().enumerate() {
                ir[j] = ii;
                dr[j] = dd;
            }
        });
    (idx, dist)
}

fn exact_scan(
    points: &[f64],
    n: usize,
    d: usize,
    q: &[f64],
    k: usize,
    skip: Option<usize>,
) -> TopK<f64> {
    let mut top = TopK::new(k);
    let mut bound = f64::INFINITY;
    for j in 0..n {
        if Some(j) == skip {
            continue;
        }
        let dd = sq_dist(q, &points[j * d..(j + 1) * d]);
        if dd < bound || top.items.len() < k {
            top.push(dd, j as u32);
            bound = top.bound(f64::INFINITY);
        }
    }
    top
}

const EXTRA_CANDIDATES: usize = 8;
const BLOCK_Q: usize = 256;
const BLOCK_P: usize = 1024;

/// Which candidate generator [`brute_gemm`] uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Proposer {
    /// Blocked `gemm` products, query block × point block.
    Gemm,
    /// The symmetric-half kernel at this SIMD level (self queries only).
    Symmetric(lasesom_kernels::simd::SimdLevel),
}

/// The proposer for a search: the symmetric kernel for self queries on CPUs with
/// AVX-512 when the per-thread lists fit in memory, `gemm` otherwise.
fn proposer(n: usize, cap: usize, excl: bool) -> Proposer {
    if excl && self_knn::available() && self_knn::lists_bytes(n, cap) <= 1 << 30 {
        return Proposer::Symmetric(lasesom_kernels::simd::active_level());
    }
    Proposer::Gemm
}

/// Brute force via single-precision distance candidates plus exact `f64` re-ranking.
fn brute_gemm(
    points: &[f64],
    n: usize,
    d: usize,
    queries: &[f64],
    m: usize,
    k: usize,
    excl: bool,
) -> (Vec<u32>, Vec<f64>) {
    let avail = n - usize::from(excl);
    let cap = (k + EXTRA_CANDIDATES).min(avail);
    brute_with(points, n, d, queries, m, k, excl, proposer(n, cap, excl))
}

#[allow(clippy::too_many_arguments)]
fn brute_with(
    points: &[f64],
    n: usize,
    d: usize,
    queries: &[f64],
    m: usize,
    k: usize,
    excl: bool,
    how: Proposer,
) -> (Vec<u32>, Vec<f64>) {
    // centre (distances are translation invariant; smaller norms, smaller f32 error)
    let mean = centroid(points, n, d);
    let (p32, pn) = centred_f32(points, d, &mean);
    let pmax = pn.iter().fold(0.0f32, |a, &b| a.max(b)).sqrt() as f64;
    if !pmax.is_finite() {
        // squared norms beyond the f32 range: exact f64 scan only
        return brute_direct(points, n, d, queries, m, k, excl);
    }
    let avail = n - usize::from(excl);
    let cap = (k + EXTRA_CANDIDATES).min(avail);
    let (cand_v, cand_i, qn) = match how {
        Proposer::Symmetric(level) => {
            debug_assert!(excl && m == n);
            let (v, i) = self_knn::self_candidates_at(level, &p32, &pn, n, d, cap);
            (v, i, None)
        }
        Proposer::Gemm => {
            let (q32, qn) = centred_f32(queries, d, &mean);
            if qn.iter().any(|v| !v.is_finite()) {
                return brute_direct(points, n, d, queries, m, k, excl);
            }
            let (v, i) = gemm_candidates(&p32, &pn, n, d, &q32, &qn, m, cap, excl);
            (v, i, Some(qn))
        }
    };
    let rerank = Rerank {
        points,
        n,
        d,
        queries,
        k,
        excl,
        avail,
        cap,
        cand_v: &cand_v,
        cand_i: &cand_i,
        // query norms: the points' own for self queries
        qn: qn.as_deref().unwrap_or(&pn),
        pmax,
        unit: (d as f64 + 8.0) * f64::from(f32::EPSILON) * 2.0,
    };
    let mut idx = vec![0u32; m * k];
    let mut dist = vec![0.0f64; m * k];
    idx.par_chunks_mut(k)
        .zip(dist.par_chunks_mut(k))
        .enumerate()
        .with_min_len(256)
        .for_each_init(
            || Vec::with_capacity(cap),
            |exact: &mut Vec<(f64, u32)>, (qi, (ir, dr))| rerank.query(exact, qi, ir, dr),
        );
    (idx, dist)
}

/// The mean of the `n` rows of `points` (`n × d`).
fn centroid(points: &[f64], n: usize, d: usize) -> Vec<f64> {
    let mut mean = vec![0.0f64; d];
    for row in points.chunks_exact(d) {
        for (a, &x) in mean.iter_mut().zip(row) {
            *a += x;
        }
    }
    mean.iter_mut().for_each(|a| *a /= n as f64);
    mean
}

/// The rows of `src` (`· × d`) minus `mean`, in `f32`, and their squared norms
/// (accumulated in `f64` from the `f32` values).
fn centred_f32(src: &[f64], d: usize, mean: &[f64]) -> (Vec<f32>, Vec<f32>) {
    let rows = src.len() / d;
    let mut out = vec![0.0f32; src.len()];
    let mut norms = vec![0.0f32; rows];
    out.par_chunks_mut(d)
        .zip(norms.par_iter_mut())
        .zip(src.par_chunks(d))
        .for_each(|((o, nn), s)| {
            let mut acc = 0.0f64;
            for ((o, &x), &mu) in o.iter_mut().zip(s).zip(mean) {
                *o = (x - mu) as f32;
                acc += f64::from(*o) * f64::from(*o);
            }
            *nn = acc as f32;
        });
    (out, norms)
}

/// The exact `f64` re-ranking of each query's `f32` candidates.
struct Rerank<'a> {
    points: &'a [f64],
    n: usize,
    d: usize,
    queries: &'a [f64],
    k: usize,
    excl: bool,
    /// Points a query may return (`n`, less itself for self queries).
    avail: usize,
    /// Candidates per query.
    cap: usize,
    cand_v: &'a [f32],
    cand_i: &'a [u32],
    /// Squared `f32` norms of the centred queries.
    qn: &'a [f32],
    /// Largest norm of the centred points.
    pmax: f64,
    /// The `f32` distance error per unit squared norm.
    unit: f64,
}

impl Rerank<'_> {
    /// Query `qi`'s `k` nearest (indices into `ir`, squared distances into `dr`):
    /// its candidates re-ranked exactly, or an exact scan when the `f32` bound
    /// cannot certify them. `exact` is per-thread scratch.
    #[inline]
    fn query(&self, exact: &mut Vec<(f64, u32)>, qi: usize, ir: &mut [u32], dr: &mut [f64]) {
        let (d, cap, k) = (self.d, self.cap, self.k);
        let points = self.points;
        let q = &self.queries[qi * d..(qi + 1) * d];
        let (cv, ci) = (
            &self.cand_v[qi * cap..(qi + 1) * cap],
            &self.cand_i[qi * cap..(qi + 1) * cap],
        );
        exact.clear();
        exact.extend(
            ci.iter()
                .map(|&j| (sq_dist(q, &points[j as usize * d..(j as usize + 1) * d]), j)),
        );
        exact.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        // every point outside the candidates has an approximate distance >= the
        // worst candidate's; it is provably farther than the exact k-th when that
        // bound minus the f32 error bound still exceeds it
        let certified = cap >= self.avail || {
            let worst_approx = f64::from(cv[cap - 1]);
            let qnorm = f64::from(self.qn[qi]).sqrt();
            let eps = self.unit * (qnorm + self.pmax) * (qnorm + self.pmax) + 1e-300;
            worst_approx - eps > exact[k - 1].0
        };
        let rescanned;
        let chosen: &[(f64, u32)] = if certified {
            &exact[..k]
        } else {
            let skip = if self.excl { Some(qi) } else { None };
            rescanned = exact_scan(points, self.n, d, q, k, skip);
            &rescanned.items
        };
        for (j, &(dd, ii)) in chosen.iter().enumerate() {
            ir[j] = ii;
            dr[j] = dd;
        }
    }
}

/// For each query the `cap` smallest approximate squared distances (sorted) and
/// their point indices, `m × cap`, by blocked `gemm` products.
#[allow(clippy::too_many_arguments)]
fn gemm_candidates(
    p32: &[f32],
    pn: &[f32],
    n: usize,
    d: usize,
    q32: &[f32],
    qn: &[f32],
    m: usize,
    cap: usize,
    excl: bool,
) -> (Vec<f32>, Vec<u32>) {
    let mut vals = vec![0.0f32; m * cap];
    let mut idx = vec![0u32; m * cap];
    vals.par_chunks_mut(BLOCK_Q * cap)
        .zip(idx.par_chunks_mut(BLOCK_Q * cap))
        .enumerate()
        .for_each(|(b, (vb, ib))| {
            let q0 = b * BLOCK_Q;
            let bq = ib.len() / cap;
            let mut dots = vec![0.0f32; bq * BLOCK_P];
            let mut tops: Vec<TopK<f32>> = (0..bq).map(|_| TopK::new(cap)).collect();
            let mut bounds = vec![f32::INFINITY; bq];
            let mut p0 = 0;
            while p0 < n {
                let bp = BLOCK_P.min(n - p0);
                // dots[r][c] = q_r · p_c
                gemm(
                    View::row_major(&q32[q0 * d..], bq, d),
                    View::transposed(&p32[p0 * d..], bp, d),
                    0.0,
                    &mut dots[..bq * bp],
                );
                for r in 0..bq {
                    let qi = q0 + r;
                    let row = &dots[r * bp..(r + 1) * bp];
                    let pnb = &pn[p0..p0 + bp];
                    let qnr = qn[qi];
                    let mut bound = bounds[r];
                    // 16 lanes at a time: the chunk minimum (vectorised) rejects almost
                    // every chunk once the list is full
                    for (ci, (rc, pc)) in row.chunks(16).zip(pnb.chunks(16)).enumerate() {
                        let b = bound - qnr;
                        let mut hit = false;
                        for (&dt, &pn) in rc.iter().zip(pc) {
                            hit |= pn - 2.0 * dt < b;
                        }
                        if !hit {
                            continue;
                        }
                        for (c, (&dt, &pn)) in rc.iter().zip(pc).enumerate() {
                            let a = qnr + pn - 2.0 * dt;
                            if a < bound {
                                let j = p0 + ci * 16 + c;
                                if excl && j == qi {
                                    continue;
                                }
                                tops[r].push(a, j as u32);
                                bound = tops[r].bound(f32::INFINITY);
                            }
                        }
                    }
                    bounds[r] = bound;
                }
                p0 += bp;
            }
            for (r, t) in tops.iter().enumerate() {
                for (s, &(v, j)) in t.items.iter().enumerate() {
                    vb[r * cap + s] = v;
                    ib[r * cap + s] = j;
                }
            }
        });
    (vals, idx)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random(n: usize, d: usize, seed: u64) -> Mat {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        Mat::new(n, d, (0..n * d).map(|_| rng.random::<f64>()).collect()).unwrap()
    }

    /// The obvious oracle: all distances, sorted by (distance, index).
    fn linear_scan(p: &Mat, q: &[f64], k: usize, skip: Option<usize>) -> Vec<(u32, f64)> {
        let mut all: Vec<(f64, u32)> = (0..p.rows)
            .filter(|&j| Some(j) != skip)
            .map(|j| (sq_dist(q, p.row(j)), j as u32))
            .collect();
        all.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        all.into_iter()
            .take(k)
            .map(|(d, j)| (j, d.sqrt()))
            .collect()
    }

    fn check(index: &KnnIndex, p: &Mat, q: &Mat, k: usize) {
        let nb = index.query(q, k).unwrap();
        for i in 0..q.rows {
            let want = linear_scan(p, q.row(i), k, None);
            let (ii, dd) = nb.row(i);
            assert_eq!(
                ii,
                want.iter().map(|w| w.0).collect::<Vec<_>>().as_slice(),
                "query {i}"
            );
            for (a, b) in dd.iter().zip(&want) {
                assert!((a - b.1).abs() <= 1e-12 * (1.0 + b.1));
            }
        }
        let nb = index.query_self(k).unwrap();
        for i in 0..p.rows {
            let want = linear_scan(p, p.row(i), k, Some(i));
            assert_eq!(
                nb.row(i).0,
                want.iter().map(|w| w.0).collect::<Vec<_>>().as_slice(),
                "self {i}"
            );
        }
    }

    #[test]
    fn kd_tree_matches_linear_scan() {
        for &d in &[1, 2, 3, 4, 5, 7, 13] {
            let p = random(700, d, d as u64);
            let q = random(50, d, 100 + d as u64);
            for b in [KnnBackend::KdTree, KnnBackend::Kiddo] {
                let index = KnnIndex::with_backend(&p, b).unwrap();
                check(&index, &p, &q, 12);
            }
        }
    }

    #[test]
    fn brute_and_gemm_match_linear_scan() {
        // 2100 × 2100 > 2^22 pairs and d ≥ 12: the gemm path runs
        let p = random(2100, 40, 7);
        let index = KnnIndex::with_backend(&p, KnnBackend::Brute).unwrap();
        let nb = index.query_self(12).unwrap();
        for i in (0..p.rows).step_by(37) {
            let want = linear_scan(&p, p.row(i), 12, Some(i));
            assert_eq!(
                nb.row(i).0,
                want.iter().map(|w| w.0).collect::<Vec<_>>().as_slice(),
                "gemm self {i}"
            );
        }
        let p = random(300, 5, 8);
        let q = random(20, 5, 9);
        check(
            &KnnIndex::with_backend(&p, KnnBackend::Brute).unwrap(),
            &p,
            &q,
            7,
        );
    }

    /// Every self-neighbour list of both proposers (and of the automatic choice)
    /// equals the linear scan's, indices and distances.
    fn check_brute_self(p: &Mat, k: usize) {
        let (n, d) = (p.rows, p.cols);
        let mut hows = vec![Proposer::Gemm];
        // the symmetric kernel at every SIMD level this CPU has
        hows.extend(
            lasesom_kernels::simd::available_levels()
                .into_iter()
                .map(Proposer::Symmetric),
        );
        for how in hows {
            let (idx, dist) = brute_with(&p.data, n, d, &p.data, n, k, true, how);
            for i in 0..n {
                let want = linear_scan(p, p.row(i), k, Some(i));
                assert_eq!(
                    &idx[i * k..(i + 1) * k],
                    want.iter().map(|w| w.0).collect::<Vec<_>>().as_slice(),
                    "{how:?} n={n} d={d} row {i}"
                );
                for (a, b) in dist[i * k..(i + 1) * k].iter().zip(&want) {
                    assert!(
                        (a.sqrt() - b.1).abs() <= 1e-12 * (1.0 + b.1),
                        "{how:?} row {i}"
                    );
                }
            }
        }
    }

    #[test]
    fn brute_proposers_match_linear_scan() {
        // sizes below, at and across the kernel's 384-point blocks and 12 × 32 tiles
        for &(n, d, k, seed) in &[
            (21, 13, 12, 1),
            (97, 64, 12, 2),
            (384, 20, 5, 3),
            (1000, 64, 12, 4),
            (1301, 17, 30, 5),
        ] {
            check_brute_self(&random(n, d, seed), k);
        }
        // k = n - 1: every other point, no certificate needed
        check_brute_self(&random(40, 24, 6), 39);
    }

    #[test]
    fn brute_proposers_handle_ties_and_duplicates() {
        // a 16-d lattice {0,1,2}^16 sample, every point three times, shuffled:
        // exact ties everywhere (the f32 certificate fails and rows are rescanned)
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let base: Vec<Vec<f64>> = (0..300)
            .map(|_| {
                (0..16)
                    .map(|_| f64::from(rng.random_range(0..3u8)))
                    .collect()
            })
            .collect();
        let mut rows: Vec<Vec<f64>> = base
            .iter()
            .flat_map(|r| [r.clone(), r.clone(), r.clone()])
            .collect();
        for i in (1..rows.len()).rev() {
            rows.swap(i, rng.random_range(0..=i));
        }
        check_brute_self(&Mat::from_rows(&rows), 12);
        // all points equal: every neighbour is at distance 0, ordered by index
        check_brute_self(&Mat::new(200, 33, vec![0.25; 200 * 33]).unwrap(), 12);
        // far from the origin (f32 centring matters), small spread
        let mut p = random(500, 40, 12);
        p.data.iter_mut().for_each(|v| *v = 1e4 + 1e-3 * *v);
        check_brute_self(&p, 12);
        // squared norms beyond the f32 range: the exact scan takes over
        p.data.iter_mut().for_each(|v| *v *= 1e25);
        check_brute_self(&p, 12);
    }

    #[test]
    fn kd_tree_handles_lattices_duplicates_and_sizes() {
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        for &d in &[1usize, 2, 3, 4, 5, 6, 8, 11, 16] {
            // lattice {0..3}^d, every point twice, shuffled: ties at every rank
            let base: Vec<Vec<f64>> = (0..250)
                .map(|_| {
                    (0..d)
                        .map(|_| f64::from(rng.random_range(0..4u8)))
                        .collect()
                })
                .collect();
            let mut rows: Vec<Vec<f64>> =
                base.iter().flat_map(|r| [r.clone(), r.clone()]).collect();
            for i in (1..rows.len()).rev() {
                rows.swap(i, rng.random_range(0..=i));
            }
            let p = Mat::from_rows(&rows);
            let q = Mat::from_rows(
                &(0..40)
                    .map(|_| {
                        (0..d)
                            .map(|_| f64::from(rng.random_range(0..7u8)) * 0.5)
                            .collect()
                    })
                    .collect::<Vec<_>>(),
            );
            for b in [KnnBackend::KdTree, KnnBackend::Kiddo] {
                check(&KnnIndex::with_backend(&p, b).unwrap(), &p, &q, 12);
            }
        }
        // sizes around the leaf and split boundaries, k up to n - 1
        for &(n, k) in &[
            (2usize, 1usize),
            (17, 16),
            (33, 5),
            (64, 63),
            (65, 12),
            (1000, 40),
        ] {
            let p = random(n, 3, n as u64);
            let q = random(9, 3, 7 + n as u64);
            check(
                &KnnIndex::with_backend(&p, KnnBackend::KdTree).unwrap(),
                &p,
                &q,
                k,
            );
        }
        // every point equal
        let p = Mat::new(300, 4, vec![0.5; 1200]).unwrap();
        check(
            &KnnIndex::with_backend(&p, KnnBackend::KdTree).unwrap(),
            &p,
            &Mat::from_rows(&[vec![0.5; 4], vec![0.0; 4]]),
            12,
        );
    }

    #[test]
    fn ties_are_ordered_by_index() {
        // a 1-D grid: many equal distances
        let p = Mat::new(400, 1, (0..400).map(|i| f64::from(i % 20)).collect()).unwrap();
        let q = Mat::from_rows(&[vec![5.0], vec![5.5]]);
        for b in [KnnBackend::KdTree, KnnBackend::Kiddo, KnnBackend::Brute] {
            let index = KnnIndex::with_backend(&p, b).unwrap();
            check(&index, &p, &q, 30);
        }
    }

    #[test]
    fn bad_input_is_an_error() {
        let p = random(10, 2, 1);
        let index = KnnIndex::new(&p).unwrap();
        assert!(matches!(
            index.query(&random(1, 3, 2), 1),
            Err(PlanningError::Core(CoreError::Dim { .. }))
        ));
        assert!(matches!(
            index.query(&random(1, 2, 2), 11),
            Err(PlanningError::Param { .. })
        ));
        assert!(matches!(
            index.query_self(10),
            Err(PlanningError::Param { .. })
        ));
        let mut bad = p.clone();
        bad.data[3] = f64::NAN;
        assert!(matches!(
            KnnIndex::new(&bad),
            Err(PlanningError::NonFinite(_))
        ));
        assert!(KnnIndex::with_backend(&random(10, 17, 1), KnnBackend::KdTree).is_err());
    }
}
