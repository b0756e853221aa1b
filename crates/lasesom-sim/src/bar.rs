//! The foam bar held by two grippers: gripper states, the seven shape classes,
//! continuation along gripper paths, and the class-by-class sample generator.

use crate::geom::{self, qaxis, qmul, Quat};
use crate::newton::{minimize, NewtonOptions, NewtonResult};
use crate::rod::{Pose, Rod, RodParams};
use crate::{seed_for, GenerationReport, SimError};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// Names of the bar classes; the index is the label (Table I order).
pub const BAR_CLASSES: [&str; 7] = [
    "Line",
    "Arch Pos.",
    "Arch Neg.",
    "S Pos.",
    "S Neg.",
    "Helix Pos.",
    "Helix Neg.",
];

/// Samples per class of the paper's data set #1 (Table I), in [`BAR_CLASSES`] order.
pub const BAR_DEFAULT_COUNTS: [usize; 7] = [857, 1038, 1339, 1570, 1482, 1005, 957];

const DEG: f64 = PI / 180.0;

/// The state of the two grippers, in the rig frame (x from gripper A to gripper
/// B, z up). Gripper A sits at `(-d/2, 0, 0)`, B at `(d/2, 0, 0)` with
/// `d = L (1 − compression)`; the bar leaves A along +x.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct GripState {
    /// Fraction by which the ends are pushed together (negative: pulled apart).
    pub compression: f64,
    /// Symmetric pitch (rad): both ends' tangents tilt upward towards the middle
    /// (A's tangent rises, B's descends) — the arch mode and its up/down sense.
    pub arch_tilt: f64,
    /// Antisymmetric pitch (rad): both grippers rotate by this angle about −y, so both
    /// end tangents rise — the S mode (the half near A bulges up when positive).
    pub s_tilt: f64,
    /// Relative twist (rad) of gripper B about the bar axis with respect to A
    /// (A turns by −twist/2, B by +twist/2).
    pub twist: f64,
}

impl GripState {
    /// The two gripper poses for a bar of rest length `length`.
    pub fn poses(&self, length: f64) -> (Pose, Pose) {
        let d = length * (1.0 - self.compression);
        let r0 = rest_frame();
        let ta = self.arch_tilt + self.s_tilt;
        let tb = -self.arch_tilt + self.s_tilt;
        let ra = qmul(
            qaxis([0.0, 1.0, 0.0], -ta),
            qmul(qaxis([1.0, 0.0, 0.0], -0.5 * self.twist), r0),
        );
        let rb = qmul(
            qaxis([0.0, 1.0, 0.0], -tb),
            qmul(qaxis([1.0, 0.0, 0.0], 0.5 * self.twist), r0),
        );
        (
            Pose {
                position: [-0.5 * d, 0.0, 0.0],
                rotation: ra,
            },
            Pose {
                position: [0.5 * d, 0.0, 0.0],
                rotation: rb,
            },
        )
    }

    fn lerp(&self, o: &GripState, t: f64) -> GripState {
        GripState {
            compression: self.compression + t * (o.compression - self.compression),
            arch_tilt: self.arch_tilt + t * (o.arch_tilt - self.arch_tilt),
            s_tilt: self.s_tilt + t * (o.s_tilt - self.s_tilt),
            twist: self.twist + t * (o.twist - self.twist),
        }
    }

    /// Number of continuation steps to go from `self` to `o` safely.
    fn steps_to(&self, o: &GripState) -> usize {
        let s = ((o.compression - self.compression).abs() / 0.015)
            .max((o.arch_tilt - self.arch_tilt).abs() / (3.0 * DEG))
            .max((o.s_tilt - self.s_tilt).abs() / (3.0 * DEG))
            .max((o.twist - self.twist).abs() / 0.25);
        (s.ceil() as usize).max(1)
    }
}

/// Rest material frame: `d3 = +x` (along the bar), `d1 = +z` (the marker face), `d2 = −y`.
pub fn rest_frame() -> Quat {
    qmul(qaxis([0.0, 1.0, 0.0], PI / 2.0), qaxis([0.0, 0.0, 1.0], PI))
}

/// Boundaries between the classes in gripper-state space; they define the class of
/// any gripper state ([`classify_grip`]), in particular the per-frame labels of the
/// trajectories.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default)]
pub struct ClassThresholds {
    /// `|twist|` at or above which the state is a helix (rad).
    pub helix_twist: f64,
    /// `|s_tilt|` at or above which the state is an S (rad).
    pub s_tilt: f64,
    /// Compression at or above which the state is an arch.
    pub arch_compression: f64,
}

impl Default for ClassThresholds {
    fn default() -> Self {
        Self {
            helix_twist: 0.55 * PI,
            s_tilt: 14.0 * DEG,
            arch_compression: 0.03,
        }
    }
}

/// The class (index into [`BAR_CLASSES`]) of a gripper state: helix if twisted
/// enough (sign of the twist), else S if the antisymmetric pitch is large enough
/// (its sign), else arch if compressed enough (sign of the symmetric pitch), else line.
pub fn classify_grip(s: &GripState, th: &ClassThresholds) -> usize {
    if s.twist.abs() >= th.helix_twist {
        if s.twist > 0.0 {
            5
        } else {
            6
        }
    } else if s.s_tilt.abs() >= th.s_tilt {
        if s.s_tilt > 0.0 {
            3
        } else {
            4
        }
    } else if s.compression >= th.arch_compression {
        if s.arch_tilt >= 0.0 {
            1
        } else {
            2
        }
    } else {
        0
    }
}

/// A box of gripper states: `[low, high]` per parameter (angles in radians).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GripRegion {
    /// Compression range.
    pub compression: [f64; 2],
    /// Symmetric pitch range (rad).
    pub arch_tilt: [f64; 2],
    /// Antisymmetric pitch range (rad).
    pub s_tilt: [f64; 2],
    /// Twist range (rad).
    pub twist: [f64; 2],
}

impl GripRegion {
    fn lo(&self) -> [f64; 4] {
        [
            self.compression[0],
            self.arch_tilt[0],
            self.s_tilt[0],
            self.twist[0],
        ]
    }
    fn hi(&self) -> [f64; 4] {
        [
            self.compression[1],
            self.arch_tilt[1],
            self.s_tilt[1],
            self.twist[1],
        ]
    }
    /// A uniform random state in the box.
    pub fn sample_state(&self, rng: &mut ChaCha8Rng) -> GripState {
        self.sample(rng)
    }
    fn sample(&self, rng: &mut ChaCha8Rng) -> GripState {
        let (lo, hi) = (self.lo(), self.hi());
        let v: [f64; 4] = std::array::from_fn(|k| {
            if hi[k] > lo[k] {
                rng.random_range(lo[k]..=hi[k])
            } else {
                lo[k]
            }
        });
        from_arr(v)
    }
    /// A reflected random-walk step of relative size `step` (fraction of each range).
    fn walk(&self, s: &GripState, step: f64, rng: &mut ChaCha8Rng) -> GripState {
        let (lo, hi) = (self.lo(), self.hi());
        let cur = to_arr(s);
        let n = Normal::new(0.0, 1.0).expect("unit normal");
        let v: [f64; 4] = std::array::from_fn(|k| {
            let w = hi[k] - lo[k];
            if w <= 0.0 {
                return lo[k];
            }
            let mut x = cur[k] + step * w * n.sample(rng);
            for _ in 0..4 {
                if x < lo[k] {
                    x = 2.0 * lo[k] - x;
                }
                if x > hi[k] {
                    x = 2.0 * hi[k] - x;
                }
            }
            x.clamp(lo[k], hi[k])
        });
        from_arr(v)
    }
}

fn to_arr(s: &GripState) -> [f64; 4] {
    [s.compression, s.arch_tilt, s.s_tilt, s.twist]
}
fn from_arr(v: [f64; 4]) -> GripState {
    GripState {
        compression: v[0],
        arch_tilt: v[1],
        s_tilt: v[2],
        twist: v[3],
    }
}

/// The default gripper-state box of each class (in [`BAR_CLASSES`] order). Each box
/// lies inside its class of [`classify_grip`] with the default thresholds.
pub fn default_regions() -> Vec<GripRegion> {
    let r = |c: [f64; 2], a: [f64; 2], s: [f64; 2], t: [f64; 2]| GripRegion {
        compression: c,
        arch_tilt: [a[0] * DEG, a[1] * DEG],
        s_tilt: [s[0] * DEG, s[1] * DEG],
        twist: t,
    };
    let tw = [-0.15, 0.15];
    vec![
        r([-0.003, 0.004], [-3.0, 3.0], [-4.0, 4.0], tw),
        r([0.06, 0.35], [4.0, 15.0], [-5.0, 5.0], tw),
        r([0.06, 0.35], [-15.0, -4.0], [-5.0, 5.0], tw),
        r([0.02, 0.12], [-2.0, 2.0], [20.0, 38.0], tw),
        r([0.02, 0.12], [-2.0, 2.0], [-38.0, -20.0], tw),
        r(
            [0.15, 0.40],
            [4.0, 12.0],
            [-5.0, 5.0],
            [0.75 * PI, 1.6 * PI],
        ),
        r(
            [0.15, 0.40],
            [4.0, 12.0],
            [-5.0, 5.0],
            [-1.6 * PI, -0.75 * PI],
        ),
    ]
}

/// Settings of the bar data set. All lengths in metres, angles in radians.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default)]
pub struct BarConfig {
    /// The rod.
    pub rod: RodParams,
    /// Markers per shape.
    pub markers: usize,
    /// Samples per class, in [`BAR_CLASSES`] order.
    pub counts: Vec<usize>,
    /// Standard deviation of the Gaussian marker noise, per coordinate (m).
    pub noise_std: f64,
    /// Largest rotation angle of the random rigid pose of the rig per sample (rad).
    pub rig_rotation: f64,
    /// Largest translation (per axis) of the random rigid pose per sample (m).
    pub rig_translation: f64,
    /// Consecutive samples per continuation chain (a chain is a continuous manipulation
    /// inside one class, like a motion-capture take).
    pub samples_per_chain: usize,
    /// Random-walk step between consecutive samples of a chain, as a fraction of each range.
    pub walk_step: f64,
    /// Gripper-state box of each class.
    pub regions: Vec<GripRegion>,
    /// Class boundaries in gripper-state space.
    pub thresholds: ClassThresholds,
    /// Equilibrium solver (its `tol` is the residual-force tolerance in N).
    pub newton: NewtonOptions,
    /// Redraws in a row after which a chain restarts from the straight bar.
    pub max_redraws: usize,
    /// Seed of everything random.
    pub seed: u64,
}

impl Default for BarConfig {
    fn default() -> Self {
        Self {
            rod: RodParams::default(),
            markers: 8,
            counts: BAR_DEFAULT_COUNTS.to_vec(),
            noise_std: 0.0015,
            rig_rotation: 5.0 * DEG,
            rig_translation: 0.02,
            samples_per_chain: 40,
            walk_step: 0.12,
            regions: default_regions(),
            thresholds: ClassThresholds::default(),
            newton: NewtonOptions::default(),
            max_redraws: 30,
            seed: 1,
        }
    }
}

impl BarConfig {
    /// Checks the settings.
    ///
    /// # Errors
    /// [`SimError::Config`] naming the bad field.
    pub fn validate(&self) -> Result<(), SimError> {
        self.rod.validate().map_err(SimError::Config)?;
        if self.markers < 2 {
            return Err(SimError::Config(format!(
                "bar.markers must be at least 2, got {}",
                self.markers
            )));
        }
        if self.counts.len() != BAR_CLASSES.len() || self.regions.len() != BAR_CLASSES.len() {
            return Err(SimError::Config(format!(
                "bar.counts and bar.regions need {} entries (one per class), got {} and {}",
                BAR_CLASSES.len(),
                self.counts.len(),
                self.regions.len()
            )));
        }
        if !(self.noise_std >= 0.0) || !(self.rig_rotation >= 0.0) || !(self.rig_translation >= 0.0)
        {
            return Err(SimError::Config(
                "bar.noise_std, rig_rotation and rig_translation must be non-negative".into(),
            ));
        }
        if self.samples_per_chain == 0 {
            return Err(SimError::Config(
                "bar.samples_per_chain must be positive".into(),
            ));
        }
        if !(self.newton.tol > 0.0) {
            return Err(SimError::Config(format!(
                "bar.newton.tol must be positive, got {}",
                self.newton.tol
            )));
        }
        for (k, r) in self.regions.iter().enumerate() {
            let (lo, hi) = (r.lo(), r.hi());
            if (0..4).any(|i| !(lo[i] <= hi[i])) {
                return Err(SimError::Config(format!(
                    "bar.regions[{k}] ({}) has a low bound above its high bound",
                    BAR_CLASSES[k]
                )));
            }
            for corner in [lo, hi] {
                let c = classify_grip(&from_arr(corner), &self.thresholds);
                if c != k {
                    return Err(SimError::Config(format!(
                        "bar.regions[{k}] ({}) reaches into class {} of the thresholds",
                        BAR_CLASSES[k], BAR_CLASSES[c]
                    )));
                }
            }
        }
        Ok(())
    }
}

/// Why a sample was rejected and re-drawn.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Rejection {
    /// The residual force stayed above tolerance.
    NotConverged,
    /// The equilibrium is unstable (indefinite Hessian).
    Unstable,
    /// The bar buckled into another class's mode.
    WrongMode,
    /// Non-adjacent parts of the bar came closer than its thickness.
    SelfContact,
    /// The centre-line length drifted by more than 1 %.
    Length,
}

/// Geometric test that a solved bar shows the mode of class `class` (rig frame,
/// centre line): line: within 2 cm of the chord; arch: mid-point 2 cm above/below
/// the ends and nearly planar; S: the half next to gripper A bulges at least 5 mm
/// up (Pos.) or down (Neg.) and the other half the other way (an inflection), nearly
/// planar; helix: at least 8 mm RMS out of its best-fit plane, with the handedness
/// ([`handedness`]) of the class (Pos. right-handed).
pub fn mode_matches(rod: &Rod, class: usize) -> bool {
    let n = rod.segments();
    let mid = rod.x[n / 2];
    let max_y = rod.x.iter().map(|x| x[1].abs()).fold(0.0, f64::max);
    let max_z = rod.x.iter().map(|x| x[2].abs()).fold(0.0, f64::max);
    let first = &rod.x[..=n / 2];
    let second = &rod.x[n / 2..];
    let zmax = |v: &[[f64; 3]]| v.iter().map(|x| x[2]).fold(f64::NEG_INFINITY, f64::max);
    let zmin = |v: &[[f64; 3]]| v.iter().map(|x| x[2]).fold(f64::INFINITY, f64::min);
    let planar = out_of_plane_rms(&rod.x) < 0.004;
    match class {
        0 => max_y < 0.02 && max_z < 0.02,
        1 => mid[2] > 0.02 && planar,
        2 => mid[2] < -0.02 && planar,
        3 => zmax(first) > 0.005 && zmin(second) < -0.005 && planar && max_y < 0.02,
        4 => zmin(first) < -0.005 && zmax(second) > 0.005 && planar && max_y < 0.02,
        5 | 6 => {
            let sign = if class == 5 { 1.0 } else { -1.0 };
            out_of_plane_rms(&rod.x) > 0.008 && sign * handedness(&rod.x) > 0.0
        }
        _ => false,
    }
}

/// RMS distance of points from their best-fit plane (m): the smallest principal
/// standard deviation.
pub fn out_of_plane_rms(x: &[[f64; 3]]) -> f64 {
    let n = x.len() as f64;
    let c: [f64; 3] = std::array::from_fn(|k| x.iter().map(|p| p[k]).sum::<f64>() / n);
    let mut m = nalgebra::Matrix3::<f64>::zeros();
    for p in x {
        let d = nalgebra::Vector3::new(p[0] - c[0], p[1] - c[1], p[2] - c[2]);
        m += d * d.transpose();
    }
    let e = nalgebra::SymmetricEigen::new(m / n);
    e.eigenvalues.min().max(0.0).sqrt()
}

/// Discrete total torsion sign of a polyline: `Σ ((e_i × e_{i+1}) · e_{i+2})` over
/// consecutive edges, positive for a right-handed coil.
pub fn handedness(x: &[[f64; 3]]) -> f64 {
    let e: Vec<[f64; 3]> = x.windows(2).map(|w| geom::sub(w[1], w[0])).collect();
    e.windows(3)
        .map(|w| geom::dot(geom::cross(w[0], w[1]), w[2]))
        .sum()
}

/// Outcome of one continuation step.
#[derive(Clone, Debug, Default)]
pub struct StepStats {
    /// Newton iterations spent.
    pub iterations: usize,
    /// Final solve.
    pub last: NewtonResult,
}

/// Moves the grippers from `from` to `to` in sub-steps, solving each equilibrium
/// from the previous one; halves a sub-step that does not converge (up to 4 times).
/// Returns `None` when it gives up (the rod is then in an unspecified state).
pub fn continue_to(
    rod: &mut Rod,
    from: &GripState,
    to: &GripState,
    opt: &NewtonOptions,
) -> Option<StepStats> {
    let mut stats = StepStats::default();
    let n = from.steps_to(to);
    let mut t0 = 0.0;
    let mut dt = 1.0 / n as f64;
    let mut halvings = 0;
    while t0 < 1.0 - 1e-12 {
        let t1 = (t0 + dt).min(1.0);
        let s = from.lerp(to, t1);
        let (a, b) = s.poses(rod.params.length);
        let backup = rod.clone();
        rod.move_grippers(a, Some(b));
        let mut r = minimize(rod, opt);
        stats.iterations += r.iterations;
        if r.converged && !r.stable {
            // a saddle reached along a symmetric path: nudge off it and re-solve
            perturb(rod, 1e-3);
            r = minimize(rod, opt);
            stats.iterations += r.iterations;
        }
        if r.converged {
            stats.last = r;
            t0 = t1;
        } else {
            *rod = backup;
            halvings += 1;
            if halvings > 4 {
                return None;
            }
            dt *= 0.5;
        }
    }
    Some(stats)
}

/// Displaces the interior nodes by a fixed smooth pattern of amplitude `amp` (m),
/// breaking symmetries that leave the solver on a saddle.
pub fn perturb(rod: &mut Rod, amp: f64) {
    let n = rod.segments();
    for i in 1..n {
        let s = i as f64 / n as f64;
        let w = (PI * s).sin();
        rod.x[i][1] += amp * w * (1.0 + (7.3 * s).sin()) * 0.5;
        rod.x[i][2] += amp * w * (2.1 * s).cos() * 0.5;
    }
}

/// A straight bar between the grippers of the neutral state.
pub fn neutral_bar(params: &RodParams) -> Rod {
    let (a, _) = GripState::default().poses(params.length);
    Rod::straight(params.clone(), a, true)
}

/// Goes from the neutral straight bar to `target`: first the pitches (they bias the
/// buckling sense), then the compression, then the twist (so that helices grow out
/// of a biased arch).
pub fn ramp_from_straight(rod: &mut Rod, target: &GripState, opt: &NewtonOptions) -> Option<usize> {
    let tilt = GripState {
        arch_tilt: target.arch_tilt,
        s_tilt: target.s_tilt,
        ..GripState::default()
    };
    let comp = GripState {
        twist: 0.0,
        ..*target
    };
    let a = continue_to(rod, &GripState::default(), &tilt, opt)?;
    let b = continue_to(rod, &tilt, &comp, opt)?;
    let c = continue_to(rod, &comp, target, opt)?;
    Some(a.iterations + b.iterations + c.iterations)
}

/// Checks a solved bar against the physical criteria; `Ok` with the clearance ratio
/// and relative length error.
pub fn check_bar(
    rod: &Rod,
    r: &NewtonResult,
    class: Option<usize>,
) -> Result<(f64, f64), Rejection> {
    if !r.converged {
        return Err(Rejection::NotConverged);
    }
    if !r.stable {
        return Err(Rejection::Unstable);
    }
    let len_err = (rod.centerline_length() - rod.params.length).abs() / rod.params.length;
    if len_err > 0.01 {
        return Err(Rejection::Length);
    }
    let clearance = rod.min_self_distance() / rod.params.thickness;
    if clearance <= 1.0 {
        return Err(Rejection::SelfContact);
    }
    if let Some(c) = class {
        if !mode_matches(rod, c) {
            return Err(Rejection::WrongMode);
        }
    }
    Ok((clearance, len_err))
}

/// Applies a random rigid pose (rotation up to `max_angle`, translation up to
/// `max_shift` per axis) and Gaussian noise to clean markers.
///
/// # Shapes
/// `markers` is `q × 3`; so is the result.
pub fn observe(
    markers: &[[f64; 3]],
    max_angle: f64,
    max_shift: f64,
    noise: f64,
    rng: &mut ChaCha8Rng,
) -> Vec<[f64; 3]> {
    let n = Normal::new(0.0, 1.0).expect("unit normal");
    let axis = loop {
        let v = [n.sample(rng), n.sample(rng), n.sample(rng)];
        let l = geom::norm(v);
        if l > 1e-6 {
            break geom::scale(v, 1.0 / l);
        }
    };
    let ang = if max_angle > 0.0 {
        rng.random_range(0.0..=max_angle)
    } else {
        0.0
    };
    let q = qaxis(axis, ang);
    let t: [f64; 3] = std::array::from_fn(|_| {
        if max_shift > 0.0 {
            rng.random_range(-max_shift..=max_shift)
        } else {
            0.0
        }
    });
    markers
        .iter()
        .map(|m| {
            let p = geom::add(geom::qrot(q, *m), t);
            std::array::from_fn(|k| p[k] + noise * n.sample(rng))
        })
        .collect()
}

/// One accepted bar sample.
#[derive(Clone, Debug)]
struct BarSample {
    observed: Vec<[f64; 3]>,
    clean: Vec<[f64; 3]>,
    grip: GripState,
    residual: f64,
}

/// The generated bar data set (rig frame before the random pose; metres).
#[derive(Clone, Debug)]
pub struct BarSet {
    /// Observed markers (`p × q × 3`): random rig pose and noise applied.
    pub shapes: Vec<Vec<[f64; 3]>>,
    /// The same markers without pose or noise (rig frame).
    pub clean: Vec<Vec<[f64; 3]>>,
    /// Class of each shape (index into `classes`).
    pub labels: Vec<usize>,
    /// Class names ([`BAR_CLASSES`]).
    pub classes: Vec<String>,
    /// Gripper state of each shape.
    pub grip: Vec<GripState>,
    /// Equilibrium residual force of each shape (N).
    pub residuals: Vec<f64>,
    /// What the generator did.
    pub report: GenerationReport,
}

pub(crate) fn count(rep: &mut GenerationReport, why: Rejection) {
    match why {
        Rejection::NotConverged => rep.redrawn_not_converged += 1,
        Rejection::Unstable => rep.redrawn_unstable += 1,
        Rejection::WrongMode => rep.redrawn_wrong_mode += 1,
        Rejection::SelfContact => rep.redrawn_self_contact += 1,
        Rejection::Length => rep.redrawn_length += 1,
    }
}

pub(crate) fn record(rep: &mut GenerationReport, r: &NewtonResult, clearance: f64, len_err: f64) {
    rep.samples += 1;
    rep.max_residual = rep.max_residual.max(r.residual);
    rep.min_clearance = rep.min_clearance.min(clearance);
    rep.max_length_error = rep.max_length_error.max(len_err);
}

/// Runs one chain of `n` samples of class `class`.
fn run_chain(
    cfg: &BarConfig,
    class: usize,
    n: usize,
    seed: u64,
    progress: &(dyn Fn(u64) + Sync),
) -> Result<(Vec<BarSample>, GenerationReport), SimError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let region = cfg.regions[class];
    let opt = cfg.newton.clone();
    let mut rep = GenerationReport::new();
    let mut out = Vec::with_capacity(n);
    let mut rod = neutral_bar(&cfg.rod);
    let mut state = GripState::default();
    let mut fails = 0usize;
    let mut restarts = 0usize;
    let mut started = false;
    while out.len() < n {
        rep.attempts += 1;
        let (target, from_rod) = if started {
            (region.walk(&state, cfg.walk_step, &mut rng), rod.clone())
        } else {
            (region.sample(&mut rng), neutral_bar(&cfg.rod))
        };
        let mut trial = from_rod;
        let res = if started {
            continue_to(&mut trial, &state, &target, &opt).map(|s| (s.last, s.iterations))
        } else {
            ramp_from_straight(&mut trial, &target, &opt).map(|it| (minimize(&mut trial, &opt), it))
        };
        let verdict = match &res {
            None => Err(Rejection::NotConverged),
            Some((r, it)) => {
                rep.newton_iterations += *it as u64;
                check_bar(&trial, r, Some(class))
            }
        };
        match verdict {
            Ok((clear, len_err)) => {
                let (r, _) = res.expect("checked");
                record(&mut rep, &r, clear, len_err);
                let clean = trial.markers(cfg.markers);
                let observed = observe(
                    &clean,
                    cfg.rig_rotation,
                    cfg.rig_translation,
                    cfg.noise_std,
                    &mut rng,
                );
                out.push(BarSample {
                    observed,
                    clean,
                    grip: target,
                    residual: r.residual,
                });
                rod = trial;
                state = target;
                started = true;
                fails = 0;
                progress(1);
            }
            Err(why) => {
                count(&mut rep, why);
                fails += 1;
                if fails >= cfg.max_redraws {
                    started = false;
                    fails = 0;
                    restarts += 1;
                    rep.chain_restarts += 1;
                    if restarts > 20 {
                        return Err(SimError::Generation(format!(
                            "class {} keeps failing: {} redraws in a chain, last reason {why:?}; check bar.regions[{class}]",
                            BAR_CLASSES[class], rep.redrawn_total()
                        )));
                    }
                }
            }
        }
    }
    Ok((out, rep))
}

/// Generates the bar data set: for each class, chains of continuous manipulation
/// inside the class's gripper-state box, each sample an equilibrium checked for
/// residual force, stability, self-contact, length and mode (else re-drawn and counted).
/// Chains run in parallel; every chain is seeded from `(seed, class, chain)` so the
/// result does not depend on the number of threads. Shapes are ordered class by class.
///
/// `progress` receives one increment per accepted sample.
///
/// # Errors
/// [`SimError::Config`] for bad settings, [`SimError::Generation`] when a class's
/// chains keep failing.
pub fn generate_bar(cfg: &BarConfig, progress: &(dyn Fn(u64) + Sync)) -> Result<BarSet, SimError> {
    cfg.validate()?;
    let t0 = std::time::Instant::now();
    let mut jobs = Vec::new();
    for (class, &cnt) in cfg.counts.iter().enumerate() {
        let chains = cnt.div_ceil(cfg.samples_per_chain);
        for c in 0..chains {
            let n = cfg.samples_per_chain.min(cnt - c * cfg.samples_per_chain);
            jobs.push((class, c, n));
        }
    }
    let results: Vec<Result<(Vec<BarSample>, GenerationReport), SimError>> = jobs
        .par_iter()
        .map(|&(class, c, n)| {
            run_chain(
                cfg,
                class,
                n,
                seed_for(cfg.seed, &[1, class as u64, c as u64]),
                progress,
            )
        })
        .collect();
    let mut set = BarSet {
        shapes: Vec::new(),
        clean: Vec::new(),
        labels: Vec::new(),
        classes: BAR_CLASSES.iter().map(|s| s.to_string()).collect(),
        grip: Vec::new(),
        residuals: Vec::new(),
        report: GenerationReport::new(),
    };
    for (res, &(class, _, _)) in results.into_iter().zip(&jobs) {
        let (samples, rep) = res?;
        set.report.merge(&rep);
        for s in samples {
            set.shapes.push(s.observed);
            set.clean.push(s.clean);
            set.labels.push(class);
            set.grip.push(s.grip);
            set.residuals.push(s.residual);
        }
    }
    set.report.elapsed_s = t0.elapsed().as_secs_f64();
    Ok(set)
}
