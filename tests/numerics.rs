//! Numerical safety on trained models: over many random endpoint pairs the
//! geodesic optimiser never increases the energy and never produces NaN/∞, and
//! on PCA's affine decoder it returns the analytic geodesic (the line, of
//! length ‖g(b) − g(a)‖); the
//! trainer stops with a clear message (epoch, batch) when training diverges and
//! leaves no checkpoint behind.
//!
//! Pairs are drawn (seeded) among the codes of the training data. Counts: PCA and
//! marker AE 1,000 pairs each, PointNet AE 100 pairs in the default run and 1,000
//! in the ignored `pointnet_geodesics_1000_pairs` (run it with `--ignored`).

use std::path::{Path, PathBuf};
use std::process::Command;

use lasesom_core::{Decoder, Encoder, Mat};
use lasesom_geometry::{solve_geodesics, GeodesicConfig, GeodesicProblem, Init};
use lasesom_models::LatentModel;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn train(args: &[&str], data: &Path, out: &Path) {
    let o = Command::new(env!("CARGO_BIN_EXE_lasesom-train"))
        .arg("--data")
        .arg(data)
        .args(args)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

/// splitmix64.
fn next(s: &mut u64) -> u64 {
    *s = s.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *s;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// What the sweep saw.
#[derive(Debug)]
struct Sweep {
    pairs: usize,
    iterations: usize,
    /// Largest `E_{it+1} − E_it` over all pairs and iterations (≤ 0 is safe).
    max_increase: f64,
    /// Pairs whose geodesic is shorter than the straight line (manifold length).
    shorter_than_line: usize,
    /// Largest `(L_line − ‖g(b) − g(a)‖) / ‖g(b) − g(a)‖` over all pairs: the
    /// straight line's manifold length against the distance of the decoded
    /// endpoints (≥ 0 for any decoder; 0 for an affine one).
    max_line_over_chord: f64,
    /// Smallest of the same.
    min_line_over_chord: f64,
    /// Largest `|L_geodesic − L_line| / L_line`.
    max_geodesic_vs_line: f64,
}

/// Solves `n` geodesics between random pairs of rows of `codes` and checks every
/// energy history.
fn sweep(model: &LatentModel, codes: &Mat, n: usize, seed: u64) -> Sweep {
    let mut s = seed;
    let mut problems = Vec::with_capacity(n);
    while problems.len() < n {
        let a = (next(&mut s) % codes.rows as u64) as usize;
        let b = (next(&mut s) % codes.rows as u64) as usize;
        if a == b || codes.row(a) == codes.row(b) {
            continue;
        }
        problems.push(GeodesicProblem {
            start: codes.row(a).to_vec(),
            end: codes.row(b).to_vec(),
            init: Init::Linear,
        });
    }
    let cfg = GeodesicConfig {
        n_interior: 15,
        ..GeodesicConfig::default()
    };
    let sols = solve_geodesics(model, &problems, &cfg);
    let mut out = Sweep {
        pairs: n,
        iterations: 0,
        max_increase: f64::NEG_INFINITY,
        shorter_than_line: 0,
        max_line_over_chord: f64::NEG_INFINITY,
        min_line_over_chord: f64::INFINITY,
        max_geodesic_vs_line: 0.0,
    };
    for (i, r) in sols.into_iter().enumerate() {
        let g = r.unwrap_or_else(|e| panic!("pair {i}: {e}"));
        let h = &g.energy_history;
        assert!(!h.is_empty());
        assert!(
            h.iter().all(|e| e.is_finite() && *e >= 0.0),
            "pair {i}: non-finite energy in {h:?}"
        );
        for w in h.windows(2) {
            out.max_increase = out.max_increase.max(w[1] - w[0]);
            assert!(
                w[1] <= w[0],
                "pair {i}: energy increased from {} to {}",
                w[0],
                w[1]
            );
        }
        assert!(g.path.data.iter().all(|v| v.is_finite()), "pair {i}: path");
        assert!(
            model.decode(&g.path).data.iter().all(|v| v.is_finite()),
            "pair {i}: decoded path"
        );
        assert!(g.length.is_finite() && g.energy.is_finite());
        assert!(g.energy <= g.energy_line, "pair {i}: worse than the line");
        assert!(g.length_history.iter().all(|l| l.is_finite()));
        out.iterations += g.iterations;
        let ends = model.decode(&Mat::from_rows(&[
            problems[i].start.clone(),
            problems[i].end.clone(),
        ]));
        let chord: f64 = (ends.row(0).iter().zip(ends.row(1)))
            .map(|(a, b)| (a - b) * (a - b))
            .sum::<f64>()
            .sqrt();
        let rel = (g.length_line - chord) / chord;
        out.max_line_over_chord = out.max_line_over_chord.max(rel);
        out.min_line_over_chord = out.min_line_over_chord.min(rel);
        out.max_geodesic_vs_line = out
            .max_geodesic_vs_line
            .max((g.length - g.length_line).abs() / g.length_line);
        if g.length <= g.length_line {
            out.shorter_than_line += 1;
        }
    }
    out
}

fn codes_of(model: &LatentModel, data: &Path) -> Mat {
    let ds = lasesom_data::Dataset::load(data).unwrap();
    model.encode(&ds.shapes).unwrap()
}

#[test]
fn pca_geodesics_1000_pairs() {
    let t = tempfile::tempdir().unwrap();
    let data = repo().join("datasets/bar");
    let out = t.path().join("pca");
    train(&["--model=pca", "--latent=5"], &data, &out);
    let m = LatentModel::load(&out).unwrap();
    let s = sweep(&m, &codes_of(&m, &data), 1000, 1);
    eprintln!("PCA: {s:?}");
    // an affine decoder g(z) = Wz + c: the straight line is the geodesic and its
    // length is ‖W(b − a)‖ = ‖g(b) − g(a)‖ (analytic). The measured manifold
    // length must equal it and the solver must leave the line where it is; the
    // tolerance 1e-9 is far above the rounding of a 16-point sum
    assert!(
        s.max_line_over_chord.abs() < 1e-9 && s.min_line_over_chord.abs() < 1e-9,
        "line length vs ‖g(b) − g(a)‖: {s:?}"
    );
    assert!(
        s.max_geodesic_vs_line < 1e-9,
        "the geodesic left the line: {s:?}"
    );
}

#[test]
fn marker_ae_geodesics_1000_pairs() {
    let t = tempfile::tempdir().unwrap();
    let data = repo().join("datasets/bar");
    let out = t.path().join("mae");
    train(
        &[
            "--model=marker-ae",
            "--features=markers",
            "--epochs=15",
            "--batch=64",
            "--seed=2",
        ],
        &data,
        &out,
    );
    let m = LatentModel::load(&out).unwrap();
    let s = sweep(&m, &codes_of(&m, &data), 1000, 2);
    eprintln!("marker AE: {s:?}");
    assert_optimiser_worked(&s);
}

/// On a curved decoder the optimiser must actually work: more than one iteration
/// per pair on average, and more than 90 % of the geodesics shorter than the line.
fn assert_optimiser_worked(s: &Sweep) {
    // a curve is never shorter than the distance between its decoded ends
    assert!(s.min_line_over_chord > -1e-9, "{s:?}");
    assert!(
        s.iterations > s.pairs,
        "the optimiser must actually work: {s:?}"
    );
    assert!(s.shorter_than_line * 10 > s.pairs * 9, "{s:?}");
}

fn pointnet() -> (tempfile::TempDir, LatentModel, Mat) {
    let t = tempfile::tempdir().unwrap();
    let data = repo().join("datasets/sheet");
    let out = t.path().join("pn");
    train(
        &["--model=pointnet-ae", "--epochs=2", "--seed=3"],
        &data,
        &out,
    );
    let m = LatentModel::load(&out).unwrap();
    let codes = codes_of(&m, &data);
    (t, m, codes)
}

#[test]
fn pointnet_geodesics_100_pairs() {
    let (_t, m, codes) = pointnet();
    let s = sweep(&m, &codes, 100, 3);
    eprintln!("PointNet AE: {s:?}");
    assert_optimiser_worked(&s);
}

/// About 3 minutes on 2 busy cores (173 s measured): part of the suite, so CI
/// runs it too.
#[test]
fn pointnet_geodesics_1000_pairs() {
    let (_t, m, codes) = pointnet();
    let s = sweep(&m, &codes, 1000, 4);
    eprintln!("PointNet AE: {s:?}");
    assert_optimiser_worked(&s);
}

/// A learning rate that overflows the weights: the loss becomes NaN in the first
/// batch (or the weights stop being finite while sigmoids keep the loss finite).
/// Either way: exit 1, a message naming the epoch, no checkpoint folder.
#[test]
fn divergence_stops_training_with_a_clear_message() {
    let t = tempfile::tempdir().unwrap();
    let data = repo().join("datasets/bar");
    for (lr, needles) in [
        (
            "1e30",
            &[
                "training diverged",
                "the loss is NaN at epoch 1, batch ",
                "--lr",
            ][..],
        ),
        (
            "1e10",
            &[
                "training diverged",
                "weights are not finite after epoch 1",
                "--lr",
            ][..],
        ),
    ] {
        let out = t.path().join(format!("div_{lr}"));
        let o = Command::new(env!("CARGO_BIN_EXE_lasesom-train"))
            .arg("--data")
            .arg(&data)
            .args([
                "--model=marker-ae",
                "--features=markers",
                "--epochs=3",
                "--lr",
                lr,
                "--out",
            ])
            .arg(&out)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{stderr}");
        assert!(!stderr.contains("panicked at"), "{stderr}");
        for n in needles {
            assert!(
                stderr.contains(n),
                "--lr {lr}: stderr should mention {n:?}:\n{stderr}"
            );
        }
        assert!(
            !out.exists(),
            "--lr {lr}: a diverged run must not leave a checkpoint folder"
        );
    }
}
