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
//! * [`farthest_point_sampling`]: a bucket FPS in the spirit of QuickFPS. The cloud is
//!   split by a balanced kd-tree (median of the widest axis) into buckets of at most
//!   48 points, each with its bounding box and its largest `d_i` (with the lowest index).
//!   When a point `p` is chosen, a bucket is skipped if the squared distance from `p` to
//!   its box is `≥` its largest `d_i`: then none of its `d_i` can decrease. The box
//!   distance is computed in `T` with the same rounded operations, and rounding is
//!   monotone, so the bound holds in floating point too: the skipped points would not
//!   have changed. The box test over all buckets, the bucket update and the final
//!   arg-max are vectorised (AVX2 when available, chosen at run time, no FMA, so the
//!   results are bit-identical to the portable code). Work per pick shrinks with the
//!   sampling radius. Single-threaded (the tree build splits in parallel only above
//!   250,000 points); [`FpsTree`] keeps the buckets for several `(k, start)` runs.
//!
//! When the cloud holds fewer distinct points than `k`, all remaining `d_i` become 0 and
//! the lowest index with `d_i = 0` is picked again (already-chosen indices repeat), as
//! in the reference loop.

use crate::error::{check_cloud, FeatureError, Result};
use lasesom_core::Point;
use std::ops::{Add, Mul, Sub};

/// Arithmetic type of FPS: `f32` or `f64`.
pub trait FpsFloat:
    Copy
    + PartialOrd
    + Send
    + Sync
    + 'static
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
{
    /// `+∞`.
    const INFINITY: Self;
    /// `0`.
    const ZERO: Self;
    /// Rounds an `f64` coordinate to this type (round to nearest, like numpy `astype`).
    fn from_f64(v: f64) -> Self;

    /// An integer with the same order as the (finite) value, for fast median selection.
    fn order_key(self) -> u64;

    /// Updates the distances of one leaf, `d_i ← min(d_i, ‖x_i − c‖²)`, and returns
    /// the largest `d_i` with its first position. The default is portable; `f32` and
    /// `f64` use AVX2 when the CPU has it (same operations, no FMA: identical results).
    #[inline(always)]
    fn update_leaf(
        xs: &[Self],
        ys: &[Self],
        zs: &[Self],
        d: &mut [Self],
        c: [Self; 3],
    ) -> (Self, usize) {
        update_leaf_portable(xs, ys, zs, d, c)
    }
}

impl FpsFloat for f32 {
    const INFINITY: Self = f32::INFINITY;
    const ZERO: Self = 0.0;
    #[inline(always)]
    fn from_f64(v: f64) -> Self {
        v as f32
    }
    #[inline(always)]
    fn order_key(self) -> u64 {
        let b = self.to_bits();
        (if b >> 31 == 1 { !b } else { b | (1 << 31) }) as u64
    }
    #[inline]
    fn update_leaf(
        xs: &[Self],
        ys: &[Self],
        zs: &[Self],
        d: &mut [Self],
        c: [Self; 3],
    ) -> (Self, usize) {
        #[cfg(target_arch = "x86_64")]
        if simd::has_avx2() {
            // SAFETY: AVX2 is available (checked above).
            return unsafe { simd::leaf_f32_avx2(xs, ys, zs, d, c) };
        }
        update_leaf_portable(xs, ys, zs, d, c)
    }
}

impl FpsFloat for f64 {
    const INFINITY: Self = f64::INFINITY;
    const ZERO: Self = 0.0;
    #[inline(always)]
    fn from_f64(v: f64) -> Self {
        v
    }
    #[inline(always)]
    fn order_key(self) -> u64 {
        let b = self.to_bits();
        if b >> 63 == 1 {
            !b
        } else {
            b | (1 << 63)
        }
    }
    #[inline]
    fn update_leaf(
        xs: &[Self],
        ys: &[Self],
        zs: &[Self],
        d: &mut [Self],
        c: [Self; 3],
    ) -> (Self, usize) {
        #[cfg(target_arch = "x86_64")]
        if simd::has_avx2() {
            // SAFETY: AVX2 is available (checked above).
            return unsafe { simd::leaf_f64_avx2(xs, ys, zs, d, c) };
        }
        update_leaf_portable(xs, ys, zs, d, c)
    }
}

#[cfg(target_arch = "x86_64")]
mod simd {
    use std::arch::x86_64::*;
    use std::sync::atomic::{AtomicU8, Ordering};

    static AVX2: AtomicU8 = AtomicU8::new(0); // 0 unknown, 1 no, 2 yes

    #[inline(always)]
    pub(super) fn has_avx2() -> bool {
        match AVX2.load(Ordering::Relaxed) {
            2 => true,
            1 => false,
            _ => {
                let yes = std::is_x86_feature_detected!("avx2");
                AVX2.store(if yes { 2 } else { 1 }, Ordering::Relaxed);
                yes
            }
        }
    }

    /// Forces the portable kernel (tests compare both paths).
    #[cfg(test)]
    pub(super) fn set_avx2(on: bool) {
        AVX2.store(
            if on && std::is_x86_feature_detected!("avx2") {
                2
            } else {
                1
            },
            Ordering::Relaxed,
        );
    }

    /// First position of the largest lane value (ties: lowest position).
    #[inline(always)]
    fn reduce<T: Copy + PartialOrd>(best: &[T], pos: &[i32]) -> (T, usize) {
        let mut m = best[0];
        let mut a = pos[0];
        for (&b, &p) in best.iter().zip(pos).skip(1) {
            if b > m || (b == m && p < a) {
                m = b;
                a = p;
            }
        }
        (m, a as usize)
    }

    /// # Safety
    /// AVX2 must be available; all slices must have the length of `d` (≥ 1).
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn leaf_f32_avx2(
        xs: &[f32],
        ys: &[f32],
        zs: &[f32],
        d: &mut [f32],
        c: [f32; 3],
    ) -> (f32, usize) {
        let n = d.len();
        assert!(xs.len() == n && ys.len() == n && zs.len() == n && n > 0);
        let body = n / 8 * 8;
        let (cx, cy, cz) = (
            _mm256_set1_ps(c[0]),
            _mm256_set1_ps(c[1]),
            _mm256_set1_ps(c[2]),
        );
        let mut best = _mm256_set1_ps(-1.0);
        let mut bpos = _mm256_set1_epi32(i32::MAX);
        let mut pos = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
        let eight = _mm256_set1_epi32(8);
        let mut o = 0;
        while o < body {
            // SAFETY: o + 8 <= n.
            let dx = _mm256_sub_ps(_mm256_loadu_ps(xs.as_ptr().add(o)), cx);
            let dy = _mm256_sub_ps(_mm256_loadu_ps(ys.as_ptr().add(o)), cy);
            let dz = _mm256_sub_ps(_mm256_loadu_ps(zs.as_ptr().add(o)), cz);
            let dd = _mm256_add_ps(
                _mm256_add_ps(_mm256_mul_ps(dx, dx), _mm256_mul_ps(dy, dy)),
                _mm256_mul_ps(dz, dz),
            );
            let old = _mm256_loadu_ps(d.as_ptr().add(o));
            // d = dd < old ? dd : old
            let nd = _mm256_blendv_ps(old, dd, _mm256_cmp_ps::<_CMP_LT_OQ>(dd, old));
            _mm256_storeu_ps(d.as_mut_ptr().add(o), nd);
            let gt = _mm256_cmp_ps::<_CMP_GT_OQ>(nd, best);
            best = _mm256_blendv_ps(best, nd, gt);
            bpos = _mm256_castps_si256(_mm256_blendv_ps(
                _mm256_castsi256_ps(bpos),
                _mm256_castsi256_ps(pos),
                gt,
            ));
            pos = _mm256_add_epi32(pos, eight);
            o += 8;
        }
        let mut bb = [0f32; 8];
        let mut bp = [0i32; 8];
        _mm256_storeu_ps(bb.as_mut_ptr(), best);
        _mm256_storeu_si256(bp.as_mut_ptr() as *mut __m256i, bpos);
        let (mut m, mut a) = if body > 0 {
            reduce(&bb, &bp)
        } else {
            (-1.0, usize::MAX)
        };
        for i in body..n {
            let (dx, dy, dz) = (xs[i] - c[0], ys[i] - c[1], zs[i] - c[2]);
            let dd = dx * dx + dy * dy + dz * dz;
            if dd < d[i] {
                d[i] = dd;
            }
            if d[i] > m {
                m = d[i];
                a = i;
            }
        }
        (m, a)
    }

    /// # Safety
    /// AVX2 must be available; all slices must have the length of `d` (≥ 1).
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn leaf_f64_avx2(
        xs: &[f64],
        ys: &[f64],
        zs: &[f64],
        d: &mut [f64],
        c: [f64; 3],
    ) -> (f64, usize) {
        let n = d.len();
        assert!(xs.len() == n && ys.len() == n && zs.len() == n && n > 0);
        let body = n / 4 * 4;
        let (cx, cy, cz) = (
            _mm256_set1_pd(c[0]),
            _mm256_set1_pd(c[1]),
            _mm256_set1_pd(c[2]),
        );
        let mut best = _mm256_set1_pd(-1.0);
        let mut bpos = _mm256_set1_pd(f64::MAX);
        let mut pos = _mm256_setr_pd(0.0, 1.0, 2.0, 3.0);
        let four = _mm256_set1_pd(4.0);
        let mut o = 0;
        while o < body {
            // SAFETY: o + 4 <= n.
            let dx = _mm256_sub_pd(_mm256_loadu_pd(xs.as_ptr().add(o)), cx);
            let dy = _mm256_sub_pd(_mm256_loadu_pd(ys.as_ptr().add(o)), cy);
            let dz = _mm256_sub_pd(_mm256_loadu_pd(zs.as_ptr().add(o)), cz);
            let dd = _mm256_add_pd(
                _mm256_add_pd(_mm256_mul_pd(dx, dx), _mm256_mul_pd(dy, dy)),
                _mm256_mul_pd(dz, dz),
            );
            let old = _mm256_loadu_pd(d.as_ptr().add(o));
            let nd = _mm256_blendv_pd(old, dd, _mm256_cmp_pd::<_CMP_LT_OQ>(dd, old));
            _mm256_storeu_pd(d.as_mut_ptr().add(o), nd);
            let gt = _mm256_cmp_pd::<_CMP_GT_OQ>(nd, best);
            best = _mm256_blendv_pd(best, nd, gt);
            bpos = _mm256_blendv_pd(bpos, pos, gt);
            pos = _mm256_add_pd(pos, four);
            o += 4;
        }
        let mut bb = [0f64; 4];
        let mut bpf = [0f64; 4];
        _mm256_storeu_pd(bb.as_mut_ptr(), best);
        _mm256_storeu_pd(bpf.as_mut_ptr(), bpos);
        let bp: [i32; 4] = [bpf[0] as i32, bpf[1] as i32, bpf[2] as i32, bpf[3] as i32];
        let (mut m, mut a) = if body > 0 {
            reduce(&bb, &bp)
        } else {
            (-1.0, usize::MAX)
        };
        for i in body..n {
            let (dx, dy, dz) = (xs[i] - c[0], ys[i] - c[1], zs[i] - c[2]);
            let dd = dx * dx + dy * dy + dz * dz;
            if dd < d[i] {
                d[i] = dd;
            }
            if d[i] > m {
                m = d[i];
                a = i;
            }
        }
        (m, a)
    }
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

/// Leaf size of the FPS kd-tree.
const LEAF: usize = 48;

#[derive(Clone, Copy)]
struct Node<T> {
    lo: [T; 3],
    hi: [T; 3],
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
    /// Leaf bounding boxes, structure of arrays.
    lo: [Vec<T>; 3],
    hi: [Vec<T>; 3],
    /// Leaf `j` holds permuted points `start[j] .. start[j + 1]`.
    start: Vec<u32>,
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
        Self::with_leaf_size(points, LEAF)
    }

    /// As [`FpsTree::new`] with leaves of at most `leaf` points (default 48; any size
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
        if n > u32::MAX as usize {
            return Err(FeatureError::SizeMismatch {
                what: "FPS cloud size (< 2^32)".into(),
                expected: u32::MAX as usize,
                got: n,
            });
        }
        let mut items: Vec<Item<T>> = points
            .iter()
            .enumerate()
            .map(|(i, p)| Item {
                c: [T::from_f64(p[0]), T::from_f64(p[1]), T::from_f64(p[2])],
                i: i as u32,
            })
            .collect();
        let mut depth = 0usize;
        while (n >> depth) > leaf {
            depth += 1;
        }
        split(&mut items, depth);
        let first_leaf = (1usize << depth) - 1;
        let n_nodes = 2 * first_leaf + 1;
        let dummy = Node {
            lo: [T::ZERO; 3],
            hi: [T::ZERO; 3],
            begin: 0,
            end: 0,
        };
        let mut nodes = vec![dummy; n_nodes];
        nodes[0].end = n as u32;
        for node in 0..first_leaf {
            let (b, e) = (nodes[node].begin, nodes[node].end);
            let mid = b + (e - b) / 2;
            nodes[2 * node + 1].begin = b;
            nodes[2 * node + 1].end = mid;
            nodes[2 * node + 2].begin = mid;
            nodes[2 * node + 2].end = e;
        }
        for node in (0..n_nodes).rev() {
            let (lo, hi) = if node >= first_leaf {
                bbox(&items[nodes[node].begin as usize..nodes[node].end as usize])
            } else {
                let (l, r) = (&nodes[2 * node + 1], &nodes[2 * node + 2]);
                let mut lo = l.lo;
                let mut hi = l.hi;
                for a in 0..3 {
                    if r.lo[a] < lo[a] {
                        lo[a] = r.lo[a];
                    }
                    if r.hi[a] > hi[a] {
                        hi[a] = r.hi[a];
                    }
                }
                (lo, hi)
            };
            nodes[node].lo = lo;
            nodes[node].hi = hi;
        }
        let xs = items.iter().map(|it| it.c[0]).collect();
        let ys = items.iter().map(|it| it.c[1]).collect();
        let zs = items.iter().map(|it| it.c[2]).collect();
        let perm: Vec<u32> = items.iter().map(|it| it.i).collect();
        let mut pos = vec![0u32; n];
        for (p, &i) in perm.iter().enumerate() {
            pos[i as usize] = p as u32;
        }
        let leaves = &nodes[first_leaf..];
        let lo = [0, 1, 2].map(|a| leaves.iter().map(|nd| nd.lo[a]).collect());
        let hi = [0, 1, 2].map(|a| leaves.iter().map(|nd| nd.hi[a]).collect());
        let mut start: Vec<u32> = leaves.iter().map(|nd| nd.begin).collect();
        start.push(n as u32);
        Ok(Self {
            xs,
            ys,
            zs,
            orig: perm,
            pos,
            lo,
            hi,
            start,
        })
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
        #[cfg(target_arch = "x86_64")]
        if simd::has_avx2() {
            // SAFETY: AVX2 is available (checked above).
            return Ok(unsafe { self.sample_avx2(k, start) });
        }
        Ok(self.sample_impl(k, start))
    }

    /// [`FpsTree::sample_impl`] compiled for AVX2 (the same operations, wider lanes).
    ///
    /// # Safety
    /// AVX2 must be available.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn sample_avx2(&self, k: usize, start: usize) -> Vec<usize> {
        self.sample_impl(k, start)
    }

    /// The sampling loop over the flat list of leaves (buckets): per pick, one
    /// vectorised pass tests every leaf box against its largest `d_i`, the candidate
    /// leaves are updated, and one pass finds the largest leaf maximum (lowest index).
    #[inline(always)]
    fn sample_impl(&self, k: usize, start: usize) -> Vec<usize> {
        let n = self.len();
        let nl = self.start.len() - 1;
        let mut d = vec![T::INFINITY; n];
        let mut maxd = vec![T::INFINITY; nl];
        let mut arg = vec![0u32; nl];
        let mut cand = vec![0u8; nl];
        let (lx, ly, lz) = (&self.lo[0][..nl], &self.lo[1][..nl], &self.lo[2][..nl]);
        let (hx, hy, hz) = (&self.hi[0][..nl], &self.hi[1][..nl], &self.hi[2][..nl]);
        let mut out = Vec::with_capacity(k);
        out.push(start);
        let mut last = start;
        for _ in 1..k {
            let p = self.pos[last] as usize;
            let c = [self.xs[p], self.ys[p], self.zs[p]];
            // squared distance from c to each leaf box (a lower bound, see module docs)
            for j in 0..nl {
                let gx = pos_part(lx[j] - c[0]) + pos_part(c[0] - hx[j]);
                let gy = pos_part(ly[j] - c[1]) + pos_part(c[1] - hy[j]);
                let gz = pos_part(lz[j] - c[2]) + pos_part(c[2] - hz[j]);
                cand[j] = (sq3(gx, gy, gz) < maxd[j]) as u8;
            }
            for j in 0..nl {
                if cand[j] != 0 {
                    let (b, e) = (self.start[j] as usize, self.start[j + 1] as usize);
                    let (m, a) = T::update_leaf(
                        &self.xs[b..e],
                        &self.ys[b..e],
                        &self.zs[b..e],
                        &mut d[b..e],
                        c,
                    );
                    maxd[j] = m;
                    arg[j] = self.orig[b + a];
                }
            }
            last = argmax_leaves(&maxd, &arg) as usize;
            out.push(last);
        }
        out
    }
}

/// `max(a, 0)` as a select (exact).
#[inline(always)]
fn pos_part<T: FpsFloat>(a: T) -> T {
    if a > T::ZERO {
        a
    } else {
        T::ZERO
    }
}

/// The original index of the largest leaf maximum, lowest index among ties.
#[inline(always)]
fn argmax_leaves<T: FpsFloat>(maxd: &[T], arg: &[u32]) -> u32 {
    const W: usize = 8;
    let mut lane = [maxd[0]; W];
    let body = maxd.len() / W * W;
    for ch in maxd[..body].chunks_exact(W) {
        for l in 0..W {
            lane[l] = if ch[l] > lane[l] { ch[l] } else { lane[l] };
        }
    }
    let mut g = lane[0];
    for &v in lane.iter().skip(1).chain(&maxd[body..]) {
        if v > g {
            g = v;
        }
    }
    let mut best = u32::MAX;
    for (&m, &a) in maxd.iter().zip(arg) {
        let cand = if m == g { a } else { u32::MAX };
        best = best.min(cand);
    }
    best
}

#[derive(Clone, Copy)]
struct Item<T> {
    c: [T; 3],
    i: u32,
}

/// Bounding box of a non-empty run of points.
fn bbox<T: FpsFloat>(items: &[Item<T>]) -> ([T; 3], [T; 3]) {
    let mut lo = items[0].c;
    let mut hi = items[0].c;
    for it in &items[1..] {
        for a in 0..3 {
            if it.c[a] < lo[a] {
                lo[a] = it.c[a];
            }
            if it.c[a] > hi[a] {
                hi[a] = it.c[a];
            }
        }
    }
    (lo, hi)
}

/// Recursive balanced split (halves along the widest axis of the bounding box), in
/// parallel for very large runs; leaves end sorted by original index.
fn split<T: FpsFloat>(items: &mut [Item<T>], depth: usize) {
    if depth == 0 {
        items.sort_unstable_by_key(|it| it.i);
        return;
    }
    let (lo, hi) = bbox(items);
    let mut axis = 0;
    let mut w = hi[0] - lo[0];
    for a in 1..3 {
        let wa = hi[a] - lo[a];
        if wa > w {
            w = wa;
            axis = a;
        }
    }
    let mid = items.len() / 2;
    items.select_nth_unstable_by_key(mid, |it| it.c[axis].order_key());
    let (l, r) = items.split_at_mut(mid);
    // threads only pay off for big clouds (on a shared 2-core box a join costs more
    // than it saves below a few hundred thousand points)
    if l.len() > 250_000 {
        rayon::join(|| split(l, depth - 1), || split(r, depth - 1));
    } else {
        split(l, depth - 1);
        split(r, depth - 1);
    }
}

/// Updates the distances of one leaf and returns (max, position of its first occurrence).
#[inline(always)]
fn update_leaf_portable<T: FpsFloat>(
    xs: &[T],
    ys: &[T],
    zs: &[T],
    d: &mut [T],
    c: [T; 3],
) -> (T, usize) {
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
pub fn farthest_point_sampling<T: FpsFloat>(
    points: &[Point],
    k: usize,
    start: usize,
) -> Result<Vec<usize>> {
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
            points
                .get(i)
                .copied()
                .ok_or_else(|| FeatureError::SizeMismatch {
                    what: format!("gather: index {i} into a cloud"),
                    expected: points.len(),
                    got: i,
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
    fn simd_and_portable_kernels_agree_on_tie_heavy_clouds() {
        let pts = cloud(5000);
        let want32 = farthest_point_sampling_naive::<f32>(&pts, 900, 3).unwrap();
        let want64 = farthest_point_sampling_naive::<f64>(&pts, 900, 3).unwrap();
        for avx2 in [false, true] {
            #[cfg(target_arch = "x86_64")]
            simd::set_avx2(avx2);
            for leaf in [1usize, 5, 48, 200] {
                assert_eq!(
                    FpsTree::<f32>::with_leaf_size(&pts, leaf)
                        .unwrap()
                        .sample(900, 3)
                        .unwrap(),
                    want32,
                    "f32 avx2={avx2} leaf={leaf}"
                );
                assert_eq!(
                    FpsTree::<f64>::with_leaf_size(&pts, leaf)
                        .unwrap()
                        .sample(900, 3)
                        .unwrap(),
                    want64,
                    "f64 avx2={avx2} leaf={leaf}"
                );
            }
        }
        #[cfg(target_arch = "x86_64")]
        simd::set_avx2(true);
        assert!(FpsTree::<f32>::with_leaf_size(&pts, 0).is_err());
    }
}

#[cfg(test)]
mod key_tests {
    use super::FpsFloat;

    #[test]
    fn order_keys_follow_float_order() {
        let v = [-3.5f64, -1e-300, -0.0, 0.0, 1e-300, 2.0, 7.25];
        for w in v.windows(2) {
            assert!(w[0].order_key() <= w[1].order_key(), "{w:?}");
            assert!(
                (w[0] as f32).order_key() <= (w[1] as f32).order_key(),
                "{w:?}"
            );
        }
        assert!((-1.0f32).order_key() < 1.0f32.order_key());
    }
}
