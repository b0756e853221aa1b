//! The multilayer perceptron: batched forward pass, forward cache, pullback (VJP),
//! forward-mode tangents (JVP) and full Jacobians.

use lasesom_core::{CoreError, Mat};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::jacobian::{JacobianPlan, PlanOp};
use crate::layer::Layer;
use crate::packed::{sigmoid_and_deriv, ActFn, POp, Packed, PackedMlp, Real};
use crate::NnError;
use lasesom_kernels::gemm::{gemm_par, View};
use lasesom_kernels::simd::Isa;

/// A feed-forward network: a list of [`Layer`]s applied in order to each row of a batch.
///
/// Evaluation is in `f64`. At construction the layers are compiled into a short
/// plan: a `BatchNorm` (eval mode, a per-channel affine map) is folded into the
/// neighbouring `Linear` layer (`diag(s)·W`, `s⊙b + t`), `Identity` is dropped.
/// The folded plan computes the same function up to `f64` rounding (≈1e-16
/// relative). The original layers are kept as given (see [`Mlp::layers`]) and are
/// what serde writes; deserialising validates and recompiles.
///
/// All batched methods treat rows independently and split big batches into row
/// blocks processed in parallel with rayon; each block's products are GEMMs
/// (the `gemm` crate, AVX2/AVX-512 kernels).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(try_from = "MlpSpec", into = "MlpSpec")]
pub struct Mlp {
    layers: Vec<Layer>,
    input_dim: usize,
    output_dim: usize,
    plan: Vec<Op>,
    /// Width of each activation op's derivative slot in a [`ForwardCache`].
    act_widths: Vec<usize>,
    /// Approximate floating-point work per row, used to size parallel row blocks.
    work_per_row: usize,
}

impl PartialEq for Mlp {
    fn eq(&self, other: &Self) -> bool {
        self.input_dim == other.input_dim
            && self.output_dim == other.output_dim
            && self.layers == other.layers
    }
}

/// Serialised form of an [`Mlp`]: exactly its three public properties.
#[derive(Clone, Serialize, Deserialize)]
struct MlpSpec {
    input_dim: usize,
    output_dim: usize,
    layers: Vec<Layer>,
}

impl TryFrom<MlpSpec> for Mlp {
    type Error = NnError;
    fn try_from(s: MlpSpec) -> Result<Self, NnError> {
        let mlp = Mlp::new(s.input_dim, s.layers)?;
        if mlp.output_dim != s.output_dim {
            return Err(NnError::Network(format!(
                "declared output_dim {} but the layers output width {}",
                s.output_dim, mlp.output_dim
            )));
        }
        Ok(mlp)
    }
}

impl From<Mlp> for MlpSpec {
    fn from(m: Mlp) -> Self {
        MlpSpec {
            input_dim: m.input_dim,
            output_dim: m.output_dim,
            layers: m.layers,
        }
    }
}

/// Compiled operation of the plan.
#[derive(Clone, Debug)]
enum Op {
    /// `y = x Wᵀ + b`, `W` row-major `out × inp`.
    Dense {
        w: Vec<f64>,
        b: Vec<f64>,
        out: usize,
        inp: usize,
    },
    /// `y = s ⊙ x + t`.
    Diag { s: Vec<f64>, t: Vec<f64> },
    /// Pointwise nonlinearity; its derivative goes to cache slot `slot`.
    Act { f: ActFn, slot: usize },
}

impl ActFn {
    /// `v ← f(v)`.
    pub(crate) fn apply(self, v: &mut [f64]) {
        match self {
            ActFn::Relu => v
                .iter_mut()
                .for_each(|x| *x = if *x > 0.0 { *x } else { 0.0 }),
            ActFn::Leaky(s) => v
                .iter_mut()
                .for_each(|x| *x = if *x > 0.0 { *x } else { s * *x }),
            ActFn::Tanh => v.iter_mut().for_each(|x| *x = x.tanh()),
            ActFn::Sigmoid => v.iter_mut().for_each(|x| *x = sigmoid_and_deriv(*x).0),
        }
    }

    /// `d ← f'(v)`, then `v ← f(v)`.
    pub(crate) fn apply_with_deriv(self, v: &mut [f64], d: &mut [f64]) {
        debug_assert_eq!(v.len(), d.len());
        match self {
            ActFn::Relu => v.iter_mut().zip(d).for_each(|(x, d)| {
                (*x, *d) = if *x > 0.0 { (*x, 1.0) } else { (0.0, 0.0) };
            }),
            ActFn::Leaky(s) => v.iter_mut().zip(d).for_each(|(x, d)| {
                (*x, *d) = if *x > 0.0 { (*x, 1.0) } else { (s * *x, s) };
            }),
            ActFn::Tanh => v.iter_mut().zip(d).for_each(|(x, d)| {
                let y = x.tanh();
                (*x, *d) = (y, 1.0 - y * y);
            }),
            ActFn::Sigmoid => v.iter_mut().zip(d).for_each(|(x, d)| {
                (*x, *d) = sigmoid_and_deriv(*x);
            }),
        }
    }
}

/// Multiplies each `m`-wide row `i` of `buf` by `f[i]`.
fn scale_rows(buf: &mut [f64], m: usize, f: &[f64]) {
    for (row, &fi) in buf.chunks_exact_mut(m).zip(f) {
        row.iter_mut().for_each(|x| *x *= fi);
    }
}

/// Multiplies every `width`-wide row of `buf` elementwise by `f` (length `width`).
fn scale_cols(buf: &mut [f64], f: &[f64]) {
    for row in buf.chunks_exact_mut(f.len()) {
        row.iter_mut().zip(f).for_each(|(x, fi)| *x *= fi);
    }
}

/// What a forward sweep keeps for the derivative sweeps: the activation
/// derivatives `σ'(pre-activation)` of every nonlinearity (all the pullback and
/// forward-mode sweeps need), and the network output.
///
/// Made by [`Mlp::forward_with_cache`]; consumed by [`Mlp::vjp`],
/// [`Mlp::jvp_cached`], [`Mlp::jacobian_into`] and [`Mlp::jvp_block`].
#[derive(Clone, Debug)]
pub struct ForwardCache {
    rows: usize,
    /// One `rows × width` row-major block per activation op.
    derivs: Vec<Vec<f64>>,
    output: Mat,
}

impl ForwardCache {
    /// Row `i` of derivative slot `slot`.
    pub(crate) fn deriv_row(&self, slot: usize, i: usize) -> &[f64] {
        let w = self.derivs[slot].len() / self.rows.max(1);
        &self.derivs[slot][i * w..(i + 1) * w]
    }

    /// The network output, `n × D`.
    pub fn output(&self) -> &Mat {
        &self.output
    }

    /// Takes the output, dropping the derivatives.
    pub fn into_output(self) -> Mat {
        self.output
    }

    /// Number of rows (codes) the cache was made for.
    pub fn rows(&self) -> usize {
        self.rows
    }
}

/// Minimum work (≈ multiply-adds) in one parallel row block.
const PAR_BLOCK_WORK: usize = 1 << 18;
/// Minimum rows in one parallel row block.
const PAR_MIN_ROWS: usize = 16;

/// The plan step of one layer (`None` for `Identity`); activation slots are
/// assigned later.
fn op_of(l: &Layer) -> Option<Op> {
    Some(match l {
        Layer::Linear { w, b } => Op::Dense {
            w: w.data.clone(),
            b: b.clone(),
            out: w.rows,
            inp: w.cols,
        },
        Layer::BatchNorm {
            gamma,
            beta,
            running_mean,
            running_var,
            eps,
        } => {
            let s: Vec<f64> = gamma
                .iter()
                .zip(running_var)
                .map(|(g, v)| g / (v + eps).sqrt())
                .collect();
            let t = beta
                .iter()
                .zip(running_mean)
                .zip(&s)
                .map(|((b, m), s)| b - m * s)
                .collect();
            Op::Diag { s, t }
        }
        Layer::Relu => Op::Act {
            f: ActFn::Relu,
            slot: 0,
        },
        Layer::Sigmoid => Op::Act {
            f: ActFn::Sigmoid,
            slot: 0,
        },
        Layer::Tanh => Op::Act {
            f: ActFn::Tanh,
            slot: 0,
        },
        Layer::LeakyRelu(s) => Op::Act {
            f: ActFn::Leaky(*s),
            slot: 0,
        },
        Layer::Identity => return None,
    })
}

/// Appends `op` to `plan`, folding it into the last step when both are affine
/// (Linear then BatchNorm, two BatchNorms, BatchNorm then Linear).
fn push_fused(plan: &mut Vec<Op>, op: Op) {
    match (plan.last_mut(), op) {
        // Linear then BatchNorm: scale the rows of W, map the bias.
        (Some(Op::Dense { w, b, inp, .. }), Op::Diag { s, t }) => {
            for (i, row) in w.chunks_exact_mut(*inp).enumerate() {
                row.iter_mut().for_each(|x| *x *= s[i]);
                b[i] = b[i] * s[i] + t[i];
            }
        }
        // two affine per-channel maps compose
        (Some(Op::Diag { s: s0, t: t0 }), Op::Diag { s, t }) => {
            for i in 0..s.len() {
                s0[i] *= s[i];
                t0[i] = t0[i] * s[i] + t[i];
            }
        }
        // BatchNorm then Linear: W diag(s0), b + W t0
        (
            Some(last @ Op::Diag { .. }),
            Op::Dense {
                mut w,
                mut b,
                out,
                inp,
            },
        ) => {
            let Op::Diag { s: s0, t: t0 } = last else {
                unreachable!()
            };
            for (i, row) in w.chunks_exact_mut(inp).enumerate() {
                b[i] += row.iter().zip(t0.iter()).map(|(x, t)| x * t).sum::<f64>();
                row.iter_mut().zip(s0.iter()).for_each(|(x, s)| *x *= s);
            }
            *last = Op::Dense { w, b, out, inp };
        }
        (_, op) => plan.push(op),
    }
}

/// Where [`Mlp::block_row`]'s tangent block stands: still the identity, in a
/// scratch matrix, or already in the output (after the last `Linear`).
enum TangentBlock {
    Identity,
    Scratch(Vec<f64>),
    Out,
}

impl TangentBlock {
    /// Scales row `r` of the block (`width` rows of `m`; `out` when the block is
    /// there) by `factors[r]`.
    fn scale_by(&mut self, out: &mut [f64], m: usize, width: usize, factors: &[f64]) {
        match self {
            TangentBlock::Identity => {
                let mut a = vec![0.0; width * width];
                for (r, f) in factors.iter().enumerate() {
                    a[r * width + r] = *f;
                }
                *self = TangentBlock::Scratch(a);
            }
            TangentBlock::Scratch(a) => scale_rows(a, m, factors),
            TangentBlock::Out => scale_rows(out, m, factors),
        }
    }

    /// Leaves the block in `out` (`width × width` when still the identity).
    fn finish(self, out: &mut [f64], width: usize) {
        match self {
            TangentBlock::Out => {}
            TangentBlock::Scratch(a) => out.copy_from_slice(&a),
            TangentBlock::Identity => {
                out.fill(0.0);
                for r in 0..width {
                    out[r * width + r] = 1.0;
                }
            }
        }
    }
}

impl Mlp {
    /// Builds a network taking rows of width `input_dim` through `layers`.
    ///
    /// # Errors
    /// [`NnError::Network`] when `input_dim == 0`; [`NnError::Layer`] naming the
    /// first inconsistent layer (widths do not chain, bias or BatchNorm vectors of
    /// the wrong length, non-finite values, `eps ≤ 0`).
    pub fn new(input_dim: usize, layers: Vec<Layer>) -> Result<Self, NnError> {
        if input_dim == 0 {
            return Err(NnError::Network("input_dim must be positive".into()));
        }
        let mut width = input_dim;
        for (i, l) in layers.iter().enumerate() {
            l.validate(&format!("layer {i} ({})", l.kind()), Some(width))?;
            width = l.out_width().unwrap_or(width);
        }
        let mut mlp = Mlp {
            layers,
            input_dim,
            output_dim: width,
            plan: Vec::new(),
            act_widths: Vec::new(),
            work_per_row: 0,
        };
        mlp.compile();
        Ok(mlp)
    }

    /// As [`Mlp::new`], taking the input width from the first `Linear` or
    /// `BatchNorm` layer.
    ///
    /// # Errors
    /// [`NnError::Network`] when no layer fixes the input width; otherwise as [`Mlp::new`].
    pub fn from_layers(layers: Vec<Layer>) -> Result<Self, NnError> {
        let input_dim = layers.iter().find_map(Layer::in_width).ok_or_else(|| {
            NnError::Network(
                "cannot infer the input width: no Linear or BatchNorm layer; use Mlp::new".into(),
            )
        })?;
        Self::new(input_dim, layers)
    }

    fn compile(&mut self) {
        let mut plan: Vec<Op> = Vec::new();
        for op in self.layers.iter().filter_map(op_of) {
            push_fused(&mut plan, op);
        }
        // assign derivative slots and measure work
        let mut width = self.input_dim;
        let mut work = 0usize;
        self.act_widths.clear();
        for op in &mut plan {
            match op {
                Op::Dense { out, inp, .. } => {
                    work = work.saturating_add(out.saturating_mul(*inp));
                    width = *out;
                }
                Op::Diag { .. } => work = work.saturating_add(width),
                Op::Act { slot, .. } => {
                    *slot = self.act_widths.len();
                    self.act_widths.push(width);
                    work = work.saturating_add(width.saturating_mul(8));
                }
            }
        }
        self.plan = plan;
        self.work_per_row = work.max(1);
    }

    /// The plan with weights packed for the small-batch kernels, in precision `T`.
    pub(crate) fn pack<T: Real>(&self) -> PackedMlp<T> {
        let conv = |v: &[f64]| v.iter().map(|&x| T::from_f64(x)).collect::<Vec<T>>();
        let ops = self
            .plan
            .iter()
            .map(|op| match op {
                Op::Dense { w, b, out, inp } => {
                    let (o, i) = (*out, *inp);
                    POp::Dense {
                        fwd: Packed::new(i, o, |k, j| w[j * i + k]),
                        bwd: Packed::new(o, i, |k, j| w[k * i + j]),
                        b: conv(b),
                    }
                }
                Op::Diag { s, t } => POp::Diag {
                    s: conv(s),
                    t: conv(t),
                },
                Op::Act { f, slot } => POp::Act { f: *f, slot: *slot },
            })
            .collect();
        PackedMlp::new(ops, self.input_dim, self.output_dim)
    }

    /// The plan of the packed Jacobian kernels ([`JacobianPlan`]) in precision
    /// `T`, for the tile height of `isa`.
    pub(crate) fn jacobian_plan<T: Real>(&self, isa: Isa) -> JacobianPlan<T> {
        let ops = self.plan.iter().map(|op| match op {
            Op::Dense { w, out, inp, .. } => PlanOp::Dense {
                w,
                out: *out,
                inp: *inp,
            },
            Op::Diag { s, .. } => PlanOp::Scale(s),
            Op::Act { slot, .. } => PlanOp::Act { slot: *slot },
        });
        JacobianPlan::new(isa, self.input_dim, ops)
    }

    /// The layers as given at construction.
    pub fn layers(&self) -> &[Layer] {
        &self.layers
    }

    /// Input width `k`.
    pub fn input_dim(&self) -> usize {
        self.input_dim
    }

    /// Output width `D`.
    pub fn output_dim(&self) -> usize {
        self.output_dim
    }

    /// Number of trainable parameters and buffers in the layers as given.
    pub fn num_parameters(&self) -> usize {
        self.layers
            .iter()
            .map(|l| match l {
                Layer::Linear { w, b } => w.data.len() + b.len(),
                Layer::BatchNorm { gamma, .. } => 4 * gamma.len(),
                _ => 0,
            })
            .sum()
    }

    /// Checks that a batch has `input_dim` columns and consistent storage.
    ///
    /// # Errors
    /// [`CoreError::Dim`] otherwise.
    pub fn check_input(&self, z: &Mat) -> Result<(), NnError> {
        if z.cols != self.input_dim {
            return Err(CoreError::Dim {
                what: "MLP input columns".into(),
                expected: self.input_dim,
                got: z.cols,
            }
            .into());
        }
        if z.data.len() != z.rows * z.cols {
            return Err(CoreError::Dim {
                what: "MLP input storage length".into(),
                expected: z.rows * z.cols,
                got: z.data.len(),
            }
            .into());
        }
        Ok(())
    }

    fn assert_batch(&self, m: &Mat, cols: usize, what: &str) {
        assert!(
            m.cols == cols && m.data.len() == m.rows * m.cols,
            "lasesom-nn: {what} must be n × {cols}, got {} × {} ({} values)",
            m.rows,
            m.cols,
            m.data.len()
        );
    }

    /// Rows per parallel block for a batch of `n` rows (`>= n`: run sequentially).
    fn rows_per_block(&self, n: usize) -> usize {
        let threads = rayon::current_num_threads();
        if threads < 2 {
            return n.max(1);
        }
        // at least PAR_MIN_ROWS rows per block: each weight loaded from memory is then
        // reused for several rows (a block of 1–3 rows is a memory-bound GEMV that
        // streams every weight matrix once per block)
        let min_rows = (PAR_BLOCK_WORK / self.work_per_row).max(PAR_MIN_ROWS);
        let blocks = (n / min_rows).clamp(1, 2 * threads);
        n.div_ceil(blocks).max(1)
    }

    /// Forward pass of `rows` rows `x` into `out`; fills the derivative slots when given.
    /// `par`: let big products use the whole rayon pool (a batch run as one block).
    fn forward_rows(
        &self,
        x: &[f64],
        rows: usize,
        out: &mut [f64],
        mut derivs: Option<&mut Vec<&mut [f64]>>,
        par: bool,
    ) {
        let mut buf: Option<Vec<f64>> = None;
        let mut width = self.input_dim;
        for op in &self.plan {
            match op {
                Op::Dense { w, b, out: o, inp } => {
                    let src = buf.as_deref().unwrap_or(x);
                    let mut next = Vec::with_capacity(rows * o);
                    for _ in 0..rows {
                        next.extend_from_slice(b);
                    }
                    gemm_par(
                        View::row_major(src, rows, *inp),
                        View::transposed(w, *o, *inp),
                        1.0,
                        &mut next,
                        par,
                    );
                    buf = Some(next);
                    width = *o;
                }
                Op::Diag { s, t } => {
                    let v = buf.get_or_insert_with(|| x.to_vec());
                    for row in v.chunks_exact_mut(width) {
                        for ((y, s), t) in row.iter_mut().zip(s).zip(t) {
                            *y = *y * s + t;
                        }
                    }
                }
                Op::Act { f, slot } => {
                    let v = buf.get_or_insert_with(|| x.to_vec());
                    match derivs.as_mut() {
                        Some(d) => f.apply_with_deriv(v, d[*slot]),
                        None => f.apply(v),
                    }
                }
            }
        }
        out.copy_from_slice(buf.as_deref().unwrap_or(x));
    }

    /// Evaluates the network on a batch.
    ///
    /// # Shapes
    /// `z`: `n × input_dim` → `n × output_dim`.
    ///
    /// # Panics
    /// If `z` has the wrong width (a programming error; see [`Mlp::check_input`]).
    pub fn forward(&self, z: &Mat) -> Mat {
        self.assert_batch(z, self.input_dim, "forward input");
        let (n, k, d) = (z.rows, self.input_dim, self.output_dim);
        let mut out = vec![0.0; n * d];
        let rp = self.rows_per_block(n);
        if rp >= n {
            self.forward_rows(&z.data, n, &mut out, None, true);
        } else {
            out.par_chunks_mut(rp * d)
                .zip(z.data.par_chunks(rp * k))
                .for_each(|(o, x)| self.forward_rows(x, x.len() / k, o, None, false));
        }
        Mat {
            rows: n,
            cols: d,
            data: out,
        }
    }

    /// Evaluates the network and keeps what the derivative sweeps need.
    ///
    /// # Shapes
    /// `z`: `n × input_dim`; the cache's output is `n × output_dim`.
    ///
    /// # Panics
    /// If `z` has the wrong width.
    pub fn forward_with_cache(&self, z: &Mat) -> ForwardCache {
        self.assert_batch(z, self.input_dim, "forward input");
        let (n, k, d) = (z.rows, self.input_dim, self.output_dim);
        let mut out = vec![0.0; n * d];
        let mut derivs: Vec<Vec<f64>> = self.act_widths.iter().map(|w| vec![0.0; n * w]).collect();
        let rp = self.rows_per_block(n);
        if rp >= n {
            let mut ds: Vec<&mut [f64]> = derivs.iter_mut().map(Vec::as_mut_slice).collect();
            self.forward_rows(&z.data, n, &mut out, Some(&mut ds), true);
        } else {
            let blocks = n.div_ceil(rp);
            let mut per: Vec<Vec<&mut [f64]>> = (0..blocks).map(|_| Vec::new()).collect();
            for (dv, &w) in derivs.iter_mut().zip(&self.act_widths) {
                for (c, s) in dv.chunks_mut(rp * w).enumerate() {
                    per[c].push(s);
                }
            }
            out.par_chunks_mut(rp * d)
                .zip(z.data.par_chunks(rp * k))
                .zip(per.into_par_iter())
                .for_each(|((o, x), mut ds)| {
                    self.forward_rows(x, x.len() / k, o, Some(&mut ds), false)
                });
        }
        ForwardCache {
            rows: n,
            derivs,
            output: Mat {
                rows: n,
                cols: d,
                data: out,
            },
        }
    }

    fn assert_cache(&self, cache: &ForwardCache) {
        assert!(
            cache.output.cols == self.output_dim
                && cache.derivs.len() == self.act_widths.len()
                && cache
                    .derivs
                    .iter()
                    .zip(&self.act_widths)
                    .all(|(v, w)| v.len() == cache.rows * w),
            "lasesom-nn: the ForwardCache was made by a different network"
        );
    }

    /// Derivative slot `slot` of rows `start..start + rows`.
    fn deriv_rows<'c>(
        &self,
        cache: &'c ForwardCache,
        slot: usize,
        start: usize,
        rows: usize,
    ) -> &'c [f64] {
        let w = self.act_widths[slot];
        &cache.derivs[slot][start * w..(start + rows) * w]
    }

    /// Pulls back one cotangent per row: row `i` of the result is `J(z_i)ᵀ v_i`,
    /// in one backward sweep (one GEMM per `Linear` layer for the whole batch).
    ///
    /// # Shapes
    /// `cache` for `n` rows, `v`: `n × output_dim` → `n × input_dim`.
    ///
    /// # Panics
    /// If `v` does not match the cache, or the cache belongs to another network.
    pub fn vjp(&self, cache: &ForwardCache, v: &Mat) -> Mat {
        self.assert_cache(cache);
        self.assert_batch(v, self.output_dim, "cotangent");
        assert_eq!(
            v.rows, cache.rows,
            "lasesom-nn: cotangent rows must match the cache"
        );
        let (n, k, d) = (v.rows, self.input_dim, self.output_dim);
        let mut out = vec![0.0; n * k];
        let run = |start: usize, vv: &[f64], o: &mut [f64], par: bool| {
            let rows = vv.len() / d;
            let mut g = vv.to_vec();
            for op in self.plan.iter().rev() {
                match op {
                    Op::Dense {
                        w, out: wo, inp, ..
                    } => {
                        let mut next = vec![0.0; rows * inp];
                        gemm_par(
                            View::row_major(&g, rows, *wo),
                            View::row_major(w, *wo, *inp),
                            0.0,
                            &mut next,
                            par,
                        );
                        g = next;
                    }
                    Op::Diag { s, .. } => scale_cols(&mut g, s),
                    Op::Act { slot, .. } => {
                        let dd = self.deriv_rows(cache, *slot, start, rows);
                        g.iter_mut().zip(dd).for_each(|(x, di)| *x *= di);
                    }
                }
            }
            o.copy_from_slice(&g);
        };
        let rp = self.rows_per_block(n);
        if rp >= n {
            run(0, &v.data, &mut out, true);
        } else {
            out.par_chunks_mut(rp * k)
                .zip(v.data.par_chunks(rp * d))
                .enumerate()
                .for_each(|(c, (o, vv))| run(c * rp, vv, o, false));
        }
        Mat {
            rows: n,
            cols: k,
            data: out,
        }
    }

    /// Pushes one tangent per row forward: row `i` of the result is `J(z_i) t_i`.
    ///
    /// # Shapes
    /// `cache` for `n` rows, `t`: `n × input_dim` → `n × output_dim`.
    ///
    /// # Panics
    /// If `t` does not match the cache, or the cache belongs to another network.
    pub fn jvp_cached(&self, cache: &ForwardCache, t: &Mat) -> Mat {
        self.assert_cache(cache);
        self.assert_batch(t, self.input_dim, "tangent");
        assert_eq!(
            t.rows, cache.rows,
            "lasesom-nn: tangent rows must match the cache"
        );
        let (n, k, d) = (t.rows, self.input_dim, self.output_dim);
        let mut out = vec![0.0; n * d];
        let run = |start: usize, tt: &[f64], o: &mut [f64], par: bool| {
            let rows = tt.len() / k;
            let mut u = tt.to_vec();
            for op in &self.plan {
                match op {
                    Op::Dense {
                        w, out: wo, inp, ..
                    } => {
                        let mut next = vec![0.0; rows * wo];
                        gemm_par(
                            View::row_major(&u, rows, *inp),
                            View::transposed(w, *wo, *inp),
                            0.0,
                            &mut next,
                            par,
                        );
                        u = next;
                    }
                    Op::Diag { s, .. } => scale_cols(&mut u, s),
                    Op::Act { slot, .. } => {
                        let dd = self.deriv_rows(cache, *slot, start, rows);
                        u.iter_mut().zip(dd).for_each(|(x, di)| *x *= di);
                    }
                }
            }
            o.copy_from_slice(&u);
        };
        let rp = self.rows_per_block(n);
        if rp >= n {
            run(0, &t.data, &mut out, true);
        } else {
            out.par_chunks_mut(rp * d)
                .zip(t.data.par_chunks(rp * k))
                .enumerate()
                .for_each(|(c, (o, tt))| run(c * rp, tt, o, false));
        }
        Mat {
            rows: n,
            cols: d,
            data: out,
        }
    }

    /// As [`Mlp::jvp_cached`], running the forward pass first.
    ///
    /// # Shapes
    /// `z`, `t`: `n × input_dim` → `n × output_dim`.
    ///
    /// # Panics
    /// If the shapes disagree.
    pub fn jvp(&self, z: &Mat, t: &Mat) -> Mat {
        self.jvp_cached(&self.forward_with_cache(z), t)
    }

    /// Propagates the tangent block of row `i` (identity when `init` is `None`,
    /// else the `input_dim × m` matrix `init`) and writes `J(z_i)·init` (`D × m`)
    /// into `out`.
    fn block_row(
        &self,
        cache: &ForwardCache,
        i: usize,
        init: Option<&Mat>,
        out: &mut [f64],
        par: bool,
    ) {
        use TangentBlock as State;
        let m = init.map_or(self.input_dim, |t| t.cols);
        let last_dense = self
            .plan
            .iter()
            .rposition(|op| matches!(op, Op::Dense { .. }));
        let mut state = match init {
            None => State::Identity,
            Some(t) => State::Scratch(t.data.clone()),
        };
        let mut width = self.input_dim;
        for (idx, op) in self.plan.iter().enumerate() {
            let factors: &[f64] = match op {
                Op::Dense {
                    w, out: wo, inp, ..
                } => {
                    let mut scratch = Vec::new();
                    let is_last = Some(idx) == last_dense;
                    let target: &mut [f64] = if is_last {
                        &mut *out
                    } else {
                        scratch.resize(wo * m, 0.0);
                        &mut scratch
                    };
                    match &state {
                        State::Identity => target.copy_from_slice(w),
                        State::Scratch(a) => gemm_par(
                            View::row_major(w, *wo, *inp),
                            View::row_major(a, *inp, m),
                            0.0,
                            target,
                            par,
                        ),
                        State::Out => unreachable!("only the last Linear writes to the output"),
                    }
                    state = if is_last {
                        State::Out
                    } else {
                        State::Scratch(scratch)
                    };
                    width = *wo;
                    continue;
                }
                Op::Diag { s, .. } => s,
                Op::Act { slot, .. } => self.deriv_rows(cache, *slot, i, 1),
            };
            state.scale_by(out, m, width, factors);
        }
        state.finish(out, width);
    }

    /// The Jacobian `J(z_i) = ∂y/∂z` at every row of `z`, by forward-mode
    /// propagation of the `input_dim` unit tangents through the layers
    /// (`J = D_L W_L ⋯ D_1 W_1`, evaluated right to left, the first product being a
    /// copy of `W_1`). Codes run in parallel; a single code splits its big products
    /// across threads instead.
    ///
    /// # Shapes
    /// `z`: `n × input_dim` → `n` matrices, each `output_dim × input_dim`.
    ///
    /// # Panics
    /// If `z` has the wrong width.
    pub fn jacobian(&self, z: &Mat) -> Vec<Mat> {
        let cache = self.forward_with_cache(z);
        let mut out = Vec::new();
        self.jacobian_into(&cache, &mut out);
        out
    }

    /// As [`Mlp::jacobian`], from a forward cache, writing into `out` (resized to
    /// the batch; existing buffers of the right size are reused, which saves the
    /// page faults of fresh allocations in loops).
    ///
    /// # Shapes
    /// `cache` for `n` rows → `out`: `n` matrices `output_dim × input_dim`.
    ///
    /// # Panics
    /// If the cache belongs to another network.
    pub fn jacobian_into(&self, cache: &ForwardCache, out: &mut Vec<Mat>) {
        self.assert_cache(cache);
        let (n, k, d) = (cache.rows, self.input_dim, self.output_dim);
        out.truncate(n);
        for j in out.iter_mut() {
            if j.data.len() != d * k {
                j.data = vec![0.0; d * k];
            }
            (j.rows, j.cols) = (d, k);
        }
        out.resize_with(n, || Mat::zeros(d, k));
        let inner_par = n < rayon::current_num_threads();
        if n == 1 {
            self.block_row(cache, 0, None, &mut out[0].data, inner_par);
        } else {
            out.par_iter_mut()
                .enumerate()
                .for_each(|(i, j)| self.block_row(cache, i, None, &mut j.data, inner_par));
        }
    }

    /// Pushes a block of `m` tangents per row forward: result `i` is
    /// `J(z_i) · T_i`. With `T_i = I` this is the Jacobian.
    ///
    /// # Shapes
    /// `cache` for `n` rows, `tangents`: `n` matrices `input_dim × m` (any `m`,
    /// possibly different per row) → `n` matrices `output_dim × m`.
    ///
    /// # Panics
    /// If `tangents.len() != n`, a tangent block has `≠ input_dim` rows, or the
    /// cache belongs to another network.
    pub fn jvp_block(&self, cache: &ForwardCache, tangents: &[Mat]) -> Vec<Mat> {
        self.assert_cache(cache);
        assert_eq!(
            tangents.len(),
            cache.rows,
            "lasesom-nn: one tangent block per row"
        );
        for t in tangents {
            assert!(
                t.rows == self.input_dim && t.data.len() == t.rows * t.cols,
                "lasesom-nn: tangent blocks must be input_dim × m"
            );
        }
        let inner_par = tangents.len() < rayon::current_num_threads();
        tangents
            .par_iter()
            .enumerate()
            .map(|(i, t)| {
                let mut o = Mat::zeros(self.output_dim, t.cols);
                self.block_row(cache, i, Some(t), &mut o.data, inner_par);
                o
            })
            .collect()
    }
}
