//! The shape servo: one call per observation ([`Servo::step`]) answers with the
//! next gripper poses.
//!
//! Per observation: lost markers under the [`Missing`] policy; the feedback
//! feature; a Broyden update of the Jacobian from the move just made (measured
//! between the observed gripper poses, so a rig that moved less than commanded
//! is learnt as it is); the waypoint logic (advance within
//! [`ServoConfig::waypoint_tol_mm`], replan when far off, re-explore and then
//! give up on a stall); then either the next exploratory move or a damped
//! least-squares step, scaled into the safety limits.

use crate::feature::{rms_distance, Feedback, Measured};
use crate::jacobian::Jacobian;
use crate::pose::{apply_dofs, dofs_between, span, step_sizes, GripperPose, DOFS};
use crate::protocol::{Answer, Observation, Status};
use crate::ControlError;
use lasesom_core::Point;
use lasesom_features::MarkerFill;
use serde::{Deserialize, Serialize};

/// What to do with lost (NaN) markers.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Missing {
    /// Stop with `fail`.
    #[default]
    Error,
    /// Keep the grippers where they are and wait for a complete observation
    /// (at most [`ServoConfig::max_holds`] in a row).
    Hold,
    /// Reconstruct the lost markers ([`MarkerFill::fill`]) and go on.
    Fill,
}

impl std::str::FromStr for Missing {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "error" => Ok(Self::Error),
            "hold" => Ok(Self::Hold),
            "fill" => Ok(Self::Fill),
            _ => Err(format!(
                "missing-marker policy {s:?}: expected error, hold or fill"
            )),
        }
    }
}

/// Settings of the servo (lengths in m, angles in rad unless named otherwise).
/// As JSON (`--servo-config`), every field is optional and unknown fields are
/// refused.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ServoConfig {
    /// Largest translation per gripper per step (mm).
    pub max_step_mm: f64,
    /// Largest rotation per gripper per step (degrees).
    pub max_step_deg: f64,
    /// Exploratory translation per DoF (mm); also the translation unit of `J`.
    pub explore_mm: f64,
    /// Exploratory rotation per DoF (degrees); also the rotation unit of `J`.
    pub explore_deg: f64,
    /// Done when the feature is within this of the target (mm, point RMS).
    pub tol_mm: f64,
    /// Advance to the next waypoint within this (mm).
    pub waypoint_tol_mm: f64,
    /// Largest number of observations answered.
    pub max_steps: usize,
    /// Largest gripper span (m): the bar's rest length. A span already beyond
    /// it (a bar pulled taut) may shrink but never grow.
    pub max_span: f64,
    /// Relative damping of the least-squares step.
    pub damping: f64,
    /// Broyden step `α` outside exploration.
    pub broyden_alpha: f64,
    /// Fraction of the error each step aims to remove (the gain).
    pub gain: f64,
    /// The error a step aims at is saturated to this point RMS (mm): the
    /// linear model is only trusted nearby.
    pub max_error_mm: f64,
    /// Moves shorter than this (scaled DoF units: exploration steps) do not
    /// update the Jacobian: their feature change is mostly marker noise.
    pub min_update: f64,
    /// Steps without a 2 % improvement that count as a stall.
    pub stall_steps: usize,
    /// Explorations allowed per run (the first included).
    pub max_explorations: usize,
    /// Code ratio (distance to the training codes over the largest training
    /// distance) beyond which the servo is lost.
    pub lost_ratio: f64,
    /// Replan when the error to the current waypoint exceeds this (mm) and has
    /// doubled since the waypoint was taken up.
    pub replan_mm: f64,
    /// Replans allowed per run.
    pub max_replans: usize,
    /// Lost-marker policy.
    pub missing: Missing,
    /// Largest number of holds in a row under [`Missing::Hold`].
    pub max_holds: usize,
    /// The last waypoint (the target) is tracked on the observed markers
    /// themselves, not on the feature: the feature still drives the Jacobian
    /// (its Broyden updates, the intermediate waypoints), but the final
    /// approach and the `done` test compare the observed markers with the
    /// target's, so the model's reconstruction error does not stay in the
    /// reached shape. The target waypoint must then be the target's markers.
    pub raw_final: bool,
    /// On a stall, explore again before giving up on the current waypoint
    /// (once per waypoint, within `max_explorations`); otherwise a stall at an
    /// intermediate waypoint advances to the next one at once.
    pub stall_explore: bool,
}

impl Default for ServoConfig {
    fn default() -> Self {
        Self {
            max_step_mm: 8.0,
            max_step_deg: 4.0,
            explore_mm: 8.0,
            explore_deg: 4.0,
            tol_mm: 5.0,
            waypoint_tol_mm: 15.0,
            max_steps: 300,
            max_span: 0.5,
            damping: 0.01,
            broyden_alpha: 0.7,
            gain: 0.7,
            max_error_mm: 30.0,
            min_update: 0.5,
            stall_steps: 10,
            max_explorations: 6,
            lost_ratio: 2.0,
            replan_mm: 40.0,
            max_replans: 2,
            missing: Missing::Error,
            max_holds: 10,
            raw_final: true,
            stall_explore: true,
        }
    }
}

impl ServoConfig {
    /// Checks the settings.
    ///
    /// # Errors
    /// [`ControlError::Config`] naming the first bad field.
    pub fn validate(&self) -> Result<(), ControlError> {
        let pos = [
            ("max_step_mm", self.max_step_mm),
            ("max_step_deg", self.max_step_deg),
            ("explore_mm", self.explore_mm),
            ("explore_deg", self.explore_deg),
            ("tol_mm", self.tol_mm),
            ("waypoint_tol_mm", self.waypoint_tol_mm),
            ("max_span", self.max_span),
            ("damping", self.damping),
            ("broyden_alpha", self.broyden_alpha),
            ("gain", self.gain),
            ("max_error_mm", self.max_error_mm),
            ("lost_ratio", self.lost_ratio),
            ("replan_mm", self.replan_mm),
        ];
        for (name, v) in pos {
            if !(v > 0.0 && v.is_finite()) {
                return Err(ControlError::Config(format!(
                    "{name} must be positive, got {v}"
                )));
            }
        }
        if self.explore_mm > self.max_step_mm || self.explore_deg > self.max_step_deg {
            return Err(ControlError::Config(format!(
                "exploration ({} mm, {}°) must lie within the step limits ({} mm, {}°)",
                self.explore_mm, self.explore_deg, self.max_step_mm, self.max_step_deg
            )));
        }
        if !(self.min_update >= 0.0) {
            return Err(ControlError::Config(format!(
                "min_update must be non-negative, got {}",
                self.min_update
            )));
        }
        if self.max_steps == 0 || self.stall_steps == 0 || self.max_explorations == 0 {
            return Err(ControlError::Config(
                "max_steps, stall_steps and max_explorations must be positive".into(),
            ));
        }
        Ok(())
    }

    /// The physical size of one scaled DoF unit, per DoF (m or rad).
    pub fn units(&self) -> [f64; DOFS] {
        let (t, r) = (self.explore_mm * 1e-3, self.explore_deg.to_radians());
        std::array::from_fn(|i| if i % 6 < 3 { t } else { r })
    }
}

/// Phase of the servo.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Phase {
    /// Exploratory moves; the next DoF to move.
    Explore(usize),
    /// Damped least-squares steps.
    Servo,
}

/// One answered observation (recorded in `servo.json`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StepRecord {
    /// Step number (1, 2, …).
    pub step: usize,
    /// Observed gripper poses.
    pub grippers: [GripperPose; 2],
    /// Commanded gripper poses.
    pub command: [GripperPose; 2],
    /// Feature error to the tracked waypoint (mm).
    pub error_mm: Option<f64>,
    /// Feature error to the target (mm).
    pub target_error_mm: Option<f64>,
    /// Waypoint index.
    pub waypoint: usize,
    /// What the step did (`explore`, `servo`, `hold`, or the final reason).
    pub action: String,
    /// Relative Broyden prediction error of the move that led here.
    pub prediction_error: Option<f64>,
}

/// A new waypoint list from the current feature shape (world, flattened).
pub type Replanner<'a> = Box<dyn FnMut(&[f64]) -> Result<Vec<Vec<f64>>, String> + 'a>;

/// The servo's state between observations.
pub struct Servo<'a> {
    cfg: ServoConfig,
    units: [f64; DOFS],
    feedback: &'a dyn Feedback,
    fill: Option<&'a MarkerFill>,
    replanner: Option<Replanner<'a>>,
    waypoints: Vec<Vec<f64>>,
    wp: usize,
    jac: Jacobian,
    phase: Phase,
    last: Option<(Vec<f64>, [GripperPose; 2])>,
    grippers: Option<[GripperPose; 2]>,
    best: f64,
    since_best: usize,
    wp_start_err: f64,
    explorations: usize,
    replans: usize,
    holds: usize,
    steps: usize,
    explored_last: bool,
    /// The observed markers of the current step (flattened), for
    /// [`ServoConfig::raw_final`].
    raw: Vec<f64>,
    /// The waypoint of the last exploration started on a stall.
    stall_explored: Option<usize>,
    /// Every answered observation.
    pub history: Vec<StepRecord>,
}

fn lost_markers(m: &[Point]) -> Vec<usize> {
    (0..m.len())
        .filter(|&i| m[i].iter().any(|v| !v.is_finite()))
        .collect()
}

fn finite_poses(g: &[GripperPose; 2]) -> bool {
    g.iter().flatten().all(|v| v.is_finite())
}

impl<'a> Servo<'a> {
    /// A servo tracking `waypoints` (world-frame feature shapes, flattened; the
    /// last is the target) through the feature `feedback`.
    ///
    /// # Errors
    /// [`ControlError::Config`] for bad settings, no waypoints, or a waypoint of
    /// another size than the feature or with non-finite values.
    pub fn new(
        cfg: ServoConfig,
        feedback: &'a dyn Feedback,
        waypoints: Vec<Vec<f64>>,
        fill: Option<&'a MarkerFill>,
        replanner: Option<Replanner<'a>>,
    ) -> Result<Self, ControlError> {
        cfg.validate()?;
        check_waypoints(&waypoints, 3 * feedback.points()).map_err(ControlError::Config)?;
        if cfg.missing == Missing::Fill && fill.is_none() {
            return Err(ControlError::Config(
                "--missing fill needs the model's marker-fill parameters".into(),
            ));
        }
        Ok(Self {
            units: cfg.units(),
            jac: Jacobian::zeros(3 * feedback.points(), DOFS),
            cfg,
            feedback,
            fill,
            replanner,
            waypoints,
            wp: 0,
            phase: Phase::Explore(0),
            last: None,
            grippers: None,
            best: f64::INFINITY,
            since_best: 0,
            wp_start_err: f64::INFINITY,
            explorations: 1,
            replans: 0,
            holds: 0,
            steps: 0,
            explored_last: false,
            raw: Vec::new(),
            stall_explored: None,
            history: Vec::new(),
        })
    }

    /// The settings.
    pub fn config(&self) -> &ServoConfig {
        &self.cfg
    }

    /// The current waypoints (they change on a replan).
    pub fn waypoints(&self) -> &[Vec<f64>] {
        &self.waypoints
    }

    /// The current Jacobian estimate (feature per scaled DoF, see
    /// [`ServoConfig::units`]).
    pub fn jacobian(&self) -> &Jacobian {
        &self.jac
    }

    /// Replans done so far.
    pub fn replans(&self) -> usize {
        self.replans
    }

    /// Explorations done so far.
    pub fn explorations(&self) -> usize {
        self.explorations
    }

    /// Answers one observation. Never panics on bad values and never answers
    /// non-finite poses: every failure becomes a `fail` answer with its reason.
    pub fn step(&mut self, obs: &Observation) -> Answer {
        self.steps += 1;
        match self.step_inner(obs) {
            Ok(a) => a,
            Err(reason) => self.finish(Status::Fail, reason, None, None),
        }
    }

    /// The `fail` answer for an observation that could not be read (a
    /// malformed protocol line, a closed or failed rig).
    pub fn fail(&mut self, reason: String) -> Answer {
        self.steps += 1;
        self.finish(Status::Fail, reason, None, None)
    }

    fn finish(
        &mut self,
        status: Status,
        reason: String,
        e: Option<f64>,
        et: Option<f64>,
    ) -> Answer {
        let g = self
            .grippers
            .unwrap_or([[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]; 2]);
        self.answer(g, g, status, e, et, reason, None)
    }

    #[allow(clippy::too_many_arguments)]
    fn answer(
        &mut self,
        observed: [GripperPose; 2],
        command: [GripperPose; 2],
        status: Status,
        e: Option<f64>,
        et: Option<f64>,
        reason: String,
        prediction_error: Option<f64>,
    ) -> Answer {
        self.history.push(StepRecord {
            step: self.steps,
            grippers: observed,
            command,
            error_mm: e,
            target_error_mm: et,
            waypoint: self.wp,
            action: reason.clone(),
            prediction_error,
        });
        Answer {
            grippers: command,
            status,
            step: self.steps,
            waypoint: self.wp,
            error_mm: e,
            reason,
        }
    }

    fn step_inner(&mut self, obs: &Observation) -> Result<Answer, String> {
        if obs.markers.len() != self.feedback.points() {
            return Err(format!(
                "the observation has {} markers, the model needs {}",
                obs.markers.len(),
                self.feedback.points()
            ));
        }
        if !finite_poses(&obs.grippers) {
            return Err("the observed gripper poses are not finite".into());
        }
        self.grippers = Some(obs.grippers);
        let Some(markers) = self.complete(&obs.markers)? else {
            self.holds += 1;
            if self.holds > self.cfg.max_holds {
                return Err(format!(
                    "markers lost for {} observations in a row (--missing hold)",
                    self.holds
                ));
            }
            let g = obs.grippers;
            return Ok(self.answer(g, g, Status::Move, None, None, "hold".into(), None));
        };
        self.holds = 0;
        let m = self.feedback.measure(&markers).map_err(|e| e.to_string())?;
        if let Some(r) = m.code_ratio.filter(|&r| !(r <= self.cfg.lost_ratio)) {
            return Err(format!(
                "lost: the observed shape's code lies {r:.2} times as far from the training codes as the farthest training code"
            ));
        }
        let pred = self.learn(&m, &obs.grippers);
        self.raw = lasesom_core::flatten(&markers);
        let target = self.waypoints.len() - 1;
        let et = self.err_to(&m.shape, target);
        if self.wp == target && et < self.cfg.tol_mm {
            let r = format!("within {:.2} mm of the target", et);
            return Ok(self.finish(Status::Done, r, Some(et), Some(et)));
        }
        if self.steps >= self.cfg.max_steps {
            return Err(format!(
                "not within {} mm of the target after {} steps ({et:.1} mm)",
                self.cfg.tol_mm, self.steps
            ));
        }
        self.track(&m.shape)?;
        let e = self.err_to(&m.shape, self.wp);
        let (u, action) = self.next_move(&m.shape, &obs.grippers);
        let cmd = self.limit(&obs.grippers, &u);
        if !finite_poses(&cmd) {
            return Err("the step is not finite (a degenerate Jacobian)".into());
        }
        let g = obs.grippers;
        Ok(self.answer(g, cmd, Status::Move, Some(e), Some(et), action.into(), pred))
    }

    /// The complete markers, or `None` to hold.
    fn complete(&self, markers: &[Point]) -> Result<Option<Vec<Point>>, String> {
        let lost = lost_markers(markers);
        if lost.is_empty() {
            return Ok(Some(markers.to_vec()));
        }
        match (self.cfg.missing, self.fill) {
            (Missing::Hold, _) => Ok(None),
            (Missing::Fill, Some(f)) => f
                .fill(markers)
                .map(|r| Some(r.shape))
                .map_err(|e| format!("markers {lost:?} lost and cannot be filled: {e}")),
            _ => Err(format!("markers {lost:?} lost (--missing error)")),
        }
    }

    /// The Broyden update from the last complete observation to this one.
    fn learn(&mut self, m: &Measured, g: &[GripperPose; 2]) -> Option<f64> {
        let pred = self.last.as_ref().map(|(s0, g0)| {
            let ds: Vec<f64> = m.shape.iter().zip(s0).map(|(a, b)| a - b).collect();
            let du = dofs_between(g0, g);
            let du: Vec<f64> = du.iter().zip(&self.units).map(|(d, u)| d / u).collect();
            if du.iter().map(|v| v * v).sum::<f64>().sqrt() < self.cfg.min_update {
                return f64::NAN;
            }
            // an exploratory move sets its column (α = 1)
            let alpha = if self.explored_last {
                1.0
            } else {
                self.cfg.broyden_alpha
            };
            self.jac.broyden(&ds, &du, alpha)
        });
        let pred = pred.filter(|p| !p.is_nan());
        self.last = Some((m.shape.clone(), *g));
        pred
    }
}

fn check_waypoints(w: &[Vec<f64>], dim: usize) -> Result<(), String> {
    if w.is_empty() {
        return Err("no waypoints (the target is the last one)".into());
    }
    for (i, s) in w.iter().enumerate() {
        if s.len() != dim || !s.iter().all(|v| v.is_finite()) {
            return Err(format!(
                "waypoint {i}: expected {dim} finite values, got {} values",
                s.len()
            ));
        }
    }
    Ok(())
}

impl Servo<'_> {
    /// The shape compared with waypoint `k`: the observed markers for the
    /// target under [`ServoConfig::raw_final`], else the feature.
    fn compared<'s>(&'s self, shape: &'s [f64], k: usize) -> &'s [f64] {
        let raw = self.cfg.raw_final && k + 1 == self.waypoints.len();
        if raw && self.raw.len() == shape.len() {
            &self.raw
        } else {
            shape
        }
    }

    fn err_to(&self, shape: &[f64], k: usize) -> f64 {
        1e3 * rms_distance(self.compared(shape, k), &self.waypoints[k])
    }

    /// Takes up waypoint `k`.
    fn take_up(&mut self, shape: &[f64], k: usize) {
        self.wp = k;
        let e = self.err_to(shape, k);
        self.wp_start_err = e;
        self.best = e;
        self.since_best = 0;
    }

    /// Advances past every waypoint within tolerance (never past the target).
    fn advance(&mut self, shape: &[f64]) {
        let last = self.waypoints.len() - 1;
        let mut k = self.wp;
        while k < last && self.err_to(shape, k) < self.cfg.waypoint_tol_mm {
            k += 1;
        }
        if k != self.wp || self.wp_start_err.is_infinite() {
            self.take_up(shape, k);
        }
    }

    /// Waypoint logic: advance, replan when far off, handle a stall.
    fn track(&mut self, shape: &[f64]) -> Result<(), String> {
        self.advance(shape);
        let e = self.err_to(shape, self.wp);
        if e > self.cfg.replan_mm
            && e > 2.0 * self.wp_start_err
            && self.replans < self.cfg.max_replans
        {
            if let Some(plan) = self.replanner.as_mut() {
                let w = plan(shape).map_err(|m| format!("replanning failed: {m}"))?;
                check_waypoints(&w, shape.len()).map_err(|m| format!("replanning: {m}"))?;
                self.waypoints = w;
                self.replans += 1;
                self.wp = 0;
                self.wp_start_err = f64::INFINITY;
                self.advance(shape);
            }
        }
        if self.phase != Phase::Servo {
            return Ok(());
        }
        let e = self.err_to(shape, self.wp);
        if e < 0.98 * self.best {
            self.best = e;
            self.since_best = 0;
            return Ok(());
        }
        self.since_best += 1;
        if self.since_best < self.cfg.stall_steps {
            return Ok(());
        }
        let can_explore = self.explorations < self.cfg.max_explorations;
        let explore_here = self.cfg.stall_explore && self.stall_explored != Some(self.wp);
        if can_explore && (explore_here || self.wp + 1 == self.waypoints.len()) {
            self.explorations += 1;
            self.phase = Phase::Explore(0);
            self.since_best = 0;
            self.stall_explored = Some(self.wp);
        } else if self.wp + 1 < self.waypoints.len() {
            self.take_up(shape, self.wp + 1);
        } else {
            return Err(format!(
                "stalled {e:.1} mm from the target after {} explorations",
                self.explorations
            ));
        }
        Ok(())
    }

    /// The next move (physical DoFs) and what it is.
    fn next_move(&mut self, shape: &[f64], g: &[GripperPose; 2]) -> (Vec<f64>, &'static str) {
        match self.phase {
            Phase::Explore(i) => {
                let mut u = vec![0.0; DOFS];
                let sign = if (i + self.explorations).is_multiple_of(2) {
                    1.0
                } else {
                    -1.0
                };
                u[i] = sign * self.units[i];
                if span(&apply_dofs(g, &u)) > self.cfg.max_span.max(span(g)) {
                    u[i] = -u[i];
                }
                self.phase = if i + 1 == DOFS {
                    Phase::Servo
                } else {
                    Phase::Explore(i + 1)
                };
                if self.phase == Phase::Servo {
                    self.best = self.err_to(shape, self.wp);
                    self.since_best = 0;
                }
                self.explored_last = true;
                (u, "explore")
            }
            Phase::Servo => {
                let goal = &self.waypoints[self.wp];
                let shape = self.compared(shape, self.wp);
                let rms = 1e3 * rms_distance(goal, shape);
                let k = self.cfg.gain * (self.cfg.max_error_mm / rms.max(1e-12)).min(1.0);
                let e: Vec<f64> = goal.iter().zip(shape).map(|(w, s)| k * (w - s)).collect();
                let u = self.jac.dls_step(&e, self.cfg.damping);
                self.explored_last = false;
                let u = u.iter().zip(&self.units).map(|(a, b)| a * b).collect();
                (u, "servo")
            }
        }
    }

    /// The commanded poses: `u` scaled into the per-gripper step limits, then
    /// shortened (bisection on its length) until the span limit holds too.
    pub fn limit(&self, g: &[GripperPose; 2], u: &[f64]) -> [GripperPose; 2] {
        limit_step(&self.cfg, g, u)
    }
}

/// [`Servo::limit`] as a function of the settings: the step `u` (physical
/// DoFs) is scaled as a whole into the per-gripper caps; where it would carry
/// the span beyond the limit, both grippers are pulled back along the line
/// between them by half the excess each (the span constraint as a projection,
/// so the rest of the step survives: a bar held straight can still bend);
/// when that correction breaks a cap, the whole step is shortened by bisection
/// until both hold. The result is finite, within the caps and within
/// `max(max_span, current span)`.
pub fn limit_step(cfg: &ServoConfig, g: &[GripperPose; 2], u: &[f64]) -> [GripperPose; 2] {
    if u.iter().any(|v| !v.is_finite()) {
        return *g;
    }
    let (mt, mr) = (cfg.max_step_mm * 1e-3, cfg.max_step_deg.to_radians());
    let mut s: f64 = 1.0;
    for (t, r) in step_sizes(u) {
        if t > mt {
            s = s.min(mt / t);
        }
        if r > mr {
            s = s.min(mr / r);
        }
    }
    // shrink 1e-9 below the caps so that rounding never crosses them
    let s = s * (1.0 - 1e-9);
    let limit = cfg.max_span.max(span(g));
    let within = |n: &[GripperPose; 2]| {
        step_sizes(&dofs_between(g, n))
            .iter()
            .all(|&(t, r)| t <= mt && r <= mr)
    };
    let candidate = |f: f64| -> [GripperPose; 2] {
        let v: Vec<f64> = u.iter().map(|x| x * s * f).collect();
        project_span(apply_dofs(g, &v), limit)
    };
    let full = candidate(1.0);
    if within(&full) && span(&full) <= limit {
        return full;
    }
    let (mut lo, mut hi) = (0.0, 1.0);
    for _ in 0..40 {
        let mid = 0.5 * (lo + hi);
        let c = candidate(mid);
        if within(&c) && span(&c) <= limit {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    candidate(lo)
}

/// Pulls both grippers towards each other along the line between them until
/// their span is at most `limit` (a hair below, against rounding).
fn project_span(mut n: [GripperPose; 2], limit: f64) -> [GripperPose; 2] {
    let d = span(&n);
    if d <= limit || d == 0.0 {
        return n;
    }
    let excess = d - limit * (1.0 - 1e-12);
    let e: [f64; 3] = std::array::from_fn(|k| (n[1][k] - n[0][k]) / d);
    for (k, ek) in e.iter().enumerate() {
        n[0][k] += 0.5 * excess * ek;
        n[1][k] -= 0.5 * excess * ek;
    }
    n
}

/// The per-gripper translation (mm) and rotation (degrees) between two pose pairs.
pub fn step_taken(a: &[GripperPose; 2], b: &[GripperPose; 2]) -> [(f64, f64); 2] {
    step_sizes(&dofs_between(a, b)).map(|(t, r)| (t * 1e3, r.to_degrees()))
}
