//! Data-set folders: loading, validation, saving, fingerprinting.

use std::cmp::Ordering;
use std::fs;
use std::path::{Path, PathBuf};

use lasesom_core::{Shape, ShapeKind};
use sha2::{Digest, Sha256};

use crate::atomic::{parent_dir, read_file, sync_dir};
use crate::npy::{self, ArrayF64};
use crate::DataError;
use crate::{pcd, ply};

/// File names inside a data-set folder.
pub mod files {
    /// Ordered markers `(p, q, 3)`.
    pub const SHAPES: &str = "shapes.npy";
    /// Equal-size clouds `(p, n, 3)`.
    pub const CLOUDS: &str = "clouds.npy";
    /// Folder of clouds of varying size, one `(nᵢ, 3)` `.npy`, `.ply` or `.pcd` each.
    pub const FRAMES: &str = "frames";
    /// Labels `(p,)`, integer.
    pub const LABELS: &str = "labels.npy";
    /// One class name a line; line `i` names label `i`.
    pub const CLASSES: &str = "classes.txt";
    /// Trajectory shapes `(t, q, 3)`.
    pub const TRAJ_SHAPES: &str = "traj_shapes.npy";
    /// Trajectory labels `(t,)`.
    pub const TRAJ_LABELS: &str = "traj_labels.npy";
    /// Trajectory episode ids `(t,)`.
    pub const TRAJ_EPISODE: &str = "traj_episode.npy";
    /// Group ids `(p,)`, integer: the chain or episode each shape comes from.
    pub const GROUPS: &str = "groups.npy";
}

/// A recorded deformation sequence stored beside a data set.
#[derive(Clone, Debug, PartialEq)]
pub struct Trajectory {
    /// `t` shapes, all with the same number of points.
    pub shapes: Vec<Shape>,
    /// Optional class label per step (`traj_labels.npy`).
    pub labels: Option<Vec<usize>>,
    /// Optional episode id per step (`traj_episode.npy`); steps of one episode
    /// are consecutive.
    pub episode: Option<Vec<usize>>,
}

/// Floating-point precision of saved cloud frames.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Precision {
    /// float64 (exact round trip).
    #[default]
    F64,
    /// float32 (half the size).
    F32,
}

/// A data set: shapes of one kind, optional labels and class names, optional
/// trajectory.
#[derive(Clone, Debug, PartialEq)]
pub struct Dataset {
    /// The folder it was loaded from (or will be saved to; may be empty for a
    /// data set built in memory). Error messages of [`Dataset::validate`] name
    /// files in this folder.
    pub dir: PathBuf,
    /// Ordered markers or unordered clouds.
    pub kind: ShapeKind,
    /// The shapes: `p` shapes of `q` markers each ([`ShapeKind::Markers`]), or of
    /// varying size ([`ShapeKind::Cloud`]).
    pub shapes: Vec<Shape>,
    /// One label per shape.
    pub labels: Option<Vec<usize>>,
    /// Class names; `classes[label]` names a label.
    pub classes: Option<Vec<String>>,
    /// File names of `frames/*` in natural order, when loaded from `frames/`.
    pub frame_names: Option<Vec<String>>,
    /// Recorded trajectory, when present.
    pub trajectory: Option<Trajectory>,
    /// One group id per shape (`groups.npy`): the chain or episode the shape
    /// comes from. Shapes of one group are correlated, so cross-validation
    /// keeps a group within one fold. Any integer is a valid id.
    pub groups: Option<Vec<i64>>,
}

/// Natural ordering: digit runs compare as numbers (`frame2` < `frame10`);
/// ties fall back to plain byte order.
pub fn natural_cmp(a: &str, b: &str) -> Ordering {
    fn chunks(s: &str) -> Vec<(bool, &str)> {
        let mut out = Vec::new();
        let b = s.as_bytes();
        let mut i = 0;
        while i < b.len() {
            let d = b[i].is_ascii_digit();
            let j = (i..b.len())
                .find(|&j| b[j].is_ascii_digit() != d)
                .unwrap_or(b.len());
            out.push((d, &s[i..j]));
            i = j;
        }
        out
    }
    let (ca, cb) = (chunks(a), chunks(b));
    for ((da, sa), (db, sb)) in ca.iter().zip(&cb) {
        let ord = if *da && *db {
            let ta = sa.trim_start_matches('0');
            let tb = sb.trim_start_matches('0');
            ta.len().cmp(&tb.len()).then_with(|| ta.cmp(tb))
        } else {
            sa.cmp(sb)
        };
        if ord != Ordering::Equal {
            return ord;
        }
    }
    ca.len().cmp(&cb.len()).then_with(|| a.cmp(b))
}

/// Checks an array of point sets: rank 3, last axis 3, p > 0, q > 0.
fn check_point_array(path: &Path, a: &ArrayF64, what: &'static str) -> Result<(), DataError> {
    if a.ndim() != 3 {
        return Err(DataError::WrongRank {
            path: path.to_path_buf(),
            expected_rank: 3,
            expected: what,
            shape: a.shape.clone(),
        });
    }
    if a.shape[2] != 3 {
        return Err(DataError::LastAxisNot3 {
            path: path.to_path_buf(),
            shape: a.shape.clone(),
        });
    }
    if a.shape[0] == 0 {
        return Err(DataError::NoShapes {
            path: path.to_path_buf(),
            shape: a.shape.clone(),
        });
    }
    if a.shape[1] == 0 {
        return Err(DataError::NoPoints {
            path: path.to_path_buf(),
            shape_index: 0,
        });
    }
    Ok(())
}

fn to_shapes(a: &ArrayF64) -> Vec<Shape> {
    let q = a.shape[1];
    a.data
        .chunks_exact(q * 3)
        .map(|s| s.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect())
        .collect()
}

/// Reads a 1-d label-like integer file: rank 1, non-negative.
fn read_index_array(path: &Path) -> Result<Vec<usize>, DataError> {
    read_groups(path)?
        .iter()
        .enumerate()
        .map(|(i, &v)| {
            usize::try_from(v).map_err(|_| DataError::NegativeLabel {
                path: path.to_path_buf(),
                index: i,
                label: v,
            })
        })
        .collect()
}

/// Reads a rank-1 int32/int64 file such as `groups.npy` (any value).
fn read_groups(path: &Path) -> Result<Vec<i64>, DataError> {
    let (shape, data) = npy::read_i64(path)?;
    if shape.len() != 1 {
        return Err(DataError::WrongRank {
            path: path.to_path_buf(),
            expected_rank: 1,
            expected: "(p,)",
            shape,
        });
    }
    Ok(data)
}

/// `dir` exists and is a folder.
fn check_folder(dir: &Path) -> Result<(), DataError> {
    match fs::metadata(dir) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Err(DataError::NotFound {
            path: dir.to_path_buf(),
        }),
        Err(e) => Err(DataError::io(dir, "open", e)),
        Ok(m) if !m.is_dir() => Err(DataError::NotADirectory {
            path: dir.to_path_buf(),
        }),
        Ok(_) => Ok(()),
    }
}

/// A marker array (`shapes.npy`, `traj_shapes.npy`), NaN allowed as missing
/// markers when `missing` is set.
fn read_markers(path: &Path, missing: bool) -> Result<ArrayF64, DataError> {
    if missing {
        npy::read_f64_with_missing(path)
    } else {
        npy::read_f64(path)
    }
}

/// The one shape source of `dir` (`shapes.npy`, `clouds.npy` or `frames/`): the
/// kind, the shapes and, for frames, their file names.
#[allow(clippy::type_complexity)]
fn read_shape_source(
    dir: &Path,
    missing: bool,
) -> Result<(ShapeKind, Vec<Shape>, Option<Vec<String>>), DataError> {
    let sources: Vec<&str> = [files::SHAPES, files::CLOUDS, files::FRAMES]
        .into_iter()
        .filter(|f| exists(&dir.join(f)))
        .collect();
    match sources.as_slice() {
        [] => Err(DataError::NoShapeFile {
            path: dir.to_path_buf(),
        }),
        [one] if *one == files::FRAMES => {
            let (shapes, names) = read_frames(&dir.join(files::FRAMES))?;
            Ok((ShapeKind::Cloud, shapes, Some(names)))
        }
        [one] => {
            let path = dir.join(one);
            let markers = *one == files::SHAPES;
            let a = if markers {
                read_markers(&path, missing)?
            } else {
                npy::read_f64(&path)?
            };
            let expected = if markers { "(p, q, 3)" } else { "(p, n, 3)" };
            check_point_array(&path, &a, expected)?;
            let kind = if markers {
                ShapeKind::Markers
            } else {
                ShapeKind::Cloud
            };
            Ok((kind, to_shapes(&a), None))
        }
        many => Err(DataError::Ambiguous {
            path: dir.to_path_buf(),
            found: many
                .iter()
                .map(|s| {
                    if *s == files::FRAMES {
                        "frames/".to_string()
                    } else {
                        s.to_string()
                    }
                })
                .collect(),
        }),
    }
}

/// `read(path)` when `path` exists.
fn read_optional<T>(
    path: &Path,
    read: impl FnOnce(&Path) -> Result<T, DataError>,
) -> Result<Option<T>, DataError> {
    if exists(path) {
        read(path).map(Some)
    } else {
        Ok(None)
    }
}

/// The recorded trajectory of `dir` (`traj_shapes.npy` with optional labels and
/// episode ids), if any; labels or episode ids without shapes are an error.
fn read_trajectory(dir: &Path, missing: bool) -> Result<Option<Trajectory>, DataError> {
    let traj_path = dir.join(files::TRAJ_SHAPES);
    let tl_path = dir.join(files::TRAJ_LABELS);
    let te_path = dir.join(files::TRAJ_EPISODE);
    if !exists(&traj_path) {
        for p in [&tl_path, &te_path] {
            if exists(p) {
                return Err(DataError::Trajectory {
                    path: p.clone(),
                    reason: format!("present without {}", files::TRAJ_SHAPES),
                });
            }
        }
        return Ok(None);
    }
    let a = read_markers(&traj_path, missing)?;
    check_point_array(&traj_path, &a, "(t, q, 3)")?;
    let labels = read_optional(&tl_path, read_index_array)?;
    let episode = read_optional(&te_path, read_index_array)?;
    Ok(Some(Trajectory {
        shapes: to_shapes(&a),
        labels,
        episode,
    }))
}

fn read_classes(path: &Path) -> Result<Vec<String>, DataError> {
    let bytes = read_file(path)?;
    let text = String::from_utf8(bytes).map_err(|e| DataError::ClassesFile {
        path: path.to_path_buf(),
        reason: format!(
            "not UTF-8 text (invalid byte at offset {})",
            e.utf8_error().valid_up_to()
        ),
    })?;
    let mut names: Vec<String> = text.lines().map(|l| l.trim().to_string()).collect();
    while names.last().is_some_and(String::is_empty) {
        names.pop();
    }
    if names.is_empty() {
        return Err(DataError::ClassesFile {
            path: path.to_path_buf(),
            reason: "holds no class names".into(),
        });
    }
    if let Some(i) = names.iter().position(String::is_empty) {
        return Err(DataError::ClassesFile {
            path: path.to_path_buf(),
            reason: format!("line {} is blank; every line up to the last must name a class (line i names label i-1)", i + 1),
        });
    }
    for (i, n) in names.iter().enumerate() {
        if let Some(j) = names[..i].iter().position(|m| m == n) {
            return Err(DataError::ClassesFile {
                path: path.to_path_buf(),
                reason: format!(
                    "class name '{n}' appears twice (lines {} and {})",
                    j + 1,
                    i + 1
                ),
            });
        }
    }
    Ok(names)
}

fn exists(p: &Path) -> bool {
    fs::symlink_metadata(p).is_ok()
}

/// Frame file formats of `frames/`.
const FRAME_EXTS: [&str; 3] = ["npy", "ply", "pcd"];

fn frame_ext(name: &str) -> Option<&'static str> {
    let lower = name.to_ascii_lowercase();
    FRAME_EXTS
        .into_iter()
        .find(|e| lower.len() > e.len() + 1 && lower.ends_with(&format!(".{e}")))
}

/// Reads `frames/`: every `*.npy`, `*.ply` or `*.pcd` file, in natural order.
fn read_frames(dir: &Path) -> Result<(Vec<Shape>, Vec<String>), DataError> {
    if !dir.is_dir() {
        return Err(DataError::NotADirectory {
            path: dir.to_path_buf(),
        });
    }
    let rd = fs::read_dir(dir).map_err(|e| DataError::io(dir, "list", e))?;
    let mut names = Vec::new();
    for entry in rd {
        let entry = entry.map_err(|e| DataError::io(dir, "list", e))?;
        let name = entry.file_name().to_string_lossy().into_owned();
        if name.starts_with('.') {
            continue;
        }
        if frame_ext(&name).is_some() {
            names.push(name);
        }
    }
    if names.is_empty() {
        return Err(DataError::Frames {
            path: dir.to_path_buf(),
            reason: "holds no *.npy, *.ply or *.pcd frames".into(),
        });
    }
    let counts: Vec<String> = FRAME_EXTS
        .into_iter()
        .map(|e| (e, names.iter().filter(|n| frame_ext(n) == Some(e)).count()))
        .filter(|&(_, c)| c > 0)
        .map(|(e, c)| format!("{c} .{e}"))
        .collect();
    if counts.len() > 1 {
        return Err(DataError::Frames {
            path: dir.to_path_buf(),
            reason: format!("mixes {} frames; use one format", counts.join(" and ")),
        });
    }
    names.sort_by(|a, b| natural_cmp(a, b));
    let mut shapes = Vec::with_capacity(names.len());
    for name in &names {
        let path = dir.join(name);
        let pts = if frame_ext(name) == Some("pcd") {
            pcd::read_pcd(&path)?
        } else if frame_ext(name) == Some("npy") {
            let a = npy::read_f64(&path)?;
            if a.ndim() != 2 {
                return Err(DataError::WrongRank {
                    path,
                    expected_rank: 2,
                    expected: "(n, 3)",
                    shape: a.shape,
                });
            }
            if a.shape[1] != 3 {
                return Err(DataError::LastAxisNot3 {
                    path,
                    shape: a.shape,
                });
            }
            a.data.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
        } else {
            ply::read_ply(&path)?
        };
        if pts.is_empty() {
            return Err(DataError::NoPoints {
                path,
                shape_index: 0,
            });
        }
        shapes.push(pts);
    }
    Ok((shapes, names))
}

/// Missing markers (x, y, z all NaN) of each shape that has any.
pub(crate) fn missing_per_shape(shapes: &[Shape]) -> Vec<(usize, Vec<usize>)> {
    shapes
        .iter()
        .enumerate()
        .filter_map(|(i, s)| {
            let m: Vec<usize> = (0..s.len())
                .filter(|&j| s[j].iter().all(|v| v.is_nan()))
                .collect();
            (!m.is_empty()).then_some((i, m))
        })
        .collect()
}

/// Checks shape `i`'s values: finite, or (with `missing`) whole NaN markers.
fn check_values(path: &Path, i: usize, s: &Shape, missing: bool) -> Result<(), DataError> {
    for (j, p) in s.iter().enumerate() {
        let nan = p.iter().filter(|v| v.is_nan()).count();
        if missing && nan == 3 {
            continue;
        }
        if missing && nan > 0 {
            let axes: Vec<&str> = ["x", "y", "z"]
                .into_iter()
                .zip(p)
                .filter(|(_, v)| v.is_nan())
                .map(|(a, _)| a)
                .collect();
            return Err(DataError::PartlyMissing {
                path: path.to_path_buf(),
                shape_index: i,
                marker: j,
                axes: axes.join(", "),
            });
        }
        if let Some(a) = p.iter().position(|v| !v.is_finite()) {
            return Err(DataError::NonFinite {
                path: path.to_path_buf(),
                index: vec![i, j, a],
                value: p[a],
            });
        }
    }
    Ok(())
}

/// The frame file names [`Dataset::save`] writes: `000000.npy`, `000001.npy`, …
/// (wider when there are more than a million frames).
pub fn frame_file_names(n: usize) -> Vec<String> {
    let width = n.saturating_sub(1).to_string().len().max(6);
    (0..n).map(|i| format!("{i:0width$}.npy")).collect()
}

impl Dataset {
    /// A data set built in memory, without labels or trajectory.
    pub fn from_shapes(kind: ShapeKind, shapes: Vec<Shape>) -> Dataset {
        Dataset {
            dir: PathBuf::new(),
            kind,
            shapes,
            labels: None,
            classes: None,
            frame_names: None,
            trajectory: None,
            groups: None,
        }
    }

    /// Loads and validates a data-set folder.
    ///
    /// The folder holds exactly one shape source: `shapes.npy` `(p, q, 3)`
    /// (→ [`ShapeKind::Markers`]), `clouds.npy` `(p, n, 3)` or `frames/*.npy` |
    /// `frames/*.ply` with `(nᵢ, 3)` each (→ [`ShapeKind::Cloud`]; frames in
    /// natural order of their names, hidden files and other extensions
    /// ignored). Optional: `labels.npy` `(p,)` integer, `classes.txt`,
    /// `groups.npy` `(p,)` integer (chain or episode id per shape),
    /// `traj_shapes.npy` `(t, q, 3)` with optional `traj_labels.npy` and
    /// `traj_episode.npy` `(t,)`.
    ///
    /// # Errors
    /// Each problem has its own [`DataError`] variant naming the file:
    /// missing folder ([`DataError::NotFound`]) or a file instead
    /// ([`DataError::NotADirectory`]); no shape source ([`DataError::NoShapeFile`])
    /// or several ([`DataError::Ambiguous`]); everything [`npy::read_f64`] and
    /// [`ply::read_ply`] reject; wrong rank ([`DataError::WrongRank`]), last
    /// axis ≠ 3 ([`DataError::LastAxisNot3`]), zero shapes
    /// ([`DataError::NoShapes`]) or points ([`DataError::NoPoints`]); and the
    /// label and trajectory checks of [`Dataset::validate`].
    pub fn load(dir: &Path) -> Result<Dataset, DataError> {
        Self::load_opts(dir, false)
    }

    /// [`Dataset::load`], but NaN markers in `shapes.npy` and `traj_shapes.npy`
    /// are accepted as missing (x, y and z all NaN; see
    /// [`Dataset::missing_markers`]).
    ///
    /// # Errors
    /// As [`Dataset::load`], with [`DataError::PartlyMissing`] for a marker
    /// that is NaN on one or two axes only, and [`DataError::NonFinite`] for
    /// infinities and for NaN in clouds.
    pub fn load_with_missing(dir: &Path) -> Result<Dataset, DataError> {
        Self::load_opts(dir, true)
    }

    fn load_opts(dir: &Path, missing: bool) -> Result<Dataset, DataError> {
        check_folder(dir)?;
        let (kind, shapes, frame_names) = read_shape_source(dir, missing)?;
        let labels = read_optional(&dir.join(files::LABELS), read_index_array)?;
        let classes = read_optional(&dir.join(files::CLASSES), read_classes)?;
        let groups = read_optional(&dir.join(files::GROUPS), read_groups)?;
        let trajectory = read_trajectory(dir, missing)?;
        let ds = Dataset {
            dir: dir.to_path_buf(),
            kind,
            shapes,
            labels,
            classes,
            frame_names,
            trajectory,
            groups,
        };
        ds.validate_opts(missing)?;
        Ok(ds)
    }

    /// The file the shapes live in (for messages).
    fn shapes_path(&self) -> PathBuf {
        match (self.kind, &self.frame_names) {
            (ShapeKind::Markers, _) => self.dir.join(files::SHAPES),
            (ShapeKind::Cloud, Some(_)) => self.dir.join(files::FRAMES),
            (ShapeKind::Cloud, None) => self.dir.join(files::CLOUDS),
        }
    }

    /// Checks the invariants that [`Dataset::load`] guarantees and
    /// [`Dataset::save`] requires. Messages name the files under [`Dataset::dir`].
    ///
    /// # Errors
    /// [`DataError::NoShapes`], [`DataError::NoPoints`], [`DataError::RaggedMarkers`]
    /// (markers of different counts), [`DataError::NonFinite`],
    /// [`DataError::LabelCount`], [`DataError::GroupCount`] (`groups.npy` of
    /// another length than the shapes), [`DataError::LabelOutOfRange`] (a label ≥ the
    /// number of lines of `classes.txt`), [`DataError::Frames`] (frame names of
    /// another count than shapes), [`DataError::Trajectory`] (arrays of
    /// mismatched length, ragged trajectory shapes), and
    /// [`DataError::TrajMarkerCount`] (trajectory marker count ≠ the shapes').
    pub fn validate(&self) -> Result<(), DataError> {
        self.validate_opts(false)
    }

    /// [`Dataset::validate`], accepting missing markers (x, y, z all NaN) in
    /// marker shapes and the trajectory.
    ///
    /// # Errors
    /// As [`Dataset::validate`], with [`DataError::PartlyMissing`] for partly
    /// NaN markers.
    pub fn validate_with_missing(&self) -> Result<(), DataError> {
        self.validate_opts(true)
    }

    /// Missing markers per shape (x, y, z all NaN): `(shape index, marker
    /// indices)` for every shape with at least one, in order.
    pub fn missing_markers(&self) -> Vec<(usize, Vec<usize>)> {
        missing_per_shape(&self.shapes)
    }

    /// Removes every shape with a missing marker (and its label and group); returns
    /// the removed shapes' indices. Frame names and the trajectory are kept.
    pub fn drop_missing(&mut self) -> Vec<usize> {
        let gone: Vec<usize> = self.missing_markers().into_iter().map(|(i, _)| i).collect();
        if gone.is_empty() {
            return gone;
        }
        let keep: Vec<bool> = {
            let mut k = vec![true; self.shapes.len()];
            for &i in &gone {
                k[i] = false;
            }
            k
        };
        let mut it = keep.iter();
        self.shapes
            .retain(|_| *it.next().expect("one flag per shape"));
        if let Some(l) = &mut self.labels {
            let mut it = keep.iter();
            l.retain(|_| *it.next().expect("one flag per label"));
        }
        if let Some(n) = &mut self.frame_names {
            let mut it = keep.iter();
            n.retain(|_| *it.next().expect("one flag per frame"));
        }
        if let Some(g) = &mut self.groups {
            let mut it = keep.iter();
            g.retain(|_| *it.next().expect("one flag per group id"));
        }
        gone
    }

    fn validate_opts(&self, missing: bool) -> Result<(), DataError> {
        let sp = self.shapes_path();
        if self.shapes.is_empty() {
            return Err(DataError::NoShapes {
                path: sp,
                shape: vec![],
            });
        }
        let q0 = self.shapes[0].len();
        for (i, s) in self.shapes.iter().enumerate() {
            if s.is_empty() {
                return Err(DataError::NoPoints {
                    path: sp,
                    shape_index: i,
                });
            }
            if self.kind == ShapeKind::Markers && s.len() != q0 {
                return Err(DataError::RaggedMarkers {
                    path: sp,
                    shape_index: i,
                    got: s.len(),
                    expected: q0,
                });
            }
            check_values(&sp, i, s, missing && self.kind == ShapeKind::Markers)?;
        }
        self.validate_per_shape_files(&sp)?;
        if let Some(t) = &self.trajectory {
            self.validate_trajectory(t, q0, missing)?;
        }
        Ok(())
    }

    /// Frame names, labels and group ids: one per shape, labels within the classes.
    fn validate_per_shape_files(&self, sp: &Path) -> Result<(), DataError> {
        if let Some(names) = &self.frame_names {
            if names.len() != self.shapes.len() {
                return Err(DataError::Frames {
                    path: self.dir.join(files::FRAMES),
                    reason: format!(
                        "{} frame names for {} shapes",
                        names.len(),
                        self.shapes.len()
                    ),
                });
            }
        }
        if let Some(labels) = &self.labels {
            let labels_path = self.dir.join(files::LABELS);
            if labels.len() != self.shapes.len() {
                return Err(DataError::LabelCount {
                    path: labels_path,
                    labels: labels.len(),
                    shapes_path: sp.to_path_buf(),
                    shapes: self.shapes.len(),
                });
            }
            self.check_labels(labels, &labels_path)?;
        }
        if let Some(groups) = &self.groups {
            if groups.len() != self.shapes.len() {
                return Err(DataError::GroupCount {
                    path: self.dir.join(files::GROUPS),
                    groups: groups.len(),
                    shapes_path: sp.to_path_buf(),
                    shapes: self.shapes.len(),
                });
            }
        }
        Ok(())
    }

    /// Every label (read from `path`) names a class of `classes.txt`, when present.
    fn check_labels(&self, labels: &[usize], path: &Path) -> Result<(), DataError> {
        if let Some(classes) = &self.classes {
            if let Some((i, &l)) = labels.iter().enumerate().find(|(_, &l)| l >= classes.len()) {
                return Err(DataError::LabelOutOfRange {
                    path: path.to_path_buf(),
                    index: i,
                    label: l,
                    num_classes: classes.len(),
                    classes_path: self.dir.join(files::CLASSES),
                });
            }
        }
        Ok(())
    }

    /// The trajectory's frames (non-empty, `q0` markers each for marker data),
    /// and one label and episode id per frame.
    fn validate_trajectory(
        &self,
        t: &Trajectory,
        q0: usize,
        missing: bool,
    ) -> Result<(), DataError> {
        let tp = self.dir.join(files::TRAJ_SHAPES);
        if t.shapes.is_empty() {
            return Err(DataError::NoShapes {
                path: tp,
                shape: vec![],
            });
        }
        let tq = t.shapes[0].len();
        for (i, s) in t.shapes.iter().enumerate() {
            if s.is_empty() {
                return Err(DataError::NoPoints {
                    path: tp,
                    shape_index: i,
                });
            }
            if s.len() != tq {
                return Err(DataError::RaggedMarkers {
                    path: tp,
                    shape_index: i,
                    got: s.len(),
                    expected: tq,
                });
            }
            check_values(&tp, i, s, missing && self.kind == ShapeKind::Markers)?;
        }
        if self.kind == ShapeKind::Markers && tq != q0 {
            return Err(DataError::TrajMarkerCount {
                path: tp,
                got: tq,
                shapes_path: self.shapes_path(),
                expected: q0,
            });
        }
        let t_len = t.shapes.len();
        for (name, v) in [
            (files::TRAJ_LABELS, &t.labels),
            (files::TRAJ_EPISODE, &t.episode),
        ] {
            if let Some(v) = v {
                if v.len() != t_len {
                    return Err(DataError::Trajectory {
                        path: self.dir.join(name),
                        reason: format!(
                            "has {} entries, but {} has {t_len} steps; lengths must match",
                            v.len(),
                            files::TRAJ_SHAPES
                        ),
                    });
                }
            }
        }
        if let Some(l) = &t.labels {
            self.check_labels(l, &self.dir.join(files::TRAJ_LABELS))?;
        }
        Ok(())
    }

    /// Number of classes: the lines of `classes.txt` when present, else the
    /// largest label + 1, else `None`.
    pub fn num_classes(&self) -> Option<usize> {
        if let Some(c) = &self.classes {
            return Some(c.len());
        }
        self.labels
            .as_ref()
            .and_then(|l| l.iter().max())
            .map(|m| m + 1)
    }

    /// Number of shapes `p`.
    pub fn len(&self) -> usize {
        self.shapes.len()
    }

    /// True when there are no shapes (never for a loaded data set).
    pub fn is_empty(&self) -> bool {
        self.shapes.is_empty()
    }

    /// Markers per shape `q` for [`ShapeKind::Markers`]; `None` for clouds.
    pub fn markers_per_shape(&self) -> Option<usize> {
        match self.kind {
            ShapeKind::Markers => self.shapes.first().map(Vec::len),
            ShapeKind::Cloud => None,
        }
    }

    /// The class name of shape `i`, when labels and classes are present.
    pub fn class_name(&self, i: usize) -> Option<&str> {
        let l = *self.labels.as_ref()?.get(i)?;
        self.classes.as_ref()?.get(l).map(String::as_str)
    }

    /// A stable hexadecimal SHA-256 of the shapes and labels, for checkpoints
    /// to record which data they were trained on.
    ///
    /// Hashed bytes, all integers as `u64` little-endian: the tag
    /// `lasesom-data/fingerprint/v1`, the kind (0 markers, 1 cloud), the number
    /// of shapes, then for each shape its number of points followed by its
    /// coordinates as `f64` little-endian (x0, y0, z0, x1, …); then 0 when there
    /// are no labels, or 1, the number of labels and each label. Class names,
    /// frame names, trajectories and the folder are not hashed, so the
    /// fingerprint survives renaming and [`Dataset::save`]/[`Dataset::load`].
    pub fn fingerprint(&self) -> String {
        let mut h = Sha256::new();
        h.update(b"lasesom-data/fingerprint/v1");
        let u = |h: &mut Sha256, v: usize| h.update((v as u64).to_le_bytes());
        u(&mut h, usize::from(self.kind == ShapeKind::Cloud));
        u(&mut h, self.shapes.len());
        let mut buf = Vec::new();
        for s in &self.shapes {
            u(&mut h, s.len());
            buf.clear();
            for v in s.iter().flatten() {
                buf.extend_from_slice(&v.to_le_bytes());
            }
            h.update(&buf);
        }
        match &self.labels {
            None => u(&mut h, 0),
            Some(l) => {
                u(&mut h, 1);
                u(&mut h, l.len());
                for &v in l {
                    u(&mut h, v);
                }
            }
        }
        h.finalize().iter().map(|b| format!("{b:02x}")).collect()
    }

    /// Saves the data set as a folder that [`Dataset::load`] reads back equal
    /// (except `dir`, and `frame_names`, which become `000000.npy`, …).
    ///
    /// Markers go to `shapes.npy` `(p, q, 3)` float64; clouds to
    /// `frames/000000.npy`, … `(nᵢ, 3)` float64 (full precision, so a round trip
    /// keeps the [`Dataset::fingerprint`]); labels to `labels.npy` int64; group
    /// ids to `groups.npy` int64; class
    /// names to `classes.txt`; a trajectory to `traj_shapes.npy` float64 and
    /// `traj_labels.npy` / `traj_episode.npy` int64. Everything is written into
    /// a hidden temporary folder beside `dir`, synced, and renamed to `dir` at
    /// the end, so a failure leaves no half-written data set.
    ///
    /// # Errors
    /// The checks of [`Dataset::validate`] (with `dir` as the folder named);
    /// [`DataError::OutputExists`] when `dir` exists and is not an empty folder,
    /// [`DataError::NotADirectory`] when it is a file; [`DataError::NotFound`] when
    /// its parent does not exist; [`DataError::Io`] on write failures.
    pub fn save(&self, dir: &Path) -> Result<(), DataError> {
        self.save_with(dir, Precision::F64)
    }

    /// [`Dataset::save`] with a choice of precision for cloud frames: `F32` halves
    /// the size of a bundled cloud data set (depth-camera noise is ~1 mm, far above
    /// f32 resolution), at the price of a fingerprint that differs from the
    /// in-memory f64 data.
    ///
    /// # Errors
    /// As [`Dataset::save`].
    pub fn save_with(&self, dir: &Path, clouds: Precision) -> Result<(), DataError> {
        let mut named = self.clone();
        named.dir = dir.to_path_buf();
        named.frame_names = match self.kind {
            ShapeKind::Markers => None,
            ShapeKind::Cloud => Some(frame_file_names(self.shapes.len())),
        };
        named.validate()?;
        match fs::symlink_metadata(dir) {
            Ok(m) if !m.is_dir() => {
                return Err(DataError::NotADirectory {
                    path: dir.to_path_buf(),
                })
            }
            Ok(_) => {
                let mut rd = fs::read_dir(dir).map_err(|e| DataError::io(dir, "list", e))?;
                if rd.next().is_some() {
                    return Err(DataError::OutputExists {
                        path: dir.to_path_buf(),
                    });
                }
            }
            Err(_) => {}
        }
        let parent = parent_dir(dir);
        if !parent.is_dir() {
            return Err(if parent.exists() {
                DataError::NotADirectory { path: parent }
            } else {
                DataError::NotFound { path: parent }
            });
        }
        let base = dir
            .file_name()
            .map_or_else(|| "dataset".into(), |n| n.to_string_lossy().into_owned());
        let tmp = tempfile::Builder::new()
            .prefix(&format!(".{base}."))
            .suffix(".tmp")
            .tempdir_in(&parent)
            .map_err(|e| DataError::io(dir, "create a temporary folder for", e))?;
        // On any error below, `tmp` is dropped and the temporary folder removed.
        self.write_into(tmp.path(), clouds)?;
        sync_dir(tmp.path());
        if dir.is_dir() {
            // Known empty (checked above): replace it.
            fs::remove_dir(dir).map_err(|e| DataError::io(dir, "replace empty folder", e))?;
        }
        let tmp_path = tmp.keep();
        if let Err(e) = fs::rename(&tmp_path, dir) {
            let _ = fs::remove_dir_all(&tmp_path);
            return Err(DataError::io(dir, "rename the temporary folder onto", e));
        }
        sync_dir(&parent);
        Ok(())
    }

    fn write_into(&self, out: &Path, clouds: Precision) -> Result<(), DataError> {
        let write = |name: &Path, bytes: Vec<u8>| -> Result<(), DataError> {
            use std::io::Write;
            let mut f = fs::File::create(name).map_err(|e| DataError::io(name, "create", e))?;
            f.write_all(&bytes)
                .map_err(|e| DataError::io(name, "write", e))?;
            f.sync_all().map_err(|e| DataError::io(name, "sync", e))
        };
        let flat =
            |shapes: &[Shape]| -> Vec<f64> { shapes.iter().flatten().flatten().copied().collect() };
        match self.kind {
            ShapeKind::Markers => {
                let p = out.join(files::SHAPES);
                let q = self.shapes[0].len();
                write(
                    &p,
                    npy::encode_f64(&p, &[self.shapes.len(), q, 3], &flat(&self.shapes))?,
                )?;
            }
            ShapeKind::Cloud => {
                let fd = out.join(files::FRAMES);
                fs::create_dir(&fd).map_err(|e| DataError::io(&fd, "create folder", e))?;
                for (s, name) in self.shapes.iter().zip(frame_file_names(self.shapes.len())) {
                    let p = fd.join(name);
                    let flat = flat(std::slice::from_ref(s));
                    let bytes = match clouds {
                        Precision::F64 => npy::encode_f64(&p, &[s.len(), 3], &flat)?,
                        Precision::F32 => {
                            let v: Vec<f32> = flat.iter().map(|&x| x as f32).collect();
                            npy::encode_f32(&p, &[s.len(), 3], &v)?
                        }
                    };
                    write(&p, bytes)?;
                }
                sync_dir(&fd);
            }
        }
        let as_i64 = |v: &[usize]| -> Vec<i64> { v.iter().map(|&x| x as i64).collect() };
        if let Some(l) = &self.labels {
            let p = out.join(files::LABELS);
            write(&p, npy::encode_i64(&p, &[l.len()], &as_i64(l))?)?;
        }
        if let Some(g) = &self.groups {
            let p = out.join(files::GROUPS);
            write(&p, npy::encode_i64(&p, &[g.len()], g)?)?;
        }
        if let Some(c) = &self.classes {
            let p = out.join(files::CLASSES);
            let mut text = c.join("\n");
            text.push('\n');
            write(&p, text.into_bytes())?;
        }
        if let Some(t) = &self.trajectory {
            let p = out.join(files::TRAJ_SHAPES);
            let q = t.shapes[0].len();
            write(
                &p,
                npy::encode_f64(&p, &[t.shapes.len(), q, 3], &flat(&t.shapes))?,
            )?;
            for (name, v) in [
                (files::TRAJ_LABELS, &t.labels),
                (files::TRAJ_EPISODE, &t.episode),
            ] {
                if let Some(v) = v {
                    let p = out.join(name);
                    write(&p, npy::encode_i64(&p, &[v.len()], &as_i64(v))?)?;
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn natural_order() {
        let mut v = vec!["f10.npy", "f2.npy", "f1.npy", "f02.npy", "a.npy", "f1a.npy"];
        v.sort_by(|a, b| natural_cmp(a, b));
        assert_eq!(
            v,
            vec!["a.npy", "f1.npy", "f1a.npy", "f02.npy", "f2.npy", "f10.npy"]
        );
    }
}
