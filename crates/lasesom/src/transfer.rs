//! The transfer curve: how much of a new data set a model trained elsewhere
//! needs, fine-tuned (`lasesom-train --init`), against the same recipe trained
//! from scratch.
//!
//! For each fraction of the new set's chains and each recipe, the whole pipeline
//! is measured by [`nested_evaluate`]: in every outer group fold, the model is
//! trained (or fine-tuned) on that fraction of the fold's training chains only
//! (chains drawn at random with a seed of the fold, at least one; the same
//! chains for every recipe), then the held-out chains are encoded and
//! classified by a kNN on all the fold's training codes, k chosen by the inner
//! grouped cross-validation. So a point of the curve says: with this share of
//! labelled-and-trained-on chains of the new set, this is the held-out latent
//! kNN accuracy and reconstruction error.

use crate::error::{Context, Result};
use crate::nested::{nested_evaluate, subset, FitFn, FoldContext, MeanSe, NestedConfig};
use crate::train::{fine_tune_config, FineTune};
use lasesom_data::Dataset;
use lasesom_models::{LatentModel, TrainConfig};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

/// Settings of [`transfer_curve`].
#[derive(Clone, Debug, Serialize)]
pub struct TransferConfig {
    /// The trained autoencoder to fine-tune (trained on another data set).
    pub init: PathBuf,
    /// Shares of each fold's training chains to train on, in (0, 1].
    pub fractions: Vec<f64>,
    /// Epochs of every training, fine-tuned and from scratch alike.
    pub epochs: usize,
    /// Also fine-tune with the encoder frozen.
    pub frozen: bool,
    /// The nested evaluation (folds, inner folds, k values, seed).
    pub nested: NestedConfig,
}

/// One recipe at one fraction.
#[derive(Clone, Debug, Serialize)]
pub struct TransferPoint {
    /// `fine-tuned`, `fine-tuned, encoder frozen` or `from scratch`.
    pub recipe: String,
    /// Share of the training chains asked for.
    pub fraction: f64,
    /// Chains trained on, mean over folds.
    pub chains: f64,
    /// Shapes trained on, mean over folds.
    pub shapes: f64,
    /// Held-out latent kNN accuracy (mean ± standard error over folds).
    pub latent: MeanSe,
    /// Held-out reconstruction RMS (mm), pooled over folds.
    pub held_out_rms_mm: f64,
}

/// What [`transfer_curve`] measured.
#[derive(Clone, Debug, Serialize)]
pub struct TransferReport {
    /// The settings.
    pub config: TransferConfig,
    /// The new data set.
    pub data: PathBuf,
    /// Every recipe at every fraction.
    pub points: Vec<TransferPoint>,
}

/// The recipes: a name, whether it starts from the init model, whether its
/// encoder is frozen.
fn recipes(frozen: bool) -> Vec<(&'static str, bool, bool)> {
    let mut r = vec![("fine-tuned", true, false), ("from scratch", false, false)];
    if frozen {
        r.insert(1, ("fine-tuned, encoder frozen", true, true));
    }
    r
}

/// Measures the transfer curve of `cfg.init` on `data` (see the module docs);
/// fold checkpoints go below `out`.
///
/// # Errors
/// `init` is no trained autoencoder, a fraction outside (0, 1], and what
/// [`nested_evaluate`] returns.
pub fn transfer_curve(data: &Dataset, cfg: &TransferConfig, out: &Path) -> Result<TransferReport> {
    crate::error::ensure!(
        cfg.fractions.iter().all(|&f| f > 0.0 && f <= 1.0),
        "transfer fractions must lie in (0, 1], got {:?}",
        cfg.fractions
    );
    let ft = FineTune {
        epochs: Some(cfg.epochs),
        seed: cfg.nested.seed,
        ..FineTune::default()
    };
    let tuned = fine_tune_config(&cfg.init, &ft)?;
    let scratch = TrainConfig {
        init: None,
        freeze_encoder: false,
        ..tuned.clone()
    };
    let mut points = Vec::new();
    for &fraction in &cfg.fractions {
        for (recipe, from_init, frozen) in recipes(cfg.frozen) {
            let mut tc = if from_init {
                tuned.clone()
            } else {
                scratch.clone()
            };
            tc.freeze_encoder = frozen;
            let dir = out.join(format!("{}-{:.0}pct", slug(recipe), 100.0 * fraction));
            points.push(
                point(data, &cfg.nested, &tc, recipe, fraction, &dir).with_context(|| {
                    format!("transfer curve: {recipe} on {fraction} of the chains")
                })?,
            );
        }
    }
    Ok(TransferReport {
        config: cfg.clone(),
        data: data.dir.clone(),
        points,
    })
}

fn slug(recipe: &str) -> String {
    recipe.replace(", ", "-").replace(' ', "-")
}

/// One recipe at one fraction, through the nested evaluation.
fn point(
    data: &Dataset,
    nested: &NestedConfig,
    tc: &TrainConfig,
    recipe: &str,
    fraction: f64,
    dir: &Path,
) -> Result<TransferPoint> {
    let used = std::sync::Mutex::new(Vec::new());
    let stop = AtomicBool::new(false);
    let fit = |train: &Dataset, ctx: &FoldContext| -> Result<LatentModel> {
        let part = chain_fraction(train, fraction, nested.seed.wrapping_add(ctx.fold as u64));
        let groups = part.groups.as_ref().map_or(0, |g| distinct(g));
        used.lock()
            .expect("no panic holds the lock")
            .push((groups, part.shapes.len()));
        lasesom_models::train(tc, &part, &ctx.dir, &mut |_| {}, &stop)?;
        Ok(LatentModel::load(&ctx.dir)?)
    };
    let fit: &FitFn = &fit;
    let r = nested_evaluate(data, nested, fit, dir)?;
    let used = used.into_inner().expect("no panic holds the lock");
    let n = used.len().max(1) as f64;
    Ok(TransferPoint {
        recipe: recipe.into(),
        fraction,
        chains: used.iter().map(|u| u.0 as f64).sum::<f64>() / n,
        shapes: used.iter().map(|u| u.1 as f64).sum::<f64>() / n,
        latent: r.latent,
        held_out_rms_mm: 1e3 * r.held_out.rms_m,
    })
}

/// `fraction` of the chains of `ds` (at least one), drawn with `seed`; all of
/// them at 1.
fn chain_fraction(ds: &Dataset, fraction: f64, seed: u64) -> Dataset {
    let Some(groups) = ds.groups.as_ref() else {
        return ds.clone();
    };
    let mut chains: Vec<i64> = groups.clone();
    chains.sort_unstable();
    chains.dedup();
    let n = ((fraction * chains.len() as f64).round() as usize).clamp(1, chains.len());
    if n == chains.len() {
        return ds.clone();
    }
    chains.shuffle(&mut rand_chacha::ChaCha8Rng::seed_from_u64(seed));
    let keep: std::collections::HashSet<i64> = chains[..n].iter().copied().collect();
    let rows: Vec<usize> = (0..groups.len())
        .filter(|&i| keep.contains(&groups[i]))
        .collect();
    subset(ds, &rows)
}

fn distinct(g: &[i64]) -> usize {
    let mut v = g.to_vec();
    v.sort_unstable();
    v.dedup();
    v.len()
}

/// Draws the curve: held-out latent kNN accuracy and reconstruction RMS against
/// the share of chains used, one line per recipe.
///
/// # Errors
/// Figure output errors.
pub fn draw_transfer(r: &TransferReport, dir: &Path) -> Result<()> {
    use lasesom_viz::{line_chart, LineChart, Series};
    let series = |f: &dyn Fn(&TransferPoint) -> f64| -> Vec<Series> {
        recipes(r.config.frozen)
            .iter()
            .map(|(name, _, _)| {
                let pts = (r.points.iter().filter(|p| p.recipe == *name))
                    .map(|p| ((100.0 * p.fraction).log10(), f(p)))
                    .collect();
                Series::new(*name, pts)
            })
            .collect()
    };
    let x_label =
        "share of the training chains trained on, log10 % (0.3 = 2 %, 1 = 10 %, 2 = 100 %)";
    line_chart(
        dir.join("transfer_knn.png"),
        &LineChart {
            title: format!(
                "Transfer to {}: held-out latent kNN (nested group folds)",
                r.data.display()
            ),
            x_label: x_label.into(),
            y_label: "accuracy".into(),
            series: series(&|p| p.latent.mean),
            ..LineChart::default()
        },
    )?;
    line_chart(
        dir.join("transfer_rms.png"),
        &LineChart {
            title: format!(
                "Transfer to {}: held-out reconstruction RMS",
                r.data.display()
            ),
            x_label: x_label.into(),
            y_label: "RMS (mm)".into(),
            series: series(&|p| p.held_out_rms_mm),
            ..LineChart::default()
        },
    )?;
    Ok(())
}

/// What a point of the transfer curve measures, for reports.
pub const TRANSFER_RULE: &str = "Each point: in every outer group fold of the nested evaluation, the model is trained on that share of the fold's training chains only (chains drawn with the fold's seed, at least one; the same chains for every recipe) with the same epochs for every recipe; the held-out chains are encoded and classified by a kNN on all the fold's training codes (k by the inner grouped cross-validation); held-out RMS pooled over folds. Fine-tuned: `lasesom-train --init` from the marker AE trained on the main set (its pose, features and normaliser kept); encoder frozen: `--freeze-encoder`.";

/// The curve as a markdown table: one row per fraction, one column per recipe.
pub fn table_md(r: &TransferReport) -> String {
    let names: Vec<&str> = recipes(r.config.frozen).iter().map(|x| x.0).collect();
    let mut s = String::from("| share of chains | chains (shapes) trained on |");
    for n in &names {
        s.push_str(&format!(" {n}: kNN | {n}: RMS |"));
    }
    s.push_str("\n|---|---|");
    s.push_str(&"---|---|".repeat(names.len()));
    for &f in &r.config.fractions {
        let row: Vec<&TransferPoint> = names
            .iter()
            .filter_map(|n| r.points.iter().find(|p| p.fraction == f && p.recipe == *n))
            .collect();
        let Some(first) = row.first() else { continue };
        s.push_str(&format!(
            "\n| {:.0} % | {:.1} ({:.0}) |",
            100.0 * f,
            first.chains,
            first.shapes
        ));
        for p in row {
            s.push_str(&format!(
                " {:.3} ± {:.3} | {:.2} mm |",
                p.latent.mean, p.latent.se, p.held_out_rms_mm
            ));
        }
    }
    s
}

/// `lasesom-train transfer`: the transfer curve of a trained autoencoder on a
/// new labelled data set with chains.
#[derive(Clone, Debug)]
pub struct TransferJob {
    /// The new data set.
    pub data: PathBuf,
    /// Output folder: `transfer.json`, `transfer.md`, the two figures, and the
    /// fold checkpoints below `folds/`.
    pub out: PathBuf,
    /// The curve's settings.
    pub config: TransferConfig,
}

/// Runs a [`TransferJob`]; a failed run removes what it wrote.
///
/// # Errors
/// Unreadable data, a bad `init`, and what [`transfer_curve`] returns.
pub fn run_transfer(job: &TransferJob) -> Result<TransferReport> {
    crate::output::with_out_dir(&job.out, |out| {
        let (data, _) =
            crate::missing::load_dataset(&job.data, crate::missing::MissingPolicy::Error, None)?;
        let report = transfer_curve(&data, &job.config, &out.join("folds"))?;
        crate::output::write_json(&out.join("transfer.json"), &report)?;
        let md = format!("{TRANSFER_RULE}\n\n{}\n", table_md(&report));
        crate::output::write_atomic(&out.join("transfer.md"), md.as_bytes())?;
        draw_transfer(&report, out)?;
        Ok(report)
    })
}
