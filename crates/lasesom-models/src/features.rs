//! The feature pipeline between shapes (metres) and model inputs, and back.
//!
//! * markers → raw flattened coordinates (`3q`), or Fourier coefficients
//!   (`3m`, [`lasesom_features::FourierConfig`]);
//! * clouds → farthest-point sampling to `n` points (`3n` flattened).
//!
//! Going back, every feature vector maps **linearly** to a flattened shape in
//! metres ([`FeatureSpec::to_metres`]): the identity for markers and clouds, the
//! Fourier series evaluated at the mean marker parameters of the training set for
//! Fourier coefficients. The autoencoders additionally min-max normalise their
//! inputs ([`lasesom_features::MinMaxNormalizer`]; clouds use one common scale for
//! the three axes so that nearest neighbours are unchanged).

use lasesom_core::{flatten, Mat, Shape, ShapeKind};
use lasesom_features::{farthest_point_sampling, FourierConfig, MinMaxNormalizer};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::ModelError;

/// What a model sees of a shape; stored in `model.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum FeatureSpec {
    /// Flattened ordered markers, `3q` values.
    Markers {
        /// Markers per shape.
        q: usize,
    },
    /// Fourier coefficients of the ordered markers, `3m` values.
    Fourier {
        /// Markers per shape.
        q: usize,
        /// Descriptor settings (harmonics, parametrisation, periodisation).
        fourier: FourierConfig,
        /// Parameters at which decoded series are evaluated (`q` values): the mean
        /// per-marker parameter of the training shapes.
        decode_params: Vec<f64>,
    },
    /// Farthest-point-sampled cloud, `3n` values.
    Cloud {
        /// Points after FPS.
        n_points: usize,
    },
}

impl FeatureSpec {
    /// Length of a feature vector.
    pub fn dim(&self) -> usize {
        match self {
            Self::Markers { q } => 3 * q,
            Self::Fourier { fourier, .. } => fourier.n_features(),
            Self::Cloud { n_points } => 3 * n_points,
        }
    }

    /// Points of a decoded shape.
    pub fn output_points(&self) -> usize {
        match self {
            Self::Markers { q } | Self::Fourier { q, .. } => *q,
            Self::Cloud { n_points } => *n_points,
        }
    }

    /// The shape kind this spec applies to.
    pub fn shape_kind(&self) -> ShapeKind {
        match self {
            Self::Cloud { .. } => ShapeKind::Cloud,
            _ => ShapeKind::Markers,
        }
    }

    /// Builds the spec for `shapes`: Fourier decode parameters are the per-marker
    /// means of the training shapes' parameters.
    ///
    /// # Errors
    /// [`ModelError::InvalidData`] for empty data or markers of unequal count;
    /// [`ModelError::Features`] when a Fourier parametrisation fails.
    pub fn fit_fourier(shapes: &[Shape], fourier: FourierConfig) -> Result<Self, ModelError> {
        let q = common_markers(shapes)?;
        let params: Vec<Vec<f64>> = shapes
            .par_iter()
            .map(|s| fourier.params(s))
            .collect::<Result<_, _>>()?;
        let mut mean = vec![0.0; q];
        for p in &params {
            mean.iter_mut().zip(p).for_each(|(m, v)| *m += v);
        }
        mean.iter_mut().for_each(|m| *m /= params.len() as f64);
        Ok(Self::Fourier {
            q,
            fourier,
            decode_params: mean,
        })
    }

    /// Feature rows of `shapes` (`p × dim`), in metres.
    ///
    /// # Errors
    /// [`ModelError::InvalidData`] naming the first shape with the wrong number of
    /// points (markers) or too few points (clouds); [`ModelError::Features`] from
    /// the Fourier fit or FPS.
    pub fn extract(&self, shapes: &[Shape]) -> Result<Mat, ModelError> {
        let d = self.dim();
        let rows: Vec<Vec<f64>> = match self {
            Self::Markers { q } => {
                check_markers(shapes, *q)?;
                shapes.par_iter().map(|s| flatten(s)).collect()
            }
            Self::Fourier { q, fourier, .. } => {
                check_markers(shapes, *q)?;
                let b = fourier.fit_batch(shapes)?;
                return Ok(b.coeffs);
            }
            Self::Cloud { n_points } => {
                if let Some((i, s)) = shapes.iter().enumerate().find(|(_, s)| s.len() < *n_points) {
                    return Err(ModelError::InvalidData(format!(
                        "cloud {i} has {} points, fewer than the FPS size {n_points}",
                        s.len()
                    )));
                }
                shapes
                    .par_iter()
                    .map(|s| {
                        if s.len() == *n_points {
                            return Ok(flatten(s));
                        }
                        let idx = farthest_point_sampling::<f32>(s, *n_points, 0)?;
                        Ok(idx.iter().flat_map(|&i| s[i]).collect())
                    })
                    .collect::<Result<_, ModelError>>()?
            }
        };
        let mut m = Mat::zeros(rows.len(), d);
        for (i, r) in rows.into_iter().enumerate() {
            m.row_mut(i).copy_from_slice(&r);
        }
        Ok(m)
    }

    /// The linear map from a feature vector to a flattened shape in metres,
    /// `x_metres = E f`: `None` for the identity (markers, clouds), the `3q × 3m`
    /// evaluation matrix of the series at `decode_params` for Fourier features.
    pub fn to_metres(&self) -> Option<Mat> {
        match self {
            Self::Fourier {
                fourier,
                decode_params,
                ..
            } => {
                let m = fourier.coeffs_per_axis();
                let a = fourier.design_matrix(decode_params); // q × m
                let q = decode_params.len();
                let mut e = Mat::zeros(3 * q, 3 * m);
                for j in 0..q {
                    for axis in 0..3 {
                        for i in 0..m {
                            e.data[(3 * j + axis) * 3 * m + axis * m + i] = a.get(j, i);
                        }
                    }
                }
                Some(e)
            }
            _ => None,
        }
    }
}

/// Fits the input normaliser of an autoencoder: per column for marker features;
/// for clouds one minimum per axis and one common range (the largest of the
/// three), tiled over the points.
///
/// # Errors
/// [`ModelError::Features`] for an empty or non-finite matrix.
pub fn fit_normaliser(spec: &FeatureSpec, x: &Mat) -> Result<MinMaxNormalizer, ModelError> {
    let per_col = MinMaxNormalizer::fit(x)?;
    match spec {
        FeatureSpec::Cloud { n_points } => {
            let mut lo = [f64::INFINITY; 3];
            let mut hi = [f64::NEG_INFINITY; 3];
            for r in 0..x.rows {
                for (c, &v) in x.row(r).iter().enumerate() {
                    lo[c % 3] = lo[c % 3].min(v);
                    hi[c % 3] = hi[c % 3].max(v);
                }
            }
            let range = (0..3).map(|a| hi[a] - lo[a]).fold(0.0f64, f64::max);
            let range = if range > 0.0 { range } else { 1.0 };
            Ok(MinMaxNormalizer {
                min: (0..3 * n_points).map(|c| lo[c % 3]).collect(),
                range: vec![range; 3 * n_points],
            })
        }
        _ => Ok(per_col),
    }
}

fn common_markers(shapes: &[Shape]) -> Result<usize, ModelError> {
    let q = shapes
        .first()
        .map(Vec::len)
        .ok_or_else(|| ModelError::InvalidData("the data set has no shapes".into()))?;
    check_markers(shapes, q)?;
    Ok(q)
}

fn check_markers(shapes: &[Shape], q: usize) -> Result<(), ModelError> {
    if let Some((i, s)) = shapes.iter().enumerate().find(|(_, s)| s.len() != q) {
        return Err(ModelError::InvalidData(format!(
            "shape {i} has {} markers, the model expects {q}",
            s.len()
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fourier_to_metres_matches_series_evaluation() {
        let bar: Shape = (0..8)
            .map(|j| [j as f64 / 7.0, 0.1 * j as f64, (j as f64).sin() * 0.05])
            .collect();
        let spec =
            FeatureSpec::fit_fourier(std::slice::from_ref(&bar), FourierConfig::new(3)).unwrap();
        let f = spec.extract(std::slice::from_ref(&bar)).unwrap();
        let e = spec.to_metres().unwrap();
        let x = Mat::new(1, f.cols, f.row(0).to_vec()).unwrap().matmul_t(&e);
        let FeatureSpec::Fourier {
            fourier,
            decode_params,
            ..
        } = &spec
        else {
            unreachable!()
        };
        let want = fourier.reconstruct(f.row(0), decode_params).unwrap();
        for (a, b) in x.data.iter().zip(flatten(&want)) {
            assert!((a - b).abs() < 1e-12);
        }
    }

    #[test]
    fn cloud_normaliser_is_isotropic() {
        let spec = FeatureSpec::Cloud { n_points: 2 };
        let x = Mat::from_rows(&[
            vec![0.0, 0.0, 5.0, 2.0, 1.0, 5.0],
            vec![1.0, 0.5, 5.0, 0.0, 0.0, 5.0],
        ]);
        let n = fit_normaliser(&spec, &x).unwrap();
        assert_eq!(n.min, vec![0.0, 0.0, 5.0, 0.0, 0.0, 5.0]);
        assert_eq!(n.range, vec![2.0; 6]);
    }
}
