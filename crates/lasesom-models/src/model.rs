//! The loaded model: [`LatentModel`] encodes shapes and decodes codes to shapes in
//! metres, with exact derivatives (closed form by default, burn autodiff with
//! [`Engine::Burn`]).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use lasesom_core::{CoreError, Decoder, Encoder, Mat, Shape, ShapeKind};
use lasesom_features::{MinMaxNormalizer, Pose, PoseNormalizer};
use lasesom_nn::{Layer, Mlp, MlpDecoder};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::burn_engine::{default_engine, BurnDecoder, Engine};
use crate::checkpoint::{self, MODEL_JSON, PCA_JSON, REPORT, WEIGHTS};
use crate::config::{MarkerAeConfig, ModelKind, PointNetAeConfig, TrainConfig};
use crate::features::FeatureSpec;
use crate::nets::{export_layers, Dense, MarkerAe, PointNetAe};
use crate::{ModelError, Pca};

/// Version tag of `model.json`.
pub const FORMAT: &str = "lasesom-model/1";

/// The network or linear map behind a model, as stored in `model.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum Architecture {
    /// PCA (parameters in `pca.json`).
    Pca {
        /// Whitened codes.
        whiten: bool,
    },
    /// Marker autoencoder (weights in `weights.bpk`).
    MarkerAe(MarkerAeConfig),
    /// PointNet autoencoder (weights in `weights.bpk`).
    PointnetAe(PointNetAeConfig),
}

/// Contents of `model.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelMeta {
    /// [`FORMAT`].
    pub format: String,
    /// The model kind.
    pub kind: ModelKind,
    /// Feature settings (markers / Fourier harmonics and decode parameters / FPS size).
    pub features: FeatureSpec,
    /// Input normaliser of the autoencoders (min and range per feature).
    pub normaliser: Option<MinMaxNormalizer>,
    /// Architecture (with the latent size applied).
    pub architecture: Architecture,
    /// Feature (input) dimension.
    pub input_dim: usize,
    /// Latent dimension `k`.
    pub latent_dim: usize,
    /// The training configuration as given.
    pub train: TrainConfig,
    /// Seed of split, shuffles and initialisation.
    pub seed: u64,
    /// [`lasesom_data::Dataset::fingerprint`] of the training data.
    pub data_fingerprint: String,
    /// Number of shapes in the training data.
    pub n_samples: usize,
    /// Crate versions (`lasesom-models`, `burn`).
    pub versions: BTreeMap<String, String>,
    /// Statistics of the training inputs for the units/range and far-off-code
    /// guards ([`crate::guard`]); absent in older checkpoints.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub input_stats: Option<crate::guard::InputStats>,
    /// Pose normalisation applied to every shape before its features (checkpoints
    /// written before it existed load as none); decoded shapes are in its frame.
    #[serde(default)]
    pub pose: PoseNormalizer,
}

impl ModelMeta {
    /// Versions recorded in `model.json`.
    pub fn current_versions() -> BTreeMap<String, String> {
        let mut v = BTreeMap::new();
        v.insert("lasesom-models".into(), env!("CARGO_PKG_VERSION").into());
        v.insert("burn".into(), "0.22.1".into());
        v
    }
}

enum EncoderImpl {
    Pca(Pca),
    Mlp(Mlp),
    /// Per-point layers, max-pooled over the points.
    PointNet(Mlp),
}

/// A trained latent model loaded from (or just written to) a checkpoint folder.
///
/// Implements [`Encoder`] (shapes → codes, running the same feature pipeline as in
/// training) and [`Decoder`] (codes → flattened shapes in metres, with pullbacks
/// and Jacobians in closed form through [`lasesom_nn::MlpDecoder`], whose decodes
/// and pullbacks of small batches — a geodesic's curve — run on packed `f64`
/// kernels). For PCA the decoder is one affine map: its Jacobian is exact and
/// constant.
pub struct LatentModel {
    meta: ModelMeta,
    dir: Option<PathBuf>,
    encoder: EncoderImpl,
    decoder: MlpDecoder,
    /// The autoencoder's decoder network alone (normalised feature space).
    net_decoder: Option<Mlp>,
    /// The same decoder (to metres) run by burn autodiff (autoencoders only).
    burn: Option<BurnDecoder>,
    /// Which of the two [`Decoder`] uses.
    engine: Engine,
}

impl std::fmt::Debug for LatentModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LatentModel")
            .field("kind", &self.meta.kind)
            .field("latent_dim", &self.meta.latent_dim)
            .field("dir", &self.dir)
            .finish()
    }
}

/// The layers mapping normalised network outputs (feature space, `[0,1]`) to metres:
/// de-normalisation (a per-feature affine map, expressed as an eval-mode batch norm
/// with unit variance) followed by the feature → metres map.
fn output_layers(
    spec: &FeatureSpec,
    norm: Option<&MinMaxNormalizer>,
) -> Result<Vec<Layer>, ModelError> {
    let mut layers = Vec::new();
    if let Some(n) = norm {
        let d = n.dim();
        layers.push(
            Layer::batch_norm(
                n.range.clone(),
                n.min.clone(),
                vec![0.0; d],
                vec![1.0; d],
                f64::MIN_POSITIVE,
            )
            .map_err(ModelError::network("de-normalisation"))?,
        );
    }
    if let Some(e) = spec.to_metres() {
        let rows = e.rows;
        layers.push(
            Layer::linear(e, vec![0.0; rows])
                .map_err(ModelError::network("feature to metres map"))?,
        );
    }
    Ok(layers)
}

/// Reads the parameter file `dir/name` and compares its bytes with the checksum
/// `report.json` recorded when training finished. A folder without
/// `report.json` (training in progress or killed, or written by an older
/// version) or without a recorded checksum is not checked.
fn read_verified(dir: &Path, name: &str) -> Result<Vec<u8>, ModelError> {
    let bytes = checkpoint::read_bytes(dir, name)?;
    let Ok(text) = std::fs::read_to_string(dir.join(REPORT)) else {
        return Ok(bytes);
    };
    let Ok(v) = serde_json::from_str::<serde_json::Value>(&text) else {
        return Ok(bytes);
    };
    let Some(want) = v.get("weights_checksum").and_then(|c| c.as_str()) else {
        return Ok(bytes);
    };
    let got = checkpoint::checksum_hex(&bytes);
    if got != want {
        return Err(ModelError::ckpt(
            dir.join(name),
            format!(
                "corrupt: its checksum {got} differs from {want}, recorded in report.json when training finished (the file was damaged or replaced; retrain or restore it)"
            ),
        ));
    }
    Ok(bytes)
}

impl LatentModel {
    /// Builds a PCA model from its parts.
    ///
    /// # Errors
    /// [`ModelError::InvalidData`] when the parts disagree in size.
    pub fn from_pca(meta: ModelMeta, pca: Pca) -> Result<Self, ModelError> {
        let (k, d) = (pca.n_components(), pca.n_features());
        if d != meta.features.dim() {
            return Err(CoreError::Dim {
                what: "PCA features vs feature spec".into(),
                expected: meta.features.dim(),
                got: d,
            }
            .into());
        }
        // x_metres = E (Pᵀ y + μ) = (E Pᵀ) y + E μ
        let p = pca.scaled_components(); // k × d
        let (w, b) = match meta.features.to_metres() {
            Some(e) => {
                let w = e.matmul(&p.transpose()); // D × k
                let b = e
                    .matmul(&Mat::new(d, 1, pca.mean.clone()).expect("mean length"))
                    .data;
                (w, b)
            }
            None => (p.transpose(), pca.mean.clone()),
        };
        let decoder = Mlp::new(
            k,
            vec![Layer::linear(w, b).map_err(ModelError::network("PCA decoder"))?],
        )
        .map_err(ModelError::network("PCA decoder"))?;
        Ok(Self {
            meta,
            dir: None,
            encoder: EncoderImpl::Pca(pca),
            decoder: MlpDecoder::new(decoder, None).map_err(ModelError::network("decoder"))?,
            net_decoder: None,
            burn: None,
            engine: default_engine(),
        })
    }

    /// Builds a marker-AE model from a trained burn network.
    ///
    /// # Errors
    /// [`ModelError::Network`] for non-finite weights or inconsistent sizes.
    pub fn from_marker_ae(meta: ModelMeta, net: &MarkerAe) -> Result<Self, ModelError> {
        let d = meta.input_dim;
        let enc = Mlp::new(d, export_layers(&net.encoder)?)
            .map_err(ModelError::network("marker encoder"))?;
        Self::from_autoencoder(meta, EncoderImpl::Mlp(enc), &net.decoder, "marker decoder")
    }

    /// Builds a PointNet-AE model from a trained burn network.
    ///
    /// # Errors
    /// [`ModelError::Network`] for non-finite weights or inconsistent sizes.
    pub fn from_pointnet_ae(meta: ModelMeta, net: &PointNetAe) -> Result<Self, ModelError> {
        let enc = Mlp::new(3, export_layers(&net.point_layers)?)
            .map_err(ModelError::network("PointNet encoder"))?;
        Self::from_autoencoder(
            meta,
            EncoderImpl::PointNet(enc),
            &net.decoder,
            "PointNet decoder",
        )
    }

    /// An autoencoder model from its exported encoder and its burn decoder layers:
    /// the native decoder (network, then the output layers to metres), the raw
    /// network decoder and the burn engine's decoder. `what` names the decoder in
    /// errors.
    fn from_autoencoder(
        meta: ModelMeta,
        encoder: EncoderImpl,
        net_decoder: &[Dense],
        what: &'static str,
    ) -> Result<Self, ModelError> {
        let mut dec_layers = export_layers(net_decoder)?;
        let raw =
            Mlp::new(meta.latent_dim, dec_layers.clone()).map_err(ModelError::network(what))?;
        dec_layers.extend(output_layers(&meta.features, meta.normaliser.as_ref())?);
        let decoder = Mlp::new(meta.latent_dim, dec_layers).map_err(ModelError::network(what))?;
        let burn = BurnDecoder::new(
            net_decoder,
            meta.latent_dim,
            &meta.features,
            meta.normaliser.as_ref(),
        );
        Ok(Self {
            meta,
            dir: None,
            encoder,
            decoder: MlpDecoder::new(decoder, None).map_err(ModelError::network("decoder"))?,
            net_decoder: Some(raw),
            burn: Some(burn),
            engine: default_engine(),
        })
    }

    /// Loads a checkpoint folder written by [`crate::train()`].
    ///
    /// # Errors
    /// [`ModelError::Io`] naming a file that cannot be read (missing),
    /// [`ModelError::Checkpoint`] naming a malformed file, or the tensor of
    /// `weights.bpk` that does not fit `model.json`.
    pub fn load(dir: &Path) -> Result<Self, ModelError> {
        let meta: ModelMeta = checkpoint::read_json(dir, MODEL_JSON)?;
        let path = dir.join(MODEL_JSON);
        if meta.format != FORMAT {
            return Err(ModelError::ckpt(
                &path,
                format!("format {:?} is not {FORMAT:?}", meta.format),
            ));
        }
        if meta.input_dim != meta.features.dim() {
            return Err(ModelError::ckpt(
                &path,
                format!(
                    "input_dim {} disagrees with the features ({} values)",
                    meta.input_dim,
                    meta.features.dim()
                ),
            ));
        }
        let device = burn::prelude::Device::default();
        // each parameter file is read once: checksum, then parse
        let mut m = match (&meta.kind, &meta.architecture) {
            (ModelKind::Pca, Architecture::Pca { .. }) => {
                let bytes = read_verified(dir, PCA_JSON)?;
                let pca: Pca = checkpoint::parse_json(&bytes, &dir.join(PCA_JSON))?;
                if pca.n_components() != meta.latent_dim || pca.n_features() != meta.input_dim {
                    return Err(ModelError::ckpt(
                        dir.join(PCA_JSON),
                        format!(
                            "{} components of {} features, model.json says {} of {}",
                            pca.n_components(),
                            pca.n_features(),
                            meta.latent_dim,
                            meta.input_dim
                        ),
                    ));
                }
                Self::from_pca(meta, pca)?
            }
            (ModelKind::MarkerAe, Architecture::MarkerAe(cfg)) => {
                let net = checkpoint::load_weights_bytes(
                    MarkerAe::new(cfg, meta.input_dim, &device, 0),
                    read_verified(dir, WEIGHTS)?,
                    &dir.join(WEIGHTS),
                )?;
                Self::from_marker_ae(meta, &net)?
            }
            (ModelKind::PointnetAe, Architecture::PointnetAe(cfg)) => {
                let net = checkpoint::load_weights_bytes(
                    PointNetAe::new(cfg, &device, 0),
                    read_verified(dir, WEIGHTS)?,
                    &dir.join(WEIGHTS),
                )?;
                Self::from_pointnet_ae(meta, &net)?
            }
            (k, _) => {
                return Err(ModelError::ckpt(
                    &path,
                    format!("kind {k} does not match its architecture entry"),
                ))
            }
        };
        m.dir = Some(dir.to_path_buf());
        Ok(m)
    }

    /// As [`LatentModel::load`], and checks the kind.
    ///
    /// # Errors
    /// As [`LatentModel::load`]; [`ModelError::Checkpoint`] naming `model.json` when
    /// the checkpoint holds another kind of model.
    pub fn load_kind(dir: &Path, kind: ModelKind) -> Result<Self, ModelError> {
        let meta: ModelMeta = checkpoint::read_json(dir, MODEL_JSON)?;
        if meta.kind != kind {
            return Err(ModelError::ckpt(
                dir.join(MODEL_JSON),
                format!("holds a {} model, expected {kind}", meta.kind),
            ));
        }
        Self::load(dir)
    }

    /// The engine behind [`Decoder`] (set at load from
    /// [`crate::burn_engine::default_engine`]).
    pub fn engine(&self) -> Engine {
        self.engine
    }

    /// Chooses the engine behind [`Decoder`]. PCA models are affine and keep their
    /// closed-form map under either engine.
    pub fn set_engine(&mut self, engine: Engine) {
        self.engine = engine;
    }

    /// [`LatentModel::set_engine`], by value.
    pub fn with_engine(mut self, engine: Engine) -> Self {
        self.engine = engine;
        self
    }

    /// The decoder the engine selects.
    fn active(&self) -> &dyn Decoder {
        match (&self.burn, self.engine) {
            (Some(b), Engine::Burn) => b,
            _ => &self.decoder,
        }
    }

    /// `model.json`'s contents.
    pub fn meta(&self) -> &ModelMeta {
        &self.meta
    }

    /// The folder the model was loaded from.
    pub fn dir(&self) -> Option<&Path> {
        self.dir.as_deref()
    }

    /// Model kind.
    pub fn kind(&self) -> ModelKind {
        self.meta.kind
    }

    /// Shape kind the model encodes and decodes.
    pub fn shape_kind(&self) -> ShapeKind {
        self.meta.features.shape_kind()
    }

    /// Points of a decoded shape (markers `q`, or the cloud size).
    pub fn output_points(&self) -> usize {
        self.meta.features.output_points()
    }

    /// The decoder as an `f64` network (codes → metres).
    pub fn decoder_mlp(&self) -> &Mlp {
        self.decoder.mlp()
    }

    /// The decoder network alone (autoencoders: its raw output in normalised
    /// feature space, as `scripts/check_safetensors.py` compares it; PCA: the
    /// reconstructed features).
    pub fn decode_normalised(&self, z: &Mat) -> Mat {
        match (&self.net_decoder, &self.encoder) {
            (Some(m), _) => m.forward(z),
            (None, EncoderImpl::Pca(p)) => p.inverse_transform(z).expect("code width"),
            (None, _) => unreachable!("autoencoders keep their decoder network"),
        }
    }

    /// The PCA, for PCA models.
    pub fn pca(&self) -> Option<&Pca> {
        match &self.encoder {
            EncoderImpl::Pca(p) => Some(p),
            _ => None,
        }
    }

    /// Checks that this model handles `kind` shapes of `points` points.
    ///
    /// # Errors
    /// [`ModelError::Checkpoint`] naming `model.json` and both sides.
    pub fn check_compatible(&self, kind: ShapeKind, points: usize) -> Result<(), ModelError> {
        let path = self
            .dir
            .as_deref()
            .unwrap_or(Path::new("."))
            .join(MODEL_JSON);
        if kind != self.shape_kind() {
            return Err(ModelError::ckpt(
                path,
                format!(
                    "the model handles {:?} shapes, the data are {kind:?}",
                    self.shape_kind()
                ),
            ));
        }
        let ok = match self.shape_kind() {
            ShapeKind::Markers => points == self.output_points(),
            ShapeKind::Cloud => points >= self.output_points(),
        };
        if !ok {
            return Err(ModelError::ckpt(
                path,
                format!(
                    "the model needs {} points per shape, the data have {points}",
                    self.output_points()
                ),
            ));
        }
        Ok(())
    }

    /// Encodes feature rows (`p × input_dim`, metres) to codes.
    ///
    /// # Errors
    /// [`CoreError::Dim`](lasesom_core::CoreError::Dim) for a wrong width.
    pub fn encode_features(&self, x: &Mat) -> Result<Mat, ModelError> {
        if x.cols != self.meta.input_dim {
            return Err(CoreError::Dim {
                what: "feature columns".into(),
                expected: self.meta.input_dim,
                got: x.cols,
            }
            .into());
        }
        let norm = |x: &Mat| -> Result<Mat, ModelError> {
            match &self.meta.normaliser {
                Some(n) => n.transform(x).map_err(ModelError::from),
                None => Ok(x.clone()),
            }
        };
        match &self.encoder {
            EncoderImpl::Pca(p) => p.transform(x),
            EncoderImpl::Mlp(m) => Ok(m.forward(&norm(x)?)),
            EncoderImpl::PointNet(m) => {
                let x = norm(x)?;
                let n = x.cols / 3;
                let k = m.output_dim();
                let rows: Vec<Vec<f64>> = (0..x.rows)
                    .into_par_iter()
                    .map(|r| {
                        let pts = Mat::new(n, 3, x.row(r).to_vec()).expect("3n values");
                        let h = m.forward(&pts);
                        (0..k)
                            .map(|c| {
                                (0..n)
                                    .map(|i| h.get(i, c))
                                    .fold(f64::NEG_INFINITY, f64::max)
                            })
                            .collect()
                    })
                    .collect();
                Ok(Mat::from_rows(&rows))
            }
        }
    }

    /// Encodes shapes (metres, world frame) to codes: pose normalisation, features,
    /// encoder.
    ///
    /// # Errors
    /// [`ModelError::InvalidData`] for shapes of the wrong size; feature errors.
    pub fn encode_shapes(&self, shapes: &[Shape]) -> Result<Mat, ModelError> {
        self.encode_features(&self.features_of(shapes)?)
    }

    /// The model's input features of shapes in the world frame (pose removed, then
    /// [`FeatureSpec::extract`]): the feature space the codes are compared with.
    ///
    /// # Errors
    /// As [`LatentModel::encode_shapes`].
    pub fn features_of(&self, shapes: &[Shape]) -> Result<Mat, ModelError> {
        let (canon, _) = self.canonical_shapes(shapes)?;
        self.meta.features.extract(&canon)
    }

    /// Shapes in the model frame and their world poses (`x_world = s R x + t`).
    ///
    /// # Errors
    /// [`ModelError::InvalidData`] naming the shape the pose normaliser cannot handle.
    pub fn canonical_shapes(
        &self,
        shapes: &[Shape],
    ) -> Result<(Vec<Shape>, Vec<Pose>), ModelError> {
        self.meta
            .pose
            .canonical_batch(shapes)
            .map_err(ModelError::Pose)
    }

    /// Root-mean-square coordinate error (metres) of encoding and decoding ordered
    /// marker shapes, measured in the world: the model-frame error times each
    /// shape's pose scale (rotations and translations do not change it).
    ///
    /// # Errors
    /// [`ModelError::InvalidData`] for cloud models (their error is a Chamfer
    /// distance) or no shapes; as [`LatentModel::encode_shapes`].
    pub fn reconstruction_rms(&self, shapes: &[Shape]) -> Result<f64, ModelError> {
        if self.shape_kind() != ShapeKind::Markers || shapes.is_empty() {
            return Err(ModelError::InvalidData(
                "reconstruction RMS needs ordered marker shapes".into(),
            ));
        }
        let (canon, poses) = self.canonical_shapes(shapes)?;
        let x = self
            .decoder
            .decode(&self.encode_features(&self.meta.features.extract(&canon)?)?);
        let sq: f64 = canon
            .iter()
            .zip(&poses)
            .enumerate()
            .map(|(r, (s, pose))| {
                let d = x.row(r);
                let e: f64 = s
                    .iter()
                    .flatten()
                    .zip(d)
                    .map(|(a, b)| (a - b) * (a - b))
                    .sum();
                e * pose.scale * pose.scale
            })
            .sum();
        Ok((sq / x.data.len() as f64).sqrt())
    }

    /// Which frame decoded shapes are in (for the `frame` fields of output JSON).
    pub fn frame(&self) -> String {
        self.meta.pose.frame_description()
    }

    /// Decodes codes to shapes in metres.
    ///
    /// # Errors
    /// [`CoreError::Dim`](lasesom_core::CoreError::Dim) for a wrong width.
    pub fn decode_shapes(&self, z: &Mat) -> Result<Vec<Shape>, ModelError> {
        if z.cols != self.meta.latent_dim {
            return Err(CoreError::Dim {
                what: "code columns".into(),
                expected: self.meta.latent_dim,
                got: z.cols,
            }
            .into());
        }
        let x = self.active().decode(z);
        Ok((0..x.rows)
            .map(|r| lasesom_core::unflatten(x.row(r)).expect("multiple of 3"))
            .collect())
    }
}

impl Encoder for LatentModel {
    fn latent_dim(&self) -> usize {
        self.meta.latent_dim
    }
    fn points_per_shape(&self) -> usize {
        self.output_points()
    }
    type Error = ModelError;

    fn encode(&self, shapes: &[Shape]) -> Result<Mat, ModelError> {
        self.encode_shapes(shapes)
    }
}

impl Decoder for LatentModel {
    fn latent_dim(&self) -> usize {
        self.meta.latent_dim
    }
    fn output_dim(&self) -> usize {
        self.decoder.output_dim()
    }
    fn decode(&self, z: &Mat) -> Mat {
        self.active().decode(z)
    }
    fn pullback(&self, z: &Mat, v: &Mat) -> Mat {
        self.active().pullback(z, v)
    }
    fn jacobian(&self, z: &Mat) -> Vec<Mat> {
        self.active().jacobian(z)
    }
    fn decode_and_pullback(&self, z: &Mat, cotangent: &mut dyn FnMut(&Mat) -> Mat) -> (Mat, Mat) {
        self.active().decode_and_pullback(z, cotangent)
    }
}
