//! The layers an [`Mlp`](crate::Mlp) is made of.

use lasesom_core::Mat;
use serde::{Deserialize, Serialize};

use crate::NnError;

/// One layer of a multilayer perceptron, applied to each row (sample) of a batch.
///
/// Parameters use PyTorch's layout and semantics so that a `state_dict` maps over
/// one to one: `Linear` computes `y = x Wᵀ + b` with `W` stored `out × in`;
/// `BatchNorm` is the eval-mode map
/// `y = gamma ⊙ (x − running_mean) / sqrt(running_var + eps) + beta`
/// (a fixed per-channel affine map: no batch statistics, so every row is
/// evaluated independently).
///
/// The fields are public for pattern matching; [`Mlp::new`](crate::Mlp::new)
/// validates every layer, and the constructors below validate a single one.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Layer {
    /// Fully connected layer `y = x Wᵀ + b`.
    Linear {
        /// Weights, `out × in` (PyTorch layout).
        w: Mat,
        /// Bias, length `out`.
        b: Vec<f64>,
    },
    /// Eval-mode batch normalisation (per-channel affine map).
    BatchNorm {
        /// Scale (PyTorch `weight`), one per channel.
        gamma: Vec<f64>,
        /// Shift (PyTorch `bias`), one per channel.
        beta: Vec<f64>,
        /// Running mean, one per channel.
        running_mean: Vec<f64>,
        /// Running (biased) variance, one per channel.
        running_var: Vec<f64>,
        /// The `eps` added to the variance (PyTorch's default is `1e-5`).
        eps: f64,
    },
    /// `max(x, 0)`; derivative 0 at `x = 0` (as in PyTorch).
    Relu,
    /// `1 / (1 + e^{−x})`.
    Sigmoid,
    /// `tanh(x)`.
    Tanh,
    /// `x` for `x > 0`, `slope · x` otherwise.
    LeakyRelu(f64),
    /// `x` (a no-op, handy when an architecture has an optional activation).
    Identity,
}

impl Layer {
    /// A `Linear` layer from an `out × in` weight matrix and a bias of length `out`.
    ///
    /// # Errors
    /// [`NnError::Layer`] when the sizes disagree or a value is not finite.
    pub fn linear(w: Mat, b: Vec<f64>) -> Result<Self, NnError> {
        let layer = Layer::Linear { w, b };
        layer.validate("Linear layer", None)?;
        Ok(layer)
    }

    /// A `Linear` layer from row-major `out × in` weights.
    ///
    /// # Errors
    /// [`NnError::Layer`] when `w.len() != out * in`, `b.len() != out` or a value is not finite.
    pub fn linear_from_vec(
        out: usize,
        inp: usize,
        w: Vec<f64>,
        b: Vec<f64>,
    ) -> Result<Self, NnError> {
        if w.len() != out * inp {
            return Err(layer_err(
                "Linear layer",
                format!(
                    "weights have {} values, expected out × in = {out} × {inp} = {}",
                    w.len(),
                    out * inp
                ),
            ));
        }
        Self::linear(
            Mat {
                rows: out,
                cols: inp,
                data: w,
            },
            b,
        )
    }

    /// As [`Layer::linear_from_vec`], from `f32` values (e.g. a burn or PyTorch checkpoint).
    ///
    /// # Errors
    /// As [`Layer::linear_from_vec`].
    pub fn linear_from_f32(out: usize, inp: usize, w: &[f32], b: &[f32]) -> Result<Self, NnError> {
        Self::linear_from_vec(out, inp, to_f64(w), to_f64(b))
    }

    /// A `Linear` layer from weights stored `in × out` row-major (burn's `Linear`
    /// layout, `y = x W + b`), transposed here to the `out × in` layout.
    ///
    /// # Errors
    /// As [`Layer::linear_from_vec`].
    pub fn linear_from_in_out_f32(
        inp: usize,
        out: usize,
        w: &[f32],
        b: &[f32],
    ) -> Result<Self, NnError> {
        if w.len() != out * inp {
            return Err(layer_err(
                "Linear layer",
                format!(
                    "weights have {} values, expected in × out = {inp} × {out} = {}",
                    w.len(),
                    out * inp
                ),
            ));
        }
        let mut t = vec![0.0; out * inp];
        for i in 0..inp {
            for o in 0..out {
                t[o * inp + i] = f64::from(w[i * out + o]);
            }
        }
        Self::linear_from_vec(out, inp, t, to_f64(b))
    }

    /// An eval-mode `BatchNorm` layer.
    ///
    /// # Errors
    /// [`NnError::Layer`] when the four vectors differ in length, a value is not
    /// finite, `eps` is not positive, or `running_var + eps ≤ 0` for a channel.
    pub fn batch_norm(
        gamma: Vec<f64>,
        beta: Vec<f64>,
        running_mean: Vec<f64>,
        running_var: Vec<f64>,
        eps: f64,
    ) -> Result<Self, NnError> {
        let layer = Layer::BatchNorm {
            gamma,
            beta,
            running_mean,
            running_var,
            eps,
        };
        layer.validate("BatchNorm layer", None)?;
        Ok(layer)
    }

    /// As [`Layer::batch_norm`], from `f32` values.
    ///
    /// # Errors
    /// As [`Layer::batch_norm`].
    pub fn batch_norm_from_f32(
        gamma: &[f32],
        beta: &[f32],
        running_mean: &[f32],
        running_var: &[f32],
        eps: f64,
    ) -> Result<Self, NnError> {
        Self::batch_norm(
            to_f64(gamma),
            to_f64(beta),
            to_f64(running_mean),
            to_f64(running_var),
            eps,
        )
    }

    /// A short name of the layer kind, used in error messages.
    pub fn kind(&self) -> &'static str {
        match self {
            Layer::Linear { .. } => "Linear",
            Layer::BatchNorm { .. } => "BatchNorm",
            Layer::Relu => "Relu",
            Layer::Sigmoid => "Sigmoid",
            Layer::Tanh => "Tanh",
            Layer::LeakyRelu(_) => "LeakyRelu",
            Layer::Identity => "Identity",
        }
    }

    /// The width this layer outputs given its input width (`None`: unchanged).
    pub(crate) fn out_width(&self) -> Option<usize> {
        match self {
            Layer::Linear { w, .. } => Some(w.rows),
            _ => None,
        }
    }

    /// The input width this layer requires, when it fixes one.
    pub(crate) fn in_width(&self) -> Option<usize> {
        match self {
            Layer::Linear { w, .. } => Some(w.cols),
            Layer::BatchNorm { gamma, .. } => Some(gamma.len()),
            _ => None,
        }
    }

    /// Checks internal consistency and, when `width` is given, the input width.
    pub(crate) fn validate(&self, at: &str, width: Option<usize>) -> Result<(), NnError> {
        let err = |what: String| Err(layer_err(at, what));
        if let (Some(need), Some(have)) = (self.in_width(), width) {
            if need != have {
                return err(format!(
                    "expects input width {need}, but the previous layer outputs {have}"
                ));
            }
        }
        match self {
            Layer::Linear { w, b } => validate_linear(at, w, b)?,
            Layer::BatchNorm {
                gamma,
                beta,
                running_mean,
                running_var,
                eps,
            } => validate_batch_norm(at, [gamma, beta, running_mean, running_var], *eps)?,
            Layer::LeakyRelu(s) => {
                if !s.is_finite() {
                    return err(format!("slope must be finite, got {s}"));
                }
            }
            Layer::Relu | Layer::Sigmoid | Layer::Tanh | Layer::Identity => {}
        }
        Ok(())
    }
}

/// The consistency of a linear layer's weights `w` and bias `b`.
fn validate_linear(at: &str, w: &Mat, b: &[f64]) -> Result<(), NnError> {
    let err = |what: String| Err(layer_err(at, what));
    if w.rows == 0 || w.cols == 0 {
        return err(format!(
            "weights are {} × {}; both sizes must be positive",
            w.rows, w.cols
        ));
    }
    if w.rows.checked_mul(w.cols) != Some(w.data.len()) {
        return err(format!(
            "weight matrix says {} × {} but holds {} values",
            w.rows,
            w.cols,
            w.data.len()
        ));
    }
    if b.len() != w.rows {
        return err(format!(
            "bias has length {}, expected out = {}",
            b.len(),
            w.rows
        ));
    }
    finite(at, "weights", &w.data)?;
    finite(at, "bias", b)?;
    Ok(())
}

/// The consistency of a batch-norm layer's `[gamma, beta, running_mean,
/// running_var]` and `eps`.
fn validate_batch_norm(at: &str, params: [&[f64]; 4], eps: f64) -> Result<(), NnError> {
    let err = |what: String| Err(layer_err(at, what));
    let [gamma, beta, running_mean, running_var] = params;
    let c = gamma.len();
    if c == 0 {
        return err("has zero channels".into());
    }
    for (name, v) in [
        ("beta", beta),
        ("running_mean", running_mean),
        ("running_var", running_var),
    ] {
        if v.len() != c {
            return err(format!("{name} has length {}, but gamma has {c}", v.len()));
        }
    }
    if !(eps.is_finite() && eps > 0.0) {
        return err(format!("eps must be positive and finite, got {eps}"));
    }
    for (name, v) in [
        ("gamma", gamma),
        ("beta", beta),
        ("running_mean", running_mean),
        ("running_var", running_var),
    ] {
        finite(at, name, v)?;
    }
    if let Some(i) = running_var.iter().position(|v| v + eps <= 0.0) {
        return err(format!(
            "running_var[{i}] + eps = {} is not positive",
            running_var[i] + eps
        ));
    }
    Ok(())
}

pub(crate) fn layer_err(at: &str, what: String) -> NnError {
    NnError::Layer {
        at: at.to_string(),
        what,
    }
}

fn finite(at: &str, name: &str, v: &[f64]) -> Result<(), NnError> {
    match v.iter().position(|x| !x.is_finite()) {
        Some(i) => Err(layer_err(
            at,
            format!("{name}[{i}] is not finite ({})", v[i]),
        )),
        None => Ok(()),
    }
}

pub(crate) fn to_f64(v: &[f32]) -> Vec<f64> {
    v.iter().map(|&x| f64::from(x)).collect()
}
