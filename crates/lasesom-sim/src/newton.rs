//! Damped Newton minimisation with a banded Hessian, Levenberg–Marquardt style
//! diagonal shifts when the Hessian is indefinite, and an Armijo backtracking
//! line search, so the energy decreases monotonically.

use crate::banded::BandedSym;
use serde::{Deserialize, Serialize};

/// An energy to minimise over increments `u` of its current state.
pub trait Problem {
    /// Number of degrees of freedom.
    fn ndof(&self) -> usize;
    /// Half-bandwidth of the Hessian.
    fn half_bandwidth(&self) -> usize;
    /// Energy at increment `u` (joules).
    fn energy(&self, u: &[f64]) -> f64;
    /// Gradient and Hessian at `u = 0`, fixed degrees of freedom included (the
    /// solver masks them).
    fn assemble(&self, g: &mut [f64], h: &mut BandedSym);
    /// The exact Hessian for the stability test at convergence, where [`Problem::assemble`]
    /// returns a positive semi-definite approximation (the default: the same).
    fn assemble_exact(&self, g: &mut [f64], h: &mut BandedSym) {
        self.assemble(g, h);
    }
    /// Whether [`Problem::assemble`] is an approximation (then the stability test
    /// re-assembles with [`Problem::assemble_exact`]).
    fn approximate_hessian(&self) -> bool {
        false
    }
    /// Whether degree of freedom `i` is held fixed.
    fn is_fixed(&self, i: usize) -> bool;
    /// Factor converting gradient entry `i` into a residual force in newtons
    /// (1 for positions; `1 / length` for rotations).
    fn residual_scale(&self, i: usize) -> f64;
    /// Largest step fraction allowed for direction `p` (a trust cap).
    fn step_cap(&self, p: &[f64]) -> f64 {
        let _ = p;
        1.0
    }
    /// Applies the increment `u` to the state.
    fn commit(&mut self, u: &[f64]);
}

/// Solver settings.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default)]
pub struct NewtonOptions {
    /// Residual force tolerance in newtons (max over free degrees of freedom).
    pub tol: f64,
    /// Iteration limit.
    pub max_iter: usize,
    /// Keep the energy after every accepted step.
    pub record_energy: bool,
}

impl Default for NewtonOptions {
    fn default() -> Self {
        Self {
            tol: 1e-7,
            max_iter: 60,
            record_energy: false,
        }
    }
}

/// What a Newton solve ended with.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct NewtonResult {
    /// Residual below tolerance.
    pub converged: bool,
    /// Newton iterations taken.
    pub iterations: usize,
    /// Final residual force (N).
    pub residual: f64,
    /// Whether the unmodified Hessian was positive definite at the end (a stable equilibrium).
    pub stable: bool,
    /// Energy before the first and after every accepted step (when recorded).
    pub energy_history: Vec<f64>,
}

fn residual_of<P: Problem>(p: &P, g: &[f64]) -> f64 {
    g.iter()
        .enumerate()
        .filter(|(i, _)| !p.is_fixed(*i))
        .map(|(i, v)| (v * p.residual_scale(i)).abs())
        .fold(0.0, f64::max)
}

/// Minimises the energy of `prob` from its current state.
pub fn minimize<P: Problem>(prob: &mut P, opt: &NewtonOptions) -> NewtonResult {
    let n = prob.ndof();
    let b = prob.half_bandwidth();
    let mut g = vec![0.0; n];
    let mut h = BandedSym::zeros(n, b);
    let zero = vec![0.0; n];
    let mut res = NewtonResult::default();
    let mut e0 = prob.energy(&zero);
    if opt.record_energy {
        res.energy_history.push(e0);
    }
    let mut mu_prev = 0.0f64;
    for it in 0..=opt.max_iter {
        g.iter_mut().for_each(|v| *v = 0.0);
        h.clear();
        prob.assemble(&mut g, &mut h);
        for i in 0..n {
            if prob.is_fixed(i) {
                g[i] = 0.0;
                h.fix(i);
            }
        }
        res.residual = residual_of(prob, &g);
        res.iterations = it;
        if res.residual < opt.tol {
            res.converged = true;
            if prob.approximate_hessian() {
                g.iter_mut().for_each(|v| *v = 0.0);
                h.clear();
                assemble_exact_fixed(prob, &mut g, &mut h);
            }
            res.stable = h.cholesky(None).is_some();
            return res;
        }
        if it == opt.max_iter {
            break;
        }
        let step = Step {
            it,
            residual: res.residual,
            e0,
        };
        let accepted = damped_step(prob, &g, &h, mu_prev, &step);
        if let Some((e, mu)) = accepted {
            e0 = e;
            mu_prev = mu;
        }
        if opt.record_energy {
            res.energy_history.push(e0);
        }
        if accepted.is_none() {
            break;
        }
    }
    res.converged = false;
    res
}

/// Assembles the exact gradient and Hessian into `g`, `h` (zeroed by the
/// caller) and fixes the Hessian's rows of fixed degrees of freedom.
fn assemble_exact_fixed<P: Problem>(prob: &P, g: &mut [f64], h: &mut BandedSym) {
    prob.assemble_exact(g, h);
    for i in 0..g.len() {
        if prob.is_fixed(i) {
            h.fix(i);
        }
    }
}

/// Where one Newton iteration starts: its number, residual and energy.
struct Step {
    it: usize,
    residual: f64,
    e0: f64,
}

/// One damped Newton step from gradient `g` and Hessian `h`: exact Newton when
/// the exact Hessian is positive definite; otherwise the problem's positive
/// semi-definite approximation, if it has one, with a Levenberg shift raised
/// until a line search succeeds. Returns the new energy and the shift used, or
/// `None` when no step was accepted.
fn damped_step<P: Problem>(
    prob: &mut P,
    g: &[f64],
    h: &BandedSym,
    mu_prev: f64,
    step: &Step,
) -> Option<(f64, f64)> {
    let n = g.len();
    let mut exact_chol = None;
    if prob.approximate_hessian() {
        let mut ge = vec![0.0; n];
        let mut he = BandedSym::zeros(n, prob.half_bandwidth());
        assemble_exact_fixed(prob, &mut ge, &mut he);
        exact_chol = he.cholesky(None);
    }
    let diag: Vec<f64> = h.diag().iter().map(|d| d.abs().max(1e-12)).collect();
    let mut mu = if mu_prev > 0.0 { mu_prev * 0.1 } else { 0.0 };
    if mu < 1e-8 {
        mu = 0.0;
    }
    for _attempt in 0..40 {
        let shift: Vec<f64> = diag.iter().map(|d| mu * d).collect();
        let chol = match exact_chol.take() {
            Some(c) if mu == 0.0 => Some(c),
            _ => h.cholesky(if mu > 0.0 { Some(&shift) } else { None }),
        };
        let Some(ch) = chol else {
            mu = if mu == 0.0 { 1e-6 } else { mu * 8.0 };
            continue;
        };
        let mut p: Vec<f64> = g.iter().map(|v| -v).collect();
        ch.solve(&mut p);
        if let Some(e) = line_search(prob, g, &p, mu, step) {
            return Some((e, mu));
        }
        mu = if mu == 0.0 { 1e-4 } else { mu * 8.0 };
    }
    None
}

/// Backtracking (Armijo) line search along direction `p`, capped by the
/// problem's step cap; commits and returns the new energy of an accepted step.
fn line_search<P: Problem>(
    prob: &mut P,
    g: &[f64],
    p: &[f64],
    mu: f64,
    step: &Step,
) -> Option<f64> {
    let (n, e0) = (g.len(), step.e0);
    let cap = prob.step_cap(p).min(1.0);
    let slope: f64 = g.iter().zip(p).map(|(a, b)| a * b).sum::<f64>() * cap;
    let mut alpha = cap;
    let mut u = vec![0.0; n];
    for _ls in 0..30 {
        for i in 0..n {
            u[i] = alpha * p[i];
        }
        let e = prob.energy(&u);
        let armijo = e <= e0 + 1e-4 * (alpha / cap) * slope;
        // Near the minimum the decrease drops below round-off: accept a
        // full step that does not raise the energy beyond it.
        let roundoff = alpha == cap && e <= e0 + 1e-12 * e0.abs().max(1e-12);
        if e.is_finite() && (armijo || roundoff) {
            if std::env::var_os("LASESOM_SIM_TRACE").is_some() {
                let (it, res) = (step.it, step.residual);
                eprintln!(
                    "it {it} res {res:.3e} mu {mu:.1e} cap {cap:.2e} alpha {alpha:.2e} e {e:.6e}"
                );
            }
            prob.commit(&u);
            return Some(e);
        }
        alpha *= 0.5;
    }
    None
}
