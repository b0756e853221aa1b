//! The crate's error type.

use lasesom_core::CoreError;
use lasesom_geometry::GeometryError;

/// Everything that can go wrong in `lasesom-planning`.
///
/// Messages name the offending argument and the problem, so that a binary can
/// show them as they are (adding the file name it read the input from).
#[derive(Debug, thiserror::Error)]
pub enum PlanningError {
    /// Two inputs disagree in size ([`CoreError::Dim`]).
    #[error(transparent)]
    Core(#[from] CoreError),
    /// An input is empty where at least one element is needed.
    #[error("empty input: {0}")]
    Empty(String),
    /// An input holds NaN or infinity.
    #[error("non-finite value (NaN or infinity) in {0}")]
    NonFinite(String),
    /// An index points past the end of what it indexes.
    #[error("index {index} out of range for {what} with {len} entries")]
    Index {
        /// What was indexed.
        what: String,
        /// The index.
        index: usize,
        /// Number of entries.
        len: usize,
    },
    /// A parameter is outside its valid range.
    #[error("invalid parameter `{name}`: {problem}")]
    Param {
        /// Parameter name.
        name: String,
        /// What is wrong with it.
        problem: String,
    },
    /// Start and target lie in different connected components of the kNN graph.
    #[error(
        "start node {start} and target node {target} are not connected in the k={k} kNN graph \
         ({components} connected components){}",
        match connecting_k {
            Some(c) => format!("; k={c} connects them"),
            None => format!("; no k <= {max_k} connects them (the codes form separate clusters)"),
        }
    )]
    Disconnected {
        /// Start node.
        start: usize,
        /// Target node.
        target: usize,
        /// The graph's k.
        k: usize,
        /// Number of connected components of the graph.
        components: usize,
        /// The smallest k (≤ `max_k`) whose graph connects start and target.
        connecting_k: Option<usize>,
        /// Largest k that was tried.
        max_k: usize,
    },
    /// Stratified cross-validation cannot be formed.
    #[error("cross-validation: {0}")]
    CrossValidation(String),
    /// The geodesic optimiser (or a curve measure) rejected its input.
    #[error("geodesic optimiser: {0}")]
    Geometry(#[from] GeometryError),
}

/// Shorthand for `Result<T, PlanningError>`.
pub type Result<T> = std::result::Result<T, PlanningError>;

pub(crate) fn check_finite(what: &str, v: &[f64]) -> Result<()> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(PlanningError::NonFinite(what.to_string()))
    }
}

pub(crate) fn param(name: &str, problem: impl Into<String>) -> PlanningError {
    PlanningError::Param {
        name: name.to_string(),
        problem: problem.into(),
    }
}
