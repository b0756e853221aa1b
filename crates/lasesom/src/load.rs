//! The one input policy of every job on a trained model: load the checkpoint
//! and the data set (missing markers under the policy, the range guard on every
//! shape), encode the data set, and read start/target shapes the same way; plus
//! the `.npy` writers of decoded shapes and codes.

use crate::error::bail;
use crate::error::{Context, Result};
use crate::inputs::{InputCheck, InputOptions};
use lasesom_core::{Mat, Shape, ShapeKind};
use lasesom_data::{npy, Dataset};
use lasesom_features::Pose;
use lasesom_models::LatentModel;
use lasesom_planning::Endpoint;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// A checkpoint with the data set it is used on, and the data set's codes.
pub struct Loaded {
    /// The model.
    pub model: LatentModel,
    /// Its checkpoint folder.
    pub model_dir: PathBuf,
    /// The data set.
    pub data: Dataset,
    /// Codes of every data-set shape (`p × k`).
    pub codes: Mat,
    /// Missing-marker policy and the model's range / code guards.
    pub guard: crate::inputs::InputGuard,
    /// What the missing-marker policy did to the data set.
    pub missing: crate::missing::MissingReport,
}

/// Loads a checkpoint and a data set and encodes the data set: the data set is
/// loaded under the missing-marker policy and every shape is checked against
/// the model's training range.
///
/// # Errors
/// Unreadable checkpoint or data set, a data set the model cannot handle (other
/// shape kind, other number of markers, clouds smaller than the FPS size),
/// missing markers under `error`, shapes out of range.
pub fn load(model_dir: &Path, data_dir: &Path, opts: &InputOptions) -> Result<Loaded> {
    let model = LatentModel::load(model_dir)
        .with_context(|| format!("cannot load model checkpoint {}", model_dir.display()))?;
    let mut guard = crate::inputs::InputGuard::new(&model, opts.missing)
        .with_context(|| format!("cannot load model checkpoint {}", model_dir.display()))?;
    let (data, missing) = crate::missing::load_dataset(data_dir, opts.missing, guard.fill())?;
    crate::train::report_missing(&missing);
    let points = data.shapes.iter().map(Vec::len).min().unwrap_or(0);
    model.check_compatible(data.kind, points).with_context(|| {
        format!(
            "model {} does not fit data set {}",
            model_dir.display(),
            data_dir.display()
        )
    })?;
    guard.check_dataset(&data)?;
    guard.set_references(&data.shapes);
    let codes = model
        .encode_shapes(&data.shapes)
        .with_context(|| format!("encoding data set {}", data_dir.display()))?;
    Ok(Loaded {
        model,
        model_dir: model_dir.to_path_buf(),
        data,
        codes,
        guard,
        missing,
    })
}

/// The default data set of a model: the bundled bar set for marker models, the
/// bundled sheet set for cloud models.
pub fn default_data_for(model_dir: &Path) -> Result<PathBuf> {
    let model = LatentModel::load(model_dir)
        .with_context(|| format!("cannot load model checkpoint {}", model_dir.display()))?;
    Ok(crate::data_dir_default().join(match model.shape_kind() {
        ShapeKind::Markers => "bar",
        ShapeKind::Cloud => "sheet",
    }))
}

/// Parses a start/target: a data-set index, or a shape file (`.npy` of `q × 3`
/// markers or `n × 3` cloud points, or a `.ply` cloud) that is encoded.
///
/// # Errors
/// Index out of range, unreadable file, or a shape the model cannot encode.
pub fn endpoint(spec: &str, which: &str, l: &Loaded) -> Result<Endpoint> {
    endpoint_checked(spec, which, l).map(|(e, _)| e)
}

/// [`endpoint`], also returning what the input guards found for a shape file
/// (missing markers filled, extent, far-off code; a far-off code is warned
/// about on stderr).
///
/// # Errors
/// As [`endpoint`]; a shape out of the model's range (units message); missing
/// markers unless `--missing fill`.
pub fn endpoint_checked(
    spec: &str,
    which: &str,
    l: &Loaded,
) -> Result<(Endpoint, Option<InputCheck>)> {
    if let Ok(i) = spec.parse::<usize>() {
        if i >= l.data.len() {
            bail!(
                "--{which} {i}: index out of range, data set {} has {} shapes (0..{})",
                l.data.dir.display(),
                l.data.len(),
                l.data.len().saturating_sub(1)
            );
        }
        return Ok((Endpoint::Index(i), None));
    }
    let path = Path::new(spec);
    if !path.exists() {
        bail!("--{which} {spec}: neither a data-set index nor an existing shape file");
    }
    let shape = read_shape_file(path)?;
    l.model
        .check_compatible(l.data.kind, shape.len())
        .with_context(|| format!("--{which} {}: shape does not fit the model", path.display()))?;
    let (shape, filled_markers) = l
        .guard
        .prepare_shape(shape, path)
        .with_context(|| format!("--{which} {spec}"))?;
    let (extent_measure, extent) = l.guard.extent(&shape);
    let z = l
        .model
        .encode_shapes(&[shape])
        .with_context(|| format!("encoding {}", path.display()))?;
    let code = l
        .guard
        .check_code(z.row(0), &format!("--{which} {}", path.display()));
    let check = InputCheck {
        input: which.to_string(),
        file: spec.to_string(),
        extent_measure,
        extent,
        filled_markers,
        code,
    };
    Ok((Endpoint::Code(z.row(0).to_vec()), Some(check)))
}

/// The world pose of a start/target given as in [`endpoint`] (the identity for a
/// model without pose normalisation).
///
/// # Errors
/// As [`endpoint`].
pub fn endpoint_pose(spec: &str, l: &Loaded) -> Result<Pose> {
    let shape = match spec.parse::<usize>() {
        Ok(i) if i < l.data.len() => l.data.shapes[i].clone(),
        _ => {
            // the same missing-marker fill as the encoded endpoint, so the pose
            // is that of the shape that was planned
            let path = Path::new(spec);
            let (shape, _) = l
                .guard
                .prepare_shape(read_shape_file(path)?, path)
                .with_context(|| format!("the pose of {spec}"))?;
            shape
        }
    };
    let (_, poses) = l
        .model
        .canonical_shapes(&[shape])
        .with_context(|| format!("the pose of {spec}"))?;
    Ok(poses[0])
}

/// Where planned shapes are placed: the start and target poses, interpolated
/// along each path (recorded in `plan.json`).
#[derive(Clone, Debug, Serialize)]
pub struct Placement {
    /// Frame of `*_shapes.npy`: always the world (the data's frame).
    pub frame: &'static str,
    /// Frame of the decoder's output (the model frame).
    pub model_frame: String,
    /// World pose of the start shape (`x_world = R x_model + t`).
    pub start: Pose,
    /// World pose of the target shape.
    pub target: Pose,
    /// How the poses in between are found.
    pub interpolation: &'static str,
}

impl Placement {
    /// Puts the decoded rows of a path (model frame) into the world: row `j` of `n`
    /// gets the pose `j / (n − 1)` of the way from start to target.
    ///
    /// # Shapes
    /// `decoded` is `n × 3q`; so is the result.
    pub fn place(&self, decoded: &Mat) -> Mat {
        let mut out = decoded.clone();
        let last = decoded.rows.saturating_sub(1).max(1) as f64;
        for j in 0..out.rows {
            let pose = self.start.interpolate(&self.target, j as f64 / last);
            pose.apply_flat(out.row_mut(j));
        }
        out
    }
}

/// The placement of a plan from `from` to `to`.
///
/// # Errors
/// As [`endpoint`].
pub fn placement(from: &str, to: &str, l: &Loaded) -> Result<Placement> {
    Ok(Placement {
        frame: "world",
        model_frame: l.model.frame(),
        start: endpoint_pose(from, l)?,
        target: endpoint_pose(to, l)?,
        interpolation: "translation linear, rotation slerp, by step index along each path",
    })
}

/// Reads one shape: `.npy` (n, 3) float (NaN = a missing marker), `.ply` or `.pcd`.
///
/// # Errors
/// A message naming the file and the problem.
pub fn read_shape_file(path: &Path) -> Result<Shape> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    match ext.as_str() {
        "ply" => Ok(lasesom_data::ply::read_ply(path)?),
        "pcd" => Ok(lasesom_data::pcd::read_pcd(path)?),
        "npy" => {
            let a = npy::read_f64_with_missing(path)?;
            let n = match a.shape.as_slice() {
                [n, 3] => *n,
                [1, n, 3] => *n,
                s => bail!(
                    "{}: expected a (points, 3) array, got shape {s:?}",
                    path.display()
                ),
            };
            if n == 0 {
                bail!("{}: the shape has no points", path.display());
            }
            Ok(a.data.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect())
        }
        _ => bail!(
            "{}: unknown shape file type (expected .npy, .ply or .pcd)",
            path.display()
        ),
    }
}

/// Reads shapes from one file: `.npy` of `(q, 3)` (one shape) or `(p, q, 3)`
/// (NaN = a missing marker), or one `.ply` / `.pcd` cloud.
///
/// # Errors
/// A message naming the file and the problem.
pub fn read_shapes_file(path: &Path) -> Result<Vec<Shape>> {
    let is_npy = path
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("npy"));
    if !is_npy {
        return Ok(vec![read_shape_file(path)?]);
    }
    let a = npy::read_f64_with_missing(path)?;
    let (p, q) = match a.shape.as_slice() {
        [q, 3] => (1, *q),
        [p, q, 3] => (*p, *q),
        s => bail!(
            "{}: expected a (points, 3) or (shapes, points, 3) array, got shape {s:?}",
            path.display()
        ),
    };
    if p == 0 || q == 0 {
        bail!(
            "{}: no shapes or no points (shape {:?})",
            path.display(),
            a.shape
        );
    }
    Ok(a.data
        .chunks_exact(3 * q)
        .map(|s| s.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect())
        .collect())
}

pub(crate) fn code_of(l: &Loaded, e: &Endpoint) -> Vec<f64> {
    match e {
        Endpoint::Index(i) => l.codes.row(*i).to_vec(),
        Endpoint::Code(c) => c.clone(),
    }
}

/// Writes an `n × (points·3)` matrix of decoded shapes as `(n, points, 3)`.
///
/// # Errors
/// When the file cannot be written.
pub fn write_shapes_npy(path: &Path, decoded: &Mat) -> Result<()> {
    npy::write_f64(path, &[decoded.rows, decoded.cols / 3, 3], &decoded.data)?;
    Ok(())
}

/// Writes a matrix as a 2-D `.npy`.
///
/// # Errors
/// When the file cannot be written.
pub fn write_mat_npy(path: &Path, m: &Mat) -> Result<()> {
    npy::write_f64(path, &[m.rows, m.cols], &m.data)?;
    Ok(())
}

pub(crate) fn rows_to_shapes(m: &Mat) -> Vec<Shape> {
    (0..m.rows)
        .map(|i| {
            m.row(i)
                .chunks_exact(3)
                .map(|c| [c[0], c[1], c[2]])
                .collect()
        })
        .collect()
}

/// Picks `count` evenly spaced rows (first and last included).
pub(crate) fn pick_rows(m: &Mat, count: usize) -> Vec<Shape> {
    let shapes = rows_to_shapes(m);
    if shapes.len() <= count {
        return shapes;
    }
    (0..count)
        .map(|j| shapes[(j * (shapes.len() - 1)) / (count - 1).max(1)].clone())
        .collect()
}
