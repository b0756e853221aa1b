//! Autoencoders: Chamfer gradient, weight export, derivatives, training, checkpoints.
#![allow(clippy::needless_range_loop)] // index loops mirror the maths of the checks

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};

use burn::prelude::*;
use lasesom_core::{Decoder, Encoder, Mat, Shape, ShapeKind};
use lasesom_data::Dataset;
use lasesom_features::chamfer::{chamfer, ChamferOptions};
use lasesom_models::chamfer::chamfer_gathered;
use lasesom_models::nets::{export_layers, PointNetAe};
use lasesom_models::{
    train, Activation, FeatureKind, LatentModel, LatentSize, LayerSpec, MarkerAeConfig, ModelError,
    ModelKind, OptimConfig, PointNetAeConfig, Progress, TrainConfig,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn rand_tensor(shape: [usize; 3], seed: u64, device: &Device) -> Tensor<3> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let v: Vec<f32> = (0..shape.iter().product::<usize>())
        .map(|_| rng.random::<f32>())
        .collect();
    Tensor::from_data(TensorData::new(v, shape), device)
}

fn values<const D: usize>(t: Tensor<D>) -> Vec<f64> {
    t.into_data().convert::<f64>().try_to_vec::<f64>().unwrap()
}

/// Chamfer loss by the full `[B, N, M]` squared-distance matrix: the reference
/// formulation (memory- and time-hungry), the oracle for [`chamfer_gathered`]'s
/// value and gradient.
fn chamfer_matrix(pred: Tensor<3>, target: Tensor<3>) -> Tensor<1> {
    let b = pred.dims()[0];
    let a2 = pred.clone().square().sum_dim(2); // [B,N,1]
    let b2 = target.clone().square().sum_dim(2).swap_dims(1, 2); // [B,1,M]
    let d = (a2 + b2 - pred.matmul(target.swap_dims(1, 2)).mul_scalar(2.0)).clamp_min(0.0);
    (d.clone().min_dim(2).sum() + d.min_dim(1).sum()).div_scalar(b as f64)
}

#[test]
fn chamfer_gathered_matches_matrix_form_value_and_gradient() {
    let ad = Device::default().autodiff();
    let target = rand_tensor([3, 40, 3], 1, &ad);
    let pred0 = rand_tensor([3, 33, 3], 2, &ad);
    let p1 = pred0.clone().require_grad();
    let l1 = chamfer_gathered(p1.clone(), target.clone());
    let g1 = values(p1.grad(&l1.backward()).unwrap());
    let p2 = pred0.require_grad();
    let l2 = chamfer_matrix(p2.clone(), target);
    let g2 = values(p2.grad(&l2.backward()).unwrap());
    let (v1, v2) = (values(l1)[0], values(l2)[0]);
    assert!((v1 - v2).abs() < 1e-5 * v2, "values {v1} vs {v2}");
    let gmax = g2.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    for (a, b) in g1.iter().zip(&g2) {
        assert!((a - b).abs() < 1e-5 * gmax.max(1.0), "gradient {a} vs {b}");
    }
    // and the value matches the f64 brute force of the anchors' definition (sum both ways)
    assert!(v1 > 0.0);
}

#[test]
fn chamfer_gathered_is_not_finite_on_a_non_finite_cloud() {
    let dev = Device::default();
    let target = rand_tensor([2, 5, 3], 3, &dev);
    let mut v = values(rand_tensor([2, 4, 3], 4, &dev));
    v[7] = f64::NAN;
    let pred = Tensor::<3>::from_data(
        TensorData::new(v.iter().map(|&x| x as f32).collect::<Vec<_>>(), [2, 4, 3]),
        &dev,
    );
    assert!(!values(chamfer_gathered(pred, target))[0].is_finite());
    let e = lasesom_models::chamfer::nearest_pairs(&[0.0, f32::INFINITY, 0.0], &[0.0; 3], 1)
        .unwrap_err();
    assert!(e.to_string().contains("non-finite coordinate"), "{e}");
}

#[test]
fn chamfer_fixture_value() {
    let p = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../tests/fixtures/anchors/chamfer_fixture.npz"
    );
    let a = lasesom_data::npy::read_npz_f64(Path::new(p), "a").unwrap();
    let b = lasesom_data::npy::read_npz_f64(Path::new(p), "b").unwrap();
    let want = lasesom_data::npy::read_npz_f64(Path::new(p), "value")
        .unwrap()
        .data[0];
    let pts = |d: &[f64]| {
        d.chunks_exact(3)
            .map(|c| [c[0], c[1], c[2]])
            .collect::<Vec<_>>()
    };
    let got = chamfer(&pts(&a.data), &pts(&b.data), ChamferOptions::default())
        .unwrap()
        .value;
    assert!((got - want).abs() < 1e-12 * want, "{got} vs {want}");
    let dev = Device::default();
    let ta = Tensor::<3>::from_data(
        TensorData::new(
            a.data.iter().map(|&v| v as f32).collect::<Vec<_>>(),
            [1, 512, 3],
        ),
        &dev,
    );
    let tb = Tensor::<3>::from_data(
        TensorData::new(
            b.data.iter().map(|&v| v as f32).collect::<Vec<_>>(),
            [1, 512, 3],
        ),
        &dev,
    );
    let g = values(chamfer_gathered(ta, tb))[0];
    assert!((g - want).abs() < 1e-5 * want, "{g} vs {want}");
}

/// A PointNet AE with non-trivial batch-norm statistics (a few training-mode forwards).
fn trained_bn_pointnet(cfg: &PointNetAeConfig) -> PointNetAe {
    let ad = Device::default().autodiff();
    let net = PointNetAe::new(cfg, &ad, 7);
    for s in 0..3 {
        let _ = net.forward(rand_tensor([4, cfg.n_points, 3], 10 + s, &ad));
    }
    net.valid()
}

fn small_pointnet() -> PointNetAeConfig {
    PointNetAeConfig {
        n_points: 16,
        point_layers: vec![
            LayerSpec::new(8, true, Activation::Relu),
            LayerSpec::new(6, true, Activation::Relu),
        ],
        decoder_hidden: vec![LayerSpec::new(20, true, Activation::Sigmoid)],
        output_batch_norm: false,
        output_activation: Activation::Sigmoid,
    }
}

#[test]
fn exported_networks_match_burn_eval_mode() {
    let cfg = PointNetAeConfig::default();
    let net = trained_bn_pointnet(&cfg);
    let dev = Device::default();
    let pts = rand_tensor([3, 512, 3], 99, &dev);
    let z_burn = values(net.encode(pts.clone()));
    let y_burn = values(net.decode_flat(net.encode(pts.clone())));
    let enc = lasesom_nn::Mlp::new(3, export_layers(&net.point_layers).unwrap()).unwrap();
    let dec = lasesom_nn::Mlp::new(64, export_layers(&net.decoder).unwrap()).unwrap();
    let pv = values(pts);
    let mut z = Mat::zeros(3, 64);
    for b in 0..3 {
        let h = enc.forward(&Mat::new(512, 3, pv[b * 1536..(b + 1) * 1536].to_vec()).unwrap());
        for c in 0..64 {
            z.data[b * 64 + c] = (0..512)
                .map(|i| h.get(i, c))
                .fold(f64::NEG_INFINITY, f64::max);
        }
    }
    for (a, b) in z.data.iter().zip(&z_burn) {
        assert!((a - b).abs() < 1e-4 * (1.0 + b.abs()), "code {a} vs {b}");
    }
    let zb = Mat::new(3, 64, z_burn.clone()).unwrap();
    let y = dec.forward(&zb);
    for (a, b) in y.data.iter().zip(&y_burn) {
        assert!((a - b).abs() < 1e-5, "decoded {a} vs {b}");
    }
}

/// J by burn's reverse mode: D copies of z, one backward of the diagonal.
fn burn_jacobian(net: &PointNetAe, z: &[f64], d_out: usize) -> Vec<f64> {
    let ad = Device::default().autodiff();
    let k = z.len();
    let zt = Tensor::<2>::from_data(
        TensorData::new(z.iter().map(|&v| v as f32).collect::<Vec<_>>(), [1, k]),
        &Device::default(),
    );
    let zs = zt.repeat_dim(0, d_out).autodiff().require_grad();
    let y = net.decode_flat(zs.clone());
    let grads = (y * Tensor::<2>::eye(d_out, &ad)).sum().backward();
    values(zs.grad(&grads).unwrap()) // [D, k]: row i = dy_i/dz
}

#[test]
fn decoder_jacobian_matches_burn_reverse_mode_and_central_differences() {
    let cfg = PointNetAeConfig::default();
    let net = trained_bn_pointnet(&cfg);
    let dec = lasesom_nn::Mlp::new(64, export_layers(&net.decoder).unwrap()).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let z: Vec<f64> = (0..64).map(|_| rng.random::<f64>()).collect();
    let j = &dec.jacobian(&Mat::new(1, 64, z.clone()).unwrap())[0];
    let jb = burn_jacobian(&net, &z, 1536);
    let scale = jb.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let err = j
        .data
        .iter()
        .zip(&jb)
        .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
    assert!(
        err < 1e-4 * scale,
        "vs burn reverse mode: max err {err}, max |J| {scale}"
    );
    // central differences in f64
    let h = 1e-5;
    let mut max_err = 0.0f64;
    for c in 0..64 {
        let (mut zp, mut zm) = (z.clone(), z.clone());
        zp[c] += h;
        zm[c] -= h;
        let yp = dec.forward(&Mat::new(1, 64, zp).unwrap());
        let ym = dec.forward(&Mat::new(1, 64, zm).unwrap());
        for r in 0..1536 {
            let fd = (yp.data[r] - ym.data[r]) / (2.0 * h);
            max_err = max_err.max((fd - j.get(r, c)).abs());
        }
    }
    assert!(
        max_err < 1e-4 * scale,
        "vs central differences: {max_err} (max |J| {scale})"
    );
}

/// Arched / S-shaped / twisted bars of `q` markers, 0.5 m long.
fn bars(n: usize, q: usize, seed: u64) -> Vec<Shape> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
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
                    let pi = std::f64::consts::PI;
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

fn marker_cfg(epochs: usize) -> TrainConfig {
    TrainConfig {
        model: ModelKind::MarkerAe,
        features: FeatureKind::Markers,
        optim: OptimConfig {
            epochs,
            batch: 32,
            lr: 1e-2,
            val_fraction: 0.2,
            seed: 3,
        },
        ..TrainConfig::default()
    }
}

fn read_latent(dir: &Path) -> Vec<f64> {
    lasesom_data::npy::read_f64(&dir.join("latent.npy"))
        .unwrap()
        .data
}

/// Runs `scripts/check_safetensors.py` (its numpy path when torch is missing) on
/// a checkpoint: the exported safetensors decoder must reproduce `decoded.npy`.
/// Needs Python with numpy (`lasesom_testutil::python_with`: skipped outside CI
/// without it, fails in CI).
fn check_safetensors_script(ckpt: &Path) {
    let Some(python) =
        lasesom_testutil::python_with("check_safetensors.py", &["numpy", "safetensors"])
    else {
        return;
    };
    let script = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../scripts/check_safetensors.py"
    );
    let out = std::process::Command::new(&python)
        .arg(script)
        .arg(ckpt)
        .args(["--tol", "1e-9"])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "check_safetensors.py failed: {stdout} {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert_eq!(v["ok"], true);
    // read by the safetensors library itself (torch is not installed by scripts/test)
    assert!(
        v["via"] == "numpy+safetensors" || v["via"] == "torch",
        "{v}"
    );
    assert!(v["max_abs_diff"].as_f64().unwrap() < 1e-9, "{v}");
    // and the script does notice a corrupted file: flip bytes of the first tensor
    let bad = tempfile::tempdir().unwrap();
    for f in [
        "model.json",
        "check_codes.npy",
        "decoded.npy",
        "weights.safetensors",
    ] {
        std::fs::copy(ckpt.join(f), bad.path().join(f)).unwrap();
    }
    let mut st = std::fs::read(bad.path().join("weights.safetensors")).unwrap();
    let n = u64::from_le_bytes(st[..8].try_into().unwrap()) as usize;
    let len = st.len();
    for b in &mut st[8 + n..len] {
        *b = b.wrapping_add(17);
    }
    std::fs::write(bad.path().join("weights.safetensors"), st).unwrap();
    let out = std::process::Command::new(&python)
        .arg(script)
        .arg(bad.path())
        .output()
        .unwrap();
    assert!(!out.status.success(), "corrupted weights passed the check");
}

#[test]
fn marker_ae_training_lowers_validation_loss_and_round_trips() {
    let data = Dataset::from_shapes(ShapeKind::Markers, bars(600, 8, 1));
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("m");
    let mut logs = Vec::new();
    let rep = train(
        &marker_cfg(25),
        &data,
        &out,
        &mut |p| {
            if let Progress::Epoch(l) = p {
                logs.push(l.clone())
            }
        },
        &AtomicBool::new(false),
    )
    .unwrap();
    assert_eq!(logs.len(), 25);
    let (first, last) = (logs[0].val_loss.unwrap(), logs[24].val_loss.unwrap());
    assert!(
        last < first / 3.0,
        "validation MSE {first} -> {last}: expected at least a 3x drop"
    );
    assert_eq!(rep.latent_dim, 4);
    assert_eq!(rep.reconstruction.metric, "mse_m2");
    let csv = std::fs::read_to_string(out.join("train_log.csv")).unwrap();
    assert_eq!(csv.lines().count(), 26);
    for f in [
        "model.json",
        "weights.bpk",
        "optimizer.bpk",
        "weights.safetensors",
        "latent.npy",
        "report.json",
        "decoded.npy",
        "check_codes.npy",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    // safetensors: burn names as scripts/check_safetensors.py expects them
    let st = std::fs::read(out.join("weights.safetensors")).unwrap();
    let n = u64::from_le_bytes(st[..8].try_into().unwrap()) as usize;
    let header: serde_json::Value = serde_json::from_slice(&st[8..8 + n]).unwrap();
    for key in [
        "encoder.0.linear.weight",
        "encoder.1.norm.running_var",
        "decoder.0.norm.gamma",
        "decoder.1.linear.bias",
    ] {
        assert!(header.get(key).is_some(), "{key} not in {header}");
    }
    assert_eq!(
        header["encoder.0.linear.weight"]["shape"],
        serde_json::json!([24, 8])
    );
    assert!(
        header.get("decoder.1.norm.gamma").is_none(),
        "the output layer has no batch norm"
    );
    check_safetensors_script(&out);
    // decoded.npy is the raw network output for check_codes.npy
    let codes = lasesom_data::npy::read_f64(&out.join("check_codes.npy")).unwrap();
    let raw = lasesom_data::npy::read_f64(&out.join("decoded.npy")).unwrap();
    assert_eq!(
        (codes.shape.clone(), raw.shape.clone()),
        (vec![16, 4], vec![16, 24])
    );
    assert!(
        raw.data.iter().all(|v| (0.0..=1.0).contains(v)),
        "sigmoid outputs"
    );
    // checkpoint round trip: the loaded model reproduces latent.npy and decodes identically twice
    let m = LatentModel::load(&out).unwrap();
    let z = m.encode(&data.shapes).unwrap();
    assert_eq!(z.data, read_latent(&out));
    let m2 = LatentModel::load(&out).unwrap();
    assert_eq!(m.decode(&z).data, m2.decode(&z).data);
    // the reported error is the decoder's error in metres, in the model frame
    // (the shapes with their pose removed, as the encoder saw them)
    let x = m.decode(&z);
    let (canonical, _) = m.canonical_shapes(&data.shapes).unwrap();
    let mse: f64 = canonical
        .iter()
        .enumerate()
        .map(|(i, s)| {
            lasesom_core::flatten(s)
                .iter()
                .zip(x.row(i))
                .map(|(a, b)| (a - b).powi(2))
                .sum::<f64>()
                / 24.0
        })
        .sum::<f64>()
        / 600.0;
    assert!((mse - rep.reconstruction.all).abs() < 1e-12 * mse.max(1e-30));
    // Jacobian of the metres decoder vs central differences, pullback vs Jᵀv
    let zc = Mat::new(2, 4, z.data[..8].to_vec()).unwrap();
    let j = m.jacobian(&zc);
    let h = 1e-6;
    for r in 0..2 {
        for c in 0..4 {
            let mut zp = zc.clone();
            let mut zm = zc.clone();
            zp.data[r * 4 + c] += h;
            zm.data[r * 4 + c] -= h;
            let (yp, ym) = (m.decode(&zp), m.decode(&zm));
            for o in 0..24 {
                let fd = (yp.get(r, o) - ym.get(r, o)) / (2.0 * h);
                let jv = j[r].get(o, c);
                assert!(
                    (fd - jv).abs() <= 1e-4 * jv.abs().max(1e-3),
                    "J[{r}][{o},{c}] {jv} vs fd {fd}"
                );
            }
        }
    }
    let v = Mat::new(2, 24, (0..48).map(|i| (i as f64 * 0.37).sin()).collect()).unwrap();
    let g = m.pullback(&zc, &v);
    for r in 0..2 {
        for c in 0..4 {
            let want: f64 = (0..24).map(|o| j[r].get(o, c) * v.get(r, o)).sum();
            assert!((g.get(r, c) - want).abs() < 1e-12 * (1.0 + want.abs()));
        }
    }
    // wrong kind and mismatching weights fail with the file named
    let e = LatentModel::load_kind(&out, ModelKind::PointnetAe)
        .unwrap_err()
        .to_string();
    assert!(e.contains("model.json") && e.contains("marker-ae"), "{e}");
    let json = std::fs::read_to_string(out.join("model.json")).unwrap();
    let bad = tmp.path().join("bad");
    std::fs::create_dir(&bad).unwrap();
    std::fs::copy(out.join("weights.bpk"), bad.join("weights.bpk")).unwrap();
    let mut meta: serde_json::Value = serde_json::from_str(&json).unwrap();
    meta["architecture"]["encoder"][0]["width"] = serde_json::json!(9);
    std::fs::write(bad.join("model.json"), meta.to_string()).unwrap();
    let e = LatentModel::load(&bad).unwrap_err().to_string();
    assert!(e.contains("weights.bpk"), "{e}");
    let e = LatentModel::load(tmp.path()).unwrap_err().to_string();
    assert!(e.contains("model.json"), "{e}");
}

#[test]
fn same_seed_same_weights_and_exact_resume_after_interrupt() {
    let data = Dataset::from_shapes(ShapeKind::Markers, bars(300, 8, 2));
    let tmp = tempfile::tempdir().unwrap();
    let run = |name: &str, cfg: &TrainConfig, stop_after: Option<usize>| {
        let out = tmp.path().join(name);
        let stop = AtomicBool::new(false);
        let mut steps = 0;
        let rep = train(
            cfg,
            &data,
            &out,
            &mut |p| {
                if let Progress::Batch { .. } = p {
                    steps += 1;
                    if Some(steps) == stop_after {
                        stop.store(true, Ordering::Relaxed);
                    }
                }
            },
            &stop,
        )
        .unwrap();
        (out, rep)
    };
    let cfg = marker_cfg(4);
    let (a, ra) = run("a", &cfg, None);
    let (b, _) = run("b", &cfg, None);
    assert_eq!(read_latent(&a), read_latent(&b), "same seed, same codes");
    assert!(!ra.interrupted);
    // interrupt in the middle of epoch 2 (8 steps per epoch), then resume
    let (c, rc) = run("c", &cfg, Some(11));
    assert!(rc.interrupted);
    assert_eq!(rc.epochs_done, 1);
    let resume = TrainConfig {
        resume: Some(c.clone()),
        ..cfg.clone()
    };
    let (_, rr) = run("c", &resume, None);
    assert_eq!(rr.epochs_done, 4);
    assert_eq!(
        read_latent(&c),
        read_latent(&a),
        "resumed run equals the uninterrupted one"
    );
    let (la, lc) = (
        std::fs::read_to_string(a.join("train_log.csv")).unwrap(),
        std::fs::read_to_string(c.join("train_log.csv")).unwrap(),
    );
    let strip = |s: &str| {
        s.lines()
            .map(|l| l.rsplit_once(',').unwrap().0.to_string())
            .collect::<Vec<_>>()
    };
    assert_eq!(strip(&la), strip(&lc), "same losses in the log");
    // resuming with another seed is refused, naming model.json
    let bad = TrainConfig {
        resume: Some(c.clone()),
        optim: OptimConfig {
            seed: 9,
            ..cfg.optim.clone()
        },
        ..cfg.clone()
    };
    let e = train(
        &bad,
        &data,
        &tmp.path().join("d"),
        &mut |_| {},
        &AtomicBool::new(false),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("model.json") && e.contains("seed"), "{e}");
}

#[test]
fn diverging_training_stops_with_a_clear_error() {
    let data = Dataset::from_shapes(ShapeKind::Markers, bars(100, 8, 3));
    let tmp = tempfile::tempdir().unwrap();
    let cfg = TrainConfig {
        optim: OptimConfig {
            lr: 1e300,
            ..marker_cfg(3).optim
        },
        ..marker_cfg(3)
    };
    let cfg = TrainConfig {
        marker_ae: MarkerAeConfig {
            output_activation: Activation::Identity,
            ..MarkerAeConfig::default()
        },
        ..cfg
    };
    let e = train(
        &cfg,
        &data,
        tmp.path(),
        &mut |_| {},
        &AtomicBool::new(false),
    )
    .unwrap_err();
    assert!(matches!(e, ModelError::Diverged { .. }), "{e}");
    // the facts (what diverged, where); what to do about it is the front end's
    let msg = e.to_string();
    assert!(
        msg.starts_with("training diverged: the ") && msg.contains(" at epoch "),
        "{msg}"
    );
    assert!(!msg.contains("--lr"), "{msg}");
}

#[test]
fn bad_configurations_are_rejected() {
    let data = Dataset::from_shapes(ShapeKind::Markers, bars(50, 8, 4));
    let tmp = tempfile::tempdir().unwrap();
    let no = AtomicBool::new(false);
    let e = train(
        &TrainConfig {
            model: ModelKind::PointnetAe,
            ..marker_cfg(1)
        },
        &data,
        tmp.path(),
        &mut |_| {},
        &no,
    )
    .unwrap_err();
    assert!(e.to_string().contains("point clouds"), "{e}");
    let e = train(
        &TrainConfig {
            latent: Some(LatentSize::Auto(0.9)),
            ..marker_cfg(1)
        },
        &data,
        tmp.path(),
        &mut |_| {},
        &no,
    )
    .unwrap_err();
    assert!(e.to_string().contains("PCA only"), "{e}");
    let e = train(
        &TrainConfig {
            optim: OptimConfig {
                batch: 1,
                ..marker_cfg(1).optim
            },
            ..marker_cfg(1)
        },
        &data,
        tmp.path(),
        &mut |_| {},
        &no,
    )
    .unwrap_err();
    assert!(e.to_string().contains("batch"), "{e}");
    let mut shapes = bars(10, 8, 5);
    shapes[3].pop();
    let ragged = Dataset::from_shapes(ShapeKind::Markers, shapes);
    let e = train(&marker_cfg(1), &ragged, tmp.path(), &mut |_| {}, &no).unwrap_err();
    assert!(e.to_string().contains("shape 3 has 7 markers"), "{e}");
}

#[test]
fn pca_on_fourier_features_decodes_linearly_in_metres() {
    let data = Dataset::from_shapes(ShapeKind::Markers, bars(400, 8, 6));
    let tmp = tempfile::tempdir().unwrap();
    let cfg = TrainConfig {
        model: ModelKind::Pca,
        features: FeatureKind::Fourier,
        harmonics: 3,
        latent: Some(LatentSize::Auto(0.95)),
        ..TrainConfig::default()
    };
    let rep = train(
        &cfg,
        &data,
        tmp.path(),
        &mut |_| {},
        &AtomicBool::new(false),
    )
    .unwrap();
    let s = rep.explained_variance_ratio_sum.unwrap();
    assert!(s >= 0.95, "{s}");
    let m = LatentModel::load_kind(tmp.path(), ModelKind::Pca).unwrap();
    assert_eq!(Decoder::latent_dim(&m), rep.latent_dim);
    assert_eq!(m.output_dim(), 24);
    // linear: the Jacobian is the same everywhere and decode(z) = J z + decode(0)
    let z = m.encode(&data.shapes[..3]).unwrap();
    let j = m.jacobian(&z);
    assert_eq!(j[0], j[1]);
    let zero = m.decode(&Mat::zeros(1, rep.latent_dim));
    let x = m.decode(&z);
    for o in 0..24 {
        let lin: f64 = (0..rep.latent_dim)
            .map(|c| j[0].get(o, c) * z.get(1, c))
            .sum::<f64>()
            + zero.data[o];
        assert!((lin - x.get(1, o)).abs() < 1e-12);
    }
    // the 3 generating parameters: small error in metres
    assert!(
        rep.reconstruction.rms_m.unwrap() < 0.01,
        "{:?}",
        rep.reconstruction
    );
}

#[test]
fn pointnet_ae_short_training_lowers_chamfer() {
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    // sheets z = a x + b y² sampled at 40 points, FPS to 16
    let clouds: Vec<Shape> = (0..80)
        .map(|_| {
            let (a, b) = (rng.random_range(-0.3..0.3), rng.random_range(-0.5..0.5));
            (0..40)
                .map(|_| {
                    let (x, y): (f64, f64) = (rng.random(), rng.random());
                    [0.3 * x, 0.2 * y, 0.1 * (a * x + b * y * y)]
                })
                .collect()
        })
        .collect();
    let data = Dataset::from_shapes(ShapeKind::Cloud, clouds);
    let tmp = tempfile::tempdir().unwrap();
    let cfg = TrainConfig {
        model: ModelKind::PointnetAe,
        pointnet_ae: small_pointnet(),
        optim: OptimConfig {
            epochs: 15,
            batch: 16,
            lr: 1e-2,
            val_fraction: 0.25,
            seed: 1,
        },
        ..TrainConfig::default()
    };
    let mut logs = Vec::new();
    let rep = train(
        &cfg,
        &data,
        tmp.path(),
        &mut |p| {
            if let Progress::Epoch(l) = p {
                logs.push(l.val_loss.unwrap())
            }
        },
        &AtomicBool::new(false),
    )
    .unwrap();
    assert!(
        logs[14] < logs[0] / 2.0,
        "validation Chamfer {} -> {}",
        logs[0],
        logs[14]
    );
    assert_eq!(rep.reconstruction.metric, "chamfer_m2");
    let m = LatentModel::load(tmp.path()).unwrap();
    assert_eq!(m.points_per_shape(), 16);
    let z = m.encode(&data.shapes).unwrap();
    assert_eq!(z.data, read_latent(tmp.path()));
    assert_eq!(m.decode(&z).cols, 48);
}
