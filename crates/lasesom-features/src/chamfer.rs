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
    fn new(
        reduction: Reduction,
        a_to_b: Vec<usize>,
        b_to_a: Vec<usize>,
        sum_a: f64,
        sum_b: f64,
    ) -> Self {
        let value = match reduction {
            Reduction::Sum => sum_a + sum_b,
            Reduction::Mean => sum_a / a_to_b.len() as f64 + sum_b / b_to_a.len() as f64,
        };
        Self {
            value,
            sum_a_to_b: sum_a,
            sum_b_to_a: sum_b,
            a_to_b,
            b_to_a,
        }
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

fn chamfer_unchecked(
    a: &[Point],
    b: &[Point],
    opts: ChamferOptions,
    parallel: bool,
) -> ChamferResult {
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
        return Err(FeatureError::SizeMismatch {
            what: "chamfer_batch: number of clouds in B vs A".into(),
            expected: a.len(),
            got: b.len(),
        });
    }
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        check_cloud(&format!("chamfer_batch: cloud A[{i}]"), x)?;
        check_cloud(&format!("chamfer_batch: cloud B[{i}]"), y)?;
    }
    // a single pair parallelises inside; many pairs parallelise over pairs
    let inner = a.len() < 2;
    Ok(a.par_iter()
        .zip(b.par_iter())
        .map(|(x, y)| chamfer_unchecked(x, y, opts, inner))
        .collect())
}

/// Columns of `B` held in cache at once by the brute force.
const TILE: usize = 2048;

struct Soa {
    x: Vec<f64>,
    y: Vec<f64>,
    z: Vec<f64>,
}

impl Soa {
    fn new(p: &[Point]) -> Self {
        Self {
            x: p.iter().map(|q| q[0]).collect(),
            y: p.iter().map(|q| q[1]).collect(),
            z: p.iter().map(|q| q[2]).collect(),
        }
    }
}

/// One row (point `a`) against a tile of `B`: updates the column minima in place and
/// returns the row minimum within the tile (value, index within tile). Portable
/// version; the SIMD versions below compute bit-identical distances (no FMA).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn row_tile(
    ax: f64,
    ay: f64,
    az: f64,
    ai: f64,
    bx: &[f64],
    by: &[f64],
    bz: &[f64],
    cbest: &mut [f64],
    cidx: &mut [f64],
) -> (f64, usize) {
    tail(
        0,
        f64::INFINITY,
        usize::MAX,
        ax,
        ay,
        az,
        ai,
        bx,
        by,
        bz,
        cbest,
        cidx,
    )
}

/// Reduces per-lane (best, index) pairs: smallest value, ties to the lowest index.
#[inline(always)]
fn reduce_lanes(best: &[f64], bidx: &[f64]) -> (f64, usize) {
    let mut rb = f64::INFINITY;
    let mut ri = usize::MAX;
    for (&b, &i) in best.iter().zip(bidx) {
        let j = i as usize;
        if b < rb || (b == rb && j < ri) {
            rb = b;
            ri = j;
        }
    }
    (rb, ri)
}

/// Scalar tail of the SIMD kernels (from `start`), merged into the row result.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn tail(
    start: usize,
    mut rb: f64,
    mut ri: usize,
    ax: f64,
    ay: f64,
    az: f64,
    ai: f64,
    bx: &[f64],
    by: &[f64],
    bz: &[f64],
    cbest: &mut [f64],
    cidx: &mut [f64],
) -> (f64, usize) {
    for j in start..bx.len() {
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

/// AVX2 version of [`row_tile`]: 4 lanes.
///
/// # Safety
/// The CPU must support AVX2; all slices must have the length of `bx`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments)]
unsafe fn row_tile_avx2(
    ax: f64,
    ay: f64,
    az: f64,
    ai: f64,
    bx: &[f64],
    by: &[f64],
    bz: &[f64],
    cbest: &mut [f64],
    cidx: &mut [f64],
) -> (f64, usize) {
    use std::arch::x86_64::*;
    let n = bx.len();
    assert!(by.len() == n && bz.len() == n && cbest.len() == n && cidx.len() == n);
    let body = n / 4 * 4;
    let (vax, vay, vaz, vai) = (
        _mm256_set1_pd(ax),
        _mm256_set1_pd(ay),
        _mm256_set1_pd(az),
        _mm256_set1_pd(ai),
    );
    let mut best = _mm256_set1_pd(f64::INFINITY);
    let mut bidx = _mm256_setzero_pd();
    let mut jv = _mm256_setr_pd(0.0, 1.0, 2.0, 3.0);
    let step = _mm256_set1_pd(4.0);
    let mut o = 0;
    while o < body {
        // SAFETY: o + 4 <= body <= n for every slice.
        let dx = _mm256_sub_pd(vax, _mm256_loadu_pd(bx.as_ptr().add(o)));
        let dy = _mm256_sub_pd(vay, _mm256_loadu_pd(by.as_ptr().add(o)));
        let dz = _mm256_sub_pd(vaz, _mm256_loadu_pd(bz.as_ptr().add(o)));
        let d = _mm256_add_pd(
            _mm256_add_pd(_mm256_mul_pd(dx, dx), _mm256_mul_pd(dy, dy)),
            _mm256_mul_pd(dz, dz),
        );
        let m = _mm256_cmp_pd::<_CMP_LT_OQ>(d, best);
        best = _mm256_blendv_pd(best, d, m);
        bidx = _mm256_blendv_pd(bidx, jv, m);
        let c = _mm256_loadu_pd(cbest.as_ptr().add(o));
        let mc = _mm256_cmp_pd::<_CMP_LT_OQ>(d, c);
        _mm256_storeu_pd(cbest.as_mut_ptr().add(o), _mm256_blendv_pd(c, d, mc));
        let ci = _mm256_loadu_pd(cidx.as_ptr().add(o));
        _mm256_storeu_pd(cidx.as_mut_ptr().add(o), _mm256_blendv_pd(ci, vai, mc));
        jv = _mm256_add_pd(jv, step);
        o += 4;
    }
    let mut bb = [0.0f64; 4];
    let mut bi = [0.0f64; 4];
    _mm256_storeu_pd(bb.as_mut_ptr(), best);
    _mm256_storeu_pd(bi.as_mut_ptr(), bidx);
    let (rb, ri) = reduce_lanes(&bb, &bi);
    tail(body, rb, ri, ax, ay, az, ai, bx, by, bz, cbest, cidx)
}

#[derive(Clone, Copy)]
enum Simd {
    Base,
    Avx2,
}

#[allow(clippy::too_many_arguments)]
fn row_tile_dispatch(
    simd: Simd,
    ax: f64,
    ay: f64,
    az: f64,
    ai: f64,
    bx: &[f64],
    by: &[f64],
    bz: &[f64],
    cbest: &mut [f64],
    cidx: &mut [f64],
) -> (f64, usize) {
    match simd {
        // SAFETY: `detect_simd` only returns these when the CPU reports the feature.
        #[cfg(target_arch = "x86_64")]
        Simd::Avx2 => unsafe { row_tile_avx2(ax, ay, az, ai, bx, by, bz, cbest, cidx) },
        _ => row_tile(ax, ay, az, ai, bx, by, bz, cbest, cidx),
    }
}

/// The widest SIMD level the CPU supports (the kernel has no FMA, so every level
/// computes bit-identical distances).
fn detect_simd() -> Simd {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx2") {
            return Simd::Avx2;
        }
    }
    Simd::Base
}

/// Exact brute force both ways; ties to the lowest index. Returns (a→b, b→a, Σa, Σb).
fn brute_force(a: &[Point], b: &[Point]) -> (Vec<usize>, Vec<usize>, f64, f64) {
    brute_force_with(detect_simd(), a, b)
}

fn brute_force_with(simd: Simd, a: &[Point], b: &[Point]) -> (Vec<usize>, Vec<usize>, f64, f64) {
    let sb = Soa::new(b);
    let mut cbest = vec![f64::INFINITY; b.len()];
    let mut cidx = vec![0.0f64; b.len()];
    let mut rbest = vec![f64::INFINITY; a.len()];
    let mut ridx = vec![0usize; a.len()];
    let mut t0 = 0;
    while t0 < b.len() {
        let t1 = (t0 + TILE).min(b.len());
        for (i, p) in a.iter().enumerate() {
            let (v, j) = row_tile_dispatch(
                simd,
                p[0],
                p[1],
                p[2],
                i as f64,
                &sb.x[t0..t1],
                &sb.y[t0..t1],
                &sb.z[t0..t1],
                &mut cbest[t0..t1],
                &mut cidx[t0..t1],
            );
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

/// Spreads the low 10 bits of `v` to every third bit.
fn spread3(v: u32) -> u32 {
    let mut x = v & 0x3ff;
    x = (x | (x << 16)) & 0x030000ff;
    x = (x | (x << 8)) & 0x0300f00f;
    x = (x | (x << 4)) & 0x030c30c3;
    (x | (x << 2)) & 0x09249249
}

/// Query order along a Morton (Z-order) curve: neighbouring queries then walk the
/// same tree nodes, which keeps them in cache.
fn morton_order(q: &[Point]) -> Vec<u32> {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in q {
        for c in 0..3 {
            lo[c] = lo[c].min(p[c]);
            hi[c] = hi[c].max(p[c]);
        }
    }
    let scale: Vec<f64> = (0..3)
        .map(|c| {
            if hi[c] > lo[c] {
                1023.0 / (hi[c] - lo[c])
            } else {
                0.0
            }
        })
        .collect();
    let mut keyed: Vec<(u32, u32)> = q
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let k = |c: usize| ((p[c] - lo[c]) * scale[c]) as u32;
            (
                spread3(k(0)) | (spread3(k(1)) << 1) | (spread3(k(2)) << 2),
                i as u32,
            )
        })
        .collect();
    keyed.sort_unstable();
    keyed.into_iter().map(|(_, i)| i).collect()
}

fn nn_all(tree: &Tree, q: &[Point], parallel: bool) -> (Vec<usize>, f64) {
    let order = morton_order(q);
    let one = |&i: &u32| {
        let r = tree.nearest_one::<SquaredEuclidean>(&q[i as usize]);
        (r.item, r.distance)
    };
    let pairs: Vec<(u32, f64)> = if parallel {
        order.par_iter().with_min_len(4096).map(one).collect()
    } else {
        order.iter().map(one).collect()
    };
    let mut idx = vec![0usize; q.len()];
    let mut s = 0.0;
    for (&i, &(j, d)) in order.iter().zip(&pairs) {
        idx[i as usize] = j as usize;
        s += d;
    }
    (idx, s)
}

fn kd_chamfer(a: &[Point], b: &[Point], parallel: bool) -> (Vec<usize>, Vec<usize>, f64, f64) {
    let (ta, tb) = if parallel {
        rayon::join(|| Tree::new_from_slice(a), || Tree::new_from_slice(b))
    } else {
        (Tree::new_from_slice(a), Tree::new_from_slice(b))
    };
    let ((ab, sa), (ba, sb)) = if parallel {
        rayon::join(|| nn_all(&tb, a, true), || nn_all(&ta, b, true))
    } else {
        (nn_all(&tb, a, false), nn_all(&ta, b, false))
    };
    (ab, ba, sa, sb)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_simd_level_gives_identical_results() {
        let mut x = 0.123_f64;
        let mut next = || {
            x = (x * 3.7 + 0.31).fract();
            x
        };
        let a: Vec<Point> = (0..301).map(|_| [next(), next(), next()]).collect();
        let mut b: Vec<Point> = (0..2600).map(|_| [next(), next(), next()]).collect();
        b[2100] = a[7]; // exact zero distance across a tile boundary
        b[5] = a[7];
        let base = brute_force_with(Simd::Base, &a, &b);
        assert_eq!(base.0[7], 5, "ties to the lowest index");
        #[cfg(target_arch = "x86_64")]
        {
            if std::is_x86_feature_detected!("avx2") {
                assert_eq!(brute_force_with(Simd::Avx2, &a, &b), base);
            }
        }
    }
}
