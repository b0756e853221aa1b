//! Min-max normaliser to `[0, 1]` per feature column, for the sigmoid decoders.
//!
//! `fit` records each column's minimum and range (`max − min`); `transform` maps
//! `x ↦ (x − min) / range`, `inverse_transform` maps back. **Degenerate columns**: a
//! constant column (range 0) gets range 1, so it maps to 0 and back to its value
//! exactly, without dividing by zero. Values outside the fitted range map outside
//! `[0, 1]` (no clipping). The normaliser is plain data (serde) so a model can save it.

use crate::error::{FeatureError, Result};
use lasesom_core::{CoreError, Mat};
use serde::{Deserialize, Serialize};

/// Per-column min-max normaliser.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MinMaxNormalizer {
    /// Column minima.
    pub min: Vec<f64>,
    /// Column ranges (`max − min`, or 1 for a constant column).
    pub range: Vec<f64>,
}

impl MinMaxNormalizer {
    /// Fits the column minima and ranges of `x`.
    ///
    /// # Shapes
    /// `x` is `n × d` (`n ≥ 1` samples); the normaliser has `d` columns.
    ///
    /// # Errors
    /// [`FeatureError::Empty`] when `x` has no rows or no columns, [`FeatureError::NonFinite`]
    /// for NaN/Inf (naming the row and column).
    pub fn fit(x: &Mat) -> Result<Self> {
        if x.rows == 0 || x.cols == 0 {
            return Err(FeatureError::Empty {
                what: "MinMaxNormalizer::fit: feature matrix".into(),
            });
        }
        check_mat("MinMaxNormalizer::fit", x)?;
        let mut min = x.row(0).to_vec();
        let mut max = min.clone();
        for r in 1..x.rows {
            for (c, &v) in x.row(r).iter().enumerate() {
                min[c] = min[c].min(v);
                max[c] = max[c].max(v);
            }
        }
        let range = min
            .iter()
            .zip(&max)
            .map(|(lo, hi)| if hi - lo > 0.0 { hi - lo } else { 1.0 })
            .collect();
        Ok(Self { min, range })
    }

    /// Number of columns.
    pub fn dim(&self) -> usize {
        self.min.len()
    }

    fn check_cols(&self, what: &str, x: &Mat) -> Result<()> {
        if x.cols != self.dim() {
            return Err(CoreError::Dim {
                what: format!("{what}: columns of the feature matrix"),
                expected: self.dim(),
                got: x.cols,
            }
            .into());
        }
        Ok(())
    }

    /// `(x − min) / range`, column-wise.
    ///
    /// # Shapes
    /// `x` is `n × d`; so is the result.
    ///
    /// # Errors
    /// [`CoreError::Dim`](lasesom_core::CoreError::Dim) when `x.cols ≠ d`, [`FeatureError::NonFinite`] for NaN/Inf.
    pub fn transform(&self, x: &Mat) -> Result<Mat> {
        self.check_cols("MinMaxNormalizer::transform", x)?;
        check_mat("MinMaxNormalizer::transform", x)?;
        let mut out = x.clone();
        for r in 0..out.rows {
            self.transform_row(out.row_mut(r));
        }
        Ok(out)
    }

    /// `min + y · range`, column-wise (the inverse of [`MinMaxNormalizer::transform`]).
    ///
    /// # Shapes
    /// `y` is `n × d`; so is the result.
    ///
    /// # Errors
    /// [`CoreError::Dim`](lasesom_core::CoreError::Dim) when `y.cols ≠ d`.
    pub fn inverse_transform(&self, y: &Mat) -> Result<Mat> {
        self.check_cols("MinMaxNormalizer::inverse_transform", y)?;
        let mut out = y.clone();
        for r in 0..out.rows {
            self.inverse_row(out.row_mut(r));
        }
        Ok(out)
    }

    /// Normalises one row in place (length `d`; panics otherwise).
    pub fn transform_row(&self, row: &mut [f64]) {
        assert_eq!(
            row.len(),
            self.dim(),
            "MinMaxNormalizer::transform_row: row length"
        );
        for ((v, lo), r) in row.iter_mut().zip(&self.min).zip(&self.range) {
            *v = (*v - lo) / r;
        }
    }

    /// De-normalises one row in place (length `d`; panics otherwise).
    pub fn inverse_row(&self, row: &mut [f64]) {
        assert_eq!(
            row.len(),
            self.dim(),
            "MinMaxNormalizer::inverse_row: row length"
        );
        for ((v, lo), r) in row.iter_mut().zip(&self.min).zip(&self.range) {
            *v = lo + *v * r;
        }
    }
}

fn check_mat(what: &str, x: &Mat) -> Result<()> {
    if let Some(i) = x.data.iter().position(|v| !v.is_finite()) {
        return Err(FeatureError::NonFinite {
            what: format!("{what}: feature matrix row {}", i / x.cols.max(1)),
            index: i / x.cols.max(1),
            axis: i % x.cols.max(1),
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_unit_range() {
        let x = Mat::from_rows(&[
            vec![1.0, -2.0, 5.0],
            vec![3.0, 2.0, 5.0],
            vec![2.0, 0.0, 5.0],
        ]);
        let n = MinMaxNormalizer::fit(&x).unwrap();
        assert_eq!(n.min, vec![1.0, -2.0, 5.0]);
        assert_eq!(n.range, vec![2.0, 4.0, 1.0]);
        let y = n.transform(&x).unwrap();
        assert_eq!(y.data, vec![0.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.5, 0.5, 0.0]);
        let back = n.inverse_transform(&y).unwrap();
        for (a, b) in back.data.iter().zip(&x.data) {
            assert!((a - b).abs() < 1e-15);
        }
        let js = serde_json::to_string(&n).unwrap();
        assert_eq!(serde_json::from_str::<MinMaxNormalizer>(&js).unwrap(), n);
    }

    #[test]
    fn errors_name_the_problem() {
        assert!(MinMaxNormalizer::fit(&Mat::zeros(0, 3))
            .unwrap_err()
            .to_string()
            .contains("empty"));
        let bad = Mat::from_rows(&[vec![1.0, 2.0], vec![f64::NAN, 0.0]]);
        let e = MinMaxNormalizer::fit(&bad).unwrap_err();
        assert!(e.to_string().contains("row 1"), "{e}");
        let n = MinMaxNormalizer::fit(&Mat::from_rows(&[vec![1.0, 2.0]])).unwrap();
        let e = n.transform(&Mat::zeros(1, 3)).unwrap_err();
        assert!(e.to_string().contains("expected 2, got 3"), "{e}");
    }
}
