//! Missing markers: detection and reconstruction.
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
//! 2. **Polish by a local shape prior** ([`MarkerFill::fill_with`]): the
//!    [`MarkerFill::neighbours`] reference shapes nearest to the query by its
//!    present markers (centroids of those markers removed; each neighbour
//!    translated onto the query), weighted by `exp(−d²/h)` (`h` their median
//!    squared distance), give a local Gaussian prior of shapes: a probabilistic
//!    PCA of [`MarkerFill::rank`] components, its noise variance σ² the mean
//!    discarded eigenvalue. The missing markers are its conditional mean given
//!    the present coordinates, `μ_m + W_m (W_pᵀW_p + σ²I)⁻¹ W_pᵀ (x_p − μ_p)`,
//!    which also discounts the marker noise of the present markers. A second
//!    pass picks the neighbours again by all markers of the first pass's fill.
//!    [`MarkerFill::fill_all`] fills a whole data set in two rounds so that the
//!    holed shapes join the references (an EM step), and
//!    [`MarkerFill::tune`] picks the rank and the neighbourhood by the error
//!    on complete shapes with markers hidden ([`FillEstimate`]).
//!
//! Why this prior: measured on 10 % hidden markers (`tests/missing.rs`, 3-D RMS,
//! overall / interior / ends), it gives 4.67 / 3.79 / 6.70 mm on the bundled
//! set (marker noise 2.60 mm) where the former polish, a ridge regression of
//! each missing marker on the 21 present coordinates over its 150 nearest
//! complete shapes, gave 4.87 / 4.04 / 6.84 mm, and 7.92 / 6.52 / 11.09 mm
//! against 8.66 / 7.11 / 12.15 mm on `bar-dev` (the development set) (noise 4.33 mm, a fifth of
//! the shapes). The PPCA keeps the prior to the few directions the neighbours
//! vary in and treats the rest as marker noise, where the regression fitted 22
//! coefficients per coordinate to 150 noisy shapes; the kernel weights, the
//! second pass and the second round each took off a little more. What did not
//! help (prototyped on another seed of the hiding): one global PPCA of the complete shapes (6.4 mm:
//! seven bar classes do not lie in one linear space), the same after a Kabsch
//! alignment onto their Procrustes mean (worse still: a near-straight bar's
//! roll is undetermined, and shapes of different classes align by up to 180°),
//! Kabsch alignment of each neighbour onto the query (worse, most with few
//! markers left), a mixture of PPCA fitted by EM, kernel ridge regression,
//! denoised references, and rotated copies of the references. An oracle, the
//! same prior learnt from the simulator's noise-free shapes, reaches 4.57 mm
//! on the bundled set's hidden markers: what is left is the noise of the
//! present markers, not the prior.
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

mod local;
pub mod tune;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::arclength::chord_length_params;
use crate::error::{FeatureError, Result};
use crate::fourier::FourierConfig;
use crate::lstsq::solve_small;
use lasesom_core::{CoreError, Point, Shape};
pub use tune::FillEstimate;

/// Harmonics of the fill used by default (chosen on the bundled bar set by
/// `tests/missing.rs`: the lowest fill error of N = 1…5 on 10 % hidden markers).
pub const DEFAULT_FILL_HARMONICS: usize = 3;

/// Reference shapes in the neighbourhood of the local prior by default (the
/// middle of [`tune::NEIGHBOURS`]).
pub const DEFAULT_NEIGHBOURS: usize = 150;

/// Components of the local PPCA prior by default (the choice of
/// [`MarkerFill::tune`] on the bundled bar set and on `bar-dev` (the development set)).
pub const DEFAULT_RANK: usize = 8;

/// Complete reference shapes the polish needs (fewer: the Fourier fill alone).
pub const MIN_REFERENCES: usize = 20;

/// The shapes (no NaN) that the polish of [`MarkerFill::fill_with`] learns from.
#[derive(Clone, Debug, PartialEq)]
pub struct References {
    q: usize,
    /// Flattened shapes one after another, `3q` values each.
    data: Vec<f64>,
    /// Index of each shape in the shapes it was taken from.
    ids: Vec<usize>,
}

impl References {
    /// The complete shapes among `shapes` (those with a NaN are skipped).
    pub fn new(shapes: &[Shape]) -> Self {
        let indexed: Vec<(usize, &Shape)> = shapes.iter().enumerate().collect();
        Self::from_indexed(&indexed)
    }

    /// The complete shapes among `(id, shape)` pairs.
    fn from_indexed(shapes: &[(usize, &Shape)]) -> Self {
        let q = shapes.first().map_or(0, |(_, s)| s.len());
        let complete: Vec<&(usize, &Shape)> = shapes
            .iter()
            .filter(|(_, s)| s.len() == q && s.iter().flatten().all(|v| v.is_finite()))
            .collect();
        Self {
            q,
            data: complete
                .iter()
                .flat_map(|(_, s)| s.iter().flatten().copied())
                .collect(),
            ids: complete.iter().map(|(i, _)| *i).collect(),
        }
    }

    /// Number of complete shapes.
    pub fn len(&self) -> usize {
        self.ids.len()
    }

    /// True without complete shapes.
    pub fn is_empty(&self) -> bool {
        self.ids.is_empty()
    }

    /// The flattened shape `r`.
    fn row(&self, r: usize) -> &[f64] {
        &self.data[3 * self.q * r..3 * self.q * (r + 1)]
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

/// Reconstructs missing markers: a least-squares Fourier fit, polished by a
/// local shape prior learnt from reference shapes (module docs).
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
    /// Reference shapes in the neighbourhood of the polish ([`MarkerFill::fill_with`]).
    #[serde(default = "default_neighbours")]
    pub neighbours: usize,
    /// Components of the polish's local PPCA prior.
    #[serde(default = "default_rank")]
    pub rank: usize,
}

fn default_neighbours() -> usize {
    DEFAULT_NEIGHBOURS
}

fn default_rank() -> usize {
    DEFAULT_RANK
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
    /// [`CoreError::Dim`](lasesom_core::CoreError::Dim) for shapes of different marker counts,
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
                return Err(CoreError::Dim {
                    what: "markers per shape (missing-marker fill)".into(),
                    expected: q,
                    got: s.len(),
                }
                .into());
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
            rank: DEFAULT_RANK,
        })
    }

    /// Fills the missing markers of one shape (a complete shape comes back
    /// unchanged, with `filled` empty).
    ///
    /// # Shapes
    /// `shape` is `q × 3` with `q = params.len()`.
    ///
    /// # Errors
    /// [`CoreError::Dim`](lasesom_core::CoreError::Dim) for another marker count,
    /// [`FeatureError::NonFinite`] for a partly NaN or infinite marker,
    /// [`FeatureError::TooFewMarkers`] when fewer than 3 markers are present.
    pub fn fill(&self, shape: &[Point]) -> Result<Filled> {
        let q = self.params.len();
        if shape.len() != q {
            return Err(CoreError::Dim {
                what: "markers in the shape vs the fill's marker parameters".into(),
                expected: q,
                got: shape.len(),
            }
            .into());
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
    /// least [`MIN_REFERENCES`] complete reference shapes exist; otherwise the
    /// Fourier fill alone.
    ///
    /// # Shapes
    /// `shape` is `q × 3`; `refs` holds shapes of `q` markers.
    ///
    /// # Errors
    /// As [`MarkerFill::fill`]; [`CoreError::Dim`](lasesom_core::CoreError::Dim) for references
    /// of another marker count; [`FeatureError::Numerical`] for a singular
    /// local posterior.
    pub fn fill_with(&self, shape: &[Point], refs: &References) -> Result<Filled> {
        self.fill_skipping(shape, refs, None)
    }

    /// [`MarkerFill::fill_with`] without the reference of id `skip`.
    fn fill_skipping(
        &self,
        shape: &[Point],
        refs: &References,
        skip: Option<usize>,
    ) -> Result<Filled> {
        let mut f = self.fill(shape)?;
        if f.filled.is_empty() || refs.len() < MIN_REFERENCES {
            return Ok(f);
        }
        if refs.q != shape.len() {
            return Err(CoreError::Dim {
                what: "markers of the fill's reference shapes".into(),
                expected: shape.len(),
                got: refs.q,
            }
            .into());
        }
        let present: Vec<usize> = (0..shape.len()).filter(|j| !f.filled.contains(j)).collect();
        let flat: Vec<f64> = f.shape.iter().flatten().copied().collect();
        let out = local::polish(refs, &flat, &present, &f.filled, self.local(), skip)?;
        for &j in &f.filled {
            f.shape[j] = [out[3 * j], out[3 * j + 1], out[3 * j + 2]];
        }
        f.polished = true;
        Ok(f)
    }

    /// Fills every shape of a data set, in two rounds (an EM step): first each
    /// holed shape on the complete ones ([`MarkerFill::fill_with`]), then again on
    /// all shapes of the first round (complete and filled, the shape itself left
    /// out), so that shapes with holes inform the prior too. Complete shapes come
    /// back unchanged; the result is in the order of `shapes`.
    ///
    /// # Shapes
    /// `shapes`: `p` shapes of `q × 3`.
    ///
    /// # Errors
    /// Per shape, as [`MarkerFill::fill_with`] (a shape that fails in the first
    /// round is no reference in the second).
    pub fn fill_all(&self, shapes: &[Shape]) -> Vec<Result<Filled>> {
        let refs = References::new(shapes);
        let first: Vec<Result<Filled>> = shapes
            .par_iter()
            .map(|s| self.fill_with(s, &refs))
            .collect();
        if !first.iter().flatten().any(|f| f.polished) {
            return first;
        }
        let filled: Vec<(usize, &Shape)> = first
            .iter()
            .enumerate()
            .filter_map(|(i, f)| f.as_ref().ok().map(|f| (i, &f.shape)))
            .collect();
        let all = References::from_indexed(&filled);
        first
            .par_iter()
            .enumerate()
            .map(|(i, f)| match f {
                Ok(f) if f.polished => self.fill_skipping(&shapes[i], &all, Some(i)),
                other => other.clone(),
            })
            .collect()
    }

    /// Chooses the size of the local prior ([`tune::RANKS`] × [`tune::NEIGHBOURS`])
    /// by the fill error on complete shapes of `shapes` with markers hidden in the
    /// missing patterns of its holed shapes (every single marker when none), each
    /// filled from the other complete shapes; sets [`MarkerFill::rank`] and
    /// [`MarkerFill::neighbours`] and returns the error of the choice. Seeded;
    /// never reads a hidden value of a holed shape.
    ///
    /// # Shapes
    /// `shapes`: `p` shapes of `q × 3`, `q = params.len()`.
    ///
    /// # Errors
    /// [`FeatureError::TooFewMarkers`] for fewer than 3 marker parameters,
    /// [`CoreError::Dim`](lasesom_core::CoreError::Dim) for shapes of another marker count,
    /// [`FeatureError::TooFewShapes`] with fewer than [`MIN_REFERENCES`] + 1
    /// complete shapes.
    pub fn tune(&mut self, shapes: &[Shape], seed: u64) -> Result<FillEstimate> {
        let q = self.params.len();
        if q < 3 {
            return Err(FeatureError::TooFewMarkers {
                what: "missing-marker fill (marker parameters)".into(),
                needed: 3,
                got: q,
            });
        }
        let refs = References::new(shapes);
        if !refs.is_empty() && refs.q != q {
            return Err(CoreError::Dim {
                what: "markers per shape vs the fill's marker parameters".into(),
                expected: q,
                got: refs.q,
            }
            .into());
        }
        if refs.len() <= MIN_REFERENCES {
            return Err(FeatureError::TooFewShapes {
                what: "missing-marker fill: complete shapes to estimate the fill error on".into(),
                needed: MIN_REFERENCES + 1,
                got: refs.len(),
            });
        }
        let held = tune::held_out(&refs, &tune::patterns(shapes, q), seed);
        let cfgs = self.candidates(refs.len() - 1);
        let scores = tune::score(&refs, &held, &cfgs);
        let est = cfgs
            .iter()
            .zip(scores)
            .map(|(&cfg, s)| tune::estimate(s, held.len(), cfg))
            .min_by(|a, b| a.rms.total_cmp(&b.rms))
            .expect("at least one candidate");
        self.rank = est.rank;
        self.neighbours = est.neighbours;
        Ok(est)
    }

    /// The local prior's sizes tried by [`MarkerFill::tune`] with `available`
    /// references (neighbourhoods clipped to them, duplicates dropped).
    fn candidates(&self, available: usize) -> Vec<local::Local> {
        let mut ks: Vec<usize> = tune::NEIGHBOURS.iter().map(|&k| k.min(available)).collect();
        ks.dedup();
        let dims = 3 * self.params.len();
        tune::RANKS
            .iter()
            .filter(|&&r| r < dims)
            .flat_map(|&rank| {
                ks.iter()
                    .map(move |&neighbours| local::Local { neighbours, rank })
            })
            .collect()
    }

    fn local(&self) -> local::Local {
        local::Local {
            neighbours: self.neighbours.max(1),
            rank: self.rank.max(1),
        }
    }
}
