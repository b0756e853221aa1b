//! `lasesom-train` (no subcommand): fit PCA or train an autoencoder on a data set
//! and write a checkpoint folder, plus its loss-curve figure.

use crate::error::bail;
use crate::error::{Context, Result};
use crate::progress;
use lasesom_data::Dataset;
use lasesom_models::checkpoint as ckpt;
use lasesom_models::{
    train, EpochLog, FeatureKind, LatentSize, ModelKind, Progress, TrainConfig, TrainReport,
};
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

/// Validated settings of one training run.
#[derive(Clone, Debug)]
pub struct TrainJob {
    /// Data-set folder.
    pub data: PathBuf,
    /// Checkpoint folder to write.
    pub out: PathBuf,
    /// Model, features and hyper-parameters.
    pub config: TrainConfig,
    /// What to do with missing markers (NaN) in the data.
    pub missing: crate::missing::MissingPolicy,
}

/// Builds the model configuration from command-line values.
///
/// # Errors
/// Out-of-range values, with the flag named.
#[allow(clippy::too_many_arguments)]
pub fn build_config(
    model: ModelKind,
    features: FeatureKind,
    harmonics: usize,
    latent: Option<LatentSize>,
    epochs: Option<usize>,
    batch: Option<usize>,
    lr: Option<f64>,
    seed: u64,
    val_fraction: f64,
    resume: Option<PathBuf>,
) -> Result<TrainConfig> {
    let mut cfg = TrainConfig {
        model,
        features,
        harmonics,
        latent,
        resume,
        ..TrainConfig::default()
    };
    if harmonics == 0 || harmonics > 64 {
        bail!("--harmonics must be in 1..=64, got {harmonics}");
    }
    if let (Some(LatentSize::Auto(_)), ModelKind::MarkerAe | ModelKind::PointnetAe) =
        (latent, model)
    {
        bail!("--latent auto:F chooses k by explained variance and only applies to --model pca; give an integer for autoencoders");
    }
    let defaults = match model {
        ModelKind::PointnetAe => (60, 32, 1e-3),
        _ => (300, 64, 5e-3),
    };
    if let Some(LatentSize::Fixed(0)) = latent {
        bail!("--latent must be at least 1, got 0");
    }
    if epochs == Some(0) {
        bail!("--epochs must be at least 1, got 0");
    }
    if let Some(b) = batch.filter(|&b| b < 2) {
        bail!("--batch must be at least 2 (batch norm needs two samples), got {b}");
    }
    if let Some(r) = lr.filter(|r| !(*r > 0.0 && r.is_finite())) {
        bail!("--lr must be positive and finite, got {r}");
    }
    if !(0.0..1.0).contains(&val_fraction) {
        bail!("--val-fraction must be in [0, 1), got {val_fraction}");
    }
    cfg.optim.epochs = epochs.unwrap_or(defaults.0);
    cfg.optim.batch = batch.unwrap_or(defaults.1);
    cfg.optim.lr = lr.unwrap_or(defaults.2);
    cfg.optim.seed = seed;
    cfg.optim.val_fraction = val_fraction;
    cfg.optim
        .validate()
        .map_err(|e| crate::error::invalid!("{e}"))?;
    Ok(cfg)
}

/// Fine-tuning settings of the fine-tuning run (`lasesom-train --init DIR`).
#[derive(Clone, Debug, Default)]
pub struct FineTune {
    /// Epochs (default: the model kind's).
    pub epochs: Option<usize>,
    /// Mini-batch size (default: the init model's).
    pub batch: Option<usize>,
    /// Adam learning rate (default: the init model's).
    pub lr: Option<f64>,
    /// Seed of the split and the shuffles.
    pub seed: u64,
    /// Fraction held out for validation.
    pub val_fraction: f64,
    /// Train the decoder only.
    pub freeze_encoder: bool,
}

/// The configuration that fine-tunes the trained autoencoder in `init` on new
/// data: its own training settings (model, features, latent size, architecture,
/// pose) with the optimiser settings of `ft`.
///
/// # Errors
/// `init` is no trained model folder, holds a PCA, or a setting is out of range.
pub fn fine_tune_config(init: &Path, ft: &FineTune) -> Result<TrainConfig> {
    let model = lasesom_models::LatentModel::load(init)
        .with_context(|| format!("--init {}: not a trained model folder", init.display()))?;
    let mut cfg = model.meta().train.clone();
    if cfg.model == ModelKind::Pca {
        bail!(
            "--init {} holds a PCA model, which has no weights to fine-tune; fit a new PCA instead",
            init.display()
        );
    }
    let defaults = build_config(
        cfg.model,
        cfg.features,
        cfg.harmonics,
        cfg.latent,
        ft.epochs,
        ft.batch.or(Some(cfg.optim.batch)),
        ft.lr.or(Some(cfg.optim.lr)),
        ft.seed,
        ft.val_fraction,
        None,
    )?;
    cfg.optim = defaults.optim;
    cfg.resume = None;
    cfg.init = Some(init.to_path_buf());
    cfg.freeze_encoder = ft.freeze_encoder;
    Ok(cfg)
}

/// Trains with a progress bar, honouring Ctrl-C (saves a resumable checkpoint),
/// then draws the loss curves.
///
/// # Errors
/// Data, configuration, training or output errors, with context.
pub fn run(job: &TrainJob, stop: Arc<AtomicBool>) -> Result<TrainReport> {
    // a failed run (bad data or settings, divergence) removes what it wrote: no
    // checkpoint folder is left that looks like a finished or resumable run of
    // these settings
    crate::output::with_out_dir(&job.out, |out| {
        let (data, missing) = crate::missing::load_dataset(&job.data, job.missing, None)?;
        report_missing(&missing);
        remove_stale_temporaries(out);
        let report = train_with_progress(&job.config, &data, out, &stop)?;
        if job.missing != crate::missing::MissingPolicy::Error {
            crate::output::write_json(&out.join(MISSING_JSON), &missing)?;
        }
        Ok(report)
    })
}

/// What `--missing drop|fill` did, written beside the checkpoint.
pub const MISSING_JSON: &str = "missing.json";

/// Prints what the missing-marker policy did (stderr).
pub fn report_missing(m: &crate::missing::MissingReport) {
    use crate::missing::MissingPolicy;
    if m.shapes_with_missing == 0 && m.trajectory_frames_with_missing == 0 {
        return;
    }
    let pct = 100.0 * m.markers_missing as f64 / m.markers_total.max(1) as f64;
    match m.policy {
        MissingPolicy::Error => {}
        MissingPolicy::Drop => eprintln!(
            "--missing drop: removed {} of {} shapes with missing markers ({} markers, {pct:.2} %); {} trajectory frames removed",
            m.dropped,
            m.shapes_total,
            m.markers_missing,
            m.trajectory_frames_with_missing
        ),
        MissingPolicy::Fill => {
            eprintln!(
                "--missing fill: reconstructed {} missing markers ({pct:.2} %) in {} shapes; {} trajectory frames filled",
                m.filled, m.shapes_with_missing, m.trajectory_frames_with_missing
            );
            eprintln!("--missing fill: {}", fill_error_line(m.fill_error.as_ref()));
        }
    }
}

/// The estimated fill error in words (millimetres).
fn fill_error_line(e: Option<&lasesom_features::FillEstimate>) -> String {
    let mm = |v: Option<f64>| v.map_or("none hidden".into(), |v| format!("{:.2} mm", 1e3 * v));
    match e {
        Some(e) => format!(
            "estimated fill error {:.2} ± {:.2} mm RMS (interior {}, ends {}), from {} markers hidden on {} complete shapes (local prior: rank {}, {} neighbours)",
            1e3 * e.rms,
            1e3 * e.rms_se,
            mm(e.interior),
            mm(e.ends),
            e.markers,
            e.shapes,
            e.rank,
            e.neighbours
        ),
        None => format!(
            "too few complete shapes to estimate the fill error (the local prior needs {}; below that the Fourier fit alone fills)",
            lasesom_features::missing::MIN_REFERENCES + 1
        ),
    }
}

/// Checkpoint files, whose temporary siblings (`.NAME.XXXXXX.tmp`, see
/// [`lasesom_data::write_atomic`]) a killed run may have left behind.
const CHECKPOINT_FILES: &[&str] = &[
    ckpt::MODEL_JSON,
    ckpt::PCA_JSON,
    ckpt::WEIGHTS,
    ckpt::OPTIMIZER,
    ckpt::RESUME,
    ckpt::TRAIN_STATE,
    ckpt::TRAIN_LOG,
    ckpt::SAFETENSORS,
    ckpt::LATENT,
    ckpt::CHECK_CODES,
    ckpt::DECODED,
    ckpt::REPORT,
    LOSS_CURVES,
    MISSING_JSON,
];

/// The loss-curve figure [`train_with_progress`] draws into the checkpoint folder.
const LOSS_CURVES: &str = "loss_curves.png";

/// Removes temporary files of an earlier run of this folder that was killed in
/// the middle of an atomic write (the finished files never are half-written; the
/// temporaries are the only trace). Best effort.
pub fn remove_stale_temporaries(dir: &Path) {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return;
    };
    for e in rd.flatten() {
        let name = e.file_name();
        let Some(name) = name.to_str() else { continue };
        let stale = name.ends_with(".tmp")
            && CHECKPOINT_FILES
                .iter()
                .any(|f| name.starts_with(&format!(".{f}.")));
        if stale && e.path().is_file() {
            let _ = std::fs::remove_file(e.path());
        }
    }
}

/// Trains on an already loaded data set (used by `run` and the demo).
///
/// # Errors
/// Training or output errors.
pub fn train_with_progress(
    cfg: &TrainConfig,
    data: &Dataset,
    out: &Path,
    stop: &AtomicBool,
) -> Result<TrainReport> {
    let label = cfg.model.to_string();
    let mut pb: Option<indicatif::ProgressBar> = None;
    let mut history: Vec<EpochLog> = Vec::new();
    let mut cb = |p: &Progress| match p {
        Progress::Started {
            start_epoch,
            epochs,
            batches_per_epoch,
        } => {
            if *start_epoch > 1 {
                eprintln!("resuming at epoch {start_epoch} of {epochs}");
            }
            let total = (*epochs + 1).saturating_sub(*start_epoch) * batches_per_epoch;
            let b = progress::bar(total as u64, &label);
            pb = Some(b);
        }
        Progress::Batch { loss, epoch, .. } => {
            if let Some(b) = &pb {
                b.inc(1);
                b.set_message(format!("epoch {epoch} loss {loss:.4e}"));
            }
        }
        Progress::Epoch(log) => history.push(log.clone()),
    };
    let report = train(cfg, data, out, &mut cb, stop)
        .with_context(|| format!("training {} on {}", cfg.model, data.dir.display()))?;
    if let Some(b) = pb {
        b.finish();
    }
    // The full curve lives in train_log.csv (it also covers epochs done before a resume).
    let history = read_train_log(&out.join(ckpt::TRAIN_LOG)).unwrap_or(history);
    if !history.is_empty() {
        draw_loss_curves(
            &history,
            &out.join(LOSS_CURVES),
            &format!("{} training loss ({})", cfg.model, loss_name(cfg.model)),
        )?;
    }
    Ok(report)
}

fn loss_name(kind: ModelKind) -> &'static str {
    match kind {
        ModelKind::PointnetAe => "Chamfer, normalised units",
        _ => "MSE, normalised units",
    }
}

/// Reads `train_log.csv` (`epoch,train_loss,val_loss,seconds`).
pub fn read_train_log(path: &Path) -> Option<Vec<EpochLog>> {
    let text = std::fs::read_to_string(path).ok()?;
    let mut out = Vec::new();
    for line in text.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        if f.len() < 4 {
            continue;
        }
        out.push(EpochLog {
            epoch: f[0].parse().ok()?,
            train_loss: f[1].parse().ok()?,
            val_loss: f[2].parse().ok(),
            seconds: f[3].parse().ok()?,
        });
    }
    Some(out)
}

/// Draws train/validation loss per epoch (Fig. 7b/c analogue).
///
/// # Errors
/// When the figure cannot be written.
pub fn draw_loss_curves(history: &[EpochLog], path: &Path, title: &str) -> Result<()> {
    let train: Vec<(f64, f64)> = history
        .iter()
        .map(|h| (h.epoch as f64, h.train_loss))
        .collect();
    let val: Vec<(f64, f64)> = history
        .iter()
        .filter_map(|h| h.val_loss.map(|v| (h.epoch as f64, v)))
        .collect();
    let mut series = vec![lasesom_viz::Series {
        name: "train".into(),
        points: train,
    }];
    if !val.is_empty() {
        series.push(lasesom_viz::Series {
            name: "validation".into(),
            points: val,
        });
    }
    let chart = lasesom_viz::LineChart {
        title: title.into(),
        x_label: "epoch".into(),
        y_label: "loss".into(),
        series,
        y_range: None,
        log_y: true,
    };
    lasesom_viz::line_chart(path, &chart).with_context(|| format!("drawing {}", path.display()))?;
    Ok(())
}
