//! Discrete geodesics by energy minimisation (the paper's Algorithm 1), with a
//! step-size rule, an L-BFGS solver, scale-free stopping rules and a batch API.
//!
//! # The problem
//! Fixed endpoints `z_0 = start`, `z_{n+1} = end`, `n` free interior points
//! ([`GeodesicConfig::n_interior`]), `M = n + 1` segments, `δt = 1/M`, and the
//! paper's energy `E = ½ Σ (1/δt) ‖g(z_{i+1}) − g(z_i)‖²` (see [`crate::metric`]).
//! One evaluation of `E` and of all `n` gradients
//! `∇_{z_i} E = −(1/δt) J(z_i)ᵀ (g(z_{i+1}) − 2g(z_i) + g(z_{i−1}))` costs one
//! decode of the `n` interior points and one pull-back
//! ([`lasesom_core::Decoder::decode_and_pullback`]); the endpoints are decoded
//! once.
//!
//! # Scale-free stopping rule
//! The paper stops when `Σ‖∇E‖² < ε`. That test has units (`[g]⁴/[z]²`): with
//! decoded coordinates in metres or in `[0, 1]` the straight line already passes
//! `ε = 1e-8` (the anchors measured `Σ‖∇E‖² ≈ 1e-12` on random decoders), so it
//! stops before the first step. The default rule here is dimensionless:
//!
//! ```text
//! Δ = (δt ℓ² / (2 E_ref)) · (T ⊗ I_k)⁻¹ ∇E,     ρ = max_i ‖Δ_i‖ / ℓ  <  grad_tol_rel
//! ```
//!
//! with `ℓ = ‖end − start‖` (latent units), `E_ref` the straight line's energy and
//! `T` the `n × n` tridiagonal `(−1, 2, −1)` Laplacian. Derivation: for a locally
//! flat decoder with gain `a` (`g ≈ a z`) the line has `E_line = ½ a² ℓ²`, so
//! `a² = 2 E_ref / ℓ²`, and the Hessian of `E` is exactly `(a²/δt) (T ⊗ I_k)`;
//! `Δ` is therefore the Newton step of that model, i.e. how far each interior
//! point still is from a stationary curve, and `ρ` is that distance **relative to
//! the endpoint distance**: dimensionless, invariant to rescaling `g` or `z`, and
//! independent of `n`. (A test on `‖∇E‖` itself, even made dimensionless, is not:
//! smooth, low-frequency errors have gradients `O(1/n²)` smaller than point-wise
//! ones, so it stops early on fine curves.) The default `grad_tol_rel = 1e-6`
//! means "no point would move more than `1e-6 · ℓ`" under the flat model (where
//! `G` is larger than its line average the true step is smaller, where it is
//! smaller, larger). The tridiagonal solve costs `O(n k)`. The literal test is
//! available as
//! [`GeodesicConfig::grad_tol_abs`] (`Σ‖∇E‖² < ε`), off by default. If the
//! endpoints coincide, `ℓ` is the initial path's latent length; if the straight
//! line has zero energy, `E_ref` is the initial curve's energy.
//!
//! # Solvers
//! * [`Method::GradientDescent`]: the paper's update `z_i ← z_i − α ∇_{z_i} E`
//!   with Armijo backtracking (`E(x + αd) ≤ E(x) + c₁ α ∇Eᵀd`, halving `α`; each
//!   iteration starts from 1.5× the last accepted step), so the energy never
//!   increases.
//! * [`Method::Lbfgs`] (default): two-loop L-BFGS with a weak-Wolfe line search
//!   (Armijo + curvature, bisection/extrapolation); energy never increases either.
//!
//! Both can be preconditioned by the curve Laplacian ([`Preconditioner::Laplacian`],
//! default): the initial inverse Hessian is `γ (T ⊗ I_k)⁻¹` with `T` the
//! tridiagonal `(−1, 2, −1)` Dirichlet Laplacian of the interior points — the
//! exact Hessian of `E` for a flat decoder, up to the scalar `γ`. It removes the
//! `O(n²)` conditioning of the discrete energy, so iteration counts stop growing
//! with `n`; one tridiagonal solve costs `O(n k)`.

use std::collections::VecDeque;
use std::time::Instant;

use lasesom_core::{Decoder, Mat};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::metric::{
    check_codes, decoded_measures, dist, latent_length, reparametrize_equal_spacing,
    resample_polyline, straight_line, EnergyProblem, Eval,
};
use crate::GeometryError;

/// Which optimiser moves the interior points.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// The paper's gradient descent, with Armijo backtracking.
    GradientDescent,
    /// Limited-memory BFGS with a weak-Wolfe line search.
    Lbfgs,
}

/// Initial inverse-Hessian model shared by both methods.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Preconditioner {
    /// Identity (plain gradient).
    None,
    /// Inverse of the curve's tridiagonal Laplacian `T ⊗ I_k` (flat-metric Hessian).
    Laplacian,
}

/// How the interior points are initialised.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Init {
    /// Straight line between the endpoints (Algorithm 1).
    Linear,
    /// A latent polyline from `start` to `end` (e.g. a kNN-graph path), `m × k`
    /// with `m ≥ 2`: its first and last rows must equal the endpoints; it is
    /// resampled by latent arc length ([`crate::resample_polyline`]) to
    /// `n_interior + 2` points when it has a different number of rows.
    Path(Mat),
}

/// Why the solver stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Termination {
    /// The scale-free test `ρ < grad_tol_rel` (see the module docs).
    GradientRelative,
    /// The paper's literal test `Σ‖∇E‖² < grad_tol_abs`.
    GradientAbsolute,
    /// Relative energy decrease over the last `energy_window` iterations fell
    /// below `energy_rel_tol`.
    EnergyChange,
    /// `max_iterations` reached.
    MaxIterations,
    /// `time_limit_s` reached.
    TimeLimit,
    /// The line search found no step that decreases the energy (numerically
    /// converged: energy changes are at rounding level).
    NoDescent,
    /// Nothing to optimise: the reference energy or the latent scale is zero
    /// (coinciding endpoints with a constant initial path, or a decoder constant
    /// along the line).
    Degenerate,
}

/// Solver settings. Every field has a default (`#[serde(default)]`), so a JSON
/// config may name only what it changes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct GeodesicConfig {
    /// Number of free interior points `n` (the curve has `n + 2` points).
    pub n_interior: usize,
    /// Optimiser.
    pub method: Method,
    /// Preconditioner for either optimiser.
    pub preconditioner: Preconditioner,
    /// L-BFGS memory (pairs kept).
    pub lbfgs_memory: usize,
    /// Maximum number of iterations (accepted steps).
    pub max_iterations: usize,
    /// Scale-free tolerance on `ρ`, the flat-model Newton step relative to the
    /// endpoint distance (module docs; 0 disables).
    pub grad_tol_rel: f64,
    /// The paper's absolute tolerance `ε` on `Σ‖∇E‖²` (`None`: off).
    pub grad_tol_abs: Option<f64>,
    /// Stop when `E_{it−w} − E_it ≤ energy_rel_tol · E_it` with `w = energy_window`.
    pub energy_rel_tol: f64,
    /// Window `w` (iterations) of the energy-change test (0 disables it).
    pub energy_window: usize,
    /// Wall-clock limit in seconds (`None`: no limit).
    pub time_limit_s: Option<f64>,
    /// Armijo constant `c₁ ∈ (0, 1)`.
    pub armijo_c1: f64,
    /// Wolfe curvature constant `c₂ ∈ (c₁, 1)` (L-BFGS only).
    pub wolfe_c2: f64,
    /// Maximum energy evaluations per line search.
    pub max_line_search: usize,
    /// Reparametrise the result to equal manifold spacing
    /// ([`crate::reparametrize_equal_spacing`], 3 sweeps) before returning.
    pub reparametrize: bool,
}

impl Default for GeodesicConfig {
    fn default() -> Self {
        Self {
            n_interior: 20,
            method: Method::Lbfgs,
            preconditioner: Preconditioner::Laplacian,
            lbfgs_memory: 8,
            max_iterations: 1000,
            grad_tol_rel: 1e-6,
            grad_tol_abs: None,
            energy_rel_tol: 1e-13,
            energy_window: 10,
            time_limit_s: None,
            armijo_c1: 1e-4,
            wolfe_c2: 0.9,
            max_line_search: 40,
            reparametrize: false,
        }
    }
}

impl GeodesicConfig {
    /// The paper's Algorithm 1 as literally specified: plain gradient descent (with
    /// the Armijo rule added), no preconditioner, stop at `Σ‖∇E‖² < eps` only
    /// (the relative and energy-change tests are off).
    pub fn paper(n_interior: usize, eps: f64) -> Self {
        Self {
            n_interior,
            method: Method::GradientDescent,
            preconditioner: Preconditioner::None,
            grad_tol_rel: 0.0,
            grad_tol_abs: Some(eps),
            energy_window: 0,
            max_iterations: 2000,
            ..Self::default()
        }
    }

    fn validate(&self) -> Result<(), GeometryError> {
        let bad = |m: String| Err(GeometryError::Config(m));
        if self.n_interior == 0 {
            return bad("n_interior must be at least 1".into());
        }
        if self.method == Method::Lbfgs && self.lbfgs_memory == 0 {
            return bad("lbfgs_memory must be at least 1".into());
        }
        if !(self.grad_tol_rel.is_finite() && self.grad_tol_rel >= 0.0) {
            return bad(format!(
                "grad_tol_rel must be finite and ≥ 0, got {}",
                self.grad_tol_rel
            ));
        }
        if let Some(e) = self.grad_tol_abs {
            if !(e.is_finite() && e >= 0.0) {
                return bad(format!("grad_tol_abs must be finite and ≥ 0, got {e}"));
            }
        }
        if !(self.energy_rel_tol.is_finite() && self.energy_rel_tol >= 0.0) {
            return bad(format!(
                "energy_rel_tol must be finite and ≥ 0, got {}",
                self.energy_rel_tol
            ));
        }
        if let Some(t) = self.time_limit_s {
            if t.is_nan() || t < 0.0 {
                return bad(format!("time_limit_s must be ≥ 0, got {t}"));
            }
        }
        if !(self.armijo_c1 > 0.0 && self.armijo_c1 < 1.0) {
            return bad(format!(
                "armijo_c1 must lie in (0, 1), got {}",
                self.armijo_c1
            ));
        }
        if !(self.wolfe_c2 > self.armijo_c1 && self.wolfe_c2 < 1.0) {
            return bad(format!(
                "wolfe_c2 must lie in (armijo_c1, 1), got {}",
                self.wolfe_c2
            ));
        }
        if self.max_line_search == 0 {
            return bad("max_line_search must be at least 1".into());
        }
        Ok(())
    }
}

/// A solved discrete geodesic.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Geodesic {
    /// The curve `z_0 … z_{n+1}`, `(n + 2) × k`, endpoints included.
    pub path: Mat,
    /// Discrete energy of [`Self::path`] (paper's scaling, `δt = 1/(n+1)`).
    pub energy: f64,
    /// Manifold length `Σ ‖g(z_{i+1}) − g(z_i)‖` of [`Self::path`].
    pub length: f64,
    /// Energy of the straight line with the same `n` (the reference `E_ref` of the
    /// stopping rule unless it was zero).
    pub energy_line: f64,
    /// Manifold length of the straight line with the same `n`.
    pub length_line: f64,
    /// Energy after each iteration; entry 0 is the initial curve.
    pub energy_history: Vec<f64>,
    /// Manifold length after each iteration; entry 0 is the initial curve.
    pub length_history: Vec<f64>,
    /// Accepted steps.
    pub iterations: usize,
    /// Why it stopped.
    pub reason: Termination,
    /// Energy+gradient evaluations (each one decode + one pull-back of `n` codes).
    pub evaluations: usize,
    /// `Σ‖∇E‖²` at the last iterate.
    pub grad_sq_sum: f64,
    /// The scale-free gradient measure `ρ` at the last iterate.
    pub grad_rel: f64,
    /// Wall-clock seconds of the solve.
    pub elapsed_s: f64,
}

/// One endpoint pair (and its initial curve) for [`solve_geodesics`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GeodesicProblem {
    /// `z_0`, length `k`.
    pub start: Vec<f64>,
    /// `z_{n+1}`, length `k`.
    pub end: Vec<f64>,
    /// Initial curve.
    pub init: Init,
}

/// LU factors of the `n × n` tridiagonal `(−1, 2, −1)` matrix.
struct Laplacian {
    inv_m: Vec<f64>,
}

impl Laplacian {
    fn new(n: usize) -> Self {
        let mut inv_m = vec![0.5; n];
        for i in 1..n {
            // m_i = 2 − (−1)(c'_{i−1}), c'_{i−1} = −inv_m[i−1]
            inv_m[i] = 1.0 / (2.0 - inv_m[i - 1]);
        }
        Self { inv_m }
    }

    /// Solves `(T ⊗ I_k) x = d` in place (`d` is `n × k` row-major).
    fn solve(&self, d: &mut [f64], k: usize) {
        let n = self.inv_m.len();
        for v in &mut d[..k] {
            *v *= self.inv_m[0];
        }
        for i in 1..n {
            let (prev, cur) = d[(i - 1) * k..(i + 1) * k].split_at_mut(k);
            for (c, p) in cur.iter_mut().zip(prev.iter()) {
                *c = (*c + *p) * self.inv_m[i];
            }
        }
        for i in (0..n.saturating_sub(1)).rev() {
            let (cur, next) = d[i * k..(i + 2) * k].split_at_mut(k);
            for (c, nx) in cur.iter_mut().zip(next.iter()) {
                *c += self.inv_m[i] * nx;
            }
        }
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

fn axpy(x: &[f64], alpha: f64, d: &[f64]) -> Vec<f64> {
    x.iter().zip(d).map(|(a, b)| a + alpha * b).collect()
}

struct Solver<'a, D: Decoder + ?Sized> {
    prob: EnergyProblem<'a, D>,
    cfg: &'a GeodesicConfig,
    lap: Option<Laplacian>,
    evaluations: usize,
}

impl<D: Decoder + ?Sized> Solver<'_, D> {
    fn eval(&mut self, x: &[f64]) -> Eval {
        self.evaluations += 1;
        self.prob.eval(x)
    }

    fn precondition(&self, v: &mut [f64]) {
        if let Some(l) = &self.lap {
            l.solve(v, self.prob.k);
        }
    }

    fn armijo_ok(&self, f0: &Eval, ft: &Eval, alpha: f64, dg0: f64) -> bool {
        ft.energy.is_finite()
            && ft.grad.iter().all(|v| v.is_finite())
            && ft.energy <= f0.energy + self.cfg.armijo_c1 * alpha * dg0
    }

    /// Armijo backtracking from `alpha`; returns the accepted step.
    fn backtrack(
        &mut self,
        x: &[f64],
        f: &Eval,
        d: &[f64],
        mut alpha: f64,
    ) -> Option<(f64, Vec<f64>, Eval)> {
        let dg0 = dot(&f.grad, d);
        for _ in 0..self.cfg.max_line_search {
            let xt = axpy(x, alpha, d);
            let ft = self.eval(&xt);
            if self.armijo_ok(f, &ft, alpha, dg0) {
                return Some((alpha, xt, ft));
            }
            alpha *= 0.5;
        }
        None
    }

    /// Weak-Wolfe line search (Armijo + curvature) from `alpha = 1`.
    fn wolfe(&mut self, x: &[f64], f: &Eval, d: &[f64]) -> Option<(Vec<f64>, Eval)> {
        let dg0 = dot(&f.grad, d);
        let (mut lo, mut hi, mut alpha) = (0.0f64, f64::INFINITY, 1.0f64);
        let mut best: Option<(Vec<f64>, Eval)> = None;
        for _ in 0..self.cfg.max_line_search {
            let xt = axpy(x, alpha, d);
            let ft = self.eval(&xt);
            if !self.armijo_ok(f, &ft, alpha, dg0) {
                hi = alpha;
            } else if dot(&ft.grad, d) < self.cfg.wolfe_c2 * dg0 {
                lo = alpha;
                if best.as_ref().is_none_or(|b| ft.energy <= b.1.energy) {
                    best = Some((xt, ft));
                }
            } else {
                return Some((xt, ft));
            }
            alpha = if hi.is_finite() {
                0.5 * (lo + hi)
            } else {
                2.0 * alpha
            };
        }
        best
    }
}

/// Solves for a discrete geodesic between `start` and `end` (Algorithm 1).
///
/// # Shapes
/// `start`, `end`: length `k = dec.latent_dim()`. [`Init::Path`]: `m × k`.
/// Result path: `(n_interior + 2) × k`.
///
/// # Errors
/// [`GeometryError::Config`] for an invalid configuration;
/// [`GeometryError::Dim`] / [`GeometryError::NonFinite`] for bad endpoints or
/// initial path; [`GeometryError::EndpointMismatch`] when an initial path does
/// not start/end at the endpoints; [`GeometryError::DecoderNonFinite`] when the
/// decoder returns NaN/∞ on the initial curve.
pub fn solve_geodesic<D: Decoder + ?Sized>(
    dec: &D,
    start: &[f64],
    end: &[f64],
    init: &Init,
    cfg: &GeodesicConfig,
) -> Result<Geodesic, GeometryError> {
    let t0 = Instant::now();
    cfg.validate()?;
    let k = dec.latent_dim();
    if start.len() != end.len() {
        return Err(GeometryError::Dim {
            what: "end point length (= start length)".into(),
            expected: start.len(),
            got: end.len(),
        });
    }
    let ends = Mat {
        rows: 2,
        cols: start.len(),
        data: start.iter().chain(end).copied().collect(),
    };
    check_codes(dec, &ends, "endpoints")?;
    let n = cfg.n_interior;
    let segments = n + 1;
    let line = straight_line(start, end, segments);
    let mut curve = match init {
        Init::Linear => line.clone(),
        Init::Path(p) => {
            check_codes(dec, p, "initial path")?;
            if p.rows < 2 {
                return Err(GeometryError::TooFew {
                    what: "initial path points".into(),
                    min: 2,
                    got: p.rows,
                });
            }
            let tol = 1e-9 * (1.0 + dist(start, end));
            for (which, row, want) in [("first", p.row(0), start), ("last", p.row(p.rows - 1), end)]
            {
                if dist(row, want) > tol {
                    return Err(GeometryError::EndpointMismatch {
                        which: which.into(),
                        expected: want.to_vec(),
                        got: row.to_vec(),
                    });
                }
            }
            if p.rows == n + 2 {
                p.clone()
            } else {
                resample_polyline(p, n + 2)?
            }
        }
    };
    curve.row_mut(0).copy_from_slice(start);
    curve.row_mut(n + 1).copy_from_slice(end);

    let line_dec = decoded_measures(&dec.decode(&line));
    if !line_dec.energy.is_finite() {
        return Err(GeometryError::DecoderNonFinite {
            what: "straight line between the endpoints".into(),
        });
    }
    let prob = EnergyProblem::new(dec, start, end, n);
    let mut solver = Solver {
        prob,
        cfg,
        lap: (cfg.preconditioner == Preconditioner::Laplacian).then(|| Laplacian::new(n)),
        evaluations: 0,
    };
    let mut x = curve.data[k..(n + 1) * k].to_vec();
    let mut f = solver.eval(&x);
    if !f.energy.is_finite() || f.grad.iter().any(|v| !v.is_finite()) {
        return Err(GeometryError::DecoderNonFinite {
            what: "initial curve".into(),
        });
    }

    // scales of the stopping rule and of the first step
    let mut ell = dist(start, end);
    if ell == 0.0 {
        ell = latent_length(&curve);
    }
    let e_ref = if line_dec.energy > 0.0 {
        line_dec.energy
    } else {
        f.energy
    };
    let dt = 1.0 / segments as f64;
    let lap_rule = Laplacian::new(n);
    let grad_rel = |g: &[f64]| {
        let mut d = g.to_vec();
        lap_rule.solve(&mut d, k);
        let mx = d
            .chunks_exact(k)
            .map(|c| dot(c, c))
            .fold(0.0, f64::max)
            .sqrt();
        dt * ell / (2.0 * e_ref) * mx
    };
    // flat-decoder curvature a² = 2 E_ref / ℓ²: Hessian (a²/δt) T, λ_max(T) < 4
    let gamma0 = match cfg.preconditioner {
        Preconditioner::Laplacian => dt * ell * ell / (2.0 * e_ref),
        Preconditioner::None => dt * ell * ell / (8.0 * e_ref),
    };

    let mut energy_history = vec![f.energy];
    let mut length_history = vec![f.length];
    let mut mem: VecDeque<(Vec<f64>, Vec<f64>, f64)> = VecDeque::new();
    let mut gamma = gamma0;
    let mut gd_alpha = gamma0 / 1.5;
    let mut it = 0usize;
    let degenerate = e_ref <= 0.0 || ell <= 0.0 || !e_ref.is_finite();
    let reason = loop {
        if degenerate {
            break Termination::Degenerate;
        }
        let g2 = dot(&f.grad, &f.grad);
        if let Some(eps) = cfg.grad_tol_abs {
            if g2 < eps {
                break Termination::GradientAbsolute;
            }
        }
        if grad_rel(&f.grad) < cfg.grad_tol_rel {
            break Termination::GradientRelative;
        }
        let w = cfg.energy_window;
        if w > 0
            && it >= w
            && energy_history[it - w] - f.energy <= cfg.energy_rel_tol * f.energy.abs()
        {
            break Termination::EnergyChange;
        }
        if it >= cfg.max_iterations {
            break Termination::MaxIterations;
        }
        if cfg
            .time_limit_s
            .is_some_and(|t| t0.elapsed().as_secs_f64() >= t)
        {
            break Termination::TimeLimit;
        }
        let step = match cfg.method {
            Method::GradientDescent => {
                let mut d: Vec<f64> = f.grad.iter().map(|v| -v).collect();
                solver.precondition(&mut d);
                solver
                    .backtrack(&x, &f, &d, gd_alpha * 1.5)
                    .map(|(a, xt, ft)| {
                        gd_alpha = a;
                        (xt, ft)
                    })
            }
            Method::Lbfgs => {
                let mut tried_reset = false;
                loop {
                    let d = lbfgs_direction(&solver, &mem, &f.grad, gamma);
                    let d = if dot(&d, &f.grad) < 0.0 {
                        d
                    } else {
                        mem.clear();
                        lbfgs_direction(&solver, &mem, &f.grad, gamma)
                    };
                    match solver.wolfe(&x, &f, &d) {
                        Some(s) => break Some(s),
                        None if !tried_reset && !mem.is_empty() => {
                            mem.clear();
                            tried_reset = true;
                        }
                        None => break None,
                    }
                }
            }
        };
        let Some((xt, ft)) = step else {
            break Termination::NoDescent;
        };
        if cfg.method == Method::Lbfgs {
            let s: Vec<f64> = xt.iter().zip(&x).map(|(a, b)| a - b).collect();
            let y: Vec<f64> = ft.grad.iter().zip(&f.grad).map(|(a, b)| a - b).collect();
            let sy = dot(&s, &y);
            let yy = dot(&y, &y);
            if sy > 1e-10 * dot(&s, &s).sqrt() * yy.sqrt() {
                let mut py = y.clone();
                solver.precondition(&mut py);
                gamma = sy / dot(&y, &py);
                if mem.len() == cfg.lbfgs_memory {
                    mem.pop_front();
                }
                mem.push_back((s, y, 1.0 / sy));
            }
        }
        x = xt;
        f = ft;
        it += 1;
        energy_history.push(f.energy);
        length_history.push(f.length);
    };

    curve.data[k..(n + 1) * k].copy_from_slice(&x);
    let g2 = dot(&f.grad, &f.grad);
    let (mut energy, mut length) = (f.energy, f.length);
    if cfg.reparametrize {
        curve = reparametrize_equal_spacing(dec, &curve, 3)?;
        let d = decoded_measures(&dec.decode(&curve));
        energy = d.energy;
        length = d.length;
    }
    Ok(Geodesic {
        path: curve,
        energy,
        length,
        energy_line: line_dec.energy,
        length_line: line_dec.length,
        energy_history,
        length_history,
        iterations: it,
        reason,
        evaluations: solver.evaluations,
        grad_sq_sum: g2,
        grad_rel: if degenerate { 0.0 } else { grad_rel(&f.grad) },
        elapsed_s: t0.elapsed().as_secs_f64(),
    })
}

/// Two-loop recursion: `−H ∇E` with `H₀ = γ P⁻¹`.
fn lbfgs_direction<D: Decoder + ?Sized>(
    solver: &Solver<'_, D>,
    mem: &VecDeque<(Vec<f64>, Vec<f64>, f64)>,
    g: &[f64],
    gamma: f64,
) -> Vec<f64> {
    let mut q = g.to_vec();
    let mut alphas = vec![0.0; mem.len()];
    for (i, (s, y, rho)) in mem.iter().enumerate().rev() {
        let a = rho * dot(s, &q);
        alphas[i] = a;
        for (qj, yj) in q.iter_mut().zip(y) {
            *qj -= a * yj;
        }
    }
    solver.precondition(&mut q);
    for v in &mut q {
        *v *= gamma;
    }
    for (i, (s, y, rho)) in mem.iter().enumerate() {
        let b = rho * dot(y, &q);
        for (qj, sj) in q.iter_mut().zip(s) {
            *qj += (alphas[i] - b) * sj;
        }
    }
    for v in &mut q {
        *v = -*v;
    }
    q
}

/// Solves many geodesics in parallel (rayon, one pair per task; the decoder is
/// shared, it is `Sync`). Results are in the order of `problems`; one bad pair
/// gives an `Err` in its slot without affecting the others.
///
/// # Errors
/// Per problem, as [`solve_geodesic`].
pub fn solve_geodesics<D: Decoder + ?Sized>(
    dec: &D,
    problems: &[GeodesicProblem],
    cfg: &GeodesicConfig,
) -> Vec<Result<Geodesic, GeometryError>> {
    problems
        .par_iter()
        .map(|p| solve_geodesic(dec, &p.start, &p.end, &p.init, cfg))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn laplacian_solve_inverts_the_tridiagonal() {
        for n in [1usize, 2, 5, 17] {
            let k = 3;
            let x: Vec<f64> = (0..n * k).map(|i| ((i * 7919) % 13) as f64 - 6.0).collect();
            // d = (T ⊗ I) x
            let mut d = vec![0.0; n * k];
            for i in 0..n {
                for c in 0..k {
                    let mut v = 2.0 * x[i * k + c];
                    if i > 0 {
                        v -= x[(i - 1) * k + c];
                    }
                    if i + 1 < n {
                        v -= x[(i + 1) * k + c];
                    }
                    d[i * k + c] = v;
                }
            }
            Laplacian::new(n).solve(&mut d, k);
            let err = d
                .iter()
                .zip(&x)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            assert!(err < 1e-12, "n={n}: {err}");
        }
    }
}
