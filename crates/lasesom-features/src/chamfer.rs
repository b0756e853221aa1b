//! Chamfer (pseudo-)distance of Eq. 3:
//! `d_CD(A, B) = Σ_{a∈A} min_{b∈B} ‖a − b‖² + Σ_{b∈B} min_{a∈A} ‖a − b‖²`,
//! and its mean-reduced variant `mean_a min_b ‖a−b‖² + mean_b min_a ‖a−b‖²`.
//!
//! Two exact engines, chosen by [`ChamferMethod::Auto`] from the number of pairs
//! `|A|·|B|`:
//! * **brute force** (`|A|·|B| ≤` [`AUTO_BRUTE_MAX_PAIRS`]): one pass over the distance
//!   matrix, tiled so a block of `B` (structure of arrays) stays in cache, computing the
//!   nearest neighbour both ways at once in `f64`; ties go to the lowest index;
//! * **kd-trees** (kiddo `ImmutableKdTree`, bucket 32): one tree per cloud, built in
//!   parallel, and parallel nearest-neighbour queries. Ties go to whichever point the
//!   tree finds first (the value is the same).
//!
//! Sums are accumulated in `f64`. [`ChamferResult`] also returns the nearest-neighbour
//! indices both ways, so a training loss can back-propagate through the gathered pairs
//! only.

use crate::error::{check_cloud, FeatureError, Result};
use kiddo::immutable::float::kdtree::ImmutableKdTree;
use kiddo::SquaredEuclidean;
use lasesom_core::{Point, Shape};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// `Auto` uses brute force up to this many point pairs `|A|·|B|`, kd-trees above.
pub const AUTO_BRUTE_MAX_PAIRS: usize = 1 << 22;

/// How the nearest neighbours are found.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
pub enum ChamferMethod {
    /// Brute force for small pairs, kd-trees for large ones (see [`AUTO_BRUTE_MAX_PAIRS`]).
    #[default]
    Auto,
    /// Always the tiled brute force (ties to the lowest index).
    BruteForce,
    /// Always kiddo kd-trees.
    KdTree,
}

/// How the two directed sums are reduced.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
pub enum Reduction {
    /// Eq. 3: the two sums of squared nearest distances.
    #[default]
    Sum,
    /// Each directed sum divided by its cloud's size.
    Mean,
}

/// Options of [`chamfer`] and [`chamfer_batch`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
pub struct ChamferOptions {
    /// Nearest-neighbour engine.
    pub method: ChamferMethod,
    /// Sum (Eq. 3) or mean.
    pub reduction: Reduction,
}

/// Result of one Chamfer evaluation.
#[derive(Clone, Debug, PartialEq)]
pub struct ChamferResult {
    /// The distance under the chosen [`Reduction`].
    pub value: f64,
    /// `Σ_a min_b ‖a − b‖²`.
    pub sum_a_to_b: f64,
    /// `Σ_b min_a ‖a − b‖²`.
    pub sum_b_to_a: f64,
    /// For each `a_i`, the index of its nearest point in `B` (`|A|` entries).
    pub a_to_b: Vec<usize>,
    /// For each `b_j`, the index of its nearest point in `A` (`|B|` entries).
    pub b_to_a: Vec<usize>,
}

impl ChamferResult {
    fn new(reduction: Reduction, a_to_b: Vec<usize>, b_to_a: Vec<usize>, sum_a: f64, sum_b: f64) -> Self {
        let value = match reduction {
            Reduction::Sum => sum_a + sum_b,
            Reduction::Mean => sum_a / a_to_b.len() as f64 + sum_b / b_to_a.len() as f64,
        };
        Self { value, sum_a_to_b: sum_a, sum_b_to_a: sum_b, a_to_b, b_to_a }
    }
}

/// Chamfer distance between two clouds (Eq. 3 or its mean).
///
/// # Shapes
/// `a` is `n × 3`, `b` is `m × 3` (`n ≠ m` allowed); `a_to_b` has `n` entries, `b_to_a` `m`.
///
/// # Errors
/// [`FeatureError::Empty`] when a cloud is empty, [`FeatureError::NonFinite`] for NaN/Inf.
///
/// # Example
/// ```
/// use lasesom_features::chamfer::{chamfer, ChamferOptions};
/// let a = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]];
/// let b = vec![[0.0, 0.5, 0.0]];
/// let r = chamfer(&a, &b, ChamferOptions::default()).unwrap();
/// assert_eq!(r.value, (0.25 + 1.25) + 0.25);
/// assert_eq!(r.b_to_a, vec![0]);
/// ```
pub fn chamfer(a: &[Point], b: &[Point], opts: ChamferOptions) -> Result<ChamferResult> {
    check_cloud("chamfer: cloud A", a)?;
    check_cloud("chamfer: cloud B", b)?;
    Ok(chamfer_unchecked(a, b, opts, true))
}

fn use_brute(method: ChamferMethod, na: usize, nb: usize) -> bool {
    match method {
        ChamferMethod::BruteForce => true,
        ChamferMethod::KdTree => false,
        ChamferMethod::Auto => na.saturating_mul(nb) <= AUTO_BRUTE_MAX_PAIRS,
    }
}

fn chamfer_unchecked(a: &[Point], b: &[Point], opts: ChamferOptions, parallel: bool) -> ChamferResult {
    let (ab, ba, sa, sb) = if use_brute(opts.method, a.len(), b.len()) {
        brute_force(a, b)
    } else {
        kd_chamfer(a, b, parallel)
    };
    ChamferResult::new(opts.reduction, ab, ba, sa, sb)
}

/// Chamfer distances of many pairs `(a[i], b[i])`, in parallel over pairs.
///
/// # Shapes
/// `a` and `b` hold the same number of clouds; each pair may have its own sizes.
///
/// # Errors
/// [`FeatureError::SizeMismatch`] when the batches differ in length; otherwise the errors
/// of [`chamfer`], naming the pair index.
pub fn chamfer_batch(a: &[Shape], b: &[Shape], opts: ChamferOptions) -> Result<Vec<ChamferResult>> {
    if a.len() != b.len() {
        return Err(FeatureError::SizeMismatch { what: "chamfer_batch: number of clouds in B vs A".into(), expected: a.len(), got: b.len() });
    }
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        check_cloud(&format!("chamfer_batch: cloud A[{i}]"), x)?;
        check_cloud(&format!("chamfer_batch: cloud B[{i}]"), y)?;
    }
    // a single pair parallelises inside; many pairs parallelise over pairs
    let inner = a.len() < 2;
    Ok(a.par_iter().zip(b.par_iter()).map(|(x, y)| chamfer_unchecked(x, y, opts, inner)).collect())
}

/// Columns of `B` held in cache at once by the brute force.
const TILE: usize = 2048;
const LANES: usize = 8;

struct Soa {
    x: Vec<f64>,
    y: Vec<f64>,
    z: Vec<f64>,
}

impl Soa {
    fn new(p: &[Point]) -> Self {
        Self { x: p.iter().map(|q| q[0]).collect(), y: p.iter().map(|q| q[1]).collect(), z: p.iter().map(|q| q[2]).collect() }
    }
}

/// One row (point `a`) against a tile of `B`: updates the column minima in place and
/// returns the row minimum within the tile (value, index within tile).
#[inline(always)]
fn row_tile(ax: f64, ay: f64, az: f64, ai: f64, bx: &[f64], by: &[f64], bz: &[f64], cbest: &mut [f64], cidx: &mut [f64]) -> (f64, usize) {
    let n = bx.len();
    let (by, bz, cbest, cidx) = (&by[..n], &bz[..n], &mut cbest[..n], &mut cidx[..n]);
    let mut best = [f64::INFINITY; LANES];
    let mut bidx = [0.0f64; LANES];
    let chunks = n / LANES;
    for c in 0..chunks {
        let o = c * LANES;
        for l in 0..LANES {
            let j = o + l;
            let dx = ax - bx[j];
            let dy = ay - by[j];
            let dz = az - bz[j];
            let d = dx * dx + dy * dy + dz * dz;
            let m = d < best[l];
            best[l] = if m { d } else { best[l] };
            bidx[l] = if m { j as f64 } else { bidx[l] };
            let mc = d < cbest[j];
            cbest[j] = if mc { d } else { cbest[j] };
            cidx[j] = if mc { ai } else { cidx[j] };
        }
    }
    let mut rb = f64::INFINITY;
    let mut ri = usize::MAX;
    for l in 0..LANES {
        let j = bidx[l] as usize;
        if best[l] < rb || (best[l] == rb && j < ri) {
            rb = best[l];
            ri = j;
        }
    }
    for j in chunks * LANES..n {
        let dx = ax - bx[j];
        let dy = ay - by[j];
        let dz = az - bz[j];
        let d = dx * dx + dy * dy + dz * dz;
        if d < rb || (d == rb && j < ri) {
            rb = d;
            ri = j;
        }
        if d < cbest[j] {
            cbest[j] = d;
            cidx[j] = ai;
        }
    }
    (rb, ri)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments)]
unsafe fn row_tile_avx2(ax: f64, ay: f64, az: f64, ai: f64, bx: &[f64], by: &[f64], bz: &[f64], cbest: &mut [f64], cidx: &mut [f64]) -> (f64, usize) {
    row_tile(ax, ay, az, ai, bx, by, bz, cbest, cidx)
}

#[allow(clippy::too_many_arguments)]
fn row_tile_dispatch(avx2: bool, ax: f64, ay: f64, az: f64, ai: f64, bx: &[f64], by: &[f64], bz: &[f64], cbest: &mut [f64], cidx: &mut [f64]) -> (f64, usize) {
    #[cfg(target_arch = "x86_64")]
    if avx2 {
        // SAFETY: only called when the CPU reports AVX2.
        return unsafe { row_tile_avx2(ax, ay, az, ai, bx, by, bz, cbest, cidx) };
    }
    let _ = avx2;
    row_tile(ax, ay, az, ai, bx, by, bz, cbest, cidx)
}

fn has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Exact brute force both ways; ties to the lowest index. Returns (a→b, b→a, Σa, Σb).
fn brute_force(a: &[Point], b: &[Point]) -> (Vec<usize>, Vec<usize>, f64, f64) {
    let sb = Soa::new(b);
    let avx2 = has_avx2();
    let mut cbest = vec![f64::INFINITY; b.len()];
    let mut cidx = vec![0.0f64; b.len()];
    let mut rbest = vec![f64::INFINITY; a.len()];
    let mut ridx = vec![0usize; a.len()];
    let mut t0 = 0;
    while t0 < b.len() {
        let t1 = (t0 + TILE).min(b.len());
        for (i, p) in a.iter().enumerate() {
            let (v, j) = row_tile_dispatch(avx2, p[0], p[1], p[2], i as f64, &sb.x[t0..t1], &sb.y[t0..t1], &sb.z[t0..t1], &mut cbest[t0..t1], &mut cidx[t0..t1]);
            // strict: earlier tiles hold lower indices
            if v < rbest[i] {
                rbest[i] = v;
                ridx[i] = t0 + j;
            }
        }
        t0 = t1;
    }
    let sa: f64 = rbest.iter().sum();
    let sbs: f64 = cbest.iter().sum();
    (ridx, cidx.iter().map(|&v| v as usize).collect(), sa, sbs)
}

type Tree = ImmutableKdTree<f64, u32, 3, 32>;

fn nn_all(tree: &Tree, q: &[Point], parallel: bool) -> (Vec<usize>, f64) {
    let one = |p: &Point| {
        let r = tree.nearest_one::<SquaredEuclidean>(p);
        (r.item as usize, r.distance)
    };
    let pairs: Vec<(usize, f64)> = if parallel { q.par_iter().with_min_len(2048).map(one).collect() } else { q.iter().map(one).collect() };
    let s = pairs.iter().map(|p| p.1).sum();
    (pairs.into_iter().map(|p| p.0).collect(), s)
}

fn kd_chamfer(a: &[Point], b: &[Point], parallel: bool) -> (Vec<usize>, Vec<usize>, f64, f64) {
    let (ta, tb) = if parallel { rayon::join(|| Tree::new_from_slice(a), || Tree::new_from_slice(b)) } else { (Tree::new_from_slice(a), Tree::new_from_slice(b)) };
    let ((ab, sa), (ba, sb)) = if parallel { rayon::join(|| nn_all(&tb, a, true), || nn_all(&ta, b, true)) } else { (nn_all(&tb, a, false), nn_all(&ta, b, false)) };
    (ab, ba, sa, sb)
}
