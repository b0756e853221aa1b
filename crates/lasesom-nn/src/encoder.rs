//! Encoders: an MLP on flattened ordered markers ([`MlpEncoder`]) and a PointNet
//! (shared per-point MLP + max-pool, [`PointNetEncoder`]), as [`lasesom_core::Encoder`]s.

use lasesom_core::{flatten, CoreError, Encoder, Mat, Point, Shape};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::decoder::check_affine;
use crate::{Mlp, NnError};

fn apply_affine_rows(x: &mut [f64], affine: &Option<(Vec<f64>, Vec<f64>)>) {
    if let Some((scale, offset)) = affine {
        for row in x.chunks_exact_mut(scale.len()) {
            for ((v, s), o) in row.iter_mut().zip(scale).zip(offset) {
                *v = *v * s + o;
            }
        }
    }
}

/// Encoder `h(x) = mlp(scale ⊙ flatten(x) + offset)` for ordered markers (`q × 3`
/// flattened to `3q` inputs); the input affine map (optional) holds the
/// normalisation the network was trained with.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "MlpEncoderSpec", into = "MlpEncoderSpec")]
pub struct MlpEncoder {
    mlp: Mlp,
    input_affine: Option<(Vec<f64>, Vec<f64>)>,
}

#[derive(Clone, Serialize, Deserialize)]
struct MlpEncoderSpec {
    mlp: Mlp,
    input_affine: Option<(Vec<f64>, Vec<f64>)>,
}

impl TryFrom<MlpEncoderSpec> for MlpEncoder {
    type Error = NnError;
    fn try_from(s: MlpEncoderSpec) -> Result<Self, NnError> {
        MlpEncoder::new(s.mlp, s.input_affine)
    }
}

impl From<MlpEncoder> for MlpEncoderSpec {
    fn from(e: MlpEncoder) -> Self {
        MlpEncoderSpec {
            mlp: e.mlp,
            input_affine: e.input_affine,
        }
    }
}

impl MlpEncoder {
    /// Wraps a network whose input width is `3q`.
    ///
    /// # Errors
    /// [`NnError::Network`] when the input width is not a multiple of 3;
    /// [`NnError::Affine`] when the affine map does not have `3q` finite entries.
    pub fn new(mlp: Mlp, input_affine: Option<(Vec<f64>, Vec<f64>)>) -> Result<Self, NnError> {
        if !mlp.input_dim().is_multiple_of(3) {
            return Err(NnError::Network(format!(
                "marker encoder input width {} is not a multiple of 3",
                mlp.input_dim()
            )));
        }
        if let Some((s, o)) = &input_affine {
            check_affine("input", s, o, mlp.input_dim())?;
        }
        Ok(Self { mlp, input_affine })
    }

    /// The network.
    pub fn mlp(&self) -> &Mlp {
        &self.mlp
    }

    /// Encodes already flattened rows (before the input affine map).
    ///
    /// # Shapes
    /// `x`: `n × 3q` → `n × k`.
    ///
    /// # Errors
    /// [`CoreError::Dim`] when `x` has the wrong width.
    pub fn encode_flat(&self, x: &Mat) -> Result<Mat, NnError> {
        self.mlp.check_input(x)?;
        if self.input_affine.is_none() {
            return Ok(self.mlp.forward(x));
        }
        let mut y = x.clone();
        apply_affine_rows(&mut y.data, &self.input_affine);
        Ok(self.mlp.forward(&y))
    }
}

impl Encoder for MlpEncoder {
    fn latent_dim(&self) -> usize {
        self.mlp.output_dim()
    }

    fn points_per_shape(&self) -> usize {
        self.mlp.input_dim() / 3
    }

    type Error = NnError;

    fn encode(&self, shapes: &[Shape]) -> Result<Mat, NnError> {
        let q = self.points_per_shape();
        let mut data = Vec::with_capacity(shapes.len() * 3 * q);
        for (i, s) in shapes.iter().enumerate() {
            if s.len() != q {
                return Err(NnError::ShapePoints {
                    index: i,
                    got: s.len(),
                    expected: q,
                    cloud: false,
                });
            }
            data.extend(flatten(s));
        }
        let x = Mat {
            rows: shapes.len(),
            cols: 3 * q,
            data,
        };
        self.encode_flat(&x)
    }
}

/// PointNet encoder: `h(X) = max_p mlp(scale ⊙ x_p + offset)`, a shared per-point
/// network `3 → k` (the anchors' kernel-1 Conv1d stack) followed by a max over
/// the points.
///
/// `points` is the cloud size the model was trained on ([`Encoder::points_per_shape`]);
/// subsampling larger clouds (farthest point sampling) is the caller's job, so
/// [`Encoder::encode`] requires exactly `points` points per cloud, while
/// [`PointNetEncoder::encode_cloud`] takes any non-empty cloud.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "PointNetSpec", into = "PointNetSpec")]
pub struct PointNetEncoder {
    point_mlp: Mlp,
    points: usize,
    input_affine: Option<(Vec<f64>, Vec<f64>)>,
}

#[derive(Clone, Serialize, Deserialize)]
struct PointNetSpec {
    point_mlp: Mlp,
    points: usize,
    input_affine: Option<(Vec<f64>, Vec<f64>)>,
}

impl TryFrom<PointNetSpec> for PointNetEncoder {
    type Error = NnError;
    fn try_from(s: PointNetSpec) -> Result<Self, NnError> {
        PointNetEncoder::new(s.point_mlp, s.points, s.input_affine)
    }
}

impl From<PointNetEncoder> for PointNetSpec {
    fn from(e: PointNetEncoder) -> Self {
        PointNetSpec {
            point_mlp: e.point_mlp,
            points: e.points,
            input_affine: e.input_affine,
        }
    }
}

impl PointNetEncoder {
    /// Wraps a per-point network `3 → k`.
    ///
    /// # Errors
    /// [`NnError::Network`] when the network's input width is not 3 or `points == 0`;
    /// [`NnError::Affine`] when the affine map does not have 3 finite entries.
    pub fn new(
        point_mlp: Mlp,
        points: usize,
        input_affine: Option<(Vec<f64>, Vec<f64>)>,
    ) -> Result<Self, NnError> {
        if point_mlp.input_dim() != 3 {
            return Err(NnError::Network(format!(
                "PointNet per-point network must take 3 inputs, takes {}",
                point_mlp.input_dim()
            )));
        }
        if points == 0 {
            return Err(NnError::Network(
                "PointNet cloud size must be positive".into(),
            ));
        }
        if let Some((s, o)) = &input_affine {
            check_affine("input", s, o, 3)?;
        }
        Ok(Self {
            point_mlp,
            points,
            input_affine,
        })
    }

    /// The per-point network.
    pub fn point_mlp(&self) -> &Mlp {
        &self.point_mlp
    }

    /// Encodes one cloud of any size (max over its points).
    ///
    /// # Shapes
    /// `cloud`: `N × 3` points → `k` values.
    ///
    /// # Errors
    /// [`CoreError::Dim`] for an empty cloud.
    pub fn encode_cloud(&self, cloud: &[Point]) -> Result<Vec<f64>, NnError> {
        if cloud.is_empty() {
            return Err(CoreError::Dim {
                what: "PointNet cloud points (at least)".into(),
                expected: 1,
                got: 0,
            }
            .into());
        }
        let mut x = Mat {
            rows: cloud.len(),
            cols: 3,
            data: flatten(cloud),
        };
        apply_affine_rows(&mut x.data, &self.input_affine);
        let f = self.point_mlp.forward(&x);
        let k = f.cols;
        let mut code = vec![f64::NEG_INFINITY; k];
        for row in f.data.chunks_exact(k) {
            for (c, v) in code.iter_mut().zip(row) {
                *c = c.max(*v);
            }
        }
        Ok(code)
    }
}

impl Encoder for PointNetEncoder {
    fn latent_dim(&self) -> usize {
        self.point_mlp.output_dim()
    }

    fn points_per_shape(&self) -> usize {
        self.points
    }

    type Error = NnError;

    fn encode(&self, shapes: &[Shape]) -> Result<Mat, NnError> {
        if let Some((i, s)) = shapes
            .iter()
            .enumerate()
            .find(|(_, s)| s.len() != self.points)
        {
            return Err(NnError::ShapePoints {
                index: i,
                got: s.len(),
                expected: self.points,
                cloud: true,
            });
        }
        let codes: Vec<Vec<f64>> = shapes
            .par_iter()
            .map(|s| self.encode_cloud(s))
            .collect::<Result<_, _>>()?;
        let k = self.latent_dim();
        Ok(Mat {
            rows: codes.len(),
            cols: k,
            data: codes.concat(),
        })
    }
}
