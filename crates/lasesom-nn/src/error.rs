//! The crate's error type.

use std::path::PathBuf;

use lasesom_core::CoreError;

/// Everything that can go wrong when building, loading or calling a network.
#[derive(Debug, thiserror::Error)]
pub enum NnError {
    /// A layer's parameters are inconsistent (sizes, non-finite values, eps ≤ 0, …).
    #[error("{at}: {what}")]
    Layer {
        /// Which layer, e.g. `layer 3 (BatchNorm)` or `Linear layer`.
        at: String,
        /// What is wrong with it.
        what: String,
    },
    /// The network as a whole is inconsistent (zero input width, output width not as declared, …).
    #[error("MLP: {0}")]
    Network(String),
    /// The output (or input) affine map of a decoder/encoder does not fit the network.
    #[error("{which} affine map: {what}")]
    Affine {
        /// `output` or `input`.
        which: &'static str,
        /// What is wrong with it.
        what: String,
    },
    /// A batch has the wrong number of columns (or a cloud no points):
    /// [`CoreError::Dim`].
    #[error(transparent)]
    Core(#[from] CoreError),
    /// A shape handed to an encoder has the wrong number of points.
    #[error(
        "{} {index} has {got} {}, the {} expects {expected}",
        if *cloud { "cloud" } else { "shape" },
        if *cloud { "points" } else { "markers" },
        if *cloud { "PointNet encoder" } else { "encoder" }
    )]
    ShapePoints {
        /// Index of the shape in the batch.
        index: usize,
        /// Points it has.
        got: usize,
        /// Points the encoder takes.
        expected: usize,
        /// An unordered cloud (PointNet) rather than ordered markers.
        cloud: bool,
    },
    /// The weight file could not be opened or read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The weight archive could not be read (the error of `lasesom-data`'s reader).
    #[error("{}: {source}", path.display())]
    Archive {
        /// The file.
        path: PathBuf,
        /// The cause (boxed: the reader's error is large, this enum stays small).
        #[source]
        source: Box<lasesom_data::DataError>,
    },
    /// The weight file was read but its content does not fit (missing key, wrong shape or dtype).
    #[error("{}: {what}", path.display())]
    Weights {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        what: String,
    },
}
