//! The burn engine: a [`Decoder`] that runs the trained burn decoder network
//! ([`crate::nets::MarkerAe`] / [`crate::nets::PointNetAe`] layers) in `f64`
//! on burn-ndarray and takes its derivatives with burn's reverse-mode autodiff.
//!
//! * decode: one forward pass on a plain (non-autodiff) device;
//! * pullback `Jᵀv`: one forward and one backward pass of `Σ g(z) ⊙ v`;
//! * Jacobian: the replicated-input trick (`../shared/notes/burn-0.22-on-cpu.md`
//!   §6): `D` copies of each code are the leaf, the output is masked by the
//!   identity and one backward gives every row `∂g_r/∂z`.
//!
//! **Precision.** Training runs in `f32` (the device's default float dtype), and
//! the weights are stored as `f32`. burn 0.22 picks a tensor's dtype per tensor:
//! creation takes the device default unless [`TensorCreationOptions`] name one,
//! and [`Tensor::cast`] converts. The engine casts every parameter and running
//! statistic of a copy of the decoder to [`FloatDType::F64`] once, and builds its
//! inputs, de-normalisation and feature → metres map as `F64` tensors, so the
//! whole graph runs in `f64` with the same `f32`-exact weights the native
//! [`lasesom_nn::Mlp`] exports. The device's default dtype (which training uses)
//! is left alone.
//!
//! The decoded batch is in metres, exactly as [`crate::LatentModel`]'s native
//! decoder: de-normalisation `y·range + min`, then the feature → metres map `E`
//! (Fourier features) when there is one.

use std::fmt;
use std::str::FromStr;
use std::sync::atomic::{AtomicU8, Ordering};

use burn::module::{ModuleMapper, Param};
use burn::prelude::*;
use burn::tensor::{DType, FloatDType, TensorCreationOptions};
use lasesom_core::{Decoder, Mat};
use lasesom_features::MinMaxNormalizer;

use crate::features::FeatureSpec;
use crate::nets::{tensor_values, Dense};
use crate::ModelError;

/// Which implementation evaluates an autoencoder's decoder and its derivatives.
///
/// PCA models are affine and always use their closed-form map; the engine only
/// applies to the autoencoders.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Engine {
    /// Closed-form pullbacks and Jacobians through [`lasesom_nn::MlpDecoder`]
    /// (packed `f64` kernels). The default: measured faster (README, bench
    /// `engine_*` rows).
    #[default]
    Native,
    /// burn autodiff on the trained burn module ([`BurnDecoder`]), `f64`.
    Burn,
}

impl fmt::Display for Engine {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Native => "native",
            Self::Burn => "burn",
        })
    }
}

impl FromStr for Engine {
    type Err = ModelError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "native" => Ok(Self::Native),
            "burn" => Ok(Self::Burn),
            _ => Err(ModelError::InvalidConfig(format!(
                "engine {s:?}: expected native or burn"
            ))),
        }
    }
}

static DEFAULT_ENGINE: AtomicU8 = AtomicU8::new(0);

/// Sets the engine that [`crate::LatentModel::load`] gives the models it loads
/// from now on (process-wide; the binaries' `--engine` flag calls it once at
/// start). [`crate::LatentModel::set_engine`] changes one model.
pub fn set_default_engine(engine: Engine) {
    DEFAULT_ENGINE.store(engine as u8, Ordering::Relaxed);
}

/// The engine [`crate::LatentModel::load`] uses (see [`set_default_engine`]).
pub fn default_engine() -> Engine {
    match DEFAULT_ENGINE.load(Ordering::Relaxed) {
        1 => Engine::Burn,
        _ => Engine::Native,
    }
}

/// Rows of one replicated-input Jacobian pass (codes × `D`); bounds the memory
/// of a PointNet Jacobian (`D = 1536`: 5 codes per pass).
const JACOBIAN_ROWS: usize = 8192;

/// Casts every float parameter and running statistic of a module to `f64`.
struct ToF64;

impl ModuleMapper for ToF64 {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        param.map(|t| t.cast(FloatDType::F64))
    }
}

/// A decoder network of a trained autoencoder, run and differentiated by burn.
#[derive(Debug)]
pub struct BurnDecoder {
    layers: Vec<Dense>,
    /// De-normalisation `y · scale + shift`, `[1, d]` each.
    denorm: Option<(Tensor<2>, Tensor<2>)>,
    /// Feature → metres map transposed, `[d, D]`.
    to_metres_t: Option<Tensor<2>>,
    device: Device,
    latent: usize,
    output: usize,
}

fn f64_tensor(data: Vec<f64>, shape: [usize; 2], device: &Device) -> Tensor<2> {
    Tensor::from_data(
        TensorData::new(data, shape),
        TensorCreationOptions::new(device.clone()).with_dtype(DType::F64),
    )
}

fn to_mat(t: Tensor<2>) -> Mat {
    let [r, c] = t.dims();
    Mat::new(r, c, tensor_values(t)).expect("tensor of its own shape")
}

impl BurnDecoder {
    /// Wraps the decoder layers of a trained network (any device; they are cast to
    /// `f64` and put in eval mode on [`Device::default`]) with the model's output
    /// map to metres.
    ///
    /// `latent` is the code width; `spec` and `norm` are the model's feature
    /// settings and input normaliser (as in `model.json`).
    pub fn new(
        layers: &[Dense],
        latent: usize,
        spec: &FeatureSpec,
        norm: Option<&MinMaxNormalizer>,
    ) -> Self {
        let device = Device::default();
        let layers: Vec<Dense> = layers
            .iter()
            .map(|l| l.valid().to_device(&device).map(&mut ToF64))
            .collect();
        let denorm = norm.map(|n| {
            let d = n.dim();
            (
                f64_tensor(n.range.clone(), [1, d], &device),
                f64_tensor(n.min.clone(), [1, d], &device),
            )
        });
        let to_metres_t = spec.to_metres().map(|e| {
            let t = e.transpose();
            f64_tensor(t.data, [t.rows, t.cols], &device)
        });
        let output = spec.output_points() * 3;
        Self {
            layers,
            denorm,
            to_metres_t,
            device,
            latent,
            output,
        }
    }

    /// `g(z)`: `[B, k]` → `[B, D]` metres, on the device of `z`.
    fn forward(&self, z: Tensor<2>) -> Tensor<2> {
        let mut x = z;
        for l in &self.layers {
            x = l.forward(x);
        }
        if let Some((scale, shift)) = &self.denorm {
            x = x * scale.clone() + shift.clone();
        }
        match &self.to_metres_t {
            Some(e) => x.matmul(e.clone()),
            None => x,
        }
    }

    fn input(&self, z: &Mat) -> Tensor<2> {
        assert_eq!(z.cols, self.latent, "BurnDecoder: code width");
        f64_tensor(z.data.clone(), [z.rows, z.cols], &self.device)
    }

    /// `Σ g(z) ⊙ v` differentiated with respect to `z`: `(g(z), Jᵀv)`.
    fn vjp(&self, z: &Mat, cotangent: &mut dyn FnMut(&Mat) -> Mat) -> (Mat, Mat) {
        if z.rows == 0 {
            let x = Mat::zeros(0, self.output);
            cotangent(&x);
            return (x, Mat::zeros(0, self.latent));
        }
        let zt = self.input(z).autodiff().require_grad();
        let x = self.forward(zt.clone());
        let xm = to_mat(x.clone().without_autodiff());
        let v = cotangent(&xm);
        assert_eq!(
            (v.rows, v.cols),
            (xm.rows, xm.cols),
            "BurnDecoder: cotangent shape"
        );
        let v = f64_tensor(v.data, [v.rows, v.cols], &self.device);
        let grads = (x * v.autodiff()).sum().backward();
        let g = zt.grad(&grads).expect("the code is a tracked leaf");
        (xm, to_mat(g))
    }

    /// Jacobians of `codes` (at most [`JACOBIAN_ROWS`] / `D` of them) in one pass.
    fn jacobian_chunk(&self, z: &Mat) -> Vec<Mat> {
        let (n, d, k) = (z.rows, self.output, self.latent);
        // row i·D + r of the leaf is a copy of code i
        let mut rep = Vec::with_capacity(n * d * k);
        for i in 0..n {
            for _ in 0..d {
                rep.extend_from_slice(z.row(i));
            }
        }
        let leaf = f64_tensor(rep, [n * d, k], &self.device)
            .autodiff()
            .require_grad();
        let mut mask = vec![0.0; n * d * d];
        for i in 0..n {
            for r in 0..d {
                mask[(i * d + r) * d + r] = 1.0;
            }
        }
        let mask = f64_tensor(mask, [n * d, d], &self.device).autodiff();
        let grads = (self.forward(leaf.clone()) * mask).sum().backward();
        let g = leaf.grad(&grads).expect("the copies are a tracked leaf");
        let all = tensor_values(g);
        all.chunks_exact(d * k)
            .map(|c| Mat::new(d, k, c.to_vec()).expect("D × k"))
            .collect()
    }
}

impl Decoder for BurnDecoder {
    fn latent_dim(&self) -> usize {
        self.latent
    }
    fn output_dim(&self) -> usize {
        self.output
    }
    fn decode(&self, z: &Mat) -> Mat {
        if z.rows == 0 {
            return Mat::zeros(0, self.output);
        }
        to_mat(self.forward(self.input(z)))
    }
    fn pullback(&self, z: &Mat, v: &Mat) -> Mat {
        self.vjp(z, &mut |_| v.clone()).1
    }
    fn jacobian(&self, z: &Mat) -> Vec<Mat> {
        let per = (JACOBIAN_ROWS / self.output.max(1)).max(1);
        let mut out = Vec::with_capacity(z.rows);
        for start in (0..z.rows).step_by(per) {
            let rows: Vec<Vec<f64>> = (start..(start + per).min(z.rows))
                .map(|i| z.row(i).to_vec())
                .collect();
            out.extend(self.jacobian_chunk(&Mat::from_rows(&rows)));
        }
        out
    }
    fn decode_and_pullback(&self, z: &Mat, cotangent: &mut dyn FnMut(&Mat) -> Mat) -> (Mat, Mat) {
        self.vjp(z, cotangent)
    }
}
