//! Input guards for shapes from real rigs: the statistics recorded in
//! `model.json` at training time ([`InputStats`]) and the two checks that use
//! them.
//!
//! * **Units and range** ([`InputStats::check_extent`]): a shape whose extent
//!   (bar length through the present markers; cloud bounding-box diagonal)
//!   lies more than [`EXTENT_FACTOR`] outside the training range is refused,
//!   with the likely cause (millimetres, centimetres, inches … against metres).
//! * **Far-off codes** ([`InputStats::check_code`]): the Euclidean distance of
//!   a code to its `k`-th nearest training code, compared with the same
//!   distance of every training code to its `k`-th nearest *other* training
//!   code. A code beyond the largest training value is flagged (planned, but
//!   with a warning).
//!
//! Missing markers (NaN) are skipped by the extent; the fill parameters for
//! them ([`lasesom_features::MarkerFill`]) are recorded here too.

use std::path::Path;

use lasesom_core::{Mat, Point, ShapeKind};
use lasesom_features::MarkerFill;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::checkpoint::{self, LATENT, MODEL_JSON};
use crate::{LatentModel, ModelError, ModelMeta};

/// A shape whose extent lies outside `[min / EXTENT_FACTOR, max · EXTENT_FACTOR]`
/// of the training extents is refused.
pub const EXTENT_FACTOR: f64 = 5.0;

/// `k` of the far-off-code check.
pub const CODE_K: usize = 5;

/// Training codes used for the code-distance distribution (evenly strided
/// beyond this many).
const MAX_REFERENCE_CODES: usize = 4000;

/// Statistics of the training inputs, saved in `model.json` (`input_stats`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct InputStats {
    /// What the extent measures: `"bar length"` or `"cloud diameter"`.
    pub extent_measure: String,
    /// Smallest training extent (metres).
    pub extent_min: f64,
    /// Median training extent (metres).
    pub extent_median: f64,
    /// Largest training extent (metres).
    pub extent_max: f64,
    /// Refusal factor (see [`EXTENT_FACTOR`]).
    pub extent_factor: f64,
    /// `k` of the code-distance check.
    pub code_k: usize,
    /// Training codes whose `k`-th-neighbour distance was measured.
    pub code_samples: usize,
    /// Median of the training codes' `k`-th-nearest-neighbour distances.
    pub code_dist_p50: f64,
    /// 99th percentile of those distances.
    pub code_dist_p99: f64,
    /// Largest of those distances: the flagging threshold.
    pub code_dist_max: f64,
    /// Marker parameters for filling missing markers (marker models only).
    #[serde(default)]
    pub marker_fill: Option<MarkerFill>,
}

/// Result of [`InputStats::check_code`], as recorded in `plan.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CodeCheck {
    /// Distance of the code to its `k`-th nearest training code.
    pub kth_distance: f64,
    /// `k`.
    pub k: usize,
    /// Fraction of training codes whose own `k`-th-neighbour distance is
    /// smaller (1.0: farther out than every training code), from the recorded
    /// quantiles: exact at 0.5, 0.99 and 1.0, interpolated between.
    pub training_quantile: f64,
    /// The flagging threshold (largest training distance).
    pub threshold: f64,
    /// `kth_distance / threshold`.
    pub ratio: f64,
    /// True when the code lies beyond every training code.
    pub far_off: bool,
}

/// The extent of a shape (metres): the polyline length through the present
/// markers, or the bounding-box diagonal of a cloud. NaN markers are skipped.
///
/// # Shapes
/// `shape` is `n × 3`.
pub fn extent(kind: ShapeKind, shape: &[Point]) -> f64 {
    let pts: Vec<&Point> = shape
        .iter()
        .filter(|p| p.iter().all(|v| v.is_finite()))
        .collect();
    let d = |a: &Point, b: &Point| {
        ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
    };
    match kind {
        ShapeKind::Markers => pts.windows(2).map(|w| d(w[0], w[1])).sum(),
        ShapeKind::Cloud => {
            let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
            for p in &pts {
                for c in 0..3 {
                    lo[c] = lo[c].min(p[c]);
                    hi[c] = hi[c].max(p[c]);
                }
            }
            if pts.is_empty() {
                0.0
            } else {
                d(&lo, &hi)
            }
        }
    }
}

fn measure_name(kind: ShapeKind) -> &'static str {
    match kind {
        ShapeKind::Markers => "bar length",
        ShapeKind::Cloud => "cloud diameter",
    }
}

/// The likely cause of an extent `ratio` times the training median.
fn likely_cause(ratio: f64) -> String {
    const UNITS: [(f64, &str); 4] = [
        (1000.0, "millimetres"),
        (100.0, "centimetres"),
        (1000.0 / 25.4, "inches"),
        (1000.0 / 304.8, "feet"),
    ];
    for (f, unit) in UNITS {
        if (ratio / f).ln().abs() < 2f64.ln() {
            return format!("looks like {unit}; the model was trained in metres");
        }
        if (ratio * f).ln().abs() < 2f64.ln() {
            return format!(
                "looks like metres given to a model trained in {unit} (or the shape is scaled down by {f:.0})"
            );
        }
    }
    "no unit conversion explains it: another object, a scaling error, or a broken file".into()
}

/// Sorted-distance quantile by linear interpolation.
fn quantile(sorted: &[f64], q: f64) -> f64 {
    let x = q * (sorted.len() - 1) as f64;
    let (i, f) = (x.floor() as usize, x - x.floor());
    let j = (i + 1).min(sorted.len() - 1);
    sorted[i] + f * (sorted[j] - sorted[i])
}

/// Distance from `z` to its `k`-th nearest row of `codes`, skipping row `skip`.
fn kth_distance(codes: &Mat, z: &[f64], k: usize, skip: Option<usize>) -> f64 {
    let mut best = vec![f64::INFINITY; k];
    for i in 0..codes.rows {
        if Some(i) == skip {
            continue;
        }
        let d2: f64 = codes
            .row(i)
            .iter()
            .zip(z)
            .map(|(a, b)| (a - b) * (a - b))
            .sum();
        if d2 < best[k - 1] {
            let pos = best.partition_point(|&b| b <= d2);
            best.insert(pos, d2);
            best.pop();
        }
    }
    best[k - 1].sqrt()
}

impl InputStats {
    /// Computes the statistics of training `shapes` and their `codes`.
    ///
    /// # Shapes
    /// `shapes`: `p` shapes; `codes`: `p × k`.
    ///
    /// # Errors
    /// [`ModelError::InvalidData`] for fewer than `CODE_K + 1` shapes, codes of
    /// another count than shapes, or non-finite codes.
    pub fn compute(
        kind: ShapeKind,
        shapes: &[Vec<Point>],
        codes: &Mat,
    ) -> Result<InputStats, ModelError> {
        if shapes.len() != codes.rows {
            return Err(ModelError::InvalidData(format!(
                "input statistics: {} shapes but {} codes",
                shapes.len(),
                codes.rows
            )));
        }
        if codes.data.iter().any(|v| !v.is_finite()) {
            return Err(ModelError::InvalidData(
                "input statistics: non-finite training codes".into(),
            ));
        }
        let k = CODE_K.min(codes.rows.saturating_sub(1));
        if k == 0 {
            return Err(ModelError::InvalidData(
                "input statistics: need at least 2 shapes".into(),
            ));
        }
        let mut ext: Vec<f64> = shapes.par_iter().map(|s| extent(kind, s)).collect();
        ext.sort_by(f64::total_cmp);
        let stride = codes.rows.div_ceil(MAX_REFERENCE_CODES).max(1);
        let idx: Vec<usize> = (0..codes.rows).step_by(stride).collect();
        let mut dist: Vec<f64> = idx
            .par_iter()
            .map(|&i| kth_distance(codes, codes.row(i), k, Some(i)))
            .collect();
        dist.sort_by(f64::total_cmp);
        Ok(InputStats {
            extent_measure: measure_name(kind).into(),
            extent_min: ext[0],
            extent_median: quantile(&ext, 0.5),
            extent_max: ext[ext.len() - 1],
            extent_factor: EXTENT_FACTOR,
            code_k: k,
            code_samples: dist.len(),
            code_dist_p50: quantile(&dist, 0.5),
            code_dist_p99: quantile(&dist, 0.99),
            code_dist_max: dist[dist.len() - 1],
            marker_fill: None,
        })
    }

    /// Refuses a shape whose extent lies outside the training range by more
    /// than [`InputStats::extent_factor`]; `what` names the input (a file, or
    /// "trajectory frame 12 of …").
    ///
    /// # Errors
    /// [`ModelError::OutOfRange`] naming `what`, the measured extent, the
    /// expected range and the likely cause.
    pub fn check_extent(
        &self,
        kind: ShapeKind,
        shape: &[Point],
        what: &str,
    ) -> Result<(), ModelError> {
        let e = extent(kind, shape);
        let lo = self.extent_min / self.extent_factor;
        let hi = self.extent_max * self.extent_factor;
        if e >= lo && e <= hi {
            return Ok(());
        }
        let ratio = e / self.extent_median;
        Err(ModelError::OutOfRange(format!(
            "{what}: {} {e:.6} is {} the model's range: training shapes measure {:.4} to {:.4} m (median {:.4} m), accepted {lo:.4} to {hi:.4} m (a factor {} either way); it is {ratio:.3e} times the median: {}",
            self.extent_measure,
            if e < lo { "below" } else { "above" },
            self.extent_min,
            self.extent_max,
            self.extent_median,
            self.extent_factor,
            likely_cause(ratio)
        )))
    }

    /// Compares a code's distance to its `k`-th nearest training code with
    /// the training distribution of that distance.
    ///
    /// # Shapes
    /// `training`: `p × k` training codes; `z`: `k` entries.
    pub fn check_code(&self, training: &Mat, z: &[f64]) -> CodeCheck {
        let k = self.code_k.min(training.rows).max(1);
        let d = kth_distance(training, z, k, None);
        let pts = [
            (0.0, 0.0),
            (0.5, self.code_dist_p50),
            (0.99, self.code_dist_p99),
            (1.0, self.code_dist_max),
        ];
        let training_quantile = if d >= self.code_dist_max {
            1.0
        } else {
            pts.windows(2).find(|w| d <= w[1].1).map_or(1.0, |w| {
                let span = (w[1].1 - w[0].1).max(1e-300);
                w[0].0 + (w[1].0 - w[0].0) * ((d - w[0].1) / span).clamp(0.0, 1.0)
            })
        };
        let threshold = self.code_dist_max;
        CodeCheck {
            kth_distance: d,
            k,
            training_quantile,
            threshold,
            ratio: d / threshold.max(1e-300),
            far_off: d > threshold,
        }
    }
}

/// Computes [`InputStats`] for the checkpoint in `out` (its `latent.npy`
/// holds the codes of `shapes`) and writes them into its `model.json`;
/// `marker_fill` is stored alongside. Returns the statistics.
///
/// # Errors
/// Unreadable checkpoint files; those of [`InputStats::compute`].
pub fn record(
    out: &Path,
    shapes: &[Vec<Point>],
    marker_fill: Option<MarkerFill>,
) -> Result<InputStats, ModelError> {
    let mut meta: ModelMeta = checkpoint::read_json(out, MODEL_JSON)?;
    let codes = read_codes(out)?;
    let mut stats = InputStats::compute(meta.features.shape_kind(), shapes, &codes)?;
    stats.marker_fill = marker_fill;
    meta.input_stats = Some(stats.clone());
    checkpoint::write_json(out, MODEL_JSON, &meta)?;
    Ok(stats)
}

/// Harmonics of the missing-marker fill recorded by [`record_for`].
pub const FILL_HARMONICS: usize = lasesom_features::missing::DEFAULT_FILL_HARMONICS;

/// [`record`] for a training data set: marker models also store the
/// [`MarkerFill`] of its shapes (harmonics [`FILL_HARMONICS`]).
///
/// # Errors
/// As [`record`].
pub fn record_for(out: &Path, data: &lasesom_data::Dataset) -> Result<InputStats, ModelError> {
    let fill = match data.kind {
        ShapeKind::Markers => MarkerFill::from_complete(&data.shapes, FILL_HARMONICS).ok(),
        ShapeKind::Cloud => None,
    };
    record(out, &data.shapes, fill)
}

fn read_codes(dir: &Path) -> Result<Mat, ModelError> {
    let path = dir.join(LATENT);
    let a = lasesom_data::npy::read_f64(&path).map_err(|e| ModelError::data(&path, e))?;
    match a.shape.as_slice() {
        [p, k] => Ok(Mat::new(*p, *k, a.data)?),
        s => Err(ModelError::ckpt(
            &path,
            format!("expected a (p, k) array, got shape {s:?}"),
        )),
    }
}

impl LatentModel {
    /// The training statistics of `model.json` (`None` for checkpoints
    /// written before they were recorded).
    pub fn input_stats(&self) -> Option<&InputStats> {
        self.meta().input_stats.as_ref()
    }

    /// The training codes (`latent.npy` of the checkpoint folder).
    ///
    /// # Errors
    /// [`ModelError::Checkpoint`] when the model has no folder or the file is
    /// unreadable.
    pub fn training_codes(&self) -> Result<Mat, ModelError> {
        let dir = self.dir().ok_or_else(|| {
            ModelError::ckpt(LATENT, "the model was not loaded from a checkpoint folder")
        })?;
        read_codes(dir)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bar(len: f64) -> Vec<Point> {
        (0..8).map(|j| [len * j as f64 / 7.0, 0.0, 0.0]).collect()
    }

    fn stats() -> InputStats {
        let shapes: Vec<Vec<Point>> = (0..40).map(|i| bar(0.45 + 0.0025 * i as f64)).collect();
        let codes = Mat::from_rows(
            &(0..40)
                .map(|i| vec![i as f64 * 0.1, 0.0])
                .collect::<Vec<_>>(),
        );
        InputStats::compute(ShapeKind::Markers, &shapes, &codes).unwrap()
    }

    #[test]
    fn extent_of_a_bar_and_a_cloud() {
        assert!((extent(ShapeKind::Markers, &bar(0.5)) - 0.5).abs() < 1e-12);
        let mut b = bar(0.5);
        b[3] = [f64::NAN; 3]; // skipped: the polyline jumps over it
        assert!((extent(ShapeKind::Markers, &b) - 0.5).abs() < 1e-12);
        let cloud = vec![[0.0, 0.0, 0.0], [3.0, 4.0, 0.0], [1.0, 1.0, 0.0]];
        assert!((extent(ShapeKind::Cloud, &cloud) - 5.0).abs() < 1e-12);
    }

    #[test]
    fn millimetres_are_refused_with_the_cause() {
        let s = stats();
        assert!((s.extent_min - 0.45).abs() < 1e-12 && (s.extent_max - 0.5475).abs() < 1e-12);
        s.check_extent(ShapeKind::Markers, &bar(0.5), "ok.npy")
            .unwrap();
        // within the factor of 5: accepted
        s.check_extent(ShapeKind::Markers, &bar(2.0), "big.npy")
            .unwrap();
        let mm: Vec<Point> = bar(0.5).iter().map(|p| p.map(|v| v * 1000.0)).collect();
        let e = s
            .check_extent(ShapeKind::Markers, &mm, "mm.npy")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("mm.npy") && e.contains("bar length 500.0"),
            "{e}"
        );
        assert!(
            e.contains("looks like millimetres; the model was trained in metres"),
            "{e}"
        );
        let cm: Vec<Point> = bar(0.5).iter().map(|p| p.map(|v| v * 100.0)).collect();
        let e = s
            .check_extent(ShapeKind::Markers, &cm, "cm.npy")
            .unwrap_err()
            .to_string();
        assert!(e.contains("centimetres"), "{e}");
        let tiny: Vec<Point> = bar(0.5).iter().map(|p| p.map(|v| v / 1000.0)).collect();
        let e = s
            .check_extent(ShapeKind::Markers, &tiny, "t.npy")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("below") && e.contains("trained in millimetres"),
            "{e}"
        );
    }

    #[test]
    fn code_distance_against_the_training_distribution() {
        let s = stats();
        // codes on a line with spacing 0.1: the 5th neighbour of an inner code is
        // 0.3 away, of an end code 0.5 away (the largest)
        assert!((s.code_dist_max - 0.5).abs() < 1e-12, "{}", s.code_dist_max);
        assert!((s.code_dist_p50 - 0.3).abs() < 1e-12, "{}", s.code_dist_p50);
        let codes = Mat::from_rows(
            &(0..40)
                .map(|i| vec![i as f64 * 0.1, 0.0])
                .collect::<Vec<_>>(),
        );
        let inside = s.check_code(&codes, &[2.05, 0.0]);
        assert!(
            !inside.far_off && inside.training_quantile < 0.6,
            "{inside:?}"
        );
        let far = s.check_code(&codes, &[2.0, 3.0]);
        assert!(
            far.far_off && far.training_quantile == 1.0 && far.ratio > 6.0,
            "{far:?}"
        );
    }
}
