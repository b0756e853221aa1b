//! `plan.json` and the planned codes of the shipped models stay what they were:
//! the README's plan (`--from 12 --to 4000 --steps 20`) on the shipped marker AE
//! and PCA, compared with the reference outputs in
//! `tests/fixtures/reference-plans/`.
//!
//! On a CPU with the SIMD features of the one that made the shipped models
//! (`models/MANIFEST.json`), and so the references, the outputs must be
//! byte-identical: a refactor that changes any number, or the JSON layout, fails
//! here. Elsewhere FMA and vector widths change the rounding, so the JSON is
//! compared field by field with numbers to 1e-9 relative.
//!
//! The references are the output of
//! `lasesom-plan plan --model models/M --from 12 --to 4000 --steps 20 --out DIR`
//! (files `plan.json`, `geodesic_codes.npy`, `shortest-path_codes.npy`); when the
//! bundled data or the shipped models are regenerated, copy them anew.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The SIMD features of this CPU, as `scripts/make-models` records them.
fn simd_here() -> String {
    let info = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let Some(line) = info.lines().find(|l| l.starts_with("flags")) else {
        return "unknown".into();
    };
    let keep = ["avx2", "fma", "avx512f", "avx512vl", "neon", "asimd"];
    let mut f: Vec<&str> = line
        .split_whitespace()
        .filter(|w| keep.contains(w))
        .collect();
    f.sort_unstable();
    f.join(" ")
}

fn same_cpu() -> bool {
    let text = std::fs::read_to_string(repo().join("models/MANIFEST.json")).unwrap();
    let m: Value = serde_json::from_str(&text).unwrap();
    m["simd"].as_str() == Some(simd_here().as_str())
}

/// Equal JSON values, numbers to `tol` relative.
fn assert_json_close(want: &Value, got: &Value, at: &str, tol: f64) {
    match (want, got) {
        (Value::Number(a), Value::Number(b)) => {
            let (a, b) = (a.as_f64().unwrap(), b.as_f64().unwrap());
            assert!(
                (a - b).abs() <= tol * a.abs().max(b.abs()).max(1e-300),
                "{at}: {a} vs {b}"
            );
        }
        (Value::Array(a), Value::Array(b)) => {
            assert_eq!(a.len(), b.len(), "{at}: lengths");
            for (i, (x, y)) in a.iter().zip(b).enumerate() {
                assert_json_close(x, y, &format!("{at}[{i}]"), tol);
            }
        }
        (Value::Object(a), Value::Object(b)) => {
            let keys = |o: &serde_json::Map<String, Value>| o.keys().cloned().collect::<Vec<_>>();
            assert_eq!(keys(a), keys(b), "{at}: keys");
            for (k, x) in a {
                assert_json_close(x, &b[k], &format!("{at}.{k}"), tol);
            }
        }
        _ => assert_eq!(want, got, "{at}"),
    }
}

fn check_model(model: &str) {
    let out = std::env::temp_dir().join(format!("lasesom-refplan-{}-{model}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    // run from the repository root with the README's relative paths: plan.json
    // records them
    let o = Command::new(env!("CARGO_BIN_EXE_lasesom-plan"))
        .current_dir(repo())
        .args(["plan", "--model", &format!("models/{model}")])
        .args(["--from", "12", "--to", "4000", "--steps", "20", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let reference = repo().join("tests/fixtures/reference-plans").join(model);
    let exact = same_cpu();
    for file in ["plan.json", "geodesic_codes.npy", "shortest-path_codes.npy"] {
        let (want, got) = (
            std::fs::read(reference.join(file)).unwrap(),
            std::fs::read(out.join(file)).unwrap(),
        );
        if exact {
            assert!(
                want == got,
                "{model}/{file}: not byte-identical to the reference"
            );
        } else if file.ends_with(".json") {
            let parse = |b: &[u8]| serde_json::from_slice::<Value>(b).unwrap();
            assert_json_close(&parse(&want), &parse(&got), file, 1e-9);
        } else {
            let read = |p: &Path| lasesom_data::npy::read_f64(p).unwrap();
            let (a, b) = (read(&reference.join(file)), read(&out.join(file)));
            assert_eq!(a.shape, b.shape, "{model}/{file}");
            for (x, y) in a.data.iter().zip(&b.data) {
                assert!((x - y).abs() <= 1e-9 * x.abs().max(1.0), "{model}/{file}");
            }
        }
    }
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn marker_ae_plan_matches_its_reference() {
    check_model("marker-ae");
}

#[test]
fn pca_plan_matches_its_reference() {
    check_model("pca");
}
