//! Pose normalisation: splitting a shape into its *pose* (where the rig put it) and
//! its *canonical shape* (what a latent space should describe).
//!
//! A [`Pose`] places a canonical shape in the world: `x_world = R · x_canonical + t`.
//! A [`PoseNormalizer`] finds each shape's pose:
//!
//! * [`PoseMode::None`]: the identity (the world frame is the model frame);
//! * [`PoseMode::Translation`]: `t` is the centroid, `R = I` (markers and clouds);
//! * [`PoseMode::Rigid`]: `t` is the centroid and `R` the Kabsch rotation onto the
//!   data set's generalised-Procrustes mean shape (ordered markers only: Kabsch needs
//!   point correspondences, which unordered clouds do not have).
//! * [`PoseMode::Ends`]: `t` is the centroid and `R` the frame of the end markers:
//!   its first axis the chord from the first to the last marker, its third the
//!   capture frame's vertical ([`PoseNormalizer::up`], default `+z`) made
//!   orthogonal to the chord. It removes the rig's yaw and pitch but keeps the
//!   roll about the chord measured against the vertical, so "up" and "down"
//!   (arch pos./neg., the sign of an S) keep their meaning; Kabsch onto a mean
//!   shape instead turns an S until its linear part is gone. Ordered markers only.
//!
//! Optionally ([`ScaleMode::Length`], ordered markers) the pose also holds a
//! *scale*: each shape's polyline length over the training shapes' mean length,
//! so the canonical shape has the training bar's length whatever the length of
//! the bar it came from (`x_world = s · R · x_canonical + t`). Shapes are
//! dimensionless up to their length: an arch of a 15 % longer bar is the same
//! arch, and without the scale a model trained on one bar places it among the
//! more compressed shapes (measured in the README's "Pose normalisation").
//!
//! Poses interpolate with [`Pose::interpolate`]: translation and scale linearly,
//! rotation by quaternion slerp, so planned shapes can be put back into the world
//! between a start and a target pose.

use lasesom_core::{CoreError, Point, Shape};
use nalgebra::{Matrix3, Quaternion, Rotation3, UnitQuaternion, Vector3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{check_cloud, FeatureError, Result};

/// Which part of a shape's placement is removed before encoding.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum PoseMode {
    /// Nothing: shapes are encoded as placed (checkpoints written before pose
    /// normalisation existed load as this).
    #[default]
    None,
    /// The centroid.
    Translation,
    /// The centroid and the rotation onto the Procrustes mean shape.
    Rigid,
    /// The centroid and the end-marker frame (chord and vertical).
    Ends,
}

impl std::fmt::Display for PoseMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::None => "none",
            Self::Translation => "translation",
            Self::Rigid => "rigid",
            Self::Ends => "ends",
        })
    }
}

impl std::str::FromStr for PoseMode {
    type Err = FeatureError;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "none" => Ok(Self::None),
            "translation" => Ok(Self::Translation),
            "rigid" => Ok(Self::Rigid),
            "ends" => Ok(Self::Ends),
            _ => Err(FeatureError::InvalidConfig(format!(
                "pose {s:?}: expected none, translation, rigid or ends"
            ))),
        }
    }
}

/// A placement `x ↦ s R x + t` (`R` a proper rotation, row-major; `s > 0`, 1
/// unless the normaliser removes the length, [`ScaleMode::Length`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Rotation matrix, `rotation[i][j]` = `R_ij`.
    pub rotation: [[f64; 3]; 3],
    /// Translation (metres).
    pub translation: [f64; 3],
    /// Scale: the shape's length over the canonical length (poses written before
    /// the scale existed read as 1).
    #[serde(default = "one")]
    pub scale: f64,
}

fn one() -> f64 {
    1.0
}

/// Whether the normaliser also removes each shape's length.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum ScaleMode {
    /// Shapes keep their size (checkpoints written before the scale existed load
    /// as this).
    #[default]
    None,
    /// Each shape is scaled about its centroid to the training shapes' mean
    /// polyline length (ordered markers only: a cloud has no polyline).
    Length,
}

impl std::fmt::Display for ScaleMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::None => "none",
            Self::Length => "length",
        })
    }
}

impl std::str::FromStr for ScaleMode {
    type Err = FeatureError;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "none" => Ok(Self::None),
            "length" => Ok(Self::Length),
            _ => Err(FeatureError::InvalidConfig(format!(
                "pose scale {s:?}: expected none or length"
            ))),
        }
    }
}

/// The length of the polyline through a shape's points, in order.
pub fn polyline_length(shape: &[Point]) -> f64 {
    shape
        .windows(2)
        .map(|w| {
            (0..3)
                .map(|a| (w[1][a] - w[0][a]).powi(2))
                .sum::<f64>()
                .sqrt()
        })
        .sum()
}

impl Default for Pose {
    fn default() -> Self {
        Self::IDENTITY
    }
}

fn mat3(r: &[[f64; 3]; 3]) -> Matrix3<f64> {
    Matrix3::from_fn(|i, j| r[i][j])
}

fn arr3(m: &Matrix3<f64>) -> [[f64; 3]; 3] {
    std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)]))
}

impl Pose {
    /// The identity placement.
    pub const IDENTITY: Pose = Pose {
        rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        translation: [0.0; 3],
        scale: 1.0,
    };

    /// A rotation and translation, scale 1.
    pub fn rigid(rotation: [[f64; 3]; 3], translation: [f64; 3]) -> Self {
        Self {
            rotation,
            translation,
            scale: 1.0,
        }
    }

    /// `s R p + t`.
    pub fn apply_point(&self, p: Point) -> Point {
        let (r, s) = (&self.rotation, self.scale);
        std::array::from_fn(|i| {
            s * (r[i][0] * p[0] + r[i][1] * p[1] + r[i][2] * p[2]) + self.translation[i]
        })
    }

    /// `Rᵀ (p − t) / s`, the inverse placement.
    pub fn invert_point(&self, p: Point) -> Point {
        let r = &self.rotation;
        let d: Point = std::array::from_fn(|i| (p[i] - self.translation[i]) / self.scale);
        std::array::from_fn(|j| r[0][j] * d[0] + r[1][j] * d[1] + r[2][j] * d[2])
    }

    /// Places a canonical shape in the world.
    pub fn apply(&self, shape: &[Point]) -> Shape {
        shape.iter().map(|&p| self.apply_point(p)).collect()
    }

    /// Places a flattened shape (`x0 y0 z0 x1 …`) in the world, in place.
    ///
    /// # Shapes
    /// `flat.len()` is a multiple of 3.
    pub fn apply_flat(&self, flat: &mut [f64]) {
        for c in flat.chunks_exact_mut(3) {
            let p = self.apply_point([c[0], c[1], c[2]]);
            c.copy_from_slice(&p);
        }
    }

    /// The rotation as nalgebra's unit quaternion.
    fn unit_quaternion(&self) -> UnitQuaternion<f64> {
        let m = Matrix3::from_fn(|i, j| self.rotation[i][j]);
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m))
    }

    /// The unit quaternion `[w, x, y, z]` (with `w ≥ 0`) of the rotation.
    pub fn quaternion(&self) -> [f64; 4] {
        let q = self.unit_quaternion();
        let sign = if q.w < 0.0 { -1.0 } else { 1.0 };
        [q.w, q.i, q.j, q.k].map(|v| sign * v)
    }

    /// The pose of a unit quaternion `[w, x, y, z]` (normalised here) and a
    /// translation, scale 1.
    pub fn from_quaternion(q: [f64; 4], translation: [f64; 3]) -> Self {
        let [w, x, y, z] = q;
        let u = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z));
        Self::rigid(arr3(u.to_rotation_matrix().matrix()), translation)
    }

    /// The same pose with scale `scale`.
    pub fn with_scale(self, scale: f64) -> Self {
        Self { scale, ..self }
    }

    /// The pose a fraction `s ∈ [0, 1]` of the way from `self` to `to`: translation
    /// and scale linear, rotation by slerp along the shorter arc (`s = 0` gives
    /// `self`, `s = 1` gives `to`; (nearly) equal rotations interpolate by
    /// normalised lerp).
    pub fn interpolate(&self, to: &Pose, s: f64) -> Pose {
        let t = std::array::from_fn(|i| (1.0 - s) * self.translation[i] + s * to.translation[i]);
        let (a, mut b) = (self.unit_quaternion(), to.unit_quaternion());
        if a.coords.dot(&b.coords) < 0.0 {
            // the same rotation as -b: the shorter arc (and a safe nlerp)
            b = UnitQuaternion::new_unchecked(-b.into_inner());
        }
        let q = a.try_slerp(&b, s, 1e-9).unwrap_or_else(|| a.nlerp(&b, s));
        Pose {
            rotation: arr3(q.to_rotation_matrix().matrix()),
            translation: t,
            scale: (1.0 - s) * self.scale + s * to.scale,
        }
    }

    /// The rotation angle of `R` in radians (`0..=π`).
    pub fn angle(&self) -> f64 {
        self.quaternion()[0].clamp(-1.0, 1.0).acos() * 2.0
    }
}

/// The centroid (mean point) of a shape.
///
/// # Errors
/// [`FeatureError::Empty`] for an empty shape.
pub fn centroid(shape: &[Point]) -> Result<Point> {
    if shape.is_empty() {
        return Err(FeatureError::Empty {
            what: "centroid".into(),
        });
    }
    let n = shape.len() as f64;
    Ok(std::array::from_fn(|a| {
        shape.iter().map(|p| p[a]).sum::<f64>() / n
    }))
}

/// The proper rotation `R` minimising `Σᵢ ‖R (sᵢ − s̄) − (tᵢ − t̄)‖²` (Kabsch, with the
/// reflection fix), for ordered point sets of equal size.
///
/// # Shapes
/// `source` and `target` hold the same number of points.
///
/// # Errors
/// [`CoreError::Dim`] for sets of other sizes, [`FeatureError::Empty`]
/// or [`FeatureError::NonFinite`] for bad points, [`FeatureError::Numerical`] when the
/// SVD fails.
pub fn kabsch(source: &[Point], target: &[Point]) -> Result<[[f64; 3]; 3]> {
    if source.len() != target.len() {
        return Err(CoreError::Dim {
            what: "kabsch: target points vs source points".into(),
            expected: source.len(),
            got: target.len(),
        }
        .into());
    }
    check_cloud("kabsch: source", source)?;
    check_cloud("kabsch: target", target)?;
    let (cs, ct) = (centroid(source)?, centroid(target)?);
    // H = Σ (s − s̄)(t − t̄)ᵀ
    let mut h = Matrix3::zeros();
    for (s, t) in source.iter().zip(target) {
        let a = Vector3::new(s[0] - cs[0], s[1] - cs[1], s[2] - cs[2]);
        let b = Vector3::new(t[0] - ct[0], t[1] - ct[1], t[2] - ct[2]);
        h += a * b.transpose();
    }
    let svd = h.svd(true, true);
    let (u, vt) = match (svd.u, svd.v_t) {
        (Some(u), Some(vt)) => (u, vt),
        _ => return Err(FeatureError::Numerical("kabsch: SVD failed".into())),
    };
    let v = vt.transpose();
    let d = (v * u.transpose()).determinant().signum();
    let fix = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, if d < 0.0 { -1.0 } else { 1.0 }));
    Ok(arr3(&(v * fix * u.transpose())))
}

/// Finds poses of shapes and their canonical shapes; stored in `model.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Default)]
pub struct PoseNormalizer {
    /// What is removed.
    pub mode: PoseMode,
    /// [`PoseMode::Rigid`]: the centred generalised-Procrustes mean shape the
    /// rotations align to (its orientation is that of the plain mean of the centred
    /// training shapes, so the canonical frame is the data set's average frame).
    #[serde(default)]
    pub reference: Option<Shape>,
    /// [`PoseMode::Ends`]: the capture frame's vertical (unit vector), the third
    /// axis of the canonical frame.
    #[serde(default = "default_up")]
    pub up: [f64; 3],
    /// Whether each shape's length is removed too.
    #[serde(default)]
    pub scale: ScaleMode,
    /// [`ScaleMode::Length`]: the training shapes' mean polyline length (metres),
    /// the length of every canonical shape.
    #[serde(default)]
    pub length: Option<f64>,
}

/// The default vertical of the capture frame: `+z` (gravity along `−z`).
pub const DEFAULT_UP: [f64; 3] = [0.0, 0.0, 1.0];

fn default_up() -> [f64; 3] {
    DEFAULT_UP
}

/// [`PoseMode::Ends`] refuses chords closer to the vertical than this angle (rad):
/// the roll about such a chord is not defined by the vertical.
pub const ENDS_MIN_ANGLE: f64 = 0.05;

/// Iterations of the generalised Procrustes analysis (it converges in a handful).
const GPA_MAX_ITER: usize = 30;

impl PoseNormalizer {
    /// Fits the normaliser: for [`PoseMode::Rigid`] the Procrustes mean of `shapes`
    /// (all with the same number of ordered markers).
    ///
    /// # Errors
    /// [`FeatureError::InvalidConfig`] for `Rigid` on unordered clouds (`ordered` is
    /// false) or on shapes of unequal size; [`FeatureError::Empty`] for no shapes;
    /// non-finite points.
    pub fn fit(mode: PoseMode, shapes: &[Shape], ordered: bool) -> Result<Self> {
        Self::fit_with_up(mode, shapes, ordered, DEFAULT_UP)
    }

    /// [`PoseNormalizer::fit`] with the capture frame's vertical `up` (used by
    /// [`PoseMode::Ends`]; normalised here). For `Ends` every training shape's
    /// pose is found once, so a chord along the vertical fails here, at training.
    ///
    /// # Errors
    /// As [`PoseNormalizer::fit`]; a zero or non-finite `up`; for `Ends`, the
    /// first shape whose pose is undefined.
    pub fn fit_with_up(
        mode: PoseMode,
        shapes: &[Shape],
        ordered: bool,
        up: [f64; 3],
    ) -> Result<Self> {
        Self::fit_scaled(mode, ScaleMode::None, shapes, ordered, up)
    }

    /// [`PoseNormalizer::fit_with_up`] that with [`ScaleMode::Length`] also removes
    /// each shape's length: the mean polyline length of `shapes` becomes the
    /// canonical length (and, for `Rigid`, the Procrustes mean is fitted on the
    /// scaled shapes).
    ///
    /// # Errors
    /// As [`PoseNormalizer::fit_with_up`]; `Length` with [`PoseMode::None`] or on
    /// unordered clouds; a shape of zero length.
    pub fn fit_scaled(
        mode: PoseMode,
        scale: ScaleMode,
        shapes: &[Shape],
        ordered: bool,
        up: [f64; 3],
    ) -> Result<Self> {
        let up = unit(up).ok_or_else(|| {
            FeatureError::InvalidConfig(format!("pose: the vertical {up:?} is not a direction"))
        })?;
        let length = match scale {
            ScaleMode::None => None,
            ScaleMode::Length => Some(mean_length(mode, shapes, ordered)?),
        };
        let plain = |mode| Self {
            mode,
            reference: None,
            up,
            scale,
            length,
        };
        if matches!(mode, PoseMode::Rigid | PoseMode::Ends) && !ordered {
            return Err(FeatureError::InvalidConfig(format!(
                "pose {mode} needs ordered markers (it uses corresponding points); unordered clouds support pose none or translation"
            )));
        }
        match mode {
            PoseMode::Rigid => {
                let mut n = plain(mode);
                let scaled: Vec<Shape> = shapes
                    .par_iter()
                    .enumerate()
                    .map(|(i, s)| {
                        let k = n.scale_of(s).map_err(|e| at_shape(i, e))?;
                        Ok(s.iter().map(|p| p.map(|v| v / k)).collect())
                    })
                    .collect::<Result<_>>()?;
                n.reference = Some(Self::fit_rigid(&scaled)?);
                Ok(n)
            }
            PoseMode::Ends => {
                let n = plain(mode);
                shapes
                    .par_iter()
                    .enumerate()
                    .try_for_each(|(i, s)| n.pose_of(s).map(drop).map_err(|e| at_shape(i, e)))?;
                Ok(n)
            }
            _ => Ok(plain(mode)),
        }
    }

    /// The generalised-Procrustes mean of [`PoseMode::Rigid`].
    fn fit_rigid(shapes: &[Shape]) -> Result<Shape> {
        let first = shapes.first().ok_or_else(|| FeatureError::Empty {
            what: "pose normaliser: shapes".into(),
        })?;
        if let Some(i) = shapes.iter().position(|s| s.len() != first.len()) {
            return Err(FeatureError::InvalidConfig(format!(
                "pose rigid: shape {i} has {} markers, shape 0 has {}",
                shapes[i].len(),
                first.len()
            )));
        }
        let centred: Vec<Shape> = shapes
            .par_iter()
            .map(|s| centre(s))
            .collect::<Result<_>>()?;
        let plain = mean_shape(&centred);
        let mut reference = centred[0].clone();
        for _ in 0..GPA_MAX_ITER {
            let aligned: Vec<Shape> = centred
                .par_iter()
                .map(|s| Ok(rotate(&kabsch(s, &reference)?, s)))
                .collect::<Result<_>>()?;
            let mean = mean_shape(&aligned);
            let next = rotate(&kabsch(&mean, &reference)?, &mean);
            let change = rms(&next, &reference);
            reference = next;
            if change < 1e-12 * (1.0 + rms_norm(&reference)) {
                break;
            }
        }
        // gauge: orient the mean like the plain mean of the centred shapes
        Ok(rotate(&kabsch(&reference, &plain)?, &reference))
    }

    /// A shape's scale: 1, or with [`ScaleMode::Length`] its polyline length over
    /// the canonical length.
    ///
    /// # Errors
    /// [`FeatureError::InvalidConfig`] for a shape of zero length, or `Length`
    /// without a canonical length (an incomplete `model.json` entry).
    pub fn scale_of(&self, shape: &[Point]) -> Result<f64> {
        match (self.scale, self.length) {
            (ScaleMode::None, _) => Ok(1.0),
            (ScaleMode::Length, Some(l)) => {
                let s = polyline_length(shape) / l;
                if s.is_finite() && s > 0.0 {
                    Ok(s)
                } else {
                    Err(FeatureError::InvalidConfig(
                        "pose scale length: the shape has zero length (all markers coincide)"
                            .into(),
                    ))
                }
            }
            (ScaleMode::Length, None) => Err(FeatureError::InvalidConfig(
                "pose scale length without a canonical length (the model.json entry is incomplete)"
                    .into(),
            )),
        }
    }

    /// The normaliser that removes nothing.
    pub fn none() -> Self {
        Self::default()
    }

    /// The pose of one shape (`x_world = R x_canonical + t`).
    ///
    /// # Errors
    /// Empty or non-finite shapes; for `Rigid`, a shape with another number of
    /// markers than the reference ([`CoreError::Dim`]).
    pub fn pose_of(&self, shape: &[Point]) -> Result<Pose> {
        if self.mode == PoseMode::None {
            return Ok(Pose::IDENTITY);
        }
        check_cloud("pose: shape", shape)?;
        let t = centroid(shape)?;
        let rotation = match (&self.mode, &self.reference) {
            (PoseMode::Rigid, Some(r)) => transpose(&kabsch(shape, r)?),
            (PoseMode::Rigid, None) => {
                return Err(FeatureError::InvalidConfig(
                    "pose rigid without a reference shape (the model.json entry is incomplete)"
                        .into(),
                ))
            }
            (PoseMode::Ends, _) => ends_frame(shape, self.up)?,
            _ => Pose::IDENTITY.rotation,
        };
        Ok(Pose::rigid(rotation, t).with_scale(self.scale_of(shape)?))
    }

    /// The canonical shape and the pose of one shape.
    ///
    /// # Errors
    /// As [`PoseNormalizer::pose_of`].
    pub fn canonical(&self, shape: &[Point]) -> Result<(Shape, Pose)> {
        let pose = self.pose_of(shape)?;
        if self.mode == PoseMode::None {
            return Ok((shape.to_vec(), pose));
        }
        Ok((shape.iter().map(|&p| pose.invert_point(p)).collect(), pose))
    }

    /// [`PoseNormalizer::canonical`] of many shapes, in parallel.
    ///
    /// # Errors
    /// The first failing shape's error, with its index.
    pub fn canonical_batch(&self, shapes: &[Shape]) -> Result<(Vec<Shape>, Vec<Pose>)> {
        if self.mode == PoseMode::None {
            return Ok((shapes.to_vec(), vec![Pose::IDENTITY; shapes.len()]));
        }
        let r: Vec<(Shape, Pose)> = shapes
            .par_iter()
            .enumerate()
            .map(|(i, s)| self.canonical(s).map_err(|e| at_shape(i, e)))
            .collect::<Result<_>>()?;
        Ok(r.into_iter().unzip())
    }

    /// One line saying which frame the model's shapes are in.
    pub fn frame_description(&self) -> String {
        let frame = self.rotation_description();
        match (self.scale, self.length) {
            (ScaleMode::Length, Some(l)) => format!(
                "{frame}; scaled about the centroid to the training shapes' mean length {l:.4} m (each shape's own length over it is its pose's scale)"
            ),
            _ => frame,
        }
    }

    fn rotation_description(&self) -> String {
        match self.mode {
            PoseMode::None => "world (no pose normalisation)".into(),
            PoseMode::Translation => "model frame: centroid at the origin".into(),
            PoseMode::Rigid => {
                "model frame: centroid at the origin, rotated onto the training set's Procrustes mean"
                    .into()
            }
            PoseMode::Ends => format!(
                "model frame: centroid at the origin, x along the chord from the first to the last marker, z the capture frame's vertical {:?} made orthogonal to it",
                self.up
            ),
        }
    }
}

/// The rotation (columns: chord, vertical × chord, vertical) of
/// [`PoseMode::Ends`] for one shape.
///
/// # Errors
/// [`FeatureError::InvalidConfig`] when the end markers coincide or their chord
/// is within [`ENDS_MIN_ANGLE`] of the vertical.
fn ends_frame(shape: &[Point], up: [f64; 3]) -> Result<[[f64; 3]; 3]> {
    let (a, b) = (
        Vector3::from(shape[0]),
        Vector3::from(shape[shape.len() - 1]),
    );
    let v = Vector3::from(up);
    let e1 = (b - a).try_normalize(1e-12).ok_or_else(|| {
        FeatureError::InvalidConfig("pose ends: the first and last markers coincide".into())
    })?;
    let along = e1.dot(&v);
    if along.abs() > ENDS_MIN_ANGLE.cos() {
        return Err(FeatureError::InvalidConfig(format!(
            "pose ends: the chord from the first to the last marker is within {:.1}° of the vertical {up:?}, so the roll about it is undefined",
            ENDS_MIN_ANGLE.to_degrees()
        )));
    }
    let e3 = (v - e1 * along).normalize();
    let e2 = e3.cross(&e1);
    Ok(std::array::from_fn(|i| [e1[i], e2[i], e3[i]]))
}

/// The mean polyline length of the training shapes, for [`ScaleMode::Length`].
fn mean_length(mode: PoseMode, shapes: &[Shape], ordered: bool) -> Result<f64> {
    if !ordered || mode == PoseMode::None {
        return Err(FeatureError::InvalidConfig(format!(
            "pose scale length needs ordered markers and a pose other than none (got pose {mode}{})",
            if ordered { "" } else { " on unordered clouds" }
        )));
    }
    if shapes.is_empty() {
        return Err(FeatureError::Empty {
            what: "pose normaliser: shapes".into(),
        });
    }
    for (i, s) in shapes.iter().enumerate() {
        check_cloud("pose: shape", s).map_err(|e| at_shape(i, e))?;
    }
    let l = shapes.iter().map(|s| polyline_length(s)).sum::<f64>() / shapes.len() as f64;
    if l > 0.0 && l.is_finite() {
        Ok(l)
    } else {
        Err(FeatureError::InvalidConfig(
            "pose scale length: the training shapes have zero length".into(),
        ))
    }
}

fn unit(v: [f64; 3]) -> Option<[f64; 3]> {
    let n = Vector3::from(v).norm();
    (n.is_finite() && n > 0.0).then(|| v.map(|x| x / n))
}

fn at_shape(i: usize, e: FeatureError) -> FeatureError {
    match e {
        FeatureError::NonFinite { what, index, axis } => FeatureError::NonFinite {
            what: format!("{what} {i}"),
            index,
            axis,
        },
        FeatureError::Core(CoreError::Dim {
            what,
            expected,
            got,
        }) => CoreError::dim(format!("shape {i}: {what}"), expected, got).into(),
        FeatureError::InvalidConfig(m) => FeatureError::InvalidConfig(format!("shape {i}: {m}")),
        e => e,
    }
}

fn transpose(r: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    arr3(&mat3(r).transpose())
}

fn rotate(r: &[[f64; 3]; 3], s: &[Point]) -> Shape {
    Pose::rigid(*r, [0.0; 3]).apply(s)
}

fn centre(s: &[Point]) -> Result<Shape> {
    check_cloud("pose normaliser: shape", s)?;
    let c = centroid(s)?;
    Ok(s.iter()
        .map(|p| [p[0] - c[0], p[1] - c[1], p[2] - c[2]])
        .collect())
}

fn mean_shape(shapes: &[Shape]) -> Shape {
    let n = shapes.len() as f64;
    (0..shapes[0].len())
        .map(|j| std::array::from_fn(|a| shapes.iter().map(|s| s[j][a]).sum::<f64>() / n))
        .collect()
}

fn rms(a: &[Point], b: &[Point]) -> f64 {
    let s: f64 = a
        .iter()
        .zip(b)
        .map(|(p, q)| (0..3).map(|i| (p[i] - q[i]).powi(2)).sum::<f64>())
        .sum();
    (s / a.len() as f64).sqrt()
}

fn rms_norm(a: &[Point]) -> f64 {
    rms(a, &vec![[0.0; 3]; a.len()])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rot_z(th: f64) -> Pose {
        Pose {
            rotation: [
                [th.cos(), -th.sin(), 0.0],
                [th.sin(), th.cos(), 0.0],
                [0.0, 0.0, 1.0],
            ],
            translation: [0.0; 3],
            scale: 1.0,
        }
    }

    fn close(a: &[Point], b: &[Point], tol: f64) -> bool {
        a.iter()
            .zip(b)
            .all(|(p, q)| (0..3).all(|i| (p[i] - q[i]).abs() < tol))
    }

    fn arch(n: usize, h: f64) -> Shape {
        (0..n)
            .map(|j| {
                let t = j as f64 / (n - 1) as f64;
                [
                    0.5 * t,
                    0.03 * (6.0 * t).sin(),
                    h * (std::f64::consts::PI * t).sin(),
                ]
            })
            .collect()
    }

    fn some_pose(seed: u64) -> Pose {
        let s = seed as f64;
        Pose::from_quaternion(
            [
                1.0,
                0.3 * (s + 1.0).sin(),
                -0.2 * s.cos(),
                0.4 * (2.0 * s).sin(),
            ],
            [0.1 * s, -0.05, 0.02 * s],
        )
    }

    #[test]
    fn quaternion_round_trip_and_orthonormal() {
        for s in 0..20 {
            let p = some_pose(s);
            let r = mat3(&p.rotation);
            assert!((r * r.transpose() - Matrix3::identity()).norm() < 1e-12);
            assert!((r.determinant() - 1.0).abs() < 1e-12);
            let back = Pose::from_quaternion(p.quaternion(), p.translation);
            assert!((mat3(&back.rotation) - r).norm() < 1e-12, "seed {s}");
        }
        // a half turn (trace −1) takes another branch of Shepperd's method
        let half = rot_z(std::f64::consts::PI);
        let back = Pose::from_quaternion(half.quaternion(), [0.0; 3]);
        assert!((mat3(&back.rotation) - mat3(&half.rotation)).norm() < 1e-12);
    }

    #[test]
    fn slerp_endpoints_and_midpoint() {
        let a = Pose {
            translation: [1.0, 2.0, 3.0],
            ..rot_z(0.2)
        };
        let b = Pose {
            translation: [3.0, 0.0, -1.0],
            scale: 2.0,
            ..rot_z(1.0)
        };
        let at0 = a.interpolate(&b, 0.0);
        let at1 = a.interpolate(&b, 1.0);
        assert!((mat3(&at0.rotation) - mat3(&a.rotation)).norm() < 1e-12);
        assert!((mat3(&at1.rotation) - mat3(&b.rotation)).norm() < 1e-12);
        assert_eq!(at1.translation, b.translation);
        let mid = a.interpolate(&b, 0.5);
        assert!((mat3(&mid.rotation) - mat3(&rot_z(0.6).rotation)).norm() < 1e-12);
        assert_eq!(mid.translation, [2.0, 1.0, 1.0]);
        assert_eq!((at0.scale, mid.scale, at1.scale), (1.0, 1.5, 2.0));
        // constant angular speed: a quarter of the way is a quarter of the angle
        let q = a.interpolate(&b, 0.25);
        assert!((mat3(&q.rotation) - mat3(&rot_z(0.4).rotation)).norm() < 1e-12);
        // the shorter arc: from −170° to +170° passes through 180°, not 0°
        let (c, d) = (rot_z(-170f64.to_radians()), rot_z(170f64.to_radians()));
        let m = c.interpolate(&d, 0.5);
        assert!(
            (m.angle() - std::f64::consts::PI).abs() < 1e-9,
            "{}",
            m.angle()
        );
    }

    #[test]
    fn kabsch_recovers_a_known_rotation() {
        let s = arch(9, 0.1);
        for seed in 0..10 {
            let p = some_pose(seed);
            let moved = p.apply(&s);
            let r = kabsch(&s, &moved).unwrap();
            assert!((mat3(&r) - mat3(&p.rotation)).norm() < 1e-10, "seed {seed}");
        }
        assert!(kabsch(&s, &s[..3]).is_err());
    }

    #[test]
    fn rigidly_moved_shapes_have_the_same_canonical_shape() {
        let shapes: Vec<Shape> = (0..30)
            .map(|i| some_pose(i).apply(&arch(8, 0.05 + 0.005 * i as f64)))
            .collect();
        for mode in [PoseMode::Translation, PoseMode::Rigid] {
            let n = PoseNormalizer::fit(mode, &shapes, true).unwrap();
            for (i, s) in shapes.iter().enumerate().take(5) {
                let extra = Pose {
                    translation: [0.3, -0.7, 0.1],
                    scale: 1.0,
                    ..if mode == PoseMode::Rigid {
                        some_pose(100 + i as u64)
                    } else {
                        Pose::IDENTITY
                    }
                };
                let (c0, p0) = n.canonical(s).unwrap();
                let (c1, _) = n.canonical(&extra.apply(s)).unwrap();
                assert!(close(&c0, &c1, 1e-10), "{mode} shape {i}");
                // re-posing round trip
                assert!(close(&p0.apply(&c0), s, 1e-12));
                let c = centroid(&c0).unwrap();
                assert!(c.iter().all(|v| v.abs() < 1e-12));
            }
        }
        // every arch lands in one frame: the canonical shapes differ only in height
        let n = PoseNormalizer::fit(PoseMode::Rigid, &shapes, true).unwrap();
        let (c, _) = n.canonical_batch(&shapes).unwrap();
        let (c_a, _) = n.canonical(&arch(8, 0.05)).unwrap();
        assert!(close(&c[0], &c_a, 1e-10));
    }

    #[test]
    fn none_is_the_identity_and_rigid_refuses_clouds() {
        let s = arch(6, 0.1);
        let n = PoseNormalizer::none();
        let (c, p) = n.canonical(&s).unwrap();
        assert_eq!(c, s);
        assert_eq!(p, Pose::IDENTITY);
        assert!(matches!(
            PoseNormalizer::fit(PoseMode::Rigid, std::slice::from_ref(&s), false),
            Err(FeatureError::InvalidConfig(_))
        ));
        assert!("sideways".parse::<PoseMode>().is_err());
        assert_eq!("rigid".parse::<PoseMode>().unwrap(), PoseMode::Rigid);
    }

    /// An S in the x–z plane: the half next to the first marker bulges up.
    fn s_shape(n: usize, h: f64) -> Shape {
        (0..n)
            .map(|j| {
                let t = j as f64 / (n - 1) as f64;
                [0.5 * t, 0.0, h * (2.0 * std::f64::consts::PI * t).sin()]
            })
            .collect()
    }

    fn rot_y(th: f64) -> Pose {
        Pose {
            rotation: [
                [th.cos(), 0.0, th.sin()],
                [0.0, 1.0, 0.0],
                [-th.sin(), 0.0, th.cos()],
            ],
            translation: [0.0; 3],
            scale: 1.0,
        }
    }

    #[test]
    fn ends_removes_yaw_and_pitch_and_keeps_up_and_down() {
        let shapes: Vec<Shape> = (0..10)
            .map(|i| s_shape(8, 0.01 + 0.002 * i as f64))
            .collect();
        let n = PoseNormalizer::fit(PoseMode::Ends, &shapes, true).unwrap();
        for (i, s) in shapes.iter().enumerate() {
            let (c0, p0) = n.canonical(s).unwrap();
            // yaw about the vertical, pitch about y, and a shift: the same canonical shape
            let moved = Pose {
                translation: [0.2, -0.1, 0.4],
                scale: 1.0,
                rotation: arr3(&(mat3(&rot_z(0.7).rotation) * mat3(&rot_y(0.2).rotation))),
            }
            .apply(s);
            let (c1, p1) = n.canonical(&moved).unwrap();
            assert!(close(&c0, &c1, 1e-12), "shape {i}");
            assert!(close(&p1.apply(&c1), &moved, 1e-12));
            assert!(close(&p0.apply(&c0), s, 1e-12));
            // the chord is the x axis and the S keeps its sign (first half up)
            let (a, b) = (c0[0], c0[7]);
            assert!(a[1].abs() < 1e-12 && a[2].abs() < 1e-12 && b[1].abs() < 1e-12);
            assert!(b[0] > a[0]);
            assert!(
                c0[2][2] > c0[0][2] + 0.005 && c0[5][2] < c0[0][2] - 0.005,
                "shape {i}"
            );
        }
        // Kabsch onto the mean turns an S to cancel its linear part; the end frame
        // does not: a pitched S stays distinguishable from its mirror image
        let mirror: Shape = s_shape(8, 0.02)
            .iter()
            .map(|p| [p[0], p[1], -p[2]])
            .collect();
        let (c, _) = n.canonical(&s_shape(8, 0.02)).unwrap();
        let (m, _) = n.canonical(&rot_y(0.1).apply(&mirror)).unwrap();
        assert!(rms(&c, &m) > 0.01);
    }

    /// A shape scaled by `k` about the origin.
    fn scaled(s: &[Point], k: f64) -> Shape {
        s.iter().map(|p| p.map(|v| v * k)).collect()
    }

    #[test]
    fn length_scale_removes_the_bar_length_and_puts_it_back() {
        let shapes: Vec<Shape> = (0..6)
            .map(|i| scaled(&s_shape(8, 0.01 + 0.003 * i as f64), 1.0 + 0.02 * i as f64))
            .collect();
        let mean = shapes.iter().map(|s| polyline_length(s)).sum::<f64>() / 6.0;
        for mode in [PoseMode::Translation, PoseMode::Rigid, PoseMode::Ends] {
            let n = PoseNormalizer::fit_scaled(mode, ScaleMode::Length, &shapes, true, DEFAULT_UP)
                .unwrap();
            assert!((n.length.unwrap() - mean).abs() < 1e-15, "{mode}");
            for (i, s) in shapes.iter().enumerate() {
                let (c0, p0) = n.canonical(s).unwrap();
                assert!((polyline_length(&c0) - mean).abs() < 1e-12, "{mode} {i}");
                assert!((p0.scale - polyline_length(s) / mean).abs() < 1e-12);
                assert!(close(&p0.apply(&c0), s, 1e-12), "{mode} {i}");
                // a 15 % longer bar, moved (and turned, where the mode removes
                // rotations): the same canonical shape
                let turn = match mode {
                    PoseMode::Translation => Pose::IDENTITY,
                    _ => rot_z(0.3),
                };
                let longer = Pose {
                    translation: [0.2, -0.1, 0.4],
                    scale: 1.15,
                    ..turn
                }
                .apply(s);
                let (c1, p1) = n.canonical(&longer).unwrap();
                assert!(close(&c0, &c1, 1e-12), "{mode} {i}");
                assert!((p1.scale - 1.15 * p0.scale).abs() < 1e-12);
                assert!(close(&p1.apply(&c1), &longer, 1e-12));
            }
            assert!(n.frame_description().contains("mean length"));
        }
        // without the scale the longer bar's canonical shape is longer
        let n = PoseNormalizer::fit(PoseMode::Ends, &shapes, true).unwrap();
        let (c, p) = n.canonical(&scaled(&shapes[0], 1.15)).unwrap();
        assert_eq!(p.scale, 1.0);
        assert!((polyline_length(&c) - 1.15 * polyline_length(&shapes[0])).abs() < 1e-12);
    }

    #[test]
    fn length_scale_needs_markers_a_pose_and_a_length() {
        let s = s_shape(8, 0.02);
        let one = std::slice::from_ref(&s);
        for (mode, ordered) in [(PoseMode::None, true), (PoseMode::Translation, false)] {
            let e = PoseNormalizer::fit_scaled(mode, ScaleMode::Length, one, ordered, DEFAULT_UP)
                .unwrap_err()
                .to_string();
            assert!(e.contains("ordered markers and a pose"), "{e}");
        }
        let flat = vec![[0.1, 0.2, 0.3]; 8];
        let n = PoseNormalizer::fit_scaled(
            PoseMode::Translation,
            ScaleMode::Length,
            one,
            true,
            DEFAULT_UP,
        )
        .unwrap();
        let e = n.pose_of(&flat).unwrap_err().to_string();
        assert!(e.contains("zero length"), "{e}");
        let incomplete = PoseNormalizer { length: None, ..n };
        let e = incomplete.pose_of(&s).unwrap_err().to_string();
        assert!(e.contains("incomplete"), "{e}");
        assert_eq!("length".parse::<ScaleMode>().unwrap(), ScaleMode::Length);
        assert!("huge".parse::<ScaleMode>().is_err());
    }

    #[test]
    fn poses_and_normalisers_written_before_the_scale_read_as_unscaled() {
        let p: Pose =
            serde_json::from_str(r#"{"rotation":[[1,0,0],[0,1,0],[0,0,1]],"translation":[1,2,3]}"#)
                .unwrap();
        assert_eq!(p, Pose::rigid(Pose::IDENTITY.rotation, [1.0, 2.0, 3.0]));
        let n: PoseNormalizer = serde_json::from_str(r#"{"mode":"ends"}"#).unwrap();
        assert_eq!(
            (n.scale, n.length, n.up),
            (ScaleMode::None, None, DEFAULT_UP)
        );
    }

    #[test]
    fn ends_refuses_vertical_chords_clouds_and_bad_verticals() {
        let s = s_shape(8, 0.02);
        let vertical = rot_y(std::f64::consts::FRAC_PI_2).apply(&s);
        let e = PoseNormalizer::fit(PoseMode::Ends, &[s.clone(), vertical.clone()], true)
            .unwrap_err()
            .to_string();
        assert!(e.contains("shape 1") && e.contains("vertical"), "{e}");
        // the same chord is fine with another vertical
        let n = PoseNormalizer::fit_with_up(
            PoseMode::Ends,
            std::slice::from_ref(&vertical),
            true,
            [0.0, 2.0, 0.0],
        )
        .unwrap();
        assert_eq!(n.up, [0.0, 1.0, 0.0]);
        assert!(n.canonical(&vertical).is_ok());
        assert!(PoseNormalizer::fit(PoseMode::Ends, std::slice::from_ref(&s), false).is_err());
        assert!(PoseNormalizer::fit_with_up(
            PoseMode::Ends,
            std::slice::from_ref(&s),
            true,
            [0.0; 3]
        )
        .is_err());
        let closed: Shape = vec![[0.0; 3], [0.1, 0.0, 0.0], [0.0; 3]];
        assert!(n.canonical(&closed).is_err());
        assert_eq!("ends".parse::<PoseMode>().unwrap(), PoseMode::Ends);
        assert_eq!(PoseMode::Ends.to_string(), "ends");
    }

    #[test]
    fn reference_keeps_the_average_frame() {
        // shapes in the world frame with small rotations about it: the reference is
        // oriented like them (not like shape 0)
        let base = arch(8, 0.08);
        let shapes: Vec<Shape> = (0..40)
            .map(|i| {
                let th = 0.05 * ((i as f64) * 1.3).sin();
                rot_z(th).apply(&base)
            })
            .collect();
        let n = PoseNormalizer::fit(PoseMode::Rigid, &shapes, true).unwrap();
        let (c, _) = n.canonical(&base).unwrap();
        let angle = PoseNormalizer::fit(PoseMode::Translation, std::slice::from_ref(&base), true)
            .unwrap()
            .canonical(&base)
            .map(|(b, _)| kabsch(&b, &c).unwrap())
            .map(|r| {
                Pose {
                    rotation: r,
                    translation: [0.0; 3],
                    scale: 1.0,
                }
                .angle()
            })
            .unwrap();
        assert!(angle < 0.02, "{angle}");
    }
}
