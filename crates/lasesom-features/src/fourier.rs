//! The 3-D Fourier descriptor of Eq. 2: per axis
//! `x(l) = a_0 + Σ_{n=1}^{N} (a_n cos(ω n l) + b_n sin(ω n l))`, likewise `y`, `z`.
//!
//! # Making an open bar periodic
//! Eq. 2 is periodic in `l`, but a foam bar is an open curve: fitting it directly as
//! a closed loop ([`Periodisation::Closed`]) pretends its two ends are joined, and the
//! jump between them makes the partial sums ring (Gibbs oscillations) near both ends.
//! The default, [`Periodisation::ForthAndBack`], traverses the bar forth and back:
//! with `l ∈ [0, 1]` along the bar, the curve is extended evenly to a period of
//! length 2 (`c(2 − l) = c(l)`), i.e. `ω = π`. The extension is continuous at both ends,
//! so there is no jump and no ringing; and it is even, so all sine coefficients vanish
//! and the series is a cosine series `x(l) = a_0 + Σ a_n cos(π n l)` (a discrete cosine
//! fit). Equivalently: `t = l/2` on a period of length 1 with `ω = 2π`. Fitting the
//! doubled (forth-and-back) samples with the full sine+cosine basis gives exactly these
//! cosine coefficients and zero sines, so only the cosines are stored.
//!
//! [`Periodisation::Closed`] is the anchors' convention for closed curves
//! (`bench_fourier.py`): `ω = 2π`, `l ∈ [0, 1)`, the closing chord counts towards the
//! length.
//!
//! # Coefficient layout
//! One row of `3·m` numbers: the `x` block, then `y`, then `z`; each block has
//! `m` = [`FourierConfig::coeffs_per_axis`] entries:
//! * `ForthAndBack`: `[a_0, a_1, …, a_N]` (`m = N + 1`);
//! * `Closed`: `[a_0, a_1, b_1, a_2, b_2, …, a_N, b_N]` (`m = 2N + 1`, the anchors' order).
//!
//! [`FourierConfig::to_eq2_layout`] expands either to the `3·(2N+1)` layout of Eq. 2.
//!
//! # Fitting
//! Least squares on the markers at their parameters `l_j` ([`Parametrisation`]). When
//! `m > q` (more coefficients per axis than markers, e.g. `2N + 1 > 8` for 8 markers)
//! the system is under-determined and the **minimum-norm** solution is returned (it
//! interpolates the markers); a `ridge` `λ > 0` gives the Tikhonov solution
//! `min ‖A c − y‖² + λ‖c‖²` instead. Batches with [`Parametrisation::Uniform`] share one
//! design matrix: its SVD pseudo-inverse is computed once and applied to all shapes as
//! one matrix product. With [`Parametrisation::ChordLength`] every shape has its own
//! design matrix; each is solved through its small Gram matrix and Cholesky (SVD
//! fallback when numerically singular), in parallel.

use crate::arclength::{chord_length_params, uniform_params};
use crate::error::{check_finite, FeatureError, Result};
use crate::lstsq::{pinv, solve_small};
use lasesom_core::{CoreError, Mat, Point, Shape};
use lasesom_kernels::simd::{self, SimdLevel};
use pulp::Simd;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::mem::MaybeUninit;

/// How the parameter `l_j` of each marker is chosen.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Parametrisation {
    /// Equally spaced: `j/(q−1)` (open) or `j/q` (closed). Shared by all shapes.
    Uniform,
    /// Normalised cumulative chord length of each shape ([`crate::arclength`]).
    ChordLength,
}

/// How the curve is made periodic (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Periodisation {
    /// Open curve traversed forth and back (even extension, cosine series, `ω = π`).
    ForthAndBack,
    /// Closed loop (`ω = 2π`, full sine + cosine series).
    Closed,
}

/// Settings of the Fourier descriptor; serialisable so a model can store them.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct FourierConfig {
    /// Number of harmonics `N` per axis (`0` fits only the mean).
    pub harmonics: usize,
    /// Marker parametrisation.
    pub param: Parametrisation,
    /// Periodisation scheme.
    pub periodic: Periodisation,
    /// Ridge parameter `λ ≥ 0` (`0` = minimum-norm least squares).
    #[serde(default)]
    pub ridge: f64,
}

impl FourierConfig {
    /// The default for bars: chord-length parameter, forth-and-back, no ridge.
    pub fn new(harmonics: usize) -> Self {
        Self {
            harmonics,
            param: Parametrisation::ChordLength,
            periodic: Periodisation::ForthAndBack,
            ridge: 0.0,
        }
    }

    /// The anchors' closed-curve convention (`bench_fourier.py`) with the given parameter.
    pub fn closed(harmonics: usize, param: Parametrisation) -> Self {
        Self {
            harmonics,
            param,
            periodic: Periodisation::Closed,
            ridge: 0.0,
        }
    }

    /// The same settings with another number of harmonics.
    pub fn with_harmonics(self, harmonics: usize) -> Self {
        Self { harmonics, ..self }
    }

    /// Checks the settings.
    ///
    /// # Errors
    /// [`FeatureError::InvalidConfig`] for a negative or non-finite ridge, or more than
    /// 10,000 harmonics.
    pub fn validate(&self) -> Result<()> {
        if !(self.ridge >= 0.0 && self.ridge.is_finite()) {
            return Err(FeatureError::InvalidConfig(format!(
                "Fourier ridge must be finite and ≥ 0, got {}",
                self.ridge
            )));
        }
        if self.harmonics > 10_000 {
            return Err(FeatureError::InvalidConfig(format!(
                "Fourier harmonics must be ≤ 10000, got {}",
                self.harmonics
            )));
        }
        Ok(())
    }

    /// Coefficients per axis `m`: `N + 1` (forth-and-back) or `2N + 1` (closed).
    pub fn coeffs_per_axis(&self) -> usize {
        match self.periodic {
            Periodisation::ForthAndBack => self.harmonics + 1,
            Periodisation::Closed => 2 * self.harmonics + 1,
        }
    }

    /// Length of one coefficient row, `3·m`.
    pub fn n_features(&self) -> usize {
        3 * self.coeffs_per_axis()
    }

    /// Angular frequency `ω`: `π` (forth-and-back, period 2 in `l`) or `2π` (closed).
    pub fn omega(&self) -> f64 {
        match self.periodic {
            Periodisation::ForthAndBack => std::f64::consts::PI,
            Periodisation::Closed => 2.0 * std::f64::consts::PI,
        }
    }

    fn is_closed(&self) -> bool {
        self.periodic == Periodisation::Closed
    }

    /// The marker parameters `l_j` of one shape under this configuration.
    ///
    /// # Shapes
    /// `shape` is `q × 3`; the result has `q` entries.
    ///
    /// # Errors
    /// Those of [`chord_length_params`] for [`Parametrisation::ChordLength`].
    pub fn params(&self, shape: &[Point]) -> Result<Vec<f64>> {
        match self.param {
            Parametrisation::Uniform => Ok(uniform_params(shape.len(), self.is_closed())),
            Parametrisation::ChordLength => chord_length_params(shape, self.is_closed()),
        }
    }

    /// Evenly spaced evaluation parameters for `q` output points (the parameter domain's
    /// uniform grid), e.g. to reconstruct a shape whose own parameters are unknown.
    pub fn eval_grid(&self, q: usize) -> Vec<f64> {
        uniform_params(q, self.is_closed())
    }

    /// Writes the basis functions at `l` into `out` (`m` entries, the per-axis layout).
    pub fn basis_into(&self, l: f64, out: &mut [f64]) {
        let m = self.coeffs_per_axis();
        debug_assert_eq!(out.len(), m);
        out[0] = 1.0;
        if self.harmonics == 0 {
            return;
        }
        let (s1, c1) = (self.omega() * l).sin_cos();
        let (mut s, mut c) = (s1, c1);
        for n in 1..=self.harmonics {
            if n > 1 {
                // angle addition: cos((n)θ), sin((n)θ) from (n−1)θ
                let cn = c * c1 - s * s1;
                let sn = s * c1 + c * s1;
                c = cn;
                s = sn;
            }
            match self.periodic {
                Periodisation::ForthAndBack => out[n] = c,
                Periodisation::Closed => {
                    out[2 * n - 1] = c;
                    out[2 * n] = s;
                }
            }
        }
    }

    /// The design matrix `A` with `A[j, i]` = basis function `i` at `l_j`.
    ///
    /// # Shapes
    /// `ls` has `q` entries; the result is `q × m`.
    pub fn design_matrix(&self, ls: &[f64]) -> Mat {
        let m = self.coeffs_per_axis();
        let mut a = Mat::zeros(ls.len(), m);
        for (j, &l) in ls.iter().enumerate() {
            self.basis_into(l, a.row_mut(j));
        }
        a
    }

    /// Fits one shape.
    ///
    /// # Shapes
    /// `shape` is `q × 3` ordered markers; the coefficients have `3·m` entries.
    ///
    /// # Errors
    /// [`FeatureError::Empty`], [`FeatureError::NonFinite`], [`FeatureError::DegenerateCurve`]
    /// (chord length of a zero-length curve), [`FeatureError::InvalidConfig`].
    pub fn fit(&self, shape: &[Point]) -> Result<FourierFit> {
        self.validate()?;
        if shape.is_empty() {
            return Err(FeatureError::Empty {
                what: "Fourier fit: shape".into(),
            });
        }
        check_finite("Fourier fit: shape", shape)?;
        let params = self.params(shape)?;
        let mut coeffs = vec![0.0; self.n_features()];
        self.fit_with_params(
            shape,
            &params,
            &mut coeffs,
            &mut Vec::new(),
            &mut Vec::new(),
        )?;
        Ok(FourierFit {
            config: *self,
            coeffs,
            params,
        })
    }

    /// Least-squares fit at given parameters, written into `coeffs` (`3·m`).
    pub(crate) fn fit_with_params(
        &self,
        shape: &[Point],
        params: &[f64],
        coeffs: &mut [f64],
        a: &mut Vec<f64>,
        scratch: &mut Vec<f64>,
    ) -> Result<()> {
        let m = self.coeffs_per_axis();
        let q = shape.len();
        a.clear();
        a.resize(q * m, 0.0);
        for (j, &l) in params.iter().enumerate() {
            self.basis_into(l, &mut a[j * m..(j + 1) * m]);
        }
        let mut out = vec![0.0f64; m * 3];
        solve_small(a, q, m, shape, self.ridge, &mut out, scratch)?;
        // out is m × 3 (coefficient-major) -> axis-major row
        for i in 0..m {
            for c in 0..3 {
                coeffs[c * m + i] = out[i * 3 + c];
            }
        }
        Ok(())
    }

    /// Fits many shapes with the same number of markers.
    ///
    /// With [`Parametrisation::Uniform`] one pseudo-inverse serves all shapes; with
    /// [`Parametrisation::ChordLength`] each shape is solved on its own, in parallel.
    ///
    /// # Shapes
    /// `shapes` is `p` shapes of `q × 3`; `coeffs` is `p × 3m`, `params` is `p × q`.
    ///
    /// # Errors
    /// [`FeatureError::Empty`] for no shapes or empty shapes, [`CoreError::Dim`](lasesom_core::CoreError::Dim)
    /// when the shapes differ in marker count, plus the errors of [`FourierConfig::fit`]
    /// naming the shape index.
    pub fn fit_batch(&self, shapes: &[Shape]) -> Result<FourierBatch> {
        self.validate()?;
        let q = validate_batch("Fourier fit_batch", shapes)?;
        let m = self.coeffs_per_axis();
        let nf = 3 * m;
        let p = shapes.len();
        let (coeffs, params) = match self.param {
            Parametrisation::Uniform => {
                let ls = uniform_params(q, self.is_closed());
                let a = self.design_matrix(&ls);
                let pi = pinv(&a.data, q, m, self.ridge)?; // m × q
                let coeffs = apply_shared_pinv(simd::active_level(), &pi, m, q, shapes);
                (coeffs, BatchParams::Shared(ls))
            }
            Parametrisation::ChordLength => {
                let mut coeffs = Mat::zeros(p, nf);
                let mut params = Mat::zeros(p, q);
                const CH: usize = 64;
                coeffs
                    .data
                    .par_chunks_mut(CH * nf)
                    .zip(params.data.par_chunks_mut(CH * q))
                    .enumerate()
                    .try_for_each(|(ci, (crows, prows))| {
                        let mut a = Vec::new();
                        let mut scratch = Vec::new();
                        for (k, (crow, prow)) in crows
                            .chunks_exact_mut(nf)
                            .zip(prows.chunks_exact_mut(q))
                            .enumerate()
                        {
                            let s = ci * CH + k;
                            let shape = &shapes[s];
                            let ls = chord_length_params(shape, self.is_closed())
                                .map_err(|e| rename(e, s))?;
                            prow.copy_from_slice(&ls);
                            self.fit_with_params(shape, &ls, crow, &mut a, &mut scratch)?;
                        }
                        Ok::<(), FeatureError>(())
                    })?;
                (coeffs, BatchParams::PerShape(params))
            }
        };
        Ok(FourierBatch {
            config: *self,
            coeffs,
            params,
        })
    }

    /// Evaluates the series with coefficient row `coeffs` (`3·m`) at `l`.
    ///
    /// # Panics
    /// If `coeffs.len() != 3·m` (a programming error).
    pub fn evaluate(&self, coeffs: &[f64], l: f64) -> Point {
        let m = self.coeffs_per_axis();
        assert_eq!(
            coeffs.len(),
            3 * m,
            "FourierConfig::evaluate: coefficient row length"
        );
        let mut b = vec![0.0; m];
        self.basis_into(l, &mut b);
        eval_with_basis(coeffs, &b)
    }

    /// Evaluates the series at every parameter in `ls`.
    ///
    /// # Shapes
    /// `coeffs` has `3·m` entries, `ls` has `q`; the result is `q × 3`.
    ///
    /// # Errors
    /// [`CoreError::Dim`](lasesom_core::CoreError::Dim) for a coefficient row of the wrong length.
    pub fn reconstruct(&self, coeffs: &[f64], ls: &[f64]) -> Result<Shape> {
        let m = self.coeffs_per_axis();
        if coeffs.len() != 3 * m {
            return Err(CoreError::Dim {
                what: "Fourier coefficient row length (3·m)".into(),
                expected: 3 * m,
                got: coeffs.len(),
            }
            .into());
        }
        let mut b = vec![0.0; m];
        Ok(ls
            .iter()
            .map(|&l| {
                self.basis_into(l, &mut b);
                eval_with_basis(coeffs, &b)
            })
            .collect())
    }

    /// Reconstructs every row of a coefficient matrix at the same parameters `ls`.
    ///
    /// # Shapes
    /// `coeffs` is `p × 3m`, `ls` has `q` entries; the result is `p` shapes of `q × 3`.
    ///
    /// # Errors
    /// [`CoreError::Dim`](lasesom_core::CoreError::Dim) when `coeffs.cols != 3·m`.
    pub fn reconstruct_batch(&self, coeffs: &Mat, ls: &[f64]) -> Result<Vec<Shape>> {
        let m = self.coeffs_per_axis();
        if coeffs.cols != 3 * m {
            return Err(CoreError::Dim {
                what: "Fourier coefficient matrix columns (3·m)".into(),
                expected: 3 * m,
                got: coeffs.cols,
            }
            .into());
        }
        let a = self.design_matrix(ls);
        Ok((0..coeffs.rows)
            .into_par_iter()
            .map(|r| {
                (0..ls.len())
                    .map(|j| eval_with_basis(coeffs.row(r), a.row(j)))
                    .collect()
            })
            .collect())
    }

    /// Expands a coefficient row to Eq. 2's layout: per axis `[a_0, a_1, b_1, …, a_N, b_N]`
    /// (`3·(2N+1)` entries; the sine terms are 0 for forth-and-back).
    ///
    /// # Panics
    /// If `coeffs.len() != 3·m`.
    pub fn to_eq2_layout(&self, coeffs: &[f64]) -> Vec<f64> {
        let m = self.coeffs_per_axis();
        assert_eq!(
            coeffs.len(),
            3 * m,
            "FourierConfig::to_eq2_layout: coefficient row length"
        );
        match self.periodic {
            Periodisation::Closed => coeffs.to_vec(),
            Periodisation::ForthAndBack => {
                let n = self.harmonics;
                let mut out = vec![0.0; 3 * (2 * n + 1)];
                for c in 0..3 {
                    let src = &coeffs[c * m..(c + 1) * m];
                    let dst = &mut out[c * (2 * n + 1)..(c + 1) * (2 * n + 1)];
                    dst[0] = src[0];
                    for k in 1..=n {
                        dst[2 * k - 1] = src[k];
                    }
                }
                out
            }
        }
    }
}

/// Shapes per parallel task of [`apply_shared_pinv`].
const SHARED_CHUNK: usize = 256;

/// Columns of the transposed pseudo-inverse are padded to a multiple of this (64
/// bytes: a whole number of vectors at every level, so the kernel has no tails).
const PINV_PAD: usize = 8;

/// Applies one pseudo-inverse to every shape: `coeffs[s][c·m + i] = Σ_j pi[i][j]·y_s[j][c]`,
/// returned as a `p × 3m` matrix.
///
/// The pseudo-inverse is transposed once into `q` rows of `mp ≥ m` weights (zero
/// padded), so that each marker coordinate `y_s[j][c]` scales a contiguous vector of
/// weights; a shape's three output blocks are summed in registers, one vector of
/// `i` at a time, and written once. The sums run over `j = 0, 1, …` in order, with
/// separate multiply and add (no FMA), so every SIMD level gives the same bits as
/// the obvious loop. One `pulp` source at the `lasesom_kernels::simd` level ([`simd`]),
/// shapes split into chunks of [`SHARED_CHUNK`] over the rayon pool. The output is
/// written once, never zeroed first: on the anchors' workload (8,248 curves,
/// `N = 1…10`, 24 MB of coefficients) zeroing and then adding into it cost as much
/// as the products.
///
/// # Shapes
/// `pi` is `m × q`; `shapes` are `p` shapes of `q` points.
fn apply_shared_pinv(level: SimdLevel, pi: &[f64], m: usize, q: usize, shapes: &[Shape]) -> Mat {
    let mp = m.div_ceil(PINV_PAD) * PINV_PAD;
    let mut pit = vec![0.0; q * mp];
    for i in 0..m {
        for j in 0..q {
            pit[j * mp + i] = pi[i * q + j];
        }
    }
    let (p, nf) = (shapes.len(), 3 * m);
    let mut data: Vec<f64> = Vec::with_capacity(p * nf);
    lasesom_kernels::advise_huge_pages(data.as_ptr() as usize, p * nf * size_of::<f64>());
    data.spare_capacity_mut()[..p * nf]
        .par_chunks_mut(SHARED_CHUNK * nf)
        .zip(shapes.par_chunks(SHARED_CHUNK))
        .for_each(|(rows, chunk)| {
            simd::dispatch_at(
                level,
                SharedPinvOp {
                    pit: &pit,
                    m,
                    mp,
                    shapes: chunk,
                    rows,
                },
            );
        });
    // SAFETY: the kernel wrote all `p · nf` values (every row of every chunk).
    unsafe { data.set_len(p * nf) };
    Mat {
        rows: p,
        cols: nf,
        data,
    }
}

/// The kernel of [`apply_shared_pinv`] on one chunk of shapes.
struct SharedPinvOp<'a> {
    /// `q × mp`, the transposed pseudo-inverse, zero padded.
    pit: &'a [f64],
    m: usize,
    mp: usize,
    shapes: &'a [Shape],
    /// `shapes.len() × 3m`, written in full.
    rows: &'a mut [MaybeUninit<f64>],
}

impl pulp::WithSimd for SharedPinvOp<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: Simd>(self, s: S) {
        let Self {
            pit,
            m,
            mp,
            shapes,
            rows,
        } = self;
        let nv = mp / S::F64_LANES;
        let mut buf = vec![0.0f64; 3 * mp];
        for (row, shape) in rows.chunks_exact_mut(3 * m).zip(shapes) {
            // blocks of up to 4 vectors × 3 axes: 12 independent sums hide the
            // latency of the adds
            let mut v0 = 0;
            while v0 < nv {
                match nv - v0 {
                    1 => shared_pinv_block::<S, 1>(s, pit, mp, shape, v0, &mut buf),
                    2 | 3 => shared_pinv_block::<S, 2>(s, pit, mp, shape, v0, &mut buf),
                    _ => shared_pinv_block::<S, 4>(s, pit, mp, shape, v0, &mut buf),
                }
                v0 += match nv - v0 {
                    1 => 1,
                    2 | 3 => 2,
                    _ => 4,
                };
            }
            for (out, b) in row.chunks_exact_mut(m).zip(buf.chunks_exact(mp)) {
                for (o, &x) in out.iter_mut().zip(b) {
                    o.write(x);
                }
            }
        }
    }
}

/// Vectors `v0 .. v0 + B` of a shape's three output blocks (`buf`: `3 × mp`).
#[inline(always)]
fn shared_pinv_block<S: Simd, const B: usize>(
    s: S,
    pit: &[f64],
    mp: usize,
    shape: &[Point],
    v0: usize,
    buf: &mut [f64],
) {
    let zero = s.splat_f64s(0.0);
    let mut acc = [[zero; B]; 3];
    for (pt, w) in shape.iter().zip(pit.chunks_exact(mp)) {
        let w = &S::as_simd_f64s(w).0[v0..v0 + B];
        for (c, acc_c) in acc.iter_mut().enumerate() {
            let y = s.splat_f64s(pt[c]);
            for (a, &wv) in acc_c.iter_mut().zip(w) {
                *a = s.add_f64s(*a, s.mul_f64s(wv, y));
            }
        }
    }
    for (c, acc_c) in acc.iter().enumerate() {
        let out = &mut S::as_mut_simd_f64s(&mut buf[c * mp..(c + 1) * mp]).0[v0..v0 + B];
        out.copy_from_slice(acc_c);
    }
}

fn rename(e: FeatureError, s: usize) -> FeatureError {
    match e {
        FeatureError::DegenerateCurve { .. } => FeatureError::DegenerateCurve {
            what: format!("shape {s}"),
        },
        FeatureError::NonFinite { index, axis, .. } => FeatureError::NonFinite {
            what: format!("shape {s}"),
            index,
            axis,
        },
        other => other,
    }
}

/// Checks a batch of shapes (non-empty, equal marker count, finite); returns `q`.
pub(crate) fn validate_batch(what: &str, shapes: &[Shape]) -> Result<usize> {
    let first = shapes.first().ok_or_else(|| FeatureError::Empty {
        what: format!("{what}: no shapes"),
    })?;
    let q = first.len();
    if q == 0 {
        return Err(FeatureError::Empty {
            what: format!("{what}: shape 0"),
        });
    }
    for (s, sh) in shapes.iter().enumerate() {
        if sh.len() != q {
            return Err(CoreError::Dim {
                what: format!(
                    "{what}: markers in shape {s} (all shapes must have as many as shape 0)"
                ),
                expected: q,
                got: sh.len(),
            }
            .into());
        }
        // the label is formatted only for a bad shape (it was 15-20 % of a uniform fit)
        if !all_finite(sh) {
            check_finite(&format!("{what}: shape {s}"), sh)?;
        }
    }
    Ok(q)
}

/// Whether every coordinate is finite: an OR over the exponent tests of the bits,
/// with no early exit, so that it vectorises (`all(is_finite)` did not, and was 7 %
/// of a uniform batch fit).
fn all_finite(shape: &[Point]) -> bool {
    const EXP: u64 = 0x7ff0_0000_0000_0000;
    let bad = shape
        .as_flattened()
        .iter()
        .fold(0u64, |acc, v| acc | u64::from(v.to_bits() & EXP == EXP));
    bad == 0
}

#[inline]
fn eval_with_basis(coeffs: &[f64], b: &[f64]) -> Point {
    let m = b.len();
    let mut p = [0.0; 3];
    for (c, pc) in p.iter_mut().enumerate() {
        *pc = coeffs[c * m..(c + 1) * m]
            .iter()
            .zip(b)
            .map(|(x, y)| x * y)
            .sum();
    }
    p
}

/// The fit of one shape.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FourierFit {
    /// The settings used.
    pub config: FourierConfig,
    /// Coefficient row (`3·m`, layout in the module docs).
    pub coeffs: Vec<f64>,
    /// The marker parameters `l_j` used in the fit (`q`).
    pub params: Vec<f64>,
}

impl FourierFit {
    /// The series at `l`.
    pub fn evaluate(&self, l: f64) -> Point {
        self.config.evaluate(&self.coeffs, l)
    }

    /// The series at the fitted markers' parameters (`q × 3`).
    pub fn reconstruct_markers(&self) -> Shape {
        self.config
            .reconstruct(&self.coeffs, &self.params)
            .expect("row length matches config")
    }
}

/// Fits of a batch of shapes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FourierBatch {
    /// The settings used.
    pub config: FourierConfig,
    /// One coefficient row per shape (`p × 3m`): the feature matrix.
    pub coeffs: Mat,
    /// Marker parameters used in the fits.
    pub params: BatchParams,
}

/// The marker parameters of a batch fit.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BatchParams {
    /// One parameter vector (`q`) shared by all shapes ([`Parametrisation::Uniform`]).
    Shared(Vec<f64>),
    /// One row per shape (`p × q`, [`Parametrisation::ChordLength`]).
    PerShape(Mat),
}

impl FourierBatch {
    /// The parameters `l_j` of shape `s` (`q`).
    ///
    /// # Panics
    /// If `s` is out of range for a per-shape batch.
    pub fn params(&self, s: usize) -> &[f64] {
        match &self.params {
            BatchParams::Shared(v) => v,
            BatchParams::PerShape(m) => m.row(s),
        }
    }

    /// The series of shape `s` at its own marker parameters (`q × 3`).
    pub fn reconstruct_markers(&self, s: usize) -> Shape {
        self.config
            .reconstruct(self.coeffs.row(s), self.params(s))
            .expect("row length matches config")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The obvious loop: `coeffs[s][c·m + i] = Σ_j pi[i][j]·y_s[j][c]`, j in order.
    fn shared_pinv_oracle(pi: &[f64], m: usize, q: usize, shapes: &[Shape]) -> Vec<f64> {
        let mut out = vec![0.0; shapes.len() * 3 * m];
        for (s, shape) in shapes.iter().enumerate() {
            for c in 0..3 {
                for i in 0..m {
                    let mut acc = 0.0;
                    for j in 0..q {
                        acc += pi[i * q + j] * shape[j][c];
                    }
                    out[s * 3 * m + c * m + i] = acc;
                }
            }
        }
        out
    }

    /// Seeded pseudo-random values in [-1, 1) (a 64-bit LCG; no rand dependency).
    fn values(n: usize, seed: u64) -> Vec<f64> {
        let mut x = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (0..n)
            .map(|_| {
                x = x
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                (x >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
            })
            .collect()
    }

    #[test]
    fn shared_pinv_kernel_is_bit_identical_to_the_obvious_loop_at_every_level() {
        // several chunks plus a partial one; m odd and even, q below and above m,
        // m a multiple of the padding and not
        for (m, q, p) in [
            (8, 5, 40),
            (17, 3, 9),
            (21usize, 8usize, 2 * SHARED_CHUNK + 37),
            (4, 30, 300),
            (1, 1, 3),
        ] {
            let pi = values(m * q, m as u64);
            let shapes: Vec<Shape> = values(p * q * 3, 7 + q as u64)
                .chunks_exact(q * 3)
                .map(|v| v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect())
                .collect();
            let want = shared_pinv_oracle(&pi, m, q, &shapes);
            for level in simd::available_levels() {
                let got = apply_shared_pinv(level, &pi, m, q, &shapes);
                assert_eq!((got.rows, got.cols), (p, 3 * m));
                assert_eq!(got.data, want, "level {level}, m={m} q={q} p={p}");
            }
        }
    }
}
