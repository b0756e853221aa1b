//! Exact farthest-point sampling (FPS), as used by PointNet++ to resample raw clouds
//! to a fixed size.
//!
//! Definition (the reference loop of `bench_fps.py`): keep for every point `i` the
//! squared distance `d_i` to the set chosen so far (initially `+∞`); starting from
//! `start`, repeatedly update `d_i ← min(d_i, ‖x_i − x_last‖²)` and pick the point of
//! largest `d_i`, **ties to the lowest index**.
//!
//! The arithmetic type `T` ([`FpsFloat`]: `f32` or `f64`) matters for exactness: the
//! coordinates are rounded to `T` first, then `‖x_i − x_last‖²` is computed in `T` as
//! `(dx·dx + dy·dy) + dz·dz` without fused multiply-add, exactly like numpy's float32 /
//! float64 loop and `fpsample.fps_sampling` (float32). Near-ties can then pick different
//! points in `f32` and `f64` (positions 396/397 of the anchor fixture).
//!
//! Two implementations return identical indices:
//! * [`farthest_point_sampling_naive`]: the `O(N·k)` loop (the oracle);
//! * [`farthest_point_sampling`]: a bucket/kd-tree FPS in the spirit of QuickFPS. The
//!   cloud is split into a balanced kd-tree whose nodes carry a bounding box and the
//!   largest `d_i` below them (with its lowest index). When a point `p` is chosen, a node
//!   is skipped if the squared distance from `p` to its box is `≥` its largest `d_i`:
//!   then no `d_i` below it can decrease. The box distance is computed in `T` with the
//!   same rounded operations, and rounding is monotone, so the bound is also exact in
//!   floating point: the skipped points would not have changed. The root then holds the
//!   next pick. Work per pick shrinks with the sampling radius, so large `k` is cheap.
//!
//! When the cloud holds fewer distinct points than `k`, all remaining `d_i` become 0 and
//! the lowest index with `d_i = 0` is picked again (already-chosen indices repeat), as
//! in the reference loop.

use crate::error::{check_cloud, FeatureError, Result};
use lasesom_core::Point;
use std::ops::{Add, Mul, Sub};

/// Arithmetic type of FPS: `f32` or `f64`.
pub trait FpsFloat:
    Copy + PartialOrd + Send + Sync + 'static + Add<Output = Self> + Sub<Output = Self> + Mul<Output = Self>
{
    /// `+∞`.
    const INFINITY: Self;
    /// `0`.
    const ZERO: Self;
    /// Rounds an `f64` coordinate to this type (round to nearest, like numpy `astype`).
    fn from_f64(v: f64) -> Self;
}

impl FpsFloat for f32 {
    const INFINITY: Self = f32::INFINITY;
    const ZERO: Self = 0.0;
    #[inline(always)]
    fn from_f64(v: f64) -> Self {
        v as f32
    }
}

impl FpsFloat for f64 {
    const INFINITY: Self = f64::INFINITY;
    const ZERO: Self = 0.0;
    #[inline(always)]
    fn from_f64(v: f64) -> Self {
        v
    }
}

#[inline(always)]
fn sq3<T: FpsFloat>(dx: T, dy: T, dz: T) -> T {
    dx * dx + dy * dy + dz * dz
}

fn validate(points: &[Point], k: usize, start: usize) -> Result<()> {
    check_cloud("farthest-point sampling cloud", points)?;
    if k > points.len() {
        return Err(FeatureError::TooManySamples { requested: k, available: points.len() });
    }
    if start >= points.len() {
        return Err(FeatureError::StartOutOfRange { start, len: points.len() });
    }
    Ok(())
}

/// The reference `O(N·k)` farthest-point sampling loop (the oracle).
///
/// # Shapes
/// `points` is `n × 3`; the result holds `k` indices into `points`, the first is `start`.
///
/// # Errors
/// [`FeatureError::Empty`] for an empty cloud, [`FeatureError::NonFinite`] for NaN/Inf,
/// [`FeatureError::TooManySamples`] when `k > n`, [`FeatureError::StartOutOfRange`] when
/// `start ≥ n`.
pub fn farthest_point_sampling_naive<T: FpsFloat>(points: &[Point], k: usize, start: usize) -> Result<Vec<usize>> {
    validate(points, k, start)?;
    if k == 0 {
        return Ok(Vec::new());
    }
    let pts: Vec<[T; 3]> = points.iter().map(|p| [T::from_f64(p[0]), T::from_f64(p[1]), T::from_f64(p[2])]).collect();
    let mut d = vec![T::INFINITY; pts.len()];
    let mut out = Vec::with_capacity(k);
    out.push(start);
    let mut last = start;
    for _ in 1..k {
        let c = pts[last];
        let mut best = T::ZERO;
        let mut best_i = 0usize;
        let mut first = true;
        for (i, (p, di)) in pts.iter().zip(d.iter_mut()).enumerate() {
            let dd = sq3(p[0] - c[0], p[1] - c[1], p[2] - c[2]);
            if dd < *di {
                *di = dd;
            }
            if first || *di > best {
                best = *di;
                best_i = i;
                first = false;
            }
        }
        last = best_i;
        out.push(last);
    }
    Ok(out)
}

/// Leaf size of the FPS kd-tree.
const LEAF: usize = 48;

#[derive(Clone, Copy)]
struct Node<T> {
    lo: [T; 3],
    hi: [T; 3],
    /// Largest `d_i` below this node.
    maxd: T,
    /// Original index of that point (lowest among ties).
    arg: u32,
    /// Range of the node in the permuted point arrays.
    begin: u32,
    end: u32,
}

/// A reusable bucket/kd-tree FPS sampler for one cloud.
///
/// Building the tree costs `O(n log n)`; [`FpsTree::sample`] can then be called for
/// several `(k, start)` pairs on the same cloud.
pub struct FpsTree<T: FpsFloat> {
    /// Permuted coordinates, structure of arrays.
    xs: Vec<T>,
    ys: Vec<T>,
    zs: Vec<T>,
    /// Original index of each permuted point (ascending within a leaf).
    orig: Vec<u32>,
    /// Permuted position of each original index.
    pos: Vec<u32>,
    /// Implicit complete binary tree: node `i` has children `2i+1`, `2i+2`.
    nodes: Vec<Node<T>>,
    /// Index of the first leaf (`nodes.len() = 2·first_leaf + 1`).
    first_leaf: usize,
}

impl<T: FpsFloat> FpsTree<T> {
    /// Builds the tree over `points` (rounded to `T`).
    ///
    /// # Shapes
    /// `points` is `n × 3`.
    ///
    /// # Errors
    /// [`FeatureError::Empty`] for an empty cloud, [`FeatureError::NonFinite`] for NaN/Inf,
    /// [`FeatureError::SizeMismatch`] for clouds of `2³²` points or more.
    pub fn new(points: &[Point]) -> Result<Self> {
        check_cloud("farthest-point sampling cloud", points)?;
        let n = points.len();
        if n > u32::MAX as usize {
            return Err(FeatureError::SizeMismatch { what: "FPS cloud size (< 2^32)".into(), expected: u32::MAX as usize, got: n });
        }
        let pts: Vec<[T; 3]> = points.iter().map(|p| [T::from_f64(p[0]), T::from_f64(p[1]), T::from_f64(p[2])]).collect();
        let mut depth = 0usize;
        while (n >> depth) > LEAF {
            depth += 1;
        }
        let first_leaf = (1usize << depth) - 1;
        let n_nodes = 2 * first_leaf + 1;
        let dummy = Node { lo: [T::ZERO; 3], hi: [T::ZERO; 3], maxd: T::INFINITY, arg: 0, begin: 0, end: 0 };
        let mut nodes = vec![dummy; n_nodes];
        let mut perm: Vec<u32> = (0..n as u32).collect();
        // split recursively, balanced halves along the widest axis
        let mut stack = vec![(0usize, 0usize, n)];
        while let Some((node, b, e)) = stack.pop() {
            let (lo, hi) = bbox(&pts, &perm[b..e]);
            nodes[node].lo = lo;
            nodes[node].hi = hi;
            nodes[node].begin = b as u32;
            nodes[node].end = e as u32;
            if node >= first_leaf {
                perm[b..e].sort_unstable();
                continue;
            }
            let mut axis = 0;
            let mut w = hi[0] - lo[0];
            for a in 1..3 {
                let wa = hi[a] - lo[a];
                if wa > w {
                    w = wa;
                    axis = a;
                }
            }
            let mid = b + (e - b) / 2;
            if e - b > 1 {
                perm[b..e].select_nth_unstable_by(mid - b, |&i, &j| {
                    pts[i as usize][axis].partial_cmp(&pts[j as usize][axis]).unwrap_or(std::cmp::Ordering::Equal)
                });
            }
            stack.push((2 * node + 1, b, mid));
            stack.push((2 * node + 2, mid, e));
        }
        let mut xs = Vec::with_capacity(n);
        let mut ys = Vec::with_capacity(n);
        let mut zs = Vec::with_capacity(n);
        let mut pos = vec![0u32; n];
        for (p, &i) in perm.iter().enumerate() {
            let q = pts[i as usize];
            xs.push(q[0]);
            ys.push(q[1]);
            zs.push(q[2]);
            pos[i as usize] = p as u32;
        }
        Ok(Self { xs, ys, zs, orig: perm, pos, nodes, first_leaf })
    }

    /// Number of points in the cloud.
    pub fn len(&self) -> usize {
        self.xs.len()
    }

    /// Always false (an empty cloud is rejected by [`FpsTree::new`]).
    pub fn is_empty(&self) -> bool {
        self.xs.is_empty()
    }

    /// Exact FPS of `k` points from `start`; identical to [`farthest_point_sampling_naive`].
    ///
    /// # Errors
    /// [`FeatureError::TooManySamples`] when `k > n`, [`FeatureError::StartOutOfRange`]
    /// when `start ≥ n`.
    pub fn sample(&self, k: usize, start: usize) -> Result<Vec<usize>> {
        let n = self.len();
        if k > n {
            return Err(FeatureError::TooManySamples { requested: k, available: n });
        }
        if start >= n {
            return Err(FeatureError::StartOutOfRange { start, len: n });
        }
        if k == 0 {
            return Ok(Vec::new());
        }
        let mut d = vec![T::INFINITY; n];
        let mut nodes = self.nodes.clone();
        for nd in nodes.iter_mut() {
            nd.maxd = T::INFINITY;
            nd.arg = 0;
        }
        let mut out = Vec::with_capacity(k);
        out.push(start);
        let mut last = start;
        for _ in 1..k {
            let p = self.pos[last] as usize;
            let c = [self.xs[p], self.ys[p], self.zs[p]];
            self.update(&mut nodes, &mut d, 0, c);
            last = nodes[0].arg as usize;
            out.push(last);
        }
        Ok(out)
    }

    fn update(&self, nodes: &mut [Node<T>], d: &mut [T], node: usize, c: [T; 3]) {
        let nd = nodes[node];
        if box_dist2(&nd.lo, &nd.hi, &c) >= nd.maxd {
            return;
        }
        if node >= self.first_leaf {
            let (b, e) = (nd.begin as usize, nd.end as usize);
            let (m, a) = update_leaf(&self.xs[b..e], &self.ys[b..e], &self.zs[b..e], &mut d[b..e], c);
            nodes[node].maxd = m;
            nodes[node].arg = self.orig[b + a];
            return;
        }
        let (l, r) = (2 * node + 1, 2 * node + 2);
        self.update(nodes, d, l, c);
        self.update(nodes, d, r, c);
        let (nl, nr) = (nodes[l], nodes[r]);
        let take_right = nr.maxd > nl.maxd || (nr.maxd == nl.maxd && nr.arg < nl.arg);
        let best = if take_right { nr } else { nl };
        nodes[node].maxd = best.maxd;
        nodes[node].arg = best.arg;
    }
}

fn bbox<T: FpsFloat>(pts: &[[T; 3]], idx: &[u32]) -> ([T; 3], [T; 3]) {
    let mut lo = [T::INFINITY; 3];
    let mut hi = [T::ZERO; 3];
    let mut first = true;
    for &i in idx {
        let p = pts[i as usize];
        for a in 0..3 {
            if first || p[a] < lo[a] {
                lo[a] = p[a];
            }
            if first || p[a] > hi[a] {
                hi[a] = p[a];
            }
        }
        first = false;
    }
    (lo, hi)
}

/// Squared distance from `c` to the box, with the same rounded operations as the point
/// distance (so it is a lower bound in floating point too, by monotone rounding).
#[inline(always)]
fn box_dist2<T: FpsFloat>(lo: &[T; 3], hi: &[T; 3], c: &[T; 3]) -> T {
    let mut g = [T::ZERO; 3];
    for a in 0..3 {
        if c[a] < lo[a] {
            g[a] = lo[a] - c[a];
        } else if c[a] > hi[a] {
            g[a] = c[a] - hi[a];
        }
    }
    sq3(g[0], g[1], g[2])
}

/// Updates the distances of one leaf and returns (max, position of its first occurrence).
#[inline(always)]
fn update_leaf<T: FpsFloat>(xs: &[T], ys: &[T], zs: &[T], d: &mut [T], c: [T; 3]) -> (T, usize) {
    let n = d.len();
    let (xs, ys, zs) = (&xs[..n], &ys[..n], &zs[..n]);
    for i in 0..n {
        let dd = sq3(xs[i] - c[0], ys[i] - c[1], zs[i] - c[2]);
        let di = d[i];
        d[i] = if dd < di { dd } else { di };
    }
    let mut m = d[0];
    let mut a = 0;
    for (i, &v) in d.iter().enumerate().skip(1) {
        if v > m {
            m = v;
            a = i;
        }
    }
    (m, a)
}

/// Exact farthest-point sampling, fast (bucket/kd-tree pruning, see the module docs).
/// Returns exactly the indices of [`farthest_point_sampling_naive`] for the same `T`.
///
/// # Shapes
/// `points` is `n × 3`; the result holds `k` indices into `points`, the first is `start`.
///
/// # Errors
/// [`FeatureError::Empty`] for an empty cloud, [`FeatureError::NonFinite`] for NaN/Inf,
/// [`FeatureError::TooManySamples`] when `k > n`, [`FeatureError::StartOutOfRange`] when
/// `start ≥ n`.
///
/// # Example
/// ```
/// use lasesom_features::fps::farthest_point_sampling;
/// let cloud = vec![[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, 0.0, 0.0]];
/// assert_eq!(farthest_point_sampling::<f64>(&cloud, 3, 0).unwrap(), vec![0, 2, 3]);
/// ```
pub fn farthest_point_sampling<T: FpsFloat>(points: &[Point], k: usize, start: usize) -> Result<Vec<usize>> {
    validate(points, k, start)?;
    FpsTree::<T>::new(points)?.sample(k, start)
}

/// Gathers `points[indices]` (e.g. the output of FPS) into a new shape.
///
/// # Errors
/// [`FeatureError::SizeMismatch`] when an index is out of range.
pub fn gather(points: &[Point], indices: &[usize]) -> Result<Vec<Point>> {
    indices
        .iter()
        .map(|&i| {
            points.get(i).copied().ok_or_else(|| FeatureError::SizeMismatch {
                what: format!("gather: index {i} into a cloud"),
                expected: points.len(),
                got: i,
            })
        })
        .collect()
}
