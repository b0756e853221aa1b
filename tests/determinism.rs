//! Determinism: the same seed and inputs give byte-identical outputs across two
//! runs of `lasesom-train` (PCA and marker AE: `pca.json` / `weights.safetensors`,
//! `weights.bpk` (parameter ids are drawn from the model seed, see
//! `lasesom_models::nets`), codes, logs without the wall-clock column;
//! `optimizer.bpk` is not compared byte for byte: burn writes the Adam moments in
//! hash-map order, so the same tensors land at different offsets) and of
//! `lasesom-plan plan` / `semantic` / `classify` / `trace` (every `.npy`, every
//! JSON including `plan.json`, every figure; the optimiser's wall-clock times
//! live in `timings.json`, the only file allowed to differ).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn ok(c: &mut Command) {
    let o = c.output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

fn train(data: &Path, out: &Path, args: &[&str]) {
    ok(Command::new(env!("CARGO_BIN_EXE_lasesom-train"))
        .arg("--data")
        .arg(data)
        .args(args)
        .arg("--out")
        .arg(out));
}

fn files(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| {
            let e = e.unwrap();
            (
                e.file_name().to_string_lossy().into_owned(),
                std::fs::read(e.path()).unwrap(),
            )
        })
        .collect()
}

/// Asserts equal bytes for every file of `a` except `skip`; returns the names compared.
fn same_files(a: &Path, b: &Path, skip: &[&str]) -> Vec<String> {
    let (fa, fb) = (files(a), files(b));
    assert_eq!(
        fa.keys().collect::<Vec<_>>(),
        fb.keys().collect::<Vec<_>>(),
        "{} and {} hold different files",
        a.display(),
        b.display()
    );
    let mut compared = Vec::new();
    for (name, bytes) in &fa {
        if skip.contains(&name.as_str()) {
            continue;
        }
        assert!(
            *bytes == fb[name],
            "{name} differs between two runs with the same seed"
        );
        compared.push(name.clone());
    }
    compared
}

/// `train_log.csv` without the `seconds` column.
fn log_without_time(dir: &Path) -> Vec<String> {
    std::fs::read_to_string(dir.join("train_log.csv"))
        .unwrap()
        .lines()
        .map(|l| l.rsplit_once(',').unwrap().0.to_string())
        .collect()
}

/// `report.json` without the wall time.
fn report_without_time(dir: &Path) -> serde_json::Value {
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap();
    let o = v.as_object_mut().unwrap();
    o.remove("seconds");
    v
}

#[test]
fn training_and_planning_are_byte_identical_across_runs() {
    let t = tempfile::tempdir().unwrap();
    let data = repo().join("datasets/bar");
    let mae = [
        "--model=marker-ae",
        "--features=markers",
        "--epochs=4",
        "--seed=9",
    ];
    let pca = ["--model=pca", "--latent=auto:0.95"];
    for (name, args) in [("mae", &mae[..]), ("pca", &pca[..])] {
        let (a, b) = (
            t.path().join(format!("{name}_a")),
            t.path().join(format!("{name}_b")),
        );
        train(&data, &a, args);
        train(&data, &b, args);
        // skipped: wall-clock fields (the per-epoch seconds in the log, state,
        // resume record and report, and the loss figure drawn from them), and
        // optimizer.bpk, whose tensors burn writes in hash-map order
        let compared = same_files(
            &a,
            &b,
            &[
                "train_log.csv",
                "train_state.json",
                "resume.bin",
                "report.json",
                "loss_curves.png",
                "optimizer.bpk",
            ],
        );
        assert!(compared.contains(&"latent.npy".to_string()), "{compared:?}");
        assert!(compared.contains(&"model.json".to_string()), "{compared:?}");
        if name == "mae" {
            for f in [
                "weights.bpk",
                "weights.safetensors",
                "decoded.npy",
                "check_codes.npy",
            ] {
                assert!(compared.contains(&f.to_string()), "{f}: {compared:?}");
            }
            assert_eq!(log_without_time(&a), log_without_time(&b));
        } else {
            assert!(compared.contains(&"pca.json".to_string()));
        }
        assert_eq!(report_without_time(&a), report_without_time(&b));
    }

    // planning: every .npy and plan.json byte-identical
    let model = t.path().join("mae_a");
    let plan = |out: &Path| {
        ok(Command::new(env!("CARGO_BIN_EXE_lasesom-plan"))
            .args(["plan", "--model"])
            .arg(&model)
            .arg("--data")
            .arg(&data)
            .args([
                "--from",
                "12",
                "--to",
                "4000",
                "--steps",
                "8",
                "--edge",
                "riemannian",
                "--seed",
                "5",
                "--out",
            ])
            .arg(out));
    };
    let (pa, pb) = (t.path().join("plan_a"), t.path().join("plan_b"));
    plan(&pa);
    plan(&pb);
    let compared = same_files(&pa, &pb, &["timings.json"]);
    assert!(compared.contains(&"plan.json".to_string()), "{compared:?}");
    let npys = compared.iter().filter(|f| f.ends_with(".npy")).count();
    assert!(npys >= 8, "every method's codes and shapes: {compared:?}");

    // semantic traversal and classification
    for (sub, extra) in [
        ("semantic", &["--steps", "4"][..]),
        ("classify", &["--k-values", "1..5", "--folds", "3"][..]),
        ("trace", &["--k", "5"][..]),
    ] {
        let run = |out: &Path| {
            ok(Command::new(env!("CARGO_BIN_EXE_lasesom-plan"))
                .args([sub, "--model"])
                .arg(&model)
                .arg("--data")
                .arg(&data)
                .args(extra)
                .args(["--seed", "5", "--out"])
                .arg(out));
        };
        let (a, b) = (
            t.path().join(format!("{sub}_a")),
            t.path().join(format!("{sub}_b")),
        );
        run(&a);
        run(&b);
        let compared = same_files(&a, &b, &[]);
        assert!(
            compared.iter().any(|f| f.ends_with(".json")),
            "{compared:?}"
        );
    }
}
