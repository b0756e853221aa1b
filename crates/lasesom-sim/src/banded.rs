//! Symmetric banded matrices and their Cholesky factorisation, the linear algebra
//! of the Newton solvers (rod: half-bandwidth 8; sheet: about three grid rows).

/// A symmetric `n × n` matrix with half-bandwidth `b`, lower band stored by rows:
/// entry `(i, i - k)` for `k = 0..=b`.
#[derive(Clone, Debug)]
pub struct BandedSym {
    n: usize,
    b: usize,
    data: Vec<f64>,
}

impl BandedSym {
    /// A zero matrix.
    pub fn zeros(n: usize, b: usize) -> Self {
        Self {
            n,
            b,
            data: vec![0.0; n * (b + 1)],
        }
    }

    /// Dimension.
    pub fn n(&self) -> usize {
        self.n
    }

    /// Half-bandwidth.
    pub fn bandwidth(&self) -> usize {
        self.b
    }

    /// Sets every entry to zero.
    pub fn clear(&mut self) {
        self.data.iter_mut().for_each(|v| *v = 0.0);
    }

    /// Entry `(i, j)` (zero outside the band).
    pub fn get(&self, i: usize, j: usize) -> f64 {
        let (i, j) = if i >= j { (i, j) } else { (j, i) };
        if i - j > self.b {
            0.0
        } else {
            self.data[i * (self.b + 1) + (i - j)]
        }
    }

    /// Adds `v` to entry `(i, j)`, `i >= j` (the lower triangle).
    ///
    /// # Panics
    /// When `(i, j)` lies outside the band (a programming error).
    #[inline]
    pub fn add_lower(&mut self, i: usize, j: usize, v: f64) {
        debug_assert!(i >= j);
        assert!(
            i - j <= self.b,
            "banded entry ({i}, {j}) outside half-bandwidth {}",
            self.b
        );
        self.data[i * (self.b + 1) + (i - j)] += v;
    }

    /// Replaces row and column `i` by those of the identity (a fixed degree of freedom).
    pub fn fix(&mut self, i: usize) {
        let b = self.b;
        for k in 1..=b.min(i) {
            self.data[i * (b + 1) + k] = 0.0;
        }
        for r in i + 1..(i + b + 1).min(self.n) {
            self.data[r * (b + 1) + (r - i)] = 0.0;
        }
        self.data[i * (b + 1)] = 1.0;
    }

    /// The diagonal.
    pub fn diag(&self) -> Vec<f64> {
        (0..self.n).map(|i| self.data[i * (self.b + 1)]).collect()
    }

    /// `y = A x`.
    pub fn mul_vec(&self, x: &[f64]) -> Vec<f64> {
        let mut y = vec![0.0; self.n];
        for i in 0..self.n {
            for k in 0..=self.b.min(i) {
                let a = self.data[i * (self.b + 1) + k];
                let j = i - k;
                y[i] += a * x[j];
                if k > 0 {
                    y[j] += a * x[i];
                }
            }
        }
        y
    }

    /// Cholesky factor of `A + diag(shift)`, or `None` when that matrix is not
    /// (numerically) positive definite.
    pub fn cholesky(&self, shift: Option<&[f64]>) -> Option<BandedCholesky> {
        let (n, b) = (self.n, self.b);
        let w = b + 1;
        let mut l = self.data.clone();
        if let Some(s) = shift {
            for i in 0..n {
                l[i * w] += s[i];
            }
        }
        for i in 0..n {
            let j0 = i.saturating_sub(b);
            for j in j0..=i {
                // L(i,j) = (A(i,j) - sum_k L(i,k) L(j,k)) / L(j,j)
                let mut s = l[i * w + (i - j)];
                let k0 = j0.max(j.saturating_sub(b));
                for k in k0..j {
                    s -= l[i * w + (i - k)] * l[j * w + (j - k)];
                }
                if i == j {
                    let a = self.data[i * w] + shift.map_or(0.0, |s| s[i]);
                    if !(s > 1e-13 * a.abs().max(f64::MIN_POSITIVE)) || !s.is_finite() {
                        return None;
                    }
                    l[i * w] = s.sqrt();
                } else {
                    l[i * w + (i - j)] = s / l[j * w];
                }
            }
        }
        Some(BandedCholesky { n, b, l })
    }
}

/// The lower Cholesky factor `L` (`A = L Lᵀ`) of a [`BandedSym`].
#[derive(Clone, Debug)]
pub struct BandedCholesky {
    n: usize,
    b: usize,
    l: Vec<f64>,
}

impl BandedCholesky {
    /// Solves `A x = rhs` in place.
    pub fn solve(&self, x: &mut [f64]) {
        let (n, b) = (self.n, self.b);
        let w = b + 1;
        for i in 0..n {
            let mut s = x[i];
            for k in i.saturating_sub(b)..i {
                s -= self.l[i * w + (i - k)] * x[k];
            }
            x[i] = s / self.l[i * w];
        }
        for i in (0..n).rev() {
            let mut s = x[i];
            for r in i + 1..(i + b + 1).min(n) {
                s -= self.l[r * w + (r - i)] * x[r];
            }
            x[i] = s / self.l[i * w];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn banded_cholesky_solves_against_dense_product() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let (n, b) = (30, 4);
        let mut a = BandedSym::zeros(n, b);
        for i in 0..n {
            for j in i.saturating_sub(b)..=i {
                let v: f64 = rng.random_range(-1.0..1.0);
                a.add_lower(i, j, if i == j { 10.0 + v } else { v });
            }
        }
        let x: Vec<f64> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
        let mut y = a.mul_vec(&x);
        // dense check of mul_vec
        for i in 0..n {
            let s: f64 = (0..n).map(|j| a.get(i, j) * x[j]).sum();
            assert!((s - y[i]).abs() < 1e-12);
        }
        a.cholesky(None).unwrap().solve(&mut y);
        for i in 0..n {
            assert!((y[i] - x[i]).abs() < 1e-10);
        }
        // an indefinite matrix is refused
        let mut m = BandedSym::zeros(2, 1);
        m.add_lower(0, 0, 1.0);
        m.add_lower(1, 0, 2.0);
        m.add_lower(1, 1, 1.0);
        assert!(m.cholesky(None).is_none());
        assert!(m.cholesky(Some(&[3.0, 3.0])).is_some());
    }
}
