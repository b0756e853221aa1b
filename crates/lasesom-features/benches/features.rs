//! Benchmarks on the anchors' workloads (`scripts/peers/bench_{fps,chamfer,fourier}.py`,
//! copied from `../shared/anchors`: groups 1, 2, 8).
//!
//! Prints one JSON line per case: bench, case, method, median_s, min_s, runs, plus
//! a check of the result. Inputs: the fixtures in tests/fixtures/anchors and, when
//! present, the numpy-generated clouds of `benches/make_bench_data.py` in
//! `$LASESOM_BENCH_DATA` (default `target/bench-data` in the repository;
//! `scripts/bench-vs-peers` writes them); otherwise a seeded ChaCha8 uniform cloud of
//! the same size is used and the line says so. Only our own timings are printed; the
//! ratios to the Python peers come from `scripts/bench-vs-peers`, same window.
//!
//! Run: `cargo bench -p lasesom-features` (optional filter argument: fps, chamfer,
//! fourier; `--quick`: fewer timed runs and no 100k FPS case).

use lasesom_core::{Point, Shape};
use lasesom_features::*;
use rand::{Rng, SeedableRng};
use std::time::Instant;

const FIX: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../tests/fixtures/anchors");

fn read_npy(path: &str) -> Option<(Vec<u64>, Vec<f64>)> {
    let f = std::fs::File::open(path).ok()?;
    let npy = npyz::NpyFile::new(std::io::BufReader::new(f)).ok()?;
    let shape = npy.shape().to_vec();
    Some((shape, npy.into_vec::<f64>().ok()?))
}

fn read_npz(file: &str, name: &str) -> Vec<f64> {
    let mut z = npyz::npz::NpzArchive::open(file).unwrap();
    z.by_name(name).unwrap().unwrap().into_vec::<f64>().unwrap()
}

fn pts(v: &[f64]) -> Vec<Point> {
    v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
}

fn data_dir() -> String {
    std::env::var("LASESOM_BENCH_DATA")
        .unwrap_or_else(|_| concat!(env!("CARGO_MANIFEST_DIR"), "/../../target/bench-data").into())
}

fn seeded_cloud(n: usize, seed: u64) -> Shape {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            [
                rng.random::<f64>(),
                rng.random::<f64>(),
                rng.random::<f64>(),
            ]
        })
        .collect()
}

/// Loads `name` from the bench data folder or falls back to a seeded cloud.
fn cloud_or_seeded(name: &str, n: usize, seed: u64) -> (Shape, &'static str) {
    match read_npy(&format!("{}/{name}", data_dir())) {
        Some((_, v)) => (pts(&v), "numpy default_rng (same input as the anchor)"),
        None => (
            seeded_cloud(n, seed),
            "seeded ChaCha8 uniform cloud (numpy data not found)",
        ),
    }
}

struct Stats {
    median: f64,
    min: f64,
    runs: usize,
}

/// `--quick` on the command line (fewer timed runs, no 100k FPS case).
fn quick() -> bool {
    std::env::args().any(|a| a == "--quick")
}

fn bench<T>(runs: usize, mut f: impl FnMut() -> T) -> (Stats, T) {
    let runs = if quick() {
        runs.div_ceil(4).max(3)
    } else {
        runs
    };
    let mut out = f(); // warm-up
    let mut ts = Vec::with_capacity(runs);
    for _ in 0..runs {
        let t = Instant::now();
        out = f();
        ts.push(t.elapsed().as_secs_f64());
    }
    ts.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let median = if runs % 2 == 1 {
        ts[runs / 2]
    } else {
        0.5 * (ts[runs / 2 - 1] + ts[runs / 2])
    };
    (
        Stats {
            median,
            min: ts[0],
            runs,
        },
        out,
    )
}

/// Whether a row runs: `FEATURES_METHOD` (a substring of the method label) selects rows.
fn row_on(method: &str) -> bool {
    std::env::var("FEATURES_METHOD").map_or(true, |f| method.contains(f.as_str()))
}

fn emit(bench: &str, case: &str, method: &str, s: &Stats, extra: &str) {
    let load = std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|l| l.split_whitespace().next().map(str::to_string))
        .unwrap_or_else(|| "null".into());
    println!(
        "{{\"bench\": \"{bench}\", \"case\": \"{case}\", \"method\": \"{method}\", \"median_s\": {:.6e}, \"min_s\": {:.6e}, \"runs\": {}, \"threads\": {}, \"loadavg_1m\": {load}{}{extra}}}",
        s.median,
        s.min,
        s.runs,
        rayon::current_num_threads(),
        if extra.is_empty() { "" } else { ", " }
    );
}

fn fps_benches() {
    let (_, v) = read_npy(&format!("{FIX}/fps_cloud.npy")).expect("fixture fps_cloud.npy");
    let cloud = pts(&v);
    let ref32: Vec<usize> = {
        let f = std::fs::File::open(format!("{FIX}/fps_ref_indices.npy")).unwrap();
        npyz::NpyFile::new(std::io::BufReader::new(f))
            .unwrap()
            .into_vec::<i64>()
            .unwrap()
            .into_iter()
            .map(|x| x as usize)
            .collect()
    };
    let (s, idx) = bench(21, || {
        farthest_point_sampling::<f32>(&cloud, 512, 0).unwrap()
    });
    emit(
        "fps",
        "20000->512",
        "lasesom kd-tree FPS f32 (build+sample)",
        &s,
        &format!("\"same_as_fixture\": {}", idx == ref32),
    );
    let (s, _) = bench(21, || {
        farthest_point_sampling::<f64>(&cloud, 512, 0).unwrap()
    });
    emit(
        "fps",
        "20000->512",
        "lasesom kd-tree FPS f64 (build+sample)",
        &s,
        "",
    );
    let (s, idx) = bench(5, || {
        farthest_point_sampling_naive::<f32>(&cloud, 512, 0).unwrap()
    });
    emit(
        "fps",
        "20000->512",
        "lasesom naive O(N*k) f32",
        &s,
        &format!("\"same_as_fixture\": {}", idx == ref32),
    );

    if quick() {
        return;
    }
    let (cloud, src) = cloud_or_seeded("fps_cloud_100k.npy", 100_000, 0);
    let (s, idx) = bench(11, || {
        farthest_point_sampling::<f32>(&cloud, 2048, 0).unwrap()
    });
    let (_, naive) = bench(1, || {
        farthest_point_sampling_naive::<f32>(&cloud, 2048, 0).unwrap()
    });
    emit(
        "fps",
        "100000->2048",
        "lasesom kd-tree FPS f32 (build+sample)",
        &s,
        &format!("\"same_as_naive\": {}, \"input\": \"{src}\"", idx == naive),
    );
    let (s, _) = bench(11, || {
        farthest_point_sampling::<f64>(&cloud, 2048, 0).unwrap()
    });
    emit(
        "fps",
        "100000->2048",
        "lasesom kd-tree FPS f64 (build+sample)",
        &s,
        &format!("\"input\": \"{src}\""),
    );
}

fn chamfer_benches() {
    let dir = data_dir();
    let (a, b, src): (Vec<Shape>, Vec<Shape>, &str) = match (
        read_npy(&format!("{dir}/chamfer_batch_a.npy")),
        read_npy(&format!("{dir}/chamfer_batch_b.npy")),
    ) {
        (Some((_, a)), Some((_, b))) => (
            a.chunks_exact(512 * 3).map(pts).collect(),
            b.chunks_exact(512 * 3).map(pts).collect(),
            "numpy default_rng(0) float32 values",
        ),
        _ => (
            (0..32).map(|i| seeded_cloud(512, i)).collect(),
            (0..32).map(|i| seeded_cloud(512, 100 + i)).collect(),
            "seeded ChaCha8 uniform clouds",
        ),
    };
    let cal = lasesom_features::chamfer::auto_calibration();
    let auto_picks = if cal.prefers_brute(512, 512) {
        "brute force"
    } else {
        "kd-tree"
    };
    for (method, name) in [
        (ChamferMethod::Auto, "lasesom chamfer_batch f64 (auto)"),
        (
            ChamferMethod::BruteForce,
            "lasesom chamfer_batch brute force f64",
        ),
        (ChamferMethod::KdTree, "lasesom chamfer_batch kd-tree f64"),
    ] {
        let opts = ChamferOptions {
            method,
            reduction: Reduction::Sum,
        };
        let (s, r) = bench(21, || chamfer_batch(&a, &b, opts).unwrap());
        let total: f64 = r.iter().map(|x| x.value).sum();
        emit(
            "chamfer",
            "batch32 x 512v512",
            name,
            &s,
            &format!(
                "\"sum_over_batch\": {total:.17e}, \"auto_picks\": \"{auto_picks}\", \"simd\": \"{}\", \"brute_ns_per_pair\": {:.4}, \"kd_ns_per_point_log\": {:.3}, \"input\": \"{src}\"",
                cal.level, cal.brute_ns_per_pair, cal.kd_ns_per_point_log
            ),
        );
    }
    let (a, src) = cloud_or_seeded("chamfer_100k_a.npy", 100_000, 1);
    let (b, _) = cloud_or_seeded("chamfer_100k_b.npy", 100_000, 2);
    let (s, r) = bench(7, || chamfer(&a, &b, ChamferOptions::default()).unwrap());
    emit(
        "chamfer",
        "1 x 100kv100k f64",
        "lasesom chamfer kd-trees (build both + query both, auto)",
        &s,
        &format!("\"value\": {:.6}, \"input\": \"{src}\"", r.value),
    );
}

fn fourier_benches() {
    let data = read_npz(&format!("{FIX}/fourier_fixture.npz"), "curves");
    let curves: Vec<Shape> = data.chunks_exact(24).map(pts).collect();
    assert_eq!(curves.len(), 8248);
    for (param, name) in [
        (
            Parametrisation::Uniform,
            "uniform t, one pinv per N, all shapes (closed, anchor convention)",
        ),
        (
            Parametrisation::ChordLength,
            "chord-length t per curve, Gram-Cholesky per curve (closed, anchor convention)",
        ),
    ] {
        if !row_on(name) {
            continue;
        }
        let (s, b) = bench(11, || {
            (1..=10)
                .map(|n| FourierConfig::closed(n, param).fit_batch(&curves).unwrap())
                .collect::<Vec<_>>()
        });
        emit(
            "fourier",
            "8,248 curves x 8 pts x 3D, N=1..10 (all)",
            name,
            &s,
            &format!("\"n_features_N10\": {}", b[9].coeffs.cols),
        );
    }
    for (param, name) in [
        (
            Parametrisation::Uniform,
            "uniform t, forth-and-back (default scheme for bars)",
        ),
        (
            Parametrisation::ChordLength,
            "chord-length t, forth-and-back (default scheme for bars)",
        ),
    ] {
        if !row_on(name) {
            continue;
        }
        let (s, _) = bench(11, || {
            (1..=10)
                .map(|n| {
                    FourierConfig {
                        harmonics: n,
                        param,
                        periodic: Periodisation::ForthAndBack,
                        ridge: 0.0,
                    }
                    .fit_batch(&curves)
                    .unwrap()
                })
                .collect::<Vec<_>>()
        });
        emit(
            "fourier",
            "8,248 curves x 8 pts x 3D, N=1..10 (all)",
            name,
            &s,
            "",
        );
    }
}

/// `fps-probe`: build and sample phases of the 20k → 512 case separately, per leaf
/// size (`FPS_LEAVES`, comma-separated; default 16…256), min and median of
/// `FPS_REPS` (default 31) runs each; min is the robust figure on a shared box.
fn fps_probe() {
    let (_, v) = read_npy(&format!("{FIX}/fps_cloud.npy")).expect("fixture fps_cloud.npy");
    let cloud = pts(&v);
    let reps: usize = std::env::var("FPS_REPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(31);
    let leaves: Vec<usize> = std::env::var("FPS_LEAVES")
        .unwrap_or_else(|_| "16,32,48,64,96,128,256".into())
        .split(',')
        .filter_map(|s| s.trim().parse().ok())
        .collect();
    fn phases<T: FpsFloat>(cloud: &[Point], leaf: usize, reps: usize, name: &str) {
        let want = farthest_point_sampling_naive::<T>(cloud, 512, 0).unwrap();
        let time = |f: &mut dyn FnMut()| {
            let mut ts: Vec<f64> = (0..reps)
                .map(|_| {
                    let t = Instant::now();
                    f();
                    t.elapsed().as_secs_f64()
                })
                .collect();
            ts.sort_by(f64::total_cmp);
            (ts[0], ts[reps / 2])
        };
        let (bmin, bmed) = time(&mut || {
            std::hint::black_box(FpsTree::<T>::with_leaf_size(cloud, leaf).unwrap());
        });
        let tree = FpsTree::<T>::with_leaf_size(cloud, leaf).unwrap();
        let mut same = true;
        let (smin, smed) = time(&mut || {
            same &= tree.sample(512, 0).unwrap() == want;
        });
        println!(
            "{{\"bench\": \"fps-probe\", \"type\": \"{name}\", \"leaf\": {leaf}, \"build_min_ms\": {:.3}, \"build_med_ms\": {:.3}, \"sample_min_ms\": {:.3}, \"sample_med_ms\": {:.3}, \"same_as_naive\": {same}, \"loadavg_1m\": {}}}",
            bmin * 1e3,
            bmed * 1e3,
            smin * 1e3,
            smed * 1e3,
            std::fs::read_to_string("/proc/loadavg").unwrap_or_default().split_whitespace().next().unwrap_or("?")
        );
    }
    for &leaf in &leaves {
        phases::<f32>(&cloud, leaf, reps, "f32");
        phases::<f64>(&cloud, leaf, reps, "f64");
    }
}

fn main() {
    if std::env::args().any(|a| a == "fps-probe") {
        fps_probe();
        return;
    }
    let filter: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with("--"))
        .collect();
    let on = |name: &str| filter.is_empty() || filter.iter().any(|f| name.contains(f.as_str()));
    if on("fps") {
        fps_benches();
    }
    if on("chamfer") {
        chamfer_benches();
    }
    if on("fourier") {
        fourier_benches();
    }
}
