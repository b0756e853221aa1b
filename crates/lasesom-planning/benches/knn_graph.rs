//! Group-6 workloads of the Python anchors (`shared/anchors/bench_knn_graph.py`):
//! kNN graph build (k = 12, symmetrised), Dijkstra source 0 → target n−1, and
//! kNN-classifier 5-fold cross-validation. One JSON line per measurement.
//!
//! Inputs: `np.random.default_rng(0).random((n, d))` written once as
//! `$LASESOM_BENCH_DATA/uniform_{n}x{d}.npy` (default `target/bench-data` in the
//! repository; `scripts/bench-vs-peers` writes them); when a file is missing the bench
//! uses seeded ChaCha uniform [0,1) data of the same distribution instead and says so
//! in the `input` field.
//!
//! Only our own timings are printed: the ratios to sklearn / scipy are computed by
//! `scripts/bench-vs-peers` from peer lines measured in the same window.
//!
//! Usage: `cargo bench -p lasesom-planning --bench knn_graph [-- small|1m|64d|cv|all]`
//! (`dijkstra-probe`: the all-targets Dijkstra of the `PROBE_N`-node graph alone, and
//! with `DUMP_DIR` its CSR for scipy; `probe` / `probe64`: phase timings of one 100k×4 (1M×4 with `PROBE_N=1000000`) /
//! 20k×64 build (`PROBE_N` rows), `PROBE_REPS` times,
//! and raw gemm throughput). Every line also gives `cpu_s_median` (process user+system time of all
//! threads), which is the robust figure when the box is shared.

use std::time::Instant;

use lasesom_core::Mat;
use lasesom_kernels::gemm::{gemm, View};
use lasesom_planning::{cross_validate, EdgeKind, GraphConfig, KnnGraph, KnnIndex};
use rand::{Rng, SeedableRng};

fn median_min(mut v: Vec<f64>) -> (f64, f64) {
    v.sort_by(f64::total_cmp);
    (v[v.len() / 2], v[0])
}

thread_local! {
    static CPU: std::cell::Cell<f64> = const { std::cell::Cell::new(0.0) };
}

/// Median wall time, min wall time, all wall times, last output; the median process
/// CPU time (user + system, all threads; 10 ms resolution) goes to `CPU`.
fn bench<T>(warmup: usize, runs: usize, mut f: impl FnMut() -> T) -> (f64, f64, Vec<f64>, T) {
    for _ in 0..warmup {
        drop(f());
    }
    let mut times = Vec::new();
    let mut cpus = Vec::new();
    let mut last = None;
    for _ in 0..runs {
        let (t, c) = (Instant::now(), cpu_s());
        let out = f();
        times.push(t.elapsed().as_secs_f64());
        cpus.push(cpu_s() - c);
        last = Some(out);
    }
    CPU.with(|x| x.set(median_min(cpus).0));
    let (med, min) = median_min(times.clone());
    (med, min, times, last.expect("runs >= 1"))
}

fn loadavg() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().next().unwrap_or("?").to_string())
        .unwrap_or_default()
}

fn emit(case: &str, method: &str, med: f64, min: f64, times: &[f64], extra: &str) {
    println!(
        "{{\"bench\": \"knn_graph\", \"case\": \"{case}\", \"method\": \"{method}\", \"median_s\": {med:.6}, \"min_s\": {min:.6}, \
         \"cpu_s_median\": {:.3}, \"runs\": {}, \"all_s\": {:?}, \"threads\": {}, \"loadavg_1m\": {}{extra}}}",
        CPU.with(|x| x.get()),
        times.len(),
        times.iter().map(|t| (t * 1e6).round() / 1e6).collect::<Vec<_>>(),
        rayon::current_num_threads(),
        loadavg()
    );
}

/// `$LASESOM_BENCH_DATA`, or `target/bench-data` in the repository.
fn data_dir() -> String {
    std::env::var("LASESOM_BENCH_DATA")
        .unwrap_or_else(|_| concat!(env!("CARGO_MANIFEST_DIR"), "/../../target/bench-data").into())
}

fn load_uniform(n: usize, d: usize) -> (Mat, String) {
    let dir = data_dir();
    let path = format!("{dir}/uniform_{n}x{d}.npy");
    if let Ok(bytes) = std::fs::read(&path) {
        let arr = npyz::NpyFile::new(&bytes[..]).expect("npy header");
        let shape = arr.shape().to_vec();
        let data: Vec<f64> = arr.into_vec().expect("float64 data");
        assert_eq!(shape, vec![n as u64, d as u64], "{path}");
        return (
            Mat::new(n, d, data).unwrap(),
            format!("numpy default_rng(0) from {path}"),
        );
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let data = (0..n * d).map(|_| rng.random::<f64>()).collect();
    (
        Mat::new(n, d, data).unwrap(),
        "seeded ChaCha8 uniform [0,1) (numpy file missing)".into(),
    )
}

fn graph_case(n: usize, d: usize, runs: usize) {
    let (x, input) = load_uniform(n, d);
    let case = format!("n={n} d={d} k=12");
    let cfg = GraphConfig {
        k: 12,
        edge_kind: EdgeKind::Euclidean,
        segment_samples: 8,
    };
    let warm = usize::from(n * d < 6_400_000);
    let (med, min, times, g) = bench(warm, runs, || KnnGraph::build(&x, &cfg, None).unwrap());
    emit(
        &case,
        "kNN graph build + symmetrise (KnnGraph::build)",
        med,
        min,
        &times,
        &format!(", \"nnz_sym\": {}, \"input\": \"{input}\"", g.targets.len()),
    );
    let (med, min, times, nb) = bench(warm, runs, || {
        KnnIndex::new(&x).unwrap().query_self(12).unwrap()
    });
    emit(
        &case,
        "kNN only (KnnIndex::new + query_self), vs sklearn kneighbors_graph",
        med,
        min,
        &times,
        "",
    );
    let (med, min, times, _) = bench(1, 5, || {
        KnnGraph::from_neighbors(&x, &nb, &cfg, None).unwrap()
    });
    emit(
        &case,
        "symmetrise only (from_neighbors), vs G.maximum(G.T).tocsr()",
        med,
        min,
        &times,
        "",
    );
    let (med, min, times, p) = bench(1, 5, || g.shortest_path(0, n - 1).unwrap());
    emit(
        &case,
        "Dijkstra 0 -> n-1, early exit + path",
        med,
        min,
        &times,
        &format!(
            ", \"dist_to_target\": {}, \"hops\": {}, \"settled\": {}",
            p.cost,
            p.nodes.len() - 1,
            p.settled
        ),
    );
    let (med, min, times, t) = bench(1, 5, || g.shortest_path_tree(0).unwrap());
    emit(
        &case,
        "Dijkstra single source, all targets (scipy-equivalent work)",
        med,
        min,
        &times,
        &format!(
            ", \"dist_to_target\": {}, \"reachable\": {}",
            t.dist[n - 1],
            t.dist.iter().filter(|v| v.is_finite()).count()
        ),
    );
    let (med, min, times, p) = bench(1, 5, || g.astar_euclidean(&x, 0, n - 1).unwrap());
    emit(
        &case,
        "A* 0 -> n-1, Euclidean heuristic",
        med,
        min,
        &times,
        &format!(
            ", \"dist_to_target\": {}, \"hops\": {}, \"settled\": {}",
            p.cost,
            p.nodes.len() - 1,
            p.settled
        ),
    );
}

fn cv_case() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../tests/fixtures/anchors/knn_cv_fixture.npz"
    );
    let mut npz = npyz::npz::NpzArchive::open(path).expect("fixture");
    let xa = npz.by_name("X").unwrap().unwrap();
    let shape = xa.shape().to_vec();
    let x = Mat::new(
        shape[0] as usize,
        shape[1] as usize,
        xa.into_vec::<f64>().unwrap(),
    )
    .unwrap();
    let y: Vec<usize> = npz
        .by_name("y")
        .unwrap()
        .unwrap()
        .into_vec::<i64>()
        .unwrap()
        .into_iter()
        .map(|v| v as usize)
        .collect();
    let folds = lasesom_planning::stratified_folds(&y, 5, false, 0).unwrap();
    let (med, min, times, rep) = bench(1, 21, || cross_validate(&x, &y, &folds, &[12]).unwrap());
    emit(
        "8,248 x 4, 7 blobs (std 2), k=12, 5-fold",
        "cross_validate k=12 (folds = StratifiedKFold(5))",
        med,
        min,
        &times,
        &format!(
            ", \"fold_scores\": {:?}, \"mean_accuracy\": {}",
            rep.fold_scores[0], rep.mean[0]
        ),
    );
    let (med, min, times, _) = bench(1, 21, || {
        let f = lasesom_planning::stratified_folds(&y, 5, false, 0).unwrap();
        cross_validate(&x, &y, &f, &[12]).unwrap()
    });
    emit(
        "8,248 x 4, 7 blobs (std 2), k=12, 5-fold",
        "stratified_folds + cross_validate k=12",
        med,
        min,
        &times,
        "",
    );
    let ks: Vec<usize> = (1..=30).collect();
    let (med, min, times, rep) = bench(1, 11, || cross_validate(&x, &y, &folds, &ks).unwrap());
    emit(
        "8,248 x 4, 7 blobs (std 2), k=1..30, 5-fold",
        "cross_validate k=1..30 (one kNN query per fold)",
        med,
        min,
        &times,
        &format!(
            ", \"best_k\": {}, \"best_accuracy\": {}",
            rep.best_k, rep.best_accuracy
        ),
    );
}

fn cpu_s() -> f64 {
    let s = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let f: Vec<&str> = s
        .rsplit(')')
        .next()
        .unwrap_or("")
        .split_whitespace()
        .collect();
    let t = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    (t(11) + t(12)) / 100.0
}

fn probe_gemm() {
    let (n, d) = (20_000usize, 64usize);
    let a: Vec<f32> = (0..n * d)
        .map(|i| ((i * 7919) % 1000) as f32 / 1000.0)
        .collect();
    let mut dots = vec![0.0f32; 256 * 1024];
    let (c0, t0) = (cpu_s(), Instant::now());
    for q0 in (0..n).step_by(256) {
        for p0 in (0..n).step_by(1024) {
            let bp = 1024.min(n - p0);
            let bq = 256.min(n - q0);
            gemm(
                View::row_major(&a[q0 * d..], bq, d),
                View::transposed(&a[p0 * d..], bp, d),
                0.0,
                &mut dots[..bq * bp],
            );
        }
    }
    println!(
        "gemm only 20k x 20k x 64 (1 thread): {:.3}s cpu {:.2} ({:.1} GFLOP/s)",
        t0.elapsed().as_secs_f64(),
        cpu_s() - c0,
        2.0 * (n * n * d) as f64 / t0.elapsed().as_secs_f64() / 1e9
    );
}

/// A `usize` from the environment variable `name`, or `default`.
fn env_usize(name: &str, default: usize) -> usize {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn probe() {
    let probe64 = std::env::args().any(|a| a == "probe64");
    if probe64 {
        probe_gemm();
    }
    let (x, _) = if probe64 {
        // PROBE_N rows of the 100k × 64 workload (default 20,000)
        let m = env_usize("PROBE_N", 20_000);
        let (x, s) = load_uniform(100_000, 64);
        (Mat::new(m, 64, x.data[..m * 64].to_vec()).unwrap(), s)
    } else if env_usize("PROBE_N", 100_000) == 1_000_000 {
        load_uniform(1_000_000, 4)
    } else {
        load_uniform(100_000, 4)
    };
    let reps = env_usize("PROBE_REPS", 2);
    for _ in 0..reps {
        let (c0, t0) = (cpu_s(), Instant::now());
        let idx = KnnIndex::new(&x).unwrap();
        let (c1, t1) = (cpu_s(), Instant::now());
        let nb = idx.query_self(12).unwrap();
        let (c2, t2) = (cpu_s(), Instant::now());
        let g = KnnGraph::from_neighbors(&x, &nb, &GraphConfig::default(), None).unwrap();
        let (c3, t3) = (cpu_s(), Instant::now());
        println!(
            "build {:.3}s cpu {:.2} | query {:.3}s cpu {:.2} | sym {:.3}s cpu {:.2} nnz {}",
            (t1 - t0).as_secs_f64(),
            c1 - c0,
            (t2 - t1).as_secs_f64(),
            c2 - c1,
            (t3 - t2).as_secs_f64(),
            c3 - c2,
            g.targets.len()
        );
    }
}

/// `dijkstra-probe`: the single-source all-targets Dijkstra of the `PROBE_N`-node
/// (100,000 or 1,000,000) × 4 graph, `PROBE_REPS` timed runs (min and median, plus a
/// checksum of the distances and predecessors). With `DUMP_DIR` set, the CSR arrays
/// are written there first as raw little-endian `offsets.i64`, `targets.i32`,
/// `weights.f64`, so scipy can time its `dijkstra` on the very same graph.
fn dijkstra_probe() {
    let n = env_usize("PROBE_N", 1_000_000);
    let (x, _) = load_uniform(n, 4);
    let t0 = Instant::now();
    let g = KnnGraph::build(&x, &GraphConfig::default(), None).unwrap();
    eprintln!(
        "graph build {:.2}s nnz {}",
        t0.elapsed().as_secs_f64(),
        g.targets.len()
    );
    if let Ok(dir) = std::env::var("DUMP_DIR") {
        let bytes = |v: Vec<u8>, name: &str| std::fs::write(format!("{dir}/{name}"), v).unwrap();
        bytes(
            g.offsets
                .iter()
                .flat_map(|&o| (o as i64).to_le_bytes())
                .collect(),
            "offsets.i64",
        );
        bytes(
            g.targets
                .iter()
                .flat_map(|&t| (t as i32).to_le_bytes())
                .collect(),
            "targets.i32",
        );
        bytes(
            g.weights.iter().flat_map(|&w| w.to_le_bytes()).collect(),
            "weights.f64",
        );
    }
    let (med, min, times, t) = bench(1, env_usize("PROBE_REPS", 5), || {
        g.shortest_path_tree(0).unwrap()
    });
    let dsum: f64 = t.dist.iter().filter(|d| d.is_finite()).sum();
    let psum: u64 = t.pred.iter().map(|&p| p as u64).sum();
    emit(
        &format!("n={n} d=4 k=12"),
        "dijkstra-probe: shortest_path_tree(0)",
        med,
        min,
        &times,
        &format!(
            ", \"dist_sum\": {dsum:.9e}, \"pred_sum\": {psum}, \"dist_last\": {:e}",
            t.dist[n - 1]
        ),
    );
}

fn main() {
    if std::env::args().any(|a| a == "dijkstra-probe") {
        dijkstra_probe();
        return;
    }
    if std::env::args().any(|a| a == "probe" || a == "probe64") {
        probe();
        return;
    }
    let which: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with("--"))
        .collect();
    let all = which.is_empty() || which.iter().any(|w| w == "all");
    let has = |w: &str| all || which.iter().any(|x| x == w);
    if has("cv") {
        cv_case();
    }
    // KNN_RUNS overrides the timed runs per row (scripts/bench-vs-peers --quick)
    let runs = |default: usize| env_usize("KNN_RUNS", default);
    if has("small") {
        graph_case(100_000, 4, runs(5));
    }
    if has("64d") {
        graph_case(100_000, 64, runs(3));
    }
    if has("1m") {
        graph_case(1_000_000, 4, runs(3));
    }
}
