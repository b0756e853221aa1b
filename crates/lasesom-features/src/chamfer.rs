//! Chamfer (pseudo-)distance of Eq. 3:
//! `d_CD(A, B) = Σ_{a∈A} min_{b∈B} ‖a − b‖² + Σ_{b∈B} min_{a∈A} ‖a − b‖²`,
//! and its mean-reduced variant `mean_a min_b ‖a−b‖² + mean_b min_a ‖a−b‖²`.
//!
//! Two exact engines, chosen per pair by [`ChamferMethod::Auto`] from a cost model
//! measured on this CPU (see [`auto_calibration`]):
//! * **brute force**: one pass over the distance matrix, `A` in blocks of 4 rows
//!   against tiles of `B` (structure of arrays, padded), computing the nearest
//!   neighbour both ways at once in `f64`; ties go to the lowest index. One `pulp`
//!   source, run at the SIMD level of `lasesom_kernels::simd` (the `LASESOM_SIMD` cap
//!   applies); single pairs split `A` over the rayon threads;
//! * **kd-trees** (kiddo `ImmutableKdTree`, bucket 32): one tree per cloud, built in
//!   parallel, and parallel nearest-neighbour queries. Ties go to whichever point the
//!   tree finds first (the value is the same).
//!
//! Both engines compute every squared distance as `(dx·dx + dy·dy) + dz·dz` in `f64`
//! without fused multiply-add and sum the nearest distances in index order, so the
//! values ([`ChamferResult::value`] and both directed sums) are **bit-identical**
//! whichever engine runs, at every SIMD level; only the nearest-neighbour indices
//! may differ, and only between points at exactly the same distance.
//! [`ChamferResult`] also returns the nearest-neighbour indices both ways, so a
//! training loss can back-propagate through the gathered pairs only.
//!
//! The engine is picked by a calibration, not a fixed rule: a fixed size limit for
//! brute force picked the slower engine on a CPU whose masked stores are slow (AMD);
//! the timings behind this are in `docs/benchmarks.md`, "lasesom-features: FPS and
//! Chamfer".

use crate::error::{check_cloud, Result};
use kiddo::immutable::float::kdtree::ImmutableKdTree;
use kiddo::SquaredEuclidean;
use lasesom_core::{CoreError, Point, Shape};
use lasesom_kernels::simd::{self, SimdLevel};
use pulp::Simd;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::sync::OnceLock;
use std::time::Instant;

/// How the nearest neighbours are found.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
pub enum ChamferMethod {
    /// The engine the measured cost model ([`auto_calibration`]) predicts faster for
    /// the pair's sizes: brute force for small pairs, kd-trees for large ones.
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
/// [`FeatureError::Empty`](crate::FeatureError::Empty) when a cloud is empty, [`FeatureError::NonFinite`](crate::FeatureError::NonFinite) for NaN/Inf.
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
        ChamferMethod::Auto => auto_calibration().prefers_brute(na, nb),
    }
}

/// The cost model behind [`ChamferMethod::Auto`], measured once per process (at the
/// first `Auto` call, ≈ 10 ms): brute force costs `brute_ns_per_pair · |A|·|B|`, the
/// kd-trees `kd_ns_per_point_log · (|A| + |B|) · log₂ max(|A|, |B|)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AutoCalibration {
    /// The SIMD level the brute force ran at.
    pub level: SimdLevel,
    /// Single-thread brute-force time per point pair, ns.
    pub brute_ns_per_pair: f64,
    /// Single-thread kd-tree time (both builds and queries) per point and tree
    /// level, ns.
    pub kd_ns_per_point_log: f64,
}

/// Points per cloud of the calibration pair.
const CALIB_POINTS: usize = 1024;

impl AutoCalibration {
    /// Whether the brute force is predicted faster for clouds of `na` and `nb` points.
    pub fn prefers_brute(&self, na: usize, nb: usize) -> bool {
        let pairs = na as f64 * nb as f64;
        let points = (na + nb) as f64;
        let levels = (na.max(nb).max(2) as f64).log2();
        self.brute_ns_per_pair * pairs <= self.kd_ns_per_point_log * points * levels
    }

    /// Times both engines, single-threaded, on two seeded uniform clouds of
    /// [`CALIB_POINTS`] points (best of 5 alternated runs each: robust to a shared
    /// CPU, where a run may lose its core for a while).
    fn measure() -> Self {
        let cloud = |seed: u64| -> Vec<Point> {
            let mut x = seed;
            let mut next = move || {
                x = x
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                (x >> 11) as f64 / (1u64 << 53) as f64
            };
            (0..CALIB_POINTS)
                .map(|_| [next(), next(), next()])
                .collect()
        };
        let (a, b) = (cloud(1), cloud(2));
        let time = |f: &dyn Fn()| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64()
        };
        let level = simd::active_level();
        let (mut tb, mut tk) = (f64::INFINITY, f64::INFINITY);
        for _ in 0..5 {
            tb = tb.min(time(&|| {
                drop(std::hint::black_box(brute_force_at(level, &a, &b, false)))
            }));
            tk = tk.min(time(&|| {
                drop(std::hint::black_box(kd_chamfer(&a, &b, false)))
            }));
        }
        let n = CALIB_POINTS as f64;
        Self {
            level,
            brute_ns_per_pair: tb * 1e9 / (n * n),
            kd_ns_per_point_log: tk * 1e9 / (2.0 * n * n.log2()),
        }
    }
}

/// The measured cost model of [`ChamferMethod::Auto`] (measured at the first call).
pub fn auto_calibration() -> AutoCalibration {
    static CALIB: OnceLock<AutoCalibration> = OnceLock::new();
    *CALIB.get_or_init(AutoCalibration::measure)
}

fn chamfer_unchecked(
    a: &[Point],
    b: &[Point],
    opts: ChamferOptions,
    parallel: bool,
) -> ChamferResult {
    let (ab, ba, sa, sb) = if use_brute(opts.method, a.len(), b.len()) {
        brute_force_at(simd::active_level(), a, b, parallel)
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
/// [`CoreError::Dim`](lasesom_core::CoreError::Dim) when the batches differ in length; otherwise the errors
/// of [`chamfer`], naming the pair index.
pub fn chamfer_batch(a: &[Shape], b: &[Shape], opts: ChamferOptions) -> Result<Vec<ChamferResult>> {
    if a.len() != b.len() {
        return Err(CoreError::Dim {
            what: "chamfer_batch: number of clouds in B vs A".into(),
            expected: a.len(),
            got: b.len(),
        }
        .into());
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

/// Columns of `B` held in cache at once by the brute force (a multiple of
/// [`COL_PAD`]).
const TILE: usize = 2048;
/// Rows of `A` per register block of the brute force.
const ROWS: usize = 4;
/// `B` is padded to a multiple of this many columns (the most `f64` lanes of any
/// level), so the kernel has no scalar tail.
const COL_PAD: usize = 8;
/// Single pairs with at least this many point pairs split `A` over the threads.
const PAR_PAIRS: usize = 1 << 20;

/// Structure-of-arrays coordinates, padded with `+∞` points (which are never
/// nearest: their distances are `+∞` or NaN, and every update is a strict `<`).
struct Soa {
    x: Vec<f64>,
    y: Vec<f64>,
    z: Vec<f64>,
}

impl Soa {
    fn padded(p: &[Point], pad: usize) -> Self {
        let n = p.len().div_ceil(pad) * pad;
        let axis = |a: usize| {
            let mut v: Vec<f64> = p.iter().map(|q| q[a]).collect();
            v.resize(n, f64::INFINITY);
            v
        };
        Self {
            x: axis(0),
            y: axis(1),
            z: axis(2),
        }
    }
}

/// Nearest neighbours both ways of a brute-force run (over padded lengths).
struct Brute {
    /// Per row of `A`: nearest squared distance and column.
    rbest: Vec<f64>,
    ridx: Vec<usize>,
    /// Per column of `B`: nearest squared distance and row (as `f64`, exact).
    cbest: Vec<f64>,
    cidx: Vec<f64>,
}

/// Rows `rows` of `A` (a multiple of [`ROWS`] long) against all of `B`.
struct BruteOp<'a> {
    a: &'a Soa,
    b: &'a Soa,
    rows: std::ops::Range<usize>,
}

impl pulp::WithSimd for BruteOp<'_> {
    type Output = Brute;
    #[inline(always)]
    fn with_simd<S: Simd>(self, s: S) -> Brute {
        let (a, b) = (self.a, self.b);
        let nb = b.x.len();
        let mut out = Brute {
            rbest: vec![f64::INFINITY; self.rows.len()],
            ridx: vec![0; self.rows.len()],
            cbest: vec![f64::INFINITY; nb],
            cidx: vec![0.0; nb],
        };
        for t0 in (0..nb).step_by(TILE) {
            let t = t0..(t0 + TILE).min(nb);
            let tile = [&b.x[t.clone()], &b.y[t.clone()], &b.z[t.clone()]];
            for i0 in self.rows.clone().step_by(ROWS) {
                let r = i0..i0 + ROWS;
                let rows = [&a.x[r.clone()], &a.y[r.clone()], &a.z[r]];
                let (cb, ci) = (&mut out.cbest[t.clone()], &mut out.cidx[t.clone()]);
                let near = block(s, rows, i0, tile, cb, ci);
                for (q, &(v, j)) in near.iter().enumerate() {
                    let k = i0 - self.rows.start + q;
                    // strict: earlier tiles hold lower indices
                    if v < out.rbest[k] {
                        out.rbest[k] = v;
                        out.ridx[k] = t0 + j;
                    }
                }
            }
        }
        out
    }
}

/// [`ROWS`] rows (first index `i0`) against one tile: updates the tile's column
/// minima (ties to the lower row) and returns each row's minimum within the tile
/// (ties to the lower column).
#[inline(always)]
fn block<S: Simd>(
    s: S,
    rows: [&[f64]; 3],
    i0: usize,
    tile: [&[f64]; 3],
    cbest: &mut [f64],
    cidx: &mut [f64],
) -> [(f64, usize); ROWS] {
    let n = cbest.len();
    let (bx, _) = S::as_simd_f64s(&tile[0][..n]);
    let (by, _) = S::as_simd_f64s(&tile[1][..n]);
    let (bz, _) = S::as_simd_f64s(&tile[2][..n]);
    let (cb, _) = S::as_mut_simd_f64s(cbest);
    let (ci, _) = S::as_mut_simd_f64s(cidx);
    let ax: [S::f64s; ROWS] = std::array::from_fn(|r| s.splat_f64s(rows[0][r]));
    let ay: [S::f64s; ROWS] = std::array::from_fn(|r| s.splat_f64s(rows[1][r]));
    let az: [S::f64s; ROWS] = std::array::from_fn(|r| s.splat_f64s(rows[2][r]));
    let id: [S::f64s; ROWS] = std::array::from_fn(|r| s.splat_f64s((i0 + r) as f64));
    let mut best = [s.splat_f64s(f64::INFINITY); ROWS];
    let mut bidx = [s.splat_f64s(0.0); ROWS];
    let mut lane = [0.0f64; COL_PAD];
    for (l, v) in lane.iter_mut().enumerate() {
        *v = l as f64;
    }
    let mut jv = S::as_simd_f64s(&lane[..S::F64_LANES]).0[0];
    let step = s.splat_f64s(S::F64_LANES as f64);
    for q in 0..cb.len() {
        let (x, y, z) = (bx[q], by[q], bz[q]);
        let (mut c, mut k) = (cb[q], ci[q]);
        for r in 0..ROWS {
            let dx = s.sub_f64s(ax[r], x);
            let dy = s.sub_f64s(ay[r], y);
            let dz = s.sub_f64s(az[r], z);
            let d = s.add_f64s(
                s.add_f64s(s.mul_f64s(dx, dx), s.mul_f64s(dy, dy)),
                s.mul_f64s(dz, dz),
            );
            let lt = s.less_than_f64s(d, best[r]);
            best[r] = s.select_f64s(lt, d, best[r]);
            bidx[r] = s.select_f64s(lt, jv, bidx[r]);
            let lc = s.less_than_f64s(d, c);
            c = s.select_f64s(lc, d, c);
            k = s.select_f64s(lc, id[r], k);
        }
        cb[q] = c;
        ci[q] = k;
        jv = s.add_f64s(jv, step);
    }
    std::array::from_fn(|r| {
        let v: &[f64] = pulp::bytemuck::cast_slice(std::slice::from_ref(&best[r]));
        let j: &[f64] = pulp::bytemuck::cast_slice(std::slice::from_ref(&bidx[r]));
        reduce_lanes(v, j)
    })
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
    if ri == usize::MAX {
        ri = 0; // every distance +∞ (overflow): as the double loop, index 0
    }
    (rb, ri)
}

/// Exact brute force both ways at SIMD `level`; ties to the lowest index. Returns
/// (a→b, b→a, Σa, Σb), the sums in index order.
fn brute_force_at(
    level: SimdLevel,
    a: &[Point],
    b: &[Point],
    parallel: bool,
) -> (Vec<usize>, Vec<usize>, f64, f64) {
    let (sa, sb) = (Soa::padded(a, ROWS), Soa::padded(b, COL_PAD));
    let na = sa.x.len();
    let run = |rows| {
        simd::dispatch_at(
            level,
            BruteOp {
                a: &sa,
                b: &sb,
                rows,
            },
        )
    };
    let parts: Vec<Brute> = if parallel && a.len().saturating_mul(b.len()) >= PAR_PAIRS {
        let per = na.div_ceil(rayon::current_num_threads()).div_ceil(ROWS) * ROWS;
        (0..na)
            .step_by(per)
            .collect::<Vec<_>>()
            .into_par_iter()
            .map(|r0| run(r0..(r0 + per).min(na)))
            .collect()
    } else {
        vec![run(0..na)]
    };
    let mut all = parts.into_iter();
    let mut m = all.next().expect("at least one part");
    for p in all {
        // later parts hold higher rows: strict keeps the lowest row on ties
        for (j, (&v, &i)) in p.cbest.iter().zip(&p.cidx).enumerate() {
            if v < m.cbest[j] {
                m.cbest[j] = v;
                m.cidx[j] = i;
            }
        }
        m.rbest.extend(p.rbest);
        m.ridx.extend(p.ridx);
    }
    let sum_a = m.rbest[..a.len()].iter().sum();
    let sum_b = m.cbest[..b.len()].iter().sum();
    m.ridx.truncate(a.len());
    let ba = m.cidx[..b.len()].iter().map(|&i| i as usize).collect();
    (m.ridx, ba, sum_a, sum_b)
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
    let mut dist = vec![0.0; q.len()];
    for (&i, &(j, d)) in order.iter().zip(&pairs) {
        idx[i as usize] = j as usize;
        dist[i as usize] = d;
    }
    // in index order, as the brute force: bit-identical sums
    (idx, dist.iter().sum())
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

    fn cloud(n: usize, seed: f64) -> Vec<Point> {
        let mut x = seed;
        let mut next = || {
            x = (x * 3.7 + 0.31).fract();
            x
        };
        (0..n).map(|_| [next(), next(), next()]).collect()
    }

    #[test]
    fn every_simd_level_and_engine_gives_the_same_values() {
        let a = cloud(301, 0.123);
        let mut b = cloud(4100, 0.877);
        b[2100] = a[7]; // exact zero distance across a tile boundary
        b[5] = a[7];
        let base = brute_force_at(SimdLevel::Scalar, &a, &b, false);
        assert_eq!(base.0[7], 5, "ties to the lowest index");
        let kd = kd_chamfer(&a, &b, true);
        assert_eq!(
            (kd.2.to_bits(), kd.3.to_bits()),
            (base.2.to_bits(), base.3.to_bits())
        );
        for level in simd::available_levels() {
            for parallel in [false, true] {
                assert_eq!(brute_force_at(level, &a, &b, parallel), base, "{level}");
                assert_eq!(brute_force_at(level, &b, &a, parallel).2, base.3, "{level}");
            }
        }
    }

    #[test]
    fn the_cost_model_picks_the_cheaper_engine() {
        let c = auto_calibration();
        assert!(
            c.brute_ns_per_pair > 0.0 && c.brute_ns_per_pair.is_finite(),
            "{c:?}"
        );
        assert!(c.kd_ns_per_point_log > 0.0 && c.kd_ns_per_point_log.is_finite());
        // (no timing assertion: the model itself on given costs)
        let m = AutoCalibration {
            level: SimdLevel::Scalar,
            brute_ns_per_pair: 0.5,
            kd_ns_per_point_log: 50.0,
        };
        // 512 v 512: 0.5 · 262,144 ≈ 131 µs against 50 · 1024 · 9 ≈ 461 µs
        assert!(m.prefers_brute(512, 512) && m.prefers_brute(1, 1));
        // 4096 v 4096: 8.4 ms against 4.9 ms
        assert!(!m.prefers_brute(4096, 4096));
        assert!(!m.prefers_brute(100_000, 100_000));
    }
}
