//! Analytic checks of the rod model: straight stays straight, Euler–Bernoulli
//! cantilevers, clamped–clamped Euler buckling, monotone energy in the solver.

#![allow(clippy::field_reassign_with_default)]

use lasesom_sim::geom::{qaxis, qcol, qmul, QUAT_ID};
use lasesom_sim::newton::{minimize, NewtonOptions, Problem};
use lasesom_sim::rod::{Pose, Rod, RodParams};
use std::f64::consts::PI;

/// Gripper at the origin with d3 = +x, d1 = +z, d2 = -y.
fn horizontal() -> Pose {
    let q = qmul(qaxis([0.0, 1.0, 0.0], PI / 2.0), qaxis([0.0, 0.0, 1.0], PI));
    let _ = QUAT_ID;
    Pose {
        position: [0.0; 3],
        rotation: q,
    }
}

fn tight() -> NewtonOptions {
    NewtonOptions {
        tol: 1e-10,
        max_iter: 100,
        record_energy: true,
    }
}

#[test]
fn frame_convention() {
    let q = horizontal().rotation;
    let (d1, d3) = (qcol(q, 0), qcol(q, 2));
    assert!((d1[2] - 1.0).abs() < 1e-12 && (d3[0] - 1.0).abs() < 1e-12);
}

#[test]
fn straight_clamped_rod_stays_straight_without_load() {
    let mut p = RodParams::default();
    p.gravity = [0.0; 3];
    let mut rod = Rod::straight(p, horizontal(), true);
    // perturb the interior, then let it relax back
    for (i, x) in rod.x.iter_mut().enumerate().skip(1).take(39) {
        x[1] += 1e-3 * (i as f64 * 0.7).sin();
        x[2] += 1e-3 * (i as f64 * 0.3).cos();
    }
    let r = minimize(&mut rod, &tight());
    assert!(r.converged && r.stable, "{r:?}");
    for (i, x) in rod.x.iter().enumerate() {
        assert!(
            x[1].abs() < 1e-9 && x[2].abs() < 1e-9,
            "node {i} off the line: {x:?}"
        );
        assert!((x[0] - i as f64 * rod.l0).abs() < 1e-9);
    }
    assert!(rod.total_energy().abs() < 1e-15);
}

#[test]
fn cantilever_under_gravity_matches_euler_bernoulli() {
    let mut p = RodParams::default();
    p.gravity = [0.0, 0.0, -0.05]; // small load: linear regime
    let mut rod = Rod::straight(p.clone(), horizontal(), false);
    let r = minimize(&mut rod, &tight());
    assert!(r.converged, "{r:?}");
    let s = rod.stiffness();
    let q = s.line_mass * 0.05;
    let w = q * p.length.powi(4) / (8.0 * s.ei2);
    let tip = -rod.x[p.segments][2];
    assert!(((tip - w) / w).abs() < 0.02, "tip {tip} vs qL^4/8EI {w}");
}

#[test]
fn cantilever_under_tip_load_matches_euler_bernoulli() {
    let mut p = RodParams::default();
    p.gravity = [0.0; 3];
    let mut rod = Rod::straight(p.clone(), horizontal(), false);
    let force = 1e-3;
    rod.tip_force = [0.0, force, 0.0]; // sideways: bending about d1
    let r = minimize(&mut rod, &tight());
    assert!(r.converged, "{r:?}");
    let w = force * p.length.powi(3) / (3.0 * rod.stiffness().ei1);
    let tip = rod.x[p.segments][1];
    assert!(((tip - w) / w).abs() < 0.02, "tip {tip} vs PL^3/3EI {w}");
}

/// Compressed straight clamped–clamped rod: stable below 4π²EI/L², unstable above.
#[test]
fn clamped_clamped_buckling_load_matches_euler() {
    let mut p = RodParams::default();
    p.gravity = [0.0; 3];
    let base = Rod::straight(p.clone(), horizontal(), true);
    let stable_at = |delta: f64| -> (bool, f64) {
        let mut rod = base.clone();
        let mut b = rod.clamp_b.unwrap();
        b.position[0] = p.length - delta;
        rod.move_grippers(rod.clamp_a, Some(b));
        let r = minimize(
            &mut rod,
            &NewtonOptions {
                record_energy: false,
                ..tight()
            },
        );
        assert!(r.converged);
        let g = rod.gradient();
        let n = rod.segments();
        (rod.hessian().cholesky(None).is_some(), -g[6 * n])
    };
    let (mut lo, mut hi) = (0.0, 0.05 * p.length);
    assert!(stable_at(lo).0 && !stable_at(hi).0);
    for _ in 0..30 {
        let mid = 0.5 * (lo + hi);
        if stable_at(mid).0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let (_, load) = stable_at(lo);
    let euler = 4.0 * PI * PI * rod_ei(&p) / (p.length * p.length);
    assert!(
        ((load - euler) / euler).abs() < 0.05,
        "buckling load {load} vs 4π²EI/L² {euler}"
    );
}

fn rod_ei(p: &RodParams) -> f64 {
    let s = p.stiffness();
    s.ei1.min(s.ei2)
}

#[test]
fn energy_decreases_monotonically() {
    let p = RodParams::default();
    let mut rod = Rod::straight(p.clone(), horizontal(), true);
    // a large jump of the grippers: compression, pitch and twist at once
    let mut b = rod.clamp_b.unwrap();
    b.position[0] = 0.7 * p.length;
    b.rotation = qmul(
        qaxis([1.0, 0.0, 0.0], 2.0),
        qmul(qaxis([0.0, 1.0, 0.0], 0.3), b.rotation),
    );
    let mut a = rod.clamp_a;
    a.rotation = qmul(qaxis([0.0, 1.0, 0.0], -0.3), a.rotation);
    rod.move_grippers(a, Some(b));
    let r = minimize(&mut rod, &tight());
    assert!(r.converged, "{r:?}");
    assert!(r.energy_history.len() > 3);
    for w in r.energy_history.windows(2) {
        assert!(
            w[1] <= w[0] + 1e-12 * w[0].abs().max(1e-12),
            "energy rose: {} -> {}",
            w[0],
            w[1]
        );
    }
    let len = rod.centerline_length();
    assert!((len - p.length).abs() / p.length < 0.01);
    let _ = rod.ndof();
}

/// The clamped–clamped straight rod with gripper B turned by `theta` about the
/// bar axis, solved to equilibrium.
fn twisted(p: &RodParams, theta: f64) -> Rod {
    let mut rod = Rod::straight(p.clone(), horizontal(), true);
    let mut b = rod.clamp_b.unwrap();
    b.rotation = qmul(qaxis([1.0, 0.0, 0.0], theta), b.rotation);
    rod.move_grippers(rod.clamp_a, Some(b));
    let r = minimize(
        &mut rod,
        &NewtonOptions {
            record_energy: false,
            ..tight()
        },
    );
    assert!(r.converged && r.stable, "{r:?}");
    rod
}

/// Saint-Venant torsion: a twist θ over the length L stores GJθ²/(2L), and the
/// torque dE/dθ (central difference of equilibrium energies) is T = GJθ/L, i.e.
/// θ = TL/(GJ); the bar stays straight and the twist is uniform along it.
#[test]
fn torsion_matches_theta_equals_tl_over_gj() {
    let mut p = RodParams::default();
    p.gravity = [0.0; 3];
    let gj = p.stiffness().gj;
    let l = p.length;
    for theta in [0.1, 0.4] {
        let rod = twisted(&p, theta);
        let e = rod.total_energy();
        let e_th = gj * theta * theta / (2.0 * l);
        assert!(
            ((e - e_th) / e_th).abs() < 1e-3,
            "energy {e} vs GJθ²/2L {e_th}"
        );
        let h = 1e-3;
        let torque = (twisted(&p, theta + h).total_energy()
            - twisted(&p, theta - h).total_energy())
            / (2.0 * h);
        let theta_from_t = torque * l / gj;
        assert!(
            ((theta_from_t - theta) / theta).abs() < 1e-3,
            "θ = TL/GJ = {theta_from_t} for an applied twist {theta}"
        );
        for x in &rod.x {
            assert!(
                x[1].abs() < 1e-9 && x[2].abs() < 1e-9,
                "off the axis: {x:?}"
            );
        }
        // the marker face (d1) turns linearly along the bar: the marker at s = L/2
        // sits at angle θ/2 about the axis, a half thickness from it
        let (c, d1) = rod.point_and_normal(0.5 * l);
        let ang = d1[1].atan2(d1[2]);
        assert!(
            (ang + 0.5 * theta).abs() < 2e-3 * theta.max(0.1),
            "mid-span angle {ang}, θ/2 = {}",
            0.5 * theta
        );
        assert!(c[1].abs() < 1e-9);
    }
}

/// Markers sit on the bar's surface: half the thickness from the centre line
/// along the marker face, on top of a straight bar and rotated with the twist.
#[test]
fn markers_sit_on_the_surface() {
    let mut p = RodParams::default();
    p.gravity = [0.0; 3];
    let rod = Rod::straight(p.clone(), horizontal(), true);
    let m = rod.markers(8);
    for (k, x) in m.iter().enumerate() {
        let s = p.length * k as f64 / 7.0;
        assert!((x[0] - s).abs() < 1e-12 && x[1].abs() < 1e-12);
        assert!(
            (x[2] - 0.5 * p.thickness).abs() < 1e-12,
            "marker {k} at {x:?}"
        );
    }
    let theta = 0.4;
    let tw = twisted(&p, theta);
    let m = tw.markers(8);
    let last = m[7];
    // at gripper B the face has turned by θ about +x: (0, -sin θ, cos θ) h/2
    let h2 = 0.5 * p.thickness;
    assert!((last[1] + h2 * theta.sin()).abs() < 1e-9, "{last:?}");
    assert!((last[2] - h2 * theta.cos()).abs() < 1e-9, "{last:?}");
    for x in &m {
        let r = (x[1] * x[1] + x[2] * x[2]).sqrt();
        assert!((r - h2).abs() < 1e-4, "marker {x:?} not on the surface");
    }
}
