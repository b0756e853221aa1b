//! Data sets on disk for lasesom: `.npy`/`.npz` and PLY readers and writers,
//! and validated data-set folders.
//!
//! # Data-set folders
//!
//! A data set is a folder holding exactly one shape source:
//!
//! | file | shape | kind |
//! |---|---|---|
//! | `shapes.npy` | `(p, q, 3)` float32/float64, ordered markers | [`ShapeKind::Markers`](lasesom_core::ShapeKind::Markers) |
//! | `clouds.npy` | `(p, n, 3)` float32/float64, equal-size clouds | [`ShapeKind::Cloud`](lasesom_core::ShapeKind::Cloud) |
//! | `frames/*.npy`, `frames/*.ply` or `frames/*.pcd` | `(nᵢ, 3)` each, clouds of varying size, natural order of names (one format per folder) | [`ShapeKind::Cloud`](lasesom_core::ShapeKind::Cloud) |
//!
//! and optionally:
//!
//! | file | shape | meaning |
//! |---|---|---|
//! | `labels.npy` | `(p,)` integer (int8..int64, uint8..uint32) | class of each shape |
//! | `classes.txt` | one name a line (trailing blank lines ignored) | line `i` names label `i` |
//! | `traj_shapes.npy` | `(t, q, 3)` float | a recorded deformation |
//! | `traj_labels.npy` | `(t,)` integer | class of each step |
//! | `traj_episode.npy` | `(t,)` integer | episode id of each step |
//!
//! [`Dataset::load`] rejects, each with its own [`DataError`] variant whose
//! message names the file and the problem: a missing folder or a file in its
//! place, no shape source or several, 0-byte files, broken `.npy` headers,
//! wrong magic, non-float (or, for labels, non-integer) dtypes naming the
//! dtype, truncated data, wrong rank, last axis ≠ 3, zero shapes or points,
//! NaN/Inf with the first offending index, labels of another length than the
//! shapes, negative labels, labels ≥ the number of lines of `classes.txt`
//! (naming label and index), trajectory arrays of mismatched length, and a
//! trajectory marker count other than the shapes'. Fortran-ordered arrays are
//! converted to C order; big-endian `.npy` files are read; big-endian PLY is
//! rejected as unsupported.
//!
//! # Missing markers
//!
//! NaN in `shapes.npy` or `traj_shapes.npy` means "missing": a marker lost to
//! occlusion has x, y and z all NaN. [`Dataset::load`] rejects it
//! ([`DataError::NonFinite`] naming the first index);
//! [`Dataset::load_with_missing`] accepts it (a partly-NaN marker is still
//! [`DataError::PartlyMissing`]) and [`Dataset::missing_markers`] lists the
//! missing markers of every shape; infinities are always rejected. In clouds
//! (PCD) NaN points are invalid points and are dropped on reading.
//!
//! All writers are atomic ([`write_atomic`]: temporary file in the same folder,
//! `fsync`, rename), and [`Dataset::save`] builds the whole folder under a
//! temporary name before renaming it into place.
//!
//! # Example
//! ```
//! use lasesom_core::ShapeKind;
//! use lasesom_data::{npy, Dataset, DataError};
//!
//! let root = tempfile::tempdir().unwrap();
//! let dir = root.path().join("bars");
//! std::fs::create_dir(&dir).unwrap();
//! // Two shapes of two markers each, float32, and their labels.
//! npy::write_f32(&dir.join("shapes.npy"), &[2, 2, 3],
//!     &[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0]).unwrap();
//! npy::write_i64(&dir.join("labels.npy"), &[2], &[0, 1]).unwrap();
//! std::fs::write(dir.join("classes.txt"), "straight\nbent\n").unwrap();
//!
//! let ds = Dataset::load(&dir).unwrap();
//! assert_eq!(ds.kind, ShapeKind::Markers);
//! assert_eq!(ds.shapes[1][1], [0.0, 1.0, 0.0]);
//! assert_eq!(ds.num_classes(), Some(2));
//! assert_eq!(ds.class_name(1), Some("bent"));
//!
//! // A label beyond classes.txt is reported with the file, the label and its index.
//! npy::write_i64(&dir.join("labels.npy"), &[2], &[0, 2]).unwrap();
//! let err = Dataset::load(&dir).unwrap_err();
//! assert!(matches!(err, DataError::LabelOutOfRange { label: 2, index: 1, .. }));
//! assert!(err.to_string().contains("labels.npy: label 2 at index 1 is out of range"));
//!
//! // Save elsewhere and read back: same data, same fingerprint.
//! let mut ds = ds;
//! ds.labels = Some(vec![1, 0]);
//! ds.save(&root.path().join("copy")).unwrap();
//! let back = Dataset::load(&root.path().join("copy")).unwrap();
//! assert_eq!(back.shapes, ds.shapes);
//! assert_eq!(back.fingerprint(), ds.fingerprint());
//! ```

#![warn(missing_docs)]

mod atomic;
mod dataset;
mod error;
pub mod npy;
pub mod pcd;
pub mod ply;

pub use atomic::{write_atomic, write_atomic_with};
pub use dataset::{files, frame_file_names, natural_cmp, Dataset, Precision, Trajectory};
pub use error::DataError;
