//! The error type of this crate.

use lasesom_core::CoreError;

/// Everything that can go wrong in `lasesom-geometry`: bad input, never a panic.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum GeometryError {
    /// A batch, a curve or an endpoint has the wrong width or length
    /// ([`CoreError::Dim`]).
    #[error(transparent)]
    Core(#[from] CoreError),
    /// A curve needs at least two points, a geodesic at least one free point, etc.
    #[error("too few {what}: need at least {min}, got {got}")]
    TooFew {
        /// What was counted.
        what: String,
        /// Minimum accepted.
        min: usize,
        /// Actual count.
        got: usize,
    },
    /// An input value is NaN or infinite.
    #[error("non-finite value in {what}")]
    NonFinite {
        /// Which input.
        what: String,
    },
    /// The decoder returned NaN or infinity at the initial curve.
    #[error("the decoder returned a non-finite value at the {what}")]
    DecoderNonFinite {
        /// Where it was evaluated.
        what: String,
    },
    /// An initial path does not start/end at the requested endpoints.
    #[error("initial path {which} point {got:?} differs from the requested endpoint {expected:?}")]
    EndpointMismatch {
        /// "first" or "last".
        which: String,
        /// The requested endpoint.
        expected: Vec<f64>,
        /// The path's point.
        got: Vec<f64>,
    },
    /// A configuration value is out of range.
    #[error("invalid configuration: {0}")]
    Config(String),
}
