//! Oracles for the metric, curve measures and the geodesic solver: analytic
//! decoders with closed forms, finite differences, and slow-vs-fast solver
//! agreement.

// index loops mirror the formulas being checked
#![allow(clippy::needless_range_loop)]

use lasesom_core::{CoreError, Decoder, Mat};
use lasesom_geometry::analytic::{Bump, BumpDecoder, LinearDecoder, SphereDecoder};
use lasesom_geometry::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn random_mat(rows: usize, cols: usize, seed: u64) -> Mat {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    Mat {
        rows,
        cols,
        data: (0..rows * cols)
            .map(|_| rng.random_range(-1.0..1.0))
            .collect(),
    }
}

fn det3(m: &Mat) -> f64 {
    let a = |i, j| m.get(i, j);
    a(0, 0) * (a(1, 1) * a(2, 2) - a(1, 2) * a(2, 1))
        - a(0, 1) * (a(1, 0) * a(2, 2) - a(1, 2) * a(2, 0))
        + a(0, 2) * (a(1, 0) * a(2, 1) - a(1, 1) * a(2, 0))
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

fn sphere_points() -> Mat {
    Mat::from_rows(&[
        vec![0.4, 0.1],
        vec![1.0, 2.0],
        vec![1.3, -1.0],
        vec![2.7, 5.0],
    ])
}

fn bump() -> BumpDecoder {
    BumpDecoder {
        k: 2,
        bumps: vec![
            Bump {
                center: vec![0.0, 0.0],
                height: 1.5,
                width: 0.7,
            },
            Bump {
                center: vec![1.0, -1.0],
                height: -0.5,
                width: 0.4,
            },
        ],
        scale: 1.0,
    }
}

/// Interior points perturbed by a seeded uniform noise of half-width `amp`.
fn perturbed_line(a: &[f64], b: &[f64], n_interior: usize, amp: f64, seed: u64) -> Mat {
    let mut z = straight_line(a, b, n_interior + 1);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    for i in 1..=n_interior {
        for v in z.row_mut(i) {
            *v += rng.random_range(-amp..amp);
        }
    }
    z
}

fn non_increasing(h: &[f64]) -> bool {
    h.windows(2).all(|w| w[1] <= w[0])
}

// ---------------------------------------------------------------- metric

#[test]
fn metric_of_linear_decoder_is_ata_and_magnification_its_sqrt_det() {
    let dec = LinearDecoder {
        a: random_mat(5, 3, 1),
        b: vec![0.3; 5],
    };
    let z = random_mat(4, 3, 2);
    let g = metric(&dec, &z).unwrap();
    let want = dec.metric_closed_form();
    assert_eq!(g.len(), 4);
    for gi in &g {
        assert!(max_abs_diff(&gi.data, &want.data) < 1e-14);
    }
    let m = magnification(&dec, &z).unwrap();
    let want_m = det3(&want).sqrt();
    for mi in m {
        assert!((mi - want_m).abs() < 1e-12 * want_m, "{mi} vs {want_m}");
    }
}

#[test]
fn metric_of_sphere_is_r2_diag_1_sin2() {
    let dec = SphereDecoder { radius: 2.0 };
    let z = sphere_points();
    let g = metric(&dec, &z).unwrap();
    let m = magnification(&dec, &z).unwrap();
    for i in 0..z.rows {
        let want = dec.metric_closed_form(z.row(i));
        let theta: f64 = z.get(i, 0);
        assert!((want[3] - 4.0 * theta.sin().powi(2)).abs() < 1e-15);
        assert!(
            max_abs_diff(&g[i].data, &want) < 1e-14,
            "{:?} vs {want:?}",
            g[i].data
        );
        let wm = 4.0 * theta.sin();
        assert!((m[i] - wm).abs() < 1e-13, "{} vs {wm}", m[i]);
        assert!((dec.magnification_closed_form(z.row(i)) - wm).abs() < 1e-15);
    }
    // at the pole the metric is singular: magnification 0, not NaN
    let pole = Mat::from_rows(&[vec![0.0, 0.3]]);
    assert_eq!(magnification(&dec, &pole).unwrap(), vec![0.0]);
}

#[test]
fn metric_of_bump_is_identity_plus_grad_h_outer() {
    let mut dec = bump();
    dec.scale = 0.5;
    let z = random_mat(6, 2, 3);
    let g = metric(&dec, &z).unwrap();
    let m = magnification(&dec, &z).unwrap();
    for i in 0..z.rows {
        let want = dec.metric_closed_form(z.row(i));
        assert!(max_abs_diff(&g[i].data, &want.data) < 1e-14);
        let wm = dec.magnification_closed_form(z.row(i));
        let det = want.get(0, 0) * want.get(1, 1) - want.get(0, 1) * want.get(1, 0);
        assert!((wm - det.sqrt()).abs() < 1e-14);
        assert!((m[i] - wm).abs() < 1e-13 * wm);
    }
}

#[test]
fn analytic_jacobians_match_finite_differences_and_pullbacks() {
    let decs: Vec<Box<dyn Decoder>> = vec![
        Box::new(SphereDecoder { radius: 1.3 }),
        Box::new(bump()),
        Box::new(LinearDecoder::new(random_mat(4, 2, 9))),
    ];
    let z = Mat::from_rows(&[vec![0.7, 0.4], vec![1.9, -0.8]]);
    for dec in &decs {
        let jac = dec.jacobian(&z);
        let h = 1e-6;
        for i in 0..z.rows {
            for c in 0..2 {
                let (mut zp, mut zm) = (
                    Mat::from_rows(&[z.row(i).to_vec()]),
                    Mat::from_rows(&[z.row(i).to_vec()]),
                );
                zp.data[c] += h;
                zm.data[c] -= h;
                let (yp, ym) = (dec.decode(&zp), dec.decode(&zm));
                for r in 0..dec.output_dim() {
                    let fd = (yp.data[r] - ym.data[r]) / (2.0 * h);
                    assert!((fd - jac[i].get(r, c)).abs() < 1e-8);
                }
            }
        }
        let v = random_mat(2, dec.output_dim(), 4);
        let pb = dec.pullback(&z, &v);
        for i in 0..2 {
            for c in 0..2 {
                let want: f64 = (0..dec.output_dim())
                    .map(|r| jac[i].get(r, c) * v.get(i, r))
                    .sum();
                assert!((pb.get(i, c) - want).abs() < 1e-14);
            }
        }
    }
}

#[test]
fn metric_rejects_bad_input() {
    let dec = SphereDecoder::unit();
    assert!(matches!(
        metric(&dec, &Mat::zeros(2, 3)),
        Err(GeometryError::Core(CoreError::Dim { .. }))
    ));
    let nan = Mat::from_rows(&[vec![f64::NAN, 0.0]]);
    assert!(matches!(
        magnification(&dec, &nan),
        Err(GeometryError::NonFinite { .. })
    ));
    assert_eq!(metric(&dec, &Mat::zeros(0, 2)).unwrap(), Vec::<Mat>::new());
}

// ---------------------------------------------------------------- curve measures

#[test]
fn curve_measures_of_straight_line_under_linear_decoder() {
    let dec = LinearDecoder {
        a: random_mat(6, 3, 5),
        b: vec![1.0; 6],
    };
    let (a, b) = ([0.1, -0.4, 0.9], [1.2, 0.3, -0.5]);
    let m = 8;
    let c = curve_measures(&dec, &straight_line(&a, &b, m)).unwrap();
    let l = dec.distance(&a, &b);
    assert!((c.length - l).abs() < 1e-13 * l);
    assert!((c.metric_length - l).abs() < 1e-13 * l);
    // equal spacing: 2E = L² exactly
    assert!((c.energy - 0.5 * l * l).abs() < 1e-13 * l * l);
    assert!((c.max_step - l / m as f64).abs() < 1e-13 && (c.min_step - l / m as f64).abs() < 1e-13);
    assert!((c.latent_length - dist(&a, &b)).abs() < 1e-14);
    assert_eq!(c.segments, m);
}

fn dist(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y) * (x - y))
        .sum::<f64>()
        .sqrt()
}

#[test]
fn curve_measures_along_the_equator() {
    // θ = π/2, φ from 0 to 1: metric length exactly 1, chord length M·2 sin(1/2M)
    let dec = SphereDecoder::unit();
    let m = 10;
    let half_pi = std::f64::consts::FRAC_PI_2;
    let c = curve_measures(&dec, &straight_line(&[half_pi, 0.0], &[half_pi, 1.0], m)).unwrap();
    assert!((c.metric_length - 1.0).abs() < 1e-14);
    let chord = m as f64 * 2.0 * (0.5 / m as f64).sin();
    assert!((c.length - chord).abs() < 1e-14);
    assert!(
        (c.energy - 0.5 * m as f64 * m as f64 * (2.0 * (0.5 / m as f64).sin()).powi(2)).abs()
            < 1e-14
    );
}

#[test]
fn metric_length_converges_to_length_on_a_curved_path() {
    let dec = bump();
    let coarse = curve_measures(&dec, &straight_line(&[-2.0, 0.3], &[2.0, 0.1], 8)).unwrap();
    let fine = curve_measures(&dec, &straight_line(&[-2.0, 0.3], &[2.0, 0.1], 400)).unwrap();
    assert!((fine.length - fine.metric_length).abs() < 1e-5 * fine.length);
    assert!(
        (coarse.metric_length - fine.length).abs() < (coarse.length - fine.length).abs() + 1e-12
    );
}

#[test]
fn energy_gradient_matches_finite_differences() {
    let decs: Vec<(Box<dyn Decoder>, Mat)> = vec![
        (
            Box::new(bump()),
            perturbed_line(&[-2.0, 0.3], &[2.0, 0.1], 7, 0.3, 11),
        ),
        (
            Box::new(SphereDecoder { radius: 0.7 }),
            perturbed_line(&[1.0, 0.2], &[2.0, 1.8], 7, 0.2, 12),
        ),
        (
            Box::new(LinearDecoder {
                a: random_mat(5, 2, 13),
                b: vec![0.0; 5],
            }),
            perturbed_line(&[0.0, 0.0], &[1.0, 2.0], 5, 0.3, 14),
        ),
    ];
    for (dec, curve) in &decs {
        let eg = energy_gradient(dec.as_ref(), curve).unwrap();
        let cm = curve_measures(dec.as_ref(), curve).unwrap();
        assert!((eg.energy - cm.energy).abs() < 1e-14 * cm.energy);
        assert!((eg.length - cm.length).abs() < 1e-14 * cm.length);
        let h = 1e-6;
        let scale = eg.gradient.data.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        for i in 1..curve.rows - 1 {
            for c in 0..curve.cols {
                let (mut p, mut m) = (curve.clone(), curve.clone());
                p.data[i * curve.cols + c] += h;
                m.data[i * curve.cols + c] -= h;
                let fd = (curve_measures(dec.as_ref(), &p).unwrap().energy
                    - curve_measures(dec.as_ref(), &m).unwrap().energy)
                    / (2.0 * h);
                let an = eg.gradient.get(i - 1, c);
                assert!(
                    (fd - an).abs() < 1e-6 * scale,
                    "point {i} coord {c}: fd {fd} vs analytic {an}"
                );
            }
        }
    }
}

#[test]
fn gradient_is_the_papers_formula() {
    // ∇_{z_i}E = −(1/δt) J(z_i)ᵀ (g_{i+1} − 2g_i + g_{i−1})
    let dec = SphereDecoder::unit();
    let curve = perturbed_line(&[1.0, 0.2], &[2.0, 1.8], 4, 0.2, 3);
    let eg = energy_gradient(&dec, &curve).unwrap();
    let y = dec.decode(&curve);
    let jac = dec.jacobian(&curve);
    let inv_dt = (curve.rows - 1) as f64;
    for i in 1..curve.rows - 1 {
        for c in 0..2 {
            let want: f64 = -inv_dt
                * (0..3)
                    .map(|r| {
                        jac[i].get(r, c) * (y.get(i + 1, r) - 2.0 * y.get(i, r) + y.get(i - 1, r))
                    })
                    .sum::<f64>();
            assert!((eg.gradient.get(i - 1, c) - want).abs() < 1e-13);
        }
    }
}

// ---------------------------------------------------------------- resampling

#[test]
fn resample_polyline_by_arc_length() {
    let poly = Mat::from_rows(&[
        vec![0.0, 0.0],
        vec![1.0, 0.0],
        vec![1.0, 0.0],
        vec![1.0, 1.0],
    ]);
    let r = resample_polyline(&poly, 5).unwrap();
    let want = [0.0, 0.0, 0.5, 0.0, 1.0, 0.0, 1.0, 0.5, 1.0, 1.0];
    assert!(max_abs_diff(&r.data, &want) < 1e-15, "{:?}", r.data);
    let two = resample_polyline(&poly, 2).unwrap();
    assert_eq!(two.data, vec![0.0, 0.0, 1.0, 1.0]);
    let flat = resample_polyline(&Mat::from_rows(&[vec![2.0, 3.0], vec![2.0, 3.0]]), 4).unwrap();
    assert_eq!(flat.data, [2.0, 3.0].repeat(4));
    assert!(matches!(
        resample_polyline(&poly, 1),
        Err(GeometryError::TooFew { .. })
    ));
    assert!(matches!(
        resample_polyline(&Mat::from_rows(&[vec![1.0]]), 4),
        Err(GeometryError::TooFew { .. })
    ));
}

#[test]
fn reparametrize_equalises_manifold_steps() {
    let dec = SphereDecoder::unit();
    // equal latent steps along a meridian-crossing line are unequal on the sphere
    let mut curve = straight_line(&[0.5, 0.0], &[2.5, 2.0], 20);
    for i in 1..20 {
        let t = i as f64 / 20.0;
        curve
            .row_mut(i)
            .copy_from_slice(&[0.5 + 2.0 * t * t, 2.0 * t * t]);
    }
    let before = curve_measures(&dec, &curve).unwrap();
    let r = reparametrize_equal_spacing(&dec, &curve, 3).unwrap();
    let after = curve_measures(&dec, &r).unwrap();
    assert!(before.max_step / before.min_step > 5.0);
    assert!(
        after.max_step / after.min_step < 1.01,
        "{}",
        after.max_step / after.min_step
    );
    assert_eq!(r.row(0), curve.row(0));
    assert_eq!(r.row(20), curve.row(20));
    assert!(after.energy < before.energy);
}

// ---------------------------------------------------------------- geodesics

fn configs(n: usize) -> Vec<GeodesicConfig> {
    let mut v = Vec::new();
    for method in [Method::Lbfgs, Method::GradientDescent] {
        for preconditioner in [Preconditioner::Laplacian, Preconditioner::None] {
            v.push(GeodesicConfig {
                n_interior: n,
                method,
                preconditioner,
                max_iterations: 50_000,
                ..GeodesicConfig::default()
            });
        }
    }
    v
}

#[test]
fn linear_decoder_geodesic_is_the_straight_line() {
    let dec = LinearDecoder {
        a: random_mat(7, 3, 21),
        b: vec![0.5; 7],
    };
    let (a, b) = ([0.2, -1.0, 0.4], [-0.7, 0.8, 1.1]);
    let exact = dec.distance(&a, &b);
    let n = 12;
    for cfg in configs(n) {
        // from the line: already stationary (zero gradient), stops at once
        let g0 = solve_geodesic(&dec, &a, &b, &Init::Linear, &cfg).unwrap();
        assert_eq!(g0.iterations, 0);
        assert_eq!(g0.reason, Termination::GradientRelative);
        assert!((g0.length - exact).abs() < 1e-12 * exact);
        // from a perturbed path: back onto the equally spaced line
        let init = Init::Path(perturbed_line(&a, &b, n, 0.3, 22));
        let g = solve_geodesic(&dec, &a, &b, &init, &cfg).unwrap();
        assert_eq!(g.reason, Termination::GradientRelative, "{cfg:?}");
        assert!(
            (g.length - exact).abs() < 1e-9 * exact,
            "{cfg:?}: {} vs {exact}",
            g.length
        );
        let line = straight_line(&a, &b, n + 1);
        let dev = max_abs_diff(&g.path.data, &line.data);
        assert!(dev < 1e-5 * dist(&a, &b), "{cfg:?}: deviation {dev}");
        assert!(non_increasing(&g.energy_history));
        assert_eq!(g.energy_history.len(), g.iterations + 1);
        assert_eq!(g.length_history.len(), g.iterations + 1);
    }
}

/// The great circle through g(a), g(b): unit normal of its plane.
fn plane_normal(dec: &SphereDecoder, a: &[f64], b: &[f64]) -> [f64; 3] {
    let (p, q) = (dec.point(a), dec.point(b));
    let c = [
        p[1] * q[2] - p[2] * q[1],
        p[2] * q[0] - p[0] * q[2],
        p[0] * q[1] - p[1] * q[0],
    ];
    let n = (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt();
    [c[0] / n, c[1] / n, c[2] / n]
}

fn check_great_circle(dec: &SphereDecoder, a: &[f64], b: &[f64], g: &Geodesic, what: &str) {
    let exact = dec.distance(a, b);
    let m = (g.path.rows - 1) as f64;
    assert!(
        (g.length - exact).abs() < 1e-3 * exact,
        "{what}: length {} vs {exact}",
        g.length
    );
    // the discrete optimum: M equal chords of the great-circle arc
    let chords = m * 2.0 * dec.radius * (exact / dec.radius / (2.0 * m)).sin();
    assert!(
        (g.length - chords).abs() < 1e-7 * exact,
        "{what}: length {} vs equal chords {chords}",
        g.length
    );
    let nrm = plane_normal(dec, a, b);
    for i in 0..g.path.rows {
        let p = dec.point(g.path.row(i));
        let off = (p[0] * nrm[0] + p[1] * nrm[1] + p[2] * nrm[2]).abs();
        assert!(
            off < 1e-5 * dec.radius,
            "{what}: point {i} off the great circle by {off}"
        );
    }
    assert!(
        non_increasing(&g.energy_history),
        "{what}: energy increased"
    );
    assert!(g.length < g.length_line);
}

#[test]
fn sphere_geodesic_is_the_great_circle_from_line_and_perturbed_starts() {
    let dec = SphereDecoder::unit();
    let (a, b) = ([1.0, 0.2], [2.0, 1.8]);
    let n = 40;
    for cfg in configs(n) {
        let g = solve_geodesic(&dec, &a, &b, &Init::Linear, &cfg).unwrap();
        assert_eq!(g.reason, Termination::GradientRelative, "{cfg:?}");
        check_great_circle(
            &dec,
            &a,
            &b,
            &g,
            &format!("line start {:?}/{:?}", cfg.method, cfg.preconditioner),
        );
        for seed in 0..3 {
            let init = Init::Path(perturbed_line(&a, &b, n, 0.25, 100 + seed));
            let g = solve_geodesic(&dec, &a, &b, &init, &cfg).unwrap();
            assert_eq!(g.reason, Termination::GradientRelative, "{cfg:?}");
            check_great_circle(
                &dec,
                &a,
                &b,
                &g,
                &format!(
                    "perturbed start {seed} {:?}/{:?}",
                    cfg.method, cfg.preconditioner
                ),
            );
        }
    }
}

#[test]
fn sphere_geodesic_from_a_coarse_path_and_with_reparametrisation() {
    let dec = SphereDecoder { radius: 3.0 };
    let (a, b) = ([0.9, -0.5], [2.1, 1.0]);
    // a 3-point "graph path" with a detour, resampled inside the solver
    let path = Mat::from_rows(&[a.to_vec(), vec![1.8, -0.6], b.to_vec()]);
    let cfg = GeodesicConfig {
        n_interior: 30,
        reparametrize: true,
        ..GeodesicConfig::default()
    };
    let g = solve_geodesic(&dec, &a, &b, &Init::Path(path), &cfg).unwrap();
    assert_eq!(g.path.rows, 32);
    check_great_circle(&dec, &a, &b, &g, "coarse path + reparametrise");
    let cm = curve_measures(&dec, &g.path).unwrap();
    assert!(cm.max_step / cm.min_step < 1.0 + 1e-4);
}

#[test]
fn energy_never_increases_on_a_bumpy_surface_and_solvers_agree() {
    let dec = bump();
    let (a, b) = ([-2.0, 0.3], [2.0, 0.1]);
    let n = 24;
    let mut results = Vec::new();
    for cfg in configs(n) {
        for init in [Init::Linear, Init::Path(perturbed_line(&a, &b, n, 0.2, 7))] {
            let g = solve_geodesic(&dec, &a, &b, &init, &cfg).unwrap();
            assert!(non_increasing(&g.energy_history), "{cfg:?}");
            assert!(g.energy <= g.energy_history[0]);
            assert_eq!(
                g.reason,
                Termination::GradientRelative,
                "{cfg:?}: {:?} after {}",
                g.reason,
                g.iterations
            );
            results.push(g);
        }
    }
    // the geodesic avoids the bump: clearly shorter than the straight line
    let best = &results[0];
    assert!(
        best.length < 0.9 * best.length_line,
        "{} vs {}",
        best.length,
        best.length_line
    );
    // the fast solver and the slow baseline land on the same curve
    for g in &results {
        assert!(
            (g.energy - best.energy).abs() < 1e-8 * best.energy,
            "{} vs {}",
            g.energy,
            best.energy
        );
        assert!(
            max_abs_diff(&g.path.data, &best.path.data) < 1e-4,
            "{}",
            max_abs_diff(&g.path.data, &best.path.data)
        );
    }
    // L-BFGS + Laplacian needs far fewer evaluations than plain gradient descent
    let fast = &results[0];
    let slow = &results[6];
    assert!(
        fast.evaluations * 10 < slow.evaluations,
        "{} vs {}",
        fast.evaluations,
        slow.evaluations
    );
}

#[test]
fn literal_tolerance_stops_at_once_on_small_scale_but_relative_rule_continues() {
    // decoded coordinates of millimetre size (radius 1e-3 m): the straight line
    // already has Σ‖∇E‖² ≪ 1e-8
    let dec = SphereDecoder { radius: 1e-3 };
    // along a circle of latitude: the latent line is 22 % longer than the great circle
    let (a, b) = ([0.6, -1.2], [0.6, 1.2]);
    let n = 20;
    let literal =
        solve_geodesic(&dec, &a, &b, &Init::Linear, &GeodesicConfig::paper(n, 1e-8)).unwrap();
    assert!(literal.iterations <= 1, "{}", literal.iterations);
    assert_eq!(literal.reason, Termination::GradientAbsolute);
    assert!(literal.grad_sq_sum < 1e-8);
    let exact = dec.distance(&a, &b);
    assert!(
        (literal.length - exact) / exact > 0.05,
        "the line is far from the geodesic"
    );

    let relative = GeodesicConfig {
        grad_tol_abs: None,
        grad_tol_rel: 1e-6,
        max_iterations: 100_000,
        ..GeodesicConfig::paper(n, 0.0)
    };
    let g = solve_geodesic(&dec, &a, &b, &Init::Linear, &relative).unwrap();
    assert_eq!(g.reason, Termination::GradientRelative);
    assert!(g.iterations > 50, "{}", g.iterations);
    assert!((g.length - exact).abs() < 1e-3 * exact);
    assert!(non_increasing(&g.energy_history));
    // the rule is scale-free: the same solve on the unit sphere takes the same path
    let unit = solve_geodesic(&SphereDecoder::unit(), &a, &b, &Init::Linear, &relative).unwrap();
    assert_eq!(unit.iterations, g.iterations);
    let d = max_abs_diff(&unit.path.data, &g.path.data);
    assert!(d < 1e-7, "{d}");
}

#[test]
fn other_terminations() {
    let dec = bump();
    let (a, b) = ([-2.0, 0.3], [2.0, 0.1]);
    let base = GeodesicConfig {
        n_interior: 16,
        method: Method::GradientDescent,
        preconditioner: Preconditioner::None,
        grad_tol_rel: 0.0,
        ..GeodesicConfig::default()
    };
    let cap = solve_geodesic(
        &dec,
        &a,
        &b,
        &Init::Linear,
        &GeodesicConfig {
            max_iterations: 7,
            energy_window: 0,
            ..base.clone()
        },
    )
    .unwrap();
    assert_eq!(
        (cap.reason, cap.iterations),
        (Termination::MaxIterations, 7)
    );
    let t = solve_geodesic(
        &dec,
        &a,
        &b,
        &Init::Linear,
        &GeodesicConfig {
            time_limit_s: Some(0.0),
            ..base.clone()
        },
    )
    .unwrap();
    assert_eq!((t.reason, t.iterations), (Termination::TimeLimit, 0));
    let e = solve_geodesic(
        &dec,
        &a,
        &b,
        &Init::Linear,
        &GeodesicConfig {
            energy_rel_tol: 1e-3,
            energy_window: 5,
            max_iterations: 100_000,
            ..base.clone()
        },
    )
    .unwrap();
    assert_eq!(e.reason, Termination::EnergyChange);
    let h = &e.energy_history;
    assert!(h[h.len() - 6] - h[h.len() - 1] <= 1e-3 * h[h.len() - 1]);
    // coinciding endpoints and a constant start: nothing to do
    let d = solve_geodesic(&dec, &a, &a, &Init::Linear, &GeodesicConfig::default()).unwrap();
    assert_eq!(
        (d.reason, d.iterations, d.energy),
        (Termination::Degenerate, 0, 0.0)
    );
    // a loop from a to a collapses towards the constant curve
    let mut lp = perturbed_line(&a, &a, 10, 0.5, 3);
    lp.row_mut(0).copy_from_slice(&a);
    lp.row_mut(11).copy_from_slice(&a);
    let l = solve_geodesic(
        &dec,
        &a,
        &a,
        &Init::Path(lp),
        &GeodesicConfig {
            n_interior: 10,
            ..GeodesicConfig::default()
        },
    )
    .unwrap();
    assert!(
        l.energy < 1e-9 * l.energy_history[0],
        "{} from {}",
        l.energy,
        l.energy_history[0]
    );
}

#[test]
fn bad_input_gives_errors() {
    let dec = SphereDecoder::unit();
    let cfg = GeodesicConfig::default();
    let r = solve_geodesic(
        &dec,
        &[1.0, 0.0, 0.0],
        &[1.0, 1.0, 0.0],
        &Init::Linear,
        &cfg,
    );
    assert!(
        matches!(r, Err(GeometryError::Core(CoreError::Dim { .. }))),
        "{r:?}"
    );
    let r = solve_geodesic(&dec, &[1.0, 0.0], &[1.0], &Init::Linear, &cfg);
    assert!(
        matches!(r, Err(GeometryError::Core(CoreError::Dim { .. }))),
        "{r:?}"
    );
    let r = solve_geodesic(&dec, &[1.0, f64::NAN], &[1.0, 1.0], &Init::Linear, &cfg);
    assert!(matches!(r, Err(GeometryError::NonFinite { .. })), "{r:?}");
    // the two-stage solve: decoders of different latent widths, a bad coarse tolerance
    let wide = LinearDecoder::new(random_mat(4, 3, 9));
    let (a, b) = ([1.0, 0.0], [1.0, 1.0]);
    let r = solve_geodesic_refined(&wide, &dec, &a, &b, &Init::Linear, &cfg, 1e-4);
    assert!(
        matches!(
            r,
            Err(GeometryError::Core(CoreError::Dim {
                expected: 2,
                got: 3,
                ..
            }))
        ),
        "{r:?}"
    );
    for tol in [-1e-4, f64::NAN, f64::INFINITY] {
        let r = solve_geodesic_refined(&dec, &dec, &a, &b, &Init::Linear, &cfg, tol);
        assert!(matches!(r, Err(GeometryError::Config(_))), "{tol}: {r:?}");
    }
    let wrong = Mat::from_rows(&[vec![1.0, 0.1], vec![1.0, 1.0]]);
    let r = solve_geodesic(&dec, &[1.0, 0.0], &[1.0, 1.0], &Init::Path(wrong), &cfg);
    assert!(
        matches!(r, Err(GeometryError::EndpointMismatch { .. })),
        "{r:?}"
    );
    let r = solve_geodesic(
        &dec,
        &[1.0, 0.0],
        &[1.0, 1.0],
        &Init::Linear,
        &GeodesicConfig {
            n_interior: 0,
            ..cfg.clone()
        },
    );
    assert!(matches!(r, Err(GeometryError::Config(_))), "{r:?}");
    let r = solve_geodesic(
        &dec,
        &[1.0, 0.0],
        &[1.0, 1.0],
        &Init::Linear,
        &GeodesicConfig {
            wolfe_c2: 1e-5,
            ..cfg.clone()
        },
    );
    assert!(matches!(r, Err(GeometryError::Config(_))), "{r:?}");
    assert!(matches!(
        energy_gradient(&dec, &Mat::zeros(2, 2)),
        Err(GeometryError::TooFew { .. })
    ));
    assert!(matches!(
        curve_measures(&dec, &Mat::zeros(1, 2)),
        Err(GeometryError::TooFew { .. })
    ));
    let msg = GeometryError::from(CoreError::Dim {
        what: "endpoints: columns (latent dimension)".into(),
        expected: 2,
        got: 3,
    })
    .to_string();
    assert_eq!(
        msg,
        "dimension mismatch: endpoints: columns (latent dimension): expected 2, got 3"
    );
}

#[test]
fn batch_equals_sequential() {
    let dec = bump();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut problems: Vec<GeodesicProblem> = (0..12)
        .map(|i| {
            let start = vec![rng.random_range(-2.0..2.0), rng.random_range(-2.0..2.0)];
            let end = vec![rng.random_range(-2.0..2.0), rng.random_range(-2.0..2.0)];
            let init = if i % 2 == 0 {
                Init::Linear
            } else {
                Init::Path(perturbed_line(&start, &end, 3, 0.1, i))
            };
            GeodesicProblem { start, end, init }
        })
        .collect();
    // a bad pair in the middle only spoils its own slot
    problems.insert(
        6,
        GeodesicProblem {
            start: vec![0.0],
            end: vec![1.0],
            init: Init::Linear,
        },
    );
    let base = GeodesicConfig {
        n_interior: 15,
        ..GeodesicConfig::default()
    };
    let sequential: Vec<_> = problems
        .iter()
        .map(|p| solve_geodesic(&dec, &p.start, &p.end, &p.init, &base))
        .collect();
    for (method, batch_pairs) in [
        (Method::Lbfgs, 1),
        (Method::Lbfgs, 5),
        (Method::Lbfgs, 16),
        (Method::GradientDescent, 4),
    ] {
        let cfg = GeodesicConfig {
            method,
            batch_pairs,
            max_iterations: 20_000,
            ..base.clone()
        };
        let sequential: Vec<_> = if method == Method::Lbfgs {
            sequential.clone()
        } else {
            problems
                .iter()
                .map(|p| solve_geodesic(&dec, &p.start, &p.end, &p.init, &cfg))
                .collect()
        };
        let batch = solve_geodesics(&dec, &problems, &cfg);
        assert_eq!(batch.len(), 13);
        for (i, (s, r)) in sequential.iter().zip(&batch).enumerate() {
            if i == 6 {
                assert!(
                    matches!(r, Err(GeometryError::Core(CoreError::Dim { .. }))),
                    "{r:?}"
                );
                continue;
            }
            let (s, r) = (s.as_ref().unwrap(), r.as_ref().unwrap());
            assert_eq!(r.path, s.path, "pair {i}, batch_pairs {batch_pairs}");
            assert_eq!(r.energy_history, s.energy_history);
            assert_eq!(
                (r.iterations, r.evaluations, r.reason),
                (s.iterations, s.evaluations, s.reason)
            );
            assert!(r.length <= r.length_line + 1e-12);
        }
    }
}

#[test]
fn config_serde_round_trip_and_partial_json() {
    let cfg = GeodesicConfig::default();
    let js = serde_json::to_string(&cfg).unwrap();
    let back: GeodesicConfig = serde_json::from_str(&js).unwrap();
    assert_eq!(back, cfg);
    let partial: GeodesicConfig =
        serde_json::from_str(r#"{"n_interior": 50, "method": "gradient-descent"}"#).unwrap();
    assert_eq!(partial.n_interior, 50);
    assert_eq!(partial.method, Method::GradientDescent);
    assert_eq!(partial.grad_tol_rel, 1e-6);
}
