//! Goodness of fit of the Fourier descriptor: the coefficient of determination
//! `R² = 1 − Σ(y − f)² / Σ(y − ȳ)²` as the paper intends (its text drops the square).
//!
//! For one shape the sums run over all markers and the three axes, and `ȳ` is the
//! shape's centroid (the per-axis mean): the pooled, variance-weighted multi-output R².
//! A shape with zero spread (`Σ(y − ȳ)² = 0`) has an undefined R², reported as NaN;
//! class averages skip NaN entries.
//!
//! Three flavours:
//! * **fit**: at the markers used in the fit. With `q` markers and `m ≥ q` coefficients
//!   per axis the minimum-norm fit interpolates, so this is 1 (e.g. 8 markers, `N ≥ 4`
//!   closed or `N ≥ 7` forth-and-back) and says nothing about the curve between markers;
//! * **holdout** (leave-one-marker-out): for each marker `j`, fit on the other `q − 1`
//!   markers (at their parameters from the full shape) and predict marker `j`;
//!   `R² = 1 − Σ_j ‖y_j − f_{−j}(l_j)‖² / Σ_j ‖y_j − ȳ‖²`;
//! * **dense**: fit on the markers, evaluate on a dense reference curve of the same
//!   object (ordered from the same end), parametrised by its own normalised chord
//!   length. This assumes the markers span the curve end to end (for `Uniform`, that
//!   they are near-equally spaced along it).

use crate::arclength::chord_length_params;
use crate::error::{check_finite, FeatureError, Result};
use crate::fourier::{validate_batch, FourierBatch, FourierConfig, Periodisation};
use lasesom_core::{CoreError, Point, Shape};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// `R² = 1 − Σ‖y − f‖² / Σ‖y − ȳ‖²` of one shape (NaN when `y` has zero spread).
///
/// # Shapes
/// `y` and `f` are both `q × 3`.
///
/// # Errors
/// [`CoreError::Dim`](lasesom_core::CoreError::Dim) when they differ in length, [`FeatureError::Empty`]
/// when empty.
pub fn r2_score(y: &[Point], f: &[Point]) -> Result<f64> {
    if y.len() != f.len() {
        return Err(CoreError::Dim {
            what: "r2_score: predictions vs observations".into(),
            expected: y.len(),
            got: f.len(),
        }
        .into());
    }
    if y.is_empty() {
        return Err(FeatureError::Empty {
            what: "r2_score".into(),
        });
    }
    Ok(r2_unchecked(y, f))
}

fn r2_unchecked(y: &[Point], f: &[Point]) -> f64 {
    let n = y.len() as f64;
    let mut mean = [0.0; 3];
    for p in y {
        for c in 0..3 {
            mean[c] += p[c];
        }
    }
    mean.iter_mut().for_each(|v| *v /= n);
    let mut ss_res = 0.0;
    let mut ss_tot = 0.0;
    for (p, q) in y.iter().zip(f) {
        for c in 0..3 {
            ss_res += (p[c] - q[c]) * (p[c] - q[c]);
            ss_tot += (p[c] - mean[c]) * (p[c] - mean[c]);
        }
    }
    if ss_tot == 0.0 {
        f64::NAN
    } else {
        1.0 - ss_res / ss_tot
    }
}

/// Per-shape R² scores for one configuration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ShapeR2 {
    /// R² at the fitted markers, one per shape.
    pub fit: Vec<f64>,
    /// Leave-one-marker-out R², one per shape.
    pub holdout: Vec<f64>,
    /// R² on the dense reference curves, when given.
    pub dense: Option<Vec<f64>>,
}

/// R² of every shape (fit, leave-one-marker-out, and dense when `dense` is given).
///
/// # Shapes
/// `shapes`: `p` shapes of `q × 3` markers (`q ≥ 2`); `dense`: `p` curves of any length.
///
/// # Errors
/// The errors of [`FourierConfig::fit_batch`]; [`FeatureError::TooFewMarkers`] when
/// `q < 2`; [`CoreError::Dim`](lasesom_core::CoreError::Dim) when `dense` has another number of curves;
/// [`FeatureError::DegenerateCurve`] / [`FeatureError::NonFinite`] for a bad dense curve.
pub fn r2_per_shape(
    cfg: &FourierConfig,
    shapes: &[Shape],
    dense: Option<&[Shape]>,
) -> Result<ShapeR2> {
    let q = validate_batch("r2_per_shape", shapes)?;
    if q < 2 {
        return Err(FeatureError::TooFewMarkers {
            what: "leave-one-marker-out R²".into(),
            needed: 2,
            got: q,
        });
    }
    if let Some(d) = dense {
        check_dense(shapes, d)?;
    }
    let batch = cfg.fit_batch(shapes)?;
    let closed = cfg.periodic == Periodisation::Closed;
    let rows: Vec<Result<(f64, f64, Option<f64>)>> = (0..shapes.len())
        .into_par_iter()
        .map(|s| {
            let y = &shapes[s];
            let fit = r2_unchecked(y, &batch.reconstruct_markers(s));
            let holdout = holdout_r2(cfg, y, batch.params(s))?;
            let dense_r2 = match dense {
                Some(d) => Some(dense_r2(cfg, &batch, s, &d[s], closed)?),
                None => None,
            };
            Ok((fit, holdout, dense_r2))
        })
        .collect();
    let mut out = ShapeR2 {
        fit: Vec::new(),
        holdout: Vec::new(),
        dense: dense.map(|_| Vec::new()),
    };
    for r in rows {
        let (f, h, d) = r?;
        out.fit.push(f);
        out.holdout.push(h);
        if let (Some(v), Some(d)) = (out.dense.as_mut(), d) {
            v.push(d);
        }
    }
    Ok(out)
}

/// One dense reference curve per shape, each non-empty and finite.
fn check_dense(shapes: &[Shape], dense: &[Shape]) -> Result<()> {
    if dense.len() != shapes.len() {
        return Err(CoreError::Dim {
            what: "r2_per_shape: dense reference curves vs shapes".into(),
            expected: shapes.len(),
            got: dense.len(),
        }
        .into());
    }
    for (s, c) in dense.iter().enumerate() {
        if c.is_empty() {
            return Err(FeatureError::Empty {
                what: format!("r2_per_shape: dense curve {s}"),
            });
        }
        check_finite(&format!("r2_per_shape: dense curve {s}"), c)?;
    }
    Ok(())
}

/// Leave-one-marker-out R² of shape `y` with marker parameters `ls`: each
/// marker predicted by the fit to the other `q − 1`.
fn holdout_r2(cfg: &FourierConfig, y: &[Point], ls: &[f64]) -> Result<f64> {
    let q = y.len();
    let mut pred = Vec::with_capacity(q);
    let mut sub = Vec::with_capacity(q - 1);
    let mut sub_l = Vec::with_capacity(q - 1);
    let mut coeffs = vec![0.0; cfg.n_features()];
    let (mut a, mut scratch) = (Vec::new(), Vec::new());
    for j in 0..q {
        sub.clear();
        sub_l.clear();
        for i in (0..q).filter(|&i| i != j) {
            sub.push(y[i]);
            sub_l.push(ls[i]);
        }
        cfg.fit_with_params(&sub, &sub_l, &mut coeffs, &mut a, &mut scratch)?;
        pred.push(cfg.evaluate(&coeffs, ls[j]));
    }
    Ok(r2_unchecked(y, &pred))
}

/// R² of shape `s`'s fit on its dense reference curve `c`, parametrised by the
/// curve's own chord length.
fn dense_r2(
    cfg: &FourierConfig,
    batch: &FourierBatch,
    s: usize,
    c: &[Point],
    closed: bool,
) -> Result<f64> {
    let dl = chord_length_params(c, closed).map_err(|e| match e {
        FeatureError::DegenerateCurve { .. } => FeatureError::DegenerateCurve {
            what: format!("r2_per_shape: dense curve {s}"),
        },
        other => other,
    })?;
    Ok(r2_unchecked(c, &cfg.reconstruct(batch.coeffs.row(s), &dl)?))
}

/// Mean R² of one class as a function of the number of harmonics.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct R2Curve {
    /// Class label.
    pub class: usize,
    /// Shapes of this class.
    pub n_shapes: usize,
    /// Harmonics `N` evaluated.
    pub harmonics: Vec<usize>,
    /// Mean R² at the fitted markers, per `N`.
    pub r2_fit: Vec<f64>,
    /// Mean leave-one-marker-out R², per `N`.
    pub r2_holdout: Vec<f64>,
    /// Mean R² on the dense reference curves, per `N` (when given).
    pub r2_dense: Option<Vec<f64>>,
}

fn nan_mean(v: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = v
        .filter(|x| x.is_finite())
        .fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    if n == 0 {
        f64::NAN
    } else {
        s / n as f64
    }
}

/// R² curves per class (the paper's Fig. 4a): for each `N` in `harmonics`, the mean
/// per-shape R² (fit, leave-one-marker-out, dense) over the shapes of each class.
/// Classes are returned in ascending label order; labels with no shapes are skipped.
///
/// # Shapes
/// `shapes`: `p` shapes of `q × 3`; `labels`: `p` class labels; `dense`: `p` curves.
///
/// # Errors
/// [`CoreError::Dim`](lasesom_core::CoreError::Dim) when `labels` has another length; the errors of
/// [`r2_per_shape`].
pub fn r2_curves(
    base: &FourierConfig,
    harmonics: &[usize],
    shapes: &[Shape],
    labels: &[usize],
    dense: Option<&[Shape]>,
) -> Result<Vec<R2Curve>> {
    if labels.len() != shapes.len() {
        return Err(CoreError::Dim {
            what: "r2_curves: labels vs shapes".into(),
            expected: shapes.len(),
            got: labels.len(),
        }
        .into());
    }
    let mut classes: Vec<usize> = labels.to_vec();
    classes.sort_unstable();
    classes.dedup();
    let mut curves: Vec<R2Curve> = classes
        .iter()
        .map(|&c| R2Curve {
            class: c,
            n_shapes: labels.iter().filter(|&&l| l == c).count(),
            harmonics: harmonics.to_vec(),
            r2_fit: Vec::new(),
            r2_holdout: Vec::new(),
            r2_dense: dense.map(|_| Vec::new()),
        })
        .collect();
    for &n in harmonics {
        let r = r2_per_shape(&base.with_harmonics(n), shapes, dense)?;
        for cur in curves.iter_mut() {
            let sel = || {
                labels
                    .iter()
                    .enumerate()
                    .filter(|(_, &l)| l == cur.class)
                    .map(|(i, _)| i)
            };
            cur.r2_fit.push(nan_mean(sel().map(|i| r.fit[i])));
            cur.r2_holdout.push(nan_mean(sel().map(|i| r.holdout[i])));
            if let (Some(v), Some(d)) = (cur.r2_dense.as_mut(), r.dense.as_ref()) {
                v.push(nan_mean(sel().map(|i| d[i])));
            }
        }
    }
    Ok(curves)
}
