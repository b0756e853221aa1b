//! `--engine native` and `--engine burn` through the real `lasesom-plan` binary
//! on the shipped models: `plan`, `semantic` and `trace` run end to end on both,
//! and give the same plans (manifold lengths to 1e-6 relative). Also the README's
//! out-of-the-box command: `plan --model models/marker-ae --from 12 --to 4000`
//! with no other flag.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;

const TOL: f64 = 1e-6;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// Runs `lasesom-plan --engine ENGINE ARGS…` in `cwd`; fails with its output.
fn plan_bin(engine: &str, args: &[&str], cwd: &Path) {
    let o = Command::new(env!("CARGO_BIN_EXE_lasesom-plan"))
        .arg("--engine")
        .arg(engine)
        .args(args)
        .current_dir(cwd)
        .output()
        .expect("spawn lasesom-plan");
    assert!(
        o.status.success(),
        "lasesom-plan --engine {engine} {args:?} failed:\n{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
}

fn read_json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= TOL * a.abs().max(b.abs())
}

/// `(method, manifold length)` of a `plan.json`.
fn lengths(plan: &Value) -> Vec<(String, f64)> {
    plan["report"]["methods"]
        .as_array()
        .expect("methods")
        .iter()
        .map(|m| {
            (
                m["method"].as_str().unwrap().to_string(),
                m["manifold_length"].as_f64().unwrap(),
            )
        })
        .collect()
}

fn plan_both(model: &str, from: &str, to: &str, k: &str, tmp: &Path) {
    let model_dir = repo().join("models").join(model);
    let m = model_dir.to_str().unwrap();
    let mut plans = Vec::new();
    for engine in ["native", "burn"] {
        let out = tmp.join(format!("{model}-{engine}"));
        let o = out.to_str().unwrap();
        plan_bin(
            engine,
            &[
                "plan", "--model", m, "--from", from, "--to", to, "--k", k, "--out", o,
            ],
            tmp,
        );
        plans.push(lengths(&read_json(&out.join("plan.json"))));
    }
    assert_eq!(plans[0].len(), plans[1].len());
    for ((mn, ln), (mb, lb)) in plans[0].iter().zip(&plans[1]) {
        assert_eq!(mn, mb);
        assert!(close(*ln, *lb), "{model} {mn}: native {ln} vs burn {lb}");
    }
}

#[test]
fn both_engines_plan_the_same_on_the_shipped_marker_ae() {
    let tmp = tempfile::tempdir().unwrap();
    plan_both("marker-ae", "12", "4000", "12", tmp.path());
}

#[test]
fn both_engines_plan_the_same_on_the_shipped_pointnet_ae() {
    let tmp = tempfile::tempdir().unwrap();
    // k = 12 leaves the sheet's kNN graph in pieces; 40 connects it
    plan_both("pointnet-ae", "0", "300", "40", tmp.path());
}

#[test]
fn semantic_and_trace_run_on_both_engines_and_agree() {
    let tmp = tempfile::tempdir().unwrap();
    let m = repo().join("models/marker-ae");
    let m = m.to_str().unwrap();
    let mut sem = Vec::new();
    let mut traces = Vec::new();
    for engine in ["native", "burn"] {
        let s = tmp.path().join(format!("sem-{engine}"));
        plan_bin(
            engine,
            &["semantic", "--model", m, "--out", s.to_str().unwrap()],
            tmp.path(),
        );
        let j = read_json(&s.join("semantic.json"));
        let ls: Vec<(f64, f64)> = j["info"]
            .as_array()
            .unwrap()
            .iter()
            .map(|i| {
                (
                    i["length_line"].as_f64().unwrap(),
                    i["length"].as_f64().unwrap(),
                )
            })
            .collect();
        sem.push(ls);
        let t = tmp.path().join(format!("trace-{engine}"));
        plan_bin(
            engine,
            &["trace", "--model", m, "--out", t.to_str().unwrap()],
            tmp.path(),
        );
        traces.push(std::fs::read(t.join("trace_classes.npy")).unwrap());
    }
    assert!(!sem[0].is_empty());
    for ((la, a), (lb, b)) in sem[0].iter().zip(&sem[1]) {
        // the traversal before refinement (measured 9e-8 relative apart)
        assert!((la - lb).abs() <= TOL * la, "traversal length {la} vs {lb}");
        // refined by the geodesic optimiser, whose stopping rule (relative
        // gradient 1e-6 in the semantic analysis) ends the two runs a hair apart:
        // measured 1.4e-6 relative on the shipped marker AE
        assert!(
            (a - b).abs() <= 1e-5 * a,
            "refined traversal length {a} vs {b}"
        );
    }
    assert_eq!(traces[0], traces[1], "trace classes differ between engines");
}

/// The README's walk-through command after a clone: no training, no `--out`
/// (`runs/plan` in the working directory), no `--data` (the bundled bar set).
#[test]
fn readme_plan_command_works_out_of_the_box() {
    let tmp = tempfile::tempdir().unwrap();
    let m = repo().join("models/marker-ae");
    plan_bin(
        "native",
        &[
            "plan",
            "--model",
            m.to_str().unwrap(),
            "--from",
            "12",
            "--to",
            "4000",
        ],
        tmp.path(),
    );
    let plan = read_json(&tmp.path().join("runs/plan/plan.json"));
    let l = lengths(&plan);
    let geo = l.iter().find(|(m, _)| m == "geodesic").expect("a geodesic");
    let line = l.iter().find(|(m, _)| m == "linear").expect("a line");
    assert!(
        geo.1 <= line.1 * (1.0 + 1e-9),
        "geodesic {} > line {}",
        geo.1,
        line.1
    );
}
