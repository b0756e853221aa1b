//! The error type of this crate.

use std::fmt::Write as _;
use std::path::PathBuf;

/// Formats a shape as numpy prints it: `(3,)`, `(2, 3)`, `()`.
pub(crate) fn fmt_shape(shape: &[usize]) -> String {
    match shape {
        [] => "()".to_string(),
        [n] => format!("({n},)"),
        _ => {
            let mut s = String::from("(");
            for (i, d) in shape.iter().enumerate() {
                if i > 0 {
                    s.push_str(", ");
                }
                let _ = write!(s, "{d}");
            }
            s.push(')');
            s
        }
    }
}

/// Formats a multi-index as `[i, j, k]`.
pub(crate) fn fmt_index(index: &[usize]) -> String {
    let parts: Vec<String> = index.iter().map(usize::to_string).collect();
    format!("[{}]", parts.join(", "))
}

/// Everything that can go wrong reading, validating or writing data.
///
/// Every variant carries the path of the file (or folder) concerned, and its
/// message names that path first, then the problem, so that a user can fix the
/// file without reading code. An array inside an `.npz` archive is named
/// `archive.npz:member.npy`.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// An operating-system error while reading or writing.
    #[error("{}: cannot {action}: {source}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// What was attempted ("read", "write", "create folder", ...).
        action: &'static str,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The path does not exist.
    #[error("{}: does not exist", path.display())]
    NotFound {
        /// The missing path.
        path: PathBuf,
    },
    /// A folder was expected, a file was found.
    #[error("{}: is a file, expected a folder", path.display())]
    NotADirectory {
        /// The path.
        path: PathBuf,
    },
    /// A file was expected, a folder (or something else) was found.
    #[error("{}: is a folder, expected a file", path.display())]
    NotAFile {
        /// The path.
        path: PathBuf,
    },
    /// The file has zero bytes.
    #[error("{}: file is empty (0 bytes)", path.display())]
    EmptyFile {
        /// The file.
        path: PathBuf,
    },
    /// The file does not start with the `.npy` magic `\x93NUMPY`.
    #[error("{}: not a .npy file (wrong magic bytes: expected \\x93NUMPY, found {found})", path.display())]
    BadMagic {
        /// The file.
        path: PathBuf,
        /// The first bytes found, escaped.
        found: String,
    },
    /// The `.npy` header is malformed.
    #[error("{}: broken .npy header: {reason}", path.display())]
    BadHeader {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// The element type is not one this reader accepts.
    #[error("{}: unsupported dtype '{dtype}' ({meaning}); expected {expected}", path.display())]
    UnsupportedDtype {
        /// The file.
        path: PathBuf,
        /// The numpy type string, e.g. `<i4`, `|b1`, `<c16`.
        dtype: String,
        /// What that type is, in words ("int32", "bool", "complex128").
        meaning: String,
        /// What was expected.
        expected: &'static str,
    },
    /// The file holds fewer bytes than its header announces.
    #[error("{}: truncated data: header announces shape {} of {dtype} = {expected} bytes, but only {found} bytes follow the header", path.display(), fmt_shape(shape))]
    Truncated {
        /// The file.
        path: PathBuf,
        /// Announced shape.
        shape: Vec<usize>,
        /// Announced dtype.
        dtype: String,
        /// Bytes the header announces.
        expected: u64,
        /// Bytes present.
        found: u64,
    },
    /// The file holds more bytes than its header announces.
    #[error("{}: {extra} unexpected bytes after the data of shape {} (corrupt file?)", path.display(), fmt_shape(shape))]
    TrailingData {
        /// The file.
        path: PathBuf,
        /// Announced shape.
        shape: Vec<usize>,
        /// Number of extra bytes.
        extra: u64,
    },
    /// A NaN or infinite value.
    #[error("{}: non-finite value {value} at index {}", path.display(), fmt_index(index))]
    NonFinite {
        /// The file.
        path: PathBuf,
        /// First offending multi-index, in C order.
        index: Vec<usize>,
        /// The value (NaN, inf or -inf).
        value: f64,
    },
    /// An array of the wrong rank.
    #[error("{}: wrong rank: expected a {expected_rank}-d array of shape {expected}, got shape {}", path.display(), fmt_shape(shape))]
    WrongRank {
        /// The file.
        path: PathBuf,
        /// Expected number of axes.
        expected_rank: usize,
        /// Expected shape, in words, e.g. `(p, q, 3)`.
        expected: &'static str,
        /// Actual shape.
        shape: Vec<usize>,
    },
    /// The last axis is not of length 3 (x, y, z).
    #[error("{}: last axis must have length 3 (x, y, z), got shape {}", path.display(), fmt_shape(shape))]
    LastAxisNot3 {
        /// The file.
        path: PathBuf,
        /// Actual shape.
        shape: Vec<usize>,
    },
    /// A shape file with zero shapes.
    #[error("{}: contains zero shapes (shape {})", path.display(), fmt_shape(shape))]
    NoShapes {
        /// The file (or `frames/` folder).
        path: PathBuf,
        /// Actual shape (empty for a folder).
        shape: Vec<usize>,
    },
    /// A shape with zero points.
    #[error("{}: shape {shape_index} has zero points", path.display())]
    NoPoints {
        /// The file.
        path: PathBuf,
        /// Which shape (0 for a single-cloud file).
        shape_index: usize,
    },
    /// Ordered markers of different counts within one data set.
    #[error("{}: shape {shape_index} has {got} markers, but shape 0 has {expected}; ordered markers must all have the same count", path.display())]
    RaggedMarkers {
        /// The file the shapes belong to.
        path: PathBuf,
        /// Offending shape.
        shape_index: usize,
        /// Its count.
        got: usize,
        /// The count of shape 0.
        expected: usize,
    },
    /// `labels.npy` (or `traj_labels.npy`) of the wrong length.
    #[error("{}: has {labels} labels, but {} has {shapes} shapes; there must be one label per shape", path.display(), shapes_path.display())]
    LabelCount {
        /// The labels file.
        path: PathBuf,
        /// Number of labels.
        labels: usize,
        /// The shapes file.
        shapes_path: PathBuf,
        /// Number of shapes.
        shapes: usize,
    },
    /// `groups.npy` of the wrong length.
    #[error("{}: has {groups} group ids, but {} has {shapes} shapes; there must be one group id per shape", path.display(), shapes_path.display())]
    GroupCount {
        /// The groups file.
        path: PathBuf,
        /// Number of group ids.
        groups: usize,
        /// The shapes file.
        shapes_path: PathBuf,
        /// Number of shapes.
        shapes: usize,
    },
    /// A negative label.
    #[error("{}: label {label} at index {index} is negative; labels must be 0, 1, 2, ...", path.display())]
    NegativeLabel {
        /// The labels file.
        path: PathBuf,
        /// Position of the label.
        index: usize,
        /// The label.
        label: i64,
    },
    /// A label ≥ the number of classes (`classes.txt` has too few lines).
    #[error("{}: label {label} at index {index} is out of range: {} names only {num_classes} classes (labels 0..={}), it needs at least {} lines", path.display(), classes_path.display(), num_classes.saturating_sub(1), label + 1)]
    LabelOutOfRange {
        /// The labels file.
        path: PathBuf,
        /// Position of the label.
        index: usize,
        /// The label.
        label: usize,
        /// Number of classes in `classes.txt`.
        num_classes: usize,
        /// The `classes.txt` file.
        classes_path: PathBuf,
    },
    /// A malformed `classes.txt`.
    #[error("{}: {reason}", path.display())]
    ClassesFile {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// More than one shape source in one folder.
    #[error("{}: ambiguous data set: found both {}; keep exactly one shape source", path.display(), found.join(" and "))]
    Ambiguous {
        /// The data-set folder.
        path: PathBuf,
        /// The sources found.
        found: Vec<String>,
    },
    /// No shape source in a folder.
    #[error("{}: no shape file: expected shapes.npy (p, q, 3), clouds.npy (p, n, 3) or frames/*.npy | frames/*.ply", path.display())]
    NoShapeFile {
        /// The data-set folder.
        path: PathBuf,
    },
    /// A `frames/` folder without usable frames, or mixing formats.
    #[error("{}: {reason}", path.display())]
    Frames {
        /// The `frames/` folder.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// Trajectory arrays of different lengths, or one without `traj_shapes.npy`.
    #[error("{}: {reason}", path.display())]
    Trajectory {
        /// The offending trajectory file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// Trajectory shapes with another marker count than the data set's shapes.
    #[error("{}: trajectory shapes have {got} markers, but {} has {expected} markers per shape", path.display(), shapes_path.display())]
    TrajMarkerCount {
        /// `traj_shapes.npy`.
        path: PathBuf,
        /// Its marker count.
        got: usize,
        /// The shapes file.
        shapes_path: PathBuf,
        /// The shapes' marker count.
        expected: usize,
    },
    /// A malformed PLY file.
    #[error("{}: invalid PLY: {reason}", path.display())]
    Ply {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A PLY feature this reader does not support.
    #[error("{}: unsupported PLY: {what}", path.display())]
    PlyUnsupported {
        /// The file.
        path: PathBuf,
        /// What is unsupported.
        what: String,
    },
    /// A PLY file whose data ends early.
    #[error("{}: truncated PLY data: {reason}", path.display())]
    PlyTruncated {
        /// The file.
        path: PathBuf,
        /// Where it ended.
        reason: String,
    },
    /// An `.npz` archive that cannot be read, or lacks the requested array.
    #[error("{}: {reason}", path.display())]
    Npz {
        /// The archive.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// Data handed to a writer disagree with the shape given.
    #[error("{}: cannot write: shape {} needs {expected} values, got {got}", path.display(), fmt_shape(shape))]
    WriteShape {
        /// The target file.
        path: PathBuf,
        /// The shape given.
        shape: Vec<usize>,
        /// Values the shape needs.
        expected: usize,
        /// Values given.
        got: usize,
    },
    /// The output folder exists and is not empty.
    #[error("{}: output folder already exists and is not empty; refusing to overwrite it", path.display())]
    OutputExists {
        /// The folder.
        path: PathBuf,
    },
}

impl DataError {
    /// The file or folder the error is about.
    pub fn path(&self) -> &std::path::Path {
        match self {
            DataError::Io { path, .. }
            | DataError::NotFound { path }
            | DataError::NotADirectory { path }
            | DataError::NotAFile { path }
            | DataError::EmptyFile { path }
            | DataError::BadMagic { path, .. }
            | DataError::BadHeader { path, .. }
            | DataError::UnsupportedDtype { path, .. }
            | DataError::Truncated { path, .. }
            | DataError::TrailingData { path, .. }
            | DataError::NonFinite { path, .. }
            | DataError::WrongRank { path, .. }
            | DataError::LastAxisNot3 { path, .. }
            | DataError::NoShapes { path, .. }
            | DataError::NoPoints { path, .. }
            | DataError::RaggedMarkers { path, .. }
            | DataError::LabelCount { path, .. }
            | DataError::GroupCount { path, .. }
            | DataError::NegativeLabel { path, .. }
            | DataError::LabelOutOfRange { path, .. }
            | DataError::ClassesFile { path, .. }
            | DataError::Ambiguous { path, .. }
            | DataError::NoShapeFile { path }
            | DataError::Frames { path, .. }
            | DataError::Trajectory { path, .. }
            | DataError::TrajMarkerCount { path, .. }
            | DataError::Ply { path, .. }
            | DataError::PlyUnsupported { path, .. }
            | DataError::PlyTruncated { path, .. }
            | DataError::Npz { path, .. }
            | DataError::WriteShape { path, .. }
            | DataError::OutputExists { path } => path,
        }
    }

    pub(crate) fn io(
        path: impl Into<PathBuf>,
        action: &'static str,
        source: std::io::Error,
    ) -> Self {
        let path = path.into();
        if source.kind() == std::io::ErrorKind::NotFound && action == "read" {
            return DataError::NotFound { path };
        }
        DataError::Io {
            path,
            action,
            source,
        }
    }
}
