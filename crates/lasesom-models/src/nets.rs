//! The two autoencoders as burn modules.
//!
//! Both are stacks of [`Dense`] layers (`act(bn(W x + b))`). The PointNet encoder
//! applies its layers to every point as a `Linear` on `[B·N, C]` (the same maths as
//! the paper's 1×1 Conv1d, with a much cheaper backward pass on burn-ndarray) and
//! max-pools over the points.

use burn::module::{Flag, ModuleMapper, Param, ParamId, RunningState};
use burn::nn::{BatchNorm, BatchNormConfig, Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::config::{Activation, LayerSpec, MarkerAeConfig, PointNetAeConfig};

/// Parameter ids drawn from the model seed instead of burn's process-random
/// generator, so that two runs with the same seed write byte-identical burnpack
/// files (the ids are stored in `weights.bpk` and key the Adam state in
/// `optimizer.bpk`). Ids are `splitmix64(seed, n)` for the n-th parameter in
/// module order; running statistics get theirs when they are built
/// ([`RunningState::with_id`]: burn's mapper does not reassign those).
struct SeededIds {
    seed: u64,
    n: u64,
}

impl SeededIds {
    fn new(seed: u64) -> Self {
        Self {
            seed: seed ^ 0x0001_D50F_BA25,
            n: 0,
        }
    }

    fn next(&mut self) -> ParamId {
        self.n += 1;
        let mut z = self
            .seed
            .wrapping_add(self.n.wrapping_mul(0x9E37_79B9_7F4A_7C15));
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ParamId::from(z ^ (z >> 31))
    }
}

impl ModuleMapper for SeededIds {
    fn map_float<const D: usize>(&mut self, mut param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        param.id = self.next();
        param
    }

    fn map_flag(&mut self, mut flag: Param<Flag>) -> Param<Flag> {
        flag.id = self.next();
        flag
    }
}

/// One layer: `act(bn(W x + b))` on `[rows, in]` → `[rows, out]`.
#[derive(Module, Debug)]
pub struct Dense {
    /// The affine map (burn layout: weight `[in, out]`).
    pub linear: Linear,
    /// Optional batch normalisation.
    pub norm: Option<BatchNorm>,
    /// The activation.
    #[module(skip)]
    pub act: Activation,
}

impl Dense {
    /// PyTorch's default initialisation, drawn from `rng` (so that it does not
    /// depend on burn's process-global generator): weights and bias
    /// `U(−1/√in, 1/√in)`; batch norm `γ = 1, β = 0`, running mean 0, variance 1.
    fn new(
        input: usize,
        spec: &LayerSpec,
        device: &Device,
        rng: &mut ChaCha8Rng,
        ids: &mut SeededIds,
    ) -> Self {
        let bound = 1.0 / (input as f64).sqrt();
        let mut draw = |n: usize| -> Vec<f32> {
            (0..n)
                .map(|_| rng.random_range(-bound..bound) as f32)
                .collect()
        };
        let mut linear = LinearConfig::new(input, spec.width).init(device);
        let w = draw(input * spec.width);
        let b = draw(spec.width);
        linear.weight = Param::from_tensor(Tensor::<2>::from_data(
            TensorData::new(w, [input, spec.width]),
            device,
        ));
        linear.bias = Some(Param::from_tensor(Tensor::<1>::from_data(
            TensorData::new(b, [spec.width]),
            device,
        )));
        let norm = spec.batch_norm.then(|| {
            let mut bn: BatchNorm = BatchNormConfig::new(spec.width).init(device);
            bn.running_mean =
                RunningState::with_id(ids.next(), Tensor::zeros([spec.width], device));
            bn.running_var = RunningState::with_id(ids.next(), Tensor::ones([spec.width], device));
            bn
        });
        Self {
            linear,
            norm,
            act: spec.activation,
        }
    }

    /// Applies the layer to `[rows, in]`.
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        let mut h = self.linear.forward(x);
        if let Some(bn) = &self.norm {
            h = bn.forward(h);
        }
        apply(self.act, h)
    }
}

pub(crate) fn apply<const D: usize>(act: Activation, h: Tensor<D>) -> Tensor<D> {
    match act {
        Activation::Relu => activation::relu(h),
        Activation::Sigmoid => activation::sigmoid(h),
        Activation::Tanh => activation::tanh(h),
        Activation::Identity => h,
    }
}

fn stack(
    input: usize,
    specs: &[LayerSpec],
    device: &Device,
    rng: &mut ChaCha8Rng,
    ids: &mut SeededIds,
) -> (Vec<Dense>, usize) {
    let mut width = input;
    let layers = specs
        .iter()
        .map(|s| {
            let l = Dense::new(width, s, device, rng, ids);
            width = s.width;
            l
        })
        .collect();
    (layers, width)
}

fn run(layers: &[Dense], mut x: Tensor<2>) -> Tensor<2> {
    for l in layers {
        x = l.forward(x);
    }
    x
}

/// The marker autoencoder (Table II, left): an MLP `d → … → k → … → d`.
#[derive(Module, Debug)]
pub struct MarkerAe {
    /// Encoder layers.
    pub encoder: Vec<Dense>,
    /// Decoder layers, the last one is the output layer.
    pub decoder: Vec<Dense>,
}

impl MarkerAe {
    /// Builds the network for `input` features with weights drawn from a
    /// generator seeded with `seed`.
    pub fn new(cfg: &MarkerAeConfig, input: usize, device: &Device, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut ids = SeededIds::new(seed);
        let (encoder, k) = stack(input, &cfg.encoder, device, &mut rng, &mut ids);
        let mut specs = cfg.decoder_hidden.clone();
        specs.push(LayerSpec::new(
            input,
            cfg.output_batch_norm,
            cfg.output_activation,
        ));
        let (decoder, _) = stack(k, &specs, device, &mut rng, &mut ids);
        Self { encoder, decoder }.map(&mut ids)
    }

    /// `[B, d]` → `[B, k]`.
    pub fn encode(&self, x: Tensor<2>) -> Tensor<2> {
        run(&self.encoder, x)
    }

    /// `[B, k]` → `[B, d]`.
    pub fn decode(&self, z: Tensor<2>) -> Tensor<2> {
        run(&self.decoder, z)
    }

    /// Reconstruction `[B, d]` → `[B, d]`.
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        self.decode(self.encode(x))
    }
}

/// The PointNet autoencoder (Table II, right): `[B, N, 3]` → `[B, k]` → `[B, N, 3]`.
#[derive(Module, Debug)]
pub struct PointNetAe {
    /// Shared per-point layers.
    pub point_layers: Vec<Dense>,
    /// Decoder layers, the last one outputs `3N` values.
    pub decoder: Vec<Dense>,
    /// Points per cloud.
    pub n_points: usize,
}

impl PointNetAe {
    /// Builds the network with weights drawn from a generator seeded with `seed`.
    pub fn new(cfg: &PointNetAeConfig, device: &Device, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut ids = SeededIds::new(seed);
        let (point_layers, k) = stack(3, &cfg.point_layers, device, &mut rng, &mut ids);
        let mut specs = cfg.decoder_hidden.clone();
        specs.push(LayerSpec::new(
            3 * cfg.n_points,
            cfg.output_batch_norm,
            cfg.output_activation,
        ));
        let (decoder, _) = stack(k, &specs, device, &mut rng, &mut ids);
        Self {
            point_layers,
            decoder,
            n_points: cfg.n_points,
        }
        .map(&mut ids)
    }

    /// `[B, N, 3]` → `[B, k]`: per-point layers on `[B·N, C]`, then max over points.
    pub fn encode(&self, pts: Tensor<3>) -> Tensor<2> {
        let [b, n, c] = pts.dims();
        let h = run(&self.point_layers, pts.reshape([b * n, c]));
        let k = h.dims()[1];
        h.reshape([b, n, k]).max_dim(1).reshape([b, k])
    }

    /// `[B, k]` → `[B, 3N]` (flattened points).
    pub fn decode_flat(&self, z: Tensor<2>) -> Tensor<2> {
        run(&self.decoder, z)
    }

    /// `[B, k]` → `[B, N, 3]`.
    pub fn decode(&self, z: Tensor<2>) -> Tensor<3> {
        let b = z.dims()[0];
        self.decode_flat(z).reshape([b, self.n_points, 3])
    }

    /// Reconstruction `[B, N, 3]` → `[B, N, 3]`.
    pub fn forward(&self, pts: Tensor<3>) -> Tensor<3> {
        self.decode(self.encode(pts))
    }
}

/// Converts burn layers to the equivalent `f64` [`lasesom_nn::Layer`]s
/// (weights transposed to the `out × in` layout; eval-mode batch norm).
///
/// # Errors
/// [`crate::ModelError::InvalidData`] when a weight is not finite.
pub fn export_layers(layers: &[Dense]) -> Result<Vec<lasesom_nn::Layer>, crate::ModelError> {
    let nn_err = crate::ModelError::network("exporting weights");
    let mut out = Vec::new();
    for l in layers {
        let w = tensor_values(l.linear.weight.val());
        let [inp, width] = l.linear.weight.val().dims();
        let mut wt = vec![0.0f64; inp * width];
        for i in 0..inp {
            for o in 0..width {
                wt[o * inp + i] = w[i * width + o];
            }
        }
        let b = match &l.linear.bias {
            Some(b) => tensor_values(b.val()),
            None => vec![0.0; width],
        };
        out.push(lasesom_nn::Layer::linear_from_vec(width, inp, wt, b).map_err(&nn_err)?);
        if let Some(bn) = &l.norm {
            out.push(
                lasesom_nn::Layer::batch_norm(
                    tensor_values(bn.gamma.val()),
                    tensor_values(bn.beta.val()),
                    tensor_values(bn.running_mean.value()),
                    tensor_values(bn.running_var.value()),
                    bn.epsilon,
                )
                .map_err(&nn_err)?,
            );
        }
        out.push(match l.act {
            Activation::Relu => lasesom_nn::Layer::Relu,
            Activation::Sigmoid => lasesom_nn::Layer::Sigmoid,
            Activation::Tanh => lasesom_nn::Layer::Tanh,
            Activation::Identity => lasesom_nn::Layer::Identity,
        });
    }
    Ok(out)
}

/// All values of a tensor as `f64`.
pub(crate) fn tensor_values<const D: usize>(t: Tensor<D>) -> Vec<f64> {
    t.into_data()
        .convert::<f64>()
        .try_to_vec::<f64>()
        .expect("float tensor data")
}
