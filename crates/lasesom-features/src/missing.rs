//! Missing markers: detection and reconstruction by least squares.
//!
//! A marker lost to occlusion is stored as NaN on all three axes. [`MarkerFill`]
//! reconstructs it in two stages:
//!
//! 1. **Fourier fit** ([`MarkerFill::fill`]): markers sit at fixed places along
//!    the bar, so each marker index has a parameter `l_j` (the mean normalised
//!    chord-length parameter of that marker over the complete shapes,
//!    [`MarkerFill::from_complete`]). The present markers are fitted by least
//!    squares in the cosine basis of Eq. 2's forth-and-back descriptor plus a
//!    linear term `l` (the cosine series alone represents the bar's near-linear
//!    run along its length poorly: on the bundled set the linear term halves
//!    the error) and the fit is evaluated at the missing parameters. This
//!    needs nothing but the shape; on 8 markers 71 mm apart it is coarse
//!    (25 mm RMS on the bundled set, where even the midpoint of the two
//!    neighbours of an interior marker is 25 mm off on bent bars).
//! 2. **Polish on reference shapes** ([`MarkerFill::fill_with`]): a local
//!    linear regression of each missing marker on the present markers over
//!    the `neighbours` complete reference shapes nearest in the present
//!    coordinates (ridge least squares through the same small solver as the
//!    Fourier fit), after translating the neighbours onto the query's present
//!    markers. 4.9 mm RMS on the bundled set, whose marker noise alone is
//!    2.6 mm (3-D). Used whenever enough complete reference shapes exist.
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
//! assert!(err < 0.015, "{err}"); // the Fourier fill alone is coarse (module docs)
//! ```

use serde::{Deserialize, Serialize};

use crate::arclength::chord_length_params;
use crate::error::{FeatureError, Result};
use crate::fourier::FourierConfig;
use crate::lstsq::solve_small;
use lasesom_core::{Point, Shape};

/// Harmonics of the fill used by default (chosen on the bundled bar set by
/// `tests/missing.rs`: the lowest fill error of N = 1…5 on 10 % hidden markers).
pub const DEFAULT_FILL_HARMONICS: usize = 3;

/// Complete reference shapes nearest to a holed shape used by the polish.
pub const DEFAULT_NEIGHBOURS: usize = 150;

/// Ridge of the polish per reference shape (m²): `λ = neighbours · RIDGE_PER_SHAPE`,
/// about (0.3 mm)² of prior variance.
const RIDGE_PER_SHAPE: f64 = 1e-7;

/// Complete shapes (no NaN) that the polish of [`MarkerFill::fill_with`] learns from.
#[derive(Clone, Debug, PartialEq)]
pub struct References {
    q: usize,
    /// Flattened complete shapes, `3q` values each.
    rows: Vec<Vec<f64>>,
}

impl References {
    /// The complete shapes among `shapes` (those with a NaN are skipped).
    pub fn new(shapes: &[Shape]) -> Self {
        let q = shapes.first().map_or(0, Vec::len);
        let rows = shapes
            .iter()
            .filter(|s| s.len() == q && s.iter().flatten().all(|v| v.is_finite()))
            .map(|s| s.iter().flatten().copied().collect())
            .collect();
        Self { q, rows }
    }

    /// Number of complete shapes.
    pub fn len(&self) -> usize {
        self.rows.len()
    }

    /// True without complete shapes.
    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }
}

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
    /// Harmonics the Fourier fit used (lowered when few markers are present).
    pub harmonics: usize,
    /// True when the polish on reference shapes replaced the Fourier fill.
    pub polished: bool,
}

/// Reconstructs missing markers by a least-squares Fourier fit (module docs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MarkerFill {
    /// Parameter `l_j ∈ [0, 1]` of every marker index.
    pub params: Vec<f64>,
    /// Harmonics `N` of the fit; lowered to `present − 2` (at least 1) so
    /// that the fit stays over-determined.
    pub harmonics: usize,
    /// Add a linear term `l` to the cosine basis (see the module docs).
    #[serde(default)]
    pub linear_trend: bool,
    /// Reference shapes of the polish ([`MarkerFill::fill_with`]).
    #[serde(default = "default_neighbours")]
    pub neighbours: usize,
}

fn default_neighbours() -> usize {
    DEFAULT_NEIGHBOURS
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
            linear_trend: true,
            neighbours: DEFAULT_NEIGHBOURS,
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
                polished: false,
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
        let trend = usize::from(self.linear_trend);
        let harmonics = self
            .harmonics
            .min(present.len().saturating_sub(2 + trend))
            .max(1);
        let cfg = FourierConfig::new(harmonics);
        let pts: Vec<Point> = present.iter().map(|&j| shape[j]).collect();
        let m = cfg.coeffs_per_axis() + trend;
        let row = |l: f64, out: &mut [f64]| {
            cfg.basis_into(l, &mut out[..m - trend]);
            if trend == 1 {
                out[m - 1] = l;
            }
        };
        let mut a = vec![0.0; pts.len() * m];
        for (r, &j) in present.iter().enumerate() {
            row(self.params[j], &mut a[r * m..(r + 1) * m]);
        }
        let mut coef = vec![0.0; m * 3];
        solve_small(&a, pts.len(), m, &pts, 0.0, &mut coef, &mut Vec::new())?;
        let mut out = shape.to_vec();
        let mut b = vec![0.0; m];
        for &j in &missing {
            row(self.params[j], &mut b);
            out[j] = std::array::from_fn(|c| (0..m).map(|i| b[i] * coef[i * 3 + c]).sum());
        }
        Ok(Filled {
            shape: out,
            filled: missing,
            harmonics,
            polished: false,
        })
    }

    /// [`MarkerFill::fill`], then the polish on `refs` (module docs) when at
    /// least `neighbours` complete reference shapes exist and they outnumber
    /// the regression's unknowns; otherwise the Fourier fill alone.
    ///
    /// # Shapes
    /// `shape` is `q × 3`; `refs` holds shapes of `q` markers.
    ///
    /// # Errors
    /// As [`MarkerFill::fill`]; [`FeatureError::SizeMismatch`] for references
    /// of another marker count.
    pub fn fill_with(&self, shape: &[Point], refs: &References) -> Result<Filled> {
        let mut f = self.fill(shape)?;
        if f.filled.is_empty() || refs.is_empty() {
            return Ok(f);
        }
        if refs.q != shape.len() {
            return Err(FeatureError::SizeMismatch {
                what: "markers of the fill's reference shapes".into(),
                expected: shape.len(),
                got: refs.q,
            });
        }
        let present: Vec<usize> = (0..shape.len()).filter(|j| !f.filled.contains(j)).collect();
        let unknowns = 1 + 3 * present.len();
        let k = self.neighbours.max(unknowns + 1);
        if refs.len() < k {
            return Ok(f);
        }
        let cols: Vec<usize> = present
            .iter()
            .flat_map(|&j| [3 * j, 3 * j + 1, 3 * j + 2])
            .collect();
        let flat: Vec<f64> = shape.iter().flatten().copied().collect();
        // neighbours by the distance of the present markers with their centroids
        // removed (the rig pose of each sample would otherwise dominate it)
        let cq = present_centroid(&flat, &present);
        let mut d: Vec<(f64, usize)> = refs
            .rows
            .iter()
            .enumerate()
            .map(|(r, x)| {
                let cr = present_centroid(x, &present);
                let dist = cols
                    .iter()
                    .map(|&c| (x[c] - cr[c % 3] - flat[c] + cq[c % 3]).powi(2))
                    .sum();
                (dist, r)
            })
            .collect();
        d.select_nth_unstable_by(k - 1, |a, b| a.0.total_cmp(&b.0));
        let aligned: Vec<Vec<f64>> = d[..k]
            .iter()
            .map(|&(_, r)| align_to(&refs.rows[r], &flat, &present))
            .collect();
        let nb: Vec<&Vec<f64>> = aligned.iter().collect();
        let mean: Vec<f64> = cols
            .iter()
            .map(|&c| nb.iter().map(|x| x[c]).sum::<f64>() / k as f64)
            .collect();
        // design rows [1, x_p − mean_p] of the neighbours, and of the query
        let m = unknowns;
        let row = |x: &[f64], out: &mut [f64]| {
            out[0] = 1.0;
            for (o, (&c, mu)) in out[1..].iter_mut().zip(cols.iter().zip(&mean)) {
                *o = x[c] - mu;
            }
        };
        let mut a = vec![0.0; k * m];
        for (i, x) in nb.iter().enumerate() {
            row(x, &mut a[i * m..(i + 1) * m]);
        }
        let mut query = vec![0.0; m];
        row(&flat, &mut query);
        let ridge = RIDGE_PER_SHAPE * k as f64;
        let mut coef = vec![0.0; m * 3];
        let mut scratch = Vec::new();
        for &j in &f.filled {
            let y: Vec<Point> = nb
                .iter()
                .map(|x| [x[3 * j], x[3 * j + 1], x[3 * j + 2]])
                .collect();
            solve_small(&a, k, m, &y, ridge, &mut coef, &mut scratch)?;
            f.shape[j] = std::array::from_fn(|c| (0..m).map(|i| query[i] * coef[i * 3 + c]).sum());
        }
        f.polished = true;
        Ok(f)
    }
}

/// The centroid of the markers `present` of a flattened shape.
fn present_centroid(flat: &[f64], present: &[usize]) -> Point {
    let n = present.len() as f64;
    std::array::from_fn(|c| present.iter().map(|&j| flat[3 * j + c]).sum::<f64>() / n)
}

/// A flattened reference shape translated onto the query: the centroid of its
/// markers `present` moved to the query's, so that the polish regresses shape on
/// shape, not the rig position of one sample on another's. (A rigid alignment by
/// Kabsch on the present markers measured worse on the bundled bar set, 5.31 against
/// 4.87 mm RMS on 10 % hidden markers: it also aligns away the variation of the
/// present markers the regression reads.)
///
/// # Shapes
/// `reference` and `query` are flattened `q × 3` shapes (`query` may hold NaN
/// outside `present`).
fn align_to(reference: &[f64], query: &[f64], present: &[usize]) -> Vec<f64> {
    let (cr, cq) = (
        present_centroid(reference, present),
        present_centroid(query, present),
    );
    reference
        .iter()
        .enumerate()
        .map(|(i, x)| x - cr[i % 3] + cq[i % 3])
        .collect()
}
