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
//! * [`farthest_point_sampling`] / [`FpsTree`]: a bucket FPS in the spirit of QuickFPS.
//!   The cloud is split kd-tree fashion (widest axis, at a sampled median, by stable
//!   partitions, so every bucket keeps its points in index order) into buckets
//!   (leaves) of at most 128 points, each with its bounding box and its largest `d_i`;
//!   16 consecutive leaves form a group with the union box and the largest leaf
//!   maximum. When a point `p` is chosen, a group and then a leaf is skipped if the
//!   squared distance from `p` to its box is `≥` its largest `d_i`: then none of its
//!   `d_i` can decrease. The box distance is computed in `T` with the same rounded
//!   operations, and rounding is monotone, so the bound holds in floating point too:
//!   the skipped points would not have changed. The next pick is the lowest index
//!   holding the largest maximum (groups, then leaves, then one leaf's points). Work
//!   per pick shrinks with the sampling radius.
//!
//! The box tests and the distance updates are one `pulp` source, run at the SIMD level
//! of `lasesom_kernels::simd` (AVX-512, AVX2, NEON or scalar; the `LASESOM_SIMD` cap
//! applies): lanes compute the same rounded operations without FMA, so every level
//! returns the same indices. Leaves are padded to 64 bytes (padding slots hold
//! `d = −∞`), so the updates have no scalar tails. Single-threaded (the build splits
//! in parallel only above 250,000 points); [`FpsTree`] keeps the buckets for several
//! `(k, start)` runs.
//!
//! When the cloud holds fewer distinct points than `k`, all remaining `d_i` become 0 and
//! the lowest index with `d_i = 0` is picked again (already-chosen indices repeat), as
//! in the reference loop.
//!
//! Speed against `fpsample`'s bucket kd-line sampler: `docs/benchmarks.md`.

use crate::error::{check_cloud, FeatureError, Result};
use kernel::Lanes;
use lasesom_core::{CoreError, Point};
use lasesom_kernels::simd::{self, SimdLevel};
use pulp::Simd;
use std::ops::{Add, Mul, Sub};

/// Arithmetic type of FPS: `f32` or `f64` (sealed: the vector kernels are
/// implemented for these two).
pub trait FpsFloat:
    Copy
    + PartialOrd
    + Send
    + Sync
    + 'static
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Lanes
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

/// The vector kernels of FPS, one `pulp` source per float type.
mod kernel {
    use pulp::Simd;

    /// Structure-of-arrays box bounds: `[x, y, z]` slices.
    pub type Axes<'a, T> = [&'a [T]; 3];

    /// The SIMD kernels of one float type (a sealed supertrait of
    /// [`FpsFloat`](super::FpsFloat)).
    pub trait Lanes: Sized + Copy + PartialOrd + 'static {
        /// Leaves are padded to a multiple of this many slots (64 bytes, a multiple
        /// of every level's lane count).
        const PAD: usize;
        /// `−∞` (the distance of padding slots).
        const NEG_INFINITY: Self;

        /// `d_i ← min(d_i, ‖x_i − c‖²)` over one leaf; returns the largest `d_i`.
        ///
        /// # Shapes
        /// Every slice of `xyz` (the `[x, y, z]` coordinates) has at least
        /// `d.len()` entries.
        fn update<S: Simd>(s: S, xyz: Axes<Self>, d: &mut [Self], c: [Self; 3]) -> Self;

        /// Squared distance from `c` to each box `lo[j]..hi[j]`, into `out[j]`.
        ///
        /// # Shapes
        /// Every slice of `lo` and `hi` has at least `out.len()` entries.
        fn box_dist<S: Simd>(s: S, lo: Axes<Self>, hi: Axes<Self>, c: [Self; 3], out: &mut [Self]);
    }

    macro_rules! lanes {
        ($t:ty, $pad:expr, $splat:ident, $sub:ident, $mul:ident, $add:ident, $min:ident,
         $max:ident, $rmax:ident, $simd:ident, $msimd:ident) => {
                impl Lanes for $t {
                    const PAD: usize = $pad;
                    const NEG_INFINITY: Self = <$t>::NEG_INFINITY;

                    #[inline(always)]
                    fn update<S: Simd>(
                        s: S,
                        xyz: super::kernel::Axes<$t>,
                        d: &mut [$t],
                        c: [$t; 3],
                    ) -> $t {
                        let [x, y, z] = xyz;
                        let n = d.len();
                        let (xv, xt) = S::$simd(&x[..n]);
                        let (yv, yt) = S::$simd(&y[..n]);
                        let (zv, zt) = S::$simd(&z[..n]);
                        let (dv, dt) = S::$msimd(d);
                        let cx = s.$splat(c[0]);
                        let cy = s.$splat(c[1]);
                        let cz = s.$splat(c[2]);
                        let mut m = s.$splat(<$t>::NEG_INFINITY);
                        for (((&xi, &yi), &zi), di) in xv.iter().zip(yv).zip(zv).zip(dv) {
                            let dx = s.$sub(xi, cx);
                            let dy = s.$sub(yi, cy);
                            let dz = s.$sub(zi, cz);
                            let e = s.$add(
                                s.$add(s.$mul(dx, dx), s.$mul(dy, dy)),
                                s.$mul(dz, dz),
                            );
                            *di = s.$min(*di, e);
                            m = s.$max(m, *di);
                        }
                        let mut mx = s.$rmax(m);
                        for (((&xi, &yi), &zi), di) in xt.iter().zip(yt).zip(zt).zip(dt) {
                            let e = super::sq3(xi - c[0], yi - c[1], zi - c[2]);
                            if e < *di {
                                *di = e;
                            }
                            if *di > mx {
                                mx = *di;
                            }
                        }
                        mx
                    }

                    #[inline(always)]
                    fn box_dist<S: Simd>(
                        s: S,
                        lo: super::kernel::Axes<$t>,
                        hi: super::kernel::Axes<$t>,
                        c: [$t; 3],
                        out: &mut [$t],
                    ) {
                        let n = out.len();
                        let zero = s.$splat(0.0);
                        let cv = c.map(|ci| s.$splat(ci));
                        let gap = |l, h, ci| {
                            s.$add(
                                s.$max(s.$sub(l, ci), zero),
                                s.$max(s.$sub(ci, h), zero),
                            )
                        };
                        let lv = lo.map(|a| S::$simd(&a[..n]));
                        let hv = hi.map(|a| S::$simd(&a[..n]));
                        let (ov, ot) = S::$msimd(out);
                        for (j, o) in ov.iter_mut().enumerate() {
                            let gx = gap(lv[0].0[j], hv[0].0[j], cv[0]);
                            let gy = gap(lv[1].0[j], hv[1].0[j], cv[1]);
                            let gz = gap(lv[2].0[j], hv[2].0[j], cv[2]);
                            *o = s.$add(
                                s.$add(s.$mul(gx, gx), s.$mul(gy, gy)),
                                s.$mul(gz, gz),
                            );
                        }
                        let pos = |a: $t| if a > 0.0 { a } else { 0.0 };
                        for (j, o) in ot.iter_mut().enumerate() {
                            let g = |a: usize| {
                                pos(lv[a].1[j] - c[a]) + pos(c[a] - hv[a].1[j])
                            };
                            *o = super::sq3(g(0), g(1), g(2));
                        }
                    }
                }
        };
    }
    lanes!(
        f32,
        16,
        splat_f32s,
        sub_f32s,
        mul_f32s,
        add_f32s,
        min_f32s,
        max_f32s,
        reduce_max_f32s,
        as_simd_f32s,
        as_mut_simd_f32s
    );
    lanes!(
        f64,
        8,
        splat_f64s,
        sub_f64s,
        mul_f64s,
        add_f64s,
        min_f64s,
        max_f64s,
        reduce_max_f64s,
        as_simd_f64s,
        as_mut_simd_f64s
    );
}

#[inline(always)]
fn sq3<T: FpsFloat>(dx: T, dy: T, dz: T) -> T {
    dx * dx + dy * dy + dz * dz
}

fn validate(points: &[Point], k: usize, start: usize) -> Result<()> {
    check_cloud("farthest-point sampling cloud", points)?;
    if k > points.len() {
        return Err(FeatureError::TooManySamples {
            requested: k,
            available: points.len(),
        });
    }
    if start >= points.len() {
        return Err(FeatureError::StartOutOfRange {
            start,
            len: points.len(),
        });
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
pub fn farthest_point_sampling_naive<T: FpsFloat>(
    points: &[Point],
    k: usize,
    start: usize,
) -> Result<Vec<usize>> {
    validate(points, k, start)?;
    if k == 0 {
        return Ok(Vec::new());
    }
    let pts: Vec<[T; 3]> = points
        .iter()
        .map(|p| [T::from_f64(p[0]), T::from_f64(p[1]), T::from_f64(p[2])])
        .collect();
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

/// Default leaf size of the FPS kd-tree.
const LEAF: usize = 128;
/// Leaves per group (the first level of the box test); a multiple of every level's
/// `f32` lane count.
const GROUP: usize = 16;
/// Runs above this many points are split on two threads.
const PAR_MIN: usize = 250_000;
/// Points sampled per split to choose its axis and median.
const SAMPLE: usize = 31;

/// A leaf of the build: `begin..end` of the buffer it ended in (`.2`: the scratch
/// one), stored in reverse index order when `.3`.
type Run = (usize, usize, bool, bool);

/// Box bounds in structure of arrays: `[x, y, z]`.
type Soa<T> = [Vec<T>; 3];

/// A reusable bucket/kd-tree FPS sampler for one cloud.
///
/// Building the tree costs `O(n log n)`; [`FpsTree::sample`] can then be called for
/// several `(k, start)` pairs on the same cloud.
pub struct FpsTree<T: FpsFloat> {
    /// Coordinates per slot, leaf after leaf, each leaf padded to `T::PAD` slots.
    x: Vec<T>,
    y: Vec<T>,
    z: Vec<T>,
    /// Original index of each slot (ascending within a leaf; `u32::MAX`: padding).
    orig: Vec<u32>,
    /// Number of points.
    n: usize,
    /// Leaf `j` holds slots `first[j]..first[j + 1]`; the leaves are padded to a
    /// multiple of [`GROUP`] with empty ones.
    first: Vec<u32>,
    /// Leaf boxes.
    leaf_lo: Soa<T>,
    leaf_hi: Soa<T>,
    /// Initial leaf maxima: `+∞`, `−∞` for the empty padding leaves.
    leaf_max0: Vec<T>,
    /// Group boxes: group `g` covers leaves `g·GROUP .. (g+1)·GROUP`.
    group_lo: Soa<T>,
    group_hi: Soa<T>,
}

impl<T: FpsFloat> FpsTree<T> {
    /// Builds the tree over `points` (rounded to `T`).
    ///
    /// # Shapes
    /// `points` is `n × 3`.
    ///
    /// # Errors
    /// [`FeatureError::Empty`] for an empty cloud, [`FeatureError::NonFinite`] for NaN/Inf,
    /// [`CoreError::Dim`] for clouds of `2³² − 1` points or more.
    pub fn new(points: &[Point]) -> Result<Self> {
        Self::with_leaf_size(points, LEAF)
    }

    /// As [`FpsTree::new`] with leaves of at most `leaf` points (default 128; any size
    /// gives the same samples, only the speed changes).
    ///
    /// # Errors
    /// As [`FpsTree::new`]; [`FeatureError::InvalidConfig`] for `leaf = 0`.
    pub fn with_leaf_size(points: &[Point], leaf: usize) -> Result<Self> {
        if leaf == 0 {
            return Err(FeatureError::InvalidConfig(
                "FPS leaf size must be ≥ 1".into(),
            ));
        }
        check_cloud("farthest-point sampling cloud", points)?;
        let n = points.len();
        if n >= u32::MAX as usize {
            return Err(CoreError::Dim {
                what: "FPS cloud size (< 2^32 - 1)".into(),
                expected: u32::MAX as usize - 1,
                got: n,
            }
            .into());
        }
        // the build permutes indices only (few fresh pages: on a shared box page
        // faults cost more than the arithmetic)
        let mut idx: Vec<u32> = (0..n as u32).collect();
        let mut scratch = vec![0u32; n];
        let mut runs = Vec::with_capacity(2 * n / leaf + 1);
        let top = Node {
            base: 0,
            swapped: false,
            reversed: false,
        };
        split(points, &mut idx, &mut scratch, top, leaf, &mut runs);
        Ok(Self::assemble(points, &idx, &scratch, &runs))
    }

    /// Lays the leaves out in padded slots and computes the leaf and group boxes.
    fn assemble(points: &[Point], idx: &[u32], scratch: &[u32], runs: &[Run]) -> Self {
        let n_leaves = runs.len().div_ceil(GROUP) * GROUP;
        let slots: usize = runs
            .iter()
            .map(|r| (r.1 - r.0).div_ceil(T::PAD) * T::PAD)
            .sum();
        let mut t = Self {
            x: vec![T::ZERO; slots],
            y: vec![T::ZERO; slots],
            z: vec![T::ZERO; slots],
            orig: vec![u32::MAX; slots],
            n: points.len(),
            first: Vec::with_capacity(n_leaves + 1),
            leaf_lo: std::array::from_fn(|_| vec![T::ZERO; n_leaves]),
            leaf_hi: std::array::from_fn(|_| vec![T::ZERO; n_leaves]),
            leaf_max0: vec![T::NEG_INFINITY; n_leaves],
            group_lo: std::array::from_fn(|_| Vec::with_capacity(n_leaves / GROUP)),
            group_hi: std::array::from_fn(|_| Vec::with_capacity(n_leaves / GROUP)),
        };
        let mut at = 0usize;
        for (j, &(b, e, in_scratch, reversed)) in runs.iter().enumerate() {
            let run = if in_scratch {
                &scratch[b..e]
            } else {
                &idx[b..e]
            };
            t.first.push(at as u32);
            let mut lo = [T::INFINITY; 3];
            let mut hi = [T::NEG_INFINITY; 3];
            for (q, &i) in run.iter().enumerate() {
                let q = at + if reversed { run.len() - 1 - q } else { q };
                let p = points[i as usize].map(T::from_f64);
                (t.x[q], t.y[q], t.z[q]) = (p[0], p[1], p[2]);
                for a in 0..3 {
                    lo[a] = min_t(lo[a], p[a]);
                    hi[a] = max_t(hi[a], p[a]);
                }
                t.orig[q] = i;
            }
            for a in 0..3 {
                t.leaf_lo[a][j] = lo[a];
                t.leaf_hi[a][j] = hi[a];
            }
            t.leaf_max0[j] = T::INFINITY;
            at += run.len().div_ceil(T::PAD) * T::PAD;
        }
        t.first.resize(n_leaves + 1, at as u32);
        for g in (0..runs.len()).step_by(GROUP) {
            let real = g..(g + GROUP).min(runs.len());
            for a in 0..3 {
                let lo = t.leaf_lo[a][real.clone()].iter().copied().reduce(min_t);
                let hi = t.leaf_hi[a][real.clone()].iter().copied().reduce(max_t);
                t.group_lo[a].push(lo.expect("a group has a real leaf"));
                t.group_hi[a].push(hi.expect("a group has a real leaf"));
            }
        }
        t
    }

    /// Number of points in the cloud.
    pub fn len(&self) -> usize {
        self.n
    }

    /// Always false (an empty cloud is rejected by [`FpsTree::new`]).
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// Exact FPS of `k` points from `start`; identical to [`farthest_point_sampling_naive`].
    ///
    /// # Shapes
    /// Returns `k` indices into the cloud, the first is `start`.
    ///
    /// # Errors
    /// [`FeatureError::TooManySamples`] when `k > n`, [`FeatureError::StartOutOfRange`]
    /// when `start ≥ n`.
    pub fn sample(&self, k: usize, start: usize) -> Result<Vec<usize>> {
        self.sample_at(simd::active_level(), k, start)
    }

    /// [`FpsTree::sample`] at a given SIMD level (the tests run every level).
    pub(crate) fn sample_at(&self, level: SimdLevel, k: usize, start: usize) -> Result<Vec<usize>> {
        let n = self.len();
        if k > n {
            return Err(FeatureError::TooManySamples {
                requested: k,
                available: n,
            });
        }
        if start >= n {
            return Err(FeatureError::StartOutOfRange { start, len: n });
        }
        if k == 0 {
            return Ok(Vec::new());
        }
        Ok(simd::dispatch_at(
            level,
            SampleOp {
                tree: self,
                k,
                start,
            },
        ))
    }

    /// The sampling loop (see the module docs), compiled for `S`.
    #[inline(always)]
    fn run<S: Simd>(&self, s: S, k: usize, start: usize) -> Vec<usize> {
        let n_groups = self.group_lo[0].len();
        let mut st = State {
            d: self
                .orig
                .iter()
                .map(|&o| {
                    if o == u32::MAX {
                        T::NEG_INFINITY
                    } else {
                        T::INFINITY
                    }
                })
                .collect(),
            leaf_max: self.leaf_max0.clone(),
            group_max: vec![T::INFINITY; n_groups],
        };
        let mut gdist = vec![T::ZERO; n_groups];
        let mut ldist = [T::ZERO; GROUP];
        let mut out = Vec::with_capacity(k);
        out.push(start);
        let mut p = self.slot_of(start);
        for _ in 1..k {
            let c = [self.x[p], self.y[p], self.z[p]];
            T::box_dist(s, refs(&self.group_lo), refs(&self.group_hi), c, &mut gdist);
            for (g, &gd) in gdist.iter().enumerate() {
                if gd < st.group_max[g] {
                    self.update_group(s, g, c, &mut st, &mut ldist);
                }
            }
            p = self.argmax(&st);
            out.push(self.orig[p] as usize);
        }
        out
    }

    /// The slot of original index `i` (a scan: cheaper than a table's fresh pages).
    fn slot_of(&self, i: usize) -> usize {
        let i = i as u32;
        self.orig
            .iter()
            .position(|&o| o == i)
            .expect("every index has a slot")
    }

    /// Updates the leaves of group `g` whose box is closer to `c` than their maximum.
    #[inline(always)]
    fn update_group<S: Simd>(
        &self,
        s: S,
        g: usize,
        c: [T; 3],
        st: &mut State<T>,
        ldist: &mut [T; GROUP],
    ) {
        let r = g * GROUP..(g + 1) * GROUP;
        let lo = refs(&self.leaf_lo).map(|a| &a[r.clone()]);
        let hi = refs(&self.leaf_hi).map(|a| &a[r.clone()]);
        T::box_dist(s, lo, hi, c, ldist);
        for (q, &ld) in ldist.iter().enumerate() {
            let j = r.start + q;
            if ld < st.leaf_max[j] {
                let (b, e) = (self.first[j] as usize, self.first[j + 1] as usize);
                let xyz = [&self.x[b..e], &self.y[b..e], &self.z[b..e]];
                st.leaf_max[j] = T::update(s, xyz, &mut st.d[b..e], c);
            }
        }
        st.group_max[g] = st.leaf_max[r]
            .iter()
            .copied()
            .reduce(max_t)
            .expect("GROUP > 0");
    }

    /// The slot of the largest `d`, lowest original index among ties.
    #[inline(always)]
    fn argmax(&self, st: &State<T>) -> usize {
        let top = st
            .group_max
            .iter()
            .copied()
            .reduce(max_t)
            .expect("a tree has a group");
        let mut best = (u32::MAX, 0usize);
        for (g, _) in st.group_max.iter().enumerate().filter(|e| *e.1 == top) {
            for j in g * GROUP..(g + 1) * GROUP {
                if st.leaf_max[j] == top {
                    let (b, e) = (self.first[j] as usize, self.first[j + 1] as usize);
                    let q = st.d[b..e].iter().position(|&v| v == top);
                    let q = b + q.expect("a leaf holds its maximum");
                    if self.orig[q] < best.0 {
                        best = (self.orig[q], q);
                    }
                }
            }
        }
        best.1
    }
}

/// The mutable state of one sampling run.
struct State<T> {
    /// `d` per slot.
    d: Vec<T>,
    /// Largest `d` per leaf.
    leaf_max: Vec<T>,
    /// Largest leaf maximum per group.
    group_max: Vec<T>,
}

/// [`FpsTree::run`] as a `pulp` operation.
struct SampleOp<'a, T: FpsFloat> {
    tree: &'a FpsTree<T>,
    k: usize,
    start: usize,
}

impl<T: FpsFloat> pulp::WithSimd for SampleOp<'_, T> {
    type Output = Vec<usize>;
    #[inline(always)]
    fn with_simd<S: Simd>(self, s: S) -> Vec<usize> {
        self.tree.run(s, self.k, self.start)
    }
}

fn refs<T>(a: &Soa<T>) -> [&[T]; 3] {
    [&a[0], &a[1], &a[2]]
}

#[inline(always)]
fn min_t<T: FpsFloat>(a: T, b: T) -> T {
    if b < a {
        b
    } else {
        a
    }
}

#[inline(always)]
fn max_t<T: FpsFloat>(a: T, b: T) -> T {
    if b > a {
        b
    } else {
        a
    }
}

/// Where a run of the build lies: its first point's position, the buffer it is in
/// (`swapped`: the scratch one) and its order (`reversed`: descending indices).
#[derive(Clone, Copy)]
struct Node {
    base: usize,
    swapped: bool,
    reversed: bool,
}

/// Splits `src` (indices `at.base..` of the build into `p`) into leaves of at most
/// `leaf` points, ping-ponging with `dst`; appends the leaves in tree order to `out`.
/// Stable partitions keep every leaf in index order (or its reverse, see [`Node`]).
fn split(p: &[Point], src: &mut [u32], dst: &mut [u32], at: Node, leaf: usize, out: &mut Vec<Run>) {
    let n = src.len();
    if n <= leaf {
        out.push((at.base, at.base + n, at.swapped, at.reversed));
        return;
    }
    let (nl, [rev_left, rev_right]) = partition(p, src, dst, at.reversed);
    let (sl, sr) = src.split_at_mut(nl);
    let (dl, dr) = dst.split_at_mut(nl);
    let left = Node {
        base: at.base,
        swapped: !at.swapped,
        reversed: rev_left,
    };
    let right = Node {
        base: at.base + nl,
        swapped: !at.swapped,
        reversed: rev_right,
    };
    if n > PAR_MIN {
        let (mut a, mut b) = (Vec::new(), Vec::new());
        rayon::join(
            || split(p, dl, sl, left, leaf, &mut a),
            || split(p, dr, sr, right, leaf, &mut b),
        );
        out.extend(a);
        out.extend(b);
    } else {
        split(p, dl, sl, left, leaf, out);
        split(p, dr, sr, right, leaf, out);
    }
}

/// Stable partition of `src` (in descending index order when `reversed`) into `dst`
/// along the widest axis of a sample, at the sample's median: the left part goes to
/// the front in index order, the right part to the back from the end (so it reads in
/// reverse index order). Returns the size of the left part (both parts non-empty) and
/// whether each part is reversed (a run of equal coordinates is halved as it is).
fn partition(p: &[Point], src: &[u32], dst: &mut [u32], reversed: bool) -> (usize, [bool; 2]) {
    let n = src.len();
    let (axis, pivot) = sample_pivot(p, src);
    for inclusive in [true, false] {
        let (mut l, mut r) = (0usize, n);
        let mut put = |&i: &u32| {
            let v = p[i as usize][axis];
            let left = (v < pivot) | (inclusive & (v == pivot));
            r -= !left as usize;
            dst[if left { l } else { r }] = i;
            l += left as usize;
        };
        if reversed {
            src.iter().rev().for_each(&mut put);
        } else {
            src.iter().for_each(&mut put);
        }
        if l > 0 && l < n {
            return (l, [false, true]);
        }
        if l == 0 {
            break; // nothing at or below the pivot (impossible: it is one of them)
        }
    }
    dst.copy_from_slice(src);
    (n / 2, [reversed; 2])
}

/// The widest axis of a strided sample of the run and the sample's median on it.
fn sample_pivot(p: &[Point], src: &[u32]) -> (usize, f64) {
    let n = src.len();
    let m = SAMPLE.min(n);
    let step = n / m;
    let mut pick = [[0f64; 3]; SAMPLE];
    for (q, c) in pick[..m].iter_mut().enumerate() {
        *c = p[src[q * step + step / 2] as usize];
    }
    let pick = &mut pick[..m];
    let mut lo = pick[0];
    let mut hi = pick[0];
    for c in pick.iter() {
        for a in 0..3 {
            lo[a] = lo[a].min(c[a]);
            hi[a] = hi[a].max(c[a]);
        }
    }
    let mut axis = 0;
    for a in 1..3 {
        if hi[a] - lo[a] > hi[axis] - lo[axis] {
            axis = a;
        }
    }
    let (_, med, _) = pick.select_nth_unstable_by(m / 2, |a, b| a[axis].total_cmp(&b[axis]));
    (axis, med[axis])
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
pub fn farthest_point_sampling<T: FpsFloat>(
    points: &[Point],
    k: usize,
    start: usize,
) -> Result<Vec<usize>> {
    FpsTree::<T>::new(points)?.sample(k, start)
}

/// Gathers `points[indices]` (e.g. the output of FPS) into a new shape.
///
/// # Errors
/// [`CoreError::Dim`] when an index is out of range.
pub fn gather(points: &[Point], indices: &[usize]) -> Result<Vec<Point>> {
    indices
        .iter()
        .map(|&i| {
            points.get(i).copied().ok_or_else(|| {
                CoreError::dim(format!("gather: index {i} into a cloud"), points.len(), i).into()
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cloud(n: usize) -> Vec<Point> {
        let mut x = 0.377_f64;
        let mut next = || {
            x = (x * 5.3 + 0.17).fract();
            (x * 64.0).floor() / 64.0 // coarse grid: many exact distance ties
        };
        (0..n).map(|_| [next(), next(), next()]).collect()
    }

    #[test]
    fn every_simd_level_and_leaf_size_equals_the_naive_loop_on_tie_heavy_clouds() {
        let pts = cloud(5000);
        let want32 = farthest_point_sampling_naive::<f32>(&pts, 900, 3).unwrap();
        let want64 = farthest_point_sampling_naive::<f64>(&pts, 900, 3).unwrap();
        for level in simd::available_levels() {
            for leaf in [1usize, 5, 48, 64, 200, 5000] {
                let t32 = FpsTree::<f32>::with_leaf_size(&pts, leaf).unwrap();
                let t64 = FpsTree::<f64>::with_leaf_size(&pts, leaf).unwrap();
                let what = format!("level {level} leaf {leaf}");
                assert_eq!(t32.sample_at(level, 900, 3).unwrap(), want32, "f32 {what}");
                assert_eq!(t64.sample_at(level, 900, 3).unwrap(), want64, "f64 {what}");
            }
        }
        assert!(FpsTree::<f32>::with_leaf_size(&pts, 0).is_err());
    }

    #[test]
    fn leaves_keep_index_order_and_cover_the_cloud_once() {
        // duplicates and a flat axis exercise the fallback splits
        let mut pts = cloud(3000);
        for p in pts.iter_mut().step_by(3) {
            *p = [0.5, 0.5, 0.0];
        }
        let t = FpsTree::<f64>::with_leaf_size(&pts, 7).unwrap();
        let mut seen = vec![false; pts.len()];
        for j in 0..t.first.len() - 1 {
            let (b, e) = (t.first[j] as usize, t.first[j + 1] as usize);
            assert_eq!((e - b) % <f64 as Lanes>::PAD, 0, "leaf {j} padded");
            let real: Vec<u32> = t.orig[b..e]
                .iter()
                .copied()
                .filter(|&i| i != u32::MAX)
                .collect();
            assert!(real.len() <= 7, "leaf {j} size");
            assert!(
                real.windows(2).all(|w| w[0] < w[1]),
                "leaf {j} in index order"
            );
            for &i in &real {
                assert!(!seen[i as usize]);
                seen[i as usize] = true;
                let q = t.slot_of(i as usize);
                assert_eq!([t.x[q], t.y[q], t.z[q]], pts[i as usize]);
                for (a, &v) in pts[i as usize].iter().enumerate() {
                    assert!(t.leaf_lo[a][j] <= v && v <= t.leaf_hi[a][j]);
                }
            }
        }
        assert!(seen.iter().all(|&s| s));
        for level in simd::available_levels() {
            assert_eq!(
                t.sample_at(level, 1500, 1).unwrap(),
                farthest_point_sampling_naive::<f64>(&pts, 1500, 1).unwrap(),
                "level {level}"
            );
        }
    }
}
