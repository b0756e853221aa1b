//! Physically based data for lasesom: an elastic foam bar held by two grippers and
//! tracked by motion-capture markers, its continuous manipulation at 30 FPS, and a
//! foam sheet seen by a depth camera (the paper's Table I data, which is not public).
//!
//! * [`rod`] — a discretised geometrically exact rod (positions + one quaternion
//!   frame per edge: stretching, shearing, bending, twisting), gravity, clamped ends.
//!   Equilibria by [`newton::minimize`]: damped Newton on a banded Hessian (exact
//!   second derivatives from [`jet`]s), Levenberg–Marquardt shifts where it is
//!   indefinite, Armijo backtracking, so the energy never rises; the residual force
//!   and stability (positive definite Hessian) are reported.
//! * [`bar`] — gripper states (incl. lateral/vertical offset and yaw of one
//!   gripper) and the seven bar classes ([`bar::BAR_CLASSES`]),
//!   [`bar::generate_bar`]: per class, continuation chains inside the class's gripper
//!   box, the boxes overlapping across the class borders; every sample checked
//!   (residual, stability, self-contact, length within 1 %), else re-drawn and
//!   counted in a [`GenerationReport`]; labelled by its gripper state and kept even
//!   where its shape is ambiguous (counted). Markers sit on the bar's surface.
//! * [`trajectory`] — [`trajectory::generate_trajectories`]: keyframed episodes through
//!   several classes at 30 FPS, labelled by the gripper state.
//! * [`sheet`] + [`camera`] — a mass-spring sheet with isometric quadratic bending,
//!   nine classes ([`sheet::SHEET_CLASSES`]) and a ray-cast depth camera:
//!   [`sheet::generate_sheet`].
//! * [`export`] — conversion to [`lasesom_data::Dataset`] for saving.
//!
//! Everything random is seeded per chain / episode from `(seed, index)`, so results
//! are identical for any number of rayon threads.
//!
//! # Example
//! ```
//! use lasesom_sim::bar::{generate_bar, BarConfig, BAR_CLASSES};
//!
//! // two samples of each of the seven classes
//! let cfg = BarConfig { counts: vec![2; 7], samples_per_chain: 2, ..BarConfig::default() };
//! let set = generate_bar(&cfg, &|_| {}).unwrap();
//! assert_eq!(set.shapes.len(), 14);
//! assert_eq!(set.shapes[0].len(), 8); // 8 markers
//! assert_eq!(set.chain_class[13], 6); // drawn from the Helix Neg. box
//! assert_eq!(set.groups[13], 6); // its chain (two samples per chain)
//! // labelled by the gripper state, which may lie across the box's class border
//! let label = lasesom_sim::bar::classify_grip(&set.grip[13], &cfg.thresholds);
//! assert_eq!(set.labels[13], label);
//! assert!(set.report.max_residual < cfg.newton.tol);
//! let ds = set.to_dataset(None); // lasesom_data::Dataset, ready to save
//! assert_eq!(ds.shapes.len(), 14);
//! ```
#![warn(missing_docs)]
// `!(x > 0.0)` is deliberate: it also rejects NaN. Index loops are clearer in the
// banded and mesh kernels.
#![allow(clippy::neg_cmp_op_on_partial_ord, clippy::needless_range_loop)]
pub mod banded;
pub mod bar;
pub mod camera;
pub mod export;
pub mod geom;
pub mod jet;
pub mod newton;
pub mod rod;
pub mod sheet;
pub mod trajectory;
mod walk;

pub use bar::{generate_bar, BarConfig, BarSet, BAR_CLASSES, BAR_DEFAULT_COUNTS};
pub use camera::CameraConfig;
pub use sheet::{generate_sheet, SheetConfig, SheetSet, SHEET_CLASSES};
pub use trajectory::{generate_trajectories, TrajectoryConfig, TrajectorySet};

use serde::{Deserialize, Serialize};

/// Errors of the simulators.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SimError {
    /// A setting is out of range.
    #[error("invalid simulation config: {0}")]
    Config(String),
    /// The generator could not produce valid samples.
    #[error("generation failed: {0}")]
    Generation(String),
}

/// What a generator did: accepted samples, re-drawn ones by reason, and the
/// worst values of the physical checks over the accepted samples.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GenerationReport {
    /// Accepted samples (frames).
    pub samples: u64,
    /// Draws tried (accepted + re-drawn).
    pub attempts: u64,
    /// Re-drawn: residual force above tolerance.
    pub redrawn_not_converged: u64,
    /// Re-drawn: unstable equilibrium (indefinite Hessian).
    pub redrawn_unstable: u64,
    /// Re-drawn: the shape left its class's mode (snapped through, buckled the wrong way).
    pub redrawn_wrong_mode: u64,
    /// Kept, but the shape does not show the mode of its gripper-state label
    /// (transitional or ambiguous: snapped through, buckled the other way, near a
    /// class border).
    #[serde(default)]
    pub ambiguous: u64,
    /// Re-drawn: self-penetration.
    pub redrawn_self_contact: u64,
    /// Re-drawn: length drift above 1 % (bar only).
    pub redrawn_length: u64,
    /// Chains restarted from the rest state after too many redraws in a row.
    pub chain_restarts: u64,
    /// Newton iterations in total.
    pub newton_iterations: u64,
    /// Extra depth-camera shots taken to bring a cloud into the point range
    /// (sheet only; see `camera::capture`).
    #[serde(default)]
    pub camera_reframes: u64,
    /// Largest residual force of an accepted sample (N).
    pub max_residual: f64,
    /// Smallest self-distance of an accepted sample, in units of the thickness.
    pub min_clearance: f64,
    /// Largest relative length error of an accepted sample (bar only).
    pub max_length_error: f64,
    /// Wall time (s).
    pub elapsed_s: f64,
}

impl GenerationReport {
    /// An empty report.
    pub fn new() -> Self {
        Self {
            samples: 0,
            attempts: 0,
            redrawn_not_converged: 0,
            redrawn_unstable: 0,
            redrawn_wrong_mode: 0,
            ambiguous: 0,
            redrawn_self_contact: 0,
            redrawn_length: 0,
            chain_restarts: 0,
            newton_iterations: 0,
            camera_reframes: 0,
            max_residual: 0.0,
            min_clearance: f64::INFINITY,
            max_length_error: 0.0,
            elapsed_s: 0.0,
        }
    }

    /// All re-drawn samples.
    pub fn redrawn_total(&self) -> u64 {
        self.redrawn_not_converged
            + self.redrawn_unstable
            + self.redrawn_wrong_mode
            + self.redrawn_self_contact
            + self.redrawn_length
    }

    /// Adds another report's counts and worst values.
    pub fn merge(&mut self, o: &GenerationReport) {
        self.samples += o.samples;
        self.attempts += o.attempts;
        self.redrawn_not_converged += o.redrawn_not_converged;
        self.redrawn_unstable += o.redrawn_unstable;
        self.redrawn_wrong_mode += o.redrawn_wrong_mode;
        self.ambiguous += o.ambiguous;
        self.redrawn_self_contact += o.redrawn_self_contact;
        self.redrawn_length += o.redrawn_length;
        self.chain_restarts += o.chain_restarts;
        self.newton_iterations += o.newton_iterations;
        self.camera_reframes += o.camera_reframes;
        self.max_residual = self.max_residual.max(o.max_residual);
        self.min_clearance = self.min_clearance.min(o.min_clearance);
        self.max_length_error = self.max_length_error.max(o.max_length_error);
    }
}

impl Default for GenerationReport {
    fn default() -> Self {
        Self::new()
    }
}

/// A seed derived from a base seed and a path of indices (SplitMix64 mixing), so
/// that every chain or frame has its own stream independent of scheduling.
pub fn seed_for(seed: u64, path: &[u64]) -> u64 {
    let mut z = seed ^ 0x9E37_79B9_7F4A_7C15;
    let mix = |mut x: u64| {
        x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        x ^ (x >> 31)
    };
    z = mix(z);
    for &p in path {
        z = mix(z ^ p.wrapping_add(0x9E37_79B9_7F4A_7C15));
    }
    z
}
