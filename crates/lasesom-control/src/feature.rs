//! The feedback feature: what the servo compares with its waypoints.
//!
//! Both features are world-frame flattened shapes (`3q`, metres), so that the
//! servo can move the whole bar as well as bend it (a latent code alone is
//! pose-free: it cannot see where the bar is):
//!
//! * [`MarkerFeedback`]: the observed markers themselves;
//! * [`LatentFeedback`]: the observed markers encoded, decoded and put back
//!   at their observed pose (`x_world = s R g(h(x)) + t`): the shape the model
//!   sees, smoothed onto the learned manifold, and its code (checked against
//!   the training codes, so that a bar driven off the manifold stops the servo).

use crate::ControlError;
use lasesom_core::{Decoder, Encoder, Mat, Point, Shape};
use lasesom_features::PoseNormalizer;

/// One observation seen through the feedback feature.
#[derive(Clone, Debug, PartialEq)]
pub struct Measured {
    /// The world-frame feature shape, flattened (`3q`, m).
    pub shape: Vec<f64>,
    /// The latent code, when the feature has one.
    pub code: Option<Vec<f64>>,
    /// How far the code lies out, as a ratio of the farthest training code's
    /// neighbour distance (1: as far as the farthest), when checked.
    pub code_ratio: Option<f64>,
}

/// A feedback feature: complete world-frame markers in, a world-frame shape out.
pub trait Feedback {
    /// Markers per shape.
    fn points(&self) -> usize;
    /// A short name (recorded in `servo.json`).
    fn name(&self) -> &'static str;
    /// The feature of complete markers (`q × 3`, world, m).
    ///
    /// # Errors
    /// A message when the shape cannot be encoded (pose undefined, wrong size).
    fn measure(&self, markers: &[Point]) -> Result<Measured, ControlError>;
}

/// The observed markers as the feature.
#[derive(Clone, Debug)]
pub struct MarkerFeedback {
    /// Markers per shape.
    pub points: usize,
}

impl Feedback for MarkerFeedback {
    fn points(&self) -> usize {
        self.points
    }
    fn name(&self) -> &'static str {
        "markers"
    }
    fn measure(&self, markers: &[Point]) -> Result<Measured, ControlError> {
        Ok(Measured {
            shape: lasesom_core::flatten(markers),
            code: None,
            code_ratio: None,
        })
    }
}

/// A code check: the ratio of a code's distance to the training codes over the
/// largest such distance among the training codes.
pub type CodeGuard<'a> = Box<dyn Fn(&[f64]) -> f64 + Sync + 'a>;

/// The decoded shape of the observed markers' code, placed at their pose.
pub struct LatentFeedback<'a, E: Encoder> {
    /// The encoder (world-frame shapes in: it removes the pose itself).
    pub encoder: &'a E,
    /// The decoder (model-frame shapes out).
    pub decoder: &'a dyn Decoder,
    /// The model's pose normaliser (the same as the encoder's).
    pub pose: PoseNormalizer,
    /// The far-off code check.
    pub guard: Option<CodeGuard<'a>>,
}

impl<E: Encoder> Feedback for LatentFeedback<'_, E> {
    fn points(&self) -> usize {
        self.encoder.points_per_shape()
    }
    fn name(&self) -> &'static str {
        "decoded"
    }
    fn measure(&self, markers: &[Point]) -> Result<Measured, ControlError> {
        let pose = self.pose.pose_of(markers)?;
        let shape: Shape = markers.to_vec();
        let z = self
            .encoder
            .encode(&[shape])
            .map_err(|e| ControlError::Feature(Box::new(e)))?;
        let code = z.row(0).to_vec();
        let mut x = self
            .decoder
            .decode(&Mat::new(1, z.cols, code.clone()).expect("1 × k"));
        pose.apply_flat(x.row_mut(0));
        if !x.all_finite() {
            return Err(ControlError::Feature(
                "the decoded shape is not finite".into(),
            ));
        }
        let code_ratio = self.guard.as_ref().map(|g| g(&code));
        Ok(Measured {
            shape: x.data,
            code: Some(code),
            code_ratio,
        })
    }
}

/// Root mean square over the points of the 3-D distance between two flattened
/// shapes (m).
pub fn rms_distance(a: &[f64], b: &[f64]) -> f64 {
    let sq: f64 = a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum();
    (sq / (a.len() / 3).max(1) as f64).sqrt()
}
