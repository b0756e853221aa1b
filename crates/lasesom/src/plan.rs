//! `lasesom-plan` subcommands: `plan` (Algorithm 3), `semantic` (Algorithm 2),
//! `trace` (semantic deformation trace); `classify` (kNN cross-validation) lives in
//! [`crate::classify`].
//!
//! Every command loads a `lasesom-train` checkpoint and a data set, checks that they
//! fit together, encodes the data set, calls `lasesom-planning`, and writes `.npy`
//! arrays, a JSON report (with the seed and the config) and figures.

use crate::error::bail;
use crate::error::{Context, Result};
pub use crate::inputs::{InputCheck, InputOptions};
use crate::output::{with_out_dir, write_json};
use lasesom_core::{Decoder, Mat, Shape, ShapeKind};
use lasesom_data::{npy, Dataset};
use lasesom_features::Pose;
use lasesom_models::LatentModel;
use lasesom_planning::{
    plan as plan_paths, semantic_trace, semantic_traversal, EdgeKind, Endpoint, PlanConfig,
    PlanReport, Refine, SemanticConfig, SemanticTraversal, SpaceComparison, TraceReport,
};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// A checkpoint with the data set it is used on, and the data set's codes.
pub struct Loaded {
    /// The model.
    pub model: LatentModel,
    /// Its checkpoint folder.
    pub model_dir: PathBuf,
    /// The data set.
    pub data: Dataset,
    /// Codes of every data-set shape (`p × k`).
    pub codes: Mat,
    /// Missing-marker policy and the model's range / code guards.
    pub guard: crate::inputs::InputGuard,
    /// What the missing-marker policy did to the data set.
    pub missing: crate::missing::MissingReport,
}

/// Loads a checkpoint and a data set and encodes the data set.
///
/// # Errors
/// Unreadable checkpoint or data set, or a data set the model cannot handle (other
/// shape kind, other number of markers, clouds smaller than the FPS size).
pub fn load(model_dir: &Path, data_dir: &Path) -> Result<Loaded> {
    load_with(model_dir, data_dir, &InputOptions::default())
}

/// [`load`] with input options: the data set is loaded under the missing-marker
/// policy and every shape is checked against the model's training range.
///
/// # Errors
/// As [`load`], plus missing markers under `error`, and shapes out of range.
pub fn load_with(model_dir: &Path, data_dir: &Path, opts: &InputOptions) -> Result<Loaded> {
    let model = LatentModel::load(model_dir)
        .with_context(|| format!("cannot load model checkpoint {}", model_dir.display()))?;
    let mut guard = crate::inputs::InputGuard::new(&model, opts.missing)
        .with_context(|| format!("cannot load model checkpoint {}", model_dir.display()))?;
    let (data, missing) = crate::missing::load_dataset(data_dir, opts.missing, guard.fill())?;
    crate::train::report_missing(&missing);
    let points = data.shapes.iter().map(Vec::len).min().unwrap_or(0);
    model.check_compatible(data.kind, points).with_context(|| {
        format!(
            "model {} does not fit data set {}",
            model_dir.display(),
            data_dir.display()
        )
    })?;
    guard.check_dataset(&data)?;
    guard.set_references(&data.shapes);
    let codes = model
        .encode_shapes(&data.shapes)
        .with_context(|| format!("encoding data set {}", data_dir.display()))?;
    Ok(Loaded {
        model,
        model_dir: model_dir.to_path_buf(),
        data,
        codes,
        guard,
        missing,
    })
}

/// The default data set of a model: the bundled bar set for marker models, the
/// bundled sheet set for cloud models.
pub fn default_data_for(model_dir: &Path) -> Result<PathBuf> {
    let model = LatentModel::load(model_dir)
        .with_context(|| format!("cannot load model checkpoint {}", model_dir.display()))?;
    Ok(crate::data_dir_default().join(match model.shape_kind() {
        ShapeKind::Markers => "bar",
        ShapeKind::Cloud => "sheet",
    }))
}

/// Parses a start/target: a data-set index, or a shape file (`.npy` of `q × 3`
/// markers or `n × 3` cloud points, or a `.ply` cloud) that is encoded.
///
/// # Errors
/// Index out of range, unreadable file, or a shape the model cannot encode.
pub fn endpoint(spec: &str, which: &str, l: &Loaded) -> Result<Endpoint> {
    endpoint_checked(spec, which, l).map(|(e, _)| e)
}

/// [`endpoint`], also returning what the input guards found for a shape file
/// (missing markers filled, extent, far-off code; a far-off code is warned
/// about on stderr).
///
/// # Errors
/// As [`endpoint`]; a shape out of the model's range (units message); missing
/// markers unless `--missing fill`.
pub fn endpoint_checked(
    spec: &str,
    which: &str,
    l: &Loaded,
) -> Result<(Endpoint, Option<InputCheck>)> {
    if let Ok(i) = spec.parse::<usize>() {
        if i >= l.data.len() {
            bail!(
                "--{which} {i}: index out of range, data set {} has {} shapes (0..{})",
                l.data.dir.display(),
                l.data.len(),
                l.data.len().saturating_sub(1)
            );
        }
        return Ok((Endpoint::Index(i), None));
    }
    let path = Path::new(spec);
    if !path.exists() {
        bail!("--{which} {spec}: neither a data-set index nor an existing shape file");
    }
    let shape = read_shape_file(path)?;
    l.model
        .check_compatible(l.data.kind, shape.len())
        .with_context(|| format!("--{which} {}: shape does not fit the model", path.display()))?;
    let (shape, filled_markers) = l
        .guard
        .prepare_shape(shape, path)
        .with_context(|| format!("--{which} {spec}"))?;
    let (extent_measure, extent) = l.guard.extent(&shape);
    let z = l
        .model
        .encode_shapes(&[shape])
        .with_context(|| format!("encoding {}", path.display()))?;
    let code = l
        .guard
        .check_code(z.row(0), &format!("--{which} {}", path.display()));
    let check = InputCheck {
        input: which.to_string(),
        file: spec.to_string(),
        extent_measure,
        extent,
        filled_markers,
        code,
    };
    Ok((Endpoint::Code(z.row(0).to_vec()), Some(check)))
}

/// The world pose of a start/target given as in [`endpoint`] (the identity for a
/// model without pose normalisation).
///
/// # Errors
/// As [`endpoint`].
pub fn endpoint_pose(spec: &str, l: &Loaded) -> Result<Pose> {
    let shape = match spec.parse::<usize>() {
        Ok(i) if i < l.data.len() => l.data.shapes[i].clone(),
        _ => {
            // the same missing-marker fill as the encoded endpoint, so the pose
            // is that of the shape that was planned
            let path = Path::new(spec);
            let (shape, _) = l
                .guard
                .prepare_shape(read_shape_file(path)?, path)
                .with_context(|| format!("the pose of {spec}"))?;
            shape
        }
    };
    let (_, poses) = l
        .model
        .canonical_shapes(&[shape])
        .with_context(|| format!("the pose of {spec}"))?;
    Ok(poses[0])
}

/// Where planned shapes are placed: the start and target poses, interpolated
/// along each path (recorded in `plan.json`).
#[derive(Clone, Debug, Serialize)]
pub struct Placement {
    /// Frame of `*_shapes.npy`: always the world (the data's frame).
    pub frame: &'static str,
    /// Frame of the decoder's output (the model frame).
    pub model_frame: String,
    /// World pose of the start shape (`x_world = R x_model + t`).
    pub start: Pose,
    /// World pose of the target shape.
    pub target: Pose,
    /// How the poses in between are found.
    pub interpolation: &'static str,
}

impl Placement {
    /// Puts the decoded rows of a path (model frame) into the world: row `j` of `n`
    /// gets the pose `j / (n − 1)` of the way from start to target.
    ///
    /// # Shapes
    /// `decoded` is `n × 3q`; so is the result.
    pub fn place(&self, decoded: &Mat) -> Mat {
        let mut out = decoded.clone();
        let last = decoded.rows.saturating_sub(1).max(1) as f64;
        for j in 0..out.rows {
            let pose = self.start.interpolate(&self.target, j as f64 / last);
            pose.apply_flat(out.row_mut(j));
        }
        out
    }
}

/// The placement of a plan from `from` to `to`.
///
/// # Errors
/// As [`endpoint`].
pub fn placement(from: &str, to: &str, l: &Loaded) -> Result<Placement> {
    Ok(Placement {
        frame: "world",
        model_frame: l.model.frame(),
        start: endpoint_pose(from, l)?,
        target: endpoint_pose(to, l)?,
        interpolation: "translation linear, rotation slerp, by step index along each path",
    })
}

/// Reads one shape: `.npy` (n, 3) float (NaN = a missing marker), `.ply` or `.pcd`.
///
/// # Errors
/// A message naming the file and the problem.
pub fn read_shape_file(path: &Path) -> Result<Shape> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    match ext.as_str() {
        "ply" => Ok(lasesom_data::ply::read_ply(path)?),
        "pcd" => Ok(lasesom_data::pcd::read_pcd(path)?),
        "npy" => {
            let a = npy::read_f64_with_missing(path)?;
            let n = match a.shape.as_slice() {
                [n, 3] => *n,
                [1, n, 3] => *n,
                s => bail!(
                    "{}: expected a (points, 3) array, got shape {s:?}",
                    path.display()
                ),
            };
            if n == 0 {
                bail!("{}: the shape has no points", path.display());
            }
            Ok(a.data.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect())
        }
        _ => bail!(
            "{}: unknown shape file type (expected .npy, .ply or .pcd)",
            path.display()
        ),
    }
}

/// Reads shapes from one file: `.npy` of `(q, 3)` (one shape) or `(p, q, 3)`
/// (NaN = a missing marker), or one `.ply` / `.pcd` cloud.
///
/// # Errors
/// A message naming the file and the problem.
pub fn read_shapes_file(path: &Path) -> Result<Vec<Shape>> {
    let is_npy = path
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("npy"));
    if !is_npy {
        return Ok(vec![read_shape_file(path)?]);
    }
    let a = npy::read_f64_with_missing(path)?;
    let (p, q) = match a.shape.as_slice() {
        [q, 3] => (1, *q),
        [p, q, 3] => (*p, *q),
        s => bail!(
            "{}: expected a (points, 3) or (shapes, points, 3) array, got shape {s:?}",
            path.display()
        ),
    };
    if p == 0 || q == 0 {
        bail!(
            "{}: no shapes or no points (shape {:?})",
            path.display(),
            a.shape
        );
    }
    Ok(a.data
        .chunks_exact(3 * q)
        .map(|s| s.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect())
        .collect())
}

fn code_of(l: &Loaded, e: &Endpoint) -> Vec<f64> {
    match e {
        Endpoint::Index(i) => l.codes.row(*i).to_vec(),
        Endpoint::Code(c) => c.clone(),
    }
}

/// Writes an `n × (points·3)` matrix of decoded shapes as `(n, points, 3)`.
///
/// # Errors
/// When the file cannot be written.
pub fn write_shapes_npy(path: &Path, decoded: &Mat) -> Result<()> {
    npy::write_f64(path, &[decoded.rows, decoded.cols / 3, 3], &decoded.data)?;
    Ok(())
}

/// Writes a matrix as a 2-D `.npy`.
///
/// # Errors
/// When the file cannot be written.
pub fn write_mat_npy(path: &Path, m: &Mat) -> Result<()> {
    npy::write_f64(path, &[m.rows, m.cols], &m.data)?;
    Ok(())
}

fn rows_to_shapes(m: &Mat) -> Vec<Shape> {
    (0..m.rows)
        .map(|i| {
            m.row(i)
                .chunks_exact(3)
                .map(|c| [c[0], c[1], c[2]])
                .collect()
        })
        .collect()
}

/// Picks `count` evenly spaced rows (first and last included).
fn pick_rows(m: &Mat, count: usize) -> Vec<Shape> {
    let shapes = rows_to_shapes(m);
    if shapes.len() <= count {
        return shapes;
    }
    (0..count)
        .map(|j| shapes[(j * (shapes.len() - 1)) / (count - 1).max(1)].clone())
        .collect()
}

/// Settings of `lasesom-plan plan`.
#[derive(Clone, Debug, Serialize)]
pub struct PlanJob {
    /// Checkpoint folder.
    pub model: PathBuf,
    /// Data-set folder.
    pub data: PathBuf,
    /// Start: index or shape file.
    pub from: String,
    /// Target: index or shape file.
    pub to: String,
    /// Output folder.
    pub out: PathBuf,
    /// Planning settings.
    pub config: PlanConfig,
}

/// What `plan.json` holds.
#[derive(Serialize)]
struct PlanFile<'a> {
    tool: &'static str,
    version: &'static str,
    model: &'a Path,
    data: &'a Path,
    data_fingerprint: String,
    model_kind: String,
    from: &'a str,
    to: &'a str,
    class_names: Option<&'a [String]>,
    seed: u64,
    /// What the input guards found for shape-file endpoints (far-off codes are flagged).
    input_checks: Vec<InputCheck>,
    /// Any endpoint's code lies beyond every training code.
    far_off_code: bool,
    /// Poses of start and target; `*_shapes.npy` are placed in the world with them.
    placement: &'a Placement,
    /// The report without wall-clock times (those go to `timings.json`), so that
    /// the same inputs and seed give a byte-identical `plan.json`.
    report: serde_json::Value,
}

/// Moves every `elapsed_s` of `v` (the optimiser's seconds of each method) out:
/// returns `{method: seconds}`.
fn take_timings(v: &mut serde_json::Value) -> serde_json::Map<String, serde_json::Value> {
    let mut t = serde_json::Map::new();
    if let Some(ms) = v.get_mut("methods").and_then(|m| m.as_array_mut()) {
        for m in ms {
            let name = m
                .get("method")
                .and_then(|n| n.as_str())
                .unwrap_or("?")
                .to_string();
            if let Some(opt) = m.get_mut("optimiser").and_then(|o| o.as_object_mut()) {
                if let Some(e) = opt.remove("elapsed_s") {
                    t.insert(name, e);
                }
            }
        }
    }
    t
}

/// Runs Algorithm 3 and writes `plan.json`, per-method arrays and figures.
///
/// # Errors
/// Bad inputs (see [`load`], [`endpoint`]), disconnected graph components (with the
/// k that would connect them), or unwritable outputs.
pub fn run_plan(job: &PlanJob) -> Result<PlanReport> {
    run_plan_with(job, &InputOptions::default())
}

/// [`run_plan`] with input options.
///
/// # Errors
/// As [`run_plan`] and [`load_with`].
pub fn run_plan_with(job: &PlanJob, opts: &InputOptions) -> Result<PlanReport> {
    with_out_dir(&job.out, |out| {
        let l = load_with(&job.model, &job.data, opts)?;
        plan_loaded(&l, &job.from, &job.to, &job.config, out, job)
    })
}

/// [`run_plan`] on an already loaded model and data set.
///
/// # Errors
/// As [`run_plan`].
pub fn plan_loaded(
    l: &Loaded,
    from: &str,
    to: &str,
    cfg: &PlanConfig,
    out: &Path,
    job: &PlanJob,
) -> Result<PlanReport> {
    let (start, c1) = endpoint_checked(from, "from", l)?;
    let (target, c2) = endpoint_checked(to, "to", l)?;
    let input_checks: Vec<InputCheck> = c1.into_iter().chain(c2).collect();
    let far_off_code = input_checks
        .iter()
        .any(|c| c.code.as_ref().is_some_and(|c| c.far_off));
    if code_of(l, &start) == code_of(l, &target) {
        bail!("--from {from} and --to {to} encode to the same latent code: nothing to plan");
    }
    let pb = crate::progress::spinner("planning");
    pb.set_message("kNN graph, shortest path, geodesics");
    let report = plan_paths(
        &l.model,
        &l.codes,
        l.data.labels.as_deref(),
        l.data.kind,
        &start,
        &target,
        cfg,
    )
    .context("latent shape planning")?;
    pb.finish_and_clear();
    let place = placement(from, to, l)?;
    let mut world = report.clone();
    for m in &mut world.methods {
        m.decoded = place.place(&m.decoded);
        write_mat_npy(&out.join(format!("{}_codes.npy", m.method)), &m.codes)?;
        write_shapes_npy(&out.join(format!("{}_shapes.npy", m.method)), &m.decoded)?;
    }
    let mut report_json = serde_json::to_value(&report).context("serialising the plan report")?;
    let timings = take_timings(&mut report_json);
    write_json(
        &out.join("timings.json"),
        &serde_json::json!({ "optimiser_seconds": timings }),
    )?;
    write_json(
        &out.join("plan.json"),
        &PlanFile {
            tool: "lasesom-plan plan",
            version: env!("CARGO_PKG_VERSION"),
            model: &job.model,
            data: &job.data,
            data_fingerprint: l.data.fingerprint(),
            model_kind: l.model.kind().to_string(),
            from,
            to,
            class_names: l.data.classes.as_deref(),
            seed: cfg.seed,
            input_checks,
            far_off_code,
            placement: &place,
            report: report_json,
        },
    )?;
    draw_plan(l, &world, out)?;
    Ok(report)
}

fn method_title(name: &str) -> &str {
    match name {
        "shortest-path" => "shortest path (S_high)",
        "linear" => "linear (G_high before refinement)",
        "geodesic" => "geodesic (Alg. 1 from the line)",
        "geodesic-from-graph" => "geodesic from the graph path",
        other => other,
    }
}

fn draw_plan(l: &Loaded, report: &PlanReport, out: &Path) -> Result<()> {
    let rows = report
        .methods
        .iter()
        .map(|m| {
            let f = match &m.feasibility {
                lasesom_planning::Feasibility::Bar(b) => {
                    format!("length change max {:.1} %", 100.0 * b.length_change_max)
                }
                lasesom_planning::Feasibility::Cloud(c) => {
                    format!("extent change max {:.1} %", 100.0 * c.extent_change_max)
                }
            };
            lasesom_viz::ShapeRow {
                label: method_title(&m.method).to_string(),
                subtitle: format!("arc length {:.3} m · {f}", m.manifold_length),
                shapes: pick_rows(&m.decoded, 8),
            }
        })
        .collect();
    let seq = lasesom_viz::ShapeSequences {
        title: format!(
            "Latent shape planning ({}): decoded shape sequences",
            l.model.kind()
        ),
        rows,
        style: lasesom_viz::ShapeStyle {
            center_each: false,
            ..lasesom_viz::ShapeStyle::new(l.data.kind)
        },
    };
    lasesom_viz::shape_sequences(out.join("plan_shapes.png"), &seq)
        .context("drawing plan_shapes.png")?;
    // latent map: data codes (PCA to 2-D when k > 2) with the planned paths
    let pca = lasesom_planning::Pca3::fit(&l.codes).context("projecting codes")?;
    let proj = pca.transform(&l.codes)?;
    let to2 = |m: &Mat| -> Vec<Vec<f64>> { (0..m.rows).map(|i| m.row(i)[..2].to_vec()).collect() };
    let mut paths = Vec::new();
    for m in &report.methods {
        paths.push((m.method.clone(), to2(&pca.transform(&m.codes)?)));
    }
    let map = lasesom_viz::LatentMap {
        title: format!(
            "Planned paths in the latent space ({}; first two principal axes of the codes)",
            l.model.kind()
        ),
        points: to2(&proj),
        labels: l
            .data
            .labels
            .clone()
            .unwrap_or_else(|| vec![0; l.codes.rows]),
        class_names: l
            .data
            .classes
            .clone()
            .unwrap_or_else(|| vec!["shapes".into()]),
        trace: None,
        trace_labels: None,
        paths,
    };
    lasesom_viz::latent_map(out.join("plan_latent.png"), &map)
        .context("drawing plan_latent.png")?;
    Ok(())
}

/// Default planning settings for the command line.
#[allow(clippy::too_many_arguments)]
pub fn plan_config(
    steps: usize,
    k: usize,
    edge: EdgeKind,
    refine: Refine,
    seed: u64,
) -> Result<PlanConfig> {
    if steps < 2 {
        bail!("--steps must be at least 2, got {steps}");
    }
    if k == 0 {
        bail!("--k must be at least 1");
    }
    Ok(PlanConfig {
        steps,
        k,
        edge,
        refine,
        seed,
        ..PlanConfig::default()
    })
}

/// Settings of `lasesom-plan semantic`.
#[derive(Clone, Debug, Serialize)]
pub struct SemanticJob {
    /// Checkpoint folder.
    pub model: PathBuf,
    /// Data-set folder.
    pub data: PathBuf,
    /// The shape to start from: index or file (default: the data set's medoid-like
    /// sample closest to the mean code).
    pub from: Option<String>,
    /// Step δ in latent units; `None`: 2 standard deviations of each dimension over `T` steps.
    pub delta: Option<f64>,
    /// Steps T per direction.
    pub steps: usize,
    /// Output folder.
    pub out: PathBuf,
    /// Seed.
    pub seed: u64,
}

#[derive(Serialize)]
struct SemanticFile<'a> {
    tool: &'static str,
    version: &'static str,
    model: &'a Path,
    data: &'a Path,
    from: String,
    z0: Vec<f64>,
    delta: f64,
    config: &'a SemanticConfig,
    refined: bool,
    info: &'a [lasesom_planning::TraversalInfo],
    shapes_npy_shape: [usize; 4],
    /// Frame of `semantic_shapes.npy` (the model frame).
    frame: String,
}

/// Index of the sample whose code is closest to the mean code.
pub fn central_index(codes: &Mat) -> usize {
    let k = codes.cols;
    let mut mean = vec![0.0; k];
    for i in 0..codes.rows {
        for (m, v) in mean.iter_mut().zip(codes.row(i)) {
            *m += v / codes.rows as f64;
        }
    }
    (0..codes.rows)
        .map(|i| {
            (
                i,
                codes
                    .row(i)
                    .iter()
                    .zip(&mean)
                    .map(|(a, b)| (a - b) * (a - b))
                    .sum::<f64>(),
            )
        })
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map_or(0, |(i, _)| i)
}

/// Default step δ: `T` steps span two standard deviations of the median
/// per-dimension spread of the codes.
pub fn default_delta(codes: &Mat, steps: usize) -> f64 {
    let k = codes.cols;
    let n = codes.rows as f64;
    let mut stds: Vec<f64> = (0..k)
        .map(|j| {
            let m = (0..codes.rows).map(|i| codes.get(i, j)).sum::<f64>() / n;
            ((0..codes.rows)
                .map(|i| (codes.get(i, j) - m).powi(2))
                .sum::<f64>()
                / n)
                .sqrt()
        })
        .collect();
    stds.sort_by(f64::total_cmp);
    let med = stds[k / 2].max(1e-12);
    2.0 * med / steps.max(1) as f64
}

/// Runs Algorithm 2 for every latent dimension; writes `semantic_shapes.npy`
/// `[dims, 2, T, points, 3]` (steps `t = 1..=T`; the start shape `g(z₀)` is not
/// repeated in it), `semantic_codes.npy` `[dims, 2, T, k]`, `semantic.json` and the figure.
///
/// # Errors
/// Bad inputs or unwritable outputs.
pub fn run_semantic(job: &SemanticJob) -> Result<SemanticTraversal> {
    run_semantic_with(job, &InputOptions::default())
}

/// [`run_semantic`] with input options.
///
/// # Errors
/// As [`run_semantic`] and [`load_with`].
pub fn run_semantic_with(job: &SemanticJob, opts: &InputOptions) -> Result<SemanticTraversal> {
    with_out_dir(&job.out, |out| {
        let l = load_with(&job.model, &job.data, opts)?;
        semantic_loaded(&l, job, out)
    })
}

/// [`run_semantic`] on a loaded model.
///
/// # Errors
/// As [`run_semantic`].
pub fn semantic_loaded(l: &Loaded, job: &SemanticJob, out: &Path) -> Result<SemanticTraversal> {
    if job.steps == 0 {
        bail!("--steps must be at least 1");
    }
    let from = job
        .from
        .clone()
        .unwrap_or_else(|| central_index(&l.codes).to_string());
    let z0 = code_of(l, &endpoint(&from, "from", l)?);
    let delta = match job.delta {
        Some(d) if d > 0.0 && d.is_finite() => d,
        Some(d) => bail!("--delta must be positive and finite, got {d}"),
        None => default_delta(&l.codes, job.steps),
    };
    let cfg = SemanticConfig {
        delta,
        steps: job.steps,
        seed: job.seed,
        ..SemanticConfig::default()
    };
    let pb = crate::progress::spinner("semantic");
    pb.set_message(format!(
        "{} dimensions × 2 directions × {} steps",
        l.model.latent_dim(),
        job.steps
    ));
    let t = semantic_traversal(&l.model, &z0, &cfg).context("semantic feature analysis")?;
    pb.finish_and_clear();
    let [d, two, s, dd] = t.shapes_shape();
    npy::write_f64(
        &out.join("semantic_shapes.npy"),
        &[d, two, s, dd / 3, 3],
        &t.shapes,
    )?;
    let cs = t.codes_shape();
    npy::write_f64(&out.join("semantic_codes.npy"), &cs, &t.codes)?;
    write_json(
        &out.join("semantic.json"),
        &SemanticFile {
            tool: "lasesom-plan semantic",
            version: env!("CARGO_PKG_VERSION"),
            model: &job.model,
            data: &job.data,
            from,
            z0: z0.clone(),
            delta,
            config: &cfg,
            refined: t.refined,
            info: &t.info,
            shapes_npy_shape: [d, two, s, dd],
            frame: l.model.frame(),
        },
    )?;
    draw_semantic(l, &t, &out.join("semantic.png"))?;
    Ok(t)
}

/// Draws the Fig. 6 analogue: one panel per latent dimension.
///
/// # Errors
/// When the figure cannot be written.
pub fn draw_semantic(l: &Loaded, t: &SemanticTraversal, path: &Path) -> Result<()> {
    let [d, _, s, dd] = t.shapes_shape();
    let shape_at = |dim: usize, dir: usize, step: usize| -> Shape {
        let off = ((dim * 2 + dir) * s + step) * dd;
        t.shapes[off..off + dd]
            .chunks_exact(3)
            .map(|c| [c[0], c[1], c[2]])
            .collect()
    };
    let raw: Shape = t.raw.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
    let dims: Vec<lasesom_viz::SemanticDim> = (0..d)
        .map(|i| lasesom_viz::SemanticDim {
            label: format!("dim {}", t.dims[i]),
            // step index j holds t = j + 1: every step is drawn
            increasing: (0..s).map(|j| shape_at(i, 0, j)).collect(),
            decreasing: (0..s).map(|j| shape_at(i, 1, j)).collect(),
            raw: raw.clone(),
        })
        .collect();
    let title = format!(
        "Semantic feature analysis ({}, δ = {:.3e}, T = {})",
        l.model.kind(),
        t.delta,
        t.steps
    );
    let style = lasesom_viz::ShapeStyle {
        center_each: false,
        ..lasesom_viz::ShapeStyle::new(l.data.kind)
    };
    lasesom_viz::semantic_grid(path, &title, &dims, style)
        .with_context(|| format!("drawing {}", path.display()))?;
    Ok(())
}

/// Settings of `lasesom-plan trace`.
#[derive(Clone, Debug, Serialize)]
pub struct TraceJob {
    /// Checkpoint folder.
    pub model: PathBuf,
    /// Data-set folder (its `traj_*.npy` are traced).
    pub data: PathBuf,
    /// kNN k.
    pub k: usize,
    /// Output folder.
    pub out: PathBuf,
}

#[derive(Serialize)]
struct TraceFile<'a> {
    tool: &'static str,
    version: &'static str,
    model: &'a Path,
    data: &'a Path,
    k: usize,
    frames: usize,
    class_names: Option<&'a [String]>,
    classes: &'a [usize],
    segments: Vec<SegmentOut>,
    agreement: Option<&'a lasesom_planning::Agreement>,
    explained_variance_ratio_3d: [f64; 3],
    /// Frames whose code lies beyond every training code (far-off-code guard).
    far_off_frames: Vec<usize>,
    /// Frame the traced shapes were encoded in (the model frame).
    frame: String,
}

#[derive(Serialize)]
struct SegmentOut {
    class: usize,
    name: String,
    start: usize,
    len: usize,
}

/// Encodes the data set's trajectory, classifies every frame and projects it to 3-D;
/// writes `trace.json`, `trace_classes.npy`, `trace_projected.npy`,
/// `data_projected.npy` and `trace.png` (Fig. 11a analogue).
///
/// # Errors
/// No trajectory or labels in the data set, bad inputs, unwritable outputs.
pub fn run_trace(job: &TraceJob) -> Result<TraceReport> {
    run_trace_with(job, &InputOptions::default())
}

/// [`run_trace`] with input options (the trajectory is checked like the data set).
///
/// # Errors
/// As [`run_trace`] and [`load_with`].
pub fn run_trace_with(job: &TraceJob, opts: &InputOptions) -> Result<TraceReport> {
    with_out_dir(&job.out, |out| {
        let l = load_with(&job.model, &job.data, opts)?;
        trace_loaded(&l, job, out)
    })
}

/// [`run_trace`] on a loaded model.
///
/// # Errors
/// As [`run_trace`].
pub fn trace_loaded(l: &Loaded, job: &TraceJob, out: &Path) -> Result<TraceReport> {
    let traj = l.data.trajectory.as_ref().with_context(|| {
        format!(
            "data set {} has no trajectory (traj_shapes.npy)",
            l.data.dir.display()
        )
    })?;
    let labels = l.data.labels.as_ref().with_context(|| {
        format!(
            "data set {} has no labels.npy: cannot classify the trace",
            l.data.dir.display()
        )
    })?;
    let z = l
        .model
        .encode_shapes(&traj.shapes)
        .context("encoding the trajectory")?;
    let far_off_frames = l.guard.far_off_rows(
        &z,
        &format!(
            "trajectory {}",
            l.data.dir.join(lasesom_data::files::TRAJ_SHAPES).display()
        ),
    );
    let rep = semantic_trace(&z, &l.codes, labels, job.k, traj.labels.as_deref())
        .context("semantic deformation trace")?;
    let names = l.data.classes.clone();
    let name = |c: usize| {
        names
            .as_ref()
            .and_then(|n| n.get(c).cloned())
            .unwrap_or_else(|| c.to_string())
    };
    npy::write_i64(
        &out.join("trace_classes.npy"),
        &[rep.classes.len()],
        &rep.classes.iter().map(|&c| c as i64).collect::<Vec<_>>(),
    )?;
    write_mat_npy(&out.join("trace_projected.npy"), &rep.projected)?;
    write_mat_npy(&out.join("data_projected.npy"), &rep.data_projected)?;
    write_mat_npy(&out.join("trace_codes.npy"), &z)?;
    write_json(
        &out.join("trace.json"),
        &TraceFile {
            tool: "lasesom-plan trace",
            version: env!("CARGO_PKG_VERSION"),
            model: &job.model,
            data: &job.data,
            k: job.k,
            frames: rep.classes.len(),
            class_names: l.data.classes.as_deref(),
            classes: &rep.classes,
            segments: rep
                .segments
                .iter()
                .map(|s| SegmentOut {
                    class: s.class,
                    name: name(s.class),
                    start: s.start,
                    len: s.len,
                })
                .collect(),
            agreement: rep.agreement.as_ref(),
            explained_variance_ratio_3d: rep.pca.explained_variance_ratio,
            far_off_frames,
            frame: l.model.frame(),
        },
    )?;
    let to2 = |m: &Mat| -> Vec<Vec<f64>> { (0..m.rows).map(|i| m.row(i)[..2].to_vec()).collect() };
    let map = lasesom_viz::LatentMap {
        title: format!(
            "Semantic deformation trace ({}): {} frames over the class regions",
            l.model.kind(),
            rep.classes.len()
        ),
        points: to2(&rep.data_projected),
        labels: labels.clone(),
        class_names: names.clone().unwrap_or_else(|| {
            (0..l.data.num_classes().unwrap_or(1))
                .map(|c| c.to_string())
                .collect()
        }),
        trace: Some(to2(&rep.projected)),
        trace_labels: Some(rep.classes.clone()),
        paths: Vec::new(),
    };
    lasesom_viz::latent_map(out.join("trace.png"), &map).context("drawing trace.png")?;
    Ok(rep)
}

pub use crate::classify::{classify_loaded, run_classify, run_classify_with, ClassifyJob};

/// Accuracy vs k, feature vs latent space.
///
/// # Errors
/// When the figure cannot be written.
pub fn draw_accuracy(
    cmp: &SpaceComparison,
    feature: &str,
    latent: &str,
    path: &Path,
) -> Result<()> {
    let s = |name: &str, r: &lasesom_planning::CvReport| lasesom_viz::Series {
        name: name.into(),
        points: r
            .k_values
            .iter()
            .zip(&r.mean)
            .map(|(&k, &a)| (k as f64, a))
            .collect(),
    };
    let chart = lasesom_viz::LineChart {
        title: "kNN cross-validated accuracy vs k".into(),
        x_label: "k (neighbours)".into(),
        y_label: "accuracy".into(),
        series: vec![s(feature, &cmp.feature), s(latent, &cmp.latent)],
        y_range: None,
        log_y: false,
    };
    lasesom_viz::line_chart(path, &chart).with_context(|| format!("drawing {}", path.display()))?;
    Ok(())
}

/// Parses `--k-values` like `1..30` or `1,3,5,12`.
///
/// # Errors
/// A message naming the bad token.
pub fn parse_k_values(s: &str) -> Result<Vec<usize>> {
    if let Some((a, b)) = s.split_once("..") {
        let a: usize = a
            .trim()
            .parse()
            .with_context(|| format!("--k-values {s}: bad start"))?;
        let b: usize = b
            .trim()
            .trim_start_matches('=')
            .parse()
            .with_context(|| format!("--k-values {s}: bad end"))?;
        if a == 0 || b < a {
            bail!("--k-values {s}: expected 1 <= start <= end");
        }
        return Ok((a..=b).collect());
    }
    s.split(',')
        .map(|t| {
            t.trim()
                .parse::<usize>()
                .with_context(|| format!("--k-values {s}: bad number {t:?}"))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn k_values_parse() {
        assert_eq!(parse_k_values("1..4").unwrap(), vec![1, 2, 3, 4]);
        assert_eq!(parse_k_values("3, 5,12").unwrap(), vec![3, 5, 12]);
        assert!(parse_k_values("4..1").is_err());
        assert!(parse_k_values("a").is_err());
    }

    #[test]
    fn central_index_and_delta() {
        let m = Mat::from_rows(&[vec![0.0, 0.0], vec![1.0, 1.0], vec![2.0, 2.0]]);
        assert_eq!(central_index(&m), 1);
        // std of [0,1,2] is sqrt(2/3); δ = 2·std/T
        let d = default_delta(&m, 4);
        assert!((d - 2.0 * (2.0f64 / 3.0).sqrt() / 4.0).abs() < 1e-12);
    }
}
