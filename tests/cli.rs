//! End-to-end tests: run the real `lasesom-train` and `lasesom-plan` binaries on
//! small simulated data and on the bundled data sets, and check outputs by value.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

fn train_bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_lasesom-train"))
}

fn plan_bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_lasesom-plan"))
}

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn run(mut c: Command) -> Output {
    let out = c.output().expect("spawn binary");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !stderr.contains("panicked at"),
        "binary panicked:\n{stderr}"
    );
    out
}

fn ok(c: Command) -> Output {
    let o = run(c);
    assert!(
        o.status.success(),
        "command failed:\nstdout: {}\nstderr: {}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

fn fails(c: Command, needles: &[&str]) -> String {
    let o = run(c);
    let stderr = String::from_utf8_lossy(&o.stderr).to_string();
    assert!(
        !o.status.success(),
        "command should have failed:\nstdout: {}\nstderr: {stderr}",
        String::from_utf8_lossy(&o.stdout)
    );
    for n in needles {
        assert!(stderr.contains(n), "stderr should mention {n:?}:\n{stderr}");
    }
    stderr
}

fn json(path: &Path) -> Value {
    serde_json::from_str(
        &std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display())),
    )
    .unwrap()
}

/// Simulates the small bar set (seed 5) into `dir`.
fn simulate_small(dir: &Path) {
    let mut c = train_bin();
    c.args([
        "simulate",
        "--set",
        "bar",
        "--bar-scale",
        "0.06",
        "--traj-frames",
        "120",
        "--seed",
        "5",
        "--out",
    ])
    .arg(dir);
    ok(c);
}

/// A small simulated bar set (shared by the tests of this file).
fn small_sim() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = std::env::temp_dir().join(format!("lasesom-e2e-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        simulate_small(&dir);
        dir
    })
}

#[test]
fn simulate_is_deterministic_and_loadable() {
    let a = small_sim();
    let b = std::env::temp_dir().join(format!("lasesom-e2e-det-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&b);
    simulate_small(&b);
    for f in [
        "shapes.npy",
        "labels.npy",
        "traj_shapes.npy",
        "traj_labels.npy",
        "traj_episode.npy",
        "classes.txt",
        "groups.npy",
    ] {
        let x = std::fs::read(a.join("bar").join(f)).unwrap();
        let y = std::fs::read(b.join("bar").join(f)).unwrap();
        assert!(x == y, "{f} differs between two runs with the same seed");
    }
    let ds = lasesom_data::Dataset::load(&a.join("bar")).unwrap();
    assert_eq!(ds.classes.as_ref().unwrap().len(), 7);
    assert_eq!(ds.markers_per_shape(), Some(8));
    // bar length ~0.5 m: consecutive markers ~ 0.5/7 apart
    let s = &ds.shapes[0];
    let len: f64 = s
        .windows(2)
        .map(|w| {
            ((w[1][0] - w[0][0]).powi(2)
                + (w[1][1] - w[0][1]).powi(2)
                + (w[1][2] - w[0][2]).powi(2))
            .sqrt()
        })
        .sum();
    assert!(len > 0.3 && len < 0.6, "polyline length {len}");
    assert!(a.join("bar/contact_sheet.png").is_file());
    let sim = json(&a.join("bar/simulation.json"));
    assert_eq!(sim["seed"], 5);
    // chains of 40 as groups; the recorded counts are the files'
    let groups = ds.groups.as_ref().unwrap();
    assert_eq!(groups[0], 0);
    assert_eq!(groups[40], 1);
    assert_eq!(sim["report"]["counts"]["samples"], ds.len() as u64);
    let labels = ds.labels.as_ref().unwrap();
    let per_class = sim["report"]["counts"]["per_class"].as_array().unwrap();
    for (c, pc) in per_class.iter().enumerate() {
        let n = labels.iter().filter(|&&l| l == c).count() as u64;
        assert_eq!(pc["samples"], n);
        assert!(pc["ambiguous"].as_u64().unwrap() <= n);
    }
    let _ = std::fs::remove_dir_all(&b);
}

/// `simulate --set dev --dropout`: the development set, with lost markers
/// written as NaN at about the rate, and its other physics recorded.
#[test]
fn simulate_dev_set_with_dropouts() {
    let dir = std::env::temp_dir().join(format!("lasesom-e2e-shift-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut c = train_bin();
    c.args([
        "simulate",
        "--set",
        "dev",
        "--bar-scale",
        "0.05",
        "--traj-frames",
        "10",
        "--dropout",
        "0.1",
        "--seed",
        "3",
        "--out",
    ])
    .arg(&dir);
    let o = ok(c);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(stderr.contains("ambiguous"), "{stderr}");
    let d = dir.join("bar-dev");
    assert!(!dir.join("bar").exists());
    let sim = json(&d.join("simulation.json"));
    assert_eq!(sim["config"]["bar"]["length_jitter"], 0.15);
    assert_eq!(sim["config"]["bar"]["rod"]["youngs_modulus"], 1.6e6);
    assert_eq!(sim["config"]["options"]["dropout"], 0.1);
    // shapes.npy holds NaN for lost markers (whole markers), about 10 %
    let h = lasesom_data::npy::read_header(&d.join("shapes.npy")).unwrap();
    let bytes = std::fs::read(d.join("shapes.npy")).unwrap();
    let v: Vec<f64> = bytes[h.data_offset..]
        .chunks_exact(8)
        .map(|b| f64::from_le_bytes(b.try_into().unwrap()))
        .collect();
    let markers: Vec<&[f64]> = v.chunks_exact(3).collect();
    let lost = markers.iter().filter(|m| m[0].is_nan()).count();
    assert!(markers
        .iter()
        .all(|m| m.iter().all(|x| x.is_nan()) || m.iter().all(|x| x.is_finite())));
    let rate = lost as f64 / markers.len() as f64;
    assert!(
        (0.05..0.15).contains(&rate),
        "dropout rate {rate} of {} markers",
        markers.len()
    );
    assert_eq!(sim["report"]["counts"]["missing_markers"], lost as u64);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn pca_and_marker_ae_train_and_plan() {
    let data = small_sim().join("bar");
    let base = small_sim().join("runs");
    // PCA on Fourier coefficients with k by explained variance
    let mut c = train_bin();
    c.arg("--data")
        .arg(&data)
        .args(["--model", "pca", "--latent", "auto:0.95", "--out"])
        .arg(base.join("pca"));
    ok(c);
    let rep = json(&base.join("pca/report.json"));
    let evr: Vec<f64> = rep["explained_variance_ratio"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert!(
        evr.iter().sum::<f64>() >= 0.95,
        "auto:0.95 must reach 95 %: {evr:?}"
    );
    assert!(
        evr.windows(2).all(|w| w[0] >= w[1]),
        "ratios sorted: {evr:?}"
    );
    assert!(base.join("pca/model.json").is_file() && base.join("pca/latent.npy").is_file());

    // marker AE, a short run: validation loss must fall
    let mut c = train_bin();
    c.arg("--data")
        .arg(&data)
        .args([
            "--model",
            "marker-ae",
            "--features",
            "markers",
            "--epochs",
            "40",
            "--seed",
            "1",
            "--out",
        ])
        .arg(base.join("mae"));
    ok(c);
    let log = std::fs::read_to_string(base.join("mae/train_log.csv")).unwrap();
    let vals: Vec<f64> = log
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(2).unwrap().parse().unwrap())
        .collect();
    assert_eq!(vals.len(), 40);
    assert!(
        vals[39] < 0.7 * vals[0],
        "validation loss should fall by 30 %: first {} last {}",
        vals[0],
        vals[39]
    );
    assert!(base.join("mae/loss_curves.png").is_file());

    // planning between a Line and an S shape
    let labels = lasesom_data::npy::read_i64(&data.join("labels.npy"))
        .unwrap()
        .1;
    let from = labels.iter().position(|&l| l == 0).unwrap();
    let to = labels.iter().position(|&l| l == 3).unwrap();
    let mut c = plan_bin();
    c.args(["plan", "--model"])
        .arg(base.join("mae"))
        .arg("--data")
        .arg(&data)
        .args([
            "--from",
            &from.to_string(),
            "--to",
            &to.to_string(),
            "--steps",
            "10",
            "--out",
        ])
        .arg(base.join("plan"));
    ok(c);
    let p = json(&base.join("plan/plan.json"));
    let methods = p["report"]["methods"].as_array().unwrap();
    let get = |name: &str| {
        methods
            .iter()
            .find(|m| m["method"] == name)
            .unwrap_or_else(|| panic!("method {name}"))
    };
    let (g, l) = (get("geodesic"), get("linear"));
    assert!(
        g["manifold_length"].as_f64().unwrap()
            <= l["manifold_length"].as_f64().unwrap() * (1.0 + 1e-9)
    );
    // every path starts and ends at the encoded endpoints
    let latent = lasesom_data::npy::read_f64(&base.join("plan/geodesic_codes.npy")).unwrap();
    let k = latent.shape[1];
    let start: Vec<f64> = p["report"]["start"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert_eq!(&latent.data[..k], &start[..]);
    assert!(base.join("plan/plan_shapes.png").is_file());

    // determinism of plan.json
    let mut c = plan_bin();
    c.args(["plan", "--model"])
        .arg(base.join("mae"))
        .arg("--data")
        .arg(&data)
        .args([
            "--from",
            &from.to_string(),
            "--to",
            &to.to_string(),
            "--steps",
            "10",
            "--out",
        ])
        .arg(base.join("plan2"));
    ok(c);
    assert_eq!(
        std::fs::read(base.join("plan/geodesic_codes.npy")).unwrap(),
        std::fs::read(base.join("plan2/geodesic_codes.npy")).unwrap()
    );

    // bad inputs: index out of range, start == target, data of the wrong kind
    let mut c = plan_bin();
    c.args(["plan", "--model"])
        .arg(base.join("mae"))
        .arg("--data")
        .arg(&data)
        .args(["--from", "0", "--to", "999999", "--out"])
        .arg(base.join("bad"));
    fails(c, &["999999", "out of range"]);
    let mut c = plan_bin();
    c.args(["plan", "--model"])
        .arg(base.join("mae"))
        .arg("--data")
        .arg(&data)
        .args(["--from", "3", "--to", "3", "--out"])
        .arg(base.join("bad"));
    fails(c, &["same latent code"]);

    // classification and trace run and report values
    let mut c = plan_bin();
    c.args(["classify", "--model"])
        .arg(base.join("pca"))
        .arg("--data")
        .arg(&data)
        .args(["--k-values", "1..15", "--out"])
        .arg(base.join("cls"));
    ok(c);
    let cls = json(&base.join("cls/classify.json"));
    let acc = cls["comparison"]["latent"]["best_accuracy"]
        .as_f64()
        .unwrap();
    assert!(acc > 0.5, "7 classes: chance is 0.14, got {acc}");
    let mut c = plan_bin();
    c.args(["trace", "--model"])
        .arg(base.join("pca"))
        .arg("--data")
        .arg(&data)
        .args(["--out"])
        .arg(base.join("trace"));
    ok(c);
    let t = json(&base.join("trace/trace.json"));
    assert_eq!(t["frames"].as_u64().unwrap(), 120);
}

#[test]
fn bad_arguments_give_clear_errors() {
    let dir = std::env::temp_dir().join(format!("lasesom-e2e-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut c = train_bin();
    c.args(["--data", "/nonexistent/lasesom", "--out"])
        .arg(dir.join("o"));
    fails(c, &["/nonexistent/lasesom"]);
    let file = dir.join("a_file");
    std::fs::write(&file, b"x").unwrap();
    let mut c = train_bin();
    c.arg("--data")
        .arg(small_sim().join("bar"))
        .arg("--out")
        .arg(&file);
    fails(c, &["a_file", "not a folder"]);
    let mut c = train_bin();
    c.arg("--data")
        .arg(small_sim().join("bar"))
        .args(["--model", "marker-ae", "--latent", "auto:0.9", "--out"])
        .arg(dir.join("o"));
    fails(c, &["auto:F"]);
    let mut c = plan_bin();
    c.args([
        "plan",
        "--model",
        "/nonexistent/model",
        "--from",
        "0",
        "--to",
        "1",
        "--out",
    ])
    .arg(dir.join("o"));
    fails(c, &["/nonexistent/model"]);
    let _ = std::fs::remove_dir_all(&dir);
}

/// The README's main job in quick mode on the bundled data, checked by value.
#[test]
fn demo_quick_on_bundled_data() {
    let out = std::env::temp_dir().join(format!("lasesom-e2e-demo-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let mut c = train_bin();
    c.args(["demo", "--quick", "--out"])
        .arg(&out)
        .arg("--datasets")
        .arg(repo().join("datasets"));
    ok(c);
    let s = json(&out.join("summary.json"));
    // the paper's claim, with the default (ends) pose normalisation
    assert!(
        s["pca"]["evr_first4"].as_f64().unwrap() >= 0.95,
        "first 4 PCA components: {}",
        s["pca"]["evr_first4"]
    );
    // the ablation ran all four pose modes and the length scale; rigid and ends
    // need no more components than none
    let ab = s["pose_ablation"].as_array().unwrap();
    let modes: Vec<&str> = ab.iter().map(|r| r["pose"].as_str().unwrap()).collect();
    assert_eq!(
        modes,
        ["none", "translation", "rigid", "ends", "ends + length"]
    );
    let k95 = |i: usize| ab[i]["pca_k95"].as_u64().unwrap();
    assert!(k95(2) <= k95(0), "rigid {} vs none {}", k95(2), k95(0));
    assert!(k95(3) <= k95(0), "ends {} vs none {}", k95(3), k95(0));
    for k in s["knn"].as_array().unwrap() {
        let head = if k["grouped"].is_null() {
            &k["ungrouped"]
        } else {
            &k["grouped"]
        };
        let a = head["latent"]["best_accuracy"].as_f64().unwrap();
        assert!(
            a > 0.4,
            "{}: kNN accuracy {a} should be well above chance (≤ 0.2)",
            k["model"]
        );
    }
    for p in s["pairs"].as_array().unwrap() {
        assert_eq!(
            p["geodesic_not_longer"], p["pairs"],
            "geodesic ≤ linear for every pair ({})",
            p["model"]
        );
    }
    for p in s["plans"].as_array().unwrap() {
        assert_eq!(p["geodesic_not_longer_than_linear"], true, "{}", p["name"]);
    }
    let report = std::fs::read_to_string(out.join("REPORT.md")).unwrap();
    for fig in [
        "fig6_semantic_pca.png",
        "fig7a_fourier_r2.png",
        "fig7d_knn_accuracy_pca.png",
        "fig11a_trace_marker-ae.png",
        "fig12_plan_bar_marker_ae.png",
        "fig13_plan_sheet_pointnet_ae.png",
    ] {
        assert!(report.contains(fig), "REPORT.md should show {fig}");
        assert!(out.join(fig).is_file(), "{fig} missing");
    }
    let _ = std::fs::remove_dir_all(&out);
}

/// A copy of the small simulated bar set with 3 % of its markers missing
/// (whole markers NaN, seeded); returns the folder and the number of holes.
fn holed_copy(dir: &Path) -> usize {
    let src = small_sim().join("bar");
    std::fs::create_dir_all(dir).unwrap();
    for f in [
        "labels.npy",
        "classes.txt",
        "traj_shapes.npy",
        "traj_labels.npy",
        "traj_episode.npy",
    ] {
        std::fs::copy(src.join(f), dir.join(f)).unwrap();
    }
    let mut a = lasesom_data::npy::read_f64(&src.join("shapes.npy")).unwrap();
    let (p, q) = (a.shape[0], a.shape[1]);
    let mut holes = 0;
    let mut state = 12345u64;
    for i in 0..p * q {
        // xorshift: about 3 % of the markers
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        if state % 100 < 3 {
            a.data[i * 3..i * 3 + 3].fill(f64::NAN);
            holes += 1;
        }
    }
    lasesom_data::npy::write_f64(&dir.join("shapes.npy"), &a.shape, &a.data).unwrap();
    holes
}

fn f64s(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

/// Issue 16 end to end: missing markers (fill, drop), the units and far-off
/// guards, PCD clouds, and `batch` against single `plan` runs.
#[test]
fn inputs_from_real_rigs() {
    let base = small_sim().join("rig");
    let holed = base.join("holed");
    let holes = holed_copy(&holed);
    let q = 8;
    // --missing fill trains and records what it did
    let mut c = train_bin();
    c.arg("--data").arg(&holed).args([
        "--model",
        "marker-ae",
        "--features",
        "markers",
        "--epochs",
        "30",
        "--seed",
        "2",
        "--missing",
        "fill",
        "--out",
    ]);
    c.arg(base.join("mae"));
    let o = ok(c);
    let m = json(&base.join("mae/missing.json"));
    assert_eq!(m["filled"].as_u64().unwrap() as usize, holes);
    assert!(String::from_utf8_lossy(&o.stderr)
        .contains(&format!("reconstructed {holes} missing markers")));
    let frac = holes as f64 / m["markers_total"].as_f64().unwrap();
    assert!((0.02..0.04).contains(&frac), "{frac}");
    // the fill error estimated by hiding markers on the complete shapes
    let est = &m["fill_error"];
    let rms = est["rms"].as_f64().unwrap();
    assert!(rms > 0.0 && rms < 0.02, "{est}");
    assert!(est["markers"].as_u64().unwrap() > 0, "{est}");
    assert!(String::from_utf8_lossy(&o.stderr).contains("estimated fill error"));
    let meta = json(&base.join("mae/model.json"));
    let st = &meta["input_stats"];
    assert_eq!(st["extent_measure"], "bar length");
    let (lo, hi) = (
        st["extent_min"].as_f64().unwrap(),
        st["extent_max"].as_f64().unwrap(),
    );
    assert!(lo > 0.3 && hi < 0.7 && lo < hi, "{lo} {hi}");
    assert_eq!(f64s(&st["marker_fill"]["params"]).len(), q);
    // --missing drop removes the holed shapes
    let mut c = train_bin();
    c.arg("--data")
        .arg(&holed)
        .args(["--model", "pca", "--missing", "drop", "--out"]);
    c.arg(base.join("pca_drop"));
    ok(c);
    let m = json(&base.join("pca_drop/missing.json"));
    let dropped = m["dropped"].as_u64().unwrap();
    assert_eq!(dropped, m["shapes_with_missing"].as_u64().unwrap());
    let meta = json(&base.join("pca_drop/model.json"));
    assert_eq!(
        meta["n_samples"].as_u64().unwrap(),
        m["shapes_total"].as_u64().unwrap() - dropped
    );

    // a holed shape file plans under --missing fill; plan.json records the fill
    let a = lasesom_data::npy::read_f64(&small_sim().join("bar/shapes.npy")).unwrap();
    let mut one = a.data[..q * 3].to_vec();
    one[9..12].fill(f64::NAN);
    let holed_shape = base.join("holed_shape.npy");
    lasesom_data::npy::write_f64(&holed_shape, &[q, 3], &one).unwrap();
    let plan_to = |model: &str, from: &Path, out: &str, extra: &[&str]| {
        let mut c = plan_bin();
        c.args(["plan", "--model"])
            .arg(base.join(model))
            .arg("--data")
            .arg(&holed);
        c.arg("--from")
            .arg(from)
            .args(["--to", "7", "--steps", "8", "--missing", "fill"]);
        c.args(extra).arg("--out").arg(base.join(out));
        c
    };
    ok(plan_to("mae", &holed_shape, "plan_fill", &[]));
    let p = json(&base.join("plan_fill/plan.json"));
    assert_eq!(
        p["input_checks"][0]["filled_markers"],
        serde_json::json!([3])
    );
    assert_eq!(p["far_off_code"], false);

    // a zig-zag bar (every other marker 15 cm up) is within the factor of 5 of
    // the training lengths: planned, but its PCA code is far from every training
    // code: a warning and a flag (a bar three times as long no longer is: the
    // default length scale makes it the same shape)
    let big: Vec<f64> = a.data[..q * 3]
        .iter()
        .enumerate()
        .map(|(i, v)| v + if i % 6 == 5 { 0.15 } else { 0.0 })
        .collect();
    let big_path = base.join("big.npy");
    lasesom_data::npy::write_f64(&big_path, &[q, 3], &big).unwrap();
    let o = ok(plan_to("pca_drop", &big_path, "plan_far", &[]));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        stderr.contains("warning:") && stderr.contains("far from the training codes"),
        "{stderr}"
    );
    let p = json(&base.join("plan_far/plan.json"));
    assert_eq!(p["far_off_code"], true);
    assert!(p["input_checks"][0]["code"]["ratio"].as_f64().unwrap() > 1.0);

    // batch: 40 index pairs, one file pair, one bad pair
    let mut csv = String::from("from,to\n");
    for i in 0..40 {
        csv.push_str(&format!("{},{}\n", (i * 7) % 400, (i * 13 + 5) % 400));
    }
    csv.push_str("holed_shape.npy,11\n");
    csv.push_str("3,999999\n");
    std::fs::write(base.join("pairs.csv"), &csv).unwrap();
    let batch = |pairs: &str, out: &str| {
        let mut c = plan_bin();
        c.args(["batch", "--model"])
            .arg(base.join("mae"))
            .arg("--data")
            .arg(&holed);
        c.arg("--pairs").arg(base.join(pairs));
        c.args(["--steps", "8", "--missing", "fill", "--out"])
            .arg(base.join(out));
        c
    };
    let e = fails(
        batch("pairs.csv", "batch"),
        &["1 of 42 pairs failed", "line 43"],
    );
    assert!(e.contains("999999") && e.contains("out of range"), "{e}");
    let b = json(&base.join("batch/batch.json"));
    assert_eq!(b["summary"]["planned"], 41);
    assert_eq!(b["summary"]["failed"], 1);
    let bad = &b["pairs"][41];
    assert_eq!(bad["status"], "failed");
    assert!(bad["reason"]
        .as_str()
        .unwrap()
        .contains("index out of range"));
    assert!(base.join("batch/pair_000040/geodesic_shapes.npy").is_file());
    assert!(!base.join("batch/pair_000041").exists());
    assert!(
        b["summary"]["geodesic_not_longer_than_linear"]
            .as_u64()
            .unwrap()
            >= 40,
        "{}",
        b["summary"]
    );
    // the batch gives the same geodesic as a single plan of the same pair
    let p0 = &b["pairs"][3];
    let (from, to) = (p0["from"].as_str().unwrap(), p0["to"].as_str().unwrap());
    let mut c = plan_bin();
    c.args(["plan", "--model"])
        .arg(base.join("mae"))
        .arg("--data")
        .arg(&holed);
    c.args([
        "--from",
        from,
        "--to",
        to,
        "--steps",
        "8",
        "--missing",
        "fill",
        "--out",
    ]);
    c.arg(base.join("plan_single"));
    ok(c);
    let single = json(&base.join("plan_single/plan.json"));
    for m in single["report"]["methods"].as_array().unwrap() {
        let name = m["method"].as_str().unwrap();
        let (x, y) = (
            m["manifold_length"].as_f64().unwrap(),
            p0["lengths"][name].as_f64().unwrap(),
        );
        assert!((x - y).abs() <= 1e-9 * x, "{name}: plan {x} vs batch {y}");
    }
    // every pair good: exit 0
    std::fs::write(
        base.join("good.csv"),
        csv.lines().take(6).collect::<Vec<_>>().join("\n"),
    )
    .unwrap();
    let o = ok(batch("good.csv", "batch_good"));
    assert!(String::from_utf8_lossy(&o.stdout).contains("planned 5 of 5 pairs"));
    let t = json(&base.join("batch_good/timings.json"));
    assert!(t["pairs_per_second"].as_f64().unwrap() > 0.0);

    // PCD: the sheet's frames as binary PCD files plan with a PointNet AE
    let sheet = repo().join("datasets/sheet");
    let mut c = train_bin();
    c.arg("--data")
        .arg(&sheet)
        .args(["--model=pointnet-ae", "--epochs=1", "--out"]);
    c.arg(base.join("pn"));
    ok(c);
    let ds = lasesom_data::Dataset::load(&sheet).unwrap();
    let pcd_set = base.join("sheet_pcd");
    std::fs::create_dir_all(pcd_set.join("frames")).unwrap();
    for (i, s) in ds.shapes.iter().enumerate() {
        lasesom_data::pcd::write_pcd_binary(&pcd_set.join(format!("frames/{i:04}.pcd")), s)
            .unwrap();
    }
    std::fs::copy(sheet.join("labels.npy"), pcd_set.join("labels.npy")).unwrap();
    std::fs::copy(sheet.join("classes.txt"), pcd_set.join("classes.txt")).unwrap();
    let from = base.join("from.pcd");
    lasesom_data::pcd::write_pcd_ascii(&from, &ds.shapes[0]).unwrap();
    let mut c = plan_bin();
    c.args(["plan", "--model"])
        .arg(base.join("pn"))
        .arg("--data")
        .arg(&pcd_set);
    c.arg("--from")
        .arg(&from)
        .args(["--to", "200", "--steps", "6", "--out"])
        .arg(base.join("plan_pcd"));
    ok(c);
    let p = json(&base.join("plan_pcd/plan.json"));
    assert_eq!(p["input_checks"][0]["extent_measure"], "cloud diameter");
    // the PCD copy encodes to the same code as the .npy frame 0: planning from
    // the index gives the same graph path and the same geodesic length (the
    // sheet's chains start at the same flat sheet, so the nearest node need not
    // be node 0 itself)
    let mut c = plan_bin();
    c.args(["plan", "--model"])
        .arg(base.join("pn"))
        .arg("--data")
        .arg(&pcd_set)
        .args(["--from", "0", "--to", "200", "--steps", "6", "--out"])
        .arg(base.join("plan_idx"));
    ok(c);
    let q = json(&base.join("plan_idx/plan.json"));
    let (mp, mq) = (&p["report"]["methods"], &q["report"]["methods"]);
    assert_eq!(mp[0]["graph_nodes"], mq[0]["graph_nodes"]);
    for (a, b) in mp.as_array().unwrap().iter().zip(mq.as_array().unwrap()) {
        let (la, lb) = (
            a["manifold_length"].as_f64().unwrap(),
            b["manifold_length"].as_f64().unwrap(),
        );
        assert!(
            (la - lb).abs() <= 1e-6 * lb.abs().max(1e-12),
            "{la} vs {lb}"
        );
    }
}
