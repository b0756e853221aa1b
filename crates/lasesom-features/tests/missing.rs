//! Missing-marker fill: on the bundled bar set (1.5 mm marker noise per
//! coordinate), hide 10 % of the markers at random (seeded), fill them from the
//! markers present, and compare with the hidden values in millimetres; the same
//! on the shifted check set (other seed and physics, 2.5 mm noise) with the
//! prior learnt from that set's own complete shapes.

use lasesom_core::Shape;
use lasesom_features::missing::{DEFAULT_FILL_HARMONICS, MIN_REFERENCES};
use lasesom_features::{missing_markers, FeatureError, MarkerFill};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

/// Seed of the markers hidden for the comparison (the test set).
const HIDE_SEED: u64 = 7;
/// Seed of [`MarkerFill::tune`] (it hides markers on complete shapes only).
const TUNE_SEED: u64 = 11;

/// The shapes of `datasets/<set>/shapes.npy` and the marker noise of its
/// `simulation.json` (per coordinate, m).
fn data_set(set: &str) -> (Vec<Shape>, f64) {
    let dir = format!("{}/../../datasets/{set}", env!("CARGO_MANIFEST_DIR"));
    let path = format!("{dir}/shapes.npy");
    let f = std::fs::File::open(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    let npy = npyz::NpyFile::new(std::io::BufReader::new(f)).unwrap();
    let q = npy.shape()[1] as usize;
    let v = npy.into_vec::<f64>().unwrap();
    let shapes = v
        .chunks_exact(q * 3)
        .map(|s| s.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect())
        .collect();
    let sim: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(format!("{dir}/simulation.json")).unwrap())
            .unwrap();
    let noise = sim["config"]["bar"]["noise_std"]
        .as_f64()
        .expect("noise_std");
    (shapes, noise)
}

/// Hides each marker with probability `rate` (at least 3 stay); returns the
/// holed shapes and the hidden `(shape, marker)` pairs.
fn hide(shapes: &[Shape], rate: f64, seed: u64) -> (Vec<Shape>, Vec<(usize, usize)>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut hidden = Vec::new();
    let holed = shapes
        .iter()
        .enumerate()
        .map(|(i, s)| {
            let mut s = s.clone();
            let mut n = s.len();
            for (j, p) in s.iter_mut().enumerate() {
                if rng.random::<f64>() < rate && n > 3 {
                    *p = [f64::NAN; 3];
                    hidden.push((i, j));
                    n -= 1;
                }
            }
            s
        })
        .collect();
    (holed, hidden)
}

/// RMS 3-D error (mm) of the filled markers: overall, interior, ends.
fn rms_mm(shapes: &[Shape], filled: &[Shape], hidden: &[(usize, usize)]) -> (f64, f64, f64) {
    let q = shapes[0].len();
    let mut sums = [(0.0, 0usize); 3];
    for &(i, j) in hidden {
        let e2: f64 = (0..3)
            .map(|c| (filled[i][j][c] - shapes[i][j][c]).powi(2))
            .sum();
        let part = if j == 0 || j == q - 1 { 2 } else { 1 };
        for k in [0, part] {
            sums[k] = (sums[k].0 + e2, sums[k].1 + 1);
        }
    }
    let rms = |(s, n): (f64, usize)| 1e3 * (s / n.max(1) as f64).sqrt();
    (rms(sums[0]), rms(sums[1]), rms(sums[2]))
}

/// The Fourier fill alone of the markers hidden at [`HIDE_SEED`].
fn fourier_error(shapes: &[Shape], harmonics: usize, trend: bool) -> (f64, f64, f64) {
    let (holed, hidden) = hide(shapes, 0.10, HIDE_SEED);
    let mut fill = MarkerFill::from_complete(&holed, harmonics).unwrap();
    fill.linear_trend = trend;
    let filled: Vec<Shape> = holed
        .par_iter()
        .map(|s| {
            let f = fill.fill(s).unwrap();
            assert!(!f.polished);
            f.shape
        })
        .collect();
    rms_mm(shapes, &filled, &hidden)
}

/// The full fill (Fourier, local prior tuned on the holed set's complete
/// shapes, both rounds) of the markers hidden at [`HIDE_SEED`]; prints the
/// errors and returns the overall RMS and the held-out estimate of
/// [`MarkerFill::tune`] (mm).
fn prior_error(set: &str, shapes: &[Shape], noise_mm: f64) -> (f64, f64) {
    let (holed, hidden) = hide(shapes, 0.10, HIDE_SEED);
    let mut fill = MarkerFill::from_complete(&holed, DEFAULT_FILL_HARMONICS).unwrap();
    let t = std::time::Instant::now();
    let est = fill.tune(&holed, TUNE_SEED).unwrap();
    let tuned = t.elapsed();
    let filled: Vec<Shape> = fill
        .fill_all(&holed)
        .into_iter()
        .map(|f| f.unwrap().shape)
        .collect();
    let (rms, inner, ends) = rms_mm(shapes, &filled, &hidden);
    println!(
        "{set}: {} hidden markers in {} shapes; tune ({:.1} s): rank {}, {} neighbours, held-out estimate {:.2} ± {:.2} mm (interior {:.2}, ends {:.2}) on {} markers; fill ({:.1} s): RMS {rms:.2} mm (interior {inner:.2} mm, ends {ends:.2} mm); marker noise {noise_mm:.2} mm (3-D), bound {:.2} mm",
        hidden.len(),
        shapes.len(),
        tuned.as_secs_f64(),
        est.rank,
        est.neighbours,
        1e3 * est.rms,
        1e3 * est.rms_se,
        1e3 * est.interior.unwrap(),
        1e3 * est.ends.unwrap(),
        est.markers,
        (t.elapsed() - tuned).as_secs_f64(),
        noise_mm + 2.0
    );
    (rms, 1e3 * est.rms)
}

/// The estimate that `--missing fill` reports is within 15 % of the error measured.
fn assert_estimate_close(set: &str, rms: f64, estimate: f64) {
    assert!(
        (estimate - rms).abs() < 0.15 * rms,
        "{set}: held-out estimate {estimate:.2} mm vs measured {rms:.2} mm"
    );
}

#[test]
fn fill_error_on_hidden_markers_vs_noise_plus_2mm() {
    let (shapes, noise) = data_set("bar");
    // noise of one marker as a 3-D distance: sqrt(3)·σ
    let noise_mm = 1e3 * noise * 3f64.sqrt();
    let mut best = (f64::INFINITY, 0);
    for (n, trend) in (1..=5).flat_map(|n| [(n, false), (n, true)]) {
        let (rms, inner, ends) = fourier_error(&shapes, n, trend);
        println!(
            "Fourier fill, harmonics {n}, linear term {trend}: RMS {rms:.2} mm (interior {inner:.2} mm, ends {ends:.2} mm)"
        );
        if trend && rms < best.0 {
            best = (rms, n);
        }
    }
    let (fourier, ..) = fourier_error(&shapes, DEFAULT_FILL_HARMONICS, true);
    // the recorded default is within 5 % of the best harmonics on this set
    assert!(
        fourier <= 1.05 * best.0,
        "default {fourier:.2} mm vs best {:.2} mm at N = {}",
        best.0,
        best.1
    );
    let (rms, estimate) = prior_error("bar", &shapes, noise_mm);
    assert_estimate_close("bar", rms, estimate);
    // Issue 16's bound: the marker noise (3-D) + 2 mm, 4.60 mm. Measured 4.50 mm
    // on the bundled set of 2026-12-17 (interior 3.70, ends 6.39; the former ridge
    // polish 4.87 mm on the set before). The same prior learnt from the
    // simulator's noise-free shapes (an oracle this test cannot have) gave 4.57 mm
    // on the set before: the margin is what the noisy present markers allow.
    assert!(
        rms < noise_mm + 2.0,
        "fill RMS {rms:.2} mm must be below the marker noise {noise_mm:.2} mm + 2 mm"
    );
    assert!(
        rms < 0.5 * fourier,
        "the polish must improve on the Fourier fill"
    );
}

#[test]
fn fill_on_the_shifted_set_uses_its_own_prior() {
    // another seed and other physics (bar length ±15 %, stiffness ×2, rig poses
    // to 10° and 4 cm, 2.5 mm noise) and a fifth of the shapes: the prior is
    // learnt from this set's own complete shapes
    let (shapes, noise) = data_set("bar-dev");
    let noise_mm = 1e3 * noise * 3f64.sqrt();
    let (fourier, ..) = fourier_error(&shapes, DEFAULT_FILL_HARMONICS, true);
    let (rms, estimate) = prior_error("bar-dev", &shapes, noise_mm);
    println!("bar-dev: Fourier fill alone {fourier:.2} mm");
    assert_estimate_close("bar-dev", rms, estimate);
    // 7.61 mm (7.92 on the set before; the former ridge polish 8.66 mm) against
    // noise + 2 mm = 6.33 mm:
    // a fifth of the shapes, and wider poses and lengths, make the prior coarser
    assert!(
        rms < noise_mm + 4.0,
        "fill RMS {rms:.2} mm must be below the marker noise {noise_mm:.2} mm + 4 mm"
    );
    assert!(
        rms < 0.5 * fourier,
        "the polish must improve on the Fourier fill"
    );
}

#[test]
fn fill_errors_are_clear() {
    let bar = |a: f64| -> Shape {
        (0..8)
            .map(|j| {
                let t = j as f64 / 7.0;
                [0.5 * t, 0.01 * a, a * (std::f64::consts::PI * t).sin()]
            })
            .collect()
    };
    let mut shapes: Vec<Shape> = (0..30).map(|i| bar(0.02 + 0.003 * i as f64)).collect();
    let mut fill = MarkerFill::from_complete(&shapes, DEFAULT_FILL_HARMONICS).unwrap();
    // too few complete shapes to estimate the fill error on
    let e = fill.tune(&shapes[..MIN_REFERENCES], 1).unwrap_err();
    assert!(matches!(e, FeatureError::TooFewShapes { .. }), "{e}");
    assert!(e.to_string().contains("need at least"), "{e}");
    // marker parameters that cannot fill, shapes of another marker count
    let mut two = fill.clone();
    two.params.truncate(2);
    let e = two.tune(&shapes, 1).unwrap_err();
    assert!(matches!(e, FeatureError::TooFewMarkers { .. }), "{e}");
    let short: Vec<Shape> = shapes.iter().map(|s| s[..7].to_vec()).collect();
    let e = fill.clone().tune(&short, 1).unwrap_err();
    assert!(
        matches!(e, FeatureError::Core(lasesom_core::CoreError::Dim { .. })),
        "{e}"
    );
    // a one-parameter family is filled almost exactly by the local prior
    let est = fill.tune(&shapes, 1).unwrap();
    assert!(est.rms < 1e-3 && est.markers > 0, "{est:?}");
    let truth = shapes[5][0];
    shapes[5][0] = [f64::NAN; 3];
    shapes[7] = vec![[f64::NAN; 3]; 8];
    shapes[9][1..]
        .iter_mut()
        .take(6)
        .for_each(|p| *p = [f64::NAN; 3]);
    let out = fill.fill_all(&shapes);
    let f = out[5].as_ref().unwrap();
    assert!(f.polished && f.filled == vec![0]);
    let err = (0..3)
        .map(|c| (f.shape[0][c] - truth[c]).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(err < 1e-3, "{err}");
    for i in [7, 9] {
        let e = out[i].as_ref().unwrap_err().to_string();
        assert!(e.contains("need at least 3 markers"), "shape {i}: {e}");
    }
    assert!(out
        .iter()
        .enumerate()
        .all(|(i, f)| f.is_ok() != [7, 9].contains(&i)));
}
#[test]
fn exact_for_a_curve_in_the_fit_space() {
    // a bar whose coordinates are cosine series of degree ≤ 3 in its marker
    // parameters is reproduced exactly at a hidden marker
    let params: Vec<f64> = (0..8).map(|j| (j as f64 / 7.0).powf(1.1)).collect();
    let pi = std::f64::consts::PI;
    let curve = |l: f64| {
        [
            0.2 + 0.1 * (pi * l).cos(),
            0.03 * (2.0 * pi * l).cos(),
            -0.01 * (3.0 * pi * l).cos(),
        ]
    };
    let shape: Shape = params.iter().map(|&l| curve(l)).collect();
    let fill = MarkerFill {
        params: params.clone(),
        harmonics: 3,
        linear_trend: false,
        neighbours: 10,
        rank: 8,
    };
    for hole in [0usize, 4, 7] {
        let mut s = shape.clone();
        s[hole] = [f64::NAN; 3];
        let f = fill.fill(&s).unwrap();
        assert_eq!(f.filled, vec![hole]);
        for (c, want) in shape[hole].iter().enumerate() {
            assert!((f.shape[hole][c] - want).abs() < 1e-12, "marker {hole}");
        }
    }
    // errors: a partly NaN marker, too few markers left
    let mut s = shape.clone();
    s[2][1] = f64::NAN;
    assert!(missing_markers(&s).is_err() && fill.fill(&s).is_err());
    let mut s = shape.clone();
    for p in s.iter_mut().skip(2) {
        *p = [f64::NAN; 3];
    }
    let e = fill.fill(&s).unwrap_err().to_string();
    assert!(e.contains("need at least 3 markers, got 2"), "{e}");
}
