//! Principal component analysis by eigen-decomposition of the covariance matrix.
//!
//! The covariance `C = (X − μ)ᵀ(X − μ) / (n − 1)` is accumulated in one pass over
//! the rows (blocked, symmetric, `gemm` kernels, parallel over row chunks with rayon, each chunk
//! centred on a pilot row so that large means cost no precision), then the leading
//! eigenpairs are found either by a full symmetric eigen-decomposition (small `d`)
//! or by subspace iteration with Rayleigh–Ritz on `C` (large `d`, where only the
//! leading `k ≪ d` pairs are needed). The results follow scikit-learn's
//! conventions: `explained_variance` are eigenvalues of `C` (divisor `n − 1`), the
//! ratios divide by `trace(C)`, and each component's largest-magnitude entry is
//! positive.

use nalgebra::{DMatrix, SymmetricEigen};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::config::LatentSize;
use crate::ModelError;
use lasesom_core::{CoreError, Mat};
use lasesom_kernels::gemm::{gemm_strided, Parallelism, View, ViewMut};

/// A fitted PCA model: `y = P (x − μ)` (optionally whitened), `x_rec = Pᵀ y + μ`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pca {
    /// Feature means `μ`, length `d`.
    pub mean: Vec<f64>,
    /// Principal axes, `k × d` row-major (rows orthonormal).
    pub components: Mat,
    /// Variance along each axis (eigenvalues of the covariance, divisor `n − 1`), length `k`.
    pub explained_variance: Vec<f64>,
    /// `explained_variance / total_variance`, length `k`.
    pub explained_variance_ratio: Vec<f64>,
    /// Total variance `trace(C)` of the training data.
    pub total_variance: f64,
    /// Number of training rows.
    pub n_samples: usize,
    /// Whether [`Pca::transform`] divides by `sqrt(explained_variance)`.
    pub whiten: bool,
}

/// Options of [`Pca::fit`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PcaConfig {
    /// Number of components, or a variance threshold.
    pub latent: LatentSize,
    /// Scale codes to unit variance.
    pub whiten: bool,
}

impl Default for PcaConfig {
    fn default() -> Self {
        Self {
            latent: LatentSize::Fixed(4),
            whiten: false,
        }
    }
}

/// Rows per chunk of the covariance accumulation (1,024 measured slower on
/// 100,000 × 1,536: 4.2–4.4 vs 3.7–4.0 s).
const CHUNK_ROWS: usize = 512;
/// Column block of the symmetric block product: each chunk takes one product
/// per block row, `C[i, i..] += B[:, i]ᵀ B[:, i..]` (the block triangle,
/// `(1 + 1/blocks) / 2` of the full product). On the AVX2 EPYC, 2 threads,
/// 100,000 × 1,536, alternated with the old code (one product per block pair,
/// 256 columns, so each block was packed 7 times per chunk): 5.14–5.20 → 4.54–5.37 s
/// medians over 3 rounds (3.94–3.97 → 3.69–3.97 s in a faster window); 128 against
/// 256 columns 3.99–4.04 vs 4.08–4.21 s.
const COL_BLOCK: usize = 128;
/// Up to this dimension the full symmetric eigen-decomposition is used.
const FULL_EIGEN_MAX_D: usize = 384;

impl Pca {
    /// Fits a PCA to the rows of `x` (`n × d`, one sample per row).
    ///
    /// # Shapes
    /// `x`: `n × d` with `n ≥ 2`; the result has `k` components of length `d`.
    ///
    /// # Errors
    /// [`ModelError::InvalidData`] for fewer than two rows, zero columns, non-finite
    /// values or zero total variance; [`ModelError::InvalidConfig`] for `k = 0`,
    /// `k > min(n, d)` or a threshold outside `(0, 1]`.
    pub fn fit(x: &Mat, cfg: &PcaConfig) -> Result<Self, ModelError> {
        let (n, d) = (x.rows, x.cols);
        if n < 2 || d == 0 {
            return Err(ModelError::InvalidData(format!(
                "PCA needs at least 2 rows and 1 column, got {n} x {d}"
            )));
        }
        if let Some(i) = x.data.iter().position(|v| !v.is_finite()) {
            return Err(ModelError::InvalidData(format!(
                "PCA input has a non-finite value at row {}, column {}",
                i / d,
                i % d
            )));
        }
        let max_k = n.min(d);
        match cfg.latent {
            LatentSize::Fixed(k) if k == 0 || k > max_k => {
                return Err(ModelError::InvalidConfig(format!(
                    "PCA latent size {k} must be in 1..={max_k} (min of {n} rows and {d} features)"
                )))
            }
            LatentSize::Auto(f) if !(f > 0.0 && f <= 1.0) => {
                return Err(ModelError::InvalidConfig(format!(
                    "PCA variance threshold {f} must be in (0, 1]"
                )))
            }
            _ => {}
        }
        let cov = covariance(x);
        let total: f64 = (0..d).map(|i| cov.mean_free[i * d + i]).sum();
        if total <= 0.0 || !total.is_finite() {
            return Err(ModelError::InvalidData(
                "PCA input has zero total variance (all rows equal)".into(),
            ));
        }
        let (vals, vecs) = leading_eigenpairs(&cov.mean_free, d, cfg.latent, total, max_k);
        let k = vals.len();
        let mut components = Mat::zeros(k, d);
        for (c, v) in vecs.iter().enumerate() {
            // sklearn's svd_flip on Vt: the largest |entry| of each component is positive
            let (mut best, mut sign) = (0.0f64, 1.0);
            for &e in v {
                if e.abs() > best {
                    best = e.abs();
                    sign = e.signum();
                }
            }
            for (o, &e) in components.row_mut(c).iter_mut().zip(v) {
                *o = e * sign;
            }
        }
        let ratio = vals.iter().map(|v| v / total).collect();
        Ok(Self {
            mean: cov.mean,
            components,
            explained_variance: vals,
            explained_variance_ratio: ratio,
            total_variance: total,
            n_samples: n,
            whiten: cfg.whiten,
        })
    }

    /// Latent dimension `k`.
    pub fn n_components(&self) -> usize {
        self.components.rows
    }

    /// Feature dimension `d`.
    pub fn n_features(&self) -> usize {
        self.components.cols
    }

    /// Projects rows of `x` onto the components: `Y = (X − μ) Pᵀ` (divided by
    /// `sqrt(explained_variance)` when whitening).
    ///
    /// # Shapes
    /// `x`: `n × d` → `n × k`.
    ///
    /// # Errors
    /// [`CoreError::Dim`] when `x` does not have `d` columns.
    pub fn transform(&self, x: &Mat) -> Result<Mat, ModelError> {
        let (k, d) = (self.n_components(), self.n_features());
        if x.cols != d {
            return Err(CoreError::Dim {
                what: "PCA transform input columns".into(),
                expected: d,
                got: x.cols,
            }
            .into());
        }
        let scale: Vec<f64> = self
            .explained_variance
            .iter()
            .map(|&v| {
                if self.whiten {
                    1.0 / v.max(f64::MIN_POSITIVE).sqrt()
                } else {
                    1.0
                }
            })
            .collect();
        let mut out = Mat::zeros(x.rows, k);
        out.data
            .par_chunks_mut(k)
            .zip(x.data.par_chunks(d))
            .for_each(|(o, row)| {
                for c in 0..k {
                    let p = self.components.row(c);
                    let mut s = 0.0;
                    for j in 0..d {
                        s += (row[j] - self.mean[j]) * p[j];
                    }
                    o[c] = s * scale[c];
                }
            });
        Ok(out)
    }

    /// Maps codes back to feature space: `X_rec = Y P + μ` (re-scaling whitened codes).
    ///
    /// # Shapes
    /// `y`: `n × k` → `n × d`.
    ///
    /// # Errors
    /// [`CoreError::Dim`] when `y` does not have `k` columns.
    pub fn inverse_transform(&self, y: &Mat) -> Result<Mat, ModelError> {
        let (k, d) = (self.n_components(), self.n_features());
        if y.cols != k {
            return Err(CoreError::Dim {
                what: "PCA inverse input columns".into(),
                expected: k,
                got: y.cols,
            }
            .into());
        }
        let p = self.scaled_components();
        let mut out = Mat::zeros(y.rows, d);
        out.data
            .par_chunks_mut(d)
            .zip(y.data.par_chunks(k))
            .for_each(|(o, code)| {
                o.copy_from_slice(&self.mean);
                for (c, &yc) in code.iter().enumerate() {
                    for (oj, &pj) in o.iter_mut().zip(p.row(c)) {
                        *oj += yc * pj;
                    }
                }
            });
        Ok(out)
    }

    /// The rows of `P` as used by [`Pca::inverse_transform`]: multiplied by
    /// `sqrt(explained_variance)` when whitening, so that `x = yᵀ P' + μ`.
    pub fn scaled_components(&self) -> Mat {
        let mut p = self.components.clone();
        if self.whiten {
            for c in 0..p.rows {
                let s = self.explained_variance[c].sqrt();
                p.row_mut(c).iter_mut().for_each(|v| *v *= s);
            }
        }
        p
    }

    /// Variance left out by the `k` components: `total − Σ explained_variance`.
    /// Equals the mean squared reconstruction error per row × `n/(n − 1)` summed over features.
    pub fn discarded_variance(&self) -> f64 {
        self.total_variance - self.explained_variance.iter().sum::<f64>()
    }
}

struct Covariance {
    mean: Vec<f64>,
    /// `d × d` row-major covariance (divisor `n − 1`), both triangles filled.
    mean_free: Vec<f64>,
}

/// One pass over the rows: per chunk, rows are centred on a pilot row (row 0) into a
/// small buffer and `BᵀB` is accumulated on the upper block triangle, one `gemm`
/// product per block row. The shift is
/// removed at the end with `C = (S − s sᵀ/n)/(n − 1)`, `s = Σ (x − x₀)`.
fn covariance(x: &Mat) -> Covariance {
    let (n, d) = (x.rows, x.cols);
    let pilot: Vec<f64> = x.row(0).to_vec();
    let blocks: Vec<(usize, usize)> = (0..d)
        .step_by(COL_BLOCK)
        .map(|s| (s, (s + COL_BLOCK).min(d)))
        .collect();
    // one accumulator per thread (a rayon `fold` would allocate one per split: d² zeros each)
    let threads = rayon::current_num_threads()
        .max(1)
        .min(n.div_ceil(CHUNK_ROWS));
    let rows_per = n.div_ceil(threads);
    let parts: Vec<(Vec<f64>, Vec<f64>)> = (0..threads)
        .into_par_iter()
        .map(|t| {
            let (r0, r1) = ((t * rows_per).min(n), ((t + 1) * rows_per).min(n));
            let mut acc = vec![0.0f64; d * d];
            let mut sum = vec![0.0f64; d];
            let mut buf = Vec::<f64>::with_capacity(CHUNK_ROWS * d);
            for chunk in x.data[r0 * d..r1 * d].chunks(CHUNK_ROWS * d) {
                let rows = chunk.len() / d;
                buf.clear();
                buf.extend_from_slice(chunk);
                for r in buf.chunks_exact_mut(d) {
                    for ((v, p), s) in r.iter_mut().zip(&pilot).zip(sum.iter_mut()) {
                        *v -= p;
                        *s += *v;
                    }
                }
                for &(i0, i1) in &blocks {
                    // acc[i0..i1, i0..d] += buf[:, i0..i1]ᵀ buf[:, i0..d]: one product
                    // per block row (each column block packed once as the left side)
                    gemm_strided(
                        View::strided(&buf[i0..], i1 - i0, rows, 1, d),
                        View::strided(&buf[i0..], rows, d - i0, d, 1),
                        1.0,
                        ViewMut::strided(&mut acc[i0 * d + i0..], i1 - i0, d - i0, d, 1),
                        Parallelism::None,
                    );
                }
            }
            (acc, sum)
        })
        .collect();
    let (mut s, sum) = parts
        .into_iter()
        .reduce(|(mut a, mut s), (b, t)| {
            a.iter_mut().zip(&b).for_each(|(x, y)| *x += y);
            s.iter_mut().zip(&t).for_each(|(x, y)| *x += y);
            (a, s)
        })
        .expect("at least one part");
    let nf = n as f64;
    let mean: Vec<f64> = pilot.iter().zip(&sum).map(|(p, s)| p + s / nf).collect();
    for i in 0..d {
        for j in i..d {
            let v = (s[i * d + j] - sum[i] * sum[j] / nf) / (nf - 1.0);
            s[i * d + j] = v;
            s[j * d + i] = v;
        }
    }
    Covariance { mean, mean_free: s }
}

/// Leading eigenpairs of the symmetric `d × d` matrix `c`, in descending order,
/// as many as `latent` asks for (for a threshold: the fewest whose sum reaches
/// `f · total`).
fn leading_eigenpairs(
    c: &[f64],
    d: usize,
    latent: LatentSize,
    total: f64,
    max_k: usize,
) -> (Vec<f64>, Vec<Vec<f64>>) {
    let pick = |vals: &[f64]| -> usize {
        match latent {
            LatentSize::Fixed(k) => k,
            LatentSize::Auto(f) => {
                let mut acc = 0.0;
                for (i, v) in vals.iter().enumerate() {
                    acc += v;
                    // tiny slack so that f = 1.0 is reachable despite rounding
                    if acc >= f * total * (1.0 - 1e-12) {
                        return (i + 1).min(max_k);
                    }
                }
                vals.len().min(max_k)
            }
        }
    };
    let mut want = match latent {
        LatentSize::Fixed(k) => k,
        LatentSize::Auto(_) => 8.min(d),
    };
    if d > FULL_EIGEN_MAX_D && want <= d / 8 {
        // (a `None` means slow convergence: fall back to the full solver)
        while let Some((vals, vecs)) = subspace_iteration(c, d, want) {
            let k = pick(&vals);
            let enough =
                matches!(latent, LatentSize::Fixed(_)) || k < vals.len() || vals.len() >= max_k;
            if enough {
                return (vals[..k].to_vec(), vecs[..k].to_vec());
            }
            want = (want * 2).min(d).min(max_k);
            if want > d / 4 {
                break; // a large fraction of the spectrum: the full solver is cheaper
            }
        }
    }
    let eig = SymmetricEigen::new(DMatrix::from_row_slice(d, d, c));
    let mut order: Vec<usize> = (0..d).collect();
    order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    let vals: Vec<f64> = order.iter().map(|&i| eig.eigenvalues[i].max(0.0)).collect();
    let k = pick(&vals);
    let vecs = order[..k]
        .iter()
        .map(|&i| eig.eigenvectors.column(i).iter().copied().collect())
        .collect();
    (vals[..k].to_vec(), vecs)
}

/// Subspace iteration with Rayleigh–Ritz for the `k` leading eigenpairs of the
/// symmetric positive semi-definite `c`; `None` if it has not converged to a
/// residual `‖C v − λ v‖ ≤ 1e-10 λ₁` within the iteration cap.
fn subspace_iteration(c: &[f64], d: usize, k: usize) -> Option<(Vec<f64>, Vec<Vec<f64>>)> {
    let l = (2 * k + 8).min(d);
    let cm = DMatrix::from_row_slice(d, d, c); // symmetric: row/column major agree
                                               // deterministic start: a fixed pseudo-random block (SplitMix64)
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut next = || {
        state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    let mut v = DMatrix::from_fn(d, l, |_, _| next());
    v = v.qr().q();
    for _ in 0..2000 {
        let w = &cm * &v;
        let q = w.qr().q();
        let cq = &cm * &q;
        let h = q.transpose() * &cq;
        let eig = SymmetricEigen::new(h);
        let mut order: Vec<usize> = (0..l).collect();
        order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
        let mut s = DMatrix::zeros(l, l);
        for (j, &i) in order.iter().enumerate() {
            s.set_column(j, &eig.eigenvectors.column(i));
        }
        v = &q * &s;
        let cv = &cq * &s;
        let lam: Vec<f64> = order.iter().map(|&i| eig.eigenvalues[i]).collect();
        let scale = lam[0].abs().max(f64::MIN_POSITIVE);
        let converged =
            (0..k).all(|j| (cv.column(j) - v.column(j) * lam[j]).norm() <= 1e-10 * scale);
        if converged {
            let vals = lam[..k].iter().map(|v| v.max(0.0)).collect();
            let vecs = (0..k)
                .map(|j| v.column(j).iter().copied().collect())
                .collect();
            return Some((vals, vecs));
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// `n × d` data of exact rank `r` (plus a mean offset), with known variances.
    fn low_rank(n: usize, d: usize, r: usize, seed: u64) -> Mat {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let basis: Vec<Vec<f64>> = (0..r)
            .map(|_| (0..d).map(|_| rng.random::<f64>() - 0.5).collect())
            .collect();
        let mut x = Mat::zeros(n, d);
        for i in 0..n {
            let row = x.row_mut(i);
            for (j, v) in row.iter_mut().enumerate() {
                *v = 3.0 + j as f64 * 0.1;
            }
            for (b, bv) in basis.iter().enumerate() {
                let s = (rng.random::<f64>() - 0.5) * (r - b) as f64;
                for (v, e) in row.iter_mut().zip(bv) {
                    *v += s * e;
                }
            }
        }
        x
    }

    /// Slow oracle: covariance by the textbook two-pass formula.
    fn naive_cov(x: &Mat) -> Vec<f64> {
        let (n, d) = (x.rows, x.cols);
        let mean: Vec<f64> = (0..d)
            .map(|j| (0..n).map(|i| x.get(i, j)).sum::<f64>() / n as f64)
            .collect();
        let mut c = vec![0.0; d * d];
        for i in 0..n {
            for a in 0..d {
                for b in 0..d {
                    c[a * d + b] += (x.get(i, a) - mean[a]) * (x.get(i, b) - mean[b]);
                }
            }
        }
        c.iter().map(|v| v / (n as f64 - 1.0)).collect()
    }

    #[test]
    fn blocked_covariance_matches_two_pass_formula() {
        // d > COL_BLOCK and n > CHUNK_ROWS so several blocks and chunks are used
        let x = low_rank(700, 300, 7, 1);
        let c = covariance(&x);
        let oracle = naive_cov(&x);
        let max = oracle.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        for (a, b) in c.mean_free.iter().zip(&oracle) {
            assert!((a - b).abs() <= 1e-12 * max, "{a} vs {b}");
        }
    }

    #[test]
    fn exact_on_known_rank_data() {
        let x = low_rank(500, 40, 3, 2);
        let p = Pca::fit(
            &x,
            &PcaConfig {
                latent: LatentSize::Fixed(3),
                whiten: false,
            },
        )
        .unwrap();
        let s: f64 = p.explained_variance_ratio.iter().sum();
        assert!(
            (s - 1.0).abs() < 1e-12,
            "rank-3 data: 3 components explain everything, got {s}"
        );
        let rec = p.inverse_transform(&p.transform(&x).unwrap()).unwrap();
        let err = rec
            .data
            .iter()
            .zip(&x.data)
            .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
        assert!(err < 1e-10, "exact reconstruction, max error {err}");
        // auto:0.999999 picks exactly the rank
        let p = Pca::fit(
            &x,
            &PcaConfig {
                latent: LatentSize::Auto(0.999_999),
                whiten: false,
            },
        )
        .unwrap();
        assert_eq!(p.n_components(), 3);
        // orthonormal components
        let g = p.components.matmul_t(&p.components);
        for i in 0..3 {
            for j in 0..3 {
                assert!((g.get(i, j) - if i == j { 1.0 } else { 0.0 }).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn subspace_path_matches_full_eigen_path() {
        // d above FULL_EIGEN_MAX_D takes the subspace iteration; compare with a full solve
        let x = low_rank(600, 420, 6, 3);
        let p = Pca::fit(
            &x,
            &PcaConfig {
                latent: LatentSize::Fixed(4),
                whiten: false,
            },
        )
        .unwrap();
        let cov = naive_cov(&x);
        let eig = SymmetricEigen::new(DMatrix::from_row_slice(420, 420, &cov));
        let mut vals: Vec<f64> = eig.eigenvalues.iter().copied().collect();
        vals.sort_by(|a, b| b.total_cmp(a));
        for (a, b) in p.explained_variance.iter().zip(&vals) {
            assert!((a - b).abs() <= 1e-10 * vals[0], "{a} vs {b}");
        }
        let p = Pca::fit(
            &x,
            &PcaConfig {
                latent: LatentSize::Auto(0.95),
                whiten: false,
            },
        )
        .unwrap();
        let tot: f64 = vals.iter().sum();
        let mut acc = 0.0;
        let k = vals.iter().position(|v| {
            acc += v;
            acc >= 0.95 * tot
        });
        assert_eq!(Some(p.n_components() - 1), k);
    }

    #[test]
    fn whitened_codes_have_identity_covariance() {
        let x = low_rank(400, 12, 5, 4);
        let p = Pca::fit(
            &x,
            &PcaConfig {
                latent: LatentSize::Fixed(4),
                whiten: true,
            },
        )
        .unwrap();
        let y = p.transform(&x).unwrap();
        let c = naive_cov(&y);
        for i in 0..4 {
            for j in 0..4 {
                let want = if i == j { 1.0 } else { 0.0 };
                assert!(
                    (c[i * 4 + j] - want).abs() < 1e-10,
                    "cov[{i},{j}] = {}",
                    c[i * 4 + j]
                );
            }
        }
        // whitened inverse still reconstructs the projection
        let rec = p.inverse_transform(&y).unwrap();
        let p2 = Pca {
            whiten: false,
            ..p.clone()
        };
        let rec2 = p2.inverse_transform(&p2.transform(&x).unwrap()).unwrap();
        for (a, b) in rec.data.iter().zip(&rec2.data) {
            assert!((a - b).abs() < 1e-10);
        }
    }

    #[test]
    fn reconstruction_error_equals_discarded_variance() {
        let mut x = low_rank(800, 10, 6, 5);
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        x.data
            .iter_mut()
            .for_each(|v| *v += 0.01 * (rng.random::<f64>() - 0.5));
        let p = Pca::fit(
            &x,
            &PcaConfig {
                latent: LatentSize::Fixed(3),
                whiten: false,
            },
        )
        .unwrap();
        let rec = p.inverse_transform(&p.transform(&x).unwrap()).unwrap();
        let sse: f64 = rec
            .data
            .iter()
            .zip(&x.data)
            .map(|(a, b)| (a - b) * (a - b))
            .sum();
        let per_row = sse / (x.rows as f64 - 1.0);
        let disc = p.discarded_variance();
        assert!((per_row - disc).abs() <= 1e-9 * disc, "{per_row} vs {disc}");
    }

    #[test]
    fn bad_input_is_rejected() {
        let x = low_rank(10, 4, 2, 6);
        assert!(matches!(
            Pca::fit(
                &x,
                &PcaConfig {
                    latent: LatentSize::Fixed(5),
                    whiten: false
                }
            ),
            Err(ModelError::InvalidConfig(_))
        ));
        assert!(matches!(
            Pca::fit(
                &x,
                &PcaConfig {
                    latent: LatentSize::Auto(1.5),
                    whiten: false
                }
            ),
            Err(ModelError::InvalidConfig(_))
        ));
        let mut y = x.clone();
        y.data[5] = f64::NAN;
        let e = Pca::fit(&y, &PcaConfig::default()).unwrap_err().to_string();
        assert!(e.contains("row 1, column 1"), "{e}");
        let flat = Mat::new(3, 2, vec![1.0; 6]).unwrap();
        assert!(Pca::fit(
            &flat,
            &PcaConfig {
                latent: LatentSize::Fixed(1),
                whiten: false
            }
        )
        .is_err());
        let p = Pca::fit(
            &x,
            &PcaConfig {
                latent: LatentSize::Fixed(2),
                whiten: false,
            },
        )
        .unwrap();
        assert!(matches!(
            p.transform(&Mat::zeros(1, 3)),
            Err(ModelError::Core(CoreError::Dim { .. }))
        ));
    }
}
