//! The jobs `encode`, `decode` and `predict`: shapes to codes (and poses), codes
//! to shapes, shapes to classes by a kNN on the training codes. Each writes its
//! arrays as `.npy` and a JSON report; a failed job leaves no output behind.

use crate::error::{bail, Context, Result};
use crate::missing::{MissingPolicy, MissingReport};
use crate::model::{pose_rows, read_poses, Model, ShapeSource};
use crate::output::{with_out_dir, write_json};
use lasesom_core::Mat;
use lasesom_data::npy;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// `encode`: the codes and poses of shapes.
#[derive(Clone, Debug)]
pub struct EncodeJob {
    /// Checkpoint folder.
    pub model: PathBuf,
    /// The shapes.
    pub source: ShapeSource,
    /// Missing markers in them.
    pub missing: MissingPolicy,
    /// Output folder (`codes.npy`, `poses.npy`, `encode.json`).
    pub out: PathBuf,
}

/// What `encode` wrote (`encode.json`).
#[derive(Clone, Debug, Serialize)]
pub struct EncodeReport {
    /// Checkpoint folder.
    pub model: String,
    /// The data set or shape file.
    pub input: String,
    /// Shapes encoded.
    pub shapes: usize,
    /// Width of a code.
    pub latent_dim: usize,
    /// Layout of `poses.npy`.
    pub poses_layout: &'static str,
    /// Rows whose code lies farther from the training codes than any training code.
    pub far_off_code: Vec<usize>,
    /// What the missing-marker policy did.
    pub missing: MissingReport,
}

const POSES_LAYOUT: &str =
    "x_world = scale * R(q) x_model + t; columns tx, ty, tz, qw, qx, qy, qz, scale";

/// Encodes the shapes of `job.source` and writes `codes.npy` (`p × k`),
/// `poses.npy` (`p × 8`) and `encode.json`.
///
/// # Errors
/// An unreadable model or input, shapes that do not fit the model, an unusable
/// output folder.
pub fn run_encode(job: &EncodeJob) -> Result<EncodeReport> {
    let model = Model::load(&job.model, job.missing)?;
    let read = model.read_shapes(&job.source)?;
    crate::train::report_missing(&read.missing);
    let enc = model.encode(&read.shapes)?;
    let report = EncodeReport {
        model: job.model.display().to_string(),
        input: job.source.path().display().to_string(),
        shapes: enc.codes.rows,
        latent_dim: enc.codes.cols,
        poses_layout: POSES_LAYOUT,
        far_off_code: enc.far_off.clone(),
        missing: read.missing,
    };
    with_out_dir(&job.out, |out| {
        crate::load::write_mat_npy(&out.join("codes.npy"), &enc.codes)?;
        crate::load::write_mat_npy(&out.join("poses.npy"), &pose_rows(&enc.poses))?;
        write_json(&out.join("encode.json"), &report)
    })?;
    Ok(report)
}

/// `decode`: shapes of codes.
#[derive(Clone, Debug)]
pub struct DecodeJob {
    /// Checkpoint folder.
    pub model: PathBuf,
    /// `codes.npy`: `(p, k)`, or `(k,)` for one code.
    pub codes: PathBuf,
    /// `poses.npy` as `encode` writes it: shapes are placed in the world.
    pub poses: Option<PathBuf>,
    /// Output folder (`shapes.npy`, `decode.json`).
    pub out: PathBuf,
}

/// What `decode` wrote (`decode.json`).
#[derive(Clone, Debug, Serialize)]
pub struct DecodeReport {
    /// Checkpoint folder.
    pub model: String,
    /// The codes file.
    pub codes: String,
    /// The poses file, when given.
    pub poses: Option<String>,
    /// Shapes decoded.
    pub shapes: usize,
    /// Points per shape.
    pub points: usize,
    /// Frame of `shapes.npy`: `world`, or the model frame.
    pub frame: String,
    /// Rows whose code lies far from the training codes (decoded anyway).
    pub far_off_code: Vec<usize>,
}

/// Reads a codes file: `(p, k)` or `(k,)`.
///
/// # Errors
/// An unreadable file or another rank.
pub fn read_codes(path: &Path) -> Result<Mat> {
    let a = npy::read_f64_with_missing(path)?;
    let (rows, cols) = match a.shape.as_slice() {
        [k] => (1, *k),
        [p, k] => (*p, *k),
        s => bail!(
            "{}: expected codes of shape (codes, k) or (k,), got shape {s:?}",
            path.display()
        ),
    };
    Ok(Mat::new(rows, cols, a.data)?)
}

/// Decodes the codes of `job.codes` and writes `shapes.npy` (`(p, q, 3)`) and
/// `decode.json`.
///
/// # Errors
/// Codes of the wrong width or not finite, poses of another count, unreadable
/// files, an unusable output folder.
pub fn run_decode(job: &DecodeJob) -> Result<DecodeReport> {
    let model = Model::load(&job.model, MissingPolicy::Error)?;
    let codes = read_codes(&job.codes)?;
    model
        .check_codes(&codes, &job.codes.display().to_string())
        .context("cannot decode")?;
    let poses = job.poses.as_deref().map(read_poses).transpose()?;
    let dec = model
        .decode(&codes, poses.as_deref())
        .with_context(|| format!("decoding {}", job.codes.display()))?;
    let report = DecodeReport {
        model: job.model.display().to_string(),
        codes: job.codes.display().to_string(),
        poses: job.poses.as_ref().map(|p| p.display().to_string()),
        shapes: dec.shapes.rows,
        points: dec.shapes.cols / 3,
        frame: dec.frame.clone(),
        far_off_code: dec.far_off.clone(),
    };
    with_out_dir(&job.out, |out| {
        crate::load::write_shapes_npy(&out.join("shapes.npy"), &dec.shapes)?;
        write_json(&out.join("decode.json"), &report)
    })?;
    Ok(report)
}

/// `predict`: the class of each shape by a kNN on the training codes.
#[derive(Clone, Debug)]
pub struct PredictJob {
    /// Checkpoint folder.
    pub model: PathBuf,
    /// The shapes to classify.
    pub source: ShapeSource,
    /// The labelled training data (default: the bundled set of the model's shape kind).
    pub train_data: PathBuf,
    /// Neighbours that vote.
    pub k: usize,
    /// Missing markers in the shapes and the training data.
    pub missing: MissingPolicy,
    /// Output folder.
    pub out: PathBuf,
}

/// Accuracy of predictions on labelled shapes.
#[derive(Clone, Debug, Serialize)]
pub struct PredictAccuracy {
    /// Fraction predicted as their label.
    pub accuracy: f64,
    /// Rows = true class, columns = predicted class.
    pub confusion: Vec<Vec<u64>>,
}

/// What `predict` wrote (`predict.json`).
#[derive(Clone, Debug, Serialize)]
pub struct PredictReport {
    /// Checkpoint folder.
    pub model: String,
    /// The classified shapes.
    pub input: String,
    /// The training data.
    pub train_data: String,
    /// Neighbours that vote.
    pub k: usize,
    /// Class names (index = label; columns of `votes.npy`).
    pub classes: Vec<String>,
    /// Shapes classified.
    pub shapes: usize,
    /// How many shapes were predicted as each class.
    pub predicted_counts: Vec<usize>,
    /// Rows whose code lies far from the training codes.
    pub far_off_code: Vec<usize>,
    /// Against the input's labels, when it has them.
    pub labelled: Option<PredictAccuracy>,
    /// What the missing-marker policy did to the input.
    pub missing: MissingReport,
}

/// Classifies the shapes of `job.source`; writes `predictions.npy` (`(p,)`
/// int64), `votes.npy` (`p × C` vote shares), `nearest_distance.npy` (`(p,)`,
/// latent distance to the nearest training code), `predict.json`, and with
/// labels `confusion.png`.
///
/// # Errors
/// Unlabelled training data, `k` out of range, inputs that do not fit the model.
pub fn run_predict(job: &PredictJob) -> Result<PredictReport> {
    let model = Model::load(&job.model, job.missing)?;
    let (train, _) = crate::missing::load_dataset(&job.train_data, job.missing, None)
        .context("cannot load the training data")?;
    let clf = model.classifier(&train, job.k)?;
    let read = model.read_shapes(&job.source)?;
    let enc = model.encode(&read.shapes)?;
    let votes = clf.predict(&enc.codes)?;
    let classes = clf.class_names.clone();
    let mut predicted_counts = vec![0; classes.len()];
    votes.labels.iter().for_each(|&l| predicted_counts[l] += 1);
    let labelled = read
        .labels
        .as_ref()
        .map(|truth| accuracy(truth, &votes.labels, classes.len()))
        .transpose()?;
    let report = PredictReport {
        model: job.model.display().to_string(),
        input: job.source.path().display().to_string(),
        train_data: train.dir.display().to_string(),
        k: job.k,
        classes,
        shapes: enc.codes.rows,
        predicted_counts,
        far_off_code: enc.far_off,
        labelled,
        missing: read.missing,
    };
    with_out_dir(&job.out, |out| write_predictions(out, &votes, &report))?;
    Ok(report)
}

fn accuracy(truth: &[usize], pred: &[usize], c: usize) -> Result<PredictAccuracy> {
    if let Some(&l) = truth.iter().find(|&&l| l >= c) {
        bail!("label {l} of the input is not a class of the training data ({c} classes)");
    }
    let mut confusion = vec![vec![0u64; c]; c];
    for (&t, &p) in truth.iter().zip(pred) {
        confusion[t][p] += 1;
    }
    let right = truth.iter().zip(pred).filter(|(t, p)| t == p).count();
    Ok(PredictAccuracy {
        accuracy: right as f64 / truth.len().max(1) as f64,
        confusion,
    })
}

fn write_predictions(out: &Path, v: &lasesom_planning::Votes, r: &PredictReport) -> Result<()> {
    let labels: Vec<i64> = v.labels.iter().map(|&l| l as i64).collect();
    npy::write_i64(&out.join("predictions.npy"), &[labels.len()], &labels)?;
    crate::load::write_mat_npy(&out.join("votes.npy"), &v.shares)?;
    npy::write_f64(
        &out.join("nearest_distance.npy"),
        &[v.nearest.len()],
        &v.nearest,
    )?;
    if let Some(a) = &r.labelled {
        let cm = lasesom_viz::ConfusionMatrix {
            title: format!("predict, k = {} ({} shapes)", r.k, r.shapes),
            class_names: r.classes.clone(),
            counts: a.confusion.clone(),
        };
        lasesom_viz::confusion_matrix(out.join("confusion.png"), &cm)?;
    }
    write_json(&out.join("predict.json"), r)
}

/// The labelled training data of `predict` by default: the bundled data set of
/// the model's shape kind.
///
/// # Errors
/// An unreadable checkpoint.
pub fn default_train_data(model: &Path) -> Result<PathBuf> {
    crate::load::default_data_for(model)
}
