//! Missing markers: detection and reconstruction by a least-squares Fourier fit.
//!
//! A marker lost to occlusion is stored as NaN on all three axes. [`MarkerFill`]
//! reconstructs it from the markers that are present: markers sit at fixed
//! places along the bar, so each marker index has a parameter `l_j` along the
//! bar (the mean normalised chord-length parameter of that marker over the
//! complete shapes, [`MarkerFill::from_complete`]). The present markers are
//! fitted by the Fourier descriptor of Eq. 2 at their parameters (the same
//! least-squares solver as [`crate::FourierConfig::fit`]), and the series is
//! evaluated at the missing markers' parameters.
//!
//! # Example
//! ```
//! use lasesom_features::MarkerFill;
//! let bar = |a: f64| -> Vec<[f64; 3]> {
//!     (0..8).map(|j| { let t = j as f64 / 7.0; [0.5 * t, 0.0, a * (std::f64::consts::PI * t).sin()] }).collect()
//! };
//! let fill = MarkerFill::from_complete(&[bar(0.05), bar(0.1)], 3).unwrap();
//! let mut hole = bar(0.08);
//! let truth = hole[3];
//! hole[3] = [f64::NAN; 3];
//! let f = fill.fill(&hole).unwrap();
//! assert_eq!(f.filled, vec![3]);
//! let err = (0..3).map(|c| (f.shape[3][c] - truth[c]).powi(2)).sum::<f64>().sqrt();
//! assert!(err < 2e-3, "{err}");
//! ```

use serde::{Deserialize, Serialize};

use crate::arclength::chord_length_params;
use crate::error::{FeatureError, Result};
use crate::fourier::FourierConfig;
use lasesom_core::{Point, Shape};

/// Indices of the missing markers of a shape (x, y and z all NaN).
///
/// # Shapes
/// `shape` is `q × 3`.
///
/// # Errors
/// [`FeatureError::NonFinite`] for a marker that is NaN on some axes only, or
/// infinite.
pub fn missing_markers(shape: &[Point]) -> Result<Vec<usize>> {
    let mut out = Vec::new();
    for (j, p) in shape.iter().enumerate() {
        let nan = p.iter().filter(|v| v.is_nan()).count();
        if nan == 3 {
            out.push(j);
        } else if let Some(axis) = p.iter().position(|v| !v.is_finite()) {
            return Err(FeatureError::NonFinite {
                what: "marker (a missing marker must be NaN on x, y and z)".into(),
                index: j,
                axis,
            });
        }
    }
    Ok(out)
}

/// A shape with its missing markers reconstructed.
#[derive(Clone, Debug, PartialEq)]
pub struct Filled {
    /// All `q` markers, the missing ones replaced.
    pub shape: Shape,
    /// Indices of the markers that were filled.
    pub filled: Vec<usize>,
    /// Harmonics the fit used (lowered when few markers are present).
    pub harmonics: usize,
}

/// Reconstructs missing markers by a least-squares Fourier fit (module docs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MarkerFill {
    /// Parameter `l_j ∈ [0, 1]` of every marker index.
    pub params: Vec<f64>,
    /// Harmonics `N` of the fit; lowered to `present − 2` (at least 1) so
    /// that the fit stays over-determined.
    pub harmonics: usize,
}

impl MarkerFill {
    /// The marker parameters from complete shapes: the mean of their
    /// normalised chord-length parameters per marker index. Shapes with a
    /// missing (NaN) marker are skipped.
    ///
    /// # Shapes
    /// `shapes`: `p` shapes of `q × 3`.
    ///
    /// # Errors
    /// [`FeatureError::Empty`] when no shape is complete,
    /// [`FeatureError::SizeMismatch`] for shapes of different marker counts,
    /// [`FeatureError::TooFewMarkers`] for fewer than 3 markers, and the errors
    /// of [`chord_length_params`].
    pub fn from_complete(shapes: &[Shape], harmonics: usize) -> Result<Self> {
        let q = shapes.first().map_or(0, Vec::len);
        if q < 3 {
            return Err(FeatureError::TooFewMarkers {
                what: "missing-marker fill".into(),
                needed: 3,
                got: q,
            });
        }
        let mut sum = vec![0.0; q];
        let mut n = 0usize;
        for s in shapes {
            if s.len() != q {
                return Err(FeatureError::SizeMismatch {
                    what: "markers per shape (missing-marker fill)".into(),
                    expected: q,
                    got: s.len(),
                });
            }
            if s.iter().flatten().any(|v| v.is_nan()) {
                continue;
            }
            for (a, l) in sum.iter_mut().zip(chord_length_params(s, false)?) {
                *a += l;
            }
            n += 1;
        }
        if n == 0 {
            return Err(FeatureError::Empty {
                what: "missing-marker fill: complete shapes".into(),
            });
        }
        Ok(Self {
            params: sum.into_iter().map(|a| a / n as f64).collect(),
            harmonics,
        })
    }

    /// Fills the missing markers of one shape (a complete shape comes back
    /// unchanged, with `filled` empty).
    ///
    /// # Shapes
    /// `shape` is `q × 3` with `q = params.len()`.
    ///
    /// # Errors
    /// [`FeatureError::SizeMismatch`] for another marker count,
    /// [`FeatureError::NonFinite`] for a partly NaN or infinite marker,
    /// [`FeatureError::TooFewMarkers`] when fewer than 3 markers are present.
    pub fn fill(&self, shape: &[Point]) -> Result<Filled> {
        let q = self.params.len();
        if shape.len() != q {
            return Err(FeatureError::SizeMismatch {
                what: "markers in the shape vs the fill's marker parameters".into(),
                expected: q,
                got: shape.len(),
            });
        }
        let missing = missing_markers(shape)?;
        if missing.is_empty() {
            return Ok(Filled {
                shape: shape.to_vec(),
                filled: missing,
                harmonics: 0,
            });
        }
        let present: Vec<usize> = (0..q).filter(|j| !missing.contains(j)).collect();
        if present.len() < 3 {
            return Err(FeatureError::TooFewMarkers {
                what: "missing-marker fill (markers present)".into(),
                needed: 3,
                got: present.len(),
            });
        }
        let harmonics = self.harmonics.min(present.len() - 2).max(1);
        let cfg = FourierConfig::new(harmonics);
        let pts: Vec<Point> = present.iter().map(|&j| shape[j]).collect();
        let ls: Vec<f64> = present.iter().map(|&j| self.params[j]).collect();
        let mut coeffs = vec![0.0; cfg.n_features()];
        cfg.fit_with_params(&pts, &ls, &mut coeffs, &mut Vec::new(), &mut Vec::new())?;
        let mut out = shape.to_vec();
        for &j in &missing {
            out[j] = cfg.evaluate(&coeffs, self.params[j]);
        }
        Ok(Filled {
            shape: out,
            filled: missing,
            harmonics,
        })
    }
}
