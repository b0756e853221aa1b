//! The anchors' fixed random decoders (group 5) through `lasesom-nn`: the
//! straight-line energies reproduce the Python figures, the solver beats the
//! torch 2,000-iteration results, and geodesics are not longer than the line.

use lasesom_core::Decoder;
use lasesom_geometry::metric::straight_line;
use lasesom_geometry::{
    curve_measures, solve_geodesic, solve_geodesics, GeodesicConfig, GeodesicProblem, Init,
    Termination,
};
use lasesom_nn::{anchor_marker_decoder, anchor_pointnet_decoder, MlpDecoder};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const FIX: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../tests/fixtures/anchors/");

fn endpoints(name: &str) -> (Vec<f64>, Vec<f64>) {
    let path = format!(
        "{}/benches/data/{name}_endpoints.npy",
        env!("CARGO_MANIFEST_DIR")
    );
    let bytes = std::fs::read(&path).unwrap();
    let npy = npyz::NpyFile::new(&bytes[..]).unwrap();
    let k = npy.shape()[1] as usize;
    let v: Vec<f64> = npy.into_vec().unwrap();
    (v[..k].to_vec(), v[k..].to_vec())
}

fn marker() -> MlpDecoder {
    MlpDecoder::new(
        anchor_marker_decoder(format!("{FIX}marker_decoder.npz")).unwrap(),
        None,
    )
    .unwrap()
}

fn pointnet() -> MlpDecoder {
    MlpDecoder::new(
        anchor_pointnet_decoder(format!("{FIX}pointnet_decoder.npz")).unwrap(),
        None,
    )
    .unwrap()
}

/// (decoder, N, torch `energy_straight_line` (Σ‖Δg‖², float32), torch `length_straight_line`,
/// torch Adam 2,000-iteration E/E_line), from `results/results.jsonl`.
const ANCHOR: [(&str, usize, f64, f64, f64); 4] = [
    (
        "marker",
        10,
        2.718590803851839e-05,
        0.017292868345975876,
        0.9999498180435714,
    ),
    (
        "marker",
        50,
        5.863631486136001e-06,
        0.017292873933911324,
        0.9999633945703911,
    ),
    (
        "pointnet",
        10,
        0.00017031967581715435,
        0.04328403249382973,
        0.9998042596216307,
    ),
    (
        "pointnet",
        50,
        3.673595347208902e-05,
        0.043284203857183456,
        0.9999288961211943,
    ),
];

#[test]
fn straight_line_matches_the_python_anchor_and_lbfgs_beats_torch() {
    let (m, p) = (marker(), pointnet());
    for (name, n, e_torch, l_torch, adam_ratio) in ANCHOR {
        let dec: &dyn Decoder = if name == "marker" { &m } else { &p };
        let (za, zb) = endpoints(name);
        let line = curve_measures(dec, &straight_line(&za, &zb, n + 1)).unwrap();
        // the paper's energy is ½·(1/δt)·Σ‖Δg‖²; the Python one is Σ‖Δg‖² (float32)
        let e_py = line.energy * 2.0 / (n + 1) as f64;
        assert!(
            (e_py - e_torch).abs() < 2e-5 * e_torch,
            "{name} N={n}: {e_py} vs {e_torch}"
        );
        assert!(
            (line.length - l_torch).abs() < 2e-5 * l_torch,
            "{name} N={n}: {} vs {l_torch}",
            line.length
        );
        let g = solve_geodesic(
            dec,
            &za,
            &zb,
            &Init::Linear,
            &GeodesicConfig {
                n_interior: n,
                ..GeodesicConfig::default()
            },
        )
        .unwrap();
        assert_eq!(g.reason, Termination::GradientRelative, "{name} N={n}");
        assert!(
            g.iterations < 40,
            "{name} N={n}: {} iterations",
            g.iterations
        );
        assert!(
            g.energy / g.energy_line <= adam_ratio + 1e-8,
            "{name} N={n}: {} vs torch Adam {adam_ratio}",
            g.energy / g.energy_line
        );
        assert!(g.energy_history.windows(2).all(|w| w[1] <= w[0]));
        assert!(g.length <= g.length_line);
    }
}

#[test]
fn geodesics_are_not_longer_than_the_line_for_100_random_pairs() {
    let dec = marker();
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let problems: Vec<GeodesicProblem> = (0..100)
        .map(|_| GeodesicProblem {
            start: (0..4).map(|_| rng.random_range(-2.0..2.0)).collect(),
            end: (0..4).map(|_| rng.random_range(-2.0..2.0)).collect(),
            init: Init::Linear,
        })
        .collect();
    let cfg = GeodesicConfig {
        n_interior: 16,
        ..GeodesicConfig::default()
    };
    let mut shorter = 0;
    for (i, r) in solve_geodesics(&dec, &problems, &cfg)
        .into_iter()
        .enumerate()
    {
        let g = r.unwrap();
        assert!(g.energy <= g.energy_line, "pair {i}");
        assert!(
            g.length <= g.length_line * (1.0 + 1e-12),
            "pair {i}: {} vs {}",
            g.length,
            g.length_line
        );
        assert!(
            g.energy_history.windows(2).all(|w| w[1] <= w[0]),
            "pair {i}"
        );
        if g.length < g.length_line * (1.0 - 1e-4) {
            shorter += 1;
        }
    }
    assert!(
        shorter > 0,
        "the random decoder is curved enough for some pair to shorten by > 1e-4"
    );
}

/// Two-stage solve (`f32` coarse decoder to `grad_tol_rel` 1e-4, then the `f64`
/// polish) on the anchors' PointNet decoder, N = 10, against the pure-`f64` solve
/// from the same straight line: both stop on the `f64` decoder's scale-free
/// gradient test (1e-6); energies agree to 1e-10 relative (measured 5e-12), paths
/// to 1e-5 · ‖z_b − z_a‖ (max over points and coordinates; measured 8e-7); the
/// coarse stage converges on its own test in ≤ 15 evaluations (measured 10).
#[test]
fn f32_coarse_stage_with_f64_polish_matches_the_f64_solve() {
    use lasesom_geometry::solve_geodesic_refined;
    use lasesom_nn::Precision;
    let dec = pointnet();
    let fast = dec.clone().with_precision(Precision::F32);
    let (za, zb) = endpoints("pointnet");
    let ell: f64 = za
        .iter()
        .zip(&zb)
        .map(|(a, b)| (a - b) * (a - b))
        .sum::<f64>()
        .sqrt();
    let cfg = GeodesicConfig {
        n_interior: 10,
        ..GeodesicConfig::default()
    };
    let exact = solve_geodesic(&dec, &za, &zb, &Init::Linear, &cfg).unwrap();
    let r = solve_geodesic_refined(&fast, &dec, &za, &zb, &Init::Linear, &cfg, 1e-4).unwrap();
    assert_eq!(exact.reason, Termination::GradientRelative);
    assert_eq!(r.geodesic.reason, Termination::GradientRelative);
    assert_eq!(r.coarse.reason, Termination::GradientRelative);
    assert!(r.coarse.evaluations <= 15, "{}", r.coarse.evaluations);
    let de = (r.geodesic.energy - exact.energy).abs() / exact.energy;
    let dz = r
        .geodesic
        .path
        .data
        .iter()
        .zip(&exact.path.data)
        .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()))
        / ell;
    assert!(de < 1e-10, "energy {de:e}");
    assert!(dz < 1e-5, "path {dz:e}");
    assert_eq!(r.iterations(), r.coarse.iterations + r.geodesic.iterations);
    // the f32 decoder's own energies are monotone along its run
    assert!(r.coarse.energy_history.windows(2).all(|w| w[1] <= w[0]));
}
