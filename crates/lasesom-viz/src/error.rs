//! The error type of this crate.

use std::path::PathBuf;

/// Everything that can go wrong while drawing a figure.
///
/// Every variant names the output file, so that a failing figure in a long run
/// is easy to find.
#[derive(Debug, thiserror::Error)]
pub enum VizError {
    /// The data handed to a figure function is unusable (empty, mismatched
    /// lengths, non-finite values, labels out of range, …). Nothing was written.
    #[error("figure {path}: invalid input: {reason}")]
    InvalidInput {
        /// The figure that was requested.
        path: PathBuf,
        /// What is wrong with the data.
        reason: String,
    },
    /// The output path does not end in `.png` or `.svg`.
    #[error("figure {path}: unsupported output format (expected a .png or .svg file name)")]
    UnsupportedFormat {
        /// The figure that was requested.
        path: PathBuf,
    },
    /// The output path cannot be written: its folder is missing, or it is a folder itself.
    #[error("figure {path}: bad output path: {reason}")]
    BadPath {
        /// The figure that was requested.
        path: PathBuf,
        /// Why it cannot be written.
        reason: String,
    },
    /// Writing or renaming the file failed (the atomic write of lasesom-data;
    /// the target is left as it was).
    #[error("figure {path}: could not be written: {source}")]
    Write {
        /// The figure that was requested.
        path: PathBuf,
        /// The error of [`lasesom_data::write_atomic`].
        #[source]
        source: lasesom_data::DataError,
    },
    /// The drawing library or the PNG encoder reported an error.
    #[error("figure {path}: drawing failed: {message}")]
    Draw {
        /// The figure that was requested.
        path: PathBuf,
        /// The message of the drawing backend.
        message: String,
    },
    /// The bundled font could not be registered (should never happen).
    #[error("figure {path}: the bundled DejaVu Sans font could not be loaded")]
    Font {
        /// The figure that was requested.
        path: PathBuf,
    },
}
