//! A trained model as a user holds it: load once, then encode shapes, decode
//! codes, take Jacobians and metrics, and predict classes (the verbs of
//! `lasesom-plan encode | decode | predict` and of the Python `Model`).
//!
//! Every input passes the one input policy of [`crate::inputs`]: missing markers
//! under the [`MissingPolicy`], the model's range check on each shape, the
//! far-off-code check on each code.

use crate::error::{bail, ensure, Context, Result};
use crate::inputs::InputGuard;
use crate::missing::{MissingPolicy, MissingReport};
use lasesom_core::{Decoder, Mat, Shape, ShapeKind};
use lasesom_data::{npy, Dataset};
use lasesom_features::Pose;
use lasesom_models::{LatentModel, ModelKind};
use lasesom_planning::{KnnClassifier, Votes};
use std::path::{Path, PathBuf};

/// Columns of one pose row in `poses.npy`: translation (x, y, z), unit
/// quaternion (w, x, y, z; w ≥ 0), scale.
pub const POSE_COLUMNS: usize = 8;

/// A trained model with its input guards.
pub struct Model {
    inner: LatentModel,
    guard: InputGuard,
    dir: PathBuf,
}

impl std::fmt::Debug for Model {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Model")
            .field("dir", &self.dir)
            .field("kind", &self.inner.kind())
            .field("latent_dim", &self.latent_dim())
            .finish()
    }
}

/// Codes of shapes and the pose split off each one.
#[derive(Clone, Debug, PartialEq)]
pub struct Encoded {
    /// One code per shape (`p × k`).
    pub codes: Mat,
    /// World pose of each shape (`x_world = s R x_model + t`).
    pub poses: Vec<Pose>,
    /// Rows whose code lies farther from the training codes than any training
    /// code (the range guard's `far_off_code`).
    pub far_off: Vec<usize>,
}

/// Shapes decoded from codes.
#[derive(Clone, Debug, PartialEq)]
pub struct Decoded {
    /// One flattened shape per code (`p × 3q`), metres.
    pub shapes: Mat,
    /// `"world"` when poses were applied, else the model frame's description.
    pub frame: String,
    /// Rows whose code lies far from the training codes.
    pub far_off: Vec<usize>,
}

/// Shapes read for a model: from a data set or a shape file, after the
/// missing-marker policy.
#[derive(Clone, Debug)]
pub struct Shapes {
    /// The shapes (world frame, metres).
    pub shapes: Vec<Shape>,
    /// Their labels, when a data set has them.
    pub labels: Option<Vec<usize>>,
    /// Class names of the data set (index = label).
    pub class_names: Option<Vec<String>>,
    /// What the missing-marker policy did.
    pub missing: MissingReport,
}

/// Where shapes come from.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum ShapeSource {
    /// A data-set folder.
    Data(PathBuf),
    /// A shape file: `.npy` of `(q, 3)` or `(p, q, 3)`, or one `.ply` / `.pcd` cloud.
    File(PathBuf),
}

impl ShapeSource {
    /// The path, for messages and reports.
    pub fn path(&self) -> &Path {
        match self {
            Self::Data(p) | Self::File(p) => p,
        }
    }
}

impl Model {
    /// Loads the checkpoint in `dir`; `missing` is the policy for the shapes it
    /// is given later.
    ///
    /// # Errors
    /// An unreadable or inconsistent checkpoint.
    pub fn load(dir: &Path, missing: MissingPolicy) -> Result<Self> {
        let ctx = || format!("cannot load model checkpoint {}", dir.display());
        let inner = LatentModel::load(dir).with_context(ctx)?;
        let guard = InputGuard::new(&inner, missing).with_context(ctx)?;
        Ok(Self {
            inner,
            guard,
            dir: dir.to_path_buf(),
        })
    }

    /// The underlying latent model (a [`Decoder`] and an encoder).
    pub fn latent_model(&self) -> &LatentModel {
        &self.inner
    }

    /// The checkpoint folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// PCA, marker AE or PointNet AE.
    pub fn kind(&self) -> ModelKind {
        self.inner.kind()
    }

    /// Width `k` of a code.
    pub fn latent_dim(&self) -> usize {
        Decoder::latent_dim(&self.inner)
    }

    /// Ordered markers or clouds.
    pub fn shape_kind(&self) -> ShapeKind {
        self.inner.shape_kind()
    }

    /// Points of a decoded shape.
    pub fn output_points(&self) -> usize {
        self.inner.output_points()
    }

    /// The training codes (`latent.npy`), when the checkpoint records them.
    ///
    /// # Errors
    /// An unreadable `latent.npy`.
    pub fn training_codes(&self) -> Result<Mat> {
        Ok(self.inner.training_codes()?)
    }

    /// Reads shapes from a data set or a shape file under the missing-marker
    /// policy, and checks that they fit the model (shape kind, marker count,
    /// training range).
    ///
    /// # Errors
    /// Unreadable input, missing markers under `error`, shapes that do not fit.
    pub fn read_shapes(&self, source: &ShapeSource) -> Result<Shapes> {
        let read = match source {
            ShapeSource::Data(dir) => self.read_dataset(dir)?,
            ShapeSource::File(path) => self.read_file(path)?,
        };
        let points = read.shapes.iter().map(Vec::len).min().unwrap_or(0);
        self.inner
            .check_compatible(self.shape_kind(), points)
            .with_context(|| {
                format!(
                    "model {} does not fit {}",
                    self.dir.display(),
                    source.path().display()
                )
            })?;
        Ok(read)
    }

    fn read_dataset(&self, dir: &Path) -> Result<Shapes> {
        let (data, missing) =
            crate::missing::load_dataset(dir, self.guard.policy, self.guard.fill())?;
        ensure!(
            data.kind == self.shape_kind(),
            "data set {} holds {:?} shapes, model {} expects {:?}",
            dir.display(),
            data.kind,
            self.dir.display(),
            self.shape_kind()
        );
        self.guard.check_dataset(&data)?;
        Ok(Shapes {
            labels: data.labels.clone(),
            class_names: data.classes.clone(),
            shapes: data.shapes,
            missing,
        })
    }

    fn read_file(&self, path: &Path) -> Result<Shapes> {
        let raw = crate::load::read_shapes_file(path)?;
        let mut missing = MissingReport {
            policy: self.guard.policy,
            shapes_total: raw.len(),
            markers_total: raw.iter().map(Vec::len).sum(),
            ..MissingReport::default()
        };
        let mut shapes = Vec::with_capacity(raw.len());
        for (i, s) in raw.into_iter().enumerate() {
            let holes = s.iter().filter(|p| p.iter().any(|v| v.is_nan())).count();
            missing.shapes_with_missing += usize::from(holes > 0);
            missing.markers_missing += holes;
            let name = PathBuf::from(format!("{} shape {i}", path.display()));
            let (s, filled) = self.guard.prepare_shape(s, &name)?;
            missing.filled += filled.len();
            shapes.push(s);
        }
        Ok(Shapes {
            shapes,
            labels: None,
            class_names: None,
            missing,
        })
    }

    /// Encodes shapes (world frame): the pose split off, features, encoder,
    /// and the far-off-code check of every code (one warning on stderr).
    ///
    /// # Errors
    /// Shapes that do not fit the model, or a pose the normaliser cannot take.
    pub fn encode(&self, shapes: &[Shape]) -> Result<Encoded> {
        ensure!(!shapes.is_empty(), "no shapes to encode");
        let points = shapes.iter().map(Vec::len).min().unwrap_or(0);
        self.inner.check_compatible(self.shape_kind(), points)?;
        let (_, poses) = self.inner.canonical_shapes(shapes)?;
        let codes = self.inner.encode_shapes(shapes)?;
        let far_off = self.guard.far_off_rows(&codes, "encoded shapes");
        Ok(Encoded {
            codes,
            poses,
            far_off,
        })
    }

    /// Decodes codes to shapes: in the model frame, or in the world when
    /// `poses` (one per code) are given. Any finite code is accepted; codes far
    /// from the training codes are flagged with a warning on stderr.
    ///
    /// # Errors
    /// Codes of the wrong width, non-finite codes, a pose count that differs
    /// from the code count.
    pub fn decode(&self, codes: &Mat, poses: Option<&[Pose]>) -> Result<Decoded> {
        self.check_codes(codes, "codes")?;
        if let Some(p) = poses {
            ensure!(
                p.len() == codes.rows,
                "{} poses for {} codes: give one pose per code",
                p.len(),
                codes.rows
            );
        }
        let far_off = self.guard.far_off_rows(codes, "decoded codes");
        let mut shapes = self.inner.decode(codes);
        let frame = match poses {
            Some(p) => {
                for (j, pose) in p.iter().enumerate() {
                    pose.apply_flat(shapes.row_mut(j));
                }
                "world".to_string()
            }
            None => self.inner.frame(),
        };
        Ok(Decoded {
            shapes,
            frame,
            far_off,
        })
    }

    /// The decoder's Jacobian `J = ∂g/∂z` at each code (`3q × k` each).
    ///
    /// # Errors
    /// As [`Model::decode`].
    pub fn jacobian(&self, codes: &Mat) -> Result<Vec<Mat>> {
        self.check_codes(codes, "codes")?;
        Ok(self.inner.jacobian(codes))
    }

    /// The pulled-back metric `G(z) = JᵀJ` at each code (`k × k` each).
    ///
    /// # Errors
    /// As [`Model::decode`].
    pub fn metric(&self, codes: &Mat) -> Result<Vec<Mat>> {
        Ok(self
            .jacobian(codes)?
            .iter()
            .map(|j| j.transpose().matmul(j))
            .collect())
    }

    /// Checks that `codes` has the model's width and finite values; `what`
    /// names them in the message.
    ///
    /// # Errors
    /// A wrong width or a non-finite value.
    pub fn check_codes(&self, codes: &Mat, what: &str) -> Result<()> {
        let k = self.latent_dim();
        ensure!(
            codes.cols == k,
            "{what}: {} columns, but model {} has {k}-d codes",
            codes.cols,
            self.dir.display()
        );
        if let Some(i) = codes.data.iter().position(|v| !v.is_finite()) {
            bail!(
                "{what}: non-finite value {} at row {}, column {}",
                codes.data[i],
                i / k,
                i % k
            );
        }
        Ok(())
    }

    /// A kNN classifier (`k` neighbours) on the codes of a labelled training
    /// set, with its class names.
    ///
    /// # Errors
    /// A training set without labels; `k` of 0 or above its size.
    pub fn classifier(&self, train: &Dataset, k: usize) -> Result<Classifier> {
        let labels = train.labels.clone().with_context(|| {
            format!(
                "training data {} has no labels.npy: predict needs labelled training shapes",
                train.dir.display()
            )
        })?;
        let codes = self
            .inner
            .encode_shapes(&train.shapes)
            .with_context(|| format!("encoding training data {}", train.dir.display()))?;
        let knn = KnnClassifier::fit(&codes, &labels, k)
            .with_context(|| format!("--k {k} on training data {}", train.dir.display()))?;
        let n_classes = train.num_classes().unwrap_or(knn.n_classes());
        let class_names = (0..n_classes)
            .map(|c| {
                train
                    .class_name(c)
                    .map_or(format!("class {c}"), str::to_string)
            })
            .collect();
        Ok(Classifier { knn, class_names })
    }
}

/// A kNN classifier on training codes, with the training set's class names.
#[derive(Debug)]
pub struct Classifier {
    knn: KnnClassifier,
    /// Class names (index = label).
    pub class_names: Vec<String>,
}

impl Classifier {
    /// Labels, vote shares (`p × C`, `C` = number of class names) and the
    /// distance to the nearest training code of each code.
    ///
    /// # Errors
    /// Codes of another width than the training codes.
    pub fn predict(&self, codes: &Mat) -> Result<Votes> {
        let mut v = self.knn.predict_votes(codes)?;
        let c = self.class_names.len();
        if v.shares.cols < c {
            let mut wide = Mat::zeros(v.shares.rows, c);
            for r in 0..v.shares.rows {
                wide.row_mut(r)[..v.shares.cols].copy_from_slice(v.shares.row(r));
            }
            v.shares = wide;
        }
        Ok(v)
    }
}

/// Reads `poses.npy`: `(p, 8)` rows of translation, unit quaternion (w first)
/// and scale, as `encode` writes them.
///
/// # Errors
/// An unreadable file, another shape, a non-unit quaternion or a scale ≤ 0.
pub fn read_poses(path: &Path) -> Result<Vec<Pose>> {
    let a = npy::read_f64(path)?;
    let p = match a.shape.as_slice() {
        [p, c] if *c == POSE_COLUMNS => *p,
        s => bail!(
            "{}: expected a (poses, {POSE_COLUMNS}) array of translation, quaternion (w, x, y, z) and scale, got shape {s:?}",
            path.display()
        ),
    };
    (0..p)
        .map(|i| {
            let r = &a.data[i * POSE_COLUMNS..(i + 1) * POSE_COLUMNS];
            let q = [r[3], r[4], r[5], r[6]];
            let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
            ensure!(
                (norm - 1.0).abs() < 1e-6,
                "{}: row {i}: the quaternion ({}, {}, {}, {}) has norm {norm}, expected a unit quaternion",
                path.display(),
                q[0],
                q[1],
                q[2],
                q[3]
            );
            ensure!(
                r[7] > 0.0,
                "{}: row {i}: scale {} must be positive",
                path.display(),
                r[7]
            );
            Ok(Pose::from_quaternion(q, [r[0], r[1], r[2]]).with_scale(r[7]))
        })
        .collect()
}

/// The `(p, 8)` array of `poses.npy` (see [`read_poses`]).
pub fn pose_rows(poses: &[Pose]) -> Mat {
    let rows: Vec<Vec<f64>> = poses
        .iter()
        .map(|p| {
            let q = p.quaternion();
            let t = p.translation;
            vec![t[0], t[1], t[2], q[0], q[1], q[2], q[3], p.scale]
        })
        .collect();
    if rows.is_empty() {
        return Mat::zeros(0, POSE_COLUMNS);
    }
    Mat::from_rows(&rows)
}
