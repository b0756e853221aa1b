//! The foam bar held by two grippers: gripper states, the seven shape classes,
//! continuation along gripper paths, and the class-by-class sample generator.

use crate::geom::{self, qaxis, qmul, Quat};
use crate::newton::{minimize, NewtonOptions, NewtonResult};
use crate::rod::{MarkerFace, Pose, Rod, RodParams};
use crate::walk;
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
/// B, z up). Gripper A sits at `(-d/2, 0, 0)`, B at `(d/2, lateral, vertical)` with
/// `d = L (1 − compression)`; the bar leaves A along +x. The offsets and `yaw` move
/// gripper B alone, so the rig is asymmetric; they do not enter the class
/// ([`classify_grip`]), as an operator labels by the intended deformation.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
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
    /// Lateral offset (m, along y) of gripper B.
    pub lateral: f64,
    /// Vertical offset (m, along z) of gripper B.
    pub vertical: f64,
    /// Yaw (rad, about z) of gripper B alone.
    pub yaw: f64,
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
            qaxis([0.0, 0.0, 1.0], self.yaw),
            qmul(
                qaxis([0.0, 1.0, 0.0], -tb),
                qmul(qaxis([1.0, 0.0, 0.0], 0.5 * self.twist), r0),
            ),
        );
        (
            Pose {
                position: [-0.5 * d, 0.0, 0.0],
                rotation: ra,
            },
            Pose {
                position: [0.5 * d, self.lateral, self.vertical],
                rotation: rb,
            },
        )
    }

    /// The state a fraction `t` of the way from `self` to `o` (componentwise linear).
    pub fn lerp(&self, o: &GripState, t: f64) -> GripState {
        let (a, b) = (to_arr(self), to_arr(o));
        from_arr(std::array::from_fn(|k| a[k] + t * (b[k] - a[k])))
    }

    /// Number of continuation steps to go from `self` to `o` safely.
    fn steps_to(&self, o: &GripState) -> usize {
        let (a, b) = (to_arr(self), to_arr(o));
        let s = (0..GRIP_DIMS)
            .map(|k| (b[k] - a[k]).abs() / STEP_SCALE[k])
            .fold(0.0, f64::max);
        (s.ceil() as usize).max(1)
    }
}

/// Number of gripper-state parameters ([`GripState`] fields in order).
pub const GRIP_DIMS: usize = 7;

/// Largest change of each gripper-state parameter per continuation sub-step.
const STEP_SCALE: [f64; GRIP_DIMS] = [0.015, 3.0 * DEG, 3.0 * DEG, 0.25, 0.01, 0.01, 3.0 * DEG];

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
            arch_compression: 0.012,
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
#[serde(default)]
pub struct GripRegion {
    /// Compression range.
    pub compression: [f64; 2],
    /// Symmetric pitch range (rad).
    pub arch_tilt: [f64; 2],
    /// Antisymmetric pitch range (rad).
    pub s_tilt: [f64; 2],
    /// Twist range (rad).
    pub twist: [f64; 2],
    /// Lateral offset range of gripper B (m).
    pub lateral: [f64; 2],
    /// Vertical offset range of gripper B (m).
    pub vertical: [f64; 2],
    /// Yaw range of gripper B (rad).
    pub yaw: [f64; 2],
}

impl Default for GripRegion {
    fn default() -> Self {
        Self {
            compression: [0.0; 2],
            arch_tilt: [0.0; 2],
            s_tilt: [0.0; 2],
            twist: [0.0; 2],
            lateral: [0.0; 2],
            vertical: [0.0; 2],
            yaw: [0.0; 2],
        }
    }
}

impl GripRegion {
    fn lo(&self) -> [f64; GRIP_DIMS] {
        [
            self.compression[0],
            self.arch_tilt[0],
            self.s_tilt[0],
            self.twist[0],
            self.lateral[0],
            self.vertical[0],
            self.yaw[0],
        ]
    }
    fn hi(&self) -> [f64; GRIP_DIMS] {
        [
            self.compression[1],
            self.arch_tilt[1],
            self.s_tilt[1],
            self.twist[1],
            self.lateral[1],
            self.vertical[1],
            self.yaw[1],
        ]
    }
    /// The centre of the box.
    pub fn centre(&self) -> GripState {
        let (lo, hi) = (self.lo(), self.hi());
        from_arr(std::array::from_fn(|k| 0.5 * (lo[k] + hi[k])))
    }
    /// A uniform random state in the box.
    pub fn sample_state(&self, rng: &mut ChaCha8Rng) -> GripState {
        self.sample(rng)
    }
    fn sample(&self, rng: &mut ChaCha8Rng) -> GripState {
        from_arr(walk::uniform(&self.lo(), &self.hi(), rng))
    }
    /// A reflected random-walk step of relative size `step` (fraction of each range).
    fn walk(&self, s: &GripState, step: f64, rng: &mut ChaCha8Rng) -> GripState {
        from_arr(walk::reflected_step(
            &to_arr(s),
            &self.lo(),
            &self.hi(),
            step,
            rng,
        ))
    }
}

fn to_arr(s: &GripState) -> [f64; GRIP_DIMS] {
    [
        s.compression,
        s.arch_tilt,
        s.s_tilt,
        s.twist,
        s.lateral,
        s.vertical,
        s.yaw,
    ]
}
fn from_arr(v: [f64; GRIP_DIMS]) -> GripState {
    GripState {
        compression: v[0],
        arch_tilt: v[1],
        s_tilt: v[2],
        twist: v[3],
        lateral: v[4],
        vertical: v[5],
        yaw: v[6],
    }
}

/// The default gripper-state box of each class (in [`BAR_CLASSES`] order). The
/// boxes meet at the class borders of [`classify_grip`] (default thresholds) and
/// reach a little across them (line ↔ arch at 1.2 % compression, line/arch ↔ S at
/// 14° antisymmetric pitch, arch ↔ helix at 0.55π twist, arch Pos. ↔ Neg. near
/// zero pitch), so transitional shapes occur; a sample is labelled by its gripper
/// state, not by the box it was drawn from. The bands are narrow enough that about
/// 4 % of the shapes are ambiguous (the regenerated set's `simulation.json` has
/// the count): in a first design each box spread far across its borders (line up
/// to 4.5 % compression, arches up to ±17° S pitch and ±0.6 rad twist), which made
/// 21 % of the shapes ambiguous, capped every classifier near 0.87 and said more
/// about the label noise than about the shape spaces. Arch Pos. starts at 2.5°
/// pitch because gravity buckles a bar pushed with less down (a shape labelled
/// Pos. that arches down is ambiguous). Every box has the same asymmetric-rig
/// spread of gripper B: ±15 mm lateral and vertical offset, ±6° yaw.
pub fn default_regions() -> Vec<GripRegion> {
    let r = |c: [f64; 2], a: [f64; 2], s: [f64; 2], t: [f64; 2]| GripRegion {
        compression: c,
        arch_tilt: [a[0] * DEG, a[1] * DEG],
        s_tilt: [s[0] * DEG, s[1] * DEG],
        twist: t,
        lateral: [-0.015, 0.015],
        vertical: [-0.015, 0.015],
        yaw: [-6.0 * DEG, 6.0 * DEG],
    };
    let (line_tw, arch_tw) = ([-0.3, 0.3], [-0.25, 0.25]);
    vec![
        r([-0.01, 0.013], [-3.0, 3.0], [-6.0, 6.0], line_tw),
        r([0.01, 0.35], [2.5, 15.0], [-10.0, 10.0], arch_tw),
        r([0.01, 0.35], [-15.0, -0.5], [-10.0, 10.0], arch_tw),
        r([0.0, 0.08], [-3.0, 3.0], [13.0, 38.0], line_tw),
        r([0.0, 0.08], [-3.0, 3.0], [-38.0, -13.0], line_tw),
        r(
            [0.15, 0.40],
            [4.0, 12.0],
            [-5.0, 5.0],
            [0.53 * PI, 1.6 * PI],
        ),
        r(
            [0.15, 0.40],
            [4.0, 12.0],
            [-5.0, 5.0],
            [-1.6 * PI, -0.53 * PI],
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
    /// The face the markers are glued to.
    #[serde(skip_serializing_if = "MarkerFace::is_top")]
    pub marker_face: MarkerFace,
    /// Samples per class, in [`BAR_CLASSES`] order.
    pub counts: Vec<usize>,
    /// Standard deviation of the Gaussian marker noise, per coordinate (m).
    pub noise_std: f64,
    /// Largest rotation angle of the random rigid pose of the rig per sample (rad).
    pub rig_rotation: f64,
    /// Largest translation (per axis) of the random rigid pose per sample (m).
    pub rig_translation: f64,
    /// Probability that a marker is lost in a frame (occlusion); lost markers are
    /// NaN in the observed shapes. Drawn from a stream of its own, so the rate
    /// does not change the other samples.
    pub dropout: f64,
    /// Relative spread of the bar's rest length: each chain draws its length
    /// uniformly in `rod.length · (1 ± length_jitter)` (0: every bar equal).
    pub length_jitter: f64,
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
            marker_face: MarkerFace::Top,
            counts: BAR_DEFAULT_COUNTS.to_vec(),
            noise_std: 0.0015,
            rig_rotation: 5.0 * DEG,
            rig_translation: 0.02,
            dropout: 0.0,
            length_jitter: 0.0,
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
        if !(0.0..1.0).contains(&self.dropout) {
            return Err(SimError::Config(format!(
                "bar.dropout must be in [0, 1), got {}",
                self.dropout
            )));
        }
        if !(0.0..0.5).contains(&self.length_jitter) {
            return Err(SimError::Config(format!(
                "bar.length_jitter must be in [0, 0.5), got {}",
                self.length_jitter
            )));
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
            if (0..GRIP_DIMS).any(|i| !(lo[i] <= hi[i])) {
                return Err(SimError::Config(format!(
                    "bar.regions[{k}] ({}) has a low bound above its high bound",
                    BAR_CLASSES[k]
                )));
            }
            let c = classify_grip(&r.centre(), &self.thresholds);
            if c != k {
                return Err(SimError::Config(format!(
                    "bar.regions[{k}] ({}) is centred in class {} of the thresholds",
                    BAR_CLASSES[k], BAR_CLASSES[c]
                )));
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

/// Geometric test that a solved bar shows the mode of class `class` (rig axes,
/// centre line measured from the chord between the gripped ends, so offsets of
/// gripper B do not count): line: within 2 cm of the chord; arch: mid-point 2 cm
/// above/below the chord and nearly planar; S: the half next to gripper A bulges
/// at least 5 mm up (Pos.) or down (Neg.) and the other half the other way (an
/// inflection), nearly planar; helix: at least 8 mm RMS out of its best-fit plane,
/// with the handedness ([`handedness`]) of the class (Pos. right-handed).
///
/// The generator keeps samples that fail it and counts them as ambiguous.
pub fn mode_matches(rod: &Rod, class: usize) -> bool {
    let n = rod.segments();
    let d = chord_offsets(&rod.x);
    let mid = d[n / 2];
    let max_y = d.iter().map(|x| x[1].abs()).fold(0.0, f64::max);
    let max_z = d.iter().map(|x| x[2].abs()).fold(0.0, f64::max);
    let first = &d[..=n / 2];
    let second = &d[n / 2..];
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

/// Offsets of polyline nodes from the chord between its ends, node `i` of `n`
/// against the chord point at fraction `i / n`.
///
/// # Shapes
/// `x` is `(n + 1) × 3`; so is the result.
pub fn chord_offsets(x: &[[f64; 3]]) -> Vec<[f64; 3]> {
    let n = (x.len().max(2) - 1) as f64;
    let (a, b) = (x[0], x[x.len() - 1]);
    x.iter()
        .enumerate()
        .map(|(i, p)| {
            let t = i as f64 / n;
            std::array::from_fn(|k| p[k] - (a[k] + t * (b[k] - a[k])))
        })
        .collect()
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

/// Replaces each marker by NaN with probability `rate` (a lost marker).
///
/// # Shapes
/// `markers` is `q × 3`, changed in place.
pub fn drop_markers(markers: &mut [[f64; 3]], rate: f64, rng: &mut ChaCha8Rng) {
    if rate <= 0.0 {
        return;
    }
    for m in markers.iter_mut() {
        if rng.random::<f64>() < rate {
            *m = [f64::NAN; 3];
        }
    }
}

/// One accepted bar sample.
#[derive(Clone, Debug)]
struct BarSample {
    observed: Vec<[f64; 3]>,
    clean: Vec<[f64; 3]>,
    grip: GripState,
    label: usize,
    ambiguous: bool,
    residual: f64,
}

/// The generated bar data set (rig frame before the random pose; metres).
#[derive(Clone, Debug)]
pub struct BarSet {
    /// Observed markers (`p × q × 3`): random rig pose and noise applied, lost
    /// markers NaN (see [`BarConfig::dropout`]).
    pub shapes: Vec<Vec<[f64; 3]>>,
    /// The same markers without pose, noise or dropouts (rig frame).
    pub clean: Vec<Vec<[f64; 3]>>,
    /// Class of each shape's gripper state ([`classify_grip`]; index into `classes`).
    pub labels: Vec<usize>,
    /// Class names ([`BAR_CLASSES`]).
    pub classes: Vec<String>,
    /// Gripper state of each shape.
    pub grip: Vec<GripState>,
    /// Chain of each shape (0, 1, …; a chain is one continuous manipulation).
    pub groups: Vec<usize>,
    /// The class whose gripper box the chain was drawn from.
    pub chain_class: Vec<usize>,
    /// Rest length of each shape's bar (m).
    pub lengths: Vec<f64>,
    /// True where the shape does not show the mode of its label ([`mode_matches`]):
    /// a transitional or ambiguous shape, kept with its gripper-state label.
    pub ambiguous: Vec<bool>,
    /// Equilibrium residual force of each shape (N).
    pub residuals: Vec<f64>,
    /// What the generator did.
    pub report: GenerationReport,
}

impl BarSet {
    /// Per class (in [`BAR_CLASSES`] order): samples, and how many of them are ambiguous.
    pub fn class_counts(&self) -> Vec<ClassCount> {
        (0..self.classes.len())
            .map(|c| ClassCount {
                class: self.classes[c].clone(),
                samples: self.labels.iter().filter(|&&l| l == c).count(),
                ambiguous: self
                    .labels
                    .iter()
                    .zip(&self.ambiguous)
                    .filter(|(&l, &a)| l == c && a)
                    .count(),
            })
            .collect()
    }
}

/// Samples of one class and how many of them are ambiguous.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ClassCount {
    /// Class name.
    pub class: String,
    /// Samples labelled with it.
    pub samples: usize,
    /// Of those, the shapes that do not show the class's mode.
    pub ambiguous: usize,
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

/// The rod of one chain: `cfg.rod` with its length drawn from `cfg.length_jitter`.
pub(crate) fn chain_rod(cfg: &BarConfig, rng: &mut ChaCha8Rng) -> RodParams {
    let mut p = cfg.rod.clone();
    if cfg.length_jitter > 0.0 {
        p.length *= 1.0 + rng.random_range(-cfg.length_jitter..=cfg.length_jitter);
    }
    p
}

/// The sample of an accepted equilibrium `trial` held in `target` (solved with
/// result `r`): labelled by its gripper state, its markers observed with noise
/// and dropout (`rngs`: the noise and the dropout streams).
fn bar_sample(
    cfg: &BarConfig,
    trial: &Rod,
    target: GripState,
    r: &NewtonResult,
    rep: &mut GenerationReport,
    rngs: &mut (&mut ChaCha8Rng, &mut ChaCha8Rng),
) -> BarSample {
    let label = classify_grip(&target, &cfg.thresholds);
    let ambiguous = !mode_matches(trial, label);
    rep.ambiguous += u64::from(ambiguous);
    let clean = trial.markers_on(cfg.markers, cfg.marker_face);
    let mut observed = observe(
        &clean,
        cfg.rig_rotation,
        cfg.rig_translation,
        cfg.noise_std,
        rngs.0,
    );
    drop_markers(&mut observed, cfg.dropout, rngs.1);
    BarSample {
        observed,
        clean,
        grip: target,
        label,
        ambiguous,
        residual: r.residual,
    }
}

/// Runs one chain of `n` samples drawn from the gripper box of class `class`;
/// each sample is labelled by its own gripper state.
fn run_chain(
    cfg: &BarConfig,
    class: usize,
    n: usize,
    seed: u64,
    progress: &(dyn Fn(u64) + Sync),
) -> Result<(Vec<BarSample>, GenerationReport, f64, Rod), SimError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut drop_rng = ChaCha8Rng::seed_from_u64(seed_for(seed, &[9]));
    let rod_params = chain_rod(cfg, &mut rng);
    let region = cfg.regions[class];
    let opt = cfg.newton.clone();
    let mut rep = GenerationReport::new();
    let mut out = Vec::with_capacity(n);
    let mut rod = neutral_bar(&rod_params);
    let mut state = GripState::default();
    let mut fails = 0usize;
    let mut restarts = 0usize;
    let mut started = false;
    while out.len() < n {
        rep.attempts += 1;
        let (target, from_rod) = if started {
            (region.walk(&state, cfg.walk_step, &mut rng), rod.clone())
        } else {
            (region.sample(&mut rng), neutral_bar(&rod_params))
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
                check_bar(&trial, r, None)
            }
        };
        match verdict {
            Ok((clear, len_err)) => {
                let (r, _) = res.expect("checked");
                record(&mut rep, &r, clear, len_err);
                let mut rngs = (&mut rng, &mut drop_rng);
                out.push(bar_sample(cfg, &trial, target, &r, &mut rep, &mut rngs));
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
    Ok((out, rep, rod_params.length, rod))
}

/// One sample of a generated bar set, replayed: the solved rod (rig frame) at the
/// end of its chain's prefix, its gripper state and markers.
#[derive(Clone, Debug)]
pub struct ReplayedSample {
    /// The rod in equilibrium, exactly as the generator left it after this sample.
    pub rod: Rod,
    /// Its gripper state.
    pub grip: GripState,
    /// Noise-free markers (rig frame).
    pub clean: Vec<[f64; 3]>,
    /// Observed markers (rig pose, noise, dropouts), as stored in the data set.
    pub observed: Vec<[f64; 3]>,
    /// The gripper box the chain was drawn from.
    pub chain_class: usize,
    /// The chain's index (the data set's group).
    pub chain: usize,
}

/// Replays sample `index` of [`generate_bar`]`(cfg)` deterministically: finds its
/// chain (chains are ordered box by box) and reruns that chain alone, with the
/// chain's own seed, up to the sample. The result is the generator's own state:
/// its `observed` markers equal the data set's shape `index` bit for bit.
///
/// # Errors
/// [`SimError::Config`] for bad settings or an index beyond the set;
/// [`SimError::Generation`] as [`generate_bar`].
pub fn replay_sample(cfg: &BarConfig, index: usize) -> Result<ReplayedSample, SimError> {
    cfg.validate()?;
    let mut start = 0usize;
    let mut chain = 0usize;
    for (class, &cnt) in cfg.counts.iter().enumerate() {
        for c in 0..cnt.div_ceil(cfg.samples_per_chain) {
            let n = cfg.samples_per_chain.min(cnt - c * cfg.samples_per_chain);
            if index < start + n {
                let k = index - start;
                let seed = seed_for(cfg.seed, &[1, class as u64, c as u64]);
                let (mut samples, _, _, rod) = run_chain(cfg, class, k + 1, seed, &|_| {})?;
                let s = samples.pop().expect("k + 1 samples");
                return Ok(ReplayedSample {
                    rod,
                    grip: s.grip,
                    clean: s.clean,
                    observed: s.observed,
                    chain_class: class,
                    chain,
                });
            }
            start += n;
            chain += 1;
        }
    }
    Err(SimError::Config(format!(
        "sample index {index} is beyond the bar set ({start} samples)"
    )))
}

/// Generates the bar data set: for each class, `counts[class]` samples in chains of
/// continuous manipulation inside the class's gripper-state box (the boxes overlap,
/// see [`default_regions`]). Every sample is an equilibrium checked for residual
/// force, stability, self-contact and length (else re-drawn and counted), labelled
/// by its gripper state ([`classify_grip`]) and kept even where its shape does not
/// show the label's mode (counted as ambiguous, [`BarSet::ambiguous`]). Chains run
/// in parallel; every chain is seeded from `(seed, class, chain)` so the result
/// does not depend on the number of threads. Shapes are ordered chain by chain,
/// the chains box by box.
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
    let results: Vec<_> = jobs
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
        groups: Vec::new(),
        chain_class: Vec::new(),
        lengths: Vec::new(),
        ambiguous: Vec::new(),
        residuals: Vec::new(),
        report: GenerationReport::new(),
    };
    for (chain, (res, &(class, _, _))) in results.into_iter().zip(&jobs).enumerate() {
        let (samples, rep, length, _) = res?;
        set.report.merge(&rep);
        for s in samples {
            set.shapes.push(s.observed);
            set.clean.push(s.clean);
            set.labels.push(s.label);
            set.grip.push(s.grip);
            set.groups.push(chain);
            set.chain_class.push(class);
            set.lengths.push(length);
            set.ambiguous.push(s.ambiguous);
            set.residuals.push(s.residual);
        }
    }
    set.report.elapsed_s = t0.elapsed().as_secs_f64();
    Ok(set)
}
