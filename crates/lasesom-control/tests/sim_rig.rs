//! The simulated rod rig: frames, settling, and the servo closing the loop on it.

use lasesom_control::*;
use lasesom_sim::bar::{neutral_bar, ramp_from_straight, GripState};
use lasesom_sim::geom::qaxis;
use lasesom_sim::newton::NewtonOptions;
use lasesom_sim::rod::RodParams;

fn rig_at(grip: &GripState, seed: u64, noise: f64) -> SimRig {
    let params = RodParams::default();
    let mut rod = neutral_bar(&params);
    ramp_from_straight(&mut rod, grip, &NewtonOptions::default()).expect("settles");
    let rot = qaxis([0.3, -0.2, 0.9], 0.07);
    let cfg = SimRigConfig {
        noise_std: noise,
        seed,
        ..SimRigConfig::default()
    };
    SimRig::new(rod, rot, [0.01, -0.015, 0.3], cfg)
}

#[test]
fn commanding_the_current_poses_changes_nothing() {
    let mut rig = rig_at(
        &GripState {
            compression: 0.1,
            arch_tilt: 0.1,
            ..Default::default()
        },
        1,
        0.0,
    );
    let before = rig.clean_markers();
    let g = rig.grippers();
    rig.move_to(&g).unwrap();
    for (a, b) in before.iter().zip(rig.clean_markers()) {
        for k in 0..3 {
            assert!((a[k] - b[k]).abs() < 1e-7, "{a:?} {b:?}");
        }
    }
    // gripper 0 holds marker 0's end: it lies within half the thickness + a bit
    let m0 = before[0];
    let d =
        ((m0[0] - g[0][0]).powi(2) + (m0[1] - g[0][1]).powi(2) + (m0[2] - g[0][2]).powi(2)).sqrt();
    assert!(d < 0.011, "marker 0 is {d} m from gripper 0");
}

#[test]
fn observation_noise_has_the_configured_spread() {
    let mut rig = rig_at(&GripState::default(), 2, 0.0015);
    let clean = rig.clean_markers();
    let mut sq = 0.0;
    let n = 200;
    for _ in 0..n {
        let o = rig.observe().unwrap();
        for (a, b) in o.markers.iter().zip(&clean) {
            sq += (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f64>();
        }
    }
    let std = (sq / (n * clean.len() * 3) as f64).sqrt();
    // 4,800 samples: the estimate is within 3 % (2.5 sigma ~ 2.6 %)
    assert!((std - 0.0015).abs() < 0.03 * 0.0015, "std {std}");
}

#[test]
fn servo_bends_a_straight_bar_into_an_arch_on_the_simulator() {
    let start = GripState::default();
    let goal = GripState {
        compression: 0.12,
        arch_tilt: 0.12,
        ..Default::default()
    };
    let target = lasesom_core::flatten(&rig_at(&goal, 0, 0.0).clean_markers());
    let mut rig = rig_at(&start, 3, 0.0015);
    let fb = MarkerFeedback { points: 8 };
    let cfg = ServoConfig {
        max_span: 0.5,
        tol_mm: 5.0,
        ..ServoConfig::default()
    };
    let mut servo = Servo::new(cfg, &fb, vec![target.clone()], None, None).unwrap();
    let out = drive(&mut rig, &mut servo);
    let e = 1e3 * rms_distance(&lasesom_core::flatten(&rig.clean_markers()), &target);
    eprintln!("{out:?}, clean error {e:.2} mm, {} solves", rig.solves);
    for r in &servo.history {
        let st = step_taken(&r.grippers, &r.command);
        eprintln!(
            "{:3} {:>8} wp {} e {:?} pred {:?} step {:.1} {:.1} {:.1} {:.1} span {:.4}",
            r.step,
            r.action,
            r.waypoint,
            r.error_mm.map(|e| (e * 10.0).round() / 10.0),
            r.prediction_error.map(|e| (e * 100.0).round() / 100.0),
            st[0].0,
            st[0].1,
            st[1].0,
            st[1].1,
            lasesom_control::pose::span(&r.command)
        );
    }
    assert_eq!(out.status, Status::Done, "{out:?}");
    assert!(e < 10.0, "clean error {e} mm");
    for r in servo.history.windows(2) {
        for (t, a) in step_taken(&r[0].grippers, &r[0].command) {
            assert!(t <= 8.0 + 1e-6 && a <= 4.0 + 1e-6);
        }
    }
}
