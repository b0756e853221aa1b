//! `plan`: Algorithm 3 (shortest graph path, linear interpolation, geodesics
//! from the line and from the graph path), with `--k auto`.

use crate::error::bail;
use crate::error::{Context, Result};
use crate::inputs::{InputCheck, InputOptions};
use crate::load::*;
use crate::output::{with_out_dir, write_json};
use lasesom_core::Mat;
use lasesom_planning::{plan as plan_paths, EdgeKind, PlanConfig, PlanReport, Refine};
use serde::Serialize;
use std::path::{Path, PathBuf};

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
    /// `--k auto`: when `config.k` leaves start and target in different graph
    /// components, plan with the smallest k that connects them
    /// ([`KRaised`] in `plan.json`).
    pub auto_k: bool,
    /// Input options (missing markers).
    pub inputs: InputOptions,
}

/// How k of the kNN graph is chosen (`--k`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum KChoice {
    /// The smallest k ≥ [`AUTO_K_FLOOR`] that connects start and target.
    Auto,
    /// This k, whether or not it connects them.
    Fixed(usize),
}

/// The k that `--k auto` starts from (the paper's best kNN k).
pub const AUTO_K_FLOOR: usize = 12;

impl KChoice {
    /// The k planning starts with.
    pub fn start(self) -> usize {
        match self {
            Self::Auto => AUTO_K_FLOOR,
            Self::Fixed(k) => k,
        }
    }
}

impl std::str::FromStr for KChoice {
    type Err = crate::error::Error;
    fn from_str(s: &str) -> Result<Self> {
        if s == "auto" {
            return Ok(Self::Auto);
        }
        match s.parse::<usize>() {
            Ok(k) if k >= 1 => Ok(Self::Fixed(k)),
            _ => bail!("--k {s}: expected auto or a whole number ≥ 1"),
        }
    }
}

/// A k raised by `--k auto` (recorded in `plan.json` only when it was raised).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct KRaised {
    /// The k planning started with.
    pub requested: usize,
    /// The smallest k that connects start and target, which was used.
    pub used: usize,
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
    /// Present when `--k auto` raised k to connect start and target.
    #[serde(skip_serializing_if = "Option::is_none")]
    k_raised: Option<KRaised>,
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
/// Bad inputs (see [`load`], [`endpoint`]), disconnected graph components
/// under a fixed k (with the k that would connect them), or unwritable outputs.
pub fn run_plan(job: &PlanJob) -> Result<PlanReport> {
    with_out_dir(&job.out, |out| {
        let l = load(&job.model, &job.data, &job.inputs)?;
        Ok(plan_loaded(&l, job, out)?.0)
    })
}

/// [`run_plan`] on an already loaded model and data set; also returns the k
/// that was used (raised under `auto_k` when the graph did not connect).
///
/// # Errors
/// As [`run_plan`].
pub fn plan_loaded(l: &Loaded, job: &PlanJob, out: &Path) -> Result<(PlanReport, usize)> {
    let e = match plan_once(l, job, out, None) {
        Ok(r) => return Ok((r, job.config.k)),
        Err(e) => e,
    };
    let connecting = match e.find::<lasesom_planning::PlanningError>() {
        Some(lasesom_planning::PlanningError::Disconnected {
            connecting_k: Some(k),
            ..
        }) if job.auto_k => *k,
        _ => return Err(e),
    };
    eprintln!(
        "   k = {} leaves start and target disconnected; planning with k = {connecting} (--k auto)",
        job.config.k
    );
    let raised = KRaised {
        requested: job.config.k,
        used: connecting,
    };
    let job = PlanJob {
        config: PlanConfig {
            k: connecting,
            ..job.config.clone()
        },
        ..job.clone()
    };
    Ok((plan_once(l, &job, out, Some(raised))?, connecting))
}

fn plan_once(
    l: &Loaded,
    job: &PlanJob,
    out: &Path,
    k_raised: Option<KRaised>,
) -> Result<PlanReport> {
    let (from, to, cfg) = (job.from.as_str(), job.to.as_str(), &job.config);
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
    let world = write_method_arrays(&report, &place, out)?;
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
            k_raised,
            report: report_json,
        },
    )?;
    draw_plan(l, &world, out)?;
    Ok(report)
}

/// Writes each method's codes and world-frame shapes; returns the report with
/// the decoded shapes placed in the world.
fn write_method_arrays(report: &PlanReport, place: &Placement, out: &Path) -> Result<PlanReport> {
    let mut world = report.clone();
    for m in &mut world.methods {
        m.decoded = place.place(&m.decoded);
        write_mat_npy(&out.join(format!("{}_codes.npy", m.method)), &m.codes)?;
        write_shapes_npy(&out.join(format!("{}_shapes.npy", m.method)), &m.decoded)?;
    }
    Ok(world)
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
        axes: crate::explore::pc_axes(&pca, l.codes.cols, 2),
        trace_episodes: None,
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
