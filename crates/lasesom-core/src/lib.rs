//! Shared vocabulary of the lasesom workspace.
//!
//! Everything above the models layer (geometry, planning) sees a latent model only
//! through the small traits defined here, so that it can be tested with analytic
//! decoders (a linear map, a sphere embedding) and used with PCA and both
//! autoencoders alike. burn never appears in these signatures.
//!
//! Conventions:
//! * A **shape** is a list of 3-D points in metres: ordered markers `q × 3`, or an
//!   unordered cloud `n × 3`. [`Shape`] is `Vec<[f64; 3]>`.
//! * A **batch of codes** is a row-major [`Mat`]: one code per row, `n × k`.
//! * A **decoded batch** is `n × D`, where `D = points × 3` is the flattened shape
//!   (x0, y0, z0, x1, …) in metres, so that distances measured between decoded
//!   rows are physical distances in data space.
//!
//! # Example
//! ```
//! use lasesom_core::{Decoder, Mat};
//!
//! /// g(z) = A z, a flat metric: geodesics are straight lines.
//! struct Linear { a: Mat } // D × k
//! impl Decoder for Linear {
//!     fn latent_dim(&self) -> usize { self.a.cols }
//!     fn output_dim(&self) -> usize { self.a.rows }
//!     fn decode(&self, z: &Mat) -> Mat { z.matmul_t(&self.a) }
//!     fn pullback(&self, _z: &Mat, v: &Mat) -> Mat { v.matmul(&self.a) }
//!     fn jacobian(&self, z: &Mat) -> Vec<Mat> { vec![self.a.clone(); z.rows] }
//! }
//! let dec = Linear { a: Mat::from_rows(&[vec![1.0, 0.0], vec![0.0, 2.0], vec![1.0, 1.0]]) };
//! let z = Mat::from_rows(&[vec![1.0, 1.0]]);
//! assert_eq!(dec.decode(&z).data, vec![1.0, 2.0, 2.0]);
//! ```

#![forbid(unsafe_code)]

use serde::{Deserialize, Serialize};

/// One 3-D point in metres.
pub type Point = [f64; 3];
/// A shape: ordered markers or an unordered cloud.
pub type Shape = Vec<Point>;

/// Errors shared by the whole workspace: the one dimension-mismatch error, which
/// every library's error enum wraps (`#[from] CoreError`).
#[derive(Debug, Clone, thiserror::Error, PartialEq)]
pub enum CoreError {
    /// Two operands disagree in size (a batch of the wrong width, a shape with the
    /// wrong number of points, two inputs of different lengths).
    #[error("dimension mismatch: {what}: expected {expected}, got {got}")]
    Dim {
        /// What was being checked.
        what: String,
        /// Expected size.
        expected: usize,
        /// Actual size.
        got: usize,
    },
}

impl CoreError {
    /// [`CoreError::Dim`]: `what` was `got` long (wide, many), `expected` was needed.
    pub fn dim(what: impl Into<String>, expected: usize, got: usize) -> Self {
        Self::Dim {
            what: what.into(),
            expected,
            got,
        }
    }
}

/// A dense row-major `f64` matrix: the exchange format between crates.
///
/// Deliberately tiny: heavy linear algebra lives in `nalgebra` inside each crate;
/// this type only carries batches across crate boundaries without committing the
/// traits to one linear-algebra library.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Default)]
pub struct Mat {
    /// Number of rows.
    pub rows: usize,
    /// Number of columns.
    pub cols: usize,
    /// Row-major data, `rows * cols` values.
    pub data: Vec<f64>,
}

impl Mat {
    /// A `rows × cols` matrix of zeros.
    pub fn zeros(rows: usize, cols: usize) -> Self {
        Self {
            rows,
            cols,
            data: vec![0.0; rows * cols],
        }
    }

    /// Wraps row-major data.
    ///
    /// # Errors
    /// [`CoreError::Dim`] when `data.len() != rows * cols`.
    pub fn new(rows: usize, cols: usize, data: Vec<f64>) -> Result<Self, CoreError> {
        if data.len() != rows * cols {
            return Err(CoreError::Dim {
                what: "Mat data length".into(),
                expected: rows * cols,
                got: data.len(),
            });
        }
        Ok(Self { rows, cols, data })
    }

    /// Builds a matrix from rows of equal length.
    ///
    /// # Panics
    /// If the rows have different lengths (a programming error, not user input).
    pub fn from_rows(rows: &[Vec<f64>]) -> Self {
        let cols = rows.first().map_or(0, Vec::len);
        let mut data = Vec::with_capacity(rows.len() * cols);
        for r in rows {
            assert_eq!(r.len(), cols, "Mat::from_rows: ragged rows");
            data.extend_from_slice(r);
        }
        Self {
            rows: rows.len(),
            cols,
            data,
        }
    }

    /// Row `i` as a slice.
    pub fn row(&self, i: usize) -> &[f64] {
        &self.data[i * self.cols..(i + 1) * self.cols]
    }

    /// Row `i` as a mutable slice.
    pub fn row_mut(&mut self, i: usize) -> &mut [f64] {
        &mut self.data[i * self.cols..(i + 1) * self.cols]
    }

    /// Entry `(i, j)`.
    pub fn get(&self, i: usize, j: usize) -> f64 {
        self.data[i * self.cols + j]
    }

    /// `self · other` (`n × m` times `m × p`).
    ///
    /// # Panics
    /// If the inner dimensions differ.
    pub fn matmul(&self, other: &Mat) -> Mat {
        assert_eq!(self.cols, other.rows, "Mat::matmul: inner dimensions");
        let mut out = Mat::zeros(self.rows, other.cols);
        for i in 0..self.rows {
            let a = self.row(i);
            let o = &mut out.data[i * other.cols..(i + 1) * other.cols];
            for (l, &ail) in a.iter().enumerate() {
                if ail == 0.0 {
                    continue;
                }
                for (oj, &blj) in o.iter_mut().zip(other.row(l)) {
                    *oj += ail * blj;
                }
            }
        }
        out
    }

    /// `self · otherᵀ` (`n × m` times (`p × m`)ᵀ).
    ///
    /// # Panics
    /// If the column counts differ.
    pub fn matmul_t(&self, other: &Mat) -> Mat {
        assert_eq!(self.cols, other.cols, "Mat::matmul_t: inner dimensions");
        let mut out = Mat::zeros(self.rows, other.rows);
        for i in 0..self.rows {
            let a = self.row(i);
            for j in 0..other.rows {
                out.data[i * other.rows + j] = a.iter().zip(other.row(j)).map(|(x, y)| x * y).sum();
            }
        }
        out
    }

    /// The transpose.
    pub fn transpose(&self) -> Mat {
        let mut out = Mat::zeros(self.cols, self.rows);
        for i in 0..self.rows {
            for j in 0..self.cols {
                out.data[j * self.rows + i] = self.data[i * self.cols + j];
            }
        }
        out
    }

    /// True when every entry is finite.
    pub fn all_finite(&self) -> bool {
        self.data.iter().all(|v| v.is_finite())
    }
}

/// A decoder `g: R^k → R^D` from latent codes to flattened shapes (metres), with
/// the derivatives the Riemannian geometry needs.
///
/// Implementations must be deterministic and evaluate every row independently
/// (eval mode: no batch statistics), so that a batch is the same as its rows one
/// by one. Callers check dimensions before calling; implementations may panic on
/// a batch of the wrong width (a programming error, never user input).
pub trait Decoder: Sync {
    /// Latent dimension `k`.
    fn latent_dim(&self) -> usize;
    /// Output dimension `D` (points × 3).
    fn output_dim(&self) -> usize;
    /// Decodes a batch: `z` is `n × k`, the result `n × D`.
    fn decode(&self, z: &Mat) -> Mat;
    /// Pulls back one cotangent per code: row `i` of the result is `J(z_i)ᵀ v_i`.
    /// `z` is `n × k`, `v` is `n × D`, the result `n × k`. One backward pass.
    fn pullback(&self, z: &Mat, v: &Mat) -> Mat;
    /// The Jacobian `J(z_i) = ∂g/∂z` at each code, each `D × k`.
    fn jacobian(&self, z: &Mat) -> Vec<Mat>;
    /// Decodes `z` and pulls back the cotangent computed from the decoded batch by
    /// `cotangent` in one go. The default decodes twice (decode, then pullback);
    /// implementations that keep their activations override it.
    fn decode_and_pullback(&self, z: &Mat, cotangent: &mut dyn FnMut(&Mat) -> Mat) -> (Mat, Mat) {
        let x = self.decode(z);
        let v = cotangent(&x);
        let g = self.pullback(z, &v);
        (x, g)
    }
}

/// An encoder `h` from shapes to latent codes.
pub trait Encoder: Sync {
    /// Latent dimension `k`.
    fn latent_dim(&self) -> usize;
    /// Number of points a shape must have for this model (markers `q`, or the FPS
    /// size for clouds: larger clouds are subsampled by the implementation).
    fn points_per_shape(&self) -> usize;
    /// What [`Encoder::encode`] fails with: the implementing crate's error type.
    type Error: std::error::Error + Send + Sync + 'static;

    /// Encodes a batch of shapes to an `n × k` matrix of codes.
    ///
    /// # Errors
    /// [`Encoder::Error`] when a shape has the wrong number of points for the
    /// model (or cannot be encoded for another reason the implementation names).
    fn encode(&self, shapes: &[Shape]) -> Result<Mat, Self::Error>;
}

/// What kind of shapes a data set or model carries.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ShapeKind {
    /// Ordered motion-capture markers along a bar (`q × 3`, all shapes equal `q`).
    Markers,
    /// Unordered depth-camera point clouds (varying size).
    Cloud,
}

/// Flattens a shape to `[x0, y0, z0, x1, …]`.
pub fn flatten(shape: &[Point]) -> Vec<f64> {
    shape.iter().flat_map(|p| p.iter().copied()).collect()
}

/// Inverse of [`flatten`]; the length must be a multiple of 3.
///
/// # Errors
/// [`CoreError::Dim`] when the length is not a multiple of 3.
pub fn unflatten(v: &[f64]) -> Result<Shape, CoreError> {
    if !v.len().is_multiple_of(3) {
        return Err(CoreError::Dim {
            what: "flattened shape length (multiple of 3)".into(),
            expected: v.len() / 3 * 3,
            got: v.len(),
        });
    }
    Ok(v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matmul_matches_hand_computation() {
        let a = Mat::from_rows(&[vec![1.0, 2.0], vec![3.0, 4.0]]);
        let b = Mat::from_rows(&[vec![5.0, 6.0], vec![7.0, 8.0]]);
        assert_eq!(a.matmul(&b).data, vec![19.0, 22.0, 43.0, 50.0]);
        assert_eq!(a.matmul_t(&b).data, vec![17.0, 23.0, 39.0, 53.0]);
        assert_eq!(a.transpose().data, vec![1.0, 3.0, 2.0, 4.0]);
    }

    #[test]
    fn flatten_round_trip() {
        let s = vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]];
        assert_eq!(unflatten(&flatten(&s)).unwrap(), s);
        assert!(unflatten(&[1.0, 2.0]).is_err());
    }

    #[test]
    fn new_checks_length() {
        assert!(Mat::new(2, 2, vec![0.0; 3]).is_err());
    }
}
