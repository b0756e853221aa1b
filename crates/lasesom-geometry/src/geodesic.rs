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
//!
//! # Precision
//! The solver works in `f64` on whatever the decoder returns. A decoder that
//! evaluates in `f32` (`lasesom_nn::MlpDecoder::with_precision(Precision::F32)`)
//! halves the cost of an evaluation, but its rounding (≈1e-7 relative in the
//! decoded points, hence ≈1e-5 in the differences `g(z_{i+1}) − g(z_i)` of a fine
//! curve) stalls the gradient test near `ρ ≈ 1e-5` (the line search then fails
//! or the energy-change test fires). [`solve_geodesic_refined`] therefore runs the
//! `f32` decoder to a coarse tolerance (`1e-4`) and polishes with the `f64`
//! decoder to the configured one; on the anchors' PointNet decoder the result
//! matches the pure-`f64` solve to ≈1e-11 in energy and ≈1e-6 · ‖z_b − z_a‖ in
//! the path (tested).

use std::collections::VecDeque;
use std::time::Instant;

use lasesom_core::{CoreError, Decoder, Mat};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::metric::{
    check_codes, cotangent_block, decoded_measures, dist, latent_length,
    reparametrize_equal_spacing, resample_polyline, straight_line, EnergyProblem, Eval,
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
    /// [`solve_geodesics`]: pairs advanced in lock-step with one shared decoder
    /// batch per round (1: every pair on its own).
    pub batch_pairs: usize,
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
            batch_pairs: 16,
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

/// An in-progress line search.
struct Search {
    /// Search direction.
    d: Vec<f64>,
    /// `∇Eᵀd` at the current iterate (< 0).
    dg0: f64,
    alpha: f64,
    lo: f64,
    hi: f64,
    trials: usize,
    /// Best point seen that satisfies Armijo but not the curvature condition.
    best: Option<(Vec<f64>, Eval)>,
    /// The trial point waiting for its evaluation.
    xt: Vec<f64>,
    /// The L-BFGS memory was already dropped once in this iteration.
    tried_reset: bool,
}

enum Phase {
    /// Waiting for the evaluation of the initial curve.
    Start,
    /// Waiting for a line-search trial.
    Search(Search),
    /// Finished.
    Done(Termination),
}

/// The endpoints have one length and are codes the decoder accepts.
fn check_endpoints<D: Decoder + ?Sized>(
    dec: &D,
    start: &[f64],
    end: &[f64],
) -> Result<(), GeometryError> {
    if start.len() != end.len() {
        return Err(CoreError::Dim {
            what: "end point length (= start length)".into(),
            expected: start.len(),
            got: end.len(),
        }
        .into());
    }
    let ends = Mat {
        rows: 2,
        cols: start.len(),
        data: start.iter().chain(end).copied().collect(),
    };
    check_codes(dec, &ends, "endpoints")
}

/// A given initial path, checked (codes, at least two points, its ends at
/// `start` and `end`) and resampled to `n + 2` points when it has another count.
fn initial_path<D: Decoder + ?Sized>(
    dec: &D,
    p: &Mat,
    start: &[f64],
    end: &[f64],
    n: usize,
) -> Result<Mat, GeometryError> {
    check_codes(dec, p, "initial path")?;
    if p.rows < 2 {
        return Err(GeometryError::TooFew {
            what: "initial path points".into(),
            min: 2,
            got: p.rows,
        });
    }
    let tol = 1e-9 * (1.0 + dist(start, end));
    for (which, row, want) in [("first", p.row(0), start), ("last", p.row(p.rows - 1), end)] {
        if dist(row, want) > tol {
            return Err(GeometryError::EndpointMismatch {
                which: which.into(),
                expected: want.to_vec(),
                got: row.to_vec(),
            });
        }
    }
    if p.rows == n + 2 {
        Ok(p.clone())
    } else {
        resample_polyline(p, n + 2)
    }
}

/// One geodesic solve as a state machine: it asks for energy+gradient
/// evaluations ([`Run::pending`]) and consumes them ([`Run::feed`]), so that a
/// single solve and a lock-step batch of solves (one decode for all pairs) share
/// the same logic.
struct Run<'c> {
    cfg: &'c GeodesicConfig,
    k: usize,
    n: usize,
    curve: Mat,
    energy_line: f64,
    /// The decoded endpoints (from the straight line's decode).
    g_ends: (Vec<f64>, Vec<f64>),
    length_line: f64,
    pre: Option<Laplacian>,
    rule: Laplacian,
    ell: f64,
    e_ref: f64,
    dt: f64,
    gamma: f64,
    gd_alpha: f64,
    x: Vec<f64>,
    f: Option<Eval>,
    mem: VecDeque<(Vec<f64>, Vec<f64>, f64)>,
    it: usize,
    evaluations: usize,
    energy_history: Vec<f64>,
    length_history: Vec<f64>,
    phase: Phase,
    t0: Instant,
    elapsed_s: f64,
}

impl<'c> Run<'c> {
    /// Validates the input and builds the initial curve; decodes the straight line
    /// once (for `E_ref` and the reported line measures).
    fn new<D: Decoder + ?Sized>(
        dec: &D,
        start: &[f64],
        end: &[f64],
        init: &Init,
        cfg: &'c GeodesicConfig,
    ) -> Result<Self, GeometryError> {
        let t0 = Instant::now();
        cfg.validate()?;
        let k = dec.latent_dim();
        check_endpoints(dec, start, end)?;
        let n = cfg.n_interior;
        let segments = n + 1;
        let line = straight_line(start, end, segments);
        let mut curve = match init {
            Init::Linear => line.clone(),
            Init::Path(p) => initial_path(dec, p, start, end, n)?,
        };
        curve.row_mut(0).copy_from_slice(start);
        curve.row_mut(n + 1).copy_from_slice(end);
        let line_y = dec.decode(&line);
        let line_dec = decoded_measures(&line_y);
        if !line_dec.energy.is_finite() {
            return Err(GeometryError::DecoderNonFinite {
                what: "straight line between the endpoints".into(),
            });
        }
        let mut ell = dist(start, end);
        if ell == 0.0 {
            ell = latent_length(&curve);
        }
        let x = curve.data[k..(n + 1) * k].to_vec();
        Ok(Self {
            cfg,
            k,
            n,
            curve,
            energy_line: line_dec.energy,
            length_line: line_dec.length,
            // rows are decoded independently, so the line's end rows are the
            // endpoints' decodes
            g_ends: (line_y.row(0).to_vec(), line_y.row(n + 1).to_vec()),
            pre: (cfg.preconditioner == Preconditioner::Laplacian).then(|| Laplacian::new(n)),
            rule: Laplacian::new(n),
            ell,
            e_ref: line_dec.energy,
            dt: 1.0 / segments as f64,
            gamma: 0.0,
            gd_alpha: 0.0,
            x,
            f: None,
            mem: VecDeque::new(),
            it: 0,
            evaluations: 0,
            energy_history: Vec::new(),
            length_history: Vec::new(),
            phase: Phase::Start,
            t0,
            elapsed_s: 0.0,
        })
    }

    /// The point whose evaluation is needed next, or `None` when finished.
    fn pending(&self) -> Option<&[f64]> {
        match &self.phase {
            Phase::Start => Some(&self.x),
            Phase::Search(s) => Some(&s.xt),
            Phase::Done(_) => None,
        }
    }

    fn precondition(&self, v: &mut [f64]) {
        if let Some(l) = &self.pre {
            l.solve(v, self.k);
        }
    }

    /// `ρ`: flat-model Newton step relative to `ℓ` (module docs).
    fn grad_rel(&self, g: &[f64]) -> f64 {
        let mut d = g.to_vec();
        self.rule.solve(&mut d, self.k);
        let mx = d
            .chunks_exact(self.k)
            .map(|c| dot(c, c))
            .fold(0.0, f64::max)
            .sqrt();
        self.dt * self.ell / (2.0 * self.e_ref) * mx
    }

    fn finish(&mut self, reason: Termination) {
        self.phase = Phase::Done(reason);
        self.elapsed_s = self.t0.elapsed().as_secs_f64();
    }

    /// Consumes the evaluation of [`Self::pending`].
    fn feed(&mut self, e: Eval) -> Result<(), GeometryError> {
        self.evaluations += 1;
        match std::mem::replace(&mut self.phase, Phase::Start) {
            Phase::Start => {
                if !e.energy.is_finite() || e.grad.iter().any(|v| !v.is_finite()) {
                    return Err(GeometryError::DecoderNonFinite {
                        what: "initial curve".into(),
                    });
                }
                if self.e_ref <= 0.0 {
                    self.e_ref = e.energy;
                }
                // flat-decoder curvature a² = 2 E_ref / ℓ²: Hessian (a²/δt) T, λ_max(T) < 4
                let e_ref = self.e_ref;
                self.gamma = match self.cfg.preconditioner {
                    Preconditioner::Laplacian => self.dt * self.ell * self.ell / (2.0 * e_ref),
                    Preconditioner::None => self.dt * self.ell * self.ell / (8.0 * e_ref),
                };
                self.gd_alpha = self.gamma / 1.5;
                self.energy_history.push(e.energy);
                self.length_history.push(e.length);
                self.f = Some(e);
                self.begin_iteration(false);
            }
            Phase::Search(s) => self.line_search(s, e),
            Phase::Done(r) => self.phase = Phase::Done(r),
        }
        Ok(())
    }

    /// Termination tests, then the next search direction and first trial.
    fn begin_iteration(&mut self, tried_reset: bool) {
        let cfg = self.cfg;
        let f = self.f.as_ref().expect("evaluated");
        if !(self.e_ref > 0.0 && self.e_ref.is_finite() && self.ell > 0.0) {
            return self.finish(Termination::Degenerate);
        }
        let g2 = dot(&f.grad, &f.grad);
        if cfg.grad_tol_abs.is_some_and(|eps| g2 < eps) {
            return self.finish(Termination::GradientAbsolute);
        }
        if self.grad_rel(&f.grad) < cfg.grad_tol_rel {
            return self.finish(Termination::GradientRelative);
        }
        let (w, it) = (cfg.energy_window, self.it);
        if w > 0
            && it >= w
            && self.energy_history[it - w] - f.energy <= cfg.energy_rel_tol * f.energy.abs()
        {
            return self.finish(Termination::EnergyChange);
        }
        if it >= cfg.max_iterations {
            return self.finish(Termination::MaxIterations);
        }
        if cfg
            .time_limit_s
            .is_some_and(|t| self.t0.elapsed().as_secs_f64() >= t)
        {
            return self.finish(Termination::TimeLimit);
        }
        let (d, alpha) = match cfg.method {
            Method::GradientDescent => {
                let mut d: Vec<f64> = f.grad.iter().map(|v| -v).collect();
                self.precondition(&mut d);
                (d, self.gd_alpha * 1.5)
            }
            Method::Lbfgs => {
                let mut d = self.lbfgs_direction(&f.grad);
                if dot(&d, &f.grad) >= 0.0 {
                    self.mem.clear();
                    d = self.lbfgs_direction(&f.grad);
                }
                (d, 1.0)
            }
        };
        let dg0 = dot(&f.grad, &d);
        if dg0 >= 0.0 || dg0.is_nan() {
            // zero (or non-finite) gradient direction: nothing left to decrease
            return self.finish(Termination::NoDescent);
        }
        let xt = axpy(&self.x, alpha, &d);
        self.phase = Phase::Search(Search {
            d,
            dg0,
            alpha,
            lo: 0.0,
            hi: f64::INFINITY,
            trials: 0,
            best: None,
            xt,
            tried_reset,
        });
    }

    /// Two-loop recursion: `−H ∇E` with `H₀ = γ P⁻¹`.
    fn lbfgs_direction(&self, g: &[f64]) -> Vec<f64> {
        let mut q = g.to_vec();
        let mut alphas = vec![0.0; self.mem.len()];
        for (i, (s, y, rho)) in self.mem.iter().enumerate().rev() {
            let a = rho * dot(s, &q);
            alphas[i] = a;
            for (qj, yj) in q.iter_mut().zip(y) {
                *qj -= a * yj;
            }
        }
        self.precondition(&mut q);
        for v in &mut q {
            *v *= self.gamma;
        }
        for (i, (s, y, rho)) in self.mem.iter().enumerate() {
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

    /// One line-search step with the evaluation `ft` of the trial `s.xt`:
    /// Armijo backtracking (gradient descent) or weak Wolfe (L-BFGS).
    fn line_search(&mut self, mut s: Search, ft: Eval) {
        let cfg = self.cfg;
        let f = self.f.as_ref().expect("evaluated");
        s.trials += 1;
        let armijo = ft.energy.is_finite()
            && ft.grad.iter().all(|v| v.is_finite())
            && ft.energy <= f.energy + cfg.armijo_c1 * s.alpha * s.dg0;
        match cfg.method {
            Method::GradientDescent => {
                if armijo {
                    self.gd_alpha = s.alpha;
                    return self.accept(s.xt, ft);
                }
                s.alpha *= 0.5;
            }
            Method::Lbfgs => {
                if !armijo {
                    s.hi = s.alpha;
                } else if dot(&ft.grad, &s.d) < cfg.wolfe_c2 * s.dg0 {
                    s.lo = s.alpha;
                    if s.best.as_ref().is_none_or(|b| ft.energy <= b.1.energy) {
                        s.best = Some((std::mem::take(&mut s.xt), ft));
                    }
                } else {
                    return self.accept(s.xt, ft);
                }
                s.alpha = if s.hi.is_finite() {
                    0.5 * (s.lo + s.hi)
                } else {
                    2.0 * s.alpha
                };
            }
        }
        if s.trials >= cfg.max_line_search {
            if let Some((xb, fb)) = s.best {
                return self.accept(xb, fb);
            }
            if cfg.method == Method::Lbfgs && !s.tried_reset && !self.mem.is_empty() {
                self.mem.clear();
                return self.begin_iteration(true);
            }
            return self.finish(Termination::NoDescent);
        }
        s.xt = axpy(&self.x, s.alpha, &s.d);
        self.phase = Phase::Search(s);
    }

    fn accept(&mut self, xt: Vec<f64>, ft: Eval) {
        let f = self.f.take().expect("evaluated");
        if self.cfg.method == Method::Lbfgs {
            let s: Vec<f64> = xt.iter().zip(&self.x).map(|(a, b)| a - b).collect();
            let y: Vec<f64> = ft.grad.iter().zip(&f.grad).map(|(a, b)| a - b).collect();
            let sy = dot(&s, &y);
            let yy = dot(&y, &y);
            if sy > 1e-10 * dot(&s, &s).sqrt() * yy.sqrt() {
                let mut py = y.clone();
                self.precondition(&mut py);
                self.gamma = sy / dot(&y, &py);
                if self.mem.len() == self.cfg.lbfgs_memory {
                    self.mem.pop_front();
                }
                self.mem.push_back((s, y, 1.0 / sy));
            }
        }
        self.x = xt;
        self.it += 1;
        self.energy_history.push(ft.energy);
        self.length_history.push(ft.length);
        self.f = Some(ft);
        self.begin_iteration(false);
    }

    /// The result (after the optional reparametrisation).
    fn into_geodesic<D: Decoder + ?Sized>(mut self, dec: &D) -> Result<Geodesic, GeometryError> {
        let reason = match self.phase {
            Phase::Done(r) => r,
            _ => unreachable!("into_geodesic before the run finished"),
        };
        let f = self.f.take().expect("evaluated");
        let (k, n) = (self.k, self.n);
        self.curve.data[k..(n + 1) * k].copy_from_slice(&self.x);
        let degenerate = reason == Termination::Degenerate;
        let grad_rel = if degenerate {
            0.0
        } else {
            self.grad_rel(&f.grad)
        };
        let (mut energy, mut length) = (f.energy, f.length);
        if self.cfg.reparametrize {
            self.curve = reparametrize_equal_spacing(dec, &self.curve, 3)?;
            let d = decoded_measures(&dec.decode(&self.curve));
            energy = d.energy;
            length = d.length;
        }
        Ok(Geodesic {
            path: self.curve,
            energy,
            length,
            energy_line: self.energy_line,
            length_line: self.length_line,
            energy_history: self.energy_history,
            length_history: self.length_history,
            iterations: self.it,
            reason,
            evaluations: self.evaluations,
            grad_sq_sum: dot(&f.grad, &f.grad),
            grad_rel,
            elapsed_s: if self.cfg.reparametrize {
                self.t0.elapsed().as_secs_f64()
            } else {
                self.elapsed_s
            },
        })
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
/// [`CoreError::Dim`](lasesom_core::CoreError::Dim) / [`GeometryError::NonFinite`] for bad endpoints or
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
    let mut run = Run::new(dec, start, end, init, cfg)?;
    let (g_start, g_end) = std::mem::take(&mut run.g_ends);
    let prob = EnergyProblem {
        dec,
        g_start,
        g_end,
        n: cfg.n_interior,
        k: start.len(),
    };
    while let Some(x) = run.pending() {
        let e = prob.eval(x);
        run.feed(e)?;
    }
    run.into_geodesic(dec)
}

/// A geodesic solved in two stages by [`solve_geodesic_refined`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RefinedGeodesic {
    /// The final stage (the `fine` decoder, started from the coarse path): its
    /// path, energies, lengths and stopping reason are those of the `fine`
    /// decoder; its counters cover the fine stage only.
    pub geodesic: Geodesic,
    /// The coarse stage (the `coarse` decoder from the requested start; energies
    /// as the coarse decoder evaluates them).
    pub coarse: Geodesic,
    /// Wall-clock seconds of both stages.
    pub elapsed_s: f64,
}

impl RefinedGeodesic {
    /// Iterations of both stages.
    pub fn iterations(&self) -> usize {
        self.coarse.iterations + self.geodesic.iterations
    }

    /// Energy+gradient evaluations of both stages.
    pub fn evaluations(&self) -> usize {
        self.coarse.evaluations + self.geodesic.evaluations
    }
}

/// Solves a geodesic with a cheap `coarse` decoder first and polishes it with an
/// accurate `fine` one — typically the same network evaluated in `f32` and in
/// `f64` (`lasesom_nn::MlpDecoder::with_precision`): most iterations then run at
/// the fast precision, and the result is a converged solution **of the fine
/// decoder** (its own stopping test, its energy).
///
/// Stage 1 runs `cfg` on `coarse` from `init`, with `grad_tol_rel` replaced by
/// `coarse_grad_tol_rel` (a coarse decoder's rounding limits how far its own
/// gradient test can go: with `f32` rounding, `1e-5` on the anchors' PointNet
/// decoder) and reparametrisation off. Stage 2 runs `cfg` on `fine` from the
/// stage-1 path (a fresh L-BFGS memory; a `time_limit_s` covers both stages, so
/// stage 2 gets what stage 1 left). The fine stage's energies are monotone; the coarse stage's
/// are monotone as the coarse decoder sees them.
///
/// # Errors
/// As [`solve_geodesic`]; [`CoreError::Dim`](lasesom_core::CoreError::Dim) when the two decoders have
/// different latent widths; [`GeometryError::Config`] for a negative or
/// non-finite `coarse_grad_tol_rel`.
pub fn solve_geodesic_refined<C: Decoder + ?Sized, F: Decoder + ?Sized>(
    coarse: &C,
    fine: &F,
    start: &[f64],
    end: &[f64],
    init: &Init,
    cfg: &GeodesicConfig,
    coarse_grad_tol_rel: f64,
) -> Result<RefinedGeodesic, GeometryError> {
    let t0 = Instant::now();
    if coarse.latent_dim() != fine.latent_dim() {
        return Err(CoreError::Dim {
            what: "coarse decoder latent width (= fine decoder's)".into(),
            expected: fine.latent_dim(),
            got: coarse.latent_dim(),
        }
        .into());
    }
    if !(coarse_grad_tol_rel.is_finite() && coarse_grad_tol_rel >= 0.0) {
        return Err(GeometryError::Config(format!(
            "coarse_grad_tol_rel must be finite and ≥ 0, got {coarse_grad_tol_rel}"
        )));
    }
    let coarse_cfg = GeodesicConfig {
        grad_tol_rel: coarse_grad_tol_rel,
        reparametrize: false,
        ..cfg.clone()
    };
    let c = solve_geodesic(coarse, start, end, init, &coarse_cfg)?;
    let mut fine_cfg = cfg.clone();
    if let Some(t) = cfg.time_limit_s {
        fine_cfg.time_limit_s = Some((t - t0.elapsed().as_secs_f64()).max(0.0));
    }
    let g = solve_geodesic(fine, start, end, &Init::Path(c.path.clone()), &fine_cfg)?;
    Ok(RefinedGeodesic {
        geodesic: g,
        coarse: c,
        elapsed_s: t0.elapsed().as_secs_f64(),
    })
}

/// Solves many geodesics. Pairs are grouped in chunks of
/// [`GeodesicConfig::batch_pairs`] that advance in **lock-step**: every round,
/// the pending evaluations of all unfinished pairs of a chunk go through the
/// decoder as **one** batch (one `decode_and_pullback` of up to
/// `batch_pairs · n_interior` codes: big GEMMs instead of many small ones);
/// chunks run in parallel on rayon threads (the decoder is `Sync`). Each pair
/// follows exactly the iterations of [`solve_geodesic`] (same results, up to the
/// decoder's rounding when a row's value depends on the batch size). Results are
/// in the order of `problems`; a bad pair gives an `Err` in its slot without
/// affecting the others.
///
/// # Errors
/// Per problem, as [`solve_geodesic`].
pub fn solve_geodesics<D: Decoder + ?Sized>(
    dec: &D,
    problems: &[GeodesicProblem],
    cfg: &GeodesicConfig,
) -> Vec<Result<Geodesic, GeometryError>> {
    let chunk = cfg.batch_pairs.max(1);
    let chunks: Vec<Vec<Result<Geodesic, GeometryError>>> = problems
        .par_chunks(chunk)
        .map(|c| solve_lockstep(dec, c, cfg))
        .collect();
    chunks.into_iter().flatten().collect()
}

/// Lock-step solve of a few pairs with shared decoder batches.
fn solve_lockstep<D: Decoder + ?Sized>(
    dec: &D,
    problems: &[GeodesicProblem],
    cfg: &GeodesicConfig,
) -> Vec<Result<Geodesic, GeometryError>> {
    let mut out: Vec<Option<Result<Geodesic, GeometryError>>> =
        (0..problems.len()).map(|_| None).collect();
    let mut runs: Vec<(usize, Run<'_>)> = Vec::new();
    for (i, p) in problems.iter().enumerate() {
        match Run::new(dec, &p.start, &p.end, &p.init, cfg) {
            Ok(r) => runs.push((i, r)),
            Err(e) => out[i] = Some(Err(e)),
        }
    }
    if !runs.is_empty() {
        // decoded endpoints of every pair (from each pair's straight-line decode)
        let k = dec.latent_dim();
        let g_ends: Vec<(Vec<f64>, Vec<f64>)> = runs
            .iter_mut()
            .map(|(_, r)| std::mem::take(&mut r.g_ends))
            .collect();
        let n = cfg.n_interior;
        loop {
            let active: Vec<usize> = (0..runs.len())
                .filter(|&j| runs[j].1.pending().is_some())
                .collect();
            if active.is_empty() {
                break;
            }
            let mut z = Mat::zeros(active.len() * n, k);
            for (b, &j) in active.iter().enumerate() {
                z.data[b * n * k..(b + 1) * n * k]
                    .copy_from_slice(runs[j].1.pending().expect("active"));
            }
            let mut el = vec![(0.0, 0.0); active.len()];
            let mut cot = |y: &Mat| -> Mat {
                let dim = y.cols;
                let mut v = Vec::with_capacity(y.rows * dim);
                for (b, &j) in active.iter().enumerate() {
                    el[b] = cotangent_block(
                        &g_ends[j].0,
                        &g_ends[j].1,
                        &y.data[b * n * dim..(b + 1) * n * dim],
                        n,
                        dim,
                        &mut v,
                    );
                }
                Mat {
                    rows: y.rows,
                    cols: dim,
                    data: v,
                }
            };
            let (_y, g) = dec.decode_and_pullback(&z, &mut cot);
            for (b, &j) in active.iter().enumerate() {
                let e = Eval {
                    energy: el[b].0,
                    length: el[b].1,
                    grad: g.data[b * n * k..(b + 1) * n * k].to_vec(),
                };
                if let Err(err) = runs[j].1.feed(e) {
                    runs[j].1.finish(Termination::NoDescent);
                    out[runs[j].0] = Some(Err(err));
                }
            }
        }
        for (i, r) in runs {
            if out[i].is_none() {
                out[i] = Some(r.into_geodesic(dec));
            }
        }
    }
    out.into_iter()
        .map(|r| r.expect("every problem has a result"))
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
