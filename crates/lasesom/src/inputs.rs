//! Guards on the shapes given to a trained model: missing markers under the
//! `--missing` policy, the units/range check and the far-off-code check of
//! [`lasesom_models::guard`], applied to data sets, `--from`/`--to` shape files
//! and trajectories.

use crate::error::Result;
use crate::missing::{shape_policy, MissingPolicy};
use lasesom_core::{Mat, Shape, ShapeKind};
use lasesom_data::Dataset;
use lasesom_features::{MarkerFill, References};
use lasesom_models::{CodeCheck, InputStats, LatentModel};
use serde::Serialize;
use std::path::Path;

/// Settings for inputs shared by every `lasesom-plan` command.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct InputOptions {
    /// What to do with missing markers.
    pub missing: MissingPolicy,
}

/// What was checked for one input shape (recorded in `plan.json`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct InputCheck {
    /// Which input (`from`, `to`).
    pub input: String,
    /// The shape file.
    pub file: String,
    /// `"bar length"` or `"cloud diameter"`.
    pub extent_measure: String,
    /// Its extent (metres).
    pub extent: f64,
    /// Markers reconstructed under `--missing fill`.
    pub filled_markers: Vec<usize>,
    /// The far-off-code check (absent for checkpoints without input statistics).
    pub code: Option<CodeCheck>,
}

/// The model's training statistics and codes, and the missing-marker policy.
pub struct InputGuard {
    /// The policy.
    pub policy: MissingPolicy,
    kind: ShapeKind,
    stats: Option<InputStats>,
    train_codes: Option<Mat>,
    refs: References,
}

impl InputGuard {
    /// The guard of `model` (reads its training codes when it has statistics).
    ///
    /// # Errors
    /// An unreadable `latent.npy` of a checkpoint with statistics.
    pub fn new(model: &LatentModel, policy: MissingPolicy) -> Result<Self> {
        let stats = model.input_stats().cloned();
        let train_codes = match &stats {
            Some(_) => Some(model.training_codes()?),
            None => None,
        };
        Ok(Self {
            policy,
            kind: model.shape_kind(),
            stats,
            train_codes,
            refs: References::new(&[]),
        })
    }

    /// The complete shapes the fill of shape files is polished on (the data set's).
    pub fn set_references(&mut self, shapes: &[Shape]) {
        if self.kind == ShapeKind::Markers {
            self.refs = References::new(shapes);
        }
    }

    /// The marker parameters for `--missing fill` recorded in the model.
    pub fn fill(&self) -> Option<&MarkerFill> {
        self.stats.as_ref().and_then(|s| s.marker_fill.as_ref())
    }

    /// Refuses a shape outside the model's training range; `what` names it.
    ///
    /// # Errors
    /// The units message of [`InputStats::check_extent`].
    pub fn check_extent(&self, shape: &[[f64; 3]], what: &str) -> Result<()> {
        if let Some(s) = &self.stats {
            s.check_extent(self.kind, shape, what)?;
        }
        Ok(())
    }

    /// Checks every shape of a data set (and its trajectory) against the
    /// training range; names the file and the shape index.
    ///
    /// # Errors
    /// The first shape out of range.
    pub fn check_dataset(&self, ds: &Dataset) -> Result<()> {
        let src = match (ds.kind, &ds.frame_names) {
            (ShapeKind::Markers, _) => ds.dir.join(lasesom_data::files::SHAPES),
            (ShapeKind::Cloud, Some(_)) => ds.dir.join(lasesom_data::files::FRAMES),
            (ShapeKind::Cloud, None) => ds.dir.join(lasesom_data::files::CLOUDS),
        };
        for (i, s) in ds.shapes.iter().enumerate() {
            let name = match &ds.frame_names {
                Some(n) => src.join(&n[i]).display().to_string(),
                None => format!("{} shape {i}", src.display()),
            };
            self.check_extent(s, &name)?;
        }
        if let Some(t) = &ds.trajectory {
            let tp = ds.dir.join(lasesom_data::files::TRAJ_SHAPES);
            for (i, s) in t.shapes.iter().enumerate() {
                self.check_extent(s, &format!("{} frame {i}", tp.display()))?;
            }
        }
        Ok(())
    }

    /// A shape read from `path`: missing markers under the policy, then the
    /// range check. Returns the shape and the filled markers.
    ///
    /// # Errors
    /// As [`shape_policy`] and [`InputGuard::check_extent`].
    pub fn prepare_shape(&self, shape: Shape, path: &Path) -> Result<(Shape, Vec<usize>)> {
        let (shape, filled) =
            shape_policy(shape, self.kind, path, self.policy, self.fill(), &self.refs)?;
        self.check_extent(&shape, &path.display().to_string())?;
        Ok((shape, filled))
    }

    /// The far-off-code check of one code; prints a warning on stderr when
    /// the code lies beyond every training code.
    pub fn check_code(&self, z: &[f64], what: &str) -> Option<CodeCheck> {
        let (s, codes) = (self.stats.as_ref()?, self.train_codes.as_ref()?);
        let c = s.check_code(codes, z);
        if c.far_off {
            eprintln!(
                "warning: {what}: its code is far from the training codes: distance {:.4} to its {}-th nearest training code, {:.2}× the largest such distance among the training codes ({:.4}); the plan may leave the learned shape space",
                c.kth_distance, c.k, c.ratio, c.threshold
            );
        }
        Some(c)
    }

    /// The far-off-code check of many codes (e.g. trajectory frames): the
    /// indices of far-off rows, with one summary warning.
    pub fn far_off_rows(&self, z: &Mat, what: &str) -> Vec<usize> {
        let (Some(s), Some(codes)) = (self.stats.as_ref(), self.train_codes.as_ref()) else {
            return Vec::new();
        };
        let far: Vec<usize> = (0..z.rows)
            .filter(|&i| s.check_code(codes, z.row(i)).far_off)
            .collect();
        if !far.is_empty() {
            eprintln!(
                "warning: {what}: {} of {} codes lie farther from the training codes than any training code (first: {})",
                far.len(),
                z.rows,
                far[0]
            );
        }
        far
    }

    /// The extent measure's name and value of a shape.
    pub fn extent(&self, shape: &[[f64; 3]]) -> (String, f64) {
        let name = match self.kind {
            ShapeKind::Markers => "bar length",
            ShapeKind::Cloud => "cloud diameter",
        };
        (name.into(), lasesom_models::guard::extent(self.kind, shape))
    }
}
