//! Second-order forward-mode automatic differentiation on small fixed-size
//! variable sets ("jets"), used to get exact local gradients and Hessians of the
//! elastic energy terms without hand-derived second derivatives.

use std::ops::{Add, Div, Mul, Neg, Sub};

/// The scalar operations the energy terms need, implemented by `f64` (energy
/// only) and [`Jet`] (energy, gradient and Hessian).
pub trait Real:
    Copy
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + Add<f64, Output = Self>
    + Sub<f64, Output = Self>
    + Mul<f64, Output = Self>
{
    /// A constant.
    fn cst(v: f64) -> Self;
    /// The value.
    fn val(&self) -> f64;
}

impl Real for f64 {
    fn cst(v: f64) -> Self {
        v
    }
    fn val(&self) -> f64 {
        *self
    }
}

/// A value with its gradient and (full, symmetric) Hessian with respect to `N`
/// independent variables.
#[derive(Clone, Copy, Debug)]
pub struct Jet<const N: usize> {
    /// Value.
    pub v: f64,
    /// Gradient.
    pub g: [f64; N],
    /// Hessian, row-major, symmetric.
    pub h: [[f64; N]; N],
}

impl<const N: usize> Jet<N> {
    /// The independent variable number `i` at value `v`.
    pub fn var(v: f64, i: usize) -> Self {
        let mut j = Self::cst(v);
        j.g[i] = 1.0;
        j
    }

    /// `f(self)` given `f`, `f'`, `f''` at the value.
    fn chain(self, f: f64, df: f64, d2f: f64) -> Self {
        let mut out = Self {
            v: f,
            g: [0.0; N],
            h: [[0.0; N]; N],
        };
        for i in 0..N {
            out.g[i] = df * self.g[i];
        }
        for i in 0..N {
            for k in 0..N {
                out.h[i][k] = df * self.h[i][k] + d2f * self.g[i] * self.g[k];
            }
        }
        out
    }

    /// Reciprocal `1 / self`.
    pub fn recip(self) -> Self {
        let r = 1.0 / self.v;
        self.chain(r, -r * r, 2.0 * r * r * r)
    }
}

impl<const N: usize> Real for Jet<N> {
    fn cst(v: f64) -> Self {
        Self {
            v,
            g: [0.0; N],
            h: [[0.0; N]; N],
        }
    }
    fn val(&self) -> f64 {
        self.v
    }
}

impl<const N: usize> Add for Jet<N> {
    type Output = Self;
    fn add(mut self, o: Self) -> Self {
        self.v += o.v;
        for i in 0..N {
            self.g[i] += o.g[i];
            for k in 0..N {
                self.h[i][k] += o.h[i][k];
            }
        }
        self
    }
}

impl<const N: usize> Sub for Jet<N> {
    type Output = Self;
    fn sub(mut self, o: Self) -> Self {
        self.v -= o.v;
        for i in 0..N {
            self.g[i] -= o.g[i];
            for k in 0..N {
                self.h[i][k] -= o.h[i][k];
            }
        }
        self
    }
}

impl<const N: usize> Neg for Jet<N> {
    type Output = Self;
    fn neg(self) -> Self {
        self * -1.0
    }
}

impl<const N: usize> Mul for Jet<N> {
    type Output = Self;
    fn mul(self, o: Self) -> Self {
        let mut out = Self {
            v: self.v * o.v,
            g: [0.0; N],
            h: [[0.0; N]; N],
        };
        for i in 0..N {
            out.g[i] = self.v * o.g[i] + o.v * self.g[i];
        }
        for i in 0..N {
            for k in 0..N {
                out.h[i][k] = self.v * o.h[i][k]
                    + o.v * self.h[i][k]
                    + self.g[i] * o.g[k]
                    + o.g[i] * self.g[k];
            }
        }
        out
    }
}

impl<const N: usize> Div for Jet<N> {
    type Output = Self;
    #[allow(clippy::suspicious_arithmetic_impl)]
    fn div(self, o: Self) -> Self {
        self * o.recip()
    }
}

impl<const N: usize> Add<f64> for Jet<N> {
    type Output = Self;
    fn add(mut self, c: f64) -> Self {
        self.v += c;
        self
    }
}

impl<const N: usize> Sub<f64> for Jet<N> {
    type Output = Self;
    fn sub(mut self, c: f64) -> Self {
        self.v -= c;
        self
    }
}

impl<const N: usize> Mul<f64> for Jet<N> {
    type Output = Self;
    fn mul(mut self, c: f64) -> Self {
        self.v *= c;
        for i in 0..N {
            self.g[i] *= c;
            for k in 0..N {
                self.h[i][k] *= c;
            }
        }
        self
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jet_matches_analytic_derivatives() {
        // f(x, y) = x^2 y / (1 + y) at (1.5, 0.7)
        let x = Jet::<2>::var(1.5, 0);
        let y = Jet::<2>::var(0.7, 1);
        let f = x * x * y / (y + 1.0);
        let (xv, yv) = (1.5f64, 0.7f64);
        let d = 1.0 + yv;
        assert!((f.v - xv * xv * yv / d).abs() < 1e-14);
        assert!((f.g[0] - 2.0 * xv * yv / d).abs() < 1e-13);
        assert!((f.g[1] - xv * xv / (d * d)).abs() < 1e-13);
        assert!((f.h[0][0] - 2.0 * yv / d).abs() < 1e-13);
        assert!((f.h[0][1] - 2.0 * xv / (d * d)).abs() < 1e-13);
        assert!((f.h[1][0] - f.h[0][1]).abs() < 1e-14);
        assert!((f.h[1][1] + 2.0 * xv * xv / (d * d * d)).abs() < 1e-13);
    }
}
