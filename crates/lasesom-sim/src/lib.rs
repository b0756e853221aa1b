//! Physically based data for lasesom (work in progress).
#![allow(missing_docs)]
pub mod banded;
pub mod bar;
pub mod geom;
pub mod jet;
pub mod newton;
pub mod rod;
pub mod trajectory;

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
    /// Re-drawn: self-penetration.
    pub redrawn_self_contact: u64,
    /// Re-drawn: length drift above 1 % (bar only).
    pub redrawn_length: u64,
    /// Chains restarted from the rest state after too many redraws in a row.
    pub chain_restarts: u64,
    /// Newton iterations in total.
    pub newton_iterations: u64,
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
            redrawn_self_contact: 0,
            redrawn_length: 0,
            chain_restarts: 0,
            newton_iterations: 0,
            max_residual: 0.0,
            min_clearance: f64::INFINITY,
            max_length_error: 0.0,
            elapsed_s: 0.0,
        }
    }

    /// All re-drawn samples.
    pub fn redrawn_total(&self) -> u64 {
        self.redrawn_not_converged + self.redrawn_unstable + self.redrawn_wrong_mode + self.redrawn_self_contact + self.redrawn_length
    }

    /// Adds another report's counts and worst values.
    pub fn merge(&mut self, o: &GenerationReport) {
        self.samples += o.samples;
        self.attempts += o.attempts;
        self.redrawn_not_converged += o.redrawn_not_converged;
        self.redrawn_unstable += o.redrawn_unstable;
        self.redrawn_wrong_mode += o.redrawn_wrong_mode;
        self.redrawn_self_contact += o.redrawn_self_contact;
        self.redrawn_length += o.redrawn_length;
        self.chain_restarts += o.chain_restarts;
        self.newton_iterations += o.newton_iterations;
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
