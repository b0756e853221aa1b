//! Typed, serialisable configuration: model kind, features, latent size,
//! network architectures and training hyper-parameters.

use std::fmt;
use std::path::PathBuf;
use std::str::FromStr;

pub use lasesom_features::{PoseMode, ScaleMode};
use serde::{Deserialize, Serialize};

use crate::ModelError;

/// Number of latent dimensions: fixed, or the fewest PCA components whose
/// explained-variance ratios sum to at least the given fraction.
///
/// Parses from and serialises to `"K"` or `"auto:F"` (e.g. `"4"`, `"auto:0.95"`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum LatentSize {
    /// Exactly `k` dimensions.
    Fixed(usize),
    /// Variance threshold in `(0, 1]` (PCA only).
    Auto(f64),
}

impl fmt::Display for LatentSize {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Fixed(k) => write!(f, "{k}"),
            Self::Auto(v) => write!(f, "auto:{v}"),
        }
    }
}

impl FromStr for LatentSize {
    type Err = ModelError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let bad = || {
            ModelError::InvalidConfig(format!(
                "latent size {s:?}: expected a positive integer K or auto:F with 0 < F <= 1"
            ))
        };
        if let Some(f) = s.strip_prefix("auto:") {
            let v: f64 = f.trim().parse().map_err(|_| bad())?;
            if !(v > 0.0 && v <= 1.0) {
                return Err(bad());
            }
            Ok(Self::Auto(v))
        } else {
            let k: usize = s.trim().parse().map_err(|_| bad())?;
            if k == 0 {
                return Err(bad());
            }
            Ok(Self::Fixed(k))
        }
    }
}

impl Serialize for LatentSize {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&self.to_string())
    }
}

impl<'de> Deserialize<'de> for LatentSize {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        s.parse().map_err(serde::de::Error::custom)
    }
}

/// Which latent model to fit.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ModelKind {
    /// Principal component analysis (linear).
    Pca,
    /// The marker autoencoder of Table II (left).
    MarkerAe,
    /// The PointNet autoencoder of Table II (right).
    PointnetAe,
}

impl fmt::Display for ModelKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Pca => "pca",
            Self::MarkerAe => "marker-ae",
            Self::PointnetAe => "pointnet-ae",
        })
    }
}

impl FromStr for ModelKind {
    type Err = ModelError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "pca" => Ok(Self::Pca),
            "marker-ae" => Ok(Self::MarkerAe),
            "pointnet-ae" => Ok(Self::PointnetAe),
            _ => Err(ModelError::InvalidConfig(format!(
                "model {s:?}: expected pca, marker-ae or pointnet-ae"
            ))),
        }
    }
}

/// Which features of marker shapes a model sees (clouds always use FPS points).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FeatureKind {
    /// Coefficients of the 3-D Fourier descriptor (`3 (2N + 1)` values).
    Fourier,
    /// Raw flattened marker coordinates (`3q` values).
    Markers,
}

impl fmt::Display for FeatureKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Fourier => "fourier",
            Self::Markers => "markers",
        })
    }
}

impl FromStr for FeatureKind {
    type Err = ModelError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "fourier" => Ok(Self::Fourier),
            "markers" => Ok(Self::Markers),
            _ => Err(ModelError::InvalidConfig(format!(
                "features {s:?}: expected fourier or markers"
            ))),
        }
    }
}

/// A point-wise non-linearity.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Activation {
    /// `max(0, x)`.
    Relu,
    /// `1 / (1 + e^{-x})`.
    Sigmoid,
    /// `tanh x`.
    Tanh,
    /// `x`.
    Identity,
}

/// One fully connected (or per-point) layer: `act(bn(W x + b))`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct LayerSpec {
    /// Output width.
    pub width: usize,
    /// Batch normalisation after the linear map.
    pub batch_norm: bool,
    /// The activation.
    pub activation: Activation,
}

impl LayerSpec {
    /// Shorthand constructor.
    pub const fn new(width: usize, batch_norm: bool, activation: Activation) -> Self {
        Self {
            width,
            batch_norm,
            activation,
        }
    }
}

/// Architecture of the marker (MLP) autoencoder. The input width is the feature
/// dimension of the data; the latent size is the last encoder width; the output
/// layer has the input width.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MarkerAeConfig {
    /// Encoder layers, input → latent.
    pub encoder: Vec<LayerSpec>,
    /// Hidden decoder layers, latent → before the output layer.
    pub decoder_hidden: Vec<LayerSpec>,
    /// Batch norm on the output layer.
    pub output_batch_norm: bool,
    /// Activation of the output layer.
    pub output_activation: Activation,
}

impl Default for MarkerAeConfig {
    /// Table II (left): `FC 8 BN ReLU, FC 4 BN ReLU | FC 8 BN Sigmoid, FC out Sigmoid`.
    fn default() -> Self {
        use Activation::*;
        Self {
            encoder: vec![LayerSpec::new(8, true, Relu), LayerSpec::new(4, true, Relu)],
            decoder_hidden: vec![LayerSpec::new(8, true, Sigmoid)],
            output_batch_norm: false,
            output_activation: Sigmoid,
        }
    }
}

/// Architecture of the PointNet autoencoder.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PointNetAeConfig {
    /// Points per cloud (FPS size); the decoder outputs `n_points × 3`.
    pub n_points: usize,
    /// Shared per-point layers, 3 → latent; their max over points is the code.
    pub point_layers: Vec<LayerSpec>,
    /// Hidden decoder layers, latent → before the output layer.
    pub decoder_hidden: Vec<LayerSpec>,
    /// Batch norm on the output layer.
    pub output_batch_norm: bool,
    /// Activation of the output layer.
    pub output_activation: Activation,
}

impl Default for PointNetAeConfig {
    /// Table II (right): per-point `8, 32, 64` with BN ReLU, max-pool,
    /// `FC 256 BN Sigmoid, FC 512 BN Sigmoid, FC 1536 Sigmoid`, 512 points.
    fn default() -> Self {
        use Activation::*;
        Self {
            n_points: 512,
            point_layers: vec![
                LayerSpec::new(8, true, Relu),
                LayerSpec::new(32, true, Relu),
                LayerSpec::new(64, true, Relu),
            ],
            decoder_hidden: vec![
                LayerSpec::new(256, true, Sigmoid),
                LayerSpec::new(512, true, Sigmoid),
            ],
            output_batch_norm: false,
            output_activation: Sigmoid,
        }
    }
}

/// Hyper-parameters of the training loop.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OptimConfig {
    /// Number of epochs (total, including any resumed ones).
    pub epochs: usize,
    /// Mini-batch size.
    pub batch: usize,
    /// Adam learning rate.
    pub lr: f64,
    /// Fraction of the samples held out for validation, in `[0, 1)`.
    pub val_fraction: f64,
    /// Seed of the split, the shuffles and the weight initialisation.
    pub seed: u64,
}

impl Default for OptimConfig {
    fn default() -> Self {
        Self {
            epochs: 100,
            batch: 64,
            lr: 1e-3,
            val_fraction: 0.1,
            seed: 0,
        }
    }
}

impl OptimConfig {
    /// Checks the ranges.
    ///
    /// # Errors
    /// [`ModelError::InvalidConfig`] naming the bad value.
    pub fn validate(&self) -> Result<(), ModelError> {
        if self.epochs == 0 {
            return Err(ModelError::InvalidConfig(
                "epochs must be at least 1".into(),
            ));
        }
        if self.batch < 2 {
            return Err(ModelError::InvalidConfig(format!(
                "batch size {} must be at least 2 (batch norm needs two samples)",
                self.batch
            )));
        }
        if !(self.lr > 0.0 && self.lr.is_finite()) {
            return Err(ModelError::InvalidConfig(format!(
                "learning rate {} must be positive and finite",
                self.lr
            )));
        }
        if !(0.0..1.0).contains(&self.val_fraction) {
            return Err(ModelError::InvalidConfig(format!(
                "validation fraction {} must be in [0, 1)",
                self.val_fraction
            )));
        }
        Ok(())
    }
}

/// Everything [`crate::train()`] needs.
///
/// Also the format of `lasesom-train --config FILE` (the `train` entry of a
/// checkpoint's `model.json` is one): a JSON object whose missing fields take
/// their defaults ([`TrainConfig::from_file`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    /// Which model.
    pub model: ModelKind,
    /// Marker features (ignored for clouds).
    pub features: FeatureKind,
    /// Fourier harmonics `N` (for `features = fourier`).
    pub harmonics: usize,
    /// Latent size; `None` takes the model default (PCA `auto:0.95`, marker AE 4,
    /// PointNet AE 64 — the last encoder width of the architecture).
    pub latent: Option<LatentSize>,
    /// Whiten PCA codes.
    pub whiten: bool,
    /// Training hyper-parameters (autoencoders).
    pub optim: OptimConfig,
    /// Marker AE architecture.
    pub marker_ae: MarkerAeConfig,
    /// PointNet AE architecture (its `n_points` is the FPS size).
    pub pointnet_ae: PointNetAeConfig,
    /// Resume from this checkpoint folder (autoencoders).
    pub resume: Option<PathBuf>,
    /// Fine-tune: start from the trained autoencoder in this folder, with its
    /// pose normaliser, features, input normaliser and weights, on new data
    /// (transfer learning). `model`, `features`, `latent` and the architecture
    /// must be that model's (`lasesom::fine_tune_config` reads them from it).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub init: Option<PathBuf>,
    /// With `init`: keep the encoder's weights (and its batch-norm statistics)
    /// fixed and train the decoder only.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub freeze_encoder: bool,
    /// Pose normalisation before the features; `None`: the default of the shape
    /// kind ([`TrainConfig::pose_for`]).
    #[serde(default)]
    pub pose: Option<PoseMode>,
    /// The capture frame's vertical for [`PoseMode::Ends`] (`None`: `+z`).
    #[serde(default)]
    pub pose_up: Option<[f64; 3]>,
    /// Whether the pose also removes each shape's length; `None`: the default of
    /// the shape kind ([`TrainConfig::scale_for`]).
    #[serde(default)]
    pub pose_scale: Option<ScaleMode>,
}

impl TrainConfig {
    /// The pose normalisation used for `kind` shapes: the configured one, else
    /// [`PoseMode::Ends`] for ordered markers and [`PoseMode::Translation`] for
    /// clouds. These defaults are what measured best (README, "Pose
    /// normalisation", and the demo's pose ablation): on the bundled bar set with
    /// per-sample rig poses, the end-marker frame gives the best kNN accuracy in the
    /// marker coordinates, in a 4-component PCA and in the marker AE's codes (Kabsch
    /// onto the mean turns every S until its linear part is gone, which mixes S
    /// pos. and neg. in the leading components); clouds have no point
    /// correspondences for a rotation.
    pub fn pose_for(&self, kind: lasesom_core::ShapeKind) -> PoseMode {
        self.pose.unwrap_or(match kind {
            lasesom_core::ShapeKind::Markers => PoseMode::Ends,
            lasesom_core::ShapeKind::Cloud => PoseMode::Translation,
        })
    }

    /// Whether the pose of `kind` shapes holds their length: the configured
    /// choice, else [`ScaleMode::Length`] for ordered markers with a pose and
    /// [`ScaleMode::None`] otherwise. Length is the default because it is what
    /// measured best on data made differently (README, "Pose normalisation", and
    /// the demo's pose ablation): trained on the bundled bar, a 4-component PCA
    /// classifies the development set `bar-dev` (bar length ±15 %) better with
    /// it, and on the bundled set, one bar length, it changes next to nothing.
    /// This default was chosen on the development set, never on the sealed one.
    pub fn scale_for(&self, kind: lasesom_core::ShapeKind) -> ScaleMode {
        self.pose_scale
            .unwrap_or(match (kind, self.pose_for(kind)) {
                (lasesom_core::ShapeKind::Markers, m) if m != PoseMode::None => ScaleMode::Length,
                _ => ScaleMode::None,
            })
    }
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            model: ModelKind::Pca,
            features: FeatureKind::Fourier,
            harmonics: 3,
            latent: None,
            whiten: false,
            optim: OptimConfig::default(),
            marker_ae: MarkerAeConfig::default(),
            pointnet_ae: PointNetAeConfig::default(),
            resume: None,
            init: None,
            freeze_encoder: false,
            pose: None,
            pose_up: None,
            pose_scale: None,
        }
    }
}

impl TrainConfig {
    /// Reads a configuration file (JSON, see [`TrainConfig`]) and checks its
    /// hyper-parameters.
    ///
    /// # Errors
    /// [`ModelError::Checkpoint`] naming the file when it cannot be read or is not
    /// a configuration (unknown keys are refused, so that a typo does not fall
    /// back to a default silently); [`ModelError::InvalidConfig`] for values out
    /// of range.
    pub fn from_file(path: &std::path::Path) -> Result<Self, ModelError> {
        let bytes = std::fs::read(path)
            .map_err(|e| ModelError::ckpt(path, format!("cannot read the configuration: {e}")))?;
        let cfg: Self = serde_json::from_slice(&bytes)
            .map_err(|e| ModelError::json(path, "not a training configuration", e))?;
        cfg.optim
            .validate()
            .map_err(|e| ModelError::InvalidConfig(format!("{}: {e}", path.display())))?;
        Ok(cfg)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn latent_size_parses_and_round_trips() {
        assert_eq!("4".parse::<LatentSize>().unwrap(), LatentSize::Fixed(4));
        assert_eq!(
            "auto:0.95".parse::<LatentSize>().unwrap(),
            LatentSize::Auto(0.95)
        );
        for bad in ["0", "-1", "auto:0", "auto:1.5", "auto:x", "four", ""] {
            assert!(bad.parse::<LatentSize>().is_err(), "{bad}");
        }
        let j = serde_json::to_string(&LatentSize::Auto(0.9)).unwrap();
        assert_eq!(j, "\"auto:0.9\"");
        assert_eq!(
            serde_json::from_str::<LatentSize>(&j).unwrap(),
            LatentSize::Auto(0.9)
        );
        assert_eq!(
            "pointnet-ae".parse::<ModelKind>().unwrap(),
            ModelKind::PointnetAe
        );
        assert!("svm".parse::<ModelKind>().is_err());
    }

    #[test]
    fn defaults_are_table_ii() {
        let m = MarkerAeConfig::default();
        let w: Vec<usize> = m
            .encoder
            .iter()
            .chain(&m.decoder_hidden)
            .map(|l| l.width)
            .collect();
        assert_eq!(w, vec![8, 4, 8]);
        let p = PointNetAeConfig::default();
        let w: Vec<usize> = p
            .point_layers
            .iter()
            .chain(&p.decoder_hidden)
            .map(|l| l.width)
            .collect();
        assert_eq!(w, vec![8, 32, 64, 256, 512]);
        assert_eq!(p.n_points * 3, 1536);
    }
}
