//! Rigs: what the servo drives. A rig is seen only through observations
//! (markers, gripper poses) and commands (absolute gripper poses).
//!
//! * [`SimRig`]: our Cosserat rod ([`lasesom_sim::rod`]) held by two clamps,
//!   placed in the world by a rigid rig pose, observed with seeded marker noise;
//! * [`StdioRig`]: an external process speaking the JSON Lines protocol
//!   ([`crate::protocol`]) on a reader and a writer.

use crate::pose::{self, GripperPose};
use crate::protocol::{parse_observation, Answer, Observation, Status};
use crate::ControlError;
use lasesom_core::Point;
use lasesom_sim::bar::perturb;
use lasesom_sim::geom::{qconj, qexp, qlog, qmul, qrot, Quat};
use lasesom_sim::newton::{minimize, NewtonOptions};
use lasesom_sim::rod::{Pose, Rod};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use std::io::{BufRead, Write};

/// Something the servo can drive.
pub trait Rig {
    /// The current observation (after the last command has settled).
    ///
    /// # Errors
    /// [`ControlError::RigClosed`], [`ControlError::Protocol`] for a malformed
    /// observation, [`ControlError::Rig`] for a rig that failed.
    fn observe(&mut self) -> Result<Observation, ControlError>;
    /// Hands the servo's answer to the rig; on [`Status::Move`] the rig moves
    /// both clamps to the absolute poses.
    ///
    /// # Errors
    /// [`ControlError::Rig`] when the command cannot be carried out.
    fn send(&mut self, answer: &Answer) -> Result<(), ControlError>;
}

/// Settings of the simulated rig.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct SimRigConfig {
    /// Markers per shape.
    pub markers: usize,
    /// Gaussian marker noise per coordinate (m).
    pub noise_std: f64,
    /// Seed of the noise.
    pub seed: u64,
    /// Largest translation of a clamp per continuation sub-step (m).
    pub substep_m: f64,
    /// Largest rotation of a clamp per continuation sub-step (rad).
    pub substep_rad: f64,
    /// The equilibrium solver.
    #[serde(skip)]
    pub newton: NewtonOptions,
}

impl Default for SimRigConfig {
    fn default() -> Self {
        Self {
            markers: 8,
            noise_std: 0.0015,
            seed: 0,
            substep_m: 0.004,
            substep_rad: 2f64.to_radians(),
            newton: NewtonOptions::default(),
        }
    }
}

/// The simulated rod rig: the rod lives in the rig frame; the world sees it
/// through the rig pose `x_world = R x_rig + t`.
#[derive(Clone, Debug)]
pub struct SimRig {
    /// The rod (rig frame), in equilibrium.
    pub rod: Rod,
    rotation: Quat,
    translation: [f64; 3],
    cfg: SimRigConfig,
    noise: ChaCha8Rng,
    /// Equilibrium solves so far.
    pub solves: usize,
    /// Newton iterations so far.
    pub newton_iterations: usize,
}

impl SimRig {
    /// A rig over a solved `rod` placed in the world by `(rotation, translation)`.
    pub fn new(rod: Rod, rotation: Quat, translation: [f64; 3], cfg: SimRigConfig) -> Self {
        let noise = ChaCha8Rng::seed_from_u64(cfg.seed);
        Self {
            rod,
            rotation,
            translation,
            cfg,
            noise,
            solves: 0,
            newton_iterations: 0,
        }
    }

    fn to_world(&self, p: Point) -> Point {
        let r = qrot(self.rotation, p);
        std::array::from_fn(|i| r[i] + self.translation[i])
    }

    /// Noise-free markers in the world.
    pub fn clean_markers(&self) -> Vec<Point> {
        let m = self.rod.markers(self.cfg.markers);
        m.into_iter().map(|p| self.to_world(p)).collect()
    }

    /// The clamps' poses in the world.
    pub fn grippers(&self) -> [GripperPose; 2] {
        let b = self.rod.clamp_b.unwrap_or(self.rod.clamp_a);
        [self.rod.clamp_a, b]
            .map(|c| pose::pose(self.to_world(c.position), qmul(self.rotation, c.rotation)))
    }

    fn to_rig(&self, g: &GripperPose) -> Pose {
        let inv = qconj(self.rotation);
        let d: [f64; 3] = std::array::from_fn(|i| g[i] - self.translation[i]);
        Pose {
            position: qrot(inv, d),
            rotation: qmul(inv, pose::quaternion(g)),
        }
    }

    /// Moves the clamps to world poses `g` in sub-steps, solving each
    /// equilibrium from the previous one (a sub-step that does not converge is
    /// halved, up to 4 times).
    ///
    /// # Errors
    /// [`ControlError::Rig`] when the rod does not settle (the rod is then back
    /// where it was).
    pub fn move_to(&mut self, g: &[GripperPose; 2]) -> Result<(), ControlError> {
        let start = (
            self.rod.clamp_a,
            self.rod.clamp_b.unwrap_or(self.rod.clamp_a),
        );
        let goal = (self.to_rig(&g[0]), self.to_rig(&g[1]));
        let size = [(start.0, goal.0), (start.1, goal.1)]
            .iter()
            .map(|(a, b)| {
                let dp = dist(a.position, b.position) / self.cfg.substep_m;
                let dr = norm(qlog(qmul(b.rotation, qconj(a.rotation)))) / self.cfg.substep_rad;
                dp.max(dr)
            })
            .fold(0.0, f64::max);
        let saved = self.rod.clone();
        let (mut t0, mut dt, mut halvings) = (0.0, 1.0 / size.ceil().max(1.0), 0);
        while t0 < 1.0 - 1e-12 {
            let t1 = (t0 + dt).min(1.0);
            let backup = self.rod.clone();
            self.rod.move_grippers(
                lerp(&start.0, &goal.0, t1),
                Some(lerp(&start.1, &goal.1, t1)),
            );
            if self.solve() {
                t0 = t1;
            } else {
                self.rod = backup;
                halvings += 1;
                if halvings > 4 {
                    self.rod = saved;
                    return Err(ControlError::Rig(
                        "the simulated bar did not settle at the commanded poses".into(),
                    ));
                }
                dt *= 0.5;
            }
        }
        Ok(())
    }

    fn solve(&mut self) -> bool {
        let mut r = minimize(&mut self.rod, &self.cfg.newton);
        self.solves += 1;
        self.newton_iterations += r.iterations;
        if r.converged && !r.stable {
            perturb(&mut self.rod, 1e-3);
            r = minimize(&mut self.rod, &self.cfg.newton);
            self.newton_iterations += r.iterations;
        }
        r.converged
    }
}

fn norm(a: [f64; 3]) -> f64 {
    (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt()
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    norm([a[0] - b[0], a[1] - b[1], a[2] - b[2]])
}

fn lerp(a: &Pose, b: &Pose, t: f64) -> Pose {
    let r = qlog(qmul(b.rotation, qconj(a.rotation)));
    Pose {
        position: std::array::from_fn(|i| a.position[i] + t * (b.position[i] - a.position[i])),
        rotation: qmul(qexp([t * r[0], t * r[1], t * r[2]]), a.rotation),
    }
}

impl Rig for SimRig {
    fn observe(&mut self) -> Result<Observation, ControlError> {
        let n = Normal::new(0.0, self.cfg.noise_std.max(0.0)).expect("finite std");
        let markers = self
            .clean_markers()
            .into_iter()
            .map(|p| std::array::from_fn(|i| p[i] + n.sample(&mut self.noise)))
            .collect();
        Ok(Observation {
            markers,
            grippers: self.grippers(),
        })
    }

    fn send(&mut self, answer: &Answer) -> Result<(), ControlError> {
        match answer.status {
            Status::Move => self.move_to(&answer.grippers),
            _ => Ok(()),
        }
    }
}

/// A rig process on the other end of a line reader and a writer.
pub struct StdioRig<R: BufRead, W: Write> {
    reader: R,
    writer: W,
    points: usize,
    /// Observation lines read so far.
    pub lines: usize,
}

impl<R: BufRead, W: Write> StdioRig<R, W> {
    /// A rig reading observations of `points` markers from `reader` and writing
    /// answers to `writer`.
    pub fn new(reader: R, writer: W, points: usize) -> Self {
        Self {
            reader,
            writer,
            points,
            lines: 0,
        }
    }
}

impl<R: BufRead, W: Write> Rig for StdioRig<R, W> {
    fn observe(&mut self) -> Result<Observation, ControlError> {
        let mut line = String::new();
        loop {
            line.clear();
            if self.reader.read_line(&mut line)? == 0 {
                return Err(ControlError::RigClosed(self.lines));
            }
            if !line.trim().is_empty() {
                break;
            }
        }
        self.lines += 1;
        parse_observation(&line, self.points)
    }

    fn send(&mut self, answer: &Answer) -> Result<(), ControlError> {
        writeln!(self.writer, "{}", answer.to_line())?;
        self.writer.flush()?;
        Ok(())
    }
}
