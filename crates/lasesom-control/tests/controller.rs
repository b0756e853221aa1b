//! The servo against oracles: a rig whose markers are a known linear function
//! of the gripper DoFs, linear latent models, and the step and span limits.

use lasesom_control::pose::{apply_dofs, dofs_between, pose, span};
use lasesom_control::*;
use lasesom_core::{Decoder, Encoder, Mat, Point, Shape};
use lasesom_features::PoseNormalizer;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const Q: usize = 8;

/// Markers `s = s0 + A · dofs(g0 → g)`, with noise: a rig whose Jacobian is `A`.
struct LinearRig {
    a: Vec<Vec<f64>>, // 3Q × 12
    s0: Vec<f64>,
    g0: [GripperPose; 2],
    g: [GripperPose; 2],
    noise: f64,
    rng: ChaCha8Rng,
    lost: Vec<usize>,
    commands: Vec<([GripperPose; 2], [GripperPose; 2])>,
    /// After this many commands, the grippers are pushed by this disturbance.
    kick: Option<(usize, Vec<f64>)>,
}

impl LinearRig {
    fn new(seed: u64, noise: f64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        // columns: translations move markers about one to one, rotations by
        // a lever of ~0.2 m
        let a = (0..3 * Q)
            .map(|_| {
                (0..12)
                    .map(|j| {
                        let lever = if j % 6 < 3 { 1.0 } else { 0.2 };
                        lever * rng.random_range(-1.0..1.0)
                    })
                    .collect()
            })
            .collect();
        let s0 = (0..3 * Q).map(|i| 0.07 * (i / 3) as f64).collect();
        let g0 = [
            pose([-0.2, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]),
            pose([0.2, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]),
        ];
        Self {
            a,
            s0,
            g0,
            g: g0,
            noise,
            rng,
            lost: vec![],
            commands: vec![],
            kick: None,
        }
    }
    fn shape_at(&self, u: &[f64]) -> Vec<f64> {
        self.a
            .iter()
            .zip(&self.s0)
            .map(|(row, s)| s + row.iter().zip(u).map(|(a, b)| a * b).sum::<f64>())
            .collect()
    }
    fn clean(&self) -> Vec<f64> {
        self.shape_at(&dofs_between(&self.g0, &self.g))
    }
}

impl Rig for LinearRig {
    fn observe(&mut self) -> Result<Observation, ControlError> {
        let s = self.clean();
        let mut markers: Vec<Point> = s
            .chunks(3)
            .map(|c| std::array::from_fn(|i| c[i] + self.noise * self.rng.random_range(-1.0..1.0)))
            .collect();
        for &i in &self.lost {
            markers[i] = [f64::NAN; 3];
        }
        Ok(Observation {
            markers,
            grippers: self.g,
        })
    }
    fn send(&mut self, a: &Answer) -> Result<(), ControlError> {
        assert!(
            a.grippers.iter().flatten().all(|v| v.is_finite()),
            "NaN sent"
        );
        if a.status == Status::Move {
            self.commands.push((self.g, a.grippers));
            self.g = a.grippers;
            if let Some((n, u)) = &self.kick {
                if self.commands.len() == *n {
                    self.g = apply_dofs(&self.g, u);
                }
            }
        }
        Ok(())
    }
}

fn cfg() -> ServoConfig {
    ServoConfig {
        max_span: 10.0,
        tol_mm: 2.0,
        ..ServoConfig::default()
    }
}

fn target_u(seed: u64, scale: f64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..12)
        .map(|j| scale * if j % 6 < 3 { 0.04 } else { 0.3 } * rng.random_range(-1.0..1.0))
        .collect()
}

#[test]
fn converges_on_a_linear_rig_and_respects_the_step_caps() {
    let mut rig = LinearRig::new(1, 0.0);
    let target = rig.shape_at(&target_u(2, 1.0));
    let fb = MarkerFeedback { points: Q };
    let mut servo = Servo::new(cfg(), &fb, vec![target.clone()], None, None).unwrap();
    let out = drive(&mut rig, &mut servo);
    assert_eq!(out.status, Status::Done, "{out:?}");
    // the clean shape at the end is within the tolerance (2 mm, exact rig)
    assert!(1e3 * rms_distance(&rig.clean(), &target) < 2.0);
    // 12 exploratory moves and then well under the step limit
    assert!(out.steps < 80, "{} steps", out.steps);
    for (a, b) in &rig.commands {
        for (t, r) in step_taken(a, b) {
            assert!(t <= 8.0 + 1e-9 && r <= 4.0 + 1e-9, "step {t} mm {r} deg");
        }
    }
}

#[test]
fn converges_under_marker_noise() {
    let mut rig = LinearRig::new(3, 0.0015);
    let target = rig.shape_at(&target_u(4, 1.0));
    let fb = MarkerFeedback { points: Q };
    let c = ServoConfig {
        tol_mm: 4.0,
        ..cfg()
    };
    let mut servo = Servo::new(c, &fb, vec![target.clone()], None, None).unwrap();
    let out = drive(&mut rig, &mut servo);
    assert_eq!(out.status, Status::Done, "{out:?}");
    // done on the noisy feature within 4 mm: the clean shape within 4 mm plus
    // the noise's own RMS (uniform ±1.5 mm: 1.5 mm in 3-D)
    assert!(1e3 * rms_distance(&rig.clean(), &target) < 5.5);
}

#[test]
fn exploration_finds_the_rigs_jacobian() {
    let mut rig = LinearRig::new(5, 0.0);
    let target = rig.shape_at(&target_u(6, 1.0));
    let fb = MarkerFeedback { points: Q };
    let c = ServoConfig {
        max_steps: 13,
        ..cfg()
    };
    let mut servo = Servo::new(c.clone(), &fb, vec![target], None, None).unwrap();
    drive(&mut rig, &mut servo);
    let units = c.units();
    let j = &servo.jacobian().j;
    for k in 0..12 {
        let (mut err, mut size) = (0.0f64, 0.0f64);
        for r in 0..3 * Q {
            err = err.max((j[(r, k)] - rig.a[r][k] * units[k]).abs());
            size = size.max((rig.a[r][k] * units[k]).abs());
        }
        if k % 6 < 3 {
            // translations compose exactly
            assert!(err < 1e-12 * size.max(1.0), "column {k}: {err}");
        } else {
            // rotations compose to first order: the rig's DoFs are the log of
            // the composed rotation, off by ½ θ₁ × θ₂ (BCH) per earlier 2° move,
            // a few per cent of a column
            assert!(err < 0.1 * size, "column {k}: {err} of {size}");
        }
    }
}

#[test]
fn span_never_grows_beyond_the_rest_length() {
    let mut rig = LinearRig::new(7, 0.0);
    // a target that wants the grippers far apart
    let mut u = vec![0.0; 12];
    u[0] = -0.05;
    u[6] = 0.05;
    let target = rig.shape_at(&u);
    let fb = MarkerFeedback { points: Q };
    let c = ServoConfig {
        max_span: 0.43,
        ..cfg()
    };
    let mut servo = Servo::new(c, &fb, vec![target], None, None).unwrap();
    let out = drive(&mut rig, &mut servo);
    assert_eq!(out.status, Status::Fail, "{out:?}");
    for (_, b) in &rig.commands {
        assert!(span(b) <= 0.43 + 1e-12, "span {}", span(b));
    }
    assert!(out.reason.contains("stalled"), "{}", out.reason);
}

#[test]
fn limit_step_holds_the_caps_for_any_step() {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let c = ServoConfig {
        max_span: 0.41,
        ..ServoConfig::default()
    };
    let g = [
        pose([-0.2, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]),
        pose([0.2, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]),
    ];
    for _ in 0..500 {
        let big = rng.random_range(0.0..3.0f64).exp();
        let u: Vec<f64> = (0..12)
            .map(|_| big * rng.random_range(-0.05..0.05))
            .collect();
        let n = limit_step(&c, &g, &u);
        for (t, r) in step_taken(&g, &n) {
            assert!(t <= 8.0 + 1e-9 && r <= 4.0 + 1e-9, "{t} {r}");
        }
        assert!(span(&n) <= 0.41 + 1e-12);
        assert!(n.iter().flatten().all(|v| v.is_finite()));
    }
    let nan = vec![f64::NAN; 12];
    assert_eq!(limit_step(&c, &g, &nan), g);
}

#[test]
fn unreachable_target_stalls_with_a_reason() {
    let mut rig = LinearRig::new(11, 0.0);
    let mut target = rig.shape_at(&target_u(12, 1.0));
    // move one marker 5 cm along a direction the 12 columns cannot produce
    // exactly: the residual stays
    target[0] += 0.05;
    let fb = MarkerFeedback { points: Q };
    let mut servo = Servo::new(cfg(), &fb, vec![target], None, None).unwrap();
    let out = drive(&mut rig, &mut servo);
    assert_eq!(out.status, Status::Fail);
    assert!(out.reason.contains("stalled"), "{}", out.reason);
    assert!(out.steps < 200, "{}", out.steps);
}

#[test]
fn lost_markers_follow_the_policy() {
    let fb = MarkerFeedback { points: Q };
    let mut rig = LinearRig::new(13, 0.0);
    rig.lost = vec![3];
    let target = rig.shape_at(&target_u(14, 1.0));
    let mut servo = Servo::new(cfg(), &fb, vec![target.clone()], None, None).unwrap();
    let out = drive(&mut rig, &mut servo);
    assert_eq!(out.status, Status::Fail);
    assert!(out.reason.contains("markers [3] lost"), "{}", out.reason);
    assert_eq!(out.steps, 1);

    let c = ServoConfig {
        missing: Missing::Hold,
        max_holds: 4,
        ..cfg()
    };
    let mut rig = LinearRig::new(13, 0.0);
    rig.lost = vec![3];
    let mut servo = Servo::new(c, &fb, vec![target], None, None).unwrap();
    let out = drive(&mut rig, &mut servo);
    assert_eq!(out.status, Status::Fail);
    assert!(
        out.reason.contains("lost for 5 observations"),
        "{}",
        out.reason
    );
    // holding never moved the grippers
    assert!(rig.commands.iter().all(|(a, b)| a == b));
}

/// A linear latent model `x = μ + B z`, `z = Bᵀ (x − μ)` (orthonormal `B`).
struct Linear {
    mu: Vec<f64>,
    b: Mat, // 3Q × k
}

impl Encoder for Linear {
    fn latent_dim(&self) -> usize {
        self.b.cols
    }
    fn points_per_shape(&self) -> usize {
        Q
    }
    type Error = lasesom_core::CoreError;
    fn encode(&self, shapes: &[Shape]) -> Result<Mat, Self::Error> {
        let rows: Vec<Vec<f64>> = shapes
            .iter()
            .map(|s| {
                let x: Vec<f64> = lasesom_core::flatten(s)
                    .iter()
                    .zip(&self.mu)
                    .map(|(a, m)| a - m)
                    .collect();
                (0..self.b.cols)
                    .map(|j| (0..self.b.rows).map(|i| self.b.get(i, j) * x[i]).sum())
                    .collect()
            })
            .collect();
        Ok(Mat::from_rows(&rows))
    }
}

impl Decoder for Linear {
    fn latent_dim(&self) -> usize {
        self.b.cols
    }
    fn output_dim(&self) -> usize {
        self.b.rows
    }
    fn decode(&self, z: &Mat) -> Mat {
        let mut x = z.matmul_t(&self.b);
        for r in 0..x.rows {
            for (v, m) in x.row_mut(r).iter_mut().zip(&self.mu) {
                *v += m;
            }
        }
        x
    }
    fn pullback(&self, _z: &Mat, v: &Mat) -> Mat {
        v.matmul(&self.b)
    }
    fn jacobian(&self, z: &Mat) -> Vec<Mat> {
        vec![self.b.clone(); z.rows]
    }
}

/// The rig's whole reachable space as a linear model (an orthonormal basis of
/// the columns of `A` by Gram–Schmidt).
fn model_of(rig: &LinearRig) -> Linear {
    let mut basis: Vec<Vec<f64>> = Vec::new();
    for k in 0..12 {
        let mut v: Vec<f64> = rig.a.iter().map(|r| r[k]).collect();
        for b in &basis {
            let d: f64 = v.iter().zip(b).map(|(x, y)| x * y).sum();
            v.iter_mut().zip(b).for_each(|(x, y)| *x -= d * y);
        }
        let n = v.iter().map(|x| x * x).sum::<f64>().sqrt();
        basis.push(v.into_iter().map(|x| x / n).collect());
    }
    let rows: Vec<Vec<f64>> = (0..3 * Q)
        .map(|i| basis.iter().map(|b| b[i]).collect())
        .collect();
    Linear {
        mu: rig.s0.clone(),
        b: Mat::from_rows(&rows),
    }
}

#[test]
fn latent_feedback_converges_and_filters_noise_off_the_model() {
    let mut rig = LinearRig::new(15, 0.0015);
    let m = model_of(&rig);
    let target = rig.shape_at(&target_u(16, 1.0));
    let fb = LatentFeedback {
        encoder: &m,
        decoder: &m,
        pose: PoseNormalizer::none(),
        guard: None,
    };
    // the decoded feature drops the noise off the model's 12-d space: a tighter
    // tolerance than the raw markers allow
    let c = ServoConfig {
        tol_mm: 2.0,
        ..cfg()
    };
    let mut servo = Servo::new(c, &fb, vec![target.clone()], None, None).unwrap();
    let out = drive(&mut rig, &mut servo);
    assert_eq!(out.status, Status::Done, "{out:?}");
    assert!(1e3 * rms_distance(&rig.clean(), &target) < 3.0);
}

#[test]
fn a_far_off_code_stops_the_servo_as_lost() {
    let mut rig = LinearRig::new(17, 0.0);
    let m = model_of(&rig);
    let target = rig.shape_at(&target_u(18, 1.0));
    let start = rig.clean();
    let guard: CodeGuard = Box::new(move |z: &[f64]| {
        // ratio = distance from the start's code over 1 cm
        let z0 = m
            .encode(&[lasesom_core::unflatten(&start).unwrap()])
            .unwrap();
        z.iter()
            .zip(z0.row(0))
            .map(|(a, b)| (a - b) * (a - b))
            .sum::<f64>()
            .sqrt()
            / 0.01
    });
    let m2 = model_of(&rig);
    let fb = LatentFeedback {
        encoder: &m2,
        decoder: &m2,
        pose: PoseNormalizer::none(),
        guard: Some(guard),
    };
    let mut servo = Servo::new(cfg(), &fb, vec![target], None, None).unwrap();
    let out = drive(&mut rig, &mut servo);
    assert_eq!(out.status, Status::Fail);
    assert!(out.reason.starts_with("lost"), "{}", out.reason);
}

#[test]
fn waypoints_are_tracked_in_order() {
    let mut rig = LinearRig::new(19, 0.0);
    let u = target_u(20, 1.0);
    let wps: Vec<Vec<f64>> = (1..=4)
        .map(|k| rig.shape_at(&u.iter().map(|v| v * k as f64 / 4.0).collect::<Vec<_>>()))
        .collect();
    let fb = MarkerFeedback { points: Q };
    let c = ServoConfig {
        waypoint_tol_mm: 5.0,
        ..cfg()
    };
    let mut servo = Servo::new(c, &fb, wps.clone(), None, None).unwrap();
    let out = drive(&mut rig, &mut servo);
    assert_eq!(out.status, Status::Done, "{out:?}");
    let seen: Vec<usize> = servo.history.iter().map(|r| r.waypoint).collect();
    assert!(seen.windows(2).all(|w| w[1] >= w[0]), "{seen:?}");
    assert_eq!(*seen.last().unwrap(), 3);
}

#[test]
fn replans_when_far_off() {
    let mut rig = LinearRig::new(21, 0.0);
    let u = target_u(22, 1.0);
    let half: Vec<f64> = u.iter().map(|v| 0.5 * v).collect();
    let target = rig.shape_at(&u);
    let wps = vec![rig.shape_at(&half), target.clone()];
    // a disturbance after 20 commands throws the bar far off the plan
    rig.kick = Some((20, target_u(23, 2.0)));
    let fb = MarkerFeedback { points: Q };
    let calls = std::cell::Cell::new(0);
    let t2 = target.clone();
    let replan: Replanner = Box::new(|_s: &[f64]| {
        calls.set(calls.get() + 1);
        Ok(vec![t2.clone()])
    });
    let c = ServoConfig {
        replan_mm: 5.0,
        ..cfg()
    };
    let mut servo = Servo::new(c, &fb, wps, None, Some(replan)).unwrap();
    let out = drive(&mut rig, &mut servo);
    assert_eq!(out.status, Status::Done, "{out:?}");
    assert_eq!(servo.replans(), calls.get());
    assert!(calls.get() >= 1);
}
