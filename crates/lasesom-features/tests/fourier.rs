//! Oracles and invariants of the Fourier descriptor and its R².

use lasesom_core::{Point, Shape};
use lasesom_features::*;
use nalgebra::DMatrix;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::PI;

/// A random smooth open bar of q markers (uneven spacing).
fn random_bar(q: usize, seed: u64) -> Shape {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (a, b, c) = (
        rng.random::<f64>(),
        rng.random::<f64>(),
        rng.random::<f64>(),
    );
    let mut t = 0.0;
    (0..q)
        .map(|_| {
            t += 0.5 + rng.random::<f64>();
            let s = t / q as f64;
            [
                s + 0.1 * (3.0 * s + a).sin(),
                0.3 * (2.0 * s * b).cos(),
                0.2 * s * s * c + 0.05 * rng.random::<f64>(),
            ]
        })
        .collect()
}

/// A random closed loop of q markers (uneven spacing).
fn random_loop(q: usize, seed: u64) -> Shape {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (rx, ry) = (0.5 + rng.random::<f64>(), 0.5 + rng.random::<f64>());
    (0..q)
        .map(|j| {
            let t = 2.0 * PI * (j as f64 + 0.3 * rng.random::<f64>()) / q as f64;
            [
                rx * t.cos(),
                ry * t.sin() + 0.1 * (2.0 * t).sin(),
                0.2 * (3.0 * t).cos() + 0.02 * rng.random::<f64>(),
            ]
        })
        .collect()
}

/// Dense min-norm least squares with nalgebra's SVD on the full design matrix.
fn dense_lstsq(cfg: &FourierConfig, shape: &[Point], ls: &[f64]) -> Vec<f64> {
    let a = cfg.design_matrix(ls);
    let a = DMatrix::from_row_slice(a.rows, a.cols, &a.data);
    let y = DMatrix::from_fn(shape.len(), 3, |j, c| shape[j][c]);
    let sol = a.svd(true, true).solve(&y, 1e-12).unwrap(); // m × 3
    let m = cfg.coeffs_per_axis();
    let mut row = vec![0.0; 3 * m];
    for c in 0..3 {
        for i in 0..m {
            row[c * m + i] = sol[(i, c)];
        }
    }
    row
}

#[test]
fn fit_equals_dense_least_squares_solve() {
    for (periodic, param) in [
        (Periodisation::ForthAndBack, Parametrisation::ChordLength),
        (Periodisation::ForthAndBack, Parametrisation::Uniform),
        (Periodisation::Closed, Parametrisation::ChordLength),
        (Periodisation::Closed, Parametrisation::Uniform),
    ] {
        // over-determined (q = 30) and under-determined (q = 8) cases
        for (q, n) in [(30usize, 4usize), (30, 9), (8, 3), (8, 6), (8, 12)] {
            let cfg = FourierConfig {
                harmonics: n,
                param,
                periodic,
                ridge: 0.0,
            };
            let shapes: Vec<Shape> = (0..5)
                .map(|s| {
                    if periodic == Periodisation::Closed {
                        random_loop(q, s)
                    } else {
                        random_bar(q, s)
                    }
                })
                .collect();
            let batch = cfg.fit_batch(&shapes).unwrap();
            for (s, shape) in shapes.iter().enumerate() {
                let fit = cfg.fit(shape).unwrap();
                let want = dense_lstsq(&cfg, shape, &fit.params);
                let scale = want.iter().fold(1.0f64, |m, v| m.max(v.abs()));
                let err = fit
                    .coeffs
                    .iter()
                    .zip(&want)
                    .map(|(x, y)| (x - y).abs())
                    .fold(0.0, f64::max)
                    / scale;
                assert!(
                    err < 1e-9,
                    "{periodic:?} {param:?} q={q} N={n} shape {s}: {err:e}"
                );
                let err_b = batch
                    .coeffs
                    .row(s)
                    .iter()
                    .zip(&want)
                    .map(|(x, y)| (x - y).abs())
                    .fold(0.0, f64::max)
                    / scale;
                assert!(
                    err_b < 1e-9,
                    "batch {periodic:?} {param:?} q={q} N={n}: {err_b:e}"
                );
                assert_eq!(batch.params(s), &fit.params[..]);
            }
        }
    }
}

#[test]
fn ridge_matches_closed_form() {
    let cfg = FourierConfig {
        harmonics: 5,
        param: Parametrisation::ChordLength,
        periodic: Periodisation::ForthAndBack,
        ridge: 0.3,
    };
    let shape = random_bar(9, 4);
    let fit = cfg.fit(&shape).unwrap();
    let a = cfg.design_matrix(&fit.params);
    let a = DMatrix::from_row_slice(a.rows, a.cols, &a.data);
    let y = DMatrix::from_fn(9, 3, |j, c| shape[j][c]);
    let g = a.transpose() * &a + DMatrix::identity(6, 6) * 0.3;
    let sol = g.cholesky().unwrap().solve(&(a.transpose() * y));
    for c in 0..3 {
        for i in 0..6 {
            assert!((fit.coeffs[c * 6 + i] - sol[(i, c)]).abs() < 1e-12);
        }
    }
}

#[test]
fn known_sinusoids_are_recovered_exactly_and_r2_is_one() {
    // closed: x = 1 + 0.5 cos 2πl − 0.2 sin 6πl, y = 0.3 sin 2πl, z = −2 + 0.1 cos 4πl
    let cfg = FourierConfig::closed(3, Parametrisation::Uniform);
    let curve = |l: f64| -> Point {
        [
            1.0 + 0.5 * (2.0 * PI * l).cos() - 0.2 * (6.0 * PI * l).sin(),
            0.3 * (2.0 * PI * l).sin(),
            -2.0 + 0.1 * (4.0 * PI * l).cos(),
        ]
    };
    let q = 16;
    let shape: Shape = (0..q).map(|j| curve(j as f64 / q as f64)).collect();
    let fit = cfg.fit(&shape).unwrap();
    #[rustfmt::skip]
    let want = [1.0, 0.5, 0.0, 0.0, 0.0, 0.0, -0.2,
                0.0, 0.0, 0.3, 0.0, 0.0, 0.0, 0.0,
                -2.0, 0.0, 0.0, 0.1, 0.0, 0.0, 0.0];
    for (x, w) in fit.coeffs.iter().zip(want) {
        assert!((x - w).abs() < 1e-13, "{:?}", fit.coeffs);
    }
    for k in 0..50 {
        let l = k as f64 / 50.0 + 0.003;
        let (p, w) = (fit.evaluate(l), curve(l));
        assert!((0..3).all(|c| (p[c] - w[c]).abs() < 1e-12));
    }
    let r = r2_per_shape(&cfg, std::slice::from_ref(&shape), None).unwrap();
    assert!(
        (r.fit[0] - 1.0).abs() < 1e-14 && (r.holdout[0] - 1.0).abs() < 1e-12,
        "{r:?}"
    );

    // forth-and-back: a cosine series in π l, sampled uniformly on [0, 1]
    let cfg = FourierConfig {
        harmonics: 4,
        param: Parametrisation::Uniform,
        periodic: Periodisation::ForthAndBack,
        ridge: 0.0,
    };
    let bar = |l: f64| -> Point {
        [
            0.5 - 0.5 * (PI * l).cos(),
            0.2 * (2.0 * PI * l).cos(),
            0.05 * (4.0 * PI * l).cos() + 0.1 * (3.0 * PI * l).cos(),
        ]
    };
    let shape: Shape = (0..12).map(|j| bar(j as f64 / 11.0)).collect();
    let fit = cfg.fit(&shape).unwrap();
    #[rustfmt::skip]
    let want = [0.5, -0.5, 0.0, 0.0, 0.0,
                0.0, 0.0, 0.2, 0.0, 0.0,
                0.0, 0.0, 0.0, 0.1, 0.05];
    for (x, w) in fit.coeffs.iter().zip(want) {
        assert!((x - w).abs() < 1e-13, "{:?}", fit.coeffs);
    }
    let dense: Shape = (0..200).map(|k| bar(k as f64 / 199.0)).collect();
    // the dense curve is parametrised by its own chord length, which differs from the
    // uniform marker parameter of this non-uniformly traversed curve: use a curve
    // traversed at unit speed for the dense check instead (a straight segment)
    let line = |l: f64| -> Point { [2.0 * l, 1.0 - l, 0.5 * l] };
    let lshape: Shape = (0..8).map(|j| line(j as f64 / 7.0)).collect();
    let ldense: Shape = (0..300).map(|k| line(k as f64 / 299.0)).collect();
    let cfg_l = FourierConfig::new(7);
    let r = r2_per_shape(&cfg_l, &[lshape], Some(&[ldense])).unwrap();
    // N = 7: 8 coefficients interpolate 8 markers; between them the curve is still
    // close to the line (dense R² high) but leaving a marker out extrapolates badly
    assert!((r.fit[0] - 1.0).abs() < 1e-14, "{r:?}");
    assert!(r.dense.as_ref().unwrap()[0] > 0.998, "{r:?}");
    assert!(r.holdout[0] < 0.0, "{r:?}");
    assert_eq!(dense.len(), 200);

    // a circle is exact for the closed series with N = 1, on markers and densely
    let circle = |l: f64| -> Point { [(2.0 * PI * l).cos(), (2.0 * PI * l).sin(), 0.5] };
    let cshape: Shape = (0..8).map(|j| circle(j as f64 / 8.0)).collect();
    let cdense: Shape = (0..1000).map(|k| circle(k as f64 / 1000.0)).collect();
    let r = r2_per_shape(
        &FourierConfig::closed(1, Parametrisation::ChordLength),
        &[cshape],
        Some(&[cdense]),
    )
    .unwrap();
    assert!(
        (r.fit[0] - 1.0).abs() < 1e-14 && (r.dense.as_ref().unwrap()[0] - 1.0).abs() < 1e-12,
        "{r:?}"
    );
    assert!((r.holdout[0] - 1.0).abs() < 1e-12, "{r:?}");
}

/// Forth-and-back does not ring at the ends of an open bar; fitting it as a closed
/// loop does (the jump between the ends causes Gibbs overshoot).
#[test]
fn forth_and_back_does_not_ring_at_the_ends() {
    let q = 60;
    let bar: Shape = (0..q)
        .map(|j| [j as f64 / (q - 1) as f64, 0.0, 0.0])
        .collect();
    let dense: Vec<f64> = (0..=1000).map(|k| k as f64 / 1000.0).collect();
    for n in [3usize, 6, 10] {
        let fb = FourierConfig {
            harmonics: n,
            param: Parametrisation::Uniform,
            periodic: Periodisation::ForthAndBack,
            ridge: 0.0,
        };
        let cl = FourierConfig {
            harmonics: n,
            param: Parametrisation::Uniform,
            periodic: Periodisation::Closed,
            ridge: 0.0,
        };
        let rf = fb
            .reconstruct(&fb.fit(&bar).unwrap().coeffs, &dense)
            .unwrap();
        let closed_fit = cl.fit(&bar).unwrap();
        // closed: l ∈ [0, 1) runs over the markers, evaluate over the same span
        let span: Vec<f64> = dense
            .iter()
            .map(|l| l * (q - 1) as f64 / q as f64)
            .collect();
        let rc = cl.reconstruct(&closed_fit.coeffs, &span).unwrap();
        let max_err = |r: &Shape, ls: &[f64], scale: f64| {
            r.iter()
                .zip(ls)
                .map(|(p, l)| (p[0] - l * scale).abs())
                .fold(0.0, f64::max)
        };
        let overshoot = |r: &Shape| {
            r.iter()
                .map(|p| (-p[0]).max(p[0] - 1.0))
                .fold(0.0, f64::max)
        };
        let (ef, ec) = (
            max_err(&rf, &dense, 1.0),
            max_err(&rc, &span, q as f64 / (q - 1) as f64),
        );
        // the cosine series of a line (a triangle wave) converges uniformly, error ≈ 0.2/N
        assert!(ef < 0.3 / n as f64, "N={n}: forth-and-back max error {ef}");
        assert!(
            overshoot(&rf) < 1e-3,
            "N={n}: forth-and-back overshoot {}",
            overshoot(&rf)
        );
        assert!(
            ec > 0.3,
            "N={n}: the closed fit pulls both ends towards the jump (max error {ec})"
        );
    }
}

#[test]
fn eq2_layout_evaluate_and_serde() {
    let cfg = FourierConfig::new(2);
    let fit = cfg.fit(&random_bar(10, 1)).unwrap();
    let eq2 = cfg.to_eq2_layout(&fit.coeffs);
    assert_eq!(eq2.len(), 3 * 5);
    let closed = FourierConfig {
        periodic: Periodisation::Closed,
        ..cfg
    };
    // Eq. 2 with ω = π and zero sines is the same curve: evaluate at l/2 with ω = 2π
    for l in [0.0, 0.3, 0.77, 1.0] {
        let (p, q) = (fit.evaluate(l), closed.evaluate(&eq2, l / 2.0));
        assert!((0..3).all(|c| (p[c] - q[c]).abs() < 1e-14));
    }
    let js = serde_json::to_string(&cfg).unwrap();
    assert_eq!(
        js,
        r#"{"harmonics":2,"param":"chord-length","periodic":"forth-and-back","ridge":0.0}"#
    );
    assert_eq!(
        serde_json::from_str::<FourierConfig>(
            r#"{"harmonics":2,"param":"uniform","periodic":"closed"}"#
        )
        .unwrap(),
        FourierConfig::closed(2, Parametrisation::Uniform)
    );
    let rec = cfg
        .reconstruct_batch(
            &cfg.fit_batch(&[random_bar(10, 1)]).unwrap().coeffs,
            &fit.params,
        )
        .unwrap();
    assert_eq!(rec[0], fit.reconstruct_markers());
}

#[test]
fn r2_curves_per_class_increase_with_harmonics() {
    let mut shapes = Vec::new();
    let mut labels = Vec::new();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for s in 0..40 {
        let class = s % 2;
        // class 0: arches, class 1: S-shapes (harder)
        let amp = 0.1 + 0.1 * rng.random::<f64>();
        let shape: Shape = (0..8)
            .map(|j| {
                let t = j as f64 / 7.0;
                let z = if class == 0 {
                    amp * (PI * t).sin()
                } else {
                    amp * (3.0 * PI * t).sin()
                };
                [t, 0.02 * rng.random::<f64>(), z]
            })
            .collect();
        shapes.push(shape);
        labels.push(class);
    }
    let curves = r2_curves(
        &FourierConfig::new(1),
        &[0, 1, 2, 3, 7],
        &shapes,
        &labels,
        None,
    )
    .unwrap();
    assert_eq!(curves.len(), 2);
    for c in &curves {
        assert_eq!(c.n_shapes, 20);
        for w in c.r2_fit.windows(2) {
            assert!(
                w[1] >= w[0] - 1e-12,
                "fit R² is monotone in N: {:?}",
                c.r2_fit
            );
        }
        assert!(
            (c.r2_fit[4] - 1.0).abs() < 1e-12,
            "N = 7 interpolates 8 markers: {:?}",
            c.r2_fit
        );
        assert!(c.r2_holdout[4] < c.r2_fit[4]);
    }
    // the S class is harder at low N
    assert!(curves[1].r2_fit[1] < curves[0].r2_fit[1], "{curves:?}");
    let e = r2_curves(&FourierConfig::new(1), &[1], &shapes, &labels[..3], None).unwrap_err();
    assert!(
        e.to_string()
            .contains("labels vs shapes: expected 40, got 3"),
        "{e}"
    );
}

#[test]
fn fourier_bad_input_is_a_clear_error() {
    let cfg = FourierConfig::new(3);
    let e = cfg
        .fit_batch(&[random_bar(8, 0), vec![[0.5, 0.5, 0.5]; 8]])
        .unwrap_err();
    assert!(
        e.to_string()
            .contains("shape 1: curve has zero chord length"),
        "{e}"
    );
    let e = cfg
        .fit_batch(&[random_bar(8, 0), random_bar(7, 1)])
        .unwrap_err();
    assert!(
        e.to_string().contains("markers in shape 1") && e.to_string().contains("expected 8, got 7"),
        "{e}"
    );
    let mut bad = random_bar(8, 0);
    bad[2][0] = f64::NAN;
    let e = cfg.fit_batch(&[random_bar(8, 0), bad]).unwrap_err();
    assert!(
        e.to_string()
            .contains("shape 1: non-finite coordinate at point 2 (axis 0)"),
        "{e}"
    );
    assert!(cfg
        .fit_batch(&[])
        .unwrap_err()
        .to_string()
        .contains("no shapes"));
    let e = FourierConfig { ridge: -1.0, ..cfg }
        .fit(&random_bar(8, 0))
        .unwrap_err();
    assert!(e.to_string().contains("ridge"), "{e}");
    let e = cfg.reconstruct(&[0.0; 5], &[0.0]).unwrap_err();
    assert!(e.to_string().contains("expected 12, got 5"), "{e}");
    // uniform parametrisation accepts a collapsed shape (fits its point)
    let u = FourierConfig {
        param: Parametrisation::Uniform,
        ..cfg
    };
    let fit = u.fit(&[[1.0, 2.0, 3.0]; 4]).unwrap();
    assert!((fit.evaluate(0.4)[1] - 2.0).abs() < 1e-14);
}
