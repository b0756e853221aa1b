//! The burn engine against the native decoder on trained, seeded autoencoders of
//! both kinds: decode, pullback, Jacobian, metric `G` to 1e-6 relative (`f64`), and
//! geodesics of the same length to 1e-6.

use std::path::Path;
use std::sync::atomic::AtomicBool;

use lasesom_core::{Decoder, Mat, Shape, ShapeKind};
use lasesom_data::Dataset;
use lasesom_geometry::{metric, solve_geodesic, GeodesicConfig, Init};
use lasesom_models::{
    train, Activation, Engine, FeatureKind, LatentModel, LayerSpec, ModelKind, OptimConfig,
    PointNetAeConfig, TrainConfig,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const TOL: f64 = 1e-6;

/// Arched / S-shaped / twisted bars of `q` markers, 0.5 m long.
fn bars(n: usize, q: usize, seed: u64) -> Vec<Shape> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let pi = std::f64::consts::PI;
    (0..n)
        .map(|_| {
            let (a, b, c) = (
                rng.random_range(-0.1..0.1),
                rng.random_range(-0.06..0.06),
                rng.random_range(-0.05..0.05),
            );
            (0..q)
                .map(|j| {
                    let t = j as f64 / (q - 1) as f64;
                    [
                        0.5 * t,
                        c * (pi * t).sin(),
                        a * (pi * t).sin() + b * (2.0 * pi * t).sin(),
                    ]
                })
                .collect()
        })
        .collect()
}

/// Sheets `z = a x + b y²` sampled at 40 points.
fn sheets(n: usize, seed: u64) -> Vec<Shape> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            let (a, b) = (rng.random_range(-0.3..0.3), rng.random_range(-0.5..0.5));
            (0..40)
                .map(|_| {
                    let (x, y): (f64, f64) = (rng.random(), rng.random());
                    [0.3 * x, 0.2 * y, 0.1 * (a * x + b * y * y)]
                })
                .collect()
        })
        .collect()
}

fn optim(epochs: usize, batch: usize, seed: u64) -> OptimConfig {
    OptimConfig {
        epochs,
        batch,
        lr: 1e-2,
        val_fraction: 0.2,
        seed,
    }
}

fn train_into(cfg: &TrainConfig, data: &Dataset, dir: &Path) {
    train(cfg, data, dir, &mut |_| {}, &AtomicBool::new(false)).unwrap();
}

/// The model in `dir` under both engines.
fn both(dir: &Path) -> (LatentModel, LatentModel) {
    let native = LatentModel::load(dir).unwrap().with_engine(Engine::Native);
    let burn = LatentModel::load(dir).unwrap().with_engine(Engine::Burn);
    assert_eq!(burn.engine(), Engine::Burn);
    (native, burn)
}

/// `max |a − b| / max |a|`.
fn rel_err(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    let scale = a.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let diff = a
        .iter()
        .zip(b)
        .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()));
    assert!(scale > 0.0, "all-zero reference");
    diff / scale
}

fn flat(ms: &[Mat]) -> Vec<f64> {
    ms.iter().flat_map(|m| m.data.iter().copied()).collect()
}

/// Codes of a few data shapes, each moved by a seeded random offset.
fn probe_codes(model: &LatentModel, data: &Dataset, n: usize, seed: u64) -> Mat {
    let z = model.encode_shapes(&data.shapes[..n]).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = z.clone();
    for v in &mut out.data {
        *v += 0.05 * rng.random_range(-1.0..1.0);
    }
    out
}

/// Decode, pullback, Jacobian and `G` of the two engines agree to [`TOL`], and the
/// burn Jacobian's rows are its pullbacks of unit vectors (the contraction
/// `Jᵀv` from both sides).
fn assert_engines_agree(dir: &Path, data: &Dataset) {
    let (native, burn) = both(dir);
    let z = probe_codes(&native, data, 5, 11);
    let (xn, xb) = (native.decode(&z), burn.decode(&z));
    assert!(
        rel_err(&xn.data, &xb.data) < TOL,
        "decode {}",
        rel_err(&xn.data, &xb.data)
    );

    let mut rng = ChaCha8Rng::seed_from_u64(12);
    let v = Mat::new(
        z.rows,
        xn.cols,
        (0..z.rows * xn.cols)
            .map(|_| rng.random_range(-1.0..1.0))
            .collect(),
    )
    .unwrap();
    let (pn, pb) = (native.pullback(&z, &v), burn.pullback(&z, &v));
    let e = rel_err(&pn.data, &pb.data);
    assert!(e < TOL, "pullback {e}");
    let (_, pb2) = burn.decode_and_pullback(&z, &mut |x| {
        assert!(rel_err(&xn.data, &x.data) < TOL);
        v.clone()
    });
    assert_eq!(pb2.data, pb.data, "decode_and_pullback = pullback");

    let (jn, jb) = (native.jacobian(&z), burn.jacobian(&z));
    let e = rel_err(&flat(&jn), &flat(&jb));
    assert!(e < TOL, "Jacobian {e}");
    // Jᵀv from the burn Jacobian equals the burn pullback
    for (i, ji) in jb.iter().enumerate() {
        let jtv: Vec<f64> = (0..z.cols)
            .map(|c| (0..xn.cols).map(|r| ji.get(r, c) * v.get(i, r)).sum())
            .collect();
        assert!(rel_err(pb.row(i), &jtv) < TOL, "row {i}: Jᵀv");
    }

    let (gn, gb) = (metric(&native, &z).unwrap(), metric(&burn, &z).unwrap());
    let e = rel_err(&flat(&gn), &flat(&gb));
    assert!(e < TOL, "metric G {e}");
}

/// The geodesic between two data shapes has the same length under both engines.
fn assert_same_geodesic(dir: &Path, data: &Dataset, from: usize, to: usize) {
    let (native, burn) = both(dir);
    let z = native
        .encode_shapes(&[data.shapes[from].clone(), data.shapes[to].clone()])
        .unwrap();
    let cfg = GeodesicConfig {
        n_interior: 12,
        grad_tol_rel: 1e-9,
        ..GeodesicConfig::default()
    };
    let gn = solve_geodesic(&native, z.row(0), z.row(1), &Init::Linear, &cfg).unwrap();
    let gb = solve_geodesic(&burn, z.row(0), z.row(1), &Init::Linear, &cfg).unwrap();
    assert!(
        gn.length < gn.length_line,
        "the geodesic bent: {} vs {}",
        gn.length,
        gn.length_line
    );
    let e = (gn.length - gb.length).abs() / gn.length;
    assert!(
        e < TOL,
        "geodesic lengths {} vs {} ({e})",
        gn.length,
        gb.length
    );
}

#[test]
fn marker_ae_on_markers_burn_matches_native() {
    let data = Dataset::from_shapes(ShapeKind::Markers, bars(240, 8, 1));
    let tmp = tempfile::tempdir().unwrap();
    let cfg = TrainConfig {
        model: ModelKind::MarkerAe,
        features: FeatureKind::Markers,
        optim: optim(40, 32, 3),
        ..TrainConfig::default()
    };
    train_into(&cfg, &data, tmp.path());
    assert_engines_agree(tmp.path(), &data);
    assert_same_geodesic(tmp.path(), &data, 0, 7);
}

#[test]
fn marker_ae_on_fourier_features_burn_matches_native() {
    // exercises the feature -> metres map E inside the burn graph
    let data = Dataset::from_shapes(ShapeKind::Markers, bars(240, 10, 2));
    let tmp = tempfile::tempdir().unwrap();
    let cfg = TrainConfig {
        model: ModelKind::MarkerAe,
        features: FeatureKind::Fourier,
        harmonics: 2,
        optim: optim(30, 32, 4),
        ..TrainConfig::default()
    };
    train_into(&cfg, &data, tmp.path());
    assert_engines_agree(tmp.path(), &data);
}

#[test]
fn pointnet_ae_burn_matches_native() {
    let data = Dataset::from_shapes(ShapeKind::Cloud, sheets(80, 8));
    let tmp = tempfile::tempdir().unwrap();
    let cfg = TrainConfig {
        model: ModelKind::PointnetAe,
        pointnet_ae: PointNetAeConfig {
            n_points: 16,
            point_layers: vec![
                LayerSpec::new(8, true, Activation::Relu),
                LayerSpec::new(6, true, Activation::Relu),
            ],
            decoder_hidden: vec![LayerSpec::new(20, true, Activation::Sigmoid)],
            output_batch_norm: false,
            output_activation: Activation::Sigmoid,
        },
        optim: optim(10, 16, 1),
        ..TrainConfig::default()
    };
    train_into(&cfg, &data, tmp.path());
    assert_engines_agree(tmp.path(), &data);
    assert_same_geodesic(tmp.path(), &data, 1, 5);
}

#[test]
fn pca_keeps_its_affine_map_under_the_burn_engine() {
    let data = Dataset::from_shapes(ShapeKind::Markers, bars(100, 8, 5));
    let tmp = tempfile::tempdir().unwrap();
    let cfg = TrainConfig {
        model: ModelKind::Pca,
        features: FeatureKind::Markers,
        ..TrainConfig::default()
    };
    train_into(&cfg, &data, tmp.path());
    let (native, burn) = both(tmp.path());
    let z = native.encode_shapes(&data.shapes[..4]).unwrap();
    assert_eq!(native.decode(&z), burn.decode(&z));
}

#[test]
fn engine_names_parse() {
    assert_eq!("burn".parse::<Engine>().unwrap(), Engine::Burn);
    assert_eq!("native".parse::<Engine>().unwrap(), Engine::Native);
    let e = "torch".parse::<Engine>().unwrap_err().to_string();
    assert!(e.contains("native or burn"), "{e}");
    assert_eq!(Engine::Burn.to_string(), "burn");
}
