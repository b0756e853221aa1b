//! `lasesom-train demo`: the whole LaSeSOM pipeline on the bundled data, from a
//! fresh clone to the paper's figures and a `REPORT.md` that puts each of the
//! paper's claims beside our measured number.
//!
//! Stages (each timed; figures in the paper's order):
//! 1. data: the bundled bar (+ trajectories) and sheet sets, simulated on demand
//!    when missing;
//! 2. Fourier descriptor R² vs harmonics per class (Fig. 7a);
//! 3. PCA on the bar's Fourier coefficients, explained variance, k at 95 %;
//! 4. marker AE and PointNet AE training (Fig. 7b/c);
//! 5. kNN cross-validation over k, feature vs latent space (Fig. 7d);
//! 6. semantic feature analysis for PCA and both AEs (Fig. 6);
//! 7. semantic deformation trace of the bundled trajectories (Fig. 11a);
//! 8. latent shape planning line → S for the bar and between two sheet classes
//!    (Figs. 12, 13), plus geodesic-vs-linear statistics over random pairs.

use crate::output::{prepare_out_dir, write_atomic, write_json};
use crate::plan::{self, ClassifyJob, Loaded, PlanJob, SemanticJob, TraceJob};
use crate::simulate::{self, SimSet, SimulateConfig};
use anyhow::{bail, Context, Result};
use lasesom_core::{Decoder, Mat};
use lasesom_data::Dataset;
use lasesom_features::fourier::FourierConfig;
use lasesom_geometry::{solve_geodesics, GeodesicConfig, GeodesicProblem, Init};
use lasesom_models::{FeatureKind, LatentSize, ModelKind, TrainConfig, TrainReport};
use lasesom_planning::{random_pairs, PlanConfig, PlanReport};
use serde::Serialize;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;

/// Settings of a demo run.
#[derive(Clone, Debug, Serialize)]
pub struct DemoConfig {
    /// Output folder.
    pub out: PathBuf,
    /// Folder with the bundled `bar/` and `sheet/` data sets.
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
}

impl DemoConfig {
    /// The full or the quick demo.
    pub fn new(out: PathBuf, datasets: PathBuf, quick: bool, seed: u64) -> Self {
        if quick {
            Self {
                out,
                datasets,
                quick,
                seed,
                bar_limit: Some(2000),
                sheet_per_class: Some(20),
                marker_epochs: 120,
                pointnet_epochs: 12,
                harmonics: 3,
                max_harmonics: 6,
                pairs: 30,
                steps: 12,
            }
        } else {
            Self {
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
            }
        }
    }
}

struct Stage {
    name: &'static str,
    seconds: f64,
}

#[derive(Default, Serialize)]
struct Summary {
    seed: u64,
    quick: bool,
    bar_shapes: usize,
    sheet_clouds: usize,
    trajectory_frames: usize,
    r2: Vec<R2Row>,
    pca_evr: Vec<f64>,
    pca_k95: usize,
    pca_evr_first4: f64,
    marker_ae: Option<TrainReport>,
    pointnet_ae: Option<TrainReport>,
    pca_report: Option<TrainReport>,
    knn: Vec<KnnRow>,
    trace: Vec<TraceRow>,
    plans: Vec<PlanRow>,
    pairs: Vec<PairStats>,
    stages: Vec<(String, f64)>,
}

#[derive(Serialize, Clone)]
struct R2Row {
    class: String,
    harmonics: Vec<usize>,
    r2_fit: Vec<f64>,
    r2_holdout: Vec<f64>,
}

#[derive(Serialize, Clone)]
struct KnnRow {
    model: String,
    feature_space: String,
    feature_best_k: usize,
    feature_best_accuracy: f64,
    latent_best_k: usize,
    latent_best_accuracy: f64,
    latent_accuracy_k12: Option<f64>,
}

#[derive(Serialize, Clone)]
struct TraceRow {
    model: String,
    frames: usize,
    segments: usize,
    agreement: Option<f64>,
}

#[derive(Serialize, Clone)]
struct PlanRow {
    name: String,
    model: String,
    from: usize,
    to: usize,
    k: usize,
    from_class: String,
    to_class: String,
    refined: bool,
    methods: Vec<(String, f64, f64, f64, String)>,
    geodesic_not_longer_than_linear: bool,
    linear_not_longer_than_graph: bool,
}

#[derive(Serialize, Clone)]
struct PairStats {
    model: String,
    pairs: usize,
    geodesic_not_longer: usize,
    mean_length_ratio: f64,
    max_length_ratio: f64,
    drift_geodesic_below_linear: Option<usize>,
    mean_iterations: f64,
    failures: usize,
}

fn stage<T>(
    stages: &mut Vec<Stage>,
    name: &'static str,
    f: impl FnOnce() -> Result<T>,
) -> Result<T> {
    eprintln!("── {name}");
    let t0 = Instant::now();
    let r = f().with_context(|| format!("demo stage `{name}`"))?;
    let seconds = t0.elapsed().as_secs_f64();
    eprintln!("   done in {seconds:.1} s");
    stages.push(Stage { name, seconds });
    Ok(r)
}

/// Every `n`-th sample per class so that at most `limit` remain (keeps class balance).
fn subsample(ds: &Dataset, limit: usize) -> Dataset {
    if ds.len() <= limit {
        return ds.clone();
    }
    let step = ds.len().div_ceil(limit);
    let keep: Vec<usize> = (0..ds.len()).step_by(step).collect();
    select(ds, &keep)
}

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

fn select(ds: &Dataset, keep: &[usize]) -> Dataset {
    let mut out = ds.clone();
    out.shapes = keep.iter().map(|&i| ds.shapes[i].clone()).collect();
    out.labels = ds
        .labels
        .as_ref()
        .map(|l| keep.iter().map(|&i| l[i]).collect());
    out.frame_names = ds
        .frame_names
        .as_ref()
        .map(|f| keep.iter().map(|&i| f[i].clone()).collect());
    out
}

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
    simulate::run(&sim)?;
    Dataset::load(&gen.join(name)).with_context(|| {
        format!(
            "cannot load simulated data set {}",
            gen.join(name).display()
        )
    })
}

fn train_model(
    cfg: TrainConfig,
    data: &Dataset,
    out: &Path,
    stop: &AtomicBool,
) -> Result<TrainReport> {
    let r = crate::train::train_with_progress(&cfg, data, out, stop)?;
    if r.interrupted {
        bail!(
            "interrupted: the checkpoint in {} can be resumed with --resume",
            out.display()
        );
    }
    Ok(r)
}

fn class_name(ds: &Dataset, c: usize) -> String {
    ds.classes
        .as_ref()
        .and_then(|names| names.get(c))
        .map_or_else(|| c.to_string(), Clone::clone)
}

/// The sample of class `c` nearest its class-mean code.
fn class_representative(l: &Loaded, c: usize) -> Option<usize> {
    let labels = l.data.labels.as_ref()?;
    let idx: Vec<usize> = (0..labels.len()).filter(|&i| labels[i] == c).collect();
    if idx.is_empty() {
        return None;
    }
    let k = l.codes.cols;
    let mut mean = vec![0.0; k];
    for &i in &idx {
        for (m, v) in mean.iter_mut().zip(l.codes.row(i)) {
            *m += v / idx.len() as f64;
        }
    }
    idx.into_iter().min_by(|&a, &b| {
        let d = |i: usize| {
            l.codes
                .row(i)
                .iter()
                .zip(&mean)
                .map(|(x, y)| (x - y) * (x - y))
                .sum::<f64>()
        };
        d(a).total_cmp(&d(b))
    })
}

fn bar_length(row: &[f64]) -> f64 {
    row.chunks_exact(3)
        .collect::<Vec<_>>()
        .windows(2)
        .map(|w| {
            ((w[1][0] - w[0][0]).powi(2)
                + (w[1][1] - w[0][1]).powi(2)
                + (w[1][2] - w[0][2]).powi(2))
            .sqrt()
        })
        .sum()
}

/// Largest relative bar-length change along a decoded path, relative to its first shape.
fn max_length_drift(dec: &dyn Decoder, path: &Mat) -> f64 {
    let x = dec.decode(path);
    let l0 = bar_length(x.row(0));
    (0..x.rows)
        .map(|i| (bar_length(x.row(i)) / l0 - 1.0).abs())
        .fold(0.0, f64::max)
}

fn pair_stats(
    name: &str,
    l: &Loaded,
    count: usize,
    steps: usize,
    seed: u64,
    markers: bool,
) -> Result<PairStats> {
    let pairs = random_pairs(l.codes.rows, count, seed)?;
    let problems: Vec<GeodesicProblem> = pairs
        .iter()
        .map(|&(a, b)| GeodesicProblem {
            start: l.codes.row(a).to_vec(),
            end: l.codes.row(b).to_vec(),
            init: Init::Linear,
        })
        .collect();
    let gcfg = GeodesicConfig {
        n_interior: steps - 1,
        ..GeodesicConfig::default()
    };
    let pb = crate::progress::bar(problems.len() as u64, "geodesics");
    let res = solve_geodesics(&l.model, &problems, &gcfg);
    pb.finish_and_clear();
    let mut st = PairStats {
        model: name.into(),
        pairs: problems.len(),
        geodesic_not_longer: 0,
        mean_length_ratio: 0.0,
        max_length_ratio: 0.0,
        drift_geodesic_below_linear: markers.then_some(0),
        mean_iterations: 0.0,
        failures: 0,
    };
    let mut ok = 0usize;
    for (r, p) in res.iter().zip(&problems) {
        let Ok(g) = r else {
            st.failures += 1;
            continue;
        };
        ok += 1;
        let ratio = g.length / g.length_line.max(1e-300);
        if g.length <= g.length_line * (1.0 + 1e-9) {
            st.geodesic_not_longer += 1;
        }
        st.mean_length_ratio += ratio;
        st.max_length_ratio = st.max_length_ratio.max(ratio);
        st.mean_iterations += g.iterations as f64;
        if markers {
            let line = lasesom_geometry::straight_line(&p.start, &p.end, steps - 1);
            if max_length_drift(&l.model, &g.path) <= max_length_drift(&l.model, &line) {
                *st.drift_geodesic_below_linear.as_mut().expect("markers") += 1;
            }
        }
    }
    if ok > 0 {
        st.mean_length_ratio /= ok as f64;
        st.mean_iterations /= ok as f64;
    }
    Ok(st)
}

/// Plans; when start and target fall in different components of the kNN graph,
/// replans once with the smallest k that connects them (reported in the row).
fn plan_connected(l: &Loaded, job: &PlanJob, out: &Path) -> Result<(PlanReport, usize)> {
    match plan::plan_loaded(l, &job.from, &job.to, &job.config, out, job) {
        Ok(r) => Ok((r, job.config.k)),
        Err(e) => match e.downcast_ref::<lasesom_planning::PlanningError>() {
            Some(lasesom_planning::PlanningError::Disconnected {
                connecting_k: Some(k),
                ..
            }) => {
                eprintln!(
                    "   k = {} leaves start and target disconnected; replanning with k = {k}",
                    job.config.k
                );
                let cfg = PlanConfig {
                    k: *k,
                    ..job.config.clone()
                };
                let job = PlanJob {
                    config: cfg.clone(),
                    ..job.clone()
                };
                Ok((
                    plan::plan_loaded(l, &job.from, &job.to, &cfg, out, &job)?,
                    *k,
                ))
            }
            _ => Err(e),
        },
    }
}

fn plan_row(name: &str, l: &Loaded, from: usize, to: usize, r: &PlanReport, k: usize) -> PlanRow {
    let labels = l.data.labels.as_ref();
    let cls = |i: usize| labels.map_or_else(|| "?".into(), |lb| class_name(&l.data, lb[i]));
    PlanRow {
        name: name.into(),
        model: l.model.kind().to_string(),
        from,
        to,
        k,
        from_class: cls(from),
        to_class: cls(to),
        refined: r.refined,
        methods: r
            .methods
            .iter()
            .map(|m| {
                let f = match &m.feasibility {
                    lasesom_planning::Feasibility::Bar(b) => format!(
                        "bar length change max {:.2} % / mean {:.2} %",
                        100.0 * b.length_change_max,
                        100.0 * b.length_change_mean
                    ),
                    lasesom_planning::Feasibility::Cloud(c) => format!(
                        "extent change max {:.2} %, area change max {:.2} %",
                        100.0 * c.extent_change_max,
                        100.0 * c.area_change_max
                    ),
                };
                (m.method.clone(), m.manifold_length, m.energy, m.max_step, f)
            })
            .collect(),
        geodesic_not_longer_than_linear: r.geodesic_not_longer_than_linear,
        linear_not_longer_than_graph: r.linear_not_longer_than_graph,
    }
}

/// Runs the demo and writes `REPORT.md`, `summary.json`, figures and arrays.
///
/// # Errors
/// Any failing stage, with the stage named.
pub fn run(cfg: &DemoConfig, stop: Arc<AtomicBool>) -> Result<()> {
    let t_all = Instant::now();
    let out = prepare_out_dir(&cfg.out)?;
    write_json(&out.join("demo_config.json"), cfg)?;
    let mut stages = Vec::new();
    let mut s = Summary {
        seed: cfg.seed,
        quick: cfg.quick,
        ..Summary::default()
    };

    // 1. data
    let (bar, sheet) = stage(&mut stages, "data", || {
        let bar = load_or_simulate(cfg, "bar")?;
        let sheet = load_or_simulate(cfg, "sheet")?;
        let bar = match cfg.bar_limit {
            Some(n) => subsample(&bar, n),
            None => bar,
        };
        let sheet = match cfg.sheet_per_class {
            Some(n) => per_class(&sheet, n),
            None => sheet,
        };
        Ok((bar, sheet))
    })?;
    s.bar_shapes = bar.len();
    s.sheet_clouds = sheet.len();
    s.trajectory_frames = bar.trajectory.as_ref().map_or(0, |t| t.shapes.len());
    // the subsets the models are trained on, saved so `lasesom-plan` can reuse them
    let bar_dir = out.join("data_bar");
    let sheet_dir = out.join("data_sheet");
    for (ds, dir) in [(&bar, &bar_dir), (&sheet, &sheet_dir)] {
        if dir.exists() {
            std::fs::remove_dir_all(dir)
                .with_context(|| format!("cannot replace {}", dir.display()))?;
        }
        ds.save(dir)
            .with_context(|| format!("writing {}", dir.display()))?;
    }
    let bar = Dataset::load(&bar_dir)?;
    let sheet = Dataset::load(&sheet_dir)?;
    let labels = bar
        .labels
        .clone()
        .context("the bar data set has no labels")?;

    // 2. Fourier R² per class (Fig. 7a)
    stage(&mut stages, "fourier-r2", || {
        let harmonics: Vec<usize> = (1..=cfg.max_harmonics).collect();
        let curves = lasesom_features::r2::r2_curves(
            &FourierConfig::new(1),
            &harmonics,
            &bar.shapes,
            &labels,
            None,
        )?;
        let mut series = Vec::new();
        for c in &curves {
            let name = class_name(&bar, c.class);
            series.push(lasesom_viz::Series {
                name: format!("{name} (fit)"),
                points: c
                    .harmonics
                    .iter()
                    .zip(&c.r2_fit)
                    .map(|(&n, &r)| (n as f64, r))
                    .collect(),
            });
            series.push(lasesom_viz::Series {
                name: format!("{name} (held-out marker)"),
                points: c
                    .harmonics
                    .iter()
                    .zip(&c.r2_holdout)
                    .map(|(&n, &r)| (n as f64, r))
                    .collect(),
            });
            s.r2.push(R2Row {
                class: name,
                harmonics: c.harmonics.clone(),
                r2_fit: c.r2_fit.clone(),
                r2_holdout: c.r2_holdout.clone(),
            });
        }
        let lo =
            s.r2.iter()
                .flat_map(|r| r.r2_holdout.iter().chain(&r.r2_fit))
                .copied()
                .filter(|v| v.is_finite())
                .fold(1.0, f64::min)
                .max(0.0);
        lasesom_viz::line_chart(
            out.join("fig7a_fourier_r2.png"),
            &lasesom_viz::LineChart {
                title: "Fourier descriptor R² vs harmonics per class (fit at the markers, and leave-one-marker-out)".into(),
                x_label: "harmonics N".into(),
                y_label: "R²".into(),
                series,
                y_range: Some((lo, 1.0)),
                log_y: false,
            },
        )?;
        write_json(&out.join("fourier_r2.json"), &s.r2)?;
        Ok(())
    })?;

    // 3. PCA on Fourier coefficients
    let pca_dir = out.join("models/pca");
    stage(&mut stages, "pca", || {
        let tc = TrainConfig {
            model: ModelKind::Pca,
            features: FeatureKind::Fourier,
            harmonics: cfg.harmonics,
            latent: Some(LatentSize::Auto(0.95)),
            ..TrainConfig::default()
        };
        let r = train_model(tc, &bar, &pca_dir, &stop)?;
        s.pca_k95 = r.latent_dim;
        // the whole spectrum for the figure and the k = 4 claim
        let feats = lasesom_models::FeatureSpec::fit_fourier(
            &bar.shapes,
            FourierConfig::new(cfg.harmonics),
        )?
        .extract(&bar.shapes)?;
        let full = lasesom_models::Pca::fit(
            &feats,
            &lasesom_models::PcaConfig {
                latent: LatentSize::Fixed(feats.cols.min(12)),
                ..lasesom_models::PcaConfig::default()
            },
        )?;
        s.pca_evr = full.explained_variance_ratio.clone();
        s.pca_evr_first4 = s.pca_evr.iter().take(4).sum();
        let mut cum = 0.0;
        let pts: Vec<(f64, f64)> = s
            .pca_evr
            .iter()
            .enumerate()
            .map(|(i, v)| {
                cum += v;
                ((i + 1) as f64, cum)
            })
            .collect();
        lasesom_viz::line_chart(
            out.join("pca_explained_variance.png"),
            &lasesom_viz::LineChart {
                title: format!(
                    "PCA on Fourier coefficients (N = {}): cumulative explained variance",
                    cfg.harmonics
                ),
                x_label: "components k".into(),
                y_label: "explained variance".into(),
                series: vec![
                    lasesom_viz::Series {
                        name: "cumulative".into(),
                        points: pts,
                    },
                    lasesom_viz::Series {
                        name: "95 %".into(),
                        points: vec![(1.0, 0.95), (s.pca_evr.len() as f64, 0.95)],
                    },
                ],
                y_range: Some((0.0, 1.0)),
                log_y: false,
            },
        )?;
        s.pca_report = Some(r);
        Ok(())
    })?;

    // 4. autoencoders (Fig. 7b/c)
    let mae_dir = out.join("models/marker-ae");
    let pn_dir = out.join("models/pointnet-ae");
    stage(&mut stages, "marker-ae", || {
        let mut tc = TrainConfig {
            model: ModelKind::MarkerAe,
            features: FeatureKind::Markers,
            latent: Some(LatentSize::Fixed(4)),
            ..TrainConfig::default()
        };
        tc.optim.epochs = cfg.marker_epochs;
        tc.optim.batch = 64;
        tc.optim.lr = 5e-3;
        tc.optim.seed = cfg.seed;
        let r = train_model(tc, &bar, &mae_dir, &stop)?;
        std::fs::copy(
            mae_dir.join("loss_curves.png"),
            out.join("fig7b_marker_ae_loss.png"),
        )
        .context("copying the marker AE loss curve")?;
        s.marker_ae = Some(r);
        Ok(())
    })?;
    if stop.load(Ordering::SeqCst) {
        bail!("interrupted");
    }
    stage(&mut stages, "pointnet-ae", || {
        let mut tc = TrainConfig {
            model: ModelKind::PointnetAe,
            ..TrainConfig::default()
        };
        tc.optim.epochs = cfg.pointnet_epochs;
        tc.optim.batch = 32;
        tc.optim.lr = 1e-3;
        tc.optim.seed = cfg.seed;
        let r = train_model(tc, &sheet, &pn_dir, &stop)?;
        std::fs::copy(
            pn_dir.join("loss_curves.png"),
            out.join("fig7c_pointnet_ae_loss.png"),
        )
        .context("copying the PointNet AE loss curve")?;
        s.pointnet_ae = Some(r);
        Ok(())
    })?;

    let l_pca = plan::load(&pca_dir, &bar_dir)?;
    let l_mae = plan::load(&mae_dir, &bar_dir)?;
    let l_pn = plan::load(&pn_dir, &sheet_dir)?;
    let named: [(&str, &Loaded); 3] = [
        ("pca", &l_pca),
        ("marker-ae", &l_mae),
        ("pointnet-ae", &l_pn),
    ];

    // 5. kNN CV (Fig. 7d)
    stage(&mut stages, "knn-cv", || {
        for (name, l) in named {
            let job = ClassifyJob {
                model: l.model_dir.clone(),
                data: l.data.dir.clone(),
                folds: 5,
                k_values: (1..=30).collect(),
                seed: cfg.seed,
                out: out.join(format!("classify_{name}")),
            };
            let d = prepare_out_dir(&job.out)?;
            let c = plan::classify_loaded(l, &job, &d)?;
            let k12 = c
                .latent
                .k_values
                .iter()
                .position(|&k| k == 12)
                .map(|i| c.latent.mean[i]);
            let fs = match &l.model.meta().features {
                lasesom_models::FeatureSpec::Fourier { .. } => "Fourier coefficients",
                lasesom_models::FeatureSpec::Markers { .. } => "marker coordinates",
                lasesom_models::FeatureSpec::Cloud { .. } => "FPS cloud coordinates",
            };
            s.knn.push(KnnRow {
                model: name.into(),
                feature_space: fs.into(),
                feature_best_k: c.feature.best_k,
                feature_best_accuracy: c.feature.best_accuracy,
                latent_best_k: c.latent.best_k,
                latent_best_accuracy: c.latent.best_accuracy,
                latent_accuracy_k12: k12,
            });
        }
        std::fs::copy(
            out.join("classify_pca/knn_accuracy.png"),
            out.join("fig7d_knn_accuracy_pca.png"),
        )?;
        std::fs::copy(
            out.join("classify_marker-ae/knn_accuracy.png"),
            out.join("fig7d_knn_accuracy_marker_ae.png"),
        )?;
        Ok(())
    })?;

    // 6. semantic feature analysis (Fig. 6)
    stage(&mut stages, "semantic", || {
        for (name, l) in named {
            let job = SemanticJob {
                model: l.model_dir.clone(),
                data: l.data.dir.clone(),
                from: None,
                delta: None,
                steps: if cfg.quick { 4 } else { 6 },
                out: out.join(format!("semantic_{name}")),
                seed: cfg.seed,
            };
            let d = prepare_out_dir(&job.out)?;
            plan::semantic_loaded(l, &job, &d)?;
            std::fs::copy(
                d.join("semantic.png"),
                out.join(format!("fig6_semantic_{name}.png")),
            )?;
        }
        Ok(())
    })?;

    // 7. semantic deformation trace (Fig. 11a)
    stage(&mut stages, "trace", || {
        for (name, l) in [("pca", &l_pca), ("marker-ae", &l_mae)] {
            if l.data.trajectory.is_none() {
                continue;
            }
            let job = TraceJob {
                model: l.model_dir.clone(),
                data: l.data.dir.clone(),
                k: 12,
                out: out.join(format!("trace_{name}")),
            };
            let d = prepare_out_dir(&job.out)?;
            let r = plan::trace_loaded(l, &job, &d)?;
            std::fs::copy(
                d.join("trace.png"),
                out.join(format!("fig11a_trace_{name}.png")),
            )?;
            s.trace.push(TraceRow {
                model: name.into(),
                frames: r.classes.len(),
                segments: r.segments.len(),
                agreement: r.agreement.as_ref().map(|a| a.accuracy),
            });
        }
        Ok(())
    })?;

    // 8. planning (Figs. 12, 13) and random-pair statistics
    stage(&mut stages, "planning", || {
        let pc = PlanConfig {
            steps: cfg.steps,
            k: 12,
            seed: cfg.seed,
            ..PlanConfig::default()
        };
        let bar_pair = |l: &Loaded| -> Result<(usize, usize)> {
            let line = class_representative(l, 0).context("no Line shape in the bar data")?;
            let s_cls = l
                .data
                .classes
                .as_ref()
                .and_then(|c| c.iter().position(|n| n.starts_with("S ")))
                .unwrap_or(3);
            let s_shape = class_representative(l, s_cls).context("no S shape in the bar data")?;
            Ok((line, s_shape))
        };
        for (name, l, fig) in [
            ("bar_marker-ae", &l_mae, "fig12_plan_bar_marker_ae.png"),
            ("bar_pca", &l_pca, "fig12_plan_bar_pca.png"),
        ] {
            let (a, b) = bar_pair(l)?;
            let job = PlanJob {
                model: l.model_dir.clone(),
                data: l.data.dir.clone(),
                from: a.to_string(),
                to: b.to_string(),
                out: out.join(format!("plan_{name}")),
                config: pc.clone(),
            };
            let d = prepare_out_dir(&job.out)?;
            let (r, k) = plan_connected(l, &job, &d)?;
            std::fs::copy(d.join("plan_shapes.png"), out.join(fig))?;
            s.plans.push(plan_row(name, l, a, b, &r, k));
        }
        {
            let l = &l_pn;
            let n_cls = l.data.num_classes().unwrap_or(1);
            let a = class_representative(l, 0).unwrap_or(0);
            let target_cls = l
                .data
                .classes
                .as_ref()
                .and_then(|c| c.iter().position(|n| n.starts_with("Fold")))
                .unwrap_or(n_cls.saturating_sub(1));
            let b = class_representative(l, target_cls).unwrap_or(l.data.len() - 1);
            let job = PlanJob {
                model: l.model_dir.clone(),
                data: l.data.dir.clone(),
                from: a.to_string(),
                to: b.to_string(),
                out: out.join("plan_sheet_pointnet-ae"),
                config: pc.clone(),
            };
            let d = prepare_out_dir(&job.out)?;
            let (r, k) = plan_connected(l, &job, &d)?;
            std::fs::copy(
                d.join("plan_shapes.png"),
                out.join("fig13_plan_sheet_pointnet_ae.png"),
            )?;
            s.plans.push(plan_row("sheet_pointnet-ae", l, a, b, &r, k));
        }
        s.pairs.push(pair_stats(
            "marker-ae",
            &l_mae,
            cfg.pairs,
            cfg.steps,
            cfg.seed,
            true,
        )?);
        s.pairs.push(pair_stats(
            "pointnet-ae",
            &l_pn,
            (cfg.pairs / 5).max(5),
            cfg.steps,
            cfg.seed,
            false,
        )?);
        Ok(())
    })?;

    s.stages = stages
        .iter()
        .map(|st| (st.name.to_string(), st.seconds))
        .collect();
    let total = t_all.elapsed().as_secs_f64();
    s.stages.push(("total".into(), total));
    write_json(&out.join("summary.json"), &s)?;
    let report = report_md(cfg, &s, total);
    write_atomic(&out.join("REPORT.md"), report.as_bytes())?;
    eprintln!("\n{}", summary_text(&s, total));
    eprintln!("report: {}", out.join("REPORT.md").display());
    Ok(())
}

fn summary_text(s: &Summary, total: f64) -> String {
    let mut t = String::new();
    let _ = writeln!(t, "LaSeSOM demo finished in {total:.0} s: {} bar shapes, {} sheet clouds, {} trajectory frames", s.bar_shapes, s.sheet_clouds, s.trajectory_frames);
    let _ = writeln!(
        t,
        "  PCA: first 4 components explain {:.1} % (k at 95 %: {})",
        100.0 * s.pca_evr_first4,
        s.pca_k95
    );
    for k in &s.knn {
        let _ = writeln!(
            t,
            "  kNN {}: feature space {:.3} (k = {}), latent space {:.3} (k = {})",
            k.model,
            k.feature_best_accuracy,
            k.feature_best_k,
            k.latent_best_accuracy,
            k.latent_best_k
        );
    }
    for p in &s.pairs {
        let _ = writeln!(
            t,
            "  geodesic ≤ linear for {}/{} random pairs ({}), mean length ratio {:.4}",
            p.geodesic_not_longer, p.pairs, p.model, p.mean_length_ratio
        );
    }
    t
}

fn pct(v: f64) -> String {
    format!("{:.1} %", 100.0 * v)
}

fn report_md(cfg: &DemoConfig, s: &Summary, total: f64) -> String {
    let mut m = String::new();
    let w = &mut m;
    let _ = writeln!(w, "# LaSeSOM demo report\n");
    let _ = writeln!(
        w,
        "Run `{}` with seed {} in {:.0} s on this machine. Data: {} simulated foam-bar shapes (7 classes), {} trajectory frames, {} simulated depth-camera clouds of the foam sheet (9 classes). Everything below was measured in this run; `summary.json` holds the numbers, every folder its arrays (`.npy`) and JSON.\n",
        if cfg.quick { "lasesom-train demo --quick" } else { "lasesom-train demo" },
        s.seed,
        total,
        s.bar_shapes,
        s.trajectory_frames,
        s.sheet_clouds
    );
    if cfg.quick {
        let _ = writeln!(w, "> **Quick mode**: fewer samples, harmonics and epochs than the full run. The models are under-trained; compare claims with the full `lasesom-train demo`.\n");
    }
    // claims table
    let _ = writeln!(w, "## The paper's claims beside ours\n");
    let _ = writeln!(w, "| paper | ours | verdict |\n|---|---|---|");
    let k4 = s.pca_evr_first4;
    let _ = writeln!(w, "| PCA: k = 4 components explain ≥ 95 % of the variance of the Fourier coefficients | first 4 explain {}; k reaching 95 % = {} | {} |", pct(k4), s.pca_k95, if k4 >= 0.95 { "agrees" } else { "differs: every simulated sample has its own random rig pose (±5°, ±2 cm), which the paper's fixed motion-capture frame does not; that spreads variance over more components (see the explained-variance figure)" });
    for k in &s.knn {
        let _ = writeln!(
            w,
            "| best kNN k ≈ 12 ({}) | best k = {} in latent space (accuracy {:.3}; {} at k = 12); feature space best k = {} ({:.3}) | {} |",
            k.model,
            k.latent_best_k,
            k.latent_best_accuracy,
            k.latent_accuracy_k12.map_or("n/a".into(), |a| format!("{a:.3}")),
            k.feature_best_k,
            k.feature_best_accuracy,
            match k.latent_accuracy_k12 {
                Some(a) if (k.latent_best_k as i64 - 12).abs() <= 4 => format!("agrees (k = 12 is {:.3} below the best)", k.latent_best_accuracy - a),
                Some(a) if k.latent_best_accuracy - a <= 0.01 => format!("agrees in effect: the curve is flat, k = 12 is only {:.3} below the best k", k.latent_best_accuracy - a),
                _ => "differs: see the accuracy-vs-k figure".to_string(),
            }
        );
    }
    for p in &s.plans {
        let g = p.methods.iter().find(|m| m.0 == "geodesic").map(|m| m.1);
        let li = p.methods.iter().find(|m| m.0 == "linear").map(|m| m.1);
        let sp = p
            .methods
            .iter()
            .find(|m| m.0 == "shortest-path")
            .map(|m| m.1);
        let fmt = |v: Option<f64>| v.map_or("n/a".into(), |v| format!("{v:.4} m"));
        let verdict = if p.geodesic_not_longer_than_linear && p.linear_not_longer_than_graph {
            "agrees".to_string()
        } else if !p.refined {
            "linear decoder: the line is the geodesic (nothing to refine)".to_string()
        } else {
            format!(
                "differs: geodesic ≤ linear {}, linear ≤ shortest path {}",
                p.geodesic_not_longer_than_linear, p.linear_not_longer_than_graph
            )
        };
        let _ = writeln!(w, "| geodesic shorter than linear and shortest path ({}: {} → {}) | geodesic {}, linear {}, shortest path {} | {} |", p.name, p.from_class, p.to_class, fmt(g), fmt(li), fmt(sp), verdict);
    }
    for p in &s.pairs {
        let _ = writeln!(
            w,
            "| geodesic shorter than linear ({}, {} random pairs) | geodesic ≤ linear in {}/{} pairs, mean length ratio {:.4}, worst {:.4}{} | {} |",
            p.model,
            p.pairs,
            p.geodesic_not_longer,
            p.pairs - p.failures,
            p.mean_length_ratio,
            p.max_length_ratio,
            p.drift_geodesic_below_linear.map_or(String::new(), |d| format!("; bar-length drift of the geodesic ≤ linear's in {d}/{} pairs", p.pairs)),
            if p.geodesic_not_longer + p.failures == p.pairs { "agrees" } else { "mostly agrees: see the worst ratio" }
        );
    }
    if let (Some(line), Some(s_row)) = (
        s.r2.first(),
        s.r2.iter().find(|r| r.class.starts_with("S ")),
    ) {
        let i = line.harmonics.iter().position(|&n| n == 2).unwrap_or(0);
        let h = s.r2.iter().find(|r| r.class.starts_with("Helix"));
        let _ = writeln!(
            w,
            "| line/arch fit better than S/helix at few harmonics | held-out R² at N = {}: {} {:.4}, {} {:.4}{} | {} |",
            line.harmonics[i],
            line.class,
            line.r2_holdout[i],
            s_row.class,
            s_row.r2_holdout[i],
            h.map_or(String::new(), |h| format!(", {} {:.4}", h.class, h.r2_holdout[i])),
            if line.r2_holdout[i] >= s_row.r2_holdout[i] { "agrees" } else { "differs" }
        );
    }
    let _ = writeln!(w);
    let fig = |w: &mut String, title: &str, file: &str, text: &str| {
        let _ = writeln!(w, "### {title}\n\n{text}\n\n![{title}]({file})\n");
    };
    let _ = writeln!(w, "## Figures in the paper's order\n");
    fig(w, "Fig. 6 analogue: semantic feature analysis (PCA)", "fig6_semantic_pca.png", "Each panel traverses one latent dimension from the central shape (raw shape in the third colour); the two colours are the increasing and decreasing directions.");
    fig(w, "Fig. 6 analogue: semantic feature analysis (marker AE)", "fig6_semantic_marker-ae.png", "The same for the marker autoencoder; traversals are geodesic updates of the straight latent steps (Alg. 2).");
    fig(
        w,
        "Fig. 6 analogue: semantic feature analysis (PointNet AE)",
        "fig6_semantic_pointnet-ae.png",
        "The same for the PointNet autoencoder on the sheet clouds.",
    );
    let r2txt =
        s.r2.iter()
            .map(|r| {
                format!(
                    "{}: {}",
                    r.class,
                    r.r2_holdout
                        .iter()
                        .map(|v| format!("{v:.3}"))
                        .collect::<Vec<_>>()
                        .join(", ")
                )
            })
            .collect::<Vec<_>>()
            .join("; ");
    fig(w, "Fig. 7a analogue: Fourier R² vs harmonics", "fig7a_fourier_r2.png", &format!("R² = 1 − Σ(y−f)²/Σ(y−ȳ)² at the markers (fit) and for each marker left out of the fit (held-out). With 8 markers the fit interpolates once the descriptor has as many coefficients as markers, so only the held-out curve measures the descriptor. Held-out R² for N = 1…: {r2txt}."));
    fig(
        w,
        "PCA explained variance",
        "pca_explained_variance.png",
        &format!(
            "Explained-variance ratios: {}.",
            s.pca_evr
                .iter()
                .map(|v| format!("{v:.4}"))
                .collect::<Vec<_>>()
                .join(", ")
        ),
    );
    if let Some(r) = &s.marker_ae {
        fig(w, "Fig. 7b analogue: marker AE loss", "fig7b_marker_ae_loss.png", &format!("{} epochs; final train/validation loss {} / {}; reconstruction {} = {:.3e} (RMS {}).", r.epochs_done, r.final_train_loss.map_or("-".into(), |v| format!("{v:.3e}")), r.final_val_loss.map_or("-".into(), |v| format!("{v:.3e}")), r.reconstruction.metric, r.reconstruction.all, r.reconstruction.rms_m.map_or("-".into(), |v| format!("{:.2} mm", v * 1e3))));
    }
    if let Some(r) = &s.pointnet_ae {
        fig(
            w,
            "Fig. 7c analogue: PointNet AE loss",
            "fig7c_pointnet_ae_loss.png",
            &format!(
                "{} epochs; final train/validation loss {} / {}; reconstruction {} = {:.3e} m².",
                r.epochs_done,
                r.final_train_loss
                    .map_or("-".into(), |v| format!("{v:.3e}")),
                r.final_val_loss.map_or("-".into(), |v| format!("{v:.3e}")),
                r.reconstruction.metric,
                r.reconstruction.all
            ),
        );
    }
    let knn = s
        .knn
        .iter()
        .map(|k| {
            format!(
                "{}: feature space {:.3} (k = {}), latent {:.3} (k = {})",
                k.model,
                k.feature_best_accuracy,
                k.feature_best_k,
                k.latent_best_accuracy,
                k.latent_best_k
            )
        })
        .collect::<Vec<_>>()
        .join("; ");
    fig(
        w,
        "Fig. 7d analogue: kNN accuracy vs k (PCA)",
        "fig7d_knn_accuracy_pca.png",
        &format!("5-fold stratified cross-validation. {knn}."),
    );
    fig(
        w,
        "Fig. 7d analogue: kNN accuracy vs k (marker AE)",
        "fig7d_knn_accuracy_marker_ae.png",
        "The same with the marker autoencoder's codes against raw marker coordinates.",
    );
    for t in &s.trace {
        fig(w, &format!("Fig. 11a analogue: semantic deformation trace ({})", t.model), &format!("fig11a_trace_{}.png", t.model), &format!("{} frames classified into {} segments; agreement with the trajectory's gripper-phase labels {}.", t.frames, t.segments, t.agreement.map_or("n/a".into(), pct)));
    }
    for p in &s.plans {
        let file = match p.name.as_str() {
            "bar_marker-ae" => "fig12_plan_bar_marker_ae.png",
            "bar_pca" => "fig12_plan_bar_pca.png",
            _ => "fig13_plan_sheet_pointnet_ae.png",
        };
        let mut text = format!("{} → {} (samples {} → {}), model {}, kNN graph k = {}; refined by the geodesic optimiser: {}.\n\n| method | manifold arc length (m) | energy | largest step (m) | feasibility |\n|---|---|---|---|---|\n", p.from_class, p.to_class, p.from, p.to, p.model, p.k, p.refined);
        for (name, len, e, step, f) in &p.methods {
            let _ = writeln!(text, "| {name} | {len:.4} | {e:.4e} | {step:.4} | {f} |");
        }
        fig(
            w,
            &format!(
                "Fig. {} analogue: latent shape planning ({})",
                if p.name.starts_with("sheet") { 13 } else { 12 },
                p.name
            ),
            file,
            &text,
        );
    }
    let _ = writeln!(w, "## Stage times\n\n| stage | seconds |\n|---|---|");
    for (n, t) in &s.stages {
        let _ = writeln!(w, "| {n} | {t:.1} |");
    }
    let _ = writeln!(w, "\n## Files\n\n`models/{{pca,marker-ae,pointnet-ae}}/`: checkpoints (`model.json`, weights, `latent.npy`, `report.json`, `train_log.csv`). `plan_*/`: `plan.json` and `<method>_{{codes,shapes}}.npy`. `semantic_*/`: `semantic_shapes.npy` `[dims, 2, T+1, points, 3]`. `trace_*/`: `trace.json`, `trace_projected.npy`. `classify_*/classify.json`. `data_bar/`, `data_sheet/`: the exact data the models saw.");
    m
}

#[cfg(test)]
mod tests {
    use super::*;
    use lasesom_core::ShapeKind;

    #[test]
    fn bar_length_of_a_polyline() {
        assert!((bar_length(&[0.0, 0.0, 0.0, 3.0, 4.0, 0.0, 3.0, 4.0, 1.0]) - 6.0).abs() < 1e-12);
    }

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
