//! `lasesom-plan encode | decode | predict` on the shipped models and the bundled
//! data: round trips checked against what training recorded (`latent.npy`, the
//! reconstruction error of `report.json`, the data set's labels).

use lasesom_core::Shape;
use lasesom_data::{npy, Dataset};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn plan_bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_lasesom-plan"))
}

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn run(args: &[&str]) -> Output {
    let out = plan_bin().args(args).output().expect("spawn lasesom-plan");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !stderr.contains("panicked at"),
        "binary panicked:\n{stderr}"
    );
    out
}

fn ok(args: &[&str]) -> Output {
    let o = run(args);
    assert!(
        o.status.success(),
        "lasesom-plan {args:?} failed:\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

fn fails(args: &[&str], needles: &[&str], out: &Path) {
    let o = run(args);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "lasesom-plan {args:?} should fail");
    for n in needles {
        assert!(stderr.contains(n), "stderr should mention {n:?}:\n{stderr}");
    }
    assert!(!out.exists(), "a failed command left {}", out.display());
}

fn json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

/// Encodes `data` with `model` into `out`; returns (codes, latent.npy).
fn encode(model: &Path, data: &Path, out: &Path) -> (npy::ArrayF64, npy::ArrayF64) {
    ok(&[
        "encode",
        "--model",
        s(model),
        "--data",
        s(data),
        "--out",
        s(out),
    ]);
    let codes = npy::read_f64(&out.join("codes.npy")).unwrap();
    let latent = npy::read_f64(&model.join("latent.npy")).unwrap();
    (codes, latent)
}

#[test]
fn encode_of_the_training_set_is_latent_npy() {
    let tmp = tempfile::tempdir().unwrap();
    for (m, d) in [
        ("pca", "bar"),
        ("marker-ae", "bar"),
        ("pointnet-ae", "sheet"),
    ] {
        let out = tmp.path().join(m);
        let (codes, latent) = encode(
            &repo().join("models").join(m),
            &repo().join("datasets").join(d),
            &out,
        );
        assert_eq!(codes.shape, latent.shape, "{m}");
        // the same encoder on the same shapes: equal up to the summation order
        // of another CPU's kernels (the shipped-model test's 1e-9)
        let e = max_abs_diff(&codes.data, &latent.data);
        assert!(e < 1e-9, "{m}: codes differ from latent.npy by {e}");
        let r = json(&out.join("encode.json"));
        assert_eq!(r["shapes"].as_u64().unwrap() as usize, latent.shape[0]);
        // the far-off threshold is the largest k-th-neighbour distance of a
        // sample of the training codes: a training code beyond it is rare
        let far = r["far_off_code"].as_array().unwrap().len();
        assert!(
            far * 100 <= latent.shape[0],
            "{m}: {far} training codes flagged far off"
        );
        let poses = npy::read_f64(&out.join("poses.npy")).unwrap();
        assert_eq!(poses.shape, vec![latent.shape[0], 8]);
    }
}

/// World-frame RMS of decoded markers against the data set's shapes.
fn rms(decoded: &npy::ArrayF64, shapes: &[Shape]) -> f64 {
    let flat: Vec<f64> = shapes.iter().flatten().flatten().copied().collect();
    let sq: f64 = decoded
        .data
        .iter()
        .zip(&flat)
        .map(|(a, b)| (a - b) * (a - b))
        .sum();
    (sq / flat.len() as f64).sqrt()
}

#[test]
fn decode_of_encode_is_the_training_reconstruction() {
    let tmp = tempfile::tempdir().unwrap();
    let bar = Dataset::load(&repo().join("datasets/bar")).unwrap();
    for m in ["pca", "marker-ae"] {
        let model = repo().join("models").join(m);
        let enc = tmp.path().join(format!("{m}-enc"));
        encode(&model, &repo().join("datasets/bar"), &enc);
        let (world, frame) = (
            tmp.path().join(format!("{m}-w")),
            tmp.path().join(format!("{m}-m")),
        );
        let codes = enc.join("codes.npy");
        ok(&[
            "decode",
            "--model",
            s(&model),
            "--codes",
            s(&codes),
            "--poses",
            s(&enc.join("poses.npy")),
            "--out",
            s(&world),
        ]);
        ok(&[
            "decode",
            "--model",
            s(&model),
            "--codes",
            s(&codes),
            "--out",
            s(&frame),
        ]);
        assert_eq!(json(&world.join("decode.json"))["frame"], "world");
        let lm = lasesom_models::LatentModel::load(&model).unwrap();
        // in the model frame: the error training recorded (report.json, rms_m)
        let (canon, _) = lm.canonical_shapes(&bar.shapes).unwrap();
        let got = rms(&npy::read_f64(&frame.join("shapes.npy")).unwrap(), &canon);
        let want = json(&model.join("report.json"))["reconstruction"]["rms_m"]
            .as_f64()
            .unwrap();
        // one formula, summed in another order: 1e-9 relative
        assert!(
            (got - want).abs() <= 1e-9 * want,
            "{m}: model frame RMS {got} m, report.json {want} m"
        );
        // in the world, placed by poses.npy: the world-frame RMS of the model
        let decoded = npy::read_f64(&world.join("shapes.npy")).unwrap();
        assert_eq!(decoded.shape, vec![bar.len(), 8, 3]);
        let got = rms(&decoded, &bar.shapes);
        let want = lm.reconstruction_rms(&bar.shapes).unwrap();
        assert!(
            (got - want).abs() <= 1e-9 * want,
            "{m}: world RMS {got} m, library {want} m"
        );
    }
}

#[test]
fn pointnet_decode_of_encode_is_the_training_chamfer() {
    use lasesom_features::{chamfer, ChamferOptions};
    let tmp = tempfile::tempdir().unwrap();
    let model_dir = repo().join("models/pointnet-ae");
    let (enc, dec) = (tmp.path().join("enc"), tmp.path().join("dec"));
    encode(&model_dir, &repo().join("datasets/sheet"), &enc);
    ok(&[
        "decode",
        "--model",
        s(&model_dir),
        "--codes",
        s(&enc.join("codes.npy")),
        "--out",
        s(&dec),
    ]);
    let decoded = npy::read_f64(&dec.join("shapes.npy")).unwrap();
    // the targets of training: the clouds in the model frame, sampled as its features
    let model = lasesom_models::LatentModel::load(&model_dir).unwrap();
    let sheet = Dataset::load(&repo().join("datasets/sheet")).unwrap();
    let x = model.features_of(&sheet.shapes).unwrap();
    let n = decoded.shape[1];
    let mut sum = 0.0;
    for r in 0..x.rows {
        let pts = |v: &[f64]| -> Shape { v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect() };
        let a = pts(&decoded.data[r * n * 3..(r + 1) * n * 3]);
        sum += chamfer(&a, &pts(x.row(r)), ChamferOptions::default())
            .unwrap()
            .value;
    }
    let got = sum / x.rows as f64;
    let want = json(&model_dir.join("report.json"))["reconstruction"]["all"]
        .as_f64()
        .unwrap();
    assert!(
        (got - want).abs() <= 1e-9 * want,
        "Chamfer {got}, report.json {want}"
    );
}

#[test]
fn predict_on_the_training_set_at_k1_gives_its_labels() {
    let tmp = tempfile::tempdir().unwrap();
    for (m, d, classes) in [("marker-ae", "bar", 7), ("pointnet-ae", "sheet", 9)] {
        let out = tmp.path().join(m);
        let data = repo().join("datasets").join(d);
        ok(&[
            "predict",
            "--model",
            s(&repo().join("models").join(m)),
            "--data",
            s(&data),
            "--train-data",
            s(&data),
            "--k",
            "1",
            "--out",
            s(&out),
        ]);
        let (_, pred) = npy::read_i64(&out.join("predictions.npy")).unwrap();
        let ds = Dataset::load(&data).unwrap();
        let labels = ds.labels.unwrap();
        let wrong = pred
            .iter()
            .zip(&labels)
            .filter(|(p, l)| **p as usize != **l)
            .count();
        assert_eq!(wrong, 0, "{m}: k = 1 on its own training set");
        let r = json(&out.join("predict.json"));
        assert_eq!(r["labelled"]["accuracy"].as_f64(), Some(1.0));
        let votes = npy::read_f64(&out.join("votes.npy")).unwrap();
        assert_eq!(votes.shape, vec![labels.len(), classes]);
        let nearest = npy::read_f64(&out.join("nearest_distance.npy")).unwrap();
        assert!(
            nearest.data.iter().all(|&d| d == 0.0),
            "{m}: each shape is its own neighbour"
        );
        assert!(out.join("confusion.png").is_file());
    }
}

#[test]
fn predict_with_k12_votes_sum_to_one_and_match_the_labels_mostly() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("p");
    let data = repo().join("datasets/bar-dev");
    ok(&[
        "predict",
        "--model",
        s(&repo().join("models/marker-ae")),
        "--data",
        s(&data),
        "--train-data",
        s(&repo().join("datasets/bar")),
        "--out",
        s(&out),
    ]);
    let votes = npy::read_f64(&out.join("votes.npy")).unwrap();
    let c = votes.shape[1];
    for row in votes.data.chunks_exact(c) {
        let total: f64 = row.iter().sum();
        assert!((total - 1.0).abs() < 1e-12, "vote shares sum to {total}");
    }
    // the report's transfer figure for this pair is 0.96 latent kNN accuracy;
    // allow 0.05 for the other split of neighbours (all of the main set here)
    let acc = json(&out.join("predict.json"))["labelled"]["accuracy"]
        .as_f64()
        .unwrap();
    assert!(
        acc > 0.91,
        "marker AE main -> shifted prediction accuracy {acc}"
    );
}

#[test]
fn decode_far_codes_warns_and_encode_of_a_file_works() {
    let tmp = tempfile::tempdir().unwrap();
    let model = repo().join("models/marker-ae");
    let far = tmp.path().join("far.npy");
    npy::write_f64(&far, &[4], &[50.0, -50.0, 50.0, -50.0]).unwrap();
    let out = tmp.path().join("dec");
    let o = ok(&[
        "decode",
        "--model",
        s(&model),
        "--codes",
        s(&far),
        "--out",
        s(&out),
    ]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("farther from the training codes"));
    assert_eq!(
        json(&out.join("decode.json"))["far_off_code"],
        serde_json::json!([0])
    );
    // decoded shapes re-encoded from a (p, q, 3) shape file
    let enc = tmp.path().join("enc");
    ok(&[
        "encode",
        "--model",
        s(&model),
        "--shapes",
        s(&out.join("shapes.npy")),
        "--out",
        s(&enc),
    ]);
    assert_eq!(json(&enc.join("encode.json"))["shapes"], 1);
    // one of --data and --shapes, not both, not none
    fails(
        &["encode", "--model", s(&model), "--out", s(&enc.join("x"))],
        &["--data"],
        &enc.join("x"),
    );
}
