//! The one error type of this crate.

use lasesom_core::CoreError;

/// Everything that can go wrong in `lasesom-features`.
///
/// Messages name the argument (and, for batches, the shape index) and the problem.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FeatureError {
    /// A point set that must hold at least one point is empty.
    #[error("{what}: empty point set (need at least one point)")]
    Empty {
        /// Which argument.
        what: String,
    },
    /// Farthest-point sampling asked for more points than the cloud has.
    #[error(
        "farthest-point sampling: asked for {requested} points but the cloud has only {available}"
    )]
    TooManySamples {
        /// Points asked for.
        requested: usize,
        /// Points in the cloud.
        available: usize,
    },
    /// A start index outside the cloud.
    #[error(
        "farthest-point sampling: start index {start} is out of range for a cloud of {len} points"
    )]
    StartOutOfRange {
        /// The start index given.
        start: usize,
        /// Points in the cloud.
        len: usize,
    },
    /// A coordinate is NaN or infinite.
    #[error("{what}: non-finite coordinate at point {index} (axis {axis})")]
    NonFinite {
        /// Which argument.
        what: String,
        /// Index of the first offending point.
        index: usize,
        /// Axis (0 = x, 1 = y, 2 = z) of the offending coordinate.
        axis: usize,
    },
    /// Two arguments disagree in size ([`CoreError::Dim`]).
    #[error(transparent)]
    Core(#[from] CoreError),
    /// A curve of zero length cannot be parametrised by chord length.
    #[error("{what}: curve has zero chord length (all markers coincide)")]
    DegenerateCurve {
        /// Which curve (names the shape index in batches).
        what: String,
    },
    /// Too few markers for the requested operation.
    #[error("{what}: need at least {needed} markers, got {got}")]
    TooFewMarkers {
        /// The operation.
        what: String,
        /// Minimum number of markers.
        needed: usize,
        /// Markers given.
        got: usize,
    },
    /// Too few shapes for the requested operation.
    #[error("{what}: need at least {needed} shapes, got {got}")]
    TooFewShapes {
        /// The operation.
        what: String,
        /// Minimum number of shapes.
        needed: usize,
        /// Shapes given.
        got: usize,
    },
    /// An invalid configuration value.
    #[error("invalid configuration: {0}")]
    InvalidConfig(String),
    /// The numerical solver failed (e.g. SVD did not converge).
    #[error("numerical failure: {0}")]
    Numerical(String),
}

/// Result alias of this crate.
pub type Result<T> = std::result::Result<T, FeatureError>;

/// Checks that every coordinate is finite; names `what` and the first bad point.
pub(crate) fn check_finite(what: &str, points: &[[f64; 3]]) -> Result<()> {
    for (i, p) in points.iter().enumerate() {
        for (axis, v) in p.iter().enumerate() {
            if !v.is_finite() {
                return Err(FeatureError::NonFinite {
                    what: what.to_string(),
                    index: i,
                    axis,
                });
            }
        }
    }
    Ok(())
}

/// Checks non-empty and finite.
pub(crate) fn check_cloud(what: &str, points: &[[f64; 3]]) -> Result<()> {
    if points.is_empty() {
        return Err(FeatureError::Empty {
            what: what.to_string(),
        });
    }
    check_finite(what, points)
}
