//! Missing markers (NaN) in inputs: the `--missing {error,drop,fill}` policy of
//! `lasesom-train` and `lasesom-plan`, and the units/range guards applied to
//! every input shape.
//!
//! * `error` (default): a NaN is refused with the data layer's message (file and
//!   first offending index) and a hint at the other two policies;
//! * `drop`: shapes with a missing marker are removed (with their labels;
//!   trajectory frames with their labels and episode ids), and counted;
//! * `fill`: missing markers are reconstructed by [`lasesom_features::MarkerFill`]:
//!   a least-squares Fourier fit at the markers' parameters (recorded in the
//!   model, or, when training, from the complete shapes of the data set),
//!   polished by a local PPCA shape prior learnt from the data set's shapes (its
//!   size chosen, and the fill error estimated, by hiding markers on the
//!   complete shapes; `fill_error` in the report).
//!
//! A shape file given to `--from`/`--to` is filled under `fill` and refused
//! otherwise (a single shape cannot be dropped).

use crate::error::bail;
use crate::error::{Context, Result};
use lasesom_core::{Shape, ShapeKind};
use lasesom_data::{DataError, Dataset};
use lasesom_features::{FillEstimate, MarkerFill, References};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// What to do with missing markers (NaN).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum MissingPolicy {
    /// Refuse the data (today's message).
    #[default]
    Error,
    /// Remove shapes with any missing marker and report how many.
    Drop,
    /// Reconstruct missing markers by a least-squares Fourier fit.
    Fill,
}

/// What a policy did to a data set (saved with the outputs).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MissingReport {
    /// The policy.
    pub policy: MissingPolicy,
    /// Shapes in the data set, before dropping.
    pub shapes_total: usize,
    /// Shapes with at least one missing marker.
    pub shapes_with_missing: usize,
    /// Missing markers in all.
    pub markers_missing: usize,
    /// Markers in all (shapes × markers), before dropping.
    pub markers_total: usize,
    /// Shapes removed (`drop`).
    pub dropped: usize,
    /// Markers reconstructed (`fill`).
    pub filled: usize,
    /// Trajectory frames with a missing marker (dropped or filled like the shapes).
    pub trajectory_frames_with_missing: usize,
    /// `fill`: the fill error estimated by hiding markers (in the data set's own
    /// missing patterns) on its complete shapes, each filled from the others
    /// ([`MarkerFill::tune`]); absent with too few complete shapes
    /// ([`lasesom_features::missing::MIN_REFERENCES`] or fewer).
    #[serde(default)]
    pub fill_error: Option<FillEstimate>,
}

fn nan_hint(e: DataError) -> crate::error::Error {
    let hint = matches!(&e, DataError::NonFinite { value, .. } if value.is_nan());
    let err = crate::error::Error::from(e);
    if hint {
        err.context("NaN marks a missing marker: use --missing drop to remove such shapes or --missing fill to reconstruct them")
    } else {
        err
    }
}

/// Loads a data set under `policy`; `fill` gives the marker parameters for
/// `fill` (`None`: from the data set's complete shapes).
///
/// # Errors
/// The data set's own errors (with a hint for NaN under `error`); a fill that
/// cannot work (too few markers present, no complete shape to learn the
/// marker parameters from).
pub fn load_dataset(
    dir: &Path,
    policy: MissingPolicy,
    fill: Option<&MarkerFill>,
) -> Result<(Dataset, MissingReport)> {
    let ctx = || format!("cannot load data set {}", dir.display());
    let mut report = MissingReport {
        policy,
        ..MissingReport::default()
    };
    if policy == MissingPolicy::Error {
        let ds = Dataset::load(dir).map_err(nan_hint).with_context(ctx)?;
        report.markers_total = ds.shapes.iter().map(Vec::len).sum();
        report.shapes_total = ds.shapes.len();
        return Ok((ds, report));
    }
    let mut ds = Dataset::load_with_missing(dir).with_context(ctx)?;
    report.markers_total = ds.shapes.iter().map(Vec::len).sum();
    report.shapes_total = ds.shapes.len();
    let missing = ds.missing_markers();
    report.shapes_with_missing = missing.len();
    report.markers_missing = missing.iter().map(|(_, m)| m.len()).sum();
    let traj_missing = ds.trajectory.as_ref().map_or(0, |t| {
        t.shapes
            .iter()
            .filter(|s| s.iter().flatten().any(|v| v.is_nan()))
            .count()
    });
    report.trajectory_frames_with_missing = traj_missing;
    match policy {
        MissingPolicy::Error => unreachable!("handled above"),
        MissingPolicy::Drop => {
            report.dropped = ds.drop_missing().len();
            if ds.shapes.is_empty() {
                bail!(
                    "{}: every shape has a missing marker; --missing drop leaves nothing (try --missing fill)",
                    dir.join(lasesom_data::files::SHAPES).display()
                );
            }
            if let Some(t) = &mut ds.trajectory {
                drop_trajectory_frames(t);
            }
        }
        MissingPolicy::Fill if missing.is_empty() && traj_missing == 0 => {}
        MissingPolicy::Fill => fill_dataset(&mut ds, fill, &mut report)?,
    }
    ds.validate().with_context(ctx)?;
    Ok((ds, report))
}

/// Seed of the held-out estimate of the fill error ([`MarkerFill::tune`]).
pub const FILL_TUNE_SEED: u64 = 16;

/// `--missing fill` on a loaded data set: the local prior's size chosen (and the
/// fill error estimated) on its complete shapes, every shape filled in two
/// rounds ([`MarkerFill::fill_all`]), then the trajectory frames on the filled
/// shapes. `fill` gives the marker parameters (`None`: learnt from the data set).
///
/// # Errors
/// No complete shape to learn the marker parameters from; a shape or frame
/// that cannot be filled (named with its file and index).
fn fill_dataset(
    ds: &mut Dataset,
    fill: Option<&MarkerFill>,
    report: &mut MissingReport,
) -> Result<()> {
    let shapes_path = ds.dir.join(lasesom_data::files::SHAPES);
    let mut fill = match fill {
        Some(f) => f.clone(),
        None => MarkerFill::from_complete(&ds.shapes, lasesom_models::guard::FILL_HARMONICS)
            .with_context(|| {
                format!(
                    "{}: cannot learn the marker parameters for --missing fill",
                    shapes_path.display()
                )
            })?,
    };
    // no estimate with too few complete shapes (below MIN_REFERENCES the
    // Fourier fit alone fills)
    report.fill_error = fill.tune(&ds.shapes, FILL_TUNE_SEED).ok();
    for (i, f) in fill.fill_all(&ds.shapes).into_iter().enumerate() {
        let f = f.with_context(|| format!("{}: filling shape {i}", shapes_path.display()))?;
        report.filled += f.filled.len();
        ds.shapes[i] = f.shape;
    }
    if let Some(t) = &mut ds.trajectory {
        let refs = References::new(&ds.shapes);
        let tp = ds.dir.join(lasesom_data::files::TRAJ_SHAPES);
        for (i, s) in t.shapes.iter_mut().enumerate() {
            if s.iter().flatten().any(|v| v.is_nan()) {
                *s = fill
                    .fill_with(s, &refs)
                    .with_context(|| format!("{}: filling frame {i}", tp.display()))?
                    .shape;
            }
        }
    }
    Ok(())
}

/// Removes trajectory frames with a missing marker (with their labels and episode ids).
fn drop_trajectory_frames(t: &mut lasesom_data::Trajectory) {
    let keep: Vec<bool> = t
        .shapes
        .iter()
        .map(|s| !s.iter().flatten().any(|v| v.is_nan()))
        .collect();
    let retain = |v: &mut Vec<usize>| {
        let mut it = keep.iter();
        v.retain(|_| *it.next().expect("one flag per frame"));
    };
    if let Some(l) = &mut t.labels {
        retain(l);
    }
    if let Some(e) = &mut t.episode {
        retain(e);
    }
    let mut it = keep.iter();
    t.shapes.retain(|_| *it.next().expect("one flag per frame"));
}

/// Applies `policy` to one shape read from `path`: NaN markers are filled under
/// `fill` (polished on `refs`), refused otherwise. Returns the shape and the
/// filled marker indices.
///
/// # Errors
/// A message naming the file: NaN under `error`/`drop`, partly-NaN markers,
/// NaN in a cloud, or a fill without enough markers present.
pub fn shape_policy(
    shape: Shape,
    kind: ShapeKind,
    path: &Path,
    policy: MissingPolicy,
    fill: Option<&MarkerFill>,
    refs: &References,
) -> Result<(Shape, Vec<usize>)> {
    if !shape.iter().flatten().any(|v| !v.is_finite()) {
        return Ok((shape, Vec::new()));
    }
    if kind == ShapeKind::Cloud || policy != MissingPolicy::Fill {
        let (j, a) = shape
            .iter()
            .enumerate()
            .find_map(|(j, p)| p.iter().position(|v| !v.is_finite()).map(|a| (j, a)))
            .expect("a non-finite value");
        let hint = if kind == ShapeKind::Markers && shape[j][a].is_nan() {
            ": NaN marks a missing marker; give --missing fill to reconstruct it"
        } else {
            ""
        };
        bail!(
            "{}: non-finite value {} at index [{j}, {a}]{hint}",
            path.display(),
            shape[j][a]
        );
    }
    let fill = fill.with_context(|| {
        format!(
            "{}: has missing markers, but the model records no marker parameters to fill them (retrain it)",
            path.display()
        )
    })?;
    let f = fill
        .fill_with(&shape, refs)
        .with_context(|| format!("{}: filling missing markers", path.display()))?;
    Ok((f.shape, f.filled))
}
