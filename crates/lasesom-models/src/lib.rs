//! Latent models of lasesom (paper: *Dimensionality Transformation*, Table II):
//! feature vectors of shapes ↔ low-dimensional codes.
//!
//! * [`Pca`]: covariance eigen-decomposition (blocked parallel `XᵀX`, full or
//!   subspace-iteration eigen-solver), transform / inverse, explained-variance
//!   ratios, `k` fixed or by a variance threshold ([`LatentSize`]).
//! * [`nets::MarkerAe`] and [`nets::PointNetAe`]: the two autoencoders of Table II
//!   in burn (defaults exactly as in the paper, every width, activation and batch
//!   norm configurable: [`MarkerAeConfig`], [`PointNetAeConfig`]); the PointNet's
//!   shared per-point layers are `Linear` on `[B·N, C]` (the same maths as 1×1
//!   Conv1d), its Chamfer loss back-propagates through nearest pairs found outside
//!   the graph ([`chamfer`]).
//! * [`train()`]: features (markers, Fourier coefficients, FPS clouds) → normalise
//!   → fit/train (Adam, seeded split, per-epoch log, progress callback, stop flag,
//!   exact resume) → a checkpoint folder ([`checkpoint`]).
//! * [`LatentModel`]: a loaded checkpoint, implementing [`lasesom_core::Encoder`]
//!   (shapes → codes) and [`lasesom_core::Decoder`] (codes → shapes in metres with
//!   closed-form pullbacks and Jacobians through [`lasesom_nn::Mlp`] by default,
//!   or burn autodiff on the trained module with [`Engine::Burn`]:
//!   [`burn_engine`]).
//!
//! # Example
//! ```
//! use std::sync::atomic::AtomicBool;
//! use lasesom_core::{Decoder, Encoder, Shape, ShapeKind};
//! use lasesom_data::Dataset;
//! use lasesom_models::{train, FeatureKind, LatentModel, LatentSize, ModelKind, TrainConfig};
//!
//! // 200 bars of 8 markers bent by two parameters
//! let shapes: Vec<Shape> = (0..200)
//!     .map(|i| {
//!         let (a, b) = ((i % 20) as f64 * 0.01, (i / 20) as f64 * 0.005);
//!         (0..8).map(|j| {
//!             let t = j as f64 / 7.0;
//!             [0.5 * t, b * (6.3 * t).sin(), a * (3.14 * t).sin()]
//!         }).collect()
//!     })
//!     .collect();
//! let data = Dataset::from_shapes(ShapeKind::Markers, shapes);
//! let cfg = TrainConfig {
//!     model: ModelKind::Pca,
//!     features: FeatureKind::Fourier,
//!     harmonics: 3,
//!     latent: Some(LatentSize::Auto(0.95)),
//!     ..TrainConfig::default()
//! };
//! let out = tempfile::tempdir()?;
//! let report = train(&cfg, &data, out.path(), &mut |_| {}, &AtomicBool::new(false))?;
//! assert!(report.explained_variance_ratio_sum.unwrap() >= 0.95);
//!
//! let model = LatentModel::load(out.path())?;
//! let z = model.encode(&data.shapes[..2])?; // 2 × k codes
//! let x = model.decode(&z);                  // 2 × 24, metres
//! assert_eq!(x.cols, 24);
//! let err = (x.get(0, 2) - data.shapes[0][0][2]).abs();
//! assert!(err < 0.01, "{err}");
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![warn(missing_docs)]

pub mod burn_engine;
pub mod chamfer;
pub mod checkpoint;
pub mod config;
pub mod epochs;
mod error;
pub mod features;
pub mod guard;
mod model;
pub mod nets;
pub mod pca;
mod train;

pub use burn_engine::{default_engine, set_default_engine, BurnDecoder, Engine};
pub use config::{
    Activation, FeatureKind, LatentSize, LayerSpec, MarkerAeConfig, ModelKind, OptimConfig,
    PointNetAeConfig, PoseMode, ScaleMode, TrainConfig,
};
pub use epochs::{EpochLog, Progress};
pub use error::ModelError;
pub use features::FeatureSpec;
pub use guard::{CodeCheck, InputStats};
pub use model::{Architecture, LatentModel, ModelMeta, FORMAT};
pub use pca::{Pca, PcaConfig};
pub use train::{train, Reconstruction, TrainReport};
