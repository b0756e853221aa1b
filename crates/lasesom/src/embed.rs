//! The jobs for a program that embeds the library (the Python package, a
//! notebook): starts and targets given in memory (data-set indices or shapes),
//! results returned instead of written to an output folder, and training
//! progress sent to the caller's callback instead of a progress bar.
//!
//! Each function makes the same calls as the matching command (`plan`,
//! `batch`, `trace`, `lasesom-train`), so the two cannot drift: the same input
//! guards (missing markers, units range, far-off codes), the same planner, the
//! same placement of planned shapes in the world.

use crate::error::{bail, Context, Result};
use crate::inputs::InputCheck;
use crate::load::{Loaded, Placement};
use lasesom_core::{Mat, Shape};
use lasesom_features::Pose;
use lasesom_models::{Progress, TrainReport};
use lasesom_planning::{semantic_trace, Endpoint, PlanConfig, PlanReport, Planner, TraceReport};
use std::path::Path;
use std::sync::atomic::AtomicBool;

/// A start or target given in memory.
#[derive(Clone, Debug, PartialEq)]
pub enum PlanInput {
    /// A shape of the loaded data set.
    Index(usize),
    /// A shape in the world frame (metres): `q × 3` markers or `n × 3` cloud points.
    Shape(Shape),
}

/// A resolved start or target: its planner endpoint, world pose and input check.
#[derive(Clone, Debug)]
pub struct ResolvedInput {
    /// What the planner is given.
    pub endpoint: Endpoint,
    /// Its code.
    pub code: Vec<f64>,
    /// Its world pose.
    pub pose: Pose,
    /// What the input guards found (shapes only).
    pub check: Option<InputCheck>,
}

/// Resolves `input` against the loaded model and data set; `which` names it in
/// messages (`start`, `target`).
///
/// # Errors
/// An index out of range; a shape the model cannot take (other size, NaN,
/// outside the model's units range, a pose the normaliser refuses).
pub fn resolve_input(l: &Loaded, input: &PlanInput, which: &str) -> Result<ResolvedInput> {
    match input {
        PlanInput::Index(i) => {
            if *i >= l.data.len() {
                bail!(
                    "{which} {i}: index out of range, data set {} has {} shapes (0..{})",
                    l.data.dir.display(),
                    l.data.len(),
                    l.data.len().saturating_sub(1)
                );
            }
            let (_, poses) = l
                .model
                .canonical_shapes(&[l.data.shapes[*i].clone()])
                .with_context(|| format!("the pose of {which} {i}"))?;
            Ok(ResolvedInput {
                endpoint: Endpoint::Index(*i),
                code: l.codes.row(*i).to_vec(),
                pose: poses[0],
                check: None,
            })
        }
        PlanInput::Shape(shape) => resolve_shape(l, shape.clone(), which),
    }
}

fn resolve_shape(l: &Loaded, shape: Shape, which: &str) -> Result<ResolvedInput> {
    let name = format!("{which} shape");
    l.model
        .check_compatible(l.data.kind, shape.len())
        .with_context(|| format!("{name}: does not fit the model"))?;
    let (shape, filled_markers) = l.guard.prepare_shape(shape, Path::new(&name))?;
    let (extent_measure, extent) = l.guard.extent(&shape);
    let (_, poses) = l
        .model
        .canonical_shapes(std::slice::from_ref(&shape))
        .with_context(|| format!("the pose of the {name}"))?;
    let z = l
        .model
        .encode_shapes(&[shape])
        .with_context(|| format!("encoding the {name}"))?;
    let code = z.row(0).to_vec();
    let check = InputCheck {
        input: which.to_string(),
        file: name.clone(),
        extent_measure,
        extent,
        filled_markers,
        code: l.guard.check_code(&code, &name),
    };
    Ok(ResolvedInput {
        endpoint: Endpoint::Code(code.clone()),
        code,
        pose: poses[0],
        check: Some(check),
    })
}

/// A plan held in memory: the report, with every method's shapes in the world.
#[derive(Clone, Debug)]
pub struct Planned {
    /// The planner's report; each method's `decoded` is placed in the world
    /// (`lasesom-plan plan` writes the same rows to `{method}_shapes.npy`).
    pub report: PlanReport,
    /// The start and target poses used for the placement.
    pub placement: Placement,
    /// What the input guards found for shape inputs.
    pub input_checks: Vec<InputCheck>,
    /// An endpoint's code lies beyond every training code.
    pub far_off_code: bool,
}

fn placement_of(l: &Loaded, a: &ResolvedInput, b: &ResolvedInput) -> Placement {
    Placement {
        frame: "world",
        model_frame: l.model.frame(),
        start: a.pose,
        target: b.pose,
        interpolation: "translation linear, rotation slerp, by step index along each path",
    }
}

fn resolve_pair(
    l: &Loaded,
    from: &PlanInput,
    to: &PlanInput,
) -> Result<(ResolvedInput, ResolvedInput)> {
    let a = resolve_input(l, from, "start")?;
    let b = resolve_input(l, to, "target")?;
    if a.code == b.code {
        bail!("start and target encode to the same latent code: nothing to plan");
    }
    Ok((a, b))
}

fn finish(l: &Loaded, a: ResolvedInput, b: ResolvedInput, mut report: PlanReport) -> Planned {
    let placement = placement_of(l, &a, &b);
    for m in &mut report.methods {
        m.decoded = placement.place(&m.decoded);
    }
    let input_checks: Vec<InputCheck> = a.check.into_iter().chain(b.check).collect();
    let far_off_code = input_checks
        .iter()
        .any(|c| c.code.as_ref().is_some_and(|c| c.far_off));
    Planned {
        report,
        placement,
        input_checks,
        far_off_code,
    }
}

/// Plans from `from` to `to` (Algorithm 3, as `lasesom-plan plan`).
///
/// # Errors
/// Bad inputs (see [`resolve_input`]), the same code twice, a graph that does
/// not join them (with the k that would), an optimiser failure.
pub fn plan_inputs(
    l: &Loaded,
    from: &PlanInput,
    to: &PlanInput,
    cfg: &PlanConfig,
) -> Result<Planned> {
    let (a, b) = resolve_pair(l, from, to)?;
    let planner = Planner::new(
        &l.model,
        &l.codes,
        l.data.labels.as_deref(),
        l.data.kind,
        cfg,
    )
    .context("building the kNN graph")?;
    let report = planner
        .plan(&a.endpoint, &b.endpoint)
        .context("latent shape planning")?;
    Ok(finish(l, a, b, report))
}

/// Plans many pairs with one kNN graph and the lock-step batch solver (as
/// `lasesom-plan batch`, in blocks of `block` pairs; `done` gets the number
/// of finished pairs after each block). A pair that fails gets its own error.
///
/// # Errors
/// Only when the kNN graph cannot be built (bad `cfg`).
pub fn plan_input_pairs(
    l: &Loaded,
    pairs: &[(PlanInput, PlanInput)],
    cfg: &PlanConfig,
    block: usize,
    done: &mut dyn FnMut(usize),
) -> Result<Vec<Result<Planned>>> {
    let planner = Planner::new(
        &l.model,
        &l.codes,
        l.data.labels.as_deref(),
        l.data.kind,
        cfg,
    )
    .context("building the kNN graph")?;
    let resolved: Vec<Result<(ResolvedInput, ResolvedInput)>> = pairs
        .iter()
        .enumerate()
        .map(|(i, (a, b))| resolve_pair(l, a, b).with_context(|| format!("pair {i}")))
        .collect();
    let todo: Vec<(Endpoint, Endpoint)> = resolved
        .iter()
        .filter_map(|r| r.as_ref().ok())
        .map(|(a, b)| (a.endpoint.clone(), b.endpoint.clone()))
        .collect();
    let mut reports = planner.plan_many(&todo, block, done).into_iter();
    Ok(resolved
        .into_iter()
        .enumerate()
        .map(|(i, r)| {
            let (a, b) = r?;
            let rep = reports.next().expect("one report per resolved pair");
            let rep = rep.with_context(|| format!("pair {i}: latent shape planning"))?;
            Ok(finish(l, a, b, rep))
        })
        .collect())
}

/// Traces a recorded deformation given in memory (as `lasesom-plan trace` does
/// with the data set's `traj_shapes.npy`): encodes the frames, flags far-off
/// codes, classifies every frame against the data set's labels with kNN `k`.
/// `labels` are the frames' own labels, for the agreement.
///
/// # Errors
/// A data set without labels, frames the model cannot encode, bad `k`.
pub fn trace_shapes(
    l: &Loaded,
    frames: &[Shape],
    k: usize,
    labels: Option<&[usize]>,
) -> Result<(TraceReport, Mat, Vec<usize>)> {
    let data_labels = l.data.labels.as_ref().with_context(|| {
        format!(
            "data set {} has no labels.npy: cannot classify the trace",
            l.data.dir.display()
        )
    })?;
    if let Some(t) = labels.filter(|t| t.len() != frames.len()) {
        bail!(
            "trajectory labels: {} labels for {} frames",
            t.len(),
            frames.len()
        );
    }
    for (i, s) in frames.iter().enumerate() {
        l.model
            .check_compatible(l.data.kind, s.len())
            .with_context(|| format!("trajectory frame {i}: does not fit the model"))?;
        l.guard.check_extent(s, &format!("trajectory frame {i}"))?;
    }
    let z = l
        .model
        .encode_shapes(frames)
        .context("encoding the trajectory")?;
    let far = l.guard.far_off_rows(&z, "trajectory");
    let rep = semantic_trace(&z, &l.codes, data_labels, k, labels)
        .context("semantic deformation trace")?;
    Ok((rep, z, far))
}

/// Trains as `lasesom-train` does ([`crate::train::run`]: the same missing-marker
/// policy, the same checkpoint folder, removed again when training fails, the
/// same loss-curve figure), but reports progress to `progress` instead of a
/// progress bar. Setting `stop` ends training after the current batch with a
/// resumable checkpoint (`interrupted: true` in the report).
///
/// # Errors
/// Data, configuration, training or output errors, with context.
pub fn train_with_callback(
    job: &crate::train::TrainJob,
    stop: &AtomicBool,
    progress: &mut dyn FnMut(&Progress),
) -> Result<TrainReport> {
    crate::output::with_out_dir(&job.out, |out| {
        let (data, missing) = crate::missing::load_dataset(&job.data, job.missing, None)?;
        crate::train::report_missing(&missing);
        crate::train::remove_stale_temporaries(out);
        let cfg = &job.config;
        let report = lasesom_models::train(cfg, &data, out, progress, stop)
            .with_context(|| format!("training {} on {}", cfg.model, data.dir.display()))?;
        draw_training_curves(cfg.model, out)?;
        if job.missing != crate::missing::MissingPolicy::Error {
            crate::output::write_json(&out.join(crate::train::MISSING_JSON), &missing)?;
        }
        Ok(report)
    })
}

/// The loss-curve figure of a checkpoint folder, from its `train_log.csv`
/// (which also covers epochs done before a resume), titled as `lasesom-train`
/// titles it.
fn draw_training_curves(kind: lasesom_models::ModelKind, out: &Path) -> Result<()> {
    let log = out.join(lasesom_models::checkpoint::TRAIN_LOG);
    let Some(history) = crate::train::read_train_log(&log).filter(|h| !h.is_empty()) else {
        return Ok(());
    };
    let loss = match kind {
        lasesom_models::ModelKind::PointnetAe => "Chamfer, normalised units",
        _ => "MSE, normalised units",
    };
    crate::train::draw_loss_curves(
        &history,
        &out.join("loss_curves.png"),
        &format!("{kind} training loss ({loss})"),
    )
}
