//! The error type of this crate.

use std::path::{Path, PathBuf};

use lasesom_core::CoreError;
use lasesom_data::DataError;
use lasesom_features::FeatureError;
use lasesom_nn::NnError;

/// Everything that can go wrong while fitting, training, saving or loading a model.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// A configuration value is out of range or inconsistent.
    #[error("invalid configuration: {0}")]
    InvalidConfig(String),
    /// The data cannot be used (too few samples, non-finite values, wrong kind …).
    #[error("invalid data: {0}")]
    InvalidData(String),
    /// Two sizes disagree ([`CoreError::Dim`]).
    #[error(transparent)]
    Core(#[from] CoreError),
    /// Reading or writing a file failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A checkpoint file is missing, malformed or does not fit the model.
    #[error("checkpoint {}: {msg}", path.display())]
    Checkpoint {
        /// The offending file.
        path: PathBuf,
        /// What is wrong with it.
        msg: String,
    },
    /// A JSON checkpoint file could not be parsed or serialised.
    #[error("checkpoint {}: {what}: {source}", path.display())]
    Json {
        /// The file.
        path: PathBuf,
        /// What was read or written.
        what: &'static str,
        /// The cause.
        #[source]
        source: serde_json::Error,
    },
    /// burn could not write or read a weight or optimiser record.
    #[error("checkpoint {}: {what}: {source}", path.display())]
    Record {
        /// The file.
        path: PathBuf,
        /// What was read or written.
        what: &'static str,
        /// burn's error.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// A checkpoint file could not be read or written (the error of `lasesom-data`).
    #[error("checkpoint {}: {source}", path.display())]
    CheckpointData {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: DataError,
    },
    /// The training loss became NaN or infinite.
    #[error("training diverged: the {} is {value} at epoch {epoch}, {}",
        if batch.is_some() { "loss" } else { "validation loss" },
        match batch { Some(b) => format!("batch {b} of {batches}"), None => format!("after its {batches} batches") })]
    Diverged {
        /// 1-based epoch.
        epoch: usize,
        /// 1-based batch within the epoch; `None` for the validation loss at the
        /// end of the epoch.
        batch: Option<usize>,
        /// Batches per epoch.
        batches: usize,
        /// The non-finite loss value.
        value: f64,
    },
    /// Training ran, but the weights (or batch-norm statistics) became NaN or
    /// infinite: the loss can stay finite behind saturated sigmoids.
    #[error("training diverged: the weights are not finite after epoch {epoch} ({detail})")]
    WeightsDiverged {
        /// 1-based epoch after which the weights were checked.
        epoch: usize,
        /// The first offending layer or statistic.
        detail: String,
    },
    /// An input shape outside the model's training range (units guard).
    #[error("{0}")]
    OutOfRange(String),
    /// Feature extraction failed.
    #[error("features: {0}")]
    Features(#[from] FeatureError),
    /// A named step on features failed (a loss or an error measure).
    #[error("features: {step}: {source}")]
    FeatureStep {
        /// The step.
        step: &'static str,
        /// The cause.
        #[source]
        source: FeatureError,
    },
    /// The pose normaliser could not bring a shape into the model frame.
    #[error("invalid data: pose normalisation: {0}")]
    Pose(#[source] FeatureError),
    /// The pose normaliser could not be fitted on a data set.
    #[error("{}", pose_fit_message(dir, source))]
    PoseFit {
        /// The data set.
        dir: PathBuf,
        /// The cause.
        #[source]
        source: FeatureError,
    },
    /// The inference network (`lasesom-nn`) could not be built from the model's
    /// parts; `what` names the part.
    #[error("invalid data: {what}: {source}")]
    Network {
        /// The part (`PCA decoder`, `marker encoder`, `exporting weights`, …).
        what: &'static str,
        /// The cause.
        #[source]
        source: NnError,
    },
}

/// A settings problem of the pose (`FeatureError::InvalidConfig`) is a
/// configuration error of the run; anything else is a problem of the data.
fn pose_fit_message(dir: &Path, e: &FeatureError) -> String {
    match e {
        FeatureError::InvalidConfig(m) => {
            format!("invalid configuration: {}: {m}", dir.display())
        }
        e => format!("invalid data: {}: pose normalisation: {e}", dir.display()),
    }
}

impl ModelError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io {
            path: path.into(),
            source,
        }
    }

    pub(crate) fn json(
        path: impl Into<PathBuf>,
        what: &'static str,
        source: serde_json::Error,
    ) -> Self {
        Self::Json {
            path: path.into(),
            what,
            source,
        }
    }

    pub(crate) fn record<E: std::error::Error + Send + Sync + 'static>(
        path: impl Into<PathBuf>,
        what: &'static str,
        source: E,
    ) -> Self {
        Self::Record {
            path: path.into(),
            what,
            source: Box::new(source),
        }
    }

    pub(crate) fn data(path: impl Into<PathBuf>, source: DataError) -> Self {
        Self::CheckpointData {
            path: path.into(),
            source,
        }
    }

    /// `what` of the inference network failed to build.
    pub(crate) fn network(what: &'static str) -> impl Fn(NnError) -> Self {
        move |source| Self::Network { what, source }
    }

    pub(crate) fn ckpt(path: impl Into<PathBuf>, msg: impl Into<String>) -> Self {
        Self::Checkpoint {
            path: path.into(),
            msg: msg.into(),
        }
    }
}
