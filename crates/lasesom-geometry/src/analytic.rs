//! Analytic decoders with closed-form metrics and geodesics: oracles for tests
//! here and in the planning crate.
//!
//! | decoder | `g(z)` | `G(z)` | geodesics |
//! |---|---|---|---|
//! | [`LinearDecoder`] | `A z + b` | `AᵀA` | straight lines, length `‖A(z₁ − z₀)‖` |
//! | [`SphereDecoder`] | `r (sinθ cosφ, sinθ sinφ, cosθ)`, `z = (θ, φ)` | `r² diag(1, sin²θ)` | great circles, length `r·∠(g(z₀), g(z₁))` |
//! | [`BumpDecoder`] | `s (z, h(z))`, `h` a sum of Gaussian bumps | `s² (I + ∇h ∇hᵀ)` | curved around the bumps (no closed form) |

use lasesom_core::{Decoder, Mat};

/// `g(z) = A z + b`: a flat metric `G = AᵀA`.
#[derive(Clone, Debug, PartialEq)]
pub struct LinearDecoder {
    /// `D × k`.
    pub a: Mat,
    /// Offset, length `D`.
    pub b: Vec<f64>,
}

impl LinearDecoder {
    /// `g(z) = A z` (no offset). `a` is `D × k`.
    pub fn new(a: Mat) -> Self {
        let b = vec![0.0; a.rows];
        Self { a, b }
    }

    /// Closed-form metric `AᵀA` (`k × k`), the same at every code.
    pub fn metric_closed_form(&self) -> Mat {
        self.a.transpose().matmul(&self.a)
    }

    /// Closed-form geodesic length between two codes: `‖A(z₁ − z₀)‖`.
    pub fn distance(&self, z0: &[f64], z1: &[f64]) -> f64 {
        let dz: Vec<f64> = z1.iter().zip(z0).map(|(a, b)| a - b).collect();
        (0..self.a.rows)
            .map(|r| {
                self.a
                    .row(r)
                    .iter()
                    .zip(&dz)
                    .map(|(x, y)| x * y)
                    .sum::<f64>()
                    .powi(2)
            })
            .sum::<f64>()
            .sqrt()
    }
}

impl Decoder for LinearDecoder {
    fn latent_dim(&self) -> usize {
        self.a.cols
    }
    fn output_dim(&self) -> usize {
        self.a.rows
    }
    fn decode(&self, z: &Mat) -> Mat {
        let mut y = z.matmul_t(&self.a);
        for i in 0..y.rows {
            for (o, b) in y.row_mut(i).iter_mut().zip(&self.b) {
                *o += b;
            }
        }
        y
    }
    fn pullback(&self, _z: &Mat, v: &Mat) -> Mat {
        v.matmul(&self.a)
    }
    fn jacobian(&self, z: &Mat) -> Vec<Mat> {
        vec![self.a.clone(); z.rows]
    }
}

/// The sphere of radius `r` in spherical coordinates: `z = (θ, φ)` (polar angle,
/// azimuth) ↦ `r (sinθ cosφ, sinθ sinφ, cosθ)`. The metric is
/// `G = r² diag(1, sin²θ)`, degenerate at the poles `θ ∈ {0, π}`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SphereDecoder {
    /// Radius `r`.
    pub radius: f64,
}

impl SphereDecoder {
    /// The unit sphere.
    pub fn unit() -> Self {
        Self { radius: 1.0 }
    }

    /// The embedded point of `z = (θ, φ)`.
    pub fn point(&self, z: &[f64]) -> [f64; 3] {
        let (st, ct) = z[0].sin_cos();
        let (sp, cp) = z[1].sin_cos();
        [
            self.radius * st * cp,
            self.radius * st * sp,
            self.radius * ct,
        ]
    }

    /// Closed-form metric `r² diag(1, sin²θ)` (row-major 2 × 2).
    pub fn metric_closed_form(&self, z: &[f64]) -> [f64; 4] {
        let r2 = self.radius * self.radius;
        [r2, 0.0, 0.0, r2 * z[0].sin().powi(2)]
    }

    /// Closed-form magnification `√det G = r² |sinθ|`.
    pub fn magnification_closed_form(&self, z: &[f64]) -> f64 {
        self.radius * self.radius * z[0].sin().abs()
    }

    /// Great-circle distance `r · arccos(p̂₀ · p̂₁)` between two codes.
    pub fn distance(&self, z0: &[f64], z1: &[f64]) -> f64 {
        let (p, q) = (self.point(z0), self.point(z1));
        let r2 = self.radius * self.radius;
        let c = (p[0] * q[0] + p[1] * q[1] + p[2] * q[2]) / r2;
        // atan2 form: accurate for small and near-antipodal angles
        let cr = [
            p[1] * q[2] - p[2] * q[1],
            p[2] * q[0] - p[0] * q[2],
            p[0] * q[1] - p[1] * q[0],
        ];
        let s = (cr[0] * cr[0] + cr[1] * cr[1] + cr[2] * cr[2]).sqrt() / r2;
        self.radius * s.atan2(c)
    }
}

impl Decoder for SphereDecoder {
    fn latent_dim(&self) -> usize {
        2
    }
    fn output_dim(&self) -> usize {
        3
    }
    fn decode(&self, z: &Mat) -> Mat {
        let mut y = Mat::zeros(z.rows, 3);
        for i in 0..z.rows {
            y.row_mut(i).copy_from_slice(&self.point(z.row(i)));
        }
        y
    }
    fn pullback(&self, z: &Mat, v: &Mat) -> Mat {
        let mut out = Mat::zeros(z.rows, 2);
        for (i, j) in self.jacobian(z).iter().enumerate() {
            let vi = v.row(i);
            for c in 0..2 {
                out.data[i * 2 + c] = (0..3).map(|r| j.get(r, c) * vi[r]).sum();
            }
        }
        out
    }
    fn jacobian(&self, z: &Mat) -> Vec<Mat> {
        let r = self.radius;
        (0..z.rows)
            .map(|i| {
                let (st, ct) = z.get(i, 0).sin_cos();
                let (sp, cp) = z.get(i, 1).sin_cos();
                Mat {
                    rows: 3,
                    cols: 2,
                    data: vec![
                        r * ct * cp,
                        -r * st * sp,
                        r * ct * sp,
                        r * st * cp,
                        -r * st,
                        0.0,
                    ],
                }
            })
            .collect()
    }
}

/// One Gaussian bump `height · exp(−‖z − center‖² / (2 width²))`.
#[derive(Clone, Debug, PartialEq)]
pub struct Bump {
    /// Centre, length `k`.
    pub center: Vec<f64>,
    /// Height (may be negative: a dip).
    pub height: f64,
    /// Width (standard deviation), `> 0`.
    pub width: f64,
}

/// A height field over the latent plane: `g(z) = s · (z, h(z))` with
/// `h(z) = Σ_b height_b · exp(−‖z − c_b‖² / (2 width_b²))`. Output dimension
/// `k + 1`; metric `G = s² (I + ∇h ∇hᵀ)`, magnification `s^k √(1 + ‖∇h‖²)`. Geodesics bend around the bumps, so it exercises
/// the optimiser on a non-trivial, everywhere-regular metric. `scale` shrinks the
/// whole embedding (to test scale-free stopping rules).
#[derive(Clone, Debug, PartialEq)]
pub struct BumpDecoder {
    /// Latent dimension `k`.
    pub k: usize,
    /// The bumps.
    pub bumps: Vec<Bump>,
    /// Overall scale `s` of the embedding.
    pub scale: f64,
}

impl BumpDecoder {
    /// One bump of `height` and `width` at `center` in `R^k`, scale 1.
    pub fn single(center: Vec<f64>, height: f64, width: f64) -> Self {
        let k = center.len();
        Self {
            k,
            bumps: vec![Bump {
                center,
                height,
                width,
            }],
            scale: 1.0,
        }
    }

    /// `h(z)` and `∇h(z)`.
    pub fn height_and_gradient(&self, z: &[f64]) -> (f64, Vec<f64>) {
        let mut h = 0.0;
        let mut g = vec![0.0; self.k];
        for b in &self.bumps {
            let s2 = b.width * b.width;
            let r2: f64 = z
                .iter()
                .zip(&b.center)
                .map(|(x, c)| (x - c) * (x - c))
                .sum();
            let e = b.height * (-r2 / (2.0 * s2)).exp();
            h += e;
            for ((gi, x), c) in g.iter_mut().zip(z).zip(&b.center) {
                *gi -= e * (x - c) / s2;
            }
        }
        (h, g)
    }

    /// Closed-form metric `s² (I + ∇h ∇hᵀ)` (`k × k`).
    pub fn metric_closed_form(&self, z: &[f64]) -> Mat {
        let (_, g) = self.height_and_gradient(z);
        let s2 = self.scale * self.scale;
        let mut m = Mat::zeros(self.k, self.k);
        for a in 0..self.k {
            for b in 0..self.k {
                m.data[a * self.k + b] = s2 * (if a == b { 1.0 } else { 0.0 } + g[a] * g[b]);
            }
        }
        m
    }

    /// Closed-form magnification `s^k √(1 + ‖∇h‖²)`.
    pub fn magnification_closed_form(&self, z: &[f64]) -> f64 {
        let (_, g) = self.height_and_gradient(z);
        self.scale.abs().powi(self.k as i32) * (1.0 + g.iter().map(|x| x * x).sum::<f64>()).sqrt()
    }
}

impl Decoder for BumpDecoder {
    fn latent_dim(&self) -> usize {
        self.k
    }
    fn output_dim(&self) -> usize {
        self.k + 1
    }
    fn decode(&self, z: &Mat) -> Mat {
        let d = self.k + 1;
        let mut y = Mat::zeros(z.rows, d);
        for i in 0..z.rows {
            let zi = z.row(i);
            let (h, _) = self.height_and_gradient(zi);
            let yi = y.row_mut(i);
            for (o, x) in yi.iter_mut().zip(zi) {
                *o = self.scale * x;
            }
            yi[self.k] = self.scale * h;
        }
        y
    }
    fn pullback(&self, z: &Mat, v: &Mat) -> Mat {
        let mut out = Mat::zeros(z.rows, self.k);
        for i in 0..z.rows {
            let (_, g) = self.height_and_gradient(z.row(i));
            let vi = v.row(i);
            for (c, o) in out.row_mut(i).iter_mut().enumerate() {
                *o = self.scale * (vi[c] + vi[self.k] * g[c]);
            }
        }
        out
    }
    fn jacobian(&self, z: &Mat) -> Vec<Mat> {
        let d = self.k + 1;
        (0..z.rows)
            .map(|i| {
                let (_, g) = self.height_and_gradient(z.row(i));
                let mut j = Mat::zeros(d, self.k);
                for (c, gc) in g.iter().enumerate() {
                    j.data[c * self.k + c] = self.scale;
                    j.data[self.k * self.k + c] = self.scale * gc;
                }
                j
            })
            .collect()
    }
}
