//! `lasesom-train simulate`: writes the physically simulated data sets (foam bar +
//! trajectories, foam sheet seen by a depth camera, a development bar set with
//! other physics on which defaults are chosen, and a sealed check set with other
//! physics again, on which nothing is ever chosen) as data-set folders.

use crate::error::bail;
use crate::error::{Context, Result};
use crate::output::write_json;
use crate::progress;
use lasesom_core::{Shape, ShapeKind};
use lasesom_data::Dataset;
use lasesom_sim::bar::{generate_bar, BarConfig, BarSet, ClassCount};
use lasesom_sim::rod::MarkerFace;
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
    /// The development set `bar-dev/`: another seed and other physics (bar length
    /// ±15 %, stiffness ×2, wider rig poses and gripper offsets, more noise), a
    /// fifth of the bar set's size. Defaults that are not fixed by the main set
    /// (`--pose-scale`, the marker-fill rank) were chosen on it.
    Dev,
    /// The sealed check set `bar-sealed/`: other seeds and other physics again
    /// (bar length ±25 %, a softer foam, markers on a side face, other noise,
    /// wider rig poses), a fifth of the bar set's size. No default is chosen on
    /// it; it is reported once, for models trained on the main set.
    Sealed,
    /// The bar, the sheet, the development and the sealed sets.
    All,
}

/// Folder names of the sets inside `--out`.
pub mod dirs {
    /// The foam bar and its trajectories.
    pub const BAR: &str = "bar";
    /// The foam sheet.
    pub const SHEET: &str = "sheet";
    /// The development set (defaults are chosen on it).
    pub const DEV: &str = "bar-dev";
    /// The sealed check set (nothing is chosen on it).
    pub const SEALED: &str = "bar-sealed";
}

/// Settings of `simulate` beyond [`SimulateConfig`].
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct SimulateOptions {
    /// Probability that a bar marker is lost in a frame (exported as NaN), for the
    /// bar, its trajectories, the development and the sealed sets. 0 for the bundled sets.
    pub dropout: f64,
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
    /// What the set may be used for (development or sealed check set).
    #[serde(skip_serializing_if = "Option::is_none")]
    role: Option<&'static str>,
    /// The command line that reproduces the folder byte for byte.
    command: String,
    config: &'a C,
    report: &'a R,
}

/// Sample counts of a data set written by `simulate`.
#[derive(Clone, Debug, Serialize)]
struct SetCounts {
    samples: usize,
    /// Chains (groups) the samples come from.
    groups: usize,
    /// Samples whose shape does not show their label's mode (kept).
    ambiguous: usize,
    ambiguous_fraction: f64,
    /// Markers lost to dropouts (NaN), bar sets only.
    missing_markers: usize,
    per_class: Vec<ClassCount>,
}

fn bar_counts_of(bar: &BarSet) -> SetCounts {
    let ambiguous = bar.ambiguous.iter().filter(|&&a| a).count();
    SetCounts {
        samples: bar.shapes.len(),
        groups: bar.groups.iter().max().map_or(0, |g| g + 1),
        ambiguous,
        ambiguous_fraction: ambiguous as f64 / bar.shapes.len().max(1) as f64,
        missing_markers: bar
            .shapes
            .iter()
            .flatten()
            .filter(|m| m[0].is_nan())
            .count(),
        per_class: bar.class_counts(),
    }
}

/// The `simulate` command line of a run.
fn command_line(cfg: &SimulateConfig, opts: &SimulateOptions) -> String {
    let set = match cfg.set {
        SimSet::Bar => "bar",
        SimSet::Sheet => "sheet",
        SimSet::Dev => "dev",
        SimSet::Sealed => "sealed",
        SimSet::All => "all",
    };
    let mut c = format!(
        "lasesom-train simulate --set {set} --out {} --seed {} --bar-scale {} --traj-frames {} --sheet-per-class {}",
        cfg.out.display(),
        cfg.seed,
        cfg.bar_scale,
        cfg.traj_frames,
        cfg.sheet_per_class
    );
    if opts.dropout > 0.0 {
        c.push_str(&format!(" --dropout {}", opts.dropout));
    }
    c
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
pub fn run(cfg: &SimulateConfig, opts: &SimulateOptions) -> Result<()> {
    if !(cfg.bar_scale > 0.0 && cfg.bar_scale <= 10.0) {
        bail!("--bar-scale must be in (0, 10], got {}", cfg.bar_scale);
    }
    if !(0.0..1.0).contains(&opts.dropout) {
        bail!("--dropout must be in [0, 1), got {}", opts.dropout);
    }
    let bar = matches!(cfg.set, SimSet::Bar | SimSet::All);
    let sheet = matches!(cfg.set, SimSet::Sheet | SimSet::All);
    let dev = matches!(cfg.set, SimSet::Dev | SimSet::All);
    let sealed = matches!(cfg.set, SimSet::Sealed | SimSet::All);
    let episodes = TrajectoryConfig::default().episodes;
    if (bar || dev || sealed) && cfg.traj_frames < episodes {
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
            simulate_bar(cfg, opts, &BarPreset::main(cfg, opts))?;
        }
        if sheet {
            simulate_sheet(cfg, opts)?;
        }
        if dev {
            simulate_bar(cfg, opts, &BarPreset::dev(cfg, opts))?;
        }
        if sealed {
            simulate_bar(cfg, opts, &BarPreset::sealed(cfg, opts))?;
        }
        Ok(())
    })
}

/// The role recorded in the development set's `simulation.json`.
pub const DEV_ROLE: &str = "development set: defaults not fixed by the main set (--pose-scale, \
the marker-fill rank) were chosen on it; its numbers are not a check";

/// The role recorded in the sealed check set's `simulation.json`.
pub const SEALED_ROLE: &str = "sealed check set: no default, setting or threshold was chosen on \
it; it is reported once, for models trained on the main set";

/// The configs of one bar data set: the main one, the development or the sealed set.
#[derive(Clone, Debug)]
pub struct BarPreset {
    /// Folder name inside `--out`.
    pub dir: &'static str,
    /// What the set is, for `simulation.json` and messages.
    pub title: &'static str,
    /// What the set may be used for, recorded in `simulation.json` (none for the
    /// main set).
    pub role: Option<&'static str>,
    /// The bar samples.
    pub bar: BarConfig,
    /// The trajectories.
    pub trajectory: TrajectoryConfig,
}

impl BarPreset {
    /// The bundled bar set: Table I's counts times `--bar-scale`, `--traj-frames`
    /// trajectory frames.
    pub fn main(cfg: &SimulateConfig, opts: &SimulateOptions) -> BarPreset {
        let bar = BarConfig {
            counts: bar_counts(cfg.bar_scale),
            seed: cfg.seed.wrapping_mul(3).wrapping_add(1),
            dropout: opts.dropout,
            ..BarConfig::default()
        };
        let trajectory = TrajectoryConfig {
            bar: BarConfig {
                dropout: opts.dropout,
                ..BarConfig::default()
            },
            frames: cfg.traj_frames,
            seed: cfg.seed.wrapping_mul(3).wrapping_add(2),
            ..TrajectoryConfig::default()
        };
        BarPreset {
            dir: dirs::BAR,
            title: "foam bar",
            role: None,
            bar,
            trajectory,
        }
    }

    /// The development set: other seeds (independent of every bundled set's) and
    /// other physics: each chain's bar length drawn in ±15 %, Young's modulus ×2,
    /// rig poses up to 10° and 4 cm (bundled: 5°, 2 cm), gripper-B offsets ±25 mm
    /// and yaw ±10° (bundled: ±15 mm, ±6°), marker noise 2.5 mm (bundled: 1.5 mm);
    /// a fifth of the bar counts and half the trajectory frames.
    pub fn dev(cfg: &SimulateConfig, opts: &SimulateOptions) -> BarPreset {
        let mut physics = BarConfig::default();
        physics.rod.youngs_modulus *= 2.0;
        physics.length_jitter = 0.15;
        physics.rig_rotation = 10f64.to_radians();
        physics.rig_translation = 0.04;
        physics.noise_std = 0.0025;
        physics.dropout = opts.dropout;
        for r in &mut physics.regions {
            r.lateral = [-0.025, 0.025];
            r.vertical = [-0.025, 0.025];
            r.yaw = [-10f64.to_radians(), 10f64.to_radians()];
        }
        let bar = BarConfig {
            counts: bar_counts(0.2 * cfg.bar_scale),
            seed: cfg.seed.wrapping_mul(3).wrapping_add(0x5_1F7E),
            ..physics.clone()
        };
        let trajectory = TrajectoryConfig {
            bar: physics,
            frames: (cfg.traj_frames / 2).max(TrajectoryConfig::default().episodes),
            seed: cfg.seed.wrapping_mul(3).wrapping_add(0x5_1F7F),
            ..TrajectoryConfig::default()
        };
        BarPreset {
            dir: dirs::DEV,
            title: "development foam bar (other seed and physics)",
            role: Some(DEV_ROLE),
            bar,
            trajectory,
        }
    }

    /// The sealed check set: seeds of its own and physics unlike both other bar
    /// sets: each chain's bar length drawn in ±25 %, Young's modulus ×0.5 (a
    /// softer foam that sags more), the markers on a side face (`+d2`, half the
    /// width out) instead of the top, marker noise 2 mm, rig poses up to 15° and
    /// 6 cm, gripper-B offsets ±20 mm and yaw ±8°; a fifth of the bar counts and
    /// half the trajectory frames.
    pub fn sealed(cfg: &SimulateConfig, opts: &SimulateOptions) -> BarPreset {
        let mut physics = BarConfig::default();
        physics.rod.youngs_modulus *= 0.5;
        physics.marker_face = MarkerFace::Side;
        physics.length_jitter = 0.25;
        physics.rig_rotation = 15f64.to_radians();
        physics.rig_translation = 0.06;
        physics.noise_std = 0.002;
        physics.dropout = opts.dropout;
        for r in &mut physics.regions {
            r.lateral = [-0.02, 0.02];
            r.vertical = [-0.02, 0.02];
            r.yaw = [-8f64.to_radians(), 8f64.to_radians()];
        }
        let bar = BarConfig {
            counts: bar_counts(0.2 * cfg.bar_scale),
            seed: cfg.seed.wrapping_mul(3).wrapping_add(0x5EA1_ED00),
            ..physics.clone()
        };
        let trajectory = TrajectoryConfig {
            bar: physics,
            frames: (cfg.traj_frames / 2).max(TrajectoryConfig::default().episodes),
            seed: cfg.seed.wrapping_mul(3).wrapping_add(0x5EA1_ED01),
            ..TrajectoryConfig::default()
        };
        BarPreset {
            dir: dirs::SEALED,
            title: "sealed foam bar (other seed and physics again)",
            role: Some(SEALED_ROLE),
            bar,
            trajectory,
        }
    }
}

/// Saves a bar data set whose shapes may hold lost markers (NaN): the folder is
/// written with the lost markers at 0 (the data-set writer takes finite values
/// only), then `shapes.npy` and `traj_shapes.npy` are replaced atomically by the
/// arrays with NaN.
fn save_with_missing(ds: &Dataset, dir: &Path) -> Result<()> {
    let nan_free = |s: &[Shape]| -> Vec<Shape> {
        s.iter()
            .map(|m| {
                m.iter()
                    .map(|p| if p[0].is_nan() { [0.0; 3] } else { *p })
                    .collect()
            })
            .collect()
    };
    let mut finite = ds.clone();
    finite.shapes = nan_free(&ds.shapes);
    if let Some(t) = &mut finite.trajectory {
        t.shapes = nan_free(&t.shapes);
    }
    finite
        .save(dir)
        .with_context(|| format!("writing the bar data set to {}", dir.display()))?;
    let missing = |s: &[Shape]| s.iter().flatten().any(|p| p[0].is_nan());
    let mut arrays = vec![(lasesom_data::files::SHAPES, &ds.shapes)];
    if let Some(t) = &ds.trajectory {
        arrays.push((lasesom_data::files::TRAJ_SHAPES, &t.shapes));
    }
    for (name, shapes) in arrays {
        if !missing(shapes) {
            continue;
        }
        let p = dir.join(name);
        let flat: Vec<f64> = shapes.iter().flatten().flatten().copied().collect();
        let bytes = lasesom_data::npy::encode_f64(&p, &[shapes.len(), shapes[0].len(), 3], &flat)?;
        crate::output::write_atomic(&p, &bytes)?;
    }
    Ok(())
}

fn simulate_bar(cfg: &SimulateConfig, opts: &SimulateOptions, preset: &BarPreset) -> Result<()> {
    let dir = cfg.out.join(preset.dir);
    prepare_target(&dir, cfg.force)?;
    let bar_cfg = &preset.bar;
    let total: usize = bar_cfg.counts.iter().sum();
    let (pb, done) = counter(preset.dir, total as u64);
    let bar = generate_bar(bar_cfg, &|n| {
        let v = done.fetch_add(n, Ordering::Relaxed) + n;
        pb.set_position(v);
    })
    .with_context(|| format!("simulating the {}", preset.title))?;
    pb.finish();
    let traj_cfg = &preset.trajectory;
    let (pb, done) = counter("trajectories", traj_cfg.frames as u64);
    let traj = generate_trajectories(traj_cfg, &|n| {
        let v = done.fetch_add(n, Ordering::Relaxed) + n;
        pb.set_position(v);
    })
    .with_context(|| format!("simulating the trajectories of the {}", preset.title))?;
    pb.finish();

    let ds = bar.to_dataset(Some(&traj));
    save_with_missing(&ds, &dir)?;
    #[derive(Serialize)]
    struct Both<'a> {
        set: &'a str,
        bar: &'a BarConfig,
        trajectory: &'a TrajectoryConfig,
        options: &'a SimulateOptions,
    }
    #[derive(Serialize)]
    struct Reports<'a> {
        counts: &'a SetCounts,
        bar: &'a lasesom_sim::GenerationReport,
        trajectory: &'a lasesom_sim::GenerationReport,
    }
    let counts = bar_counts_of(&bar);
    write_json(
        &dir.join("simulation.json"),
        &SimRecord {
            tool: "lasesom-train simulate",
            version: env!("CARGO_PKG_VERSION"),
            seed: cfg.seed,
            role: preset.role,
            command: command_line(cfg, opts),
            config: &Both {
                set: preset.title,
                bar: bar_cfg,
                trajectory: traj_cfg,
                options: opts,
            },
            report: &Reports {
                counts: &counts,
                bar: &bar.report,
                trajectory: &traj.report,
            },
        },
    )?;
    report_bar(preset, &bar, &traj, &counts, &dir)
}

/// Draws the bar set's contact sheet and prints what was simulated.
fn report_bar(
    preset: &BarPreset,
    bar: &lasesom_sim::BarSet,
    traj: &lasesom_sim::TrajectorySet,
    counts: &SetCounts,
    dir: &Path,
) -> Result<()> {
    let sheet = samples_per_class(&bar.clean, &bar.labels, &bar.classes, 6);
    lasesom_viz::contact_sheet(
        dir.join("contact_sheet.png"),
        &format!(
            "Simulated {}: samples per class (clean markers)",
            preset.title
        ),
        &sheet,
        ShapeKind::Markers,
    )
    .context("drawing the bar contact sheet")?;
    let per_class: Vec<String> = counts
        .per_class
        .iter()
        .map(|c| format!("{} {} ({} ambiguous)", c.class, c.samples, c.ambiguous))
        .collect();
    eprintln!(
        "{}: {} shapes in {} chains in {:.1} s ({} re-drawn), {} ambiguous ({:.1} %; kept, labelled by the gripper state): {}; {} trajectory frames in {:.1} s ({} ambiguous) -> {}",
        preset.title,
        bar.shapes.len(),
        counts.groups,
        bar.report.elapsed_s,
        bar.report.redrawn_total(),
        counts.ambiguous,
        100.0 * counts.ambiguous_fraction,
        per_class.join(", "),
        traj.shapes.len(),
        traj.report.elapsed_s,
        traj.report.ambiguous,
        dir.display()
    );
    if counts.missing_markers > 0 {
        eprintln!(
            "   {} markers lost to dropouts are NaN in {}",
            counts.missing_markers,
            dir.join("shapes.npy").display()
        );
    }
    Ok(())
}

/// The sheet generator's settings of a run.
pub fn sheet_config(cfg: &SimulateConfig) -> SheetConfig {
    SheetConfig {
        counts: vec![cfg.sheet_per_class; lasesom_sim::sheet::SHEET_CLASSES.len()],
        seed: cfg.seed.wrapping_mul(3).wrapping_add(3),
        ..SheetConfig::default()
    }
}

fn simulate_sheet(cfg: &SimulateConfig, opts: &SimulateOptions) -> Result<()> {
    let dir = cfg.out.join(dirs::SHEET);
    prepare_target(&dir, cfg.force)?;
    let n_classes = lasesom_sim::sheet::SHEET_CLASSES.len();
    let sheet_cfg = sheet_config(cfg);
    let (pb, done) = counter("foam sheet", (cfg.sheet_per_class * n_classes) as u64);
    let set = generate_sheet(&sheet_cfg, &|n| {
        let v = done.fetch_add(n, Ordering::Relaxed) + n;
        pb.set_position(v);
    })
    .context("simulating the foam sheet")?;
    pb.finish();
    let ds = set.to_dataset();
    ds.save_with(&dir, lasesom_data::Precision::F32)
        .with_context(|| format!("writing the sheet data set to {}", dir.display()))?;
    write_json(
        &dir.join("simulation.json"),
        &SimRecord {
            tool: "lasesom-train simulate",
            version: env!("CARGO_PKG_VERSION"),
            seed: cfg.seed,
            role: None,
            command: command_line(cfg, opts),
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
        "foam sheet: {} clouds ({}..{} points, camera frame) in {:.1} s ({} re-drawn, {} ambiguous, kept) -> {}",
        set.clouds.len(),
        sizes.iter().min().unwrap_or(&0),
        sizes.iter().max().unwrap_or(&0),
        set.report.elapsed_s,
        set.report.redrawn_total(),
        set.report.ambiguous,
        dir.display()
    );
    Ok(())
}
