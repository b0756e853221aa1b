//! `lasesom-train --init DIR [--freeze-encoder]`: fine-tuning the shipped marker
//! AE on the development set `bar-dev` (other bar lengths, stiffness, poses and
//! noise than the main set it was trained on).
//!
//! Oracles: a frozen encoder is the init model's encoder, so the fine-tuned
//! model's codes of the new data are the init model's codes of it (`encode`),
//! while its decoder has moved; the run records where it started (the init
//! weights' checksum); at an equal, small epoch budget the fine-tuned model
//! reconstructs the new data better than one trained from scratch.

use lasesom_data::npy;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("lasesom-transfer-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn run(bin: &str, args: &[&str]) -> Output {
    let out = Command::new(bin).args(args).output().expect("spawn");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked at"), "panicked:\n{stderr}");
    out
}

fn train(args: &[&str]) -> Output {
    let o = run(env!("CARGO_BIN_EXE_lasesom-train"), args);
    assert!(
        o.status.success(),
        "lasesom-train {args:?} failed:\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

fn json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn rms_m(model: &Path) -> f64 {
    json(&model.join("report.json"))["reconstruction"]["rms_m"]
        .as_f64()
        .unwrap()
}

/// The fine-tuning settings shared by the tests: 30 epochs on `bar-dev`.
fn fine_tune(out: &Path, extra: &[&str]) {
    let (init, data) = (
        repo().join("models/marker-ae"),
        repo().join("datasets/bar-dev"),
    );
    let mut args = vec!["--init", s(&init), "--data", s(&data), "--epochs", "30"];
    args.extend_from_slice(extra);
    args.extend_from_slice(&["--out", s(out)]);
    train(&args);
}

#[test]
fn frozen_encoder_keeps_the_init_codes_and_moves_the_decoder() {
    let out = tmp("frozen");
    fine_tune(&out, &["--freeze-encoder"]);
    let enc = tmp("frozen-encode");
    let o = run(
        env!("CARGO_BIN_EXE_lasesom-plan"),
        &[
            "encode",
            "--model",
            s(&repo().join("models/marker-ae")),
            "--data",
            s(&repo().join("datasets/bar-dev")),
            "--out",
            s(&enc),
        ],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let init_codes = npy::read_f64(&enc.join("codes.npy")).unwrap();
    let tuned_codes = npy::read_f64(&out.join("latent.npy")).unwrap();
    assert_eq!(init_codes.shape, tuned_codes.shape);
    let diff = init_codes
        .data
        .iter()
        .zip(&tuned_codes.data)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(
        diff <= 1e-12,
        "codes moved by {diff:e} with a frozen encoder"
    );
    // the decoder trained (other weights), and the run records its start
    let init = json(&repo().join("models/marker-ae/report.json"));
    let tuned = json(&out.join("report.json"));
    assert_ne!(tuned["weights_checksum"], init["weights_checksum"]);
    assert_eq!(tuned["init_weights_checksum"], init["weights_checksum"]);
    let meta = json(&out.join("model.json"));
    assert_eq!(meta["train"]["freeze_encoder"], true);
    assert!(meta["train"]["init"]
        .as_str()
        .unwrap()
        .ends_with("models/marker-ae"));
    let _ = std::fs::remove_dir_all(&out);
    let _ = std::fs::remove_dir_all(&enc);
}

/// Measured on this 2-core box (2026-12-22): 30 epochs on `bar-dev` give
/// 3.66 mm fine-tuned against 6.18 mm from scratch (same seed, same split).
/// Claimed: fine-tuning is better at this budget; the margin asks for at least
/// 1 mm of it (the measured gap is 2.5 mm).
#[test]
fn fine_tuning_beats_training_from_scratch_at_a_small_budget() {
    let tuned = tmp("tuned");
    fine_tune(&tuned, &[]);
    let scratch = tmp("scratch");
    let data = repo().join("datasets/bar-dev");
    train(&[
        "--model",
        "marker-ae",
        "--features",
        "markers",
        "--data",
        s(&data),
        "--epochs",
        "30",
        "--out",
        s(&scratch),
    ]);
    let (t, f) = (rms_m(&tuned), rms_m(&scratch));
    assert!(
        t + 1e-3 < f,
        "fine-tuned {:.2} mm should beat scratch {:.2} mm by 1 mm",
        1e3 * t,
        1e3 * f
    );
    let _ = std::fs::remove_dir_all(&tuned);
    let _ = std::fs::remove_dir_all(&scratch);
}

#[test]
fn bad_fine_tuning_requests_fail_clearly() {
    let bin = env!("CARGO_BIN_EXE_lasesom-train");
    let data = repo().join("datasets/bar-dev");
    let out = tmp("bad");
    let pca = repo().join("models/pca");
    let mae = repo().join("models/marker-ae");
    let missing = tmp("no-such-model");
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec!["--init", s(&pca)], "no weights to fine-tune"),
        (vec!["--init", s(&missing)], "not a trained model folder"),
        (vec!["--freeze-encoder"], "--init"),
        (vec!["--init", s(&mae), "--resume", s(&mae)], "--resume"),
        (vec!["--init", s(&mae), "--model", "pca"], "--model"),
        (vec!["--init", s(&mae), "--lr=-1"], "--lr"),
    ];
    for (args, needle) in cases {
        let mut a = args.clone();
        a.extend_from_slice(&["--data", s(&data), "--out", s(&out)]);
        let o = run(bin, &a);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{a:?} should fail");
        assert!(
            stderr.contains(needle),
            "{a:?}: {needle:?} not in:\n{stderr}"
        );
        assert!(!out.exists(), "{a:?} left {}", out.display());
    }
}
