//! Small dense least-squares solvers for the Fourier fits.
//!
//! * [`pinv`]: SVD (one-sided Jacobi) pseudo-inverse (minimum-norm least squares), optionally ridge
//!   regularised: `A⁺ = V diag(σ / (σ² + λ)) Uᵀ`; with `λ = 0` singular values below
//!   `ε · max(q, m) · σ_max` are dropped (numpy `lstsq(rcond=None)`).
//! * [`solve_small`]: the same solution through the smaller Gram matrix and a
//!   Cholesky factorisation (`(AᵀA + λI) c = Aᵀy` when `q ≥ m`, `c = Aᵀ (AAᵀ + λI)⁻¹ y`
//!   when `q < m`, the minimum-norm solution), with a fallback to [`pinv`] when the Gram
//!   matrix is numerically singular. Used per shape when each shape has its own design.

use crate::error::{FeatureError, Result};

/// One-sided (Hestenes) Jacobi SVD of the `r × c` matrix given as `c` columns of
/// length `r` (`r ≥ c`). On return the columns are `u_k σ_k` and `v` (`c × c`,
/// column-major: column `k` is `v_k`) holds the right singular vectors.
///
/// Jacobi is used instead of a bidiagonalising SVD because it stays accurate when
/// singular values are repeated, which is the rule for Fourier designs on uniform
/// samples (all singular values equal to √(q/2) or √q).
fn jacobi_svd(cols: &mut [Vec<f64>], v: &mut [Vec<f64>]) -> Result<()> {
    let c = cols.len();
    for (k, vk) in v.iter_mut().enumerate() {
        vk.iter_mut()
            .enumerate()
            .for_each(|(i, x)| *x = if i == k { 1.0 } else { 0.0 });
    }
    let tol = f64::EPSILON * 4.0;
    for _sweep in 0..80 {
        let mut rotated = false;
        for p in 0..c {
            for q in p + 1..c {
                let (alpha, beta, gamma) = {
                    let (bp, bq) = (&cols[p], &cols[q]);
                    let mut a = 0.0;
                    let mut b = 0.0;
                    let mut g = 0.0;
                    for (x, y) in bp.iter().zip(bq) {
                        a += x * x;
                        b += y * y;
                        g += x * y;
                    }
                    (a, b, g)
                };
                if gamma == 0.0 || gamma.abs() <= tol * (alpha * beta).sqrt() {
                    continue;
                }
                rotated = true;
                let zeta = (beta - alpha) / (2.0 * gamma);
                let t = zeta.signum() / (zeta.abs() + (1.0 + zeta * zeta).sqrt());
                let cs = 1.0 / (1.0 + t * t).sqrt();
                let sn = cs * t;
                let (lo, hi) = cols.split_at_mut(q);
                for (x, y) in lo[p].iter_mut().zip(hi[0].iter_mut()) {
                    let (xp, yq) = (*x, *y);
                    *x = cs * xp - sn * yq;
                    *y = sn * xp + cs * yq;
                }
                let (lo, hi) = v.split_at_mut(q);
                for (x, y) in lo[p].iter_mut().zip(hi[0].iter_mut()) {
                    let (xp, yq) = (*x, *y);
                    *x = cs * xp - sn * yq;
                    *y = sn * xp + cs * yq;
                }
            }
        }
        if !rotated {
            return Ok(());
        }
    }
    Err(FeatureError::Numerical(
        "Jacobi SVD of the Fourier design matrix did not converge in 80 sweeps".into(),
    ))
}

/// Pseudo-inverse of the `q × m` row-major matrix `a`, returned `m × q` row-major.
pub(crate) fn pinv(a: &[f64], q: usize, m: usize, ridge: f64) -> Result<Vec<f64>> {
    // work on the tall orientation B (r × c, r ≥ c): B = A if q ≥ m, else Aᵀ
    let wide = q < m;
    let (r, c) = if wide { (m, q) } else { (q, m) };
    let at = |i: usize, j: usize| if wide { a[j * m + i] } else { a[i * m + j] }; // B[i, j]
    let mut cols: Vec<Vec<f64>> = (0..c).map(|j| (0..r).map(|i| at(i, j)).collect()).collect();
    let mut v: Vec<Vec<f64>> = vec![vec![0.0; c]; c];
    jacobi_svd(&mut cols, &mut v)?;
    let sig: Vec<f64> = cols
        .iter()
        .map(|b| b.iter().map(|x| x * x).sum::<f64>().sqrt())
        .collect();
    let smax = sig.iter().cloned().fold(0.0f64, f64::max);
    let cut = f64::EPSILON * (q.max(m) as f64) * smax;
    // B = Σ σ_k u_k v_kᵀ, B⁺ = Σ w_k v_k u_kᵀ with u_k = b_k / σ_k
    let mut out = vec![0.0; m * q];
    for k in 0..c {
        let s = sig[k];
        if s == 0.0 {
            continue;
        }
        let w = if ridge > 0.0 {
            s / (s * s + ridge)
        } else if s > cut {
            1.0 / s
        } else {
            0.0
        };
        if w == 0.0 {
            continue;
        }
        let f = w / s;
        // A⁺ (m × q): tall: A⁺ = B⁺ = Σ f v_k b_kᵀ ; wide: A⁺ = (B⁺)ᵀ = Σ f b_k v_kᵀ
        for i in 0..m {
            for j in 0..q {
                let x = if wide {
                    cols[k][i] * v[k][j]
                } else {
                    v[k][i] * cols[k][j]
                };
                out[i * q + j] += f * x;
            }
        }
    }
    Ok(out)
}

/// Smallest accepted Cholesky pivot relative to the largest diagonal entry of the Gram
/// matrix: about `cond(A) ≤ 1e4`; worse-conditioned designs go to the SVD.
const GRAM_PIVOT_TOL: f64 = 1e-8;

/// In-place Cholesky of the `n × n` row-major SPD matrix `g` (lower triangle).
/// Returns false when a pivot is not positive or below `tol · max diagonal`.
fn cholesky(g: &mut [f64], n: usize) -> bool {
    let maxd = (0..n).map(|i| g[i * n + i]).fold(0.0f64, f64::max);
    if maxd <= 0.0 || !maxd.is_finite() {
        return false;
    }
    let tol = GRAM_PIVOT_TOL * maxd;
    for j in 0..n {
        let mut d = g[j * n + j];
        for k in 0..j {
            d -= g[j * n + k] * g[j * n + k];
        }
        if d <= tol || !d.is_finite() {
            return false;
        }
        let d = d.sqrt();
        g[j * n + j] = d;
        for i in j + 1..n {
            let mut s = g[i * n + j];
            for k in 0..j {
                s -= g[i * n + k] * g[j * n + k];
            }
            g[i * n + j] = s / d;
        }
    }
    true
}

/// Solves `L Lᵀ x = b` for `r` right-hand sides stored row-major `n × r`.
fn chol_solve(l: &[f64], n: usize, b: &mut [f64], r: usize) {
    for i in 0..n {
        for c in 0..r {
            let mut s = b[i * r + c];
            for k in 0..i {
                s -= l[i * n + k] * b[k * r + c];
            }
            b[i * r + c] = s / l[i * n + i];
        }
    }
    for i in (0..n).rev() {
        for c in 0..r {
            let mut s = b[i * r + c];
            for k in i + 1..n {
                s -= l[k * n + i] * b[k * r + c];
            }
            b[i * r + c] = s / l[i * n + i];
        }
    }
}

/// Minimum-norm (or ridge) least squares `min ‖A c − y‖` for three right-hand sides.
///
/// `a` is `q × m` row-major, `y` is `q × 3`; the result is written `m × 3` row-major.
/// `scratch` is reused between calls to avoid allocation.
pub(crate) fn solve_small(
    a: &[f64],
    q: usize,
    m: usize,
    y: &[[f64; 3]],
    ridge: f64,
    out: &mut [f64],
    scratch: &mut Vec<f64>,
) -> Result<()> {
    debug_assert_eq!(a.len(), q * m);
    debug_assert_eq!(out.len(), m * 3);
    let n = q.min(m);
    scratch.clear();
    scratch.resize(n * n + n * 3, 0.0);
    let (g, rhs) = scratch.split_at_mut(n * n);
    if q >= m {
        // G = AᵀA + λI, rhs = Aᵀ y
        for j in 0..q {
            let row = &a[j * m..(j + 1) * m];
            for i in 0..m {
                let ai = row[i];
                for k in 0..=i {
                    g[i * m + k] += ai * row[k];
                }
                for c in 0..3 {
                    rhs[i * 3 + c] += ai * y[j][c];
                }
            }
        }
        for i in 0..m {
            g[i * m + i] += ridge;
        }
        if cholesky(g, m) {
            chol_solve(g, m, rhs, 3);
            out.copy_from_slice(rhs);
            return Ok(());
        }
    } else {
        // K = AAᵀ + λI, K w = y, c = Aᵀ w
        for i in 0..q {
            let ri = &a[i * m..(i + 1) * m];
            for k in 0..=i {
                let rk = &a[k * m..(k + 1) * m];
                g[i * q + k] = ri.iter().zip(rk).map(|(x, y)| x * y).sum();
            }
            g[i * q + i] += ridge;
            rhs[i * 3..i * 3 + 3].copy_from_slice(&y[i]);
        }
        if cholesky(g, q) {
            chol_solve(g, q, rhs, 3);
            out.iter_mut().for_each(|v| *v = 0.0);
            for j in 0..q {
                let row = &a[j * m..(j + 1) * m];
                for i in 0..m {
                    for c in 0..3 {
                        out[i * 3 + c] += row[i] * rhs[j * 3 + c];
                    }
                }
            }
            return Ok(());
        }
    }
    // numerically singular Gram matrix: SVD pseudo-inverse
    let p = pinv(a, q, m, ridge)?;
    out.iter_mut().for_each(|v| *v = 0.0);
    for i in 0..m {
        for j in 0..q {
            let w = p[i * q + j];
            for c in 0..3 {
                out[i * 3 + c] += w * y[j][c];
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dense_solve(a: &[f64], q: usize, m: usize, y: &[[f64; 3]]) -> Vec<f64> {
        let p = pinv(a, q, m, 0.0).unwrap();
        let mut out = vec![0.0; m * 3];
        for i in 0..m {
            for j in 0..q {
                for c in 0..3 {
                    out[i * 3 + c] += p[i * q + j] * y[j][c];
                }
            }
        }
        out
    }

    #[test]
    fn gram_path_equals_svd_path_over_and_underdetermined() {
        for &(q, m) in &[(8usize, 3usize), (8, 8), (5, 9), (3, 7)] {
            let a: Vec<f64> = (0..q * m)
                .map(|i| {
                    ((i * 7919 % 101) as f64 / 50.0 - 1.0)
                        + if i % (m + 1) == 0 { 2.0 } else { 0.0 }
                })
                .collect();
            let y: Vec<[f64; 3]> = (0..q)
                .map(|j| [j as f64, (j * j) as f64 * 0.1, 1.0 - j as f64])
                .collect();
            let mut out = vec![0.0; m * 3];
            solve_small(&a, q, m, &y, 0.0, &mut out, &mut Vec::new()).unwrap();
            let want = dense_solve(&a, q, m, &y);
            for (x, w) in out.iter().zip(&want) {
                assert!((x - w).abs() < 1e-9, "q={q} m={m}: {x} vs {w}");
            }
        }
    }

    #[test]
    fn rank_deficient_falls_back_to_min_norm() {
        // two identical rows and a zero column: Gram singular
        let a = vec![1.0, 0.0, 1.0, 0.0, 2.0, 0.0];
        let y = vec![[1.0, 2.0, 3.0], [1.0, 2.0, 3.0], [2.0, 4.0, 6.0]];
        let mut out = vec![0.0; 6];
        solve_small(&a, 3, 2, &y, 0.0, &mut out, &mut Vec::new()).unwrap();
        assert!(
            (out[0] - 1.0).abs() < 1e-12 && out[3].abs() < 1e-12,
            "{out:?}"
        );
    }
}

#[cfg(test)]
mod pinv_tests {
    use super::*;

    /// A·A⁺·A = A and A⁺·A·A⁺ = A⁺ on the uniform-sample Fourier designs whose repeated
    /// singular values break bidiagonalising SVDs.
    #[test]
    fn penrose_conditions_on_degenerate_uniform_designs() {
        for n in 0..=10usize {
            let (q, m) = (8, 2 * n + 1);
            let mut a = vec![0.0; q * m];
            for j in 0..q {
                let t = 2.0 * std::f64::consts::PI * j as f64 / q as f64;
                a[j * m] = 1.0;
                for k in 1..=n {
                    a[j * m + 2 * k - 1] = (k as f64 * t).cos();
                    a[j * m + 2 * k] = (k as f64 * t).sin();
                }
            }
            let p = pinv(&a, q, m, 0.0).unwrap();
            let mul = |x: &[f64], r: usize, k: usize, y: &[f64], c: usize| {
                let mut o = vec![0.0; r * c];
                for i in 0..r {
                    for l in 0..k {
                        for j in 0..c {
                            o[i * c + j] += x[i * k + l] * y[l * c + j];
                        }
                    }
                }
                o
            };
            let apa = mul(&mul(&a, q, m, &p, q), q, q, &a, m);
            let pap = mul(&mul(&p, m, q, &a, m), m, m, &p, q);
            let e1 = apa
                .iter()
                .zip(&a)
                .map(|(x, y)| (x - y).abs())
                .fold(0.0, f64::max);
            let e2 = pap
                .iter()
                .zip(&p)
                .map(|(x, y)| (x - y).abs())
                .fold(0.0, f64::max);
            assert!(e1 < 1e-13 && e2 < 1e-13, "N={n}: {e1:e} {e2:e}");
        }
    }
}
