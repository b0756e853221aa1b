//! The error type of this crate.

use std::path::PathBuf;

/// Everything that can go wrong while fitting, training, saving or loading a model.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// A configuration value is out of range or inconsistent.
    #[error("invalid configuration: {0}")]
    InvalidConfig(String),
    /// The data cannot be used (too few samples, non-finite values, wrong kind …).
    #[error("invalid data: {0}")]
    InvalidData(String),
    /// Two sizes disagree.
    #[error("dimension mismatch: {what}: expected {expected}, got {got}")]
    Dimension {
        /// What was checked.
        what: String,
        /// Expected size.
        expected: usize,
        /// Actual size.
        got: usize,
    },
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
    /// The training loss became NaN or infinite.
    #[error("training diverged: the {} is {value} at epoch {epoch}, {}; lower the learning rate (--lr) or check the data for extreme values",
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
    #[error("training diverged: the weights are not finite after epoch {epoch} ({detail}); lower the learning rate (--lr)")]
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
    Features(String),
}

impl ModelError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io {
            path: path.into(),
            source,
        }
    }

    pub(crate) fn ckpt(path: impl Into<PathBuf>, msg: impl Into<String>) -> Self {
        Self::Checkpoint {
            path: path.into(),
            msg: msg.into(),
        }
    }
}
