//! Loading PyTorch `state_dict`s saved as `.npz` (e.g. by the anchors'
//! `decoder_weights_npz`), and the anchors' two fixed reference decoders.

use std::path::{Path, PathBuf};

use crate::{Layer, Mlp, NnError};

/// One module of a PyTorch `nn.Sequential`, in order; module `i` reads the keys
/// `{prefix}{i}.weight`, `{prefix}{i}.bias` (and for `BatchNorm1d` also
/// `{prefix}{i}.running_mean`, `{prefix}{i}.running_var`).
#[derive(Clone, Debug, PartialEq)]
pub enum TorchModule {
    /// `nn.Linear` (weight `[out, in]`), or a kernel-1 `nn.Conv1d` (weight
    /// `[out, in, 1]`), which is the same map applied per point.
    Linear,
    /// `nn.BatchNorm1d` in eval mode with this `eps`.
    BatchNorm1d {
        /// The module's `eps` (PyTorch default `1e-5`; it is not in the state_dict).
        eps: f64,
    },
    /// A parameter-free pointwise module, as the [`Layer`] it is: `nn.ReLU` is
    /// [`Layer::Relu`], likewise `Sigmoid`, `Tanh`, `LeakyReLU(slope)` and
    /// `Identity` (or any module that is the identity in eval mode, e.g.
    /// `nn.Dropout`). A `Linear` or `BatchNorm` layer here is an error.
    Pointwise(Layer),
}

/// `nn.Sigmoid`, the activation of the anchors' decoders.
const SIGMOID: TorchModule = TorchModule::Pointwise(Layer::Sigmoid);

/// PyTorch's default BatchNorm `eps`, used by the anchors' decoders.
pub const TORCH_BN_EPS: f64 = 1e-5;

struct Npz {
    path: PathBuf,
    /// Member names without the `.npy` suffix, in archive order.
    names: Vec<String>,
}

impl Npz {
    /// Opens an archive. Reading goes through `lasesom_data`'s `.npz` reader, which
    /// checks every announced size against the bytes really present before it
    /// allocates (npyz 0.8 allocates an announced header length first: found by
    /// fuzzing, see `fuzz/`).
    fn open(path: &Path) -> Result<Self, NnError> {
        let names = lasesom_data::npy::npz_names(path)
            .map_err(|source| NnError::Archive {
                path: path.to_path_buf(),
                source: Box::new(source),
            })?
            .into_iter()
            .map(|n| n.strip_suffix(".npy").map_or(n.clone(), str::to_string))
            .collect();
        Ok(Self {
            path: path.to_path_buf(),
            names,
        })
    }

    fn err(&self, what: String) -> NnError {
        NnError::Weights {
            path: self.path.clone(),
            what,
        }
    }

    /// Reads a float array (`f4` or `f8`) as `f64` with its shape (C order).
    fn array(&mut self, name: &str) -> Result<(Vec<usize>, Vec<f64>), NnError> {
        if !self.names.iter().any(|n| n == name) {
            return Err(self.err(format!(
                "missing array '{name}' (the file has: {})",
                self.names.join(", ")
            )));
        }
        match lasesom_data::npy::read_npz_f64(&self.path, name) {
            Ok(a) => Ok((a.shape, a.data)),
            Err(e @ lasesom_data::DataError::UnsupportedDtype { .. }) => {
                Err(self.err(format!("array '{name}': {e}; expected float32 or float64")))
            }
            Err(e) => Err(self.err(format!("array '{name}': {e}"))),
        }
    }

    /// A 1-D array of length `len`.
    fn vector(&mut self, name: &str, len: Option<usize>) -> Result<Vec<f64>, NnError> {
        let (shape, data) = self.array(name)?;
        if shape.len() != 1 || len.is_some_and(|l| l != shape[0]) {
            let want = len.map_or("a vector".to_string(), |l| format!("[{l}]"));
            return Err(self.err(format!(
                "array '{name}' has shape {shape:?}, expected {want}"
            )));
        }
        Ok(data)
    }
}

/// Rebuilds an `nn.Sequential` MLP from a PyTorch `state_dict` saved as `.npz`.
///
/// `prefix` is prepended to the module indices (`""` for a bare `Sequential`,
/// `"net."` for a module holding it as `self.net`). Each module's parameters are
/// checked against the previous module's width.
///
/// # Errors
/// [`NnError::Io`] when the file cannot be opened or read; [`NnError::Weights`]
/// (naming the file) for a missing key, a wrong shape or dtype;
/// [`NnError::Layer`] when the values are inconsistent (non-finite, widths do not chain).
pub fn mlp_from_torch_npz(
    path: impl AsRef<Path>,
    prefix: &str,
    modules: &[TorchModule],
) -> Result<Mlp, NnError> {
    let mut npz = Npz::open(path.as_ref())?;
    let mut layers = Vec::with_capacity(modules.len());
    let mut width: Option<usize> = None;
    for (i, m) in modules.iter().enumerate() {
        let key = |p: &str| format!("{prefix}{i}.{p}");
        let layer = match m {
            TorchModule::Linear => {
                let (shape, w) = npz.array(&key("weight"))?;
                let ok = shape.len() == 2 || (shape.len() == 3 && shape[2] == 1);
                if !ok {
                    return Err(npz.err(format!(
                        "array '{}' has shape {shape:?}, expected [out, in] (Linear) or [out, in, 1] (Conv1d)",
                        key("weight")
                    )));
                }
                let (out, inp) = (shape[0], shape[1]);
                if let Some(wd) = width.filter(|&wd| wd != inp) {
                    return Err(npz.err(format!(
                        "module {i} (Linear) takes width {inp}, but the previous module outputs {wd}"
                    )));
                }
                let b = npz.vector(&key("bias"), Some(out))?;
                width = Some(out);
                Layer::linear_from_vec(out, inp, w, b)
                    .map_err(|e| npz.err(format!("module {i}: {e}")))?
            }
            TorchModule::BatchNorm1d { eps } => {
                let gamma = npz.vector(&key("weight"), width)?;
                let c = gamma.len();
                let beta = npz.vector(&key("bias"), Some(c))?;
                let mean = npz.vector(&key("running_mean"), Some(c))?;
                let var = npz.vector(&key("running_var"), Some(c))?;
                width = Some(c);
                Layer::batch_norm(gamma, beta, mean, var, *eps)
                    .map_err(|e| npz.err(format!("module {i}: {e}")))?
            }
            TorchModule::Pointwise(Layer::Linear { .. } | Layer::BatchNorm { .. }) => {
                return Err(npz.err(format!(
                    "module {i}: a pointwise module must be a parameter-free layer"
                )));
            }
            TorchModule::Pointwise(l) => l.clone(),
        };
        layers.push(layer);
    }
    Mlp::from_layers(layers).map_err(|e| npz.err(e.to_string()))
}

/// The anchors' fixed marker decoder `4 → 24`
/// (`common.marker_ae()[1]`: Linear(4, 8), BatchNorm1d(8), Sigmoid, Linear(8, 24),
/// Sigmoid; eval mode, eps `1e-5`), from `tests/fixtures/anchors/marker_decoder.npz`.
///
/// # Errors
/// As [`mlp_from_torch_npz`].
pub fn anchor_marker_decoder(path: impl AsRef<Path>) -> Result<Mlp, NnError> {
    use TorchModule::*;
    mlp_from_torch_npz(
        path,
        "",
        &[
            Linear,
            BatchNorm1d { eps: TORCH_BN_EPS },
            SIGMOID,
            Linear,
            SIGMOID,
        ],
    )
}

/// The anchors' fixed PointNet decoder `64 → 1536` (`common.pointnet_ae()[1].net`:
/// Linear(64, 256), BatchNorm1d(256), Sigmoid, Linear(256, 512), BatchNorm1d(512),
/// Sigmoid, Linear(512, 1536), Sigmoid; eval mode, eps `1e-5`), from
/// `tests/fixtures/anchors/pointnet_decoder.npz`. Output `j = 3p + c` is
/// coordinate `c` of point `p` (PyTorch's `view(-1, 512, 3)`).
///
/// # Errors
/// As [`mlp_from_torch_npz`].
pub fn anchor_pointnet_decoder(path: impl AsRef<Path>) -> Result<Mlp, NnError> {
    use TorchModule::*;
    const BN: TorchModule = BatchNorm1d { eps: TORCH_BN_EPS };
    mlp_from_torch_npz(
        path,
        "net.",
        &[Linear, BN, SIGMOID, Linear, BN, SIGMOID, Linear, SIGMOID],
    )
}

/// Reads one float array (`f4`/`f8`) from an `.npz` file as `f64`, with its shape
/// (a small helper for tests, benches and fixture checks).
///
/// # Errors
/// [`NnError::Io`] / [`NnError::Weights`] as for [`mlp_from_torch_npz`].
pub fn read_npz_array(path: impl AsRef<Path>, name: &str) -> Result<NpzArray, NnError> {
    let mut npz = Npz::open(path.as_ref())?;
    let (shape, data) = npz.array(name)?;
    Ok(NpzArray { shape, data })
}

/// A float array read by [`read_npz_array`].
#[derive(Clone, Debug, PartialEq)]
pub struct NpzArray {
    /// Its shape (C order).
    pub shape: Vec<usize>,
    /// Its values, row-major, converted to `f64`.
    pub data: Vec<f64>,
}
