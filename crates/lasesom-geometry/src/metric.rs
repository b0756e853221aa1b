//! Pull-back metric, magnification factor and measures of discrete curves.
//!
//! Conventions for a discrete curve `z_0 … z_M` (an `(M+1) × k` [`Mat`], endpoints
//! included): `M` is the number of **segments**, `δt = 1/M`, and the paper's discrete
//! energy is
//!
//! ```text
//! E = ½ Σ_{i=0}^{M-1} (1/δt) ‖g(z_{i+1}) − g(z_i)‖²
//! ```
//!
//! With this scaling `E` does not grow with `M` for a fixed curve, and
//! `2E ≥ L²` (Cauchy–Schwarz) with equality exactly when the decoded points are
//! equally spaced, so a minimiser of `E` is a constant-speed shortest curve.

use lasesom_core::{CoreError, Decoder, Mat};
use nalgebra::DMatrix;
use rayon::prelude::*;

use crate::GeometryError;

/// Checks that `z` is an `n × k` batch of finite codes for `dec`.
pub(crate) fn check_codes<D: Decoder + ?Sized>(
    dec: &D,
    z: &Mat,
    what: &str,
) -> Result<(), GeometryError> {
    if z.cols != dec.latent_dim() {
        return Err(CoreError::Dim {
            what: format!("{what}: columns (latent dimension)"),
            expected: dec.latent_dim(),
            got: z.cols,
        }
        .into());
    }
    if z.data.len() != z.rows * z.cols {
        return Err(CoreError::Dim {
            what: format!("{what}: data length (rows × cols)"),
            expected: z.rows * z.cols,
            got: z.data.len(),
        }
        .into());
    }
    if !z.all_finite() {
        return Err(GeometryError::NonFinite {
            what: what.to_string(),
        });
    }
    Ok(())
}

fn check_curve<D: Decoder + ?Sized>(dec: &D, curve: &Mat) -> Result<(), GeometryError> {
    check_codes(dec, curve, "curve")?;
    if curve.rows < 2 {
        return Err(GeometryError::TooFew {
            what: "curve points".into(),
            min: 2,
            got: curve.rows,
        });
    }
    Ok(())
}

/// `G = JᵀJ` for one `D × k` Jacobian.
fn gram(j: &Mat) -> Mat {
    let k = j.cols;
    let mut g = Mat::zeros(k, k);
    for r in 0..j.rows {
        let row = j.row(r);
        for a in 0..k {
            let ra = row[a];
            if ra == 0.0 {
                continue;
            }
            for (o, &rb) in g.data[a * k + a..(a + 1) * k].iter_mut().zip(&row[a..]) {
                *o += ra * rb;
            }
        }
    }
    for a in 0..k {
        for b in 0..a {
            g.data[a * k + b] = g.data[b * k + a];
        }
    }
    g
}

/// The pull-back Riemannian metric `G(z) = J(z)ᵀ J(z)` at every code.
///
/// # Shapes
/// `z`: `n × k`. Result: `n` matrices, each `k × k` (symmetric, positive
/// semi-definite).
///
/// # Errors
/// [`CoreError::Dim`](lasesom_core::CoreError::Dim) when `z` does not have `k` columns,
/// [`GeometryError::NonFinite`] when it holds NaN or infinity.
pub fn metric<D: Decoder + ?Sized>(dec: &D, z: &Mat) -> Result<Vec<Mat>, GeometryError> {
    check_codes(dec, z, "codes")?;
    if z.rows == 0 {
        return Ok(Vec::new());
    }
    Ok(dec.jacobian(z).iter().map(gram).collect())
}

/// `√det G` of one symmetric positive semi-definite matrix, through Cholesky
/// (log-sum of the diagonal, so large `k` neither overflows nor underflows early);
/// a singular `G` gives `0`.
fn sqrt_det(g: &Mat) -> f64 {
    let k = g.rows;
    let m = DMatrix::from_row_slice(k, k, &g.data);
    match m.clone().cholesky() {
        Some(ch) => {
            let l = ch.l();
            let log: f64 = (0..k).map(|i| l[(i, i)].ln()).sum();
            log.exp()
        }
        None => m.lu().determinant().max(0.0).sqrt(),
    }
}

/// The magnification factor `√det G(z)` at every code: how much the decoder
/// stretches a small latent volume around `z`.
///
/// # Shapes
/// `z`: `n × k`. Result: `n` values.
///
/// # Errors
/// As [`metric`].
pub fn magnification<D: Decoder + ?Sized>(dec: &D, z: &Mat) -> Result<Vec<f64>, GeometryError> {
    Ok(metric(dec, z)?.iter().map(sqrt_det).collect())
}

/// Measures of a discrete curve `z_0 … z_M`.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CurveMeasures {
    /// Manifold (data-space) length `Σ ‖g(z_{i+1}) − g(z_i)‖` (the chord polyline
    /// through the decoded points), in the decoder's output units (metres).
    pub length: f64,
    /// Metric length `Σ √(Δz_iᵀ G(z̄_i) Δz_i)` with `G` taken at the segment
    /// **midpoint** `z̄_i = (z_i + z_{i+1})/2` (midpoint rule: second-order
    /// accurate in the segment size; it tends to [`Self::length`] as the curve is
    /// refined).
    pub metric_length: f64,
    /// The paper's discrete energy `½ Σ (1/δt) ‖g(z_{i+1}) − g(z_i)‖²`, `δt = 1/M`.
    pub energy: f64,
    /// Longest decoded segment `max ‖g(z_{i+1}) − g(z_i)‖`.
    pub max_step: f64,
    /// Shortest decoded segment.
    pub min_step: f64,
    /// Euclidean length of the curve in latent space `Σ ‖z_{i+1} − z_i‖`.
    pub latent_length: f64,
    /// Number of segments `M` (rows − 1).
    pub segments: usize,
}

/// Energy, length and decoded segment lengths from an already decoded curve.
pub(crate) struct Decoded {
    pub energy: f64,
    pub length: f64,
    pub max_step: f64,
    pub min_step: f64,
}

pub(crate) fn decoded_measures(y: &Mat) -> Decoded {
    let m = y.rows - 1;
    let inv_dt = m as f64;
    let (mut e, mut l, mut mx, mut mn) = (0.0, 0.0, 0.0f64, f64::INFINITY);
    for s in 0..m {
        let d2: f64 = y
            .row(s + 1)
            .iter()
            .zip(y.row(s))
            .map(|(b, a)| (b - a) * (b - a))
            .sum();
        e += 0.5 * inv_dt * d2;
        let d = d2.sqrt();
        l += d;
        mx = mx.max(d);
        mn = mn.min(d);
    }
    Decoded {
        energy: e,
        length: l,
        max_step: mx,
        min_step: mn,
    }
}

pub(crate) fn latent_length(z: &Mat) -> f64 {
    (0..z.rows.saturating_sub(1))
        .map(|i| dist(z.row(i), z.row(i + 1)))
        .sum()
}

pub(crate) fn dist(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y) * (x - y))
        .sum::<f64>()
        .sqrt()
}

/// Length, metric length, energy and step sizes of a discrete curve.
///
/// One decode of the curve and one Jacobian batch at the `M` segment midpoints
/// (for [`CurveMeasures::metric_length`]).
///
/// # Shapes
/// `curve`: `(M+1) × k`, endpoints included, `M ≥ 1`.
///
/// # Errors
/// [`CoreError::Dim`](lasesom_core::CoreError::Dim) / [`GeometryError::NonFinite`] for a bad curve,
/// [`GeometryError::TooFew`] for fewer than two points.
pub fn curve_measures<D: Decoder + ?Sized>(
    dec: &D,
    curve: &Mat,
) -> Result<CurveMeasures, GeometryError> {
    check_curve(dec, curve)?;
    let y = dec.decode(curve);
    let d = decoded_measures(&y);
    let m = curve.rows - 1;
    let k = curve.cols;
    let mut mid = Mat::zeros(m, k);
    for i in 0..m {
        for ((o, a), b) in mid
            .row_mut(i)
            .iter_mut()
            .zip(curve.row(i))
            .zip(curve.row(i + 1))
        {
            *o = 0.5 * (a + b);
        }
    }
    let jac = dec.jacobian(&mid);
    let mut metric_length = 0.0;
    for (i, j) in jac.iter().enumerate() {
        let dz: Vec<f64> = curve
            .row(i + 1)
            .iter()
            .zip(curve.row(i))
            .map(|(b, a)| b - a)
            .collect();
        let mut sq = 0.0;
        for r in 0..j.rows {
            let v: f64 = j.row(r).iter().zip(&dz).map(|(a, b)| a * b).sum();
            sq += v * v;
        }
        metric_length += sq.sqrt();
    }
    Ok(CurveMeasures {
        length: d.length,
        metric_length,
        energy: d.energy,
        max_step: d.max_step,
        min_step: d.min_step,
        latent_length: latent_length(curve),
        segments: m,
    })
}

/// The discrete energy of a curve and its gradient at the interior points.
#[derive(Clone, Debug, PartialEq)]
pub struct EnergyGradient {
    /// `E = ½ Σ (1/δt) ‖g(z_{i+1}) − g(z_i)‖²`.
    pub energy: f64,
    /// Manifold length `Σ ‖g(z_{i+1}) − g(z_i)‖`.
    pub length: f64,
    /// `∇_{z_i} E = −(1/δt) J(z_i)ᵀ (g(z_{i+1}) − 2 g(z_i) + g(z_{i−1}))` for the
    /// interior points `i = 1 … M−1`: an `(M−1) × k` matrix.
    pub gradient: Mat,
}

/// Precomputed endpoint decodes for repeated energy/gradient evaluations of the
/// interior points of a curve with fixed endpoints.
pub(crate) struct EnergyProblem<'a, D: Decoder + ?Sized> {
    pub dec: &'a D,
    pub g_start: Vec<f64>,
    pub g_end: Vec<f64>,
    /// Number of interior (free) points.
    pub n: usize,
    pub k: usize,
}

/// Result of one evaluation of [`EnergyProblem`].
pub(crate) struct Eval {
    pub energy: f64,
    pub length: f64,
    pub grad: Vec<f64>,
}

impl<'a, D: Decoder + ?Sized> EnergyProblem<'a, D> {
    /// Energy, length and gradient of the interior points `x` (`n × k`,
    /// row-major): one decode and one pull-back.
    pub fn eval(&self, x: &[f64]) -> Eval {
        let n = self.n;
        let mut el = (0.0, 0.0);
        let mut cot = |y: &Mat| -> Mat {
            let mut v = Vec::new();
            el = cotangent_block(&self.g_start, &self.g_end, &y.data, n, y.cols, &mut v);
            Mat {
                rows: n,
                cols: y.cols,
                data: v,
            }
        };
        let z = Mat {
            rows: n,
            cols: self.k,
            data: x.to_vec(),
        };
        let (_y, g) = self.dec.decode_and_pullback(&z, &mut cot);
        Eval {
            energy: el.0,
            length: el.1,
            grad: g.data,
        }
    }
}

/// Cotangents of at least this many values are computed in parallel chunks.
const COT_PAR_MIN: usize = 1 << 15;
/// Values per parallel chunk of a cotangent (whole rows; fixed, so that the
/// result does not depend on the number of threads).
const COT_CHUNK: usize = 1 << 13;

/// For one curve with decoded endpoints `gs`, `ge` and decoded interior points
/// `y` (`n × dim`): appends `∂E/∂g_i = (1/δt)(2g_i − g_{i−1} − g_{i+1})` for
/// `i = 1 … n` to `v` (`n · dim` values) and returns `(E, L)`. The cotangent
/// sits in the serial part of an evaluation (between the parallel decode and
/// pullback), so big ones (PointNet: 50 × 1536) run in parallel chunks of fixed
/// size, with the partial sums added in chunk order.
pub(crate) fn cotangent_block(
    gs: &[f64],
    ge: &[f64],
    y: &[f64],
    n: usize,
    dim: usize,
    v: &mut Vec<f64>,
) -> (f64, f64) {
    let inv_dt = (n + 1) as f64;
    let point = |s: usize| -> &[f64] {
        if s == 0 {
            gs
        } else if s == n + 1 {
            ge
        } else {
            &y[(s - 1) * dim..s * dim]
        }
    };
    // interior points i0 … i0 + rows − 1 into `out`; (E, L) of the segments
    // ending at them
    let rows = |i0: usize, out: &mut [f64]| -> (f64, f64) {
        let (mut energy, mut length) = (0.0, 0.0);
        for (r, o) in out.chunks_exact_mut(dim).enumerate() {
            let i = i0 + r;
            let (a, b, c) = (point(i - 1), point(i), point(i + 1));
            let mut d2 = 0.0;
            for (((o, &a), &b), &c) in o.iter_mut().zip(a).zip(b).zip(c) {
                let d = b - a;
                d2 += d * d;
                *o = inv_dt * (d - (c - b));
            }
            energy += 0.5 * inv_dt * d2;
            length += d2.sqrt();
        }
        (energy, length)
    };
    let start = v.len();
    v.resize(start + n * dim, 0.0);
    let out = &mut v[start..];
    let (mut energy, mut length) = if n * dim < COT_PAR_MIN {
        rows(1, out)
    } else {
        let per = (COT_CHUNK / dim).max(1);
        let parts: Vec<(f64, f64)> = out
            .par_chunks_mut(per * dim)
            .enumerate()
            .map(|(c, o)| rows(1 + c * per, o))
            .collect();
        parts
            .into_iter()
            .fold((0.0, 0.0), |(e, l), (pe, pl)| (e + pe, l + pl))
    };
    // the last segment, n → n + 1
    let d2: f64 = point(n + 1)
        .iter()
        .zip(point(n))
        .map(|(b, a)| (b - a) * (b - a))
        .sum();
    energy += 0.5 * inv_dt * d2;
    length += d2.sqrt();
    (energy, length)
}

/// The discrete energy of a curve and its gradient with respect to every
/// interior point, from one decode and one pull-back of the whole curve
/// ([`Decoder::decode_and_pullback`]; the endpoints' cotangents are zero).
///
/// # Shapes
/// `curve`: `(M+1) × k`, endpoints included, `M ≥ 2`. `gradient`: `(M−1) × k`.
///
/// # Errors
/// As [`curve_measures`]; [`GeometryError::TooFew`] for fewer than three points.
pub fn energy_gradient<D: Decoder + ?Sized>(
    dec: &D,
    curve: &Mat,
) -> Result<EnergyGradient, GeometryError> {
    check_curve(dec, curve)?;
    if curve.rows < 3 {
        return Err(GeometryError::TooFew {
            what: "curve points for an interior gradient".into(),
            min: 3,
            got: curve.rows,
        });
    }
    let n = curve.rows - 2;
    let k = curve.cols;
    // one sweep over the whole curve (endpoints with a zero cotangent), as an
    // autograd framework's forward of the curve plus backward
    let mut el = (0.0, 0.0);
    let (_y, g) = dec.decode_and_pullback(curve, &mut |y: &Mat| {
        let dim = y.cols;
        let mut v = Vec::with_capacity(y.rows * dim);
        v.resize(dim, 0.0);
        el = cotangent_block(
            y.row(0),
            y.row(n + 1),
            &y.data[dim..(n + 1) * dim],
            n,
            dim,
            &mut v,
        );
        v.resize(y.rows * dim, 0.0);
        Mat {
            rows: y.rows,
            cols: dim,
            data: v,
        }
    });
    Ok(EnergyGradient {
        energy: el.0,
        length: el.1,
        gradient: Mat {
            rows: n,
            cols: k,
            data: g.data[k..(n + 1) * k].to_vec(),
        },
    })
}

/// Resamples a latent polyline to `n_points` points equally spaced by Euclidean
/// arc length **in latent space** (first and last points kept). Use it to turn a
/// kNN-graph path into an initial curve for the geodesic solver.
///
/// Consecutive duplicate points are harmless (zero-length pieces are skipped). A
/// polyline of zero length gives `n_points` copies of its first point.
///
/// # Shapes
/// `poly`: `m × k`, `m ≥ 2`. Result: `n_points × k`, `n_points ≥ 2`.
///
/// # Errors
/// [`GeometryError::TooFew`] for `m < 2` or `n_points < 2`,
/// [`GeometryError::NonFinite`] for NaN/infinite entries,
/// [`CoreError::Dim`](lasesom_core::CoreError::Dim) for inconsistent `data` length.
pub fn resample_polyline(poly: &Mat, n_points: usize) -> Result<Mat, GeometryError> {
    if poly.data.len() != poly.rows * poly.cols {
        return Err(CoreError::Dim {
            what: "polyline data length (rows × cols)".into(),
            expected: poly.rows * poly.cols,
            got: poly.data.len(),
        }
        .into());
    }
    if poly.rows < 2 {
        return Err(GeometryError::TooFew {
            what: "polyline points".into(),
            min: 2,
            got: poly.rows,
        });
    }
    if n_points < 2 {
        return Err(GeometryError::TooFew {
            what: "resampled points".into(),
            min: 2,
            got: n_points,
        });
    }
    if !poly.all_finite() {
        return Err(GeometryError::NonFinite {
            what: "polyline".into(),
        });
    }
    let mut cum = vec![0.0; poly.rows];
    for i in 1..poly.rows {
        cum[i] = cum[i - 1] + dist(poly.row(i - 1), poly.row(i));
    }
    Ok(resample_by(poly, &cum, n_points))
}

/// Resamples `z` at equal steps of the cumulative parameter `cum` (non-decreasing,
/// `cum[0] = 0`) by piecewise-linear interpolation.
pub(crate) fn resample_by(z: &Mat, cum: &[f64], n_points: usize) -> Mat {
    let k = z.cols;
    let total = *cum.last().unwrap_or(&0.0);
    let mut out = Mat::zeros(n_points, k);
    out.row_mut(0).copy_from_slice(z.row(0));
    out.row_mut(n_points - 1).copy_from_slice(z.row(z.rows - 1));
    if total <= 0.0 {
        for j in 1..n_points - 1 {
            out.row_mut(j).copy_from_slice(z.row(0));
        }
        return out;
    }
    let mut seg = 0;
    for j in 1..n_points - 1 {
        let t = total * j as f64 / (n_points - 1) as f64;
        while seg + 2 < cum.len() && cum[seg + 1] < t {
            seg += 1;
        }
        let span = cum[seg + 1] - cum[seg];
        let u = if span > 0.0 {
            ((t - cum[seg]) / span).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let (a, b) = (z.row(seg), z.row(seg + 1));
        for ((o, &x), &y) in out.row_mut(j).iter_mut().zip(a).zip(b) {
            *o = x + u * (y - x);
        }
    }
    out
}

/// Moves the points of a curve so that their **decoded** points are (nearly)
/// equally spaced along the manifold, keeping the endpoints: `sweeps` rounds of
/// "decode, measure cumulative chord length of the decoded points, re-interpolate
/// the latent points piecewise-linearly at equal length fractions". Each sweep is
/// one decode; 2–3 sweeps bring `max_step/min_step` close to 1 on smooth decoders.
///
/// # Shapes
/// `curve`: `(M+1) × k`. Result: the same shape.
///
/// # Errors
/// As [`curve_measures`].
pub fn reparametrize_equal_spacing<D: Decoder + ?Sized>(
    dec: &D,
    curve: &Mat,
    sweeps: usize,
) -> Result<Mat, GeometryError> {
    check_curve(dec, curve)?;
    let mut z = curve.clone();
    for _ in 0..sweeps {
        let y = dec.decode(&z);
        let mut cum = vec![0.0; z.rows];
        for i in 1..z.rows {
            cum[i] = cum[i - 1] + dist(y.row(i - 1), y.row(i));
        }
        z = resample_by(&z, &cum, curve.rows);
    }
    Ok(z)
}

/// The straight line `z_i = a + (i/M)(b − a)`, `i = 0 … M`, as an `(M+1) × k` curve.
///
/// `segments = 0` is treated as 1 (the two endpoints).
pub fn straight_line(a: &[f64], b: &[f64], segments: usize) -> Mat {
    let segments = segments.max(1);
    let k = a.len();
    let mut z = Mat::zeros(segments + 1, k);
    for i in 0..=segments {
        let t = i as f64 / segments as f64;
        for ((o, &x), &y) in z.row_mut(i).iter_mut().zip(a).zip(b) {
            *o = x + t * (y - x);
        }
    }
    // exact endpoints
    z.row_mut(0).copy_from_slice(a);
    z.row_mut(segments).copy_from_slice(b);
    z
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// The cotangent, energy and length against the obvious formulas, for a
    /// small curve (serial path) and a PointNet-sized one (parallel chunks, with
    /// a ragged last chunk), appended after existing values.
    #[test]
    fn cotangent_block_matches_the_formulas() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for (n, dim) in [(3, 5), (50, 1536), (7, 9000)] {
            let mut pts: Vec<Vec<f64>> = (0..n + 2)
                .map(|_| (0..dim).map(|_| rng.random_range(-1.0..1.0)).collect())
                .collect();
            pts[0][0] = 2.0;
            let y: Vec<f64> = pts[1..=n].concat();
            let mut v = vec![7.0; 4];
            let (e, l) = cotangent_block(&pts[0], &pts[n + 1], &y, n, dim, &mut v);
            assert_eq!(v.len(), 4 + n * dim);
            assert!(v[..4].iter().all(|&x| x == 7.0));
            let inv_dt = (n + 1) as f64;
            let (mut e0, mut l0) = (0.0, 0.0);
            for s in 0..=n {
                let d2: f64 = (0..dim).map(|j| (pts[s + 1][j] - pts[s][j]).powi(2)).sum();
                e0 += 0.5 * inv_dt * d2;
                l0 += d2.sqrt();
            }
            assert!((e - e0).abs() <= 1e-13 * e0, "n={n} dim={dim}: {e} vs {e0}");
            assert!((l - l0).abs() <= 1e-13 * l0, "n={n} dim={dim}: {l} vs {l0}");
            for i in 1..=n {
                for j in 0..dim {
                    let want = inv_dt * (2.0 * pts[i][j] - pts[i - 1][j] - pts[i + 1][j]);
                    let got = v[4 + (i - 1) * dim + j];
                    assert!((got - want).abs() <= 1e-13 * inv_dt, "n={n} i={i} j={j}");
                }
            }
        }
    }
}
