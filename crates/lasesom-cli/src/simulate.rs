//! `lasesom-train simulate`: writes the physically simulated data sets (foam bar +
//! trajectories, foam sheet seen by a depth camera) as data-set folders.

use crate::output::write_json;
use crate::progress;
use anyhow::{bail, Context, Result};
use lasesom_core::{Shape, ShapeKind};
use lasesom_data::{Dataset, Trajectory};
use lasesom_sim::bar::{generate_bar, BarConfig};
use lasesom_sim::sheet::{generate_sheet, SheetConfig};
use lasesom_sim::trajectory::{generate_trajectories, TrajectoryConfig};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// Which data sets to write.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum SimSet {
    /// The foam bar (7 classes) and its trajectories.
    Bar,
    /// The foam sheet (9 classes) as depth-camera clouds.
    Sheet,
    /// Both.
    All,
}

/// Validated settings of one `simulate` run.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SimulateConfig {
    /// Which sets.
    pub set: SimSet,
    /// Parent folder: `bar/` and `sheet/` are written inside it.
    pub out: PathBuf,
    /// Master seed (each generator derives its own from it).
    pub seed: u64,
    /// Fraction of Table I's bar counts (1.0 = 8,248 shapes).
    pub bar_scale: f64,
    /// Trajectory frames in total.
    pub traj_frames: usize,
    /// Sheet frames per class.
    pub sheet_per_class: usize,
    /// Replace existing data-set folders.
    pub force: bool,
}

/// What was written, saved as `simulation.json` beside each data set.
#[derive(Clone, Debug, Serialize)]
struct SimRecord<'a, C: Serialize, R: Serialize> {
    tool: &'static str,
    version: &'static str,
    seed: u64,
    config: &'a C,
    report: &'a R,
}

fn bar_counts(scale: f64) -> Vec<usize> {
    lasesom_sim::bar::BAR_DEFAULT_COUNTS
        .iter()
        .map(|&c| ((c as f64 * scale).round() as usize).max(1))
        .collect()
}

fn prepare_target(dir: &Path, force: bool) -> Result<()> {
    if dir.exists() {
        if !dir.is_dir() {
            bail!("output path {} exists and is not a folder", dir.display());
        }
        let non_empty = std::fs::read_dir(dir)
            .with_context(|| format!("cannot read {}", dir.display()))?
            .next()
            .is_some();
        if non_empty {
            if !force {
                bail!(
                    "{} already holds a data set; pass --force to replace it",
                    dir.display()
                );
            }
            std::fs::remove_dir_all(dir)
                .with_context(|| format!("cannot remove {}", dir.display()))?;
        }
    }
    Ok(())
}

/// Picks `per_class` samples of each class, evenly spread, for a contact sheet.
pub fn samples_per_class(
    shapes: &[Shape],
    labels: &[usize],
    classes: &[String],
    per_class: usize,
) -> Vec<(String, Vec<Shape>)> {
    classes
        .iter()
        .enumerate()
        .map(|(c, name)| {
            let idx: Vec<usize> = labels
                .iter()
                .enumerate()
                .filter(|(_, &l)| l == c)
                .map(|(i, _)| i)
                .collect();
            let step = (idx.len() / per_class.max(1)).max(1);
            (
                name.clone(),
                idx.iter()
                    .step_by(step)
                    .take(per_class)
                    .map(|&i| shapes[i].clone())
                    .collect(),
            )
        })
        .filter(|(_, v): &(String, Vec<Shape>)| !v.is_empty())
        .collect()
}

fn counter(label: &str, len: u64) -> (indicatif::ProgressBar, AtomicU64) {
    (progress::bar(len, label), AtomicU64::new(0))
}

/// Runs the simulation and writes the data-set folders.
///
/// # Errors
/// Bad settings, a generator that fails, or an output folder that cannot be written.
pub fn run(cfg: &SimulateConfig) -> Result<()> {
    if !(cfg.bar_scale > 0.0 && cfg.bar_scale <= 10.0) {
        bail!("--bar-scale must be in (0, 10], got {}", cfg.bar_scale);
    }
    let bar = matches!(cfg.set, SimSet::Bar | SimSet::All);
    let sheet = matches!(cfg.set, SimSet::Sheet | SimSet::All);
    let episodes = TrajectoryConfig::default().episodes;
    if bar && cfg.traj_frames < episodes {
        bail!(
            "--traj-frames must be at least {episodes} (one frame per episode), got {}",
            cfg.traj_frames
        );
    }
    if sheet && cfg.sheet_per_class == 0 {
        bail!("--sheet-per-class must be at least 1, got 0");
    }
    // a failed simulation removes the folders it created
    crate::output::with_out_dir(&cfg.out, |_| {
        if bar {
            simulate_bar(cfg)?;
        }
        if sheet {
            simulate_sheet(cfg)?;
        }
        Ok(())
    })
}

fn simulate_bar(cfg: &SimulateConfig) -> Result<()> {
    let dir = cfg.out.join("bar");
    prepare_target(&dir, cfg.force)?;
    let bar_cfg = BarConfig {
        counts: bar_counts(cfg.bar_scale),
        seed: cfg.seed.wrapping_mul(3).wrapping_add(1),
        ..BarConfig::default()
    };
    let total: usize = bar_cfg.counts.iter().sum();
    let (pb, done) = counter("foam bar", total as u64);
    let bar = generate_bar(&bar_cfg, &|n| {
        let v = done.fetch_add(n, Ordering::Relaxed) + n;
        pb.set_position(v);
    })
    .context("simulating the foam bar")?;
    pb.finish();
    let traj_cfg = TrajectoryConfig {
        frames: cfg.traj_frames,
        seed: cfg.seed.wrapping_mul(3).wrapping_add(2),
        ..TrajectoryConfig::default()
    };
    let (pb, done) = counter("trajectories", traj_cfg.frames as u64);
    let traj = generate_trajectories(&traj_cfg, &|n| {
        let v = done.fetch_add(n, Ordering::Relaxed) + n;
        pb.set_position(v);
    })
    .context("simulating the trajectories")?;
    pb.finish();

    let mut ds = Dataset::from_shapes(ShapeKind::Markers, bar.shapes.clone());
    ds.labels = Some(bar.labels.clone());
    ds.classes = Some(bar.classes.clone());
    ds.trajectory = Some(Trajectory {
        shapes: traj.shapes.clone(),
        labels: Some(traj.labels.clone()),
        episode: Some(traj.episode.clone()),
    });
    ds.save(&dir)
        .with_context(|| format!("writing the bar data set to {}", dir.display()))?;
    #[derive(Serialize)]
    struct Both<'a> {
        bar: &'a BarConfig,
        trajectory: &'a TrajectoryConfig,
    }
    #[derive(Serialize)]
    struct Reports<'a> {
        bar: &'a lasesom_sim::GenerationReport,
        trajectory: &'a lasesom_sim::GenerationReport,
    }
    write_json(
        &dir.join("simulation.json"),
        &SimRecord {
            tool: "lasesom-train simulate",
            version: env!("CARGO_PKG_VERSION"),
            seed: cfg.seed,
            config: &Both {
                bar: &bar_cfg,
                trajectory: &traj_cfg,
            },
            report: &Reports {
                bar: &bar.report,
                trajectory: &traj.report,
            },
        },
    )?;
    let sheet = samples_per_class(&bar.clean, &bar.labels, &bar.classes, 6);
    lasesom_viz::contact_sheet(
        dir.join("contact_sheet.png"),
        "Simulated foam bar: samples per class (clean markers)",
        &sheet,
        ShapeKind::Markers,
    )
    .context("drawing the bar contact sheet")?;
    eprintln!(
        "foam bar: {} shapes in {:.1} s ({} re-drawn), {} trajectory frames in {:.1} s -> {}",
        bar.shapes.len(),
        bar.report.elapsed_s,
        bar.report.redrawn_total(),
        traj.shapes.len(),
        traj.report.elapsed_s,
        dir.display()
    );
    Ok(())
}

fn simulate_sheet(cfg: &SimulateConfig) -> Result<()> {
    let dir = cfg.out.join("sheet");
    prepare_target(&dir, cfg.force)?;
    let n_classes = lasesom_sim::sheet::SHEET_CLASSES.len();
    let sheet_cfg = SheetConfig {
        counts: vec![cfg.sheet_per_class; n_classes],
        seed: cfg.seed.wrapping_mul(3).wrapping_add(3),
        ..SheetConfig::default()
    };
    let (pb, done) = counter("foam sheet", (cfg.sheet_per_class * n_classes) as u64);
    let set = generate_sheet(&sheet_cfg, &|n| {
        let v = done.fetch_add(n, Ordering::Relaxed) + n;
        pb.set_position(v);
    })
    .context("simulating the foam sheet")?;
    pb.finish();
    let mut ds = Dataset::from_shapes(ShapeKind::Cloud, set.clouds.clone());
    ds.labels = Some(set.labels.clone());
    ds.classes = Some(set.classes.clone());
    ds.save_with(&dir, lasesom_data::Precision::F32)
        .with_context(|| format!("writing the sheet data set to {}", dir.display()))?;
    write_json(
        &dir.join("simulation.json"),
        &SimRecord {
            tool: "lasesom-train simulate",
            version: env!("CARGO_PKG_VERSION"),
            seed: cfg.seed,
            config: &sheet_cfg,
            report: &set.report,
        },
    )?;
    let samples = samples_per_class(&set.clouds, &set.labels, &set.classes, 4);
    lasesom_viz::contact_sheet(
        dir.join("contact_sheet.png"),
        "Simulated foam sheet: depth-camera clouds per class",
        &samples,
        ShapeKind::Cloud,
    )
    .context("drawing the sheet contact sheet")?;
    let sizes: Vec<usize> = set.clouds.iter().map(Vec::len).collect();
    eprintln!(
        "foam sheet: {} clouds ({}..{} points) in {:.1} s ({} re-drawn) -> {}",
        set.clouds.len(),
        sizes.iter().min().unwrap_or(&0),
        sizes.iter().max().unwrap_or(&0),
        set.report.elapsed_s,
        set.report.redrawn_total(),
        dir.display()
    );
    Ok(())
}
