//! Shape features of LaSeSOM (paper, Methods: *Shape Feature*, Eq. 2 and 3).
//!
//! * [`arclength`]: cumulative chord-length parametrisation of ordered markers;
//! * [`fourier`]: the 3-D Fourier descriptor of Eq. 2 (fit, evaluate, reconstruct,
//!   batch fits), with an open bar made periodic by traversing it forth and back;
//! * [`r2`]: R² of the descriptor per shape and per class as a function of `N`, at the
//!   markers, leave-one-marker-out and on dense reference curves;
//! * [`fps`]: exact farthest-point sampling (oracle loop and a fast kd-tree variant
//!   returning the same indices), in `f32` or `f64` arithmetic;
//! * [`chamfer`](mod@chamfer): the Chamfer distance of Eq. 3 (sum or mean), brute force or kd-trees,
//!   with nearest-neighbour indices both ways, single pairs and batches;
//! * [`missing`]: missing markers (NaN), their least-squares Fourier fill and its
//!   polish by a local PPCA shape prior learnt from reference shapes;
//! * [`normalize`]: min-max normaliser to `[0, 1]` for the sigmoid decoders;
//! * [`pose`]: pose normalisation (centroid, Kabsch onto the Procrustes mean or
//!   the end-marker frame, optionally the bar's length) and pose interpolation
//!   (linear translation and scale, slerp rotation).
//!
//! All errors are [`FeatureError`].
//!
//! # Example
//! ```
//! use lasesom_features::{chamfer, farthest_point_sampling, ChamferOptions, FourierConfig, MinMaxNormalizer};
//! use lasesom_core::Shape;
//!
//! // an arched bar of 8 markers
//! let bar: Shape = (0..8)
//!     .map(|j| {
//!         let t = j as f64 / 7.0;
//!         [t, 0.0, 0.2 * (std::f64::consts::PI * t).sin()]
//!     })
//!     .collect();
//! let cfg = FourierConfig::new(3); // chord length, forth-and-back, N = 3
//! let fit = cfg.fit(&bar)?;
//! assert_eq!(fit.coeffs.len(), 3 * 4); // x, y, z blocks of [a0, a1, a2, a3]
//! let ends = (fit.evaluate(0.0), fit.evaluate(1.0));
//! assert!((ends.0[0] - 0.0).abs() < 0.02 && (ends.1[0] - 1.0).abs() < 0.02);
//!
//! // batch fit -> feature matrix -> [0, 1] for a sigmoid decoder
//! let batch = cfg.fit_batch(&[bar.clone(), bar.iter().map(|p| [p[0], p[2], 0.0]).collect()])?;
//! let norm = MinMaxNormalizer::fit(&batch.coeffs)?;
//! let x01 = norm.transform(&batch.coeffs)?;
//! assert!(x01.data.iter().all(|v| (0.0..=1.0).contains(v)));
//!
//! // farthest-point sampling and Chamfer distance
//! let idx = farthest_point_sampling::<f32>(&bar, 3, 0)?;
//! assert_eq!(&idx[..2], &[0, 7]); // then a middle marker
//! let r = chamfer(&bar, &bar, ChamferOptions::default())?;
//! assert_eq!(r.value, 0.0);
//! # Ok::<(), lasesom_features::FeatureError>(())
//! ```

#![warn(missing_docs)]

pub mod arclength;
pub mod chamfer;
mod error;
pub mod fourier;
pub mod fps;
mod lstsq;
pub mod missing;
pub mod normalize;
pub mod pose;
pub mod r2;

pub use chamfer::{
    chamfer, chamfer_batch, ChamferMethod, ChamferOptions, ChamferResult, Reduction,
};
pub use error::{FeatureError, Result};
pub use fourier::{
    BatchParams, FourierBatch, FourierConfig, FourierFit, Parametrisation, Periodisation,
};
pub use fps::{farthest_point_sampling, farthest_point_sampling_naive, FpsFloat, FpsTree};
pub use missing::{missing_markers, FillEstimate, Filled, MarkerFill, References};
pub use normalize::MinMaxNormalizer;
pub use pose::{centroid, kabsch, polyline_length, Pose, PoseMode, PoseNormalizer, ScaleMode};
pub use r2::{r2_curves, r2_per_shape, r2_score, R2Curve, ShapeR2};
