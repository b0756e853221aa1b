//! Latent models of lasesom (paper: *Dimensionality Transformation*, Table II).
#![warn(missing_docs)]

mod api;
pub mod chamfer;
pub mod checkpoint;
pub mod config;
mod error;
pub mod features;
mod model;
pub mod nets;
pub mod pca;
pub mod train;

pub use api::{train, Reconstruction, TrainReport};
pub use config::{Activation, FeatureKind, LatentSize, LayerSpec, MarkerAeConfig, ModelKind, OptimConfig, PointNetAeConfig, TrainConfig};
pub use error::ModelError;
pub use features::FeatureSpec;
pub use model::{Architecture, LatentModel, ModelMeta, FORMAT};
pub use pca::{Pca, PcaConfig};
pub use train::{EpochLog, Progress};
