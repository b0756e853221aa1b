//! The deformation Jacobian `J = ∂s/∂u` (feature per scaled gripper DoF),
//! estimated online: exploratory moves and Broyden updates, and the damped
//! least-squares step.

use nalgebra::{DMatrix, DVector};

/// An `m × n` Jacobian estimate in scaled DoF units.
#[derive(Clone, Debug)]
pub struct Jacobian {
    /// The estimate.
    pub j: DMatrix<f64>,
}

impl Jacobian {
    /// A zero estimate: `m` feature rows, `n` DoF columns.
    pub fn zeros(m: usize, n: usize) -> Self {
        Self {
            j: DMatrix::zeros(m, n),
        }
    }

    /// The Broyden ("good") rank-one update after a move `du` that changed the
    /// feature by `ds`: `J ← J + α (ds − J du) duᵀ / (duᵀ du)`. It corrects `J`
    /// only along `du`; with `α = 1` after a move along one axis it sets that
    /// column to the finite difference `ds / du_i` (how exploration fills `J`).
    /// A move shorter than `1e-9` (no motion) changes nothing. Returns the
    /// relative prediction error `‖ds − J du‖ / ‖ds‖` before the update.
    pub fn broyden(&mut self, ds: &[f64], du: &[f64], alpha: f64) -> f64 {
        let du = DVector::from_column_slice(du);
        let ds = DVector::from_column_slice(ds);
        let nn = du.norm_squared();
        if nn < 1e-18 {
            return 0.0;
        }
        let r = &ds - &self.j * &du;
        let rel = r.norm() / ds.norm().max(1e-300);
        self.j += (alpha / nn) * &r * du.transpose();
        rel
    }

    /// The damped least-squares step `u = argmin ‖e − J u‖² + λ ‖u‖²` with
    /// `λ = damping · tr(JᵀJ) / n` (scale-free: it follows the size of `J`).
    /// Returns zeros for a zero `J`.
    pub fn dls_step(&self, e: &[f64], damping: f64) -> Vec<f64> {
        let n = self.j.ncols();
        let jt = self.j.transpose();
        let mut a = &jt * &self.j;
        let lambda = damping * a.trace() / n as f64;
        if !(lambda > 0.0) || !lambda.is_finite() {
            return vec![0.0; n];
        }
        for i in 0..n {
            a[(i, i)] += lambda;
        }
        let b = jt * DVector::from_column_slice(e);
        match a.cholesky() {
            Some(c) => c.solve(&b).iter().copied().collect(),
            None => vec![0.0; n],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random(m: usize, n: usize, rng: &mut ChaCha8Rng) -> DMatrix<f64> {
        DMatrix::from_fn(m, n, |_, _| rng.random_range(-1.0..1.0))
    }

    #[test]
    fn exploration_recovers_a_linear_map_exactly() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let a = random(24, 12, &mut rng);
        let mut j = Jacobian::zeros(24, 12);
        for i in 0..12 {
            let mut du = vec![0.0; 12];
            du[i] = if i % 2 == 0 { 1.0 } else { -1.0 };
            let ds: Vec<f64> = (&a * DVector::from_column_slice(&du))
                .iter()
                .copied()
                .collect();
            j.broyden(&ds, &du, 1.0);
        }
        assert!((&j.j - &a).norm() < 1e-12 * a.norm());
    }

    #[test]
    fn broyden_converges_to_a_known_jacobian_along_random_moves() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let a = random(24, 12, &mut rng);
        // start 50 % off
        let mut j = Jacobian {
            j: &a + 0.5 * random(24, 12, &mut rng),
        };
        let e0 = (&j.j - &a).norm();
        for _ in 0..120 {
            let du: Vec<f64> = (0..12).map(|_| rng.random_range(-1.0..1.0)).collect();
            let ds: Vec<f64> = (&a * DVector::from_column_slice(&du))
                .iter()
                .copied()
                .collect();
            j.broyden(&ds, &du, 1.0);
        }
        // each update projects the error's rows off one random direction, which
        // removes 1/n of its squared norm on average: after m = 120 moves the
        // norm is expected near (1 − 1/12)^(m/2) = 5.4e-3 of the start
        // (measured 3.5e-3); bound 3 times that
        assert!(
            (&j.j - &a).norm() < 1.6e-2 * e0,
            "{}",
            (&j.j - &a).norm() / e0
        );
    }

    #[test]
    fn dls_step_solves_a_well_posed_system() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let a = random(24, 12, &mut rng);
        let u: Vec<f64> = (0..12).map(|_| rng.random_range(-1.0..1.0)).collect();
        let e: Vec<f64> = (&a * DVector::from_column_slice(&u))
            .iter()
            .copied()
            .collect();
        let j = Jacobian { j: a };
        let got = j.dls_step(&e, 1e-10);
        for (g, w) in got.iter().zip(&u) {
            assert!((g - w).abs() < 1e-6, "{g} vs {w}");
        }
        assert_eq!(Jacobian::zeros(24, 12).dls_step(&e, 0.1), vec![0.0; 12]);
    }
}
