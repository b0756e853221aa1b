//! `lasesom-train demo`: the whole LaSeSOM pipeline on the bundled data, from a
//! fresh clone to the paper's figures and a `REPORT.md` that puts each of the
//! paper's claims beside our measured number.
//!
//! Stages (each timed, each a function in [`stages`]; figures in the paper's order):
//! 1. data: the bundled bar (+ trajectories) and sheet sets, simulated on demand
//!    when missing;
//! 2. Fourier descriptor R² vs harmonics per class (Fig. 7a);
//! 3. PCA on the bar's Fourier coefficients, explained variance, k at 95 %;
//! 4. pose ablation: PCA (and the marker AE) with each pose normalisation;
//! 5. marker AE and PointNet AE training (Fig. 7b/c);
//! 6. kNN cross-validation over k, feature vs latent space, random and group folds
//!    (Fig. 7d);
//! 7. semantic feature analysis for PCA and both AEs (Fig. 6);
//! 8. semantic deformation trace of the bundled trajectories (Fig. 11a);
//! 9. latent shape planning line → S for the bar and between two sheet classes
//!    (Figs. 12, 13), plus geodesic-vs-linear statistics over random pairs;
//! 10. the shifted check set: reconstruction, kNN with the main set's classifier,
//!     trace agreement.
//!
//! Every number lands in a typed [`Summary`] (`summary.json`), and `REPORT.md` is
//! rendered from it ([`report::report_md`]).

mod report;
mod stages;
mod summary;

pub use summary::Summary;

use crate::error::{Context, Result};
use crate::output::{prepare_out_dir, write_atomic, write_json};
use crate::simulate::{self, SimSet, SimulateConfig};
use lasesom_data::Dataset;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Instant;

/// Settings of a demo run.
#[derive(Clone, Debug, Serialize)]
pub struct DemoConfig {
    /// Output folder.
    pub out: PathBuf,
    /// Folder with the bundled `bar/` and `sheet/` data sets (and `bar-dev/`, `bar-sealed/`).
    pub datasets: PathBuf,
    /// Fewer samples and epochs.
    pub quick: bool,
    /// Seed of every random choice.
    pub seed: u64,
    /// Bar shapes used (all when `None`).
    pub bar_limit: Option<usize>,
    /// Sheet clouds per class used (all when `None`).
    pub sheet_per_class: Option<usize>,
    /// Marker AE epochs.
    pub marker_epochs: usize,
    /// PointNet AE epochs.
    pub pointnet_epochs: usize,
    /// Harmonics of the Fourier descriptor fed to PCA.
    pub harmonics: usize,
    /// Largest N in the R² curves.
    pub max_harmonics: usize,
    /// Random endpoint pairs for the geodesic-vs-linear statistics.
    pub pairs: usize,
    /// Segments of the planned paths.
    pub steps: usize,
    /// Train the marker AE with every pose normalisation for the ablation.
    pub ablate_marker_ae: bool,
}

impl DemoConfig {
    /// The full or the quick demo.
    pub fn new(out: PathBuf, datasets: PathBuf, quick: bool, seed: u64) -> Self {
        let base = Self {
            out,
            datasets,
            quick,
            seed,
            bar_limit: None,
            sheet_per_class: None,
            marker_epochs: 300,
            pointnet_epochs: 100,
            harmonics: 3,
            max_harmonics: 8,
            pairs: 100,
            steps: 20,
            ablate_marker_ae: true,
        };
        if !quick {
            return base;
        }
        Self {
            bar_limit: Some(2000),
            sheet_per_class: Some(20),
            marker_epochs: 120,
            pointnet_epochs: 12,
            max_harmonics: 6,
            pairs: 30,
            steps: 12,
            ..base
        }
    }
}

/// A stage's name and wall time.
pub(crate) struct Stage {
    name: &'static str,
    seconds: f64,
}

/// Every `n`-th sample so that at most `limit` remain (keeps class balance).
fn subsample(ds: &Dataset, limit: usize) -> Dataset {
    if ds.len() <= limit {
        return ds.clone();
    }
    let step = ds.len().div_ceil(limit);
    let keep: Vec<usize> = (0..ds.len()).step_by(step).collect();
    select(ds, &keep)
}

/// The first `per` samples of each class.
fn per_class(ds: &Dataset, per: usize) -> Dataset {
    let Some(labels) = &ds.labels else {
        return subsample(ds, per);
    };
    let mut count = vec![0usize; ds.num_classes().unwrap_or(1)];
    let keep: Vec<usize> = (0..ds.len())
        .filter(|&i| {
            let c = labels[i];
            count[c] += 1;
            count[c] <= per
        })
        .collect();
    select(ds, &keep)
}

/// The samples `keep` of `ds`, with their labels, groups and frame names.
fn select(ds: &Dataset, keep: &[usize]) -> Dataset {
    let pick = |v: &Vec<usize>| keep.iter().map(|&i| v[i]).collect();
    let mut out = ds.clone();
    out.shapes = keep.iter().map(|&i| ds.shapes[i].clone()).collect();
    out.labels = ds.labels.as_ref().map(pick);
    out.frame_names = ds
        .frame_names
        .as_ref()
        .map(|f| keep.iter().map(|&i| f[i].clone()).collect());
    out.groups = ds
        .groups
        .as_ref()
        .map(|g| keep.iter().map(|&i| g[i]).collect());
    out
}

/// The bundled set `name`, or a freshly simulated one when it is missing.
fn load_or_simulate(cfg: &DemoConfig, name: &str) -> Result<Dataset> {
    let dir = cfg.datasets.join(name);
    if dir.is_dir() {
        return Dataset::load(&dir)
            .with_context(|| format!("cannot load bundled data set {}", dir.display()));
    }
    let gen = cfg.out.join("data");
    eprintln!(
        "   {} is missing: simulating it into {}",
        dir.display(),
        gen.display()
    );
    let set = if name == "bar" {
        SimSet::Bar
    } else {
        SimSet::Sheet
    };
    let sim = SimulateConfig {
        set,
        out: gen.clone(),
        seed: cfg.seed,
        bar_scale: if cfg.quick { 0.2 } else { 1.0 },
        traj_frames: if cfg.quick { 300 } else { 1300 },
        sheet_per_class: cfg.sheet_per_class.unwrap_or(60),
        force: true,
    };
    simulate::run(&sim, &simulate::SimulateOptions::default())?;
    Dataset::load(&gen.join(name)).with_context(|| {
        format!(
            "cannot load simulated data set {}",
            gen.join(name).display()
        )
    })
}

/// Saves `ds` to `dir` (replacing it) and loads it back, so that `lasesom-plan`
/// can be pointed at exactly the data the models saw.
fn save_subset(ds: &Dataset, dir: &Path) -> Result<Dataset> {
    if dir.exists() {
        std::fs::remove_dir_all(dir)
            .with_context(|| format!("cannot replace {}", dir.display()))?;
    }
    ds.save(dir)
        .with_context(|| format!("writing {}", dir.display()))?;
    Dataset::load(dir).with_context(|| format!("reading back {}", dir.display()))
}

fn class_name(ds: &Dataset, c: usize) -> String {
    ds.classes
        .as_ref()
        .and_then(|names| names.get(c))
        .map_or_else(|| c.to_string(), Clone::clone)
}

/// Runs the demo and writes `REPORT.md`, `summary.json`, figures and arrays.
///
/// # Errors
/// Any failing stage, with the stage named.
pub fn run(cfg: &DemoConfig, stop: Arc<AtomicBool>) -> Result<()> {
    let t_all = Instant::now();
    let out = prepare_out_dir(&cfg.out)?;
    write_json(&out.join("demo_config.json"), cfg)?;
    let mut st = stages::Run {
        cfg,
        out: out.clone(),
        stop,
        stages: Vec::new(),
        s: Summary {
            seed: cfg.seed,
            quick: cfg.quick,
            ..Summary::default()
        },
    };
    st.all()?;
    let mut s = st.s;
    s.stages = st
        .stages
        .iter()
        .map(|x| (x.name.to_string(), x.seconds))
        .collect();
    let total = t_all.elapsed().as_secs_f64();
    s.stages.push(("total".into(), total));
    write_json(&out.join("summary.json"), &s)?;
    write_atomic(
        &out.join("REPORT.md"),
        report::report_md(cfg, &s, total).as_bytes(),
    )?;
    eprintln!("\n{}", report::summary_text(&s, total));
    eprintln!("report: {}", out.join("REPORT.md").display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use lasesom_core::ShapeKind;

    #[test]
    fn per_class_keeps_the_first_samples_of_each_class() {
        let mut ds = Dataset::from_shapes(
            ShapeKind::Markers,
            (0..6).map(|i| vec![[i as f64, 0.0, 0.0]; 2]).collect(),
        );
        ds.labels = Some(vec![0, 1, 0, 1, 0, 1]);
        ds.classes = Some(vec!["a".into(), "b".into()]);
        let s = per_class(&ds, 2);
        assert_eq!(s.labels.unwrap(), vec![0, 1, 0, 1]);
        assert_eq!(s.shapes[2][0][0], 2.0);
    }
}
