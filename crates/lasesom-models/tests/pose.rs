//! Pose normalisation in the models: rigidly moved (and, with the default length
//! scale, longer or shorter) shapes encode to the same code, `model.json` records
//! the normaliser, and checkpoints without it load as before.

use std::sync::atomic::AtomicBool;

use lasesom_core::{Decoder, Shape, ShapeKind};
use lasesom_data::Dataset;
use lasesom_features::{Pose, PoseMode, ScaleMode};
use lasesom_models::{train, FeatureKind, LatentModel, LatentSize, ModelKind, TrainConfig};

/// Bars of 8 markers bent by two parameters, each at its own rig pose.
fn posed_bars(n: usize) -> Vec<Shape> {
    (0..n)
        .map(|i| {
            let (a, b) = ((i % 20) as f64 * 0.01, (i / 20) as f64 * 0.004);
            let bar: Shape = (0..8)
                .map(|j| {
                    let t = j as f64 / 7.0;
                    [0.5 * t, b * (6.3 * t).sin(), a * (3.1 * t).sin()]
                })
                .collect();
            pose(i as f64).apply(&bar)
        })
        .collect()
}

fn pose(s: f64) -> Pose {
    Pose::from_quaternion(
        [
            1.0,
            0.05 * (1.7 * s).sin(),
            0.05 * (0.9 * s).cos(),
            0.08 * (0.4 * s).sin(),
        ],
        [
            0.02 * (0.3 * s).sin(),
            0.03 * (0.7 * s).cos(),
            0.01 * s.sin(),
        ],
    )
}

fn train_in(cfg: &TrainConfig, shapes: Vec<Shape>) -> (tempfile::TempDir, LatentModel) {
    let data = Dataset::from_shapes(ShapeKind::Markers, shapes);
    let dir = tempfile::tempdir().unwrap();
    train(cfg, &data, dir.path(), &mut |_| {}, &AtomicBool::new(false)).unwrap();
    let m = LatentModel::load(dir.path()).unwrap();
    (dir, m)
}

fn max_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

#[test]
fn rigidly_moved_shapes_encode_to_the_same_code() {
    let shapes = posed_bars(200);
    // rigid removes any rotation; ends (the default) the yaw about the vertical;
    // the default length scale a bar 12 % longer
    let any = Pose::from_quaternion([0.9, 0.3, -0.2, 0.25], [1.5, -0.4, 0.7]).with_scale(1.12);
    let yaw = Pose::from_quaternion([0.6, 0.0, 0.0, 0.8], [1.5, -0.4, 0.7]).with_scale(1.12);
    let pca = TrainConfig {
        model: ModelKind::Pca,
        features: FeatureKind::Fourier,
        latent: Some(LatentSize::Fixed(3)),
        ..TrainConfig::default()
    };
    let mut mae = TrainConfig {
        model: ModelKind::MarkerAe,
        features: FeatureKind::Markers,
        latent: Some(LatentSize::Fixed(2)),
        ..TrainConfig::default()
    };
    mae.optim.epochs = 3;
    let rigid = |c: &TrainConfig| TrainConfig {
        pose: Some(PoseMode::Rigid),
        ..c.clone()
    };
    for (cfg, extra, mode) in [
        (pca.clone(), yaw, PoseMode::Ends),
        (mae.clone(), yaw, PoseMode::Ends),
        (rigid(&pca), any, PoseMode::Rigid),
        (rigid(&mae), any, PoseMode::Rigid),
    ] {
        let moved: Vec<Shape> = shapes[..10].iter().map(|s| extra.apply(s)).collect();
        let (_dir, m) = train_in(&cfg, shapes.clone());
        assert_eq!(m.meta().pose.mode, mode, "ends is the default for markers");
        assert_eq!(
            m.meta().pose.scale,
            ScaleMode::Length,
            "the default for markers"
        );
        let z0 = m.encode_shapes(&shapes[..10]).unwrap();
        let z1 = m.encode_shapes(&moved).unwrap();
        assert!(
            max_diff(&z0.data, &z1.data) < 1e-9,
            "{}",
            max_diff(&z0.data, &z1.data)
        );
        // the reconstruction error is in world metres: 12 % more on the longer bars
        let (r0, r1) = (
            m.reconstruction_rms(&shapes[..10]).unwrap(),
            m.reconstruction_rms(&moved).unwrap(),
        );
        assert!((r1 / r0 - 1.12).abs() < 1e-6, "{r1} vs {r0}");
        if m.kind() != ModelKind::Pca {
            continue;
        }
        // decoded shapes sit in the model frame: centroid at the origin
        let x = m.decode(&z0);
        for r in 0..x.rows {
            let c: Vec<f64> = (0..3)
                .map(|a| x.row(r).iter().skip(a).step_by(3).sum::<f64>() / 8.0)
                .collect();
            assert!(c.iter().all(|v| v.abs() < 0.02), "{c:?}");
        }
    }
}

#[test]
fn rigid_pose_beats_none_on_posed_bars_and_old_checkpoints_load_as_none() {
    let shapes = posed_bars(200);
    let cfg = |pose| TrainConfig {
        model: ModelKind::Pca,
        features: FeatureKind::Fourier,
        latent: Some(LatentSize::Fixed(2)),
        pose: Some(pose),
        ..TrainConfig::default()
    };
    let (_d0, none) = train_in(&cfg(PoseMode::None), shapes.clone());
    let (d1, rigid) = train_in(&cfg(PoseMode::Rigid), shapes.clone());
    let (e0, e1) = (
        none.reconstruction_rms(&shapes).unwrap(),
        rigid.reconstruction_rms(&shapes).unwrap(),
    );
    // two bending parameters: with the pose removed two components hold them
    // (measured: rigid with the default length scale 8.4 mm, none 16.3 mm)
    println!("2-component PCA RMS: rigid {e1} m, none {e0} m");
    assert!(e1 < 0.6 * e0, "rigid {e1} vs none {e0}");
    // a model.json written before pose normalisation existed (no `pose` entry)
    let path = d1.path().join("model.json");
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    v.as_object_mut().unwrap().remove("pose");
    std::fs::write(&path, serde_json::to_string(&v).unwrap()).unwrap();
    let old = LatentModel::load(d1.path()).unwrap();
    assert_eq!(old.meta().pose.mode, PoseMode::None);
}
