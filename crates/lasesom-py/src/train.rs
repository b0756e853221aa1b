//! `train`: fit PCA or train an autoencoder, as `lasesom-train` does, with
//! progress sent to a Python callback and Ctrl-C leaving a resumable checkpoint.

use crate::{bad, compute, err};
use lasesom_models::{FeatureKind, LatentSize, ModelKind, PoseMode, Progress, ScaleMode};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;

fn parse<T: std::str::FromStr>(v: &str, what: &str) -> PyResult<T>
where
    T::Err: std::fmt::Display,
{
    v.parse()
        .map_err(|e: T::Err| bad(format!("{what}={v:?}: {e}")))
}

/// One progress event as a dict for the callback.
fn event<'py>(py: Python<'py>, p: &Progress) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    match p {
        Progress::Started {
            start_epoch,
            epochs,
            batches_per_epoch,
        } => {
            d.set_item("event", "started")?;
            d.set_item("start_epoch", start_epoch)?;
            d.set_item("epochs", epochs)?;
            d.set_item("batches_per_epoch", batches_per_epoch)?;
        }
        Progress::Batch {
            epoch,
            batch,
            batches,
            loss,
        } => {
            d.set_item("event", "batch")?;
            d.set_item("epoch", epoch)?;
            d.set_item("batch", batch)?;
            d.set_item("batches", batches)?;
            d.set_item("loss", loss)?;
        }
        Progress::Epoch(log) => {
            d.set_item("event", "epoch")?;
            d.set_item("epoch", log.epoch)?;
            d.set_item("train_loss", log.train_loss)?;
            d.set_item("val_loss", log.val_loss)?;
            d.set_item("seconds", log.seconds)?;
        }
    }
    Ok(d)
}

/// Trains a model on the data-set folder `data` and writes its checkpoint
/// folder `out` (as `lasesom-train --data DATA --out OUT ...`, with the same
/// defaults and checks). `progress(event: dict)` is called on every event
/// (`"started"`, `"batch"`, `"epoch"`). Ctrl-C, or an exception raised by
/// `progress`, stops training after the current batch with a resumable
/// checkpoint (continue with `resume=out`) and is raised again. Returns the
/// training report (`report.json`) as a dict.
#[pyfunction]
#[pyo3(signature = (data, out, model = "pca", features = "fourier", harmonics = 3, latent = None,
    epochs = None, batch = None, lr = None, seed = 0, val_fraction = 0.1, resume = None,
    pose = None, pose_scale = None, missing = "error", progress = None))]
#[allow(clippy::too_many_arguments)]
pub fn train<'py>(
    py: Python<'py>,
    data: PathBuf,
    out: PathBuf,
    model: &str,
    features: &str,
    harmonics: usize,
    latent: Option<&Bound<'py, PyAny>>,
    epochs: Option<usize>,
    batch: Option<usize>,
    lr: Option<f64>,
    seed: u64,
    val_fraction: f64,
    resume: Option<PathBuf>,
    pose: Option<&str>,
    pose_scale: Option<&str>,
    missing: &str,
    progress: Option<Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyAny>> {
    let latent: Option<LatentSize> = match latent {
        None => None,
        Some(l) => Some(parse(&l.str()?.to_string(), "latent")?),
    };
    let mut config = lasesom::build_config(
        parse::<ModelKind>(model, "model")?,
        parse::<FeatureKind>(features, "features")?,
        harmonics,
        latent,
        epochs,
        batch,
        lr,
        seed,
        val_fraction,
        resume,
    )
    .map_err(err)?;
    config.pose = pose.map(|p| parse::<PoseMode>(p, "pose")).transpose()?;
    config.pose_scale = pose_scale
        .map(|p| parse::<ScaleMode>(p, "pose_scale"))
        .transpose()?;
    let job = lasesom::TrainJob {
        data,
        out,
        config,
        missing: crate::model::option(missing, "missing")?,
    };
    let callback = progress.map(Bound::unbind);
    let stop = AtomicBool::new(false);
    let raised: Mutex<Option<PyErr>> = Mutex::new(None);
    let report = compute(py, || {
        let mut on_progress = |p: &Progress| {
            if stop.load(Ordering::Relaxed) {
                return;
            }
            let r = Python::attach(|py| -> PyResult<()> {
                py.check_signals()?;
                if let Some(cb) = &callback {
                    cb.bind(py).call1((event(py, p)?,))?;
                }
                Ok(())
            });
            if let Err(e) = r {
                *raised.lock().unwrap_or_else(|p| p.into_inner()) = Some(e);
                stop.store(true, Ordering::Relaxed);
            }
        };
        lasesom::train_with_callback(&job, &stop, &mut on_progress).map_err(err)
    })?;
    if let Some(e) = raised.into_inner().unwrap_or_else(|p| p.into_inner()) {
        return Err(e);
    }
    crate::model::json(py, &report)
}
