//! `REPORT.html` in a real browser: headless Chromium (Debian's `chromium`,
//! `$LASESOM_CHROMIUM` to use another) loads the page from file://, driven by
//! `tests/browser/explore_check.py` over the DevTools protocol on a pipe
//! (Python's standard library only). The script hovers a point and checks
//! that its shape is drawn, picks the two ends of a plan, moves the semantic
//! slider, plays the trajectory, saves a screenshot and reports console errors.
//!
//! Without Chromium or Python the tests print `skipped: …`, except under `CI`,
//! where they fail (`scripts/test` installs Chromium).

use std::path::{Path, PathBuf};
use std::process::Command;

use lasesom_viz::*;

fn ci() -> bool {
    std::env::var_os("CI").is_some_and(|v| !v.is_empty())
}

fn chromium() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("LASESOM_CHROMIUM") {
        return Some(PathBuf::from(p));
    }
    ["/usr/bin/chromium", "/usr/bin/chromium-browser"]
        .iter()
        .map(PathBuf::from)
        .find(|p| p.is_file())
}

fn python() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("LASESOM_PYTHON") {
        return Some(PathBuf::from(p));
    }
    let venv = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../.venv/bin/python");
    if venv.is_file() {
        return Some(venv);
    }
    // The driver needs nothing beyond the standard library.
    Command::new("python3")
        .arg("--version")
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|_| PathBuf::from("python3"))
}

/// Runs the browser check on `page`; `None` when it is skipped.
fn browser_check(page: &Path, shot: &Path) -> Option<serde_json::Value> {
    let (Some(chrome), Some(py)) = (chromium(), python()) else {
        let msg =
            "headless Chromium (/usr/bin/chromium, Debian package `chromium`) or Python is missing";
        assert!(
            !ci(),
            "{msg}; under CI it must be installed (scripts/test does)"
        );
        eprintln!("skipped: {msg}");
        return None;
    };
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/browser/explore_check.py");
    let out = Command::new(&py)
        .arg(&script)
        .arg("--chromium")
        .arg(&chrome)
        .arg("--page")
        .arg(page)
        .arg("--screenshot")
        .arg(shot)
        .args(["--timeout", "60"])
        .output()
        .unwrap_or_else(|e| panic!("cannot run {}: {e}", py.display()));
    let stdout = String::from_utf8_lossy(&out.stdout);
    let v: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap_or_else(|e| {
        panic!(
            "the browser check printed no JSON ({e}): stdout {stdout}, stderr {}",
            String::from_utf8_lossy(&out.stderr)
        )
    });
    assert!(
        out.status.success() && v["ok"] == true,
        "browser check failed: {v:#}"
    );
    Some(v)
}

fn bar(arch: f64, s: f64) -> Shape {
    (0..10)
        .map(|i| {
            let t = i as f64 / 9.0;
            let a = std::f64::consts::PI * t;
            [0.4 * t, 0.03 * s * (2.0 * a).sin(), arch * a.sin()]
        })
        .collect()
}

fn cloud(bend: f64) -> Shape {
    (0..100)
        .map(|i| {
            let (u, v) = ((i % 10) as f64 / 9.0, (i / 10) as f64 / 9.0);
            [u, v, bend * (u - 0.5).powi(2)]
        })
        .collect()
}

/// A map of 4 classes on a circle, a plan between two of them, traversals of
/// two dimensions and a trajectory of three episodes.
fn data(kind: ShapeKind) -> ExploreData {
    let shape = |c: usize, j: usize| match kind {
        ShapeKind::Markers => bar(0.05 * c as f64, (j % 7) as f64 / 3.0 - 1.0),
        ShapeKind::Cloud => cloud(0.2 * c as f64 + 0.01 * (j % 5) as f64),
    };
    let points: Vec<ExplorePoint> = (0..400)
        .map(|j| {
            let c = j % 4;
            let a = std::f64::consts::TAU * (c as f64 + 0.002 * j as f64) / 4.0;
            ExplorePoint {
                xy: [a.cos() * (1.0 + 0.001 * j as f64), a.sin()],
                label: c,
                index: 10 * j + 7,
                shape: shape(c, j),
            }
        })
        .collect();
    let line = |a: [f64; 2], b: [f64; 2], bow: f64| -> Vec<[f64; 2]> {
        (0..=10)
            .map(|t| {
                let u = t as f64 / 10.0;
                [
                    a[0] + u * (b[0] - a[0]) + bow * (std::f64::consts::PI * u).sin(),
                    a[1] + u * (b[1] - a[1]),
                ]
            })
            .collect()
    };
    let (pa, pb) = (points[0].xy, points[2].xy);
    let plans = vec![ExplorePlan {
        from: 0,
        to: 2,
        paths: [
            ("shortest-path", 0.31, 0.4),
            ("linear", 0.25, 0.0),
            ("geodesic", 0.24, 0.1),
        ]
        .iter()
        .map(|&(m, len, bow)| ExplorePath {
            method: m.into(),
            length: len,
            xy: line(pa, pb, bow),
            shapes: (0..6).map(|k| shape(k % 4, k)).collect(),
        })
        .collect(),
    }];
    let semantic = (0..2)
        .map(|d| ExploreTraversal {
            label: format!("dim {d}"),
            offsets: (-3..=3).map(|k| 0.1 * k as f64).collect(),
            shapes: (0..7).map(|k| shape(k % 4, d + k)).collect(),
            raw: 3,
        })
        .collect();
    let n = 240;
    let trace = ExploreTrace {
        xy: (0..n)
            .map(|t| [(t as f64 / 40.0).cos(), (t as f64 / 40.0).sin()])
            .collect(),
        episode: (0..n).map(|t| t / 80).collect(),
        class: (0..n).map(|t| (t / 20) % 4).collect(),
        truth: Some((0..n).map(|t| (t / 21) % 4).collect()),
        shapes: (0..n).map(|t| shape((t / 20) % 4, t)).collect(),
        fps: 30.0,
    };
    ExploreData {
        title: format!("Latent space explorer test ({kind:?})"),
        notes: vec!["synthetic data of the lasesom-viz tests".into()],
        shape_kind: kind,
        axes: [
            "PC 1 of the 4-D codes (62 %)".into(),
            "PC 2 of the 4-D codes (21 %)".into(),
        ],
        class_names: vec![
            "Line".into(),
            "Arch".into(),
            "S Pos.".into(),
            "Helix </b>".into(),
        ],
        points,
        plans,
        semantic,
        trace: Some(trace),
    }
}

#[test]
fn explore_page_works_in_headless_chromium() {
    let dir = tempfile::tempdir().unwrap();
    for kind in [ShapeKind::Markers, ShapeKind::Cloud] {
        let page = dir.path().join(format!("REPORT-{kind:?}.html"));
        let info = explore_page(&page, &data(kind)).unwrap();
        assert!(info.bytes < 5_000_000, "page of {} bytes", info.bytes);
        let shot = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("explore-{kind:?}.png"));
        let Some(v) = browser_check(&page, &shot) else {
            return;
        };
        assert_eq!(
            v["console_errors"].as_array().map(Vec::len),
            Some(0),
            "{v:#}"
        );
        assert_eq!(v["points"], 400);
        assert!(
            v["hover"]["text"]
                .as_str()
                .unwrap()
                .contains("sample 3997 "),
            "{v:#}"
        );
        assert_eq!(v["plan"]["paths"], 3);
        assert!(shot.is_file());
        eprintln!("{kind:?}: screenshot {}", shot.display());
    }
}

#[test]
fn explore_page_bad_input_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("r.html");
    let invalid = |d: &ExploreData| match explore_page(&p, d) {
        Err(VizError::InvalidInput { reason, .. }) => reason,
        other => panic!("expected InvalidInput, got {other:?}"),
    };
    let mut d = data(ShapeKind::Markers);
    d.points[3].label = 9;
    assert!(invalid(&d).contains("class names"));
    let mut d = data(ShapeKind::Markers);
    d.points[1].shape[2][0] = f64::NAN;
    assert!(invalid(&d).contains("not finite"));
    let mut d = data(ShapeKind::Markers);
    d.plans[0].to = 400;
    assert!(invalid(&d).contains("400 points"));
    let mut d = data(ShapeKind::Markers);
    d.semantic[1].raw = 7;
    assert!(invalid(&d).contains("raw index"));
    let mut d = data(ShapeKind::Markers);
    d.trace.as_mut().unwrap().episode.pop();
    assert!(invalid(&d).contains("episode ids"));
    let mut d = data(ShapeKind::Markers);
    d.points.clear();
    assert!(invalid(&d).contains("no points"));
    assert!(!p.exists(), "nothing written for bad input");
    let d = data(ShapeKind::Markers);
    assert!(matches!(
        explore_page(dir.path().join("r.png"), &d),
        Err(VizError::BadPath { .. })
    ));
    assert!(matches!(
        explore_page(dir.path().join("missing/r.html"), &d),
        Err(VizError::BadPath { .. })
    ));
}
