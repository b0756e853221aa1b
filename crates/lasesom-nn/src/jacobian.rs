//! Full decoder Jacobians on the register tiles of [`crate::packed`], in `f64`
//! or `f32` ([`JacobianPlan`]).
//!
//! The Jacobian of code `i` is `J = diag(f_L) W_L ⋯ diag(f_1) W_1 diag(f_0)`:
//! each `Linear` layer's weights `W` and, between them, the product `f` of the
//! elementwise factors (`BatchNorm` scales, activation derivatives of code `i`
//! from the forward cache). It is evaluated right to left on the `input_dim`
//! unit tangents, a `width × k` block `T` per layer: `T ← diag(f) · W · T`.
//!
//! Each product is `W · T` with `W` (`out × inp`, row-major) as the tile's
//! left-hand side, packed **once** by the tile's row groups (the 6-row groups of
//! the 16-register AVX2 file or the 14-row groups of the 32-register AVX-512 /
//! NEON files), and `T` as its right-hand side, kept in the tile's panel layout
//! from one layer to the next (the product writes its output panel by panel, so
//! nothing is repacked). For one row group of `W` (in L1) the contraction runs
//! in blocks of `KC` over every panel of `T` (in L2: 512 × 64 values for the
//! PointNet decoder's last product); `W` streams once per code. Codes run in
//! parallel (one contiguous range per thread); a batch smaller than the pool
//! splits each product's row groups across it instead.
//!
//! Every entry is summed over the contraction in increasing order in the working
//! precision (`f32` accumulates in `f32`), so a code's Jacobian does not depend on
//! the batch.

use std::sync::Mutex;

use lasesom_core::Mat;
use pulp::Simd;
use rayon::prelude::*;

use crate::packed::{max_rows, pack_rows, row_groups, tile_rows, MaxRows, Real, SendPtr, TILE_V};
use crate::ForwardCache;
use lasesom_kernels::simd::Isa;

/// The elementwise factor of a row: a per-channel constant (`BatchNorm`) or the
/// activation derivative of the code at cache slot `slot`.
#[derive(Clone, Debug)]
pub(crate) enum Factor<T> {
    /// `s[r]`.
    Scale(Vec<T>),
    /// `σ'(pre-activation)` of the code, from the forward cache.
    Deriv { slot: usize },
}

/// One `Linear` layer of a [`JacobianPlan`] and the elementwise factors after it.
#[derive(Clone, Debug)]
struct Stage<T> {
    /// `W` packed by `row_groups(out, max)` ([`pack_rows`]).
    w: Vec<T>,
    out: usize,
    inp: usize,
    /// Elementwise ops up to the next `Linear` layer (applied to the `out` rows).
    factors: Vec<Factor<T>>,
}

/// Reusable buffers of one thread's Jacobians.
#[derive(Debug, Default)]
struct Work<T> {
    /// The tangent block `T` in panel layout, and the next one.
    t: Vec<T>,
    next: Vec<T>,
    /// The row-major `D × k` result before the conversion to `f64`.
    y: Vec<T>,
    /// The combined row factors of the current stage.
    fac: Vec<T>,
}

/// A network's Jacobian plan in precision `T` for tiles of at most `max` rows.
#[derive(Debug)]
pub(crate) struct JacobianPlan<T> {
    /// Elementwise factors before the first `Linear` layer (on the `k` inputs).
    pre: Vec<Factor<T>>,
    stages: Vec<Stage<T>>,
    input_dim: usize,
    max: usize,
    pool: Mutex<Vec<Work<T>>>,
}

/// An op of the network as the plan builder sees it.
pub(crate) enum PlanOp<'a> {
    /// `W` row-major `out × inp`.
    Dense {
        w: &'a [f64],
        out: usize,
        inp: usize,
    },
    /// A per-channel scale.
    Scale(&'a [f64]),
    /// An activation with derivative slot `slot`.
    Act { slot: usize },
}

impl<T: Real> JacobianPlan<T> {
    /// The plan of a network given as its ops, for the tile height of `isa`.
    pub fn new<'a>(isa: Isa, input_dim: usize, ops: impl IntoIterator<Item = PlanOp<'a>>) -> Self {
        let max = isa.dispatch(MaxRows);
        let (mut pre, mut stages) = (Vec::new(), Vec::<Stage<T>>::new());
        for op in ops {
            let f = match op {
                PlanOp::Dense { w, out, inp } => {
                    let w: Vec<T> = w.iter().map(|&x| T::from_f64(x)).collect();
                    let mut wp = Vec::new();
                    pack_rows(&w, out, inp, max, &mut wp);
                    stages.push(Stage {
                        w: wp,
                        out,
                        inp,
                        factors: Vec::new(),
                    });
                    continue;
                }
                PlanOp::Scale(s) => Factor::Scale(s.iter().map(|&x| T::from_f64(x)).collect()),
                PlanOp::Act { slot } => Factor::Deriv { slot },
            };
            match stages.last_mut() {
                Some(st) => st.factors.push(f),
                None => pre.push(f),
            }
        }
        Self {
            pre,
            stages,
            input_dim,
            max,
            pool: Mutex::new(Vec::new()),
        }
    }

    fn output_dim(&self) -> usize {
        self.stages.last().map_or(self.input_dim, |s| s.out)
    }

    fn take_work(&self) -> Work<T> {
        let w = self.pool.lock().ok().and_then(|mut p| p.pop());
        w.unwrap_or_default()
    }

    fn give_work(&self, w: Work<T>) {
        if let Ok(mut p) = self.pool.lock() {
            if p.len() < rayon::current_num_threads().max(2) {
                p.push(w);
            }
        }
    }

    /// The Jacobians of every row of `cache` into `out` (`n` matrices `D × k`,
    /// resized; buffers of the right size are reused), at the instruction set
    /// `isa` (whose tile height must be the plan's).
    ///
    /// # Shapes
    /// `cache` for `n` rows → `out`: `n` matrices `output_dim × input_dim`.
    ///
    /// # Panics
    /// If `isa`'s tile height differs from the plan's, or the cache does not
    /// match the network.
    pub fn jacobians(&self, isa: Isa, cache: &ForwardCache, out: &mut Vec<Mat>) {
        assert_eq!(
            isa.dispatch(MaxRows),
            self.max,
            "lasesom-nn: plan for another level"
        );
        let (n, k, d) = (cache.rows(), self.input_dim, self.output_dim());
        out.truncate(n);
        for j in out.iter_mut() {
            if j.data.len() != d * k {
                j.data = vec![0.0; d * k];
            }
            (j.rows, j.cols) = (d, k);
        }
        out.resize_with(n, || Mat::zeros(d, k));
        let threads = rayon::current_num_threads();
        if n >= threads || threads < 2 {
            // one contiguous range of codes per thread
            let per = n.div_ceil(threads.max(1)).max(1);
            out.par_chunks_mut(per).enumerate().for_each(|(c, js)| {
                let mut w = self.take_work();
                for (t, j) in js.iter_mut().enumerate() {
                    self.one(isa, cache, c * per + t, j, &mut w, false);
                }
                self.give_work(w);
            });
        } else {
            let mut w = self.take_work();
            for (i, j) in out.iter_mut().enumerate() {
                self.one(isa, cache, i, j, &mut w, true);
            }
            self.give_work(w);
        }
    }

    /// The Jacobian of row `i` into `j`; `split`: each product's row groups
    /// split across the pool.
    #[allow(clippy::too_many_arguments)]
    fn one(
        &self,
        isa: Isa,
        cache: &ForwardCache,
        i: usize,
        j: &mut Mat,
        w: &mut Work<T>,
        split: bool,
    ) {
        let k = self.input_dim;
        let nr = T::NR;
        let panels = k.div_ceil(nr);
        let Work { t, next, y, fac } = w;
        // T₀ = diag(f₀) in panel layout
        combined(&self.pre, k, cache, i, fac);
        t.clear();
        t.resize(panels * k * nr, T::default());
        for (c, &f) in fac.iter().enumerate() {
            t[((c / nr) * k + c) * nr + c % nr] = f;
        }
        let last = self.stages.len();
        for (si, st) in self.stages.iter().enumerate() {
            combined(&st.factors, st.out, cache, i, fac);
            let rows_out = si + 1 == last;
            let dst = if rows_out { &mut *y } else { &mut *next };
            dst.clear();
            dst.resize(
                if rows_out {
                    st.out * k
                } else {
                    panels * st.out * nr
                },
                T::default(),
            );
            let (tr, fr, cp) = (&t[..], &fac[..], SendPtr(dst.as_mut_ptr()));
            let job = |g0: usize, g1: usize| {
                isa.dispatch(ProductJob {
                    st,
                    max: self.max,
                    t: tr,
                    k,
                    fac: fr,
                    c: cp,
                    rows_out,
                    g0,
                    g1,
                })
            };
            let groups = st.out.div_ceil(self.max);
            let threads = rayon::current_num_threads();
            if split && threads > 1 && groups > 1 {
                (0..threads)
                    .into_par_iter()
                    .for_each(|t| job(t * groups / threads, (t + 1) * groups / threads));
            } else {
                job(0, groups);
            }
            if !rows_out {
                std::mem::swap(t, next);
            }
        }
        if self.stages.is_empty() {
            // no Linear layer: J = diag(f₀)
            y.clear();
            y.resize(k * k, T::default());
            for (c, &f) in fac.iter().enumerate() {
                y[c * k + c] = f;
            }
        }
        for (o, &v) in j.data.iter_mut().zip(y.iter()) {
            *o = v.to_f64();
        }
    }
}

/// The product of `factors` for code `i` of `cache`, per row, into `out`
/// (`width` values; all ones without factors).
fn combined<T: Real>(
    factors: &[Factor<T>],
    width: usize,
    cache: &ForwardCache,
    i: usize,
    out: &mut Vec<T>,
) {
    out.clear();
    out.resize(width, T::from_f64(1.0));
    for f in factors {
        match f {
            Factor::Scale(s) => out.iter_mut().zip(s).for_each(|(o, &s)| *o = *o * s),
            Factor::Deriv { slot } => {
                let d = cache.deriv_row(*slot, i);
                assert_eq!(
                    d.len(),
                    width,
                    "lasesom-nn: the cache belongs to another network"
                );
                out.iter_mut()
                    .zip(d)
                    .for_each(|(o, &d)| *o = *o * T::from_f64(d));
            }
        }
    }
}

/// Row groups `g0..g1` of one stage's product `diag(fac) · W · T` on one thread:
/// into panel layout (`rows_out = false`: the next stage's `T`) or row-major
/// `out × k` (`rows_out`: the result).
struct ProductJob<'a, T> {
    st: &'a Stage<T>,
    max: usize,
    t: &'a [T],
    k: usize,
    fac: &'a [T],
    c: SendPtr<T>,
    rows_out: bool,
    g0: usize,
    g1: usize,
}

/// Bytes of `W` per block of a product: the block (`JKC` columns of about
/// `MC_BYTES / (JKC · size)` rows: 96 `f32` or 48 `f64` rows) stays in L2 beside
/// `T` (128–256 KiB) while each micro-panel of `T` (`JKC ×` one tile width, 16
/// KiB) sits in L1 and every row group of the block passes over it.
const MC_BYTES: usize = 96 << 10;
/// Contraction block of the Jacobian products.
const JKC: usize = 256;

impl<T: Real> pulp::WithSimd for ProductJob<'_, T> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: Simd>(self, s: S) {
        assert_eq!(self.max, max_rows::<S>());
        let (out, inp) = (self.st.out, self.st.inp);
        let panels = self.k.div_ceil(T::NR);
        assert!(self.t.len() == panels * inp * T::NR && self.st.w.len() == out * inp);
        let rows = MC_BYTES / (JKC * std::mem::size_of::<T>());
        let per_block = (rows / self.max).max(1);
        for g in (self.g0..self.g1).step_by(per_block) {
            // SAFETY: the groups g0..g1 are this job's (its contract).
            unsafe { self.block::<S>(s, g, (g + per_block).min(self.g1)) };
        }
    }
}

impl<T: Real> ProductJob<'_, T> {
    /// The row groups `g..g_end` of the product (all contraction blocks and
    /// columns), then their rows' factors.
    ///
    /// # Safety
    /// The groups belong to this job; `c` holds the stage's output layout.
    #[inline(always)]
    unsafe fn block<S: Simd>(&self, s: S, g: usize, g_end: usize) {
        let (out, inp, k, nr) = (self.st.out, self.st.inp, self.k, T::NR);
        let wv = TILE_V * T::lanes::<S>();
        let groups = || row_groups(out, self.max).skip(g).take(g_end - g);
        for k0 in (0..inp).step_by(JKC) {
            let kc = (inp - k0).min(JKC);
            for pj in 0..k.div_ceil(nr) {
                for col in (0..nr).step_by(wv) {
                    let c0 = pj * nr + col;
                    if self.rows_out && c0 >= k {
                        break;
                    }
                    for (r0, mr) in groups() {
                        // SAFETY: group (r0, mr) of W holds mr values per k < inp
                        // (asserted length); panel pj of T has inp rows of NR
                        // values, wv from col; the destination rows r0..r0+mr
                        // (panel layout: panel pj, stride NR; rows: stride k,
                        // columns c0..min(c0 + wv, k)) lie in `c` and belong to
                        // this job's row groups only.
                        unsafe {
                            let (c, ldc, nc) = if self.rows_out {
                                (self.c.ptr().add(r0 * k + c0), k, (k - c0).min(wv))
                            } else {
                                (self.c.ptr().add((pj * out + r0) * nr + col), nr, wv)
                            };
                            tile_rows::<S, T>(
                                s,
                                mr,
                                self.st.w.as_ptr().add(r0 * inp + k0 * mr),
                                self.t.as_ptr().add((pj * inp + k0) * nr + col),
                                nr,
                                kc,
                                c,
                                ldc,
                                nc,
                                k0 > 0,
                            );
                        }
                    }
                }
            }
        }
        for (r0, mr) in groups() {
            // SAFETY: rows of this job's groups, finished.
            unsafe { self.scale_rows(r0, mr) };
        }
    }

    /// Scales the finished rows `r0..r0 + mr` by their factors.
    ///
    /// # Safety
    /// The rows belong to this job; `c` holds the stage's output layout.
    #[inline(always)]
    unsafe fn scale_rows(&self, r0: usize, mr: usize) {
        let (out, k, nr) = (self.st.out, self.k, T::NR);
        for r in r0..r0 + mr {
            let f = self.fac[r];
            if self.rows_out {
                // SAFETY: row r of the row-major output (k values).
                let row = unsafe { std::slice::from_raw_parts_mut(self.c.ptr().add(r * k), k) };
                row.iter_mut().for_each(|x| *x = *x * f);
            } else {
                for pj in 0..k.div_ceil(nr) {
                    // SAFETY: row r of panel pj (NR values).
                    let row = unsafe {
                        std::slice::from_raw_parts_mut(self.c.ptr().add((pj * out + r) * nr), nr)
                    };
                    row.iter_mut().for_each(|x| *x = *x * f);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Layer, Mlp};

    fn net(seed: u64) -> Mlp {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut lin = |out: usize, inp: usize| {
            let w = Mat {
                rows: out,
                cols: inp,
                data: (0..out * inp)
                    .map(|_| rng.random_range(-0.5..0.5))
                    .collect(),
            };
            Layer::linear(w, vec![0.1; out]).unwrap()
        };
        // widths that are multiples of no tile height or panel width; a first
        // elementwise op (the pre-factors) and two after the last Linear layer
        let layers = vec![
            Layer::Tanh,
            lin(37, 5),
            Layer::Sigmoid,
            lin(70, 37),
            Layer::LeakyRelu(0.1),
            lin(300, 70),
            Layer::Tanh,
            Layer::Sigmoid,
        ];
        Mlp::new(5, layers).unwrap()
    }

    fn worst(a: &[Mat], b: &[Mat]) -> f64 {
        let scale = b
            .iter()
            .flat_map(|m| &m.data)
            .fold(0.0f64, |m, x| m.max(x.abs()));
        a.iter()
            .zip(b)
            .flat_map(|(x, y)| x.data.iter().zip(&y.data))
            .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()))
            / scale
    }

    /// The packed Jacobians in `f64` (1e-13 relative) and `f32` (1e-5) against
    /// the general path, at every level, per code in parallel and with each
    /// product split (1 and 2 codes in a 2-thread pool), output buffers reused.
    #[test]
    fn packed_jacobians_match_the_general_path_at_every_level() {
        let mlp = net(5);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        for n in [1usize, 2, 7] {
            let z = Mat {
                rows: n,
                cols: 5,
                data: (0..n * 5)
                    .map(|i| ((i * 7 % 11) as f64 - 5.0) * 0.2)
                    .collect(),
            };
            let cache = mlp.forward_with_cache(&z);
            let want = mlp.jacobian(&z);
            for level in lasesom_kernels::simd::available_levels() {
                let isa = Isa::of(level);
                let p64: JacobianPlan<f64> = mlp.jacobian_plan(isa);
                let p32: JacobianPlan<f32> = mlp.jacobian_plan(isa);
                let mut out = vec![Mat::zeros(3, 3)];
                for _ in 0..2 {
                    pool.install(|| p64.jacobians(isa, &cache, &mut out));
                    assert!(worst(&out, &want) < 1e-13, "{level} f64 n={n}");
                    p64.jacobians(isa, &cache, &mut out);
                    assert!(worst(&out, &want) < 1e-13, "{level} f64 n={n} 1 thread");
                    pool.install(|| p32.jacobians(isa, &cache, &mut out));
                    assert!(worst(&out, &want) < 1e-5, "{level} f32 n={n}");
                }
            }
        }
    }
}
