//! Training: [`train`] fits or trains the model a [`TrainConfig`] describes and
//! writes its checkpoint folder (the autoencoders' epoch loop is
//! [`crate::epochs`]).

use std::path::Path;
use std::sync::atomic::AtomicBool;
use std::time::Instant;

use burn::prelude::*;
use lasesom_core::{flatten, Decoder, Mat, Shape, ShapeKind};
use lasesom_data::Dataset;
use lasesom_features::chamfer::{chamfer, ChamferOptions};
use lasesom_features::{FourierConfig, PoseNormalizer};
use serde::{Deserialize, Serialize};

use crate::checkpoint::{
    self, ResumeRecord, CHECK_CODES, DECODED, LATENT, MODEL_JSON, OPTIMIZER, PCA_JSON, REPORT,
    RESUME, TRAIN_LOG, TRAIN_STATE, WEIGHTS,
};
use crate::config::{FeatureKind, LatentSize, LayerSpec, ModelKind, TrainConfig};
use crate::epochs::{adam, fit, log_csv, AeData, AeNet, Progress, TrainState};
use crate::features::{fit_normaliser, FeatureSpec};
use crate::model::{Architecture, LatentModel, ModelMeta, FORMAT};
use crate::nets::{export_layers, MarkerAe, PointNetAe};
use crate::{ModelError, Pca, PcaConfig};

/// Reconstruction error in data space (metres).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Reconstruction {
    /// `"mse_m2"`: mean over shapes and coordinates of the squared error (m²), or
    /// `"chamfer_m2"`: Chamfer distance (sum of squared nearest distances both
    /// ways, m²) averaged over shapes, against the FPS clouds.
    pub metric: String,
    /// Over all shapes.
    pub all: f64,
    /// Over the training split.
    pub train: f64,
    /// Over the validation split (if any).
    pub val: Option<f64>,
    /// For `mse_m2`: `sqrt(all)`, the RMS coordinate error in metres.
    pub rms_m: Option<f64>,
}

/// What [`train`] returns; also written to `report.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainReport {
    /// Model kind.
    pub kind: ModelKind,
    /// Latent dimension.
    pub latent_dim: usize,
    /// Feature dimension.
    pub input_dim: usize,
    /// Shapes in the data set.
    pub n_samples: usize,
    /// Training shapes.
    pub n_train: usize,
    /// Validation shapes.
    pub n_val: usize,
    /// Completed epochs (0 for PCA).
    pub epochs_done: usize,
    /// True when the stop flag ended training (the checkpoint can be resumed).
    pub interrupted: bool,
    /// Training loss of the last completed epoch (normalised units).
    pub final_train_loss: Option<f64>,
    /// Validation loss of the last completed epoch (normalised units).
    pub final_val_loss: Option<f64>,
    /// PCA explained-variance ratios.
    pub explained_variance_ratio: Option<Vec<f64>>,
    /// Their sum.
    pub explained_variance_ratio_sum: Option<f64>,
    /// Reconstruction error in metres.
    pub reconstruction: Reconstruction,
    /// Wall time of this call in seconds.
    pub seconds: f64,
    /// FNV-1a-64 checksum (16 hex digits) of the parameter file as written at the
    /// end of training (`weights.bpk`, or `pca.json` for PCA);
    /// [`crate::LatentModel::load`] refuses a parameter file that no longer matches.
    #[serde(default)]
    pub weights_checksum: Option<String>,
    /// For a fine-tuned model: the checksum of the weights it started from
    /// (`TrainConfig::init`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub init_weights_checksum: Option<String>,
}

/// `report.json` marks a finished run: a run writing into a folder withdraws it
/// before its first write (after every check of its inputs passed).
fn withdraw_report(out: &Path) -> Result<(), ModelError> {
    match std::fs::remove_file(out.join(REPORT)) {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(ModelError::io(out.join(REPORT), e)),
    }
}

/// Fits or trains the model `cfg` describes on `data` and writes the checkpoint
/// folder `out` (created if needed; see [`crate::checkpoint`] for its files).
///
/// PCA fits on all shapes (as in the paper); the autoencoders hold out
/// `cfg.optim.val_fraction` of the shapes (seeded) for validation. `progress`
/// receives [`Progress`] events; `stop` is checked before every batch: when set,
/// the current state is saved (resumable with `cfg.resume = Some(out)`) and the
/// report says `interrupted: true`.
///
/// # Errors
/// [`ModelError::InvalidConfig`] for inconsistent settings (e.g. PCA on clouds,
/// `auto:F` for an autoencoder, a resume checkpoint of another kind),
/// [`ModelError::InvalidData`] for unusable data, [`ModelError::Diverged`] for a
/// non-finite loss, [`ModelError::Checkpoint`] for unreadable or unwritable files.
///
/// A finished run also records the input statistics of [`crate::guard`] in
/// `model.json`.
pub fn train(
    cfg: &TrainConfig,
    data: &Dataset,
    out: &Path,
    progress: &mut dyn FnMut(&Progress),
    stop: &AtomicBool,
) -> Result<TrainReport, ModelError> {
    let report = train_model(cfg, data, out, progress, stop)?;
    if !report.interrupted {
        crate::guard::record_for(out, data)?;
    }
    Ok(report)
}

fn train_model(
    cfg: &TrainConfig,
    data: &Dataset,
    out: &Path,
    progress: &mut dyn FnMut(&Progress),
    stop: &AtomicBool,
) -> Result<TrainReport, ModelError> {
    let t0 = Instant::now();
    let init = cfg
        .init
        .as_deref()
        .map(|d| Init::read(cfg, d))
        .transpose()?;
    let inputs = prepare(cfg, data, out, init)?;
    match cfg.model {
        ModelKind::Pca => fit_pca(cfg, inputs, out, t0),
        ModelKind::MarkerAe | ModelKind::PointnetAe => {
            train_ae(cfg, inputs, out, progress, stop, t0)
        }
    }
}

/// What every model kind trains on: the model-frame features, the
/// reconstruction targets (metres) and the model's metadata so far.
struct Inputs {
    meta: ModelMeta,
    spec: FeatureSpec,
    x: Mat,
    targets: Vec<Vec<f64>>,
    init: Option<Init>,
}

/// The trained model a fine-tuning run starts from.
struct Init {
    dir: std::path::PathBuf,
    meta: ModelMeta,
    checksum: Option<String>,
}

impl Init {
    /// Reads and checks the model in `dir` (its weights' checksum included) and
    /// that `cfg` can fine-tune it.
    fn read(cfg: &TrainConfig, dir: &Path) -> Result<Init, ModelError> {
        if cfg.resume.is_some() {
            return Err(ModelError::InvalidConfig(
                "resume and init exclude each other: resume continues a run, init starts a new one from a trained model".into(),
            ));
        }
        let model = LatentModel::load(dir)?;
        let meta = model.meta().clone();
        if meta.kind == ModelKind::Pca {
            return Err(ModelError::InvalidConfig(format!(
                "{} holds a PCA model, which has no weights to fine-tune; fit a new PCA instead",
                dir.display()
            )));
        }
        if meta.kind != cfg.model {
            return Err(ModelError::InvalidConfig(format!(
                "{} holds a {} model, this run trains a {}",
                dir.display(),
                meta.kind,
                cfg.model
            )));
        }
        let report: Option<TrainReport> = checkpoint::read_json(dir, REPORT).ok();
        Ok(Init {
            dir: dir.to_path_buf(),
            checksum: report.and_then(|r| r.weights_checksum),
            meta,
        })
    }

    /// The init model's autoencoder weights loaded into `fresh` (same architecture).
    fn weights<M: Module>(&self, fresh: M) -> Result<M, ModelError> {
        checkpoint::load_weights(fresh, &self.dir)
    }
}

/// Checks the data, creates `out`, fits the pose normaliser and the features (a
/// fine-tuning run takes both from the model it starts from).
fn prepare(
    cfg: &TrainConfig,
    data: &Dataset,
    out: &Path,
    init: Option<Init>,
) -> Result<Inputs, ModelError> {
    if data.shapes.is_empty() {
        return Err(ModelError::InvalidData(format!(
            "data set {} has no shapes",
            data.dir.display()
        )));
    }
    std::fs::create_dir_all(out).map_err(|e| ModelError::io(out, e))?;
    let pose = match &init {
        Some(i) => i.meta.pose.clone(),
        None => fit_pose(cfg, data)?,
    };
    let (shapes, _) = pose
        .canonical_batch(&data.shapes)
        .map_err(ModelError::Pose)?;
    let spec = match &init {
        Some(i) => i.meta.features.clone(),
        None => feature_spec(cfg, data, &shapes)?,
    };
    let x = spec.extract(&shapes)?;
    let targets = target_shapes(&spec, &shapes, &x);
    let meta = ModelMeta {
        format: FORMAT.into(),
        kind: cfg.model,
        features: spec.clone(),
        normaliser: None,
        architecture: Architecture::Pca { whiten: cfg.whiten },
        input_dim: spec.dim(),
        latent_dim: 0,
        train: cfg.clone(),
        seed: cfg.optim.seed,
        data_fingerprint: data.fingerprint(),
        n_samples: data.shapes.len(),
        versions: ModelMeta::current_versions(),
        input_stats: None,
        pose,
    };
    Ok(Inputs {
        meta,
        spec,
        x,
        targets,
        init,
    })
}

/// Fits the PCA on all shapes and writes its checkpoint and report.
fn fit_pca(
    cfg: &TrainConfig,
    inputs: Inputs,
    out: &Path,
    t0: Instant,
) -> Result<TrainReport, ModelError> {
    let Inputs {
        mut meta,
        x,
        targets,
        ..
    } = inputs;
    let latent = cfg.latent.unwrap_or(LatentSize::Auto(0.95));
    let pca = Pca::fit(
        &x,
        &PcaConfig {
            latent,
            whiten: cfg.whiten,
        },
    )?;
    meta.latent_dim = pca.n_components();
    let evr = pca.explained_variance_ratio.clone();
    withdraw_report(out)?;
    checkpoint::write_json(out, PCA_JSON, &pca)?;
    checkpoint::write_json(out, MODEL_JSON, &meta)?;
    drop((meta, pca));
    // use exactly what was persisted (JSON floats), so that the folder reproduces latent.npy
    let model = LatentModel::load(out)?;
    let all: Vec<usize> = (0..x.rows).collect();
    let (latent, rec) = finish(&model, &x, &targets, &all, &[], out)?;
    let report = TrainReport {
        kind: cfg.model,
        latent_dim: model.meta().latent_dim,
        input_dim: x.cols,
        n_samples: x.rows,
        n_train: x.rows,
        n_val: 0,
        epochs_done: 0,
        interrupted: false,
        final_train_loss: None,
        final_val_loss: None,
        explained_variance_ratio_sum: Some(evr.iter().sum()),
        explained_variance_ratio: Some(evr),
        reconstruction: rec,
        seconds: t0.elapsed().as_secs_f64(),
        weights_checksum: Some(checkpoint::file_checksum(out, PCA_JSON)?),
        init_weights_checksum: None,
    };
    drop(latent);
    checkpoint::write_json(out, REPORT, &report)?;
    Ok(report)
}

/// The fixed latent size of an autoencoder (`None`: the architecture's own).
fn ae_latent(cfg: &TrainConfig) -> Result<Option<usize>, ModelError> {
    match cfg.latent {
        None => Ok(None),
        Some(LatentSize::Fixed(k)) => Ok(Some(k)),
        Some(LatentSize::Auto(_)) => Err(ModelError::InvalidConfig(format!(
            "latent size auto:F is for PCA only; give a fixed size for {}",
            cfg.model
        ))),
    }
}

/// Normalises the features, builds the autoencoder `cfg` names (or loads the
/// one it fine-tunes) and trains it.
fn train_ae(
    cfg: &TrainConfig,
    inputs: Inputs,
    out: &Path,
    progress: &mut dyn FnMut(&Progress),
    stop: &AtomicBool,
    t0: Instant,
) -> Result<TrainReport, ModelError> {
    let Inputs {
        mut meta,
        spec,
        x,
        targets,
        init,
    } = inputs;
    cfg.optim.validate()?;
    if cfg.freeze_encoder && init.is_none() {
        return Err(ModelError::InvalidConfig(
            "freeze_encoder fine-tunes a trained model: it needs init".into(),
        ));
    }
    let k = ae_latent(cfg)?;
    let (norm, ae) = normalised(cfg, init.as_ref(), &spec, &x)?;
    meta.normaliser = Some(norm);
    let device = Device::default().autodiff();
    let seed = cfg.optim.seed;
    let init_ref = init.as_ref();
    let mut report = if cfg.model == ModelKind::MarkerAe {
        let arch = marker_arch(cfg, k, &mut meta, init_ref)?;
        let fresh = MarkerAe::new(&arch, x.cols, &device, seed);
        let net = start_from(init_ref, fresh, cfg, |n| MarkerAe {
            encoder: n.encoder.freeze(),
            ..n
        })?;
        run_ae(
            cfg,
            meta,
            net,
            &marker_finite,
            &ae,
            &x,
            &targets,
            out,
            progress,
            stop,
            t0,
        )?
    } else {
        let arch = pointnet_arch(cfg, k, &mut meta, init_ref)?;
        let fresh = PointNetAe::new(&arch, &device, seed);
        let net = start_from(init_ref, fresh, cfg, |n| PointNetAe {
            point_layers: n.point_layers.freeze(),
            ..n
        })?;
        run_ae(
            cfg,
            meta,
            net,
            &pointnet_finite,
            &ae,
            &x,
            &targets,
            out,
            progress,
            stop,
            t0,
        )?
    };
    if let Some(i) = init {
        // the finished run's report, completed by where it started from
        report.init_weights_checksum = i.checksum;
        checkpoint::write_json(out, REPORT, &report)?;
    }
    Ok(report)
}

/// The input normaliser (fitted, or the init model's) and the normalised
/// training data with its validation split.
fn normalised(
    cfg: &TrainConfig,
    init: Option<&Init>,
    spec: &FeatureSpec,
    x: &Mat,
) -> Result<(lasesom_features::MinMaxNormalizer, AeData), ModelError> {
    let norm = match init {
        Some(i) => i.meta.normaliser.clone().ok_or_else(|| {
            ModelError::InvalidConfig(format!("{} has no input normaliser", i.dir.display()))
        })?,
        None => fit_normaliser(spec, x)?,
    };
    let xn = norm.transform(x)?;
    let ae = AeData::new(
        xn.data.iter().map(|&v| v as f32).collect(),
        x.cols,
        cfg.optim.val_fraction,
        cfg.optim.seed,
    )?;
    Ok((norm, ae))
}

/// The marker AE's architecture of `cfg` with latent size `k`, recorded in `meta`.
fn marker_arch(
    cfg: &TrainConfig,
    k: Option<usize>,
    meta: &mut ModelMeta,
    init: Option<&Init>,
) -> Result<crate::config::MarkerAeConfig, ModelError> {
    let mut arch = cfg.marker_ae.clone();
    set_latent(&mut arch.encoder, k, "marker_ae.encoder")?;
    check_layers(&arch.encoder, &arch.decoder_hidden)?;
    meta.latent_dim = arch.encoder.last().map(|l| l.width).unwrap_or(0);
    meta.architecture = Architecture::MarkerAe(arch.clone());
    check_init_architecture(init, &meta.architecture)?;
    Ok(arch)
}

/// The PointNet AE's architecture of `cfg` with latent size `k`, recorded in `meta`.
fn pointnet_arch(
    cfg: &TrainConfig,
    k: Option<usize>,
    meta: &mut ModelMeta,
    init: Option<&Init>,
) -> Result<crate::config::PointNetAeConfig, ModelError> {
    let mut arch = cfg.pointnet_ae.clone();
    set_latent(&mut arch.point_layers, k, "pointnet_ae.point_layers")?;
    check_layers(&arch.point_layers, &arch.decoder_hidden)?;
    meta.latent_dim = arch.point_layers.last().map(|l| l.width).unwrap_or(0);
    meta.architecture = Architecture::PointnetAe(arch.clone());
    check_init_architecture(init, &meta.architecture)?;
    Ok(arch)
}

/// The network training starts from: `fresh`, or the init model's weights in
/// it, with the encoder frozen by `freeze` when `cfg` asks.
fn start_from<M: Module>(
    init: Option<&Init>,
    fresh: M,
    cfg: &TrainConfig,
    freeze: impl FnOnce(M) -> M,
) -> Result<M, ModelError> {
    let Some(i) = init else { return Ok(fresh) };
    let net = i.weights(fresh)?;
    Ok(if cfg.freeze_encoder { freeze(net) } else { net })
}

/// The eval-mode marker AE has finite weights.
fn marker_finite(v: &MarkerAe) -> Result<(), ModelError> {
    export_layers(&v.encoder)?;
    export_layers(&v.decoder).map(drop)
}

/// The eval-mode PointNet AE has finite weights.
fn pointnet_finite(v: &PointNetAe) -> Result<(), ModelError> {
    export_layers(&v.point_layers)?;
    export_layers(&v.decoder).map(drop)
}

/// A fine-tuning run keeps the architecture of the model it starts from.
fn check_init_architecture(init: Option<&Init>, arch: &Architecture) -> Result<(), ModelError> {
    match init {
        Some(i) if &i.meta.architecture != arch => Err(ModelError::InvalidConfig(format!(
            "the architecture (layers, latent size) differs from that of {}, which this run fine-tunes",
            i.dir.display()
        ))),
        _ => Ok(()),
    }
}

/// The pose normaliser of `cfg` fitted on `data` (the Procrustes mean for rigid).
fn fit_pose(cfg: &TrainConfig, data: &Dataset) -> Result<PoseNormalizer, ModelError> {
    let mode = cfg.pose_for(data.kind);
    let up = cfg.pose_up.unwrap_or(lasesom_features::pose::DEFAULT_UP);
    let scale = cfg.scale_for(data.kind);
    let ordered = data.kind == ShapeKind::Markers;
    PoseNormalizer::fit_scaled(mode, scale, &data.shapes, ordered, up).map_err(|source| {
        ModelError::PoseFit {
            dir: data.dir.clone(),
            source,
        }
    })
}

/// The feature spec of `cfg` for `data`; `shapes` are `data`'s shapes in the model
/// frame (Fourier decode parameters are fitted on them).
fn feature_spec(
    cfg: &TrainConfig,
    data: &Dataset,
    shapes: &[Shape],
) -> Result<FeatureSpec, ModelError> {
    match (cfg.model, data.kind) {
        (ModelKind::PointnetAe, ShapeKind::Cloud) => Ok(FeatureSpec::Cloud {
            n_points: cfg.pointnet_ae.n_points,
        }),
        (ModelKind::PointnetAe, ShapeKind::Markers) => Err(ModelError::InvalidConfig(format!(
            "pointnet-ae needs point clouds; {} holds ordered markers",
            data.dir.display()
        ))),
        (m, ShapeKind::Cloud) => Err(ModelError::InvalidConfig(format!(
            "{m} needs ordered markers; {} holds unordered point clouds",
            data.dir.display()
        ))),
        (_, ShapeKind::Markers) => {
            let q = data.shapes[0].len();
            match cfg.features {
                FeatureKind::Markers => Ok(FeatureSpec::Markers { q }),
                FeatureKind::Fourier => {
                    let f = FourierConfig::new(cfg.harmonics);
                    f.validate()?;
                    FeatureSpec::fit_fourier(shapes, f)
                }
            }
        }
    }
}

/// The shapes reconstruction errors are measured against: the markers, or the FPS clouds.
fn target_shapes(spec: &FeatureSpec, shapes: &[Shape], x: &Mat) -> Vec<Vec<f64>> {
    match spec {
        FeatureSpec::Cloud { .. } => (0..x.rows).map(|r| x.row(r).to_vec()).collect(),
        _ => shapes.iter().map(|s| flatten(s)).collect(),
    }
}

fn set_latent(layers: &mut [LayerSpec], k: Option<usize>, what: &str) -> Result<(), ModelError> {
    let last = layers
        .last_mut()
        .ok_or_else(|| ModelError::InvalidConfig(format!("{what} has no layers")))?;
    if let Some(k) = k {
        last.width = k;
    }
    Ok(())
}

fn check_layers(enc: &[LayerSpec], dec: &[LayerSpec]) -> Result<(), ModelError> {
    if let Some(l) = enc.iter().chain(dec).find(|l| l.width == 0) {
        return Err(ModelError::InvalidConfig(format!("layer width 0 in {l:?}")));
    }
    Ok(())
}

/// Reconstruction errors of `model` on `rows`, in metres.
fn recon_error(
    model: &LatentModel,
    x: &Mat,
    targets: &[Vec<f64>],
    rows: &[usize],
) -> Result<Option<(f64, String)>, ModelError> {
    if rows.is_empty() {
        return Ok(None);
    }
    let sub = Mat::from_rows(&rows.iter().map(|&r| x.row(r).to_vec()).collect::<Vec<_>>());
    let dec = model.decode(&model.encode_features(&sub)?);
    use rayon::prelude::*;
    let cloud = model.shape_kind() == ShapeKind::Cloud;
    let per: Vec<f64> = rows
        .par_iter()
        .enumerate()
        .map(|(i, &r)| {
            let t = &targets[r];
            let d = dec.row(i);
            if cloud {
                let a: Vec<[f64; 3]> = d.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
                let b: Vec<[f64; 3]> = t.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
                chamfer(&a, &b, ChamferOptions::default())
                    .map(|c| c.value)
                    .map_err(|source| ModelError::FeatureStep {
                        step: "reconstruction error",
                        source,
                    })
            } else {
                Ok(d.iter().zip(t).map(|(a, b)| (a - b) * (a - b)).sum::<f64>() / t.len() as f64)
            }
        })
        .collect::<Result<_, _>>()?;
    let metric = if cloud { "chamfer_m2" } else { "mse_m2" };
    Ok(Some((
        per.iter().sum::<f64>() / per.len() as f64,
        metric.to_string(),
    )))
}

/// Writes `latent.npy` and computes the reconstruction errors.
fn finish(
    model: &LatentModel,
    x: &Mat,
    targets: &[Vec<f64>],
    train: &[usize],
    val: &[usize],
    out: &Path,
) -> Result<(Mat, Reconstruction), ModelError> {
    let z = model.encode_features(x)?;
    checkpoint::write_npy(out, LATENT, &[z.rows, z.cols], &z.data)?;
    let all: Vec<usize> = (0..x.rows).collect();
    let (a, metric) = recon_error(model, x, targets, &all)?.expect("non-empty data");
    let t = recon_error(model, x, targets, train)?
        .map(|v| v.0)
        .unwrap_or(a);
    let v = recon_error(model, x, targets, val)?.map(|v| v.0);
    let rms_m = (metric == "mse_m2").then(|| a.sqrt());
    Ok((
        z,
        Reconstruction {
            metric,
            all: a,
            train: t,
            val: v,
            rms_m,
        },
    ))
}

/// Shared AE path: resume, fit with per-epoch checkpoints, final artefacts.
/// `finite` checks the eval-mode (`valid()`) network before each save.
#[allow(clippy::too_many_arguments)]
fn run_ae<M: AeNet + Clone>(
    cfg: &TrainConfig,
    meta: ModelMeta,
    fresh: M,
    finite: &dyn Fn(&M) -> Result<(), ModelError>,
    ae: &AeData,
    x: &Mat,
    targets: &[Vec<f64>],
    out: &Path,
    progress: &mut dyn FnMut(&Progress),
    stop: &AtomicBool,
    t0: Instant,
) -> Result<TrainReport, ModelError> {
    let (net, optim, state) = match &cfg.resume {
        Some(dir) => resume(dir, &meta, fresh)?,
        None => (fresh, adam(), TrainState::default()),
    };
    withdraw_report(out)?;
    checkpoint::write_json(out, MODEL_JSON, &meta)?;
    let mut save =
        |m: &M, o: &burn::optim::ModuleOptimizer, s: &TrainState| save_ae(m, o, s, finite, out);
    let start_epochs = state.epochs_done;
    let fitted = fit(net, optim, state, ae, &cfg.optim, progress, stop, &mut save)?;
    // fit saved after each epoch it completed; what remains to save is a stopped
    // partial epoch, or (no epoch run) the resumed state into this folder
    if fitted.interrupted || fitted.state.epochs_done == start_epochs {
        save(&fitted.model, &fitted.optim, &fitted.state)?;
    }
    checkpoint::save_safetensors(&fitted.model.valid(), out)?;
    drop(meta);
    // rebuild from the files just written, so that the folder reproduces latent.npy exactly
    let model = LatentModel::load(out)?;
    // a few codes and the raw network output for scripts/check_safetensors.py
    let (latent, rec) = finish(&model, x, targets, &ae.train, &ae.val, out)?;
    write_check_files(&model, &latent, out)?;
    let last = fitted.state.history.last();
    let report = TrainReport {
        kind: cfg.model,
        latent_dim: model.meta().latent_dim,
        input_dim: x.cols,
        n_samples: x.rows,
        n_train: ae.train.len(),
        n_val: ae.val.len(),
        epochs_done: fitted.state.epochs_done,
        interrupted: fitted.interrupted,
        final_train_loss: last.map(|l| l.train_loss),
        final_val_loss: last.and_then(|l| l.val_loss),
        explained_variance_ratio: None,
        explained_variance_ratio_sum: None,
        reconstruction: rec,
        seconds: t0.elapsed().as_secs_f64(),
        weights_checksum: Some(checkpoint::file_checksum(out, WEIGHTS)?),
        init_weights_checksum: None,
    };
    checkpoint::write_json(out, REPORT, &report)?;
    Ok(report)
}

/// The network, optimiser and training state of the checkpoint `dir`, after
/// checking that it was made by the same settings on the same data.
fn resume<M: AeNet + Clone>(
    dir: &Path,
    meta: &ModelMeta,
    fresh: M,
) -> Result<(M, burn::optim::ModuleOptimizer, TrainState), ModelError> {
    let old: ModelMeta = checkpoint::read_json(dir, MODEL_JSON)?;
    check_resumable(&old, meta, &dir.join(MODEL_JSON))?;
    match checkpoint::read_resume(dir)? {
        // the record of the last completed save, consistent by construction
        Some(rec) => {
            let p = dir.join(RESUME);
            let net = checkpoint::load_weights_bytes(fresh, rec.weights, &p)?;
            let optim = checkpoint::load_optimizer_bytes(rec.optimizer, &p)?;
            let state: TrainState = serde_json::from_slice(&rec.state)
                .map_err(|e| ModelError::json(&p, "malformed training state", e))?;
            Ok((net, optim, state))
        }
        // checkpoints written before resume.bin existed
        None => {
            let net = checkpoint::load_weights(fresh, dir)?;
            let optim = checkpoint::load_optimizer(dir)?;
            let state: TrainState = checkpoint::read_json(dir, TRAIN_STATE)?;
            Ok((net, optim, state))
        }
    }
}

/// A checkpoint (`old`, read from `path`) can be resumed by a run of `meta`: same
/// kind, pose, architecture, features, data and seed.
fn check_resumable(old: &ModelMeta, meta: &ModelMeta, path: &Path) -> Result<(), ModelError> {
    if old.kind != meta.kind {
        return Err(ModelError::ckpt(
            path,
            format!("holds a {} model, cannot resume {}", old.kind, meta.kind),
        ));
    }
    let (o, n) = (&old.pose, &meta.pose);
    if o.mode != n.mode || o.up != n.up || o.scale != n.scale {
        return Err(ModelError::ckpt(
            path,
            format!(
                "was trained with pose {} and pose scale {} (vertical {:?}), this run has pose {} and pose scale {} (vertical {:?})",
                o.mode, o.scale, o.up, n.mode, n.scale, n.up
            ),
        ));
    }
    if old.architecture != meta.architecture || old.features != meta.features {
        return Err(ModelError::ckpt(path, "architecture or feature settings (features, harmonics, latent size) differ from this run's"));
    }
    if old.data_fingerprint != meta.data_fingerprint {
        return Err(ModelError::ckpt(
            path,
            format!(
                "was trained on other data (fingerprint {} vs {})",
                old.data_fingerprint, meta.data_fingerprint
            ),
        ));
    }
    if old.seed != meta.seed {
        return Err(ModelError::ckpt(
            path,
            format!(
                "was trained with seed {}, this run has seed {}",
                old.seed, meta.seed
            ),
        ));
    }
    Ok(())
}

/// Saves a training state into `out`: resume.bin first (the commit), then the
/// plain files derived from it, each atomic: a kill between two writes leaves
/// complete files, at most one epoch apart, and a resume reads the consistent
/// record. `finite` checks the eval-mode network first.
fn save_ae<M: AeNet + Clone>(
    m: &M,
    o: &burn::optim::ModuleOptimizer,
    s: &TrainState,
    finite: &dyn Fn(&M) -> Result<(), ModelError>,
    out: &Path,
) -> Result<(), ModelError> {
    // through valid(), which synchronises batch-norm running statistics
    // (parameter ids are kept, so the Adam state matches on resume)
    let v = m.valid();
    // weights can overflow while the loss stays finite (saturated
    // sigmoids): never commit such a checkpoint
    finite(&v).map_err(|e| ModelError::WeightsDiverged {
        epoch: s.epochs_done,
        detail: match e {
            ModelError::InvalidData(d) => d,
            e => e.to_string(),
        },
    })?;
    let rec = ResumeRecord {
        weights: checkpoint::module_bytes(&v, out)?,
        optimizer: o
            .into_bytes()
            .map_err(|e| ModelError::record(out.join(OPTIMIZER), "cannot record the optimiser", e))?
            .to_vec(),
        state: serde_json::to_vec_pretty(s)
            .map_err(|e| ModelError::json(out.join(TRAIN_STATE), "cannot serialise", e))?,
    };
    checkpoint::write_resume(out, &rec)?;
    checkpoint::write_bytes(out, WEIGHTS, &rec.weights)?;
    checkpoint::write_bytes(out, OPTIMIZER, &rec.optimizer)?;
    checkpoint::write_bytes(out, TRAIN_STATE, &rec.state)?;
    checkpoint::write_bytes(out, TRAIN_LOG, log_csv(&s.history).as_bytes())
}

/// `check_codes.npy` (first ≤ 16 codes) and `decoded.npy` (the network's raw
/// output for them, normalised feature space, before de-normalisation).
fn write_check_files(model: &LatentModel, latent: &Mat, out: &Path) -> Result<(), ModelError> {
    let n = latent.rows.min(16);
    let codes =
        Mat::new(n, latent.cols, latent.data[..n * latent.cols].to_vec()).expect("sub-matrix");
    checkpoint::write_npy(out, CHECK_CODES, &[codes.rows, codes.cols], &codes.data)?;
    let raw = model.decode_normalised(&codes);
    checkpoint::write_npy(out, DECODED, &[raw.rows, raw.cols], &raw.data)
}
