//! `lasesom-plan servo`: shape servoing in the latent space, on our simulated rod
//! (`--rig sim`) or on an external rig over JSON Lines (`--rig stdio`), and the
//! closed-loop benchmark ([`servo_bench`]).
//!
//! The model and data set are loaded as for `plan` ([`crate::load()`]); the waypoints
//! are a plan's linear or geodesic path from the first observed shape to the
//! target, put into the world by the plan's pose interpolation ([`Placement`]),
//! or the target alone (`--waypoints none`). The loop itself is
//! [`lasesom_control`]'s.

use crate::error::{bail, invalid, Context, Result};
use crate::inputs::InputOptions;
use crate::load::{endpoint, load, Loaded, Placement};
use crate::output::{with_out_dir, write_json};
use lasesom_control::{
    drive, rms_distance, Answer, ControlError, Feedback, LatentFeedback, MarkerFeedback, Missing,
    Observation, Outcome, Replanner, Rig, Servo, ServoConfig, SimRig, SimRigConfig, Status,
    StdioRig,
};
use lasesom_core::{flatten, Mat, Point, Shape};
use lasesom_data::npy;
use lasesom_planning::{Endpoint, PlanConfig, Planner};
use lasesom_sim::bar::{replay_sample, BarConfig};
use rayon::prelude::*;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Which waypoints the servo tracks.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum WaypointMode {
    /// The target alone (servo straight at it).
    None,
    /// The linear latent path, decoded and placed.
    Linear,
    /// The geodesic (from the line), decoded and placed.
    Geodesic,
}

/// What the servo is connected to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum RigKind {
    /// Our rod simulator, started from a data-set sample's gripper state.
    Sim,
    /// An external process: observations on stdin, answers on stdout.
    Stdio,
}

/// The feedback feature.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum FeedbackKind {
    /// The observed markers' code, decoded and placed at their pose.
    Decoded,
    /// The observed markers.
    Markers,
}

/// Settings of `lasesom-plan servo`.
#[derive(Clone, Debug, Serialize)]
pub struct ServoJob {
    /// Checkpoint folder.
    pub model: PathBuf,
    /// Data-set folder (the model's training set, or one simulated like it).
    pub data: PathBuf,
    /// The input policy (missing markers in the data set and the target file).
    pub inputs: InputOptions,
    /// Start (`--rig sim`): a data-set index.
    pub from: Option<String>,
    /// Target: data-set index or shape file.
    pub to: String,
    /// The rig.
    pub rig: RigKind,
    /// Waypoints.
    pub waypoints: WaypointMode,
    /// Feedback feature.
    pub feedback: FeedbackKind,
    /// The servo's settings.
    pub servo: ServoConfig,
    /// Marker noise of the simulated rig (m, per coordinate).
    pub sim_noise: f64,
    /// Segments of the planned path (waypoints = segments).
    pub plan_steps: usize,
    /// Seed of every random choice (marker noise, the planner).
    pub seed: u64,
    /// Output folder.
    pub out: PathBuf,
}

/// The plan machinery the servo asks for waypoints, and the target.
pub struct Waypointer<'a> {
    l: &'a Loaded,
    planner: Option<&'a Planner<'a, lasesom_models::LatentModel>>,
    mode: WaypointMode,
    target: Endpoint,
    target_shape: Shape,
    markers_target: bool,
}

impl<'a> Waypointer<'a> {
    /// Waypoints towards `target_shape` (world frame; `target` its endpoint),
    /// planned by `planner` (`None` for [`WaypointMode::None`]).
    /// `markers_target`: the last waypoint is the target's markers themselves
    /// (raw-marker feedback) instead of its decoded shape.
    ///
    /// # Errors
    /// A planner missing for a planned mode.
    pub fn new(
        l: &'a Loaded,
        planner: Option<&'a Planner<'a, lasesom_models::LatentModel>>,
        mode: WaypointMode,
        target: Endpoint,
        target_shape: Shape,
        markers_target: bool,
    ) -> Result<Self> {
        if planner.is_none() && mode != WaypointMode::None {
            bail!("--waypoints {mode:?} needs a planner");
        }
        Ok(Self {
            l,
            planner,
            mode,
            target,
            target_shape,
            markers_target,
        })
    }

    fn pose_of(&self, s: &[Point]) -> Result<lasesom_features::Pose> {
        let (_, p) = self.l.model.canonical_shapes(&[s.to_vec()])?;
        Ok(p[0])
    }

    /// The world-frame waypoints (flattened) from the shape `current`: the
    /// path's shapes after the first, the target last.
    ///
    /// # Errors
    /// When `current` cannot be encoded or the plan fails.
    pub fn waypoints(&self, current: &[Point]) -> Result<Vec<Vec<f64>>> {
        let place = Placement {
            frame: "world",
            model_frame: self.l.model.frame(),
            start: self.pose_of(current)?,
            target: self.pose_of(&self.target_shape)?,
            interpolation: "translation linear, rotation slerp, by step index along each path",
        };
        let z = self.l.model.encode_shapes(&[current.to_vec()])?;
        let zt = match &self.target {
            Endpoint::Index(i) => self.l.codes.row(*i).to_vec(),
            Endpoint::Code(c) => c.clone(),
        };
        let decoded = match (self.planner, self.mode) {
            (Some(p), mode) => {
                let r = p
                    .plan(&Endpoint::Code(z.row(0).to_vec()), &self.target)
                    .context("planning the waypoints")?;
                let name = if mode == WaypointMode::Geodesic {
                    "geodesic"
                } else {
                    "linear"
                };
                let m = r
                    .method(name)
                    .or_else(|| r.method("linear"))
                    .context("no path")?;
                place.place(&m.decoded)
            }
            (None, _) => {
                let two = Mat::from_rows(&[z.row(0).to_vec(), zt]);
                place.place(&lasesom_core::Decoder::decode(&self.l.model, &two))
            }
        };
        let mut w: Vec<Vec<f64>> = (1..decoded.rows).map(|r| decoded.row(r).to_vec()).collect();
        if self.markers_target {
            *w.last_mut().expect("a path has two shapes") = flatten(&self.target_shape);
        }
        Ok(w)
    }
}

/// The far-off-code check of the model's training statistics, as a ratio.
fn code_guard(l: &Loaded) -> Result<Option<lasesom_control::CodeGuard<'static>>> {
    let Some(stats) = l.model.input_stats().cloned() else {
        return Ok(None);
    };
    let codes = l.model.training_codes()?;
    Ok(Some(Box::new(move |z: &[f64]| {
        stats.check_code(&codes, z).ratio
    })))
}

/// The feedback feature of a job.
fn feedback<'a>(l: &'a Loaded, kind: FeedbackKind) -> Result<Box<dyn Feedback + 'a>> {
    Ok(match kind {
        FeedbackKind::Markers => Box::new(MarkerFeedback {
            points: l.model.output_points(),
        }),
        FeedbackKind::Decoded => Box::new(LatentFeedback {
            encoder: &l.model,
            decoder: &l.model,
            pose: l.model.meta().pose.clone(),
            guard: code_guard(l)?,
        }),
    })
}

/// The recorded generator settings of a simulated bar data set.
///
/// # Errors
/// A data set without `simulation.json` (not simulated: no gripper states).
pub fn bar_config_of(data: &Path) -> Result<BarConfig> {
    let p = data.join("simulation.json");
    let text = std::fs::read_to_string(&p).with_context(|| {
        format!(
            "{}: --rig sim needs a simulated data set (its generator settings give each sample's gripper state)",
            p.display()
        )
    })?;
    let v: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("{}: not JSON", p.display()))?;
    let bar = v
        .pointer("/config/bar")
        .with_context(|| format!("{}: no config.bar (not a bar data set)", p.display()))?;
    serde_json::from_value(bar.clone()).with_context(|| format!("{}: config.bar", p.display()))
}

/// A simulated sample: its rod and where the rig put it in the world.
pub struct SimSample {
    /// The replayed generator state.
    pub rig: SimRig,
    /// Noise-free markers in the world.
    pub clean: Shape,
    /// The rod's rest length (m).
    pub length: f64,
    /// The sample's gripper state (rig frame).
    pub grip: lasesom_sim::bar::GripState,
    /// The rig pose it was placed at (rotation, translation).
    pub placed: (lasesom_sim::geom::Quat, [f64; 3]),
}

impl SimSample {
    /// The shape `other`'s gripper state gives this sample's bar at `other`'s
    /// rig pose (ramped up from straight): a target this bar can reach when
    /// `other` is a bar of another length. Its rig draws noise from `cfg`.
    ///
    /// # Errors
    /// When the bar does not settle in that state.
    pub fn retarget(&self, other: &SimSample, cfg: SimRigConfig) -> Result<SimRig> {
        let mut rod = lasesom_sim::bar::neutral_bar(&self.rig.rod.params);
        lasesom_sim::bar::ramp_from_straight(
            &mut rod,
            &other.grip,
            &lasesom_sim::newton::NewtonOptions::default(),
        )
        .with_context(|| "the bar does not settle in the target's gripper state".to_string())?;
        Ok(SimRig::new(rod, other.placed.0, other.placed.1, cfg))
    }
}

/// Replays sample `index` and places it in the world at the rig pose of the
/// data set's shape (Kabsch of the noise-free onto the stored markers: the
/// generator's own pose is not stored; with 1.5 mm noise on 8 markers it is
/// found to about 1 mm).
///
/// # Errors
/// An index beyond the set, a sample whose stored markers are incomplete, or a
/// replay that disagrees with the stored markers (another generator version).
pub fn sim_sample(
    cfg: &BarConfig,
    data: &lasesom_data::Dataset,
    index: usize,
    rig: SimRigConfig,
) -> Result<SimSample> {
    let r = replay_sample(cfg, index).with_context(|| format!("replaying sample {index}"))?;
    let stored = data
        .shapes
        .get(index)
        .context("index beyond the data set")?;
    if r.observed.len() != stored.len()
        || r.observed
            .iter()
            .flatten()
            .zip(stored.iter().flatten())
            .any(|(a, b)| (a - b).abs() > 1e-6)
    {
        bail!(
            "sample {index}: the simulator's replay differs from {} (made by another version of the generator?)",
            data.dir.display()
        );
    }
    let rot = lasesom_features::kabsch(&r.clean, stored)?;
    let c0 = lasesom_features::centroid(&r.clean)?;
    let c1 = lasesom_features::centroid(stored)?;
    let rc0: Vec<f64> = (0..3)
        .map(|i| (0..3).map(|j| rot[i][j] * c0[j]).sum())
        .collect();
    let t: [f64; 3] = std::array::from_fn(|i| c1[i] - rc0[i]);
    let q = lasesom_features::Pose::rigid(rot, t).quaternion();
    let length = r.rod.params.length;
    let grip = r.grip;
    let rig = SimRig::new(
        r.rod,
        q,
        t,
        SimRigConfig {
            markers: stored.len(),
            ..rig
        },
    );
    let clean = rig.clean_markers();
    Ok(SimSample {
        rig,
        clean,
        length,
        grip,
        placed: (q, t),
    })
}

/// The gripper span limit over the observed bar length (the polyline through
/// the first observation's markers). No margin: marker noise lengthens the
/// polyline by about as much as a bent bar's chords shorten it.
pub const SPAN_MARGIN: f64 = 1.0;

/// A rig whose first observation was already taken (to plan from it).
struct Primed<'r> {
    first: Option<Result<Observation, ControlError>>,
    inner: &'r mut dyn Rig,
}

impl Rig for Primed<'_> {
    fn observe(&mut self) -> Result<Observation, ControlError> {
        match self.first.take() {
            Some(o) => o,
            None => self.inner.observe(),
        }
    }
    fn send(&mut self, a: &Answer) -> Result<(), ControlError> {
        self.inner.send(a)
    }
}

/// One closed-loop run.
#[derive(Clone, Debug, Serialize)]
pub struct ServoRun {
    /// How it ended.
    pub outcome: Outcome,
    /// Waypoints tracked at the start (the target included).
    pub waypoints: usize,
    /// Replans and explorations.
    pub replans: usize,
    /// Explorations (the first included).
    pub explorations: usize,
    /// Wall time of the loop (s), the simulator included.
    pub wall_s: f64,
    /// Median time of one control step (s; the servo alone).
    pub step_median_s: f64,
    /// The servo's record of every step.
    pub history: Vec<lasesom_control::StepRecord>,
    /// Initial waypoints (world, flattened).
    #[serde(skip)]
    pub waypoint_shapes: Vec<Vec<f64>>,
    /// The first complete observation's markers.
    #[serde(skip)]
    pub start: Option<Shape>,
    /// The last complete observation's markers.
    #[serde(skip)]
    pub reached: Option<Shape>,
}

/// A rig that times the servo between observe and send, and keeps the last
/// complete observation.
struct Timed<'r> {
    inner: &'r mut dyn Rig,
    t: Option<Instant>,
    steps: Vec<f64>,
    first: Option<Shape>,
    last: Option<Shape>,
}

impl Rig for Timed<'_> {
    fn observe(&mut self) -> Result<Observation, ControlError> {
        let o = self.inner.observe();
        if let Ok(o) = &o {
            if o.markers.iter().flatten().all(|v| v.is_finite()) {
                self.last = Some(o.markers.clone());
                if self.first.is_none() {
                    self.first = self.last.clone();
                }
            }
        }
        self.t = Some(Instant::now());
        o
    }
    fn send(&mut self, a: &Answer) -> Result<(), ControlError> {
        if let Some(t) = self.t.take() {
            self.steps.push(t.elapsed().as_secs_f64());
        }
        self.inner.send(a)
    }
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Runs the servo on `rig` towards the waypointer's target: takes the first
/// observation, plans from it, then loops until `done` or `fail`.
pub fn servo_loop(
    l: &Loaded,
    wp: &Waypointer<'_>,
    feedback: &dyn Feedback,
    cfg: &ServoConfig,
    rig: &mut dyn Rig,
) -> ServoRun {
    let t0 = Instant::now();
    let first = rig.observe();
    let fill = l.model.input_stats().and_then(|s| s.marker_fill.as_ref());
    let planned = match &first {
        Ok(o) => complete_start(o, cfg.missing, fill).and_then(|s| wp.waypoints(&s)),
        Err(e) => Err(invalid!("{e}")),
    };
    let (waypoints, plan_error) = match planned {
        Ok(w) => (w, None),
        // plan nothing; the servo answers the first observation with `fail`
        Err(e) => (vec![flatten(&wp.target_shape)], Some(chain(&e))),
    };
    let replanner: Option<Replanner<'_>> = match wp.mode {
        WaypointMode::None => None,
        _ => Some(Box::new(|s: &[f64]| {
            let shape = lasesom_core::unflatten(s).map_err(|e| e.to_string())?;
            wp.waypoints(&shape).map_err(|e| chain(&e))
        })),
    };
    let mut cfg = cfg.clone();
    if let Ok(o) = &first {
        // the bar's rest length: the polyline through the first complete
        // observation's markers (the bar held by the rig; another bar than the
        // model's has its own length)
        let seen = lasesom_features::polyline_length(&o.markers);
        if seen.is_finite() && seen > 1e-3 {
            cfg.max_span = SPAN_MARGIN * seen;
        }
    }
    let mut servo = match Servo::new(cfg.clone(), feedback, waypoints.clone(), fill, replanner) {
        Ok(s) => s,
        Err(e) => return failed_run(format!("{e}"), t0),
    };
    let mut primed = Primed {
        first: Some(match (first, plan_error) {
            (Err(e), _) => Err(e),
            (Ok(_), Some(m)) => Err(ControlError::Feature(
                format!("cannot plan from the first observation: {m}").into(),
            )),
            (Ok(o), None) => Ok(o),
        }),
        inner: rig,
    };
    let mut timed = Timed {
        inner: &mut primed,
        t: None,
        steps: vec![],
        first: None,
        last: None,
    };
    let outcome = drive(&mut timed, &mut servo);
    ServoRun {
        outcome,
        waypoints: waypoints.len(),
        replans: servo.replans(),
        explorations: servo.explorations(),
        wall_s: t0.elapsed().as_secs_f64(),
        step_median_s: median(&mut timed.steps),
        history: std::mem::take(&mut servo.history),
        waypoint_shapes: waypoints,
        start: timed.first,
        reached: timed.last,
    }
}

fn failed_run(reason: String, t0: Instant) -> ServoRun {
    ServoRun {
        outcome: Outcome {
            status: Status::Fail,
            reason,
            steps: 0,
            final_error_mm: None,
        },
        waypoints: 0,
        replans: 0,
        explorations: 0,
        wall_s: t0.elapsed().as_secs_f64(),
        step_median_s: f64::NAN,
        history: vec![],
        waypoint_shapes: vec![],
        start: None,
        reached: None,
    }
}

fn complete_start(
    o: &Observation,
    missing: Missing,
    fill: Option<&lasesom_features::MarkerFill>,
) -> Result<Shape> {
    let lost = o.markers.iter().any(|m| m.iter().any(|v| !v.is_finite()));
    match (lost, missing, fill) {
        (false, _, _) => Ok(o.markers.clone()),
        (true, Missing::Fill, Some(f)) => Ok(f.fill(&o.markers)?.shape),
        _ => bail!("markers lost in the first observation"),
    }
}

/// What `lasesom-plan servo` reports.
#[derive(Clone, Debug, Serialize)]
pub struct ServoReport {
    /// How it ended.
    pub outcome: Outcome,
    /// Noise-free marker RMS to the noise-free target at the end (mm; `--rig
    /// sim` with a data-set target only).
    pub clean_error_mm: Option<f64>,
    /// Output folder.
    pub out: PathBuf,
}

/// `servo.json`.
#[derive(Serialize)]
struct ServoFile<'a> {
    tool: &'static str,
    version: &'static str,
    job: &'a ServoJob,
    data_fingerprint: String,
    model_kind: String,
    feedback: &'static str,
    status: Status,
    reason: &'a str,
    steps: usize,
    final_error_mm: Option<f64>,
    clean_error_mm: Option<f64>,
    /// Only `--rig sim`: the simulated bar's rest length and how it was placed.
    sim: Option<serde_json::Value>,
    run: &'a ServoRun,
}

/// The target's endpoint and its world-frame shape.
fn target_of(spec: &str, l: &Loaded) -> Result<(Endpoint, Shape)> {
    let e = endpoint(spec, "to", l)?;
    let shape = match spec.parse::<usize>() {
        Ok(i) => l.data.shapes[i].clone(),
        Err(_) => {
            let p = Path::new(spec);
            l.guard
                .prepare_shape(crate::load::read_shape_file(p)?, p)?
                .0
        }
    };
    Ok((e, shape))
}

/// The model's longest training bar (the polyline through its markers), the
/// servo's first guess of the rest length.
fn rest_length(l: &Loaded) -> f64 {
    l.model.input_stats().map_or(0.0, |s| s.extent_max)
}

/// Runs `lasesom-plan servo` and writes `servo.json`, the arrays and figures.
/// A run that ends in `fail` is still written (and returned): the caller
/// turns it into exit code 3.
///
/// # Errors
/// Bad inputs (model, data set, `--from`/`--to`), unwritable outputs.
pub fn run_servo(job: &ServoJob) -> Result<ServoReport> {
    with_out_dir(&job.out, |out| {
        let l = load(&job.model, &job.data, &job.inputs)?;
        let (target, target_shape) = target_of(&job.to, &l)?;
        let mut cfg = job.servo.clone();
        cfg.max_span = rest_length(&l);
        let plan_cfg = PlanConfig {
            steps: job.plan_steps,
            seed: job.seed,
            ..PlanConfig::default()
        };
        let planner = match job.waypoints {
            WaypointMode::None => None,
            _ => Some(
                Planner::new(
                    &l.model,
                    &l.codes,
                    l.data.labels.as_deref(),
                    l.data.kind,
                    &plan_cfg,
                )
                .context("building the planner for the waypoints")?,
            ),
        };
        let markers = job.feedback == FeedbackKind::Markers || job.servo.raw_final;
        let wp = Waypointer::new(
            &l,
            planner.as_ref(),
            job.waypoints,
            target.clone(),
            target_shape.clone(),
            markers,
        )?;
        let fb = feedback(&l, job.feedback)?;
        let (run, sim, clean_error_mm) = match job.rig {
            RigKind::Stdio => {
                let stdin = std::io::stdin();
                let mut rig =
                    StdioRig::new(stdin.lock(), std::io::stdout(), l.model.output_points());
                (servo_loop(&l, &wp, fb.as_ref(), &cfg, &mut rig), None, None)
            }
            RigKind::Sim => sim_run(job, &l, &wp, fb.as_ref(), &cfg)?,
        };
        log_outcome(&run);
        write_servo(
            out,
            job,
            &l,
            fb.name(),
            &run,
            sim,
            clean_error_mm,
            &target_shape,
        )?;
        Ok(ServoReport {
            outcome: run.outcome.clone(),
            clean_error_mm,
            out: job.out.clone(),
        })
    })
}

fn log_outcome(run: &ServoRun) {
    let o = &run.outcome;
    eprintln!(
        "servo: {:?} after {} steps ({}), feature error {} mm, {} replans, {} explorations, {:.2} s",
        o.status,
        o.steps,
        o.reason,
        o.final_error_mm.map_or("-".into(), |e| format!("{e:.2}")),
        run.replans,
        run.explorations,
        run.wall_s
    );
}

type SimResult = (ServoRun, Option<serde_json::Value>, Option<f64>);

fn sim_run(
    job: &ServoJob,
    l: &Loaded,
    wp: &Waypointer<'_>,
    fb: &dyn Feedback,
    cfg: &ServoConfig,
) -> Result<SimResult> {
    let from = job.from.as_deref().context(
        "--rig sim needs --from INDEX (the sample whose gripper state the bar starts in)",
    )?;
    let from: usize = from
        .parse()
        .with_context(|| format!("--from {from}: --rig sim starts from a data-set index"))?;
    let bar = bar_config_of(&job.data)?;
    let rig_cfg = SimRigConfig {
        noise_std: job.sim_noise,
        seed: job.seed,
        ..SimRigConfig::default()
    };
    let mut start = sim_sample(&bar, &l.data, from, rig_cfg.clone())?;
    let target_clean = match job.to.parse::<usize>() {
        Ok(i) => Some(sim_sample(&bar, &l.data, i, rig_cfg)?.clean),
        Err(_) => None,
    };
    let run = servo_loop(l, wp, fb, cfg, &mut start.rig);
    let err = target_clean
        .as_ref()
        .map(|t| 1e3 * rms_distance(&flatten(&start.rig.clean_markers()), &flatten(t)));
    let sim = serde_json::json!({
        "from": from,
        "rest_length_m": start.length,
        "noise_std_m": job.sim_noise,
        "solves": start.rig.solves,
        "newton_iterations": start.rig.newton_iterations,
        "start_clean": start.clean,
        "reached_clean": start.rig.clean_markers(),
        "target_clean": target_clean,
    });
    Ok((run, Some(sim), err))
}

#[allow(clippy::too_many_arguments)]
fn write_servo(
    out: &Path,
    job: &ServoJob,
    l: &Loaded,
    feedback: &'static str,
    run: &ServoRun,
    sim: Option<serde_json::Value>,
    clean_error_mm: Option<f64>,
    target: &Shape,
) -> Result<()> {
    let h = &run.history;
    let n = h.len();
    let nan = |e: Option<f64>| e.unwrap_or(f64::NAN);
    let errors: Vec<f64> = h
        .iter()
        .flat_map(|r| [nan(r.error_mm), nan(r.target_error_mm)])
        .collect();
    npy::write_f64(&out.join("errors_mm.npy"), &[n, 2], &errors)?;
    let g: Vec<f64> = h
        .iter()
        .flat_map(|r| r.grippers.iter().flatten().copied())
        .collect();
    npy::write_f64(&out.join("grippers.npy"), &[n, 2, 7], &g)?;
    let c: Vec<f64> = h
        .iter()
        .flat_map(|r| r.command.iter().flatten().copied())
        .collect();
    npy::write_f64(&out.join("commands.npy"), &[n, 2, 7], &c)?;
    let q = target.len();
    let w: Vec<f64> = run.waypoint_shapes.iter().flatten().copied().collect();
    npy::write_f64(
        &out.join("waypoints.npy"),
        &[run.waypoint_shapes.len(), q, 3],
        &w,
    )?;
    npy::write_f64(&out.join("target.npy"), &[q, 3], &flatten(target))?;
    if let Some(r) = &run.reached {
        npy::write_f64(&out.join("reached.npy"), &[q, 3], &flatten(r))?;
    }
    write_json(
        &out.join("servo.json"),
        &ServoFile {
            tool: "lasesom-plan servo",
            version: env!("CARGO_PKG_VERSION"),
            job,
            data_fingerprint: l.data.fingerprint(),
            model_kind: l.model.kind().to_string(),
            feedback,
            status: run.outcome.status,
            reason: &run.outcome.reason,
            steps: run.outcome.steps,
            final_error_mm: run.outcome.final_error_mm,
            clean_error_mm,
            sim,
            run,
        },
    )?;
    draw_servo(out, l, run, target)
}

fn draw_servo(out: &Path, l: &Loaded, run: &ServoRun, target: &Shape) -> Result<()> {
    let pts = |f: &dyn Fn(&lasesom_control::StepRecord) -> Option<f64>| -> Vec<(f64, f64)> {
        run.history
            .iter()
            .filter_map(|r| f(r).map(|e| (r.step as f64, e.max(1e-3))))
            .collect()
    };
    let series: Vec<lasesom_viz::Series> = [
        ("to the tracked waypoint", pts(&|r| r.error_mm)),
        ("to the target", pts(&|r| r.target_error_mm)),
    ]
    .into_iter()
    .filter(|(_, p)| !p.is_empty())
    .map(|(name, points)| lasesom_viz::Series {
        name: name.into(),
        points,
    })
    .collect();
    if !series.is_empty() {
        let chart = lasesom_viz::LineChart {
            title: "Shape servo: feature error against step".into(),
            x_label: "step".into(),
            y_label: "point RMS error (mm)".into(),
            series,
            y_range: None,
            log_y: true,
        };
        lasesom_viz::line_chart(out.join("servo_error.png"), &chart)
            .context("drawing servo_error.png")?;
    }
    let shapes = |w: &[Vec<f64>]| -> Vec<Shape> {
        w.iter()
            .filter_map(|s| lasesom_core::unflatten(s).ok())
            .collect()
    };
    let mut rows = vec![];
    if let Some(r) = &run.start {
        rows.push(row("start", "first complete observation", vec![r.clone()]));
    }
    if let Some(r) = &run.reached {
        rows.push(row("reached", "last complete observation", vec![r.clone()]));
    }
    if !run.waypoint_shapes.is_empty() {
        let w = shapes(&run.waypoint_shapes);
        let step = w.len().div_ceil(8).max(1);
        rows.push(row(
            "waypoints",
            &format!("{} (every {step})", w.len()),
            w.into_iter().step_by(step).collect(),
        ));
    }
    rows.push(row("target", "", vec![target.clone()]));
    let seq = lasesom_viz::ShapeSequences {
        title: "Shape servo: reached shape, waypoints, target (world frame)".into(),
        rows,
        style: lasesom_viz::ShapeStyle {
            center_each: false,
            ..lasesom_viz::ShapeStyle::new(l.data.kind)
        },
    };
    lasesom_viz::shape_sequences(out.join("servo_shapes.png"), &seq)
        .context("drawing servo_shapes.png")?;
    Ok(())
}

fn row(label: &str, subtitle: &str, shapes: Vec<Shape>) -> lasesom_viz::ShapeRow {
    lasesom_viz::ShapeRow {
        label: label.into(),
        subtitle: subtitle.into(),
        shapes,
    }
}

/// Start and target classes of each benchmark tier (indices of
/// [`lasesom_sim::BAR_CLASSES`]).
pub const TIERS: [(&str, &[(usize, usize)]); 3] = [
    // local changes: line to arch or S, arch to arch of another compression
    (
        "tier 1: local",
        &[(0, 1), (0, 2), (1, 1), (2, 2), (0, 3), (0, 4)],
    ),
    // through a relaxed state: arch to S of the other sign, arch flips, S flips
    (
        "tier 2: through a relaxed state",
        &[(1, 4), (2, 3), (1, 2), (3, 4)],
    ),
    // helices: twist before push
    ("tier 3: helices", &[(0, 5), (0, 6), (1, 5), (2, 6)]),
];

/// Settings of the closed-loop benchmark.
#[derive(Clone, Debug, Serialize)]
pub struct BenchOptions {
    /// Pairs per tier.
    pub pairs_per_tier: usize,
    /// Waypoint modes compared on every pair.
    pub modes: Vec<WaypointMode>,
    /// The feedback feature.
    pub feedback: FeedbackKind,
    /// The servo's settings (`max_span` is set from the model).
    pub servo: ServoConfig,
    /// Marker noise of the simulated rig (m).
    pub noise: f64,
    /// Success: final noise-free marker RMS below this (mm).
    pub success_mm: f64,
    /// Segments of the planned paths.
    pub plan_steps: usize,
    /// Seed of the pairs and the noise.
    pub seed: u64,
}

impl Default for BenchOptions {
    fn default() -> Self {
        Self {
            pairs_per_tier: 30,
            modes: vec![
                WaypointMode::None,
                WaypointMode::Linear,
                WaypointMode::Geodesic,
            ],
            feedback: FeedbackKind::Decoded,
            servo: ServoConfig::default(),
            noise: 0.0015,
            success_mm: 10.0,
            plan_steps: 10,
            seed: 0,
        }
    }
}

/// One benchmark run.
#[derive(Clone, Debug, Serialize)]
pub struct BenchRun {
    /// Tier index (0, 1, 2).
    pub tier: usize,
    /// Start and target data-set indices.
    pub from: usize,
    /// Target index.
    pub to: usize,
    /// Waypoint mode.
    pub mode: WaypointMode,
    /// Noise-free marker RMS to the target at the start (mm).
    pub start_error_mm: f64,
    /// ... and at the end (mm).
    pub final_error_mm: f64,
    /// Below [`BenchOptions::success_mm`].
    pub success: bool,
    /// The servo's verdict.
    pub status: Status,
    /// Its reason.
    pub reason: String,
    /// Observations answered.
    pub steps: usize,
    /// Wall time (s), simulator included.
    pub wall_s: f64,
    /// Median control step (s).
    pub step_median_s: f64,
}

/// Per tier and mode.
#[derive(Clone, Debug, Serialize)]
pub struct TierSummary {
    /// Tier name.
    pub tier: String,
    /// Waypoint mode.
    pub mode: WaypointMode,
    /// Pairs run.
    pub pairs: usize,
    /// Success rate.
    pub success_rate: f64,
    /// Median final noise-free error (mm).
    pub median_final_mm: f64,
    /// Median steps.
    pub median_steps: f64,
    /// Median wall time per run (s).
    pub median_wall_s: f64,
}

/// The benchmark's result.
#[derive(Clone, Debug, Serialize)]
pub struct BenchReport {
    /// Settings.
    pub options: BenchOptions,
    /// The data set the pairs and physics come from.
    pub data: PathBuf,
    /// Every run.
    pub runs: Vec<BenchRun>,
    /// Per tier and mode.
    pub summary: Vec<TierSummary>,
    /// Wall time (s).
    pub wall_s: f64,
}

/// Seeded start/target pairs per tier from the data set's labels.
fn bench_pairs(labels: &[usize], per_tier: usize, seed: u64) -> Vec<(usize, usize, usize)> {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut out = vec![];
    for (t, (_, classes)) in TIERS.iter().enumerate() {
        let of =
            |c: usize| -> Vec<usize> { (0..labels.len()).filter(|&i| labels[i] == c).collect() };
        for k in 0..per_tier {
            let (a, b) = classes[k % classes.len()];
            let (ia, ib) = (of(a), of(b));
            if ia.is_empty() || ib.is_empty() {
                continue;
            }
            let from = ia[rng.random_range(0..ia.len())];
            let mut to = ib[rng.random_range(0..ib.len())];
            while to == from && ib.len() > 1 {
                to = ib[rng.random_range(0..ib.len())];
            }
            out.push((t, from, to));
        }
    }
    out
}

/// Runs the closed-loop benchmark on the simulated physics of `l`'s data set
/// (its `simulation.json`): per tier, seeded start/target pairs, each servoed
/// under every waypoint mode from the same start (the same noise seed).
///
/// # Errors
/// A data set without generator settings or labels; a sample that does not replay.
pub fn servo_bench(
    l: &Loaded,
    opts: &BenchOptions,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<BenchReport> {
    let t0 = Instant::now();
    let bar = bar_config_of(&l.data.dir)?;
    let labels = l
        .data
        .labels
        .as_deref()
        .context("the benchmark needs a labelled data set")?;
    let pairs = bench_pairs(labels, opts.pairs_per_tier, opts.seed);
    let plan_cfg = PlanConfig {
        steps: opts.plan_steps,
        seed: opts.seed,
        ..PlanConfig::default()
    };
    let planner = Planner::new(&l.model, &l.codes, Some(labels), l.data.kind, &plan_cfg)
        .context("building the planner for the waypoints")?;
    let mut cfg = opts.servo.clone();
    cfg.max_span = rest_length(l);
    let runs: Vec<Vec<BenchRun>> = pairs
        .par_iter()
        .enumerate()
        .map(|(k, &(tier, from, to))| {
            let r = bench_pair(l, &bar, &planner, &cfg, opts, (tier, from, to), k as u64);
            progress(1);
            r
        })
        .collect::<Result<_>>()?;
    let runs: Vec<BenchRun> = runs.into_iter().flatten().collect();
    let summary = summarise(&runs, opts);
    Ok(BenchReport {
        options: opts.clone(),
        data: l.data.dir.clone(),
        runs,
        summary,
        wall_s: t0.elapsed().as_secs_f64(),
    })
}

fn bench_pair(
    l: &Loaded,
    bar: &BarConfig,
    planner: &Planner<'_, lasesom_models::LatentModel>,
    cfg: &ServoConfig,
    opts: &BenchOptions,
    (tier, from, to): (usize, usize, usize),
    k: u64,
) -> Result<Vec<BenchRun>> {
    let rig_cfg = SimRigConfig {
        noise_std: opts.noise,
        seed: lasesom_sim::seed_for(opts.seed, &[7, k]),
        ..SimRigConfig::default()
    };
    let start = sim_sample(bar, &l.data, from, rig_cfg.clone())?;
    let t = sim_sample(bar, &l.data, to, rig_cfg.clone())?;
    // bars of other lengths (a set with length jitter): the target is the
    // shape the start's bar takes in the target's gripper state and pose
    let (target, target_obs, target_end) = if (t.length - start.length).abs() > 1e-9 {
        let mut r = start.retarget(&t, rig_cfg)?;
        let obs = r.observe()?.markers;
        let code = l.model.encode_shapes(std::slice::from_ref(&obs))?;
        (r.clean_markers(), obs, Endpoint::Code(code.row(0).to_vec()))
    } else {
        (t.clean, l.data.shapes[to].clone(), Endpoint::Index(to))
    };
    let fb = feedback(l, opts.feedback)?;
    let markers = opts.feedback == FeedbackKind::Markers || opts.servo.raw_final;
    let e0 = 1e3 * rms_distance(&flatten(&start.clean), &flatten(&target));
    let mut out = vec![];
    for &mode in &opts.modes {
        let p = (mode != WaypointMode::None).then_some(planner);
        let wp = Waypointer::new(l, p, mode, target_end.clone(), target_obs.clone(), markers)?;
        let mut rig = start.rig.clone();
        let run = servo_loop(l, &wp, fb.as_ref(), cfg, &mut rig);
        let e = 1e3 * rms_distance(&flatten(&rig.clean_markers()), &flatten(&target));
        out.push(BenchRun {
            tier,
            from,
            to,
            mode,
            start_error_mm: e0,
            final_error_mm: e,
            success: e < opts.success_mm,
            status: run.outcome.status,
            reason: run.outcome.reason,
            steps: run.outcome.steps,
            wall_s: run.wall_s,
            step_median_s: run.step_median_s,
        });
    }
    Ok(out)
}

fn summarise(runs: &[BenchRun], opts: &BenchOptions) -> Vec<TierSummary> {
    let mut out = vec![];
    for (t, (name, _)) in TIERS.iter().enumerate() {
        for &mode in &opts.modes {
            let rs: Vec<&BenchRun> = runs
                .iter()
                .filter(|r| r.tier == t && r.mode == mode)
                .collect();
            if rs.is_empty() {
                continue;
            }
            let mut f: Vec<f64> = rs.iter().map(|r| r.final_error_mm).collect();
            let mut s: Vec<f64> = rs.iter().map(|r| r.steps as f64).collect();
            let mut w: Vec<f64> = rs.iter().map(|r| r.wall_s).collect();
            out.push(TierSummary {
                tier: name.to_string(),
                mode,
                pairs: rs.len(),
                success_rate: rs.iter().filter(|r| r.success).count() as f64 / rs.len() as f64,
                median_final_mm: median(&mut f),
                median_steps: median(&mut s),
                median_wall_s: median(&mut w),
            });
        }
    }
    out
}

/// The benchmark table as Markdown.
pub fn bench_table(r: &BenchReport) -> String {
    let mut s = String::from("| tier | waypoints | pairs | success | median final error | median steps | median wall time |\n|---|---|---|---|---|---|---|\n");
    for t in &r.summary {
        s += &format!(
            "| {} | {:?} | {} | {:.0} % | {:.1} mm | {:.0} | {:.2} s |\n",
            t.tier,
            t.mode,
            t.pairs,
            100.0 * t.success_rate,
            t.median_final_mm,
            t.median_steps,
            t.median_wall_s
        );
    }
    s
}

/// `lasesom-plan servo-bench`: the benchmark of a model on a data set's physics.
#[derive(Clone, Debug, Serialize)]
pub struct ServoBenchJob {
    /// Checkpoint folder.
    pub model: PathBuf,
    /// The simulated data set whose samples and physics the pairs come from.
    pub data: PathBuf,
    /// The input policy.
    pub inputs: InputOptions,
    /// The benchmark's settings.
    pub bench: BenchOptions,
    /// Output folder (`bench.json`, `bench.md`).
    pub out: PathBuf,
}

/// Runs [`servo_bench`] and writes `bench.json` and `bench.md` to `job.out`.
///
/// # Errors
/// As [`servo_bench`]; unwritable outputs.
pub fn run_servo_bench(job: &ServoBenchJob) -> Result<BenchReport> {
    with_out_dir(&job.out, |out| {
        let l = load(&job.model, &job.data, &job.inputs)?;
        let n = (job.bench.pairs_per_tier * TIERS.len()) as u64;
        let pb = crate::progress::bar(n, "servo bench");
        let r = servo_bench(&l, &job.bench, &|k| pb.inc(k as u64))?;
        pb.finish_and_clear();
        write_json(&out.join("bench.json"), &r)?;
        crate::output::write_atomic(&out.join("bench.md"), bench_table(&r).as_bytes())?;
        Ok(r)
    })
}

/// The demo's closed-loop suite: the shipped marker AE (`models/marker-ae`
/// beside `datasets`) on the bundled bar set's physics, 5 pairs per tier under
/// every waypoint mode (`quick`: 1 pair per tier, `none` and `geodesic`).
/// `None` (and a line on stderr) when the shipped model or the simulated set is
/// not there.
///
/// # Errors
/// As [`servo_bench`].
pub fn demo_suite(datasets: &Path, quick: bool, seed: u64) -> Result<Option<BenchReport>> {
    let model = datasets.join("../models/marker-ae");
    let data = datasets.join(crate::simulate::dirs::BAR);
    if !model.join("model.json").is_file() || !data.join("simulation.json").is_file() {
        eprintln!(
            "   servo: no shipped marker AE at {} or no simulated bar set at {}: skipped",
            model.display(),
            data.display()
        );
        return Ok(None);
    }
    let l = load(&model, &data, &InputOptions::default())?;
    let opts = BenchOptions {
        pairs_per_tier: if quick { 1 } else { 5 },
        modes: if quick {
            vec![WaypointMode::None, WaypointMode::Geodesic]
        } else {
            BenchOptions::default().modes
        },
        seed,
        ..BenchOptions::default()
    };
    let r = servo_bench(&l, &opts, &|_| {})?;
    eprint!("{}", bench_table(&r));
    Ok(Some(r))
}

/// An error and its causes, one line (the servo's `fail` reason).
fn chain(e: &(dyn std::error::Error + 'static)) -> String {
    let mut s = e.to_string();
    let mut cur = e.source();
    while let Some(c) = cur {
        s += ": ";
        s += &c.to_string();
        cur = c.source();
    }
    s
}
