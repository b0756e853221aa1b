//! The crate's own KD-tree (`KnnBackend::KdTree`, the `Auto` choice for
//! `d ≤ 16`) against kiddo's immutable KD-tree (`KnnBackend::Kiddo`), measured
//! in the same window: for every case the two backends alternate run by run
//! (ours first on even runs, kiddo first on odd ones), so both see the same load.
//! Each run builds the index and answers the queries; build and query are also
//! timed apart. The neighbours of the two are compared first (they must be
//! identical: both are exact, ties by index).
//!
//! Cases: uniform `[0,1)^d` points (seeded ChaCha), `d` = 2, 4, 8, 16, self-kNN
//! `k = 12` (the kNN graph's query) at n = 8,000 (the bundled data's size) and
//! 100,000 (20,000 for d = 16); 10,000 external queries against 100,000 points in 4-d (encode-time
//! lookups); and a clustered 4-d set (20 Gaussian blobs, like latent codes of
//! classes).
//!
//! Usage: `cargo bench --workspace --profile dev --bench kdtree_vs_kiddo [-- RUNS]`
//! (the dev profile is the one the binaries run in; `--workspace` reuses the
//! test build's features)
//! (default 7 runs per backend). One JSON line per case on stdout, with the
//! medians, the ratio kiddo / ours (> 1: ours is faster), the threads and the
//! 1-minute load average before and after the case.

use std::time::Instant;

use lasesom_core::Mat;
use lasesom_planning::{KnnBackend, KnnIndex, Neighbors};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn uniform(n: usize, d: usize, seed: u64) -> Mat {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    Mat::new(n, d, (0..n * d).map(|_| rng.random::<f64>()).collect()).unwrap()
}

/// `n` points around 20 centres in `[0,1)^d`, spread 0.02 (Box–Muller normals).
fn clustered(n: usize, d: usize, seed: u64) -> Mat {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let centres: Vec<f64> = (0..20 * d).map(|_| rng.random::<f64>()).collect();
    let mut data = Vec::with_capacity(n * d);
    for i in 0..n {
        let c = &centres[(i % 20) * d..(i % 20 + 1) * d];
        for &cj in c {
            let (u, v): (f64, f64) = (rng.random::<f64>().max(1e-300), rng.random());
            let g = (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos();
            data.push(cj + 0.02 * g);
        }
    }
    Mat::new(n, d, data).unwrap()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn loadavg() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().next().unwrap_or("?").to_string())
        .unwrap_or_default()
}

fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| m.trim().to_string())
        })
        .unwrap_or_else(|| "?".into())
}

/// One build + query; returns (build s, query s, neighbours).
fn run(points: &Mat, queries: Option<&Mat>, k: usize, b: KnnBackend) -> (f64, f64, Neighbors) {
    let t = Instant::now();
    let index = KnnIndex::with_backend(points, b).unwrap();
    let build = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let nb = match queries {
        Some(q) => index.query(q, k).unwrap(),
        None => index.query_self(k).unwrap(),
    };
    (build, t.elapsed().as_secs_f64(), nb)
}

struct Case {
    name: String,
    points: Mat,
    queries: Option<Mat>,
    k: usize,
}

fn cases() -> Vec<Case> {
    let mut v = Vec::new();
    for &(n, d) in &[
        (8_000, 4),
        (100_000, 2),
        (100_000, 4),
        (100_000, 8),
        (20_000, 16),
    ] {
        v.push(Case {
            name: format!("self_uniform_{n}x{d}"),
            points: uniform(n, d, 1),
            queries: None,
            k: 12,
        });
    }
    v.push(Case {
        name: "self_clustered_100000x4".into(),
        points: clustered(100_000, 4, 2),
        queries: None,
        k: 12,
    });
    v.push(Case {
        name: "query_uniform_10000_in_100000x4".into(),
        points: uniform(100_000, 4, 3),
        queries: Some(uniform(10_000, 4, 4)),
        k: 12,
    });
    v
}

fn bench_case(c: &Case, runs: usize) {
    let load0 = loadavg();
    let backends = [KnnBackend::KdTree, KnnBackend::Kiddo];
    // oracle: both exact, same neighbours (ties by index)
    let (_, _, a) = run(&c.points, c.queries.as_ref(), c.k, backends[0]);
    let (_, _, b) = run(&c.points, c.queries.as_ref(), c.k, backends[1]);
    let same = a.indices == b.indices && a.distances == b.distances;
    assert!(same, "{}: the two KD-trees disagree", c.name);
    let mut t = [
        [Vec::new(), Vec::new(), Vec::new()],
        [Vec::new(), Vec::new(), Vec::new()],
    ];
    for r in 0..runs {
        let order: [usize; 2] = if r % 2 == 0 { [0, 1] } else { [1, 0] };
        for i in order {
            let (bt, qt, _) = run(&c.points, c.queries.as_ref(), c.k, backends[i]);
            t[i][0].push(bt);
            t[i][1].push(qt);
            t[i][2].push(bt + qt);
        }
    }
    let m = |i: usize, j: usize| median(t[i][j].clone());
    println!(
        "{{\"bench\": \"kdtree_vs_kiddo\", \"case\": \"{}\", \"n\": {}, \"d\": {}, \"k\": {}, \"queries\": {}, \
         \"ours_total_s\": {:.6}, \"kiddo_total_s\": {:.6}, \"kiddo_over_ours\": {:.2}, \
         \"ours_build_s\": {:.6}, \"kiddo_build_s\": {:.6}, \"ours_query_s\": {:.6}, \"kiddo_query_s\": {:.6}, \
         \"same_neighbours\": {same}, \"runs\": {runs}, \"threads\": {}, \"cpu\": \"{}\", \
         \"loadavg_1m_before\": \"{load0}\", \"loadavg_1m_after\": \"{}\"}}",
        c.name,
        c.points.rows,
        c.points.cols,
        c.k,
        c.queries.as_ref().map_or(c.points.rows, |q| q.rows),
        m(0, 2),
        m(1, 2),
        m(1, 2) / m(0, 2),
        m(0, 0),
        m(1, 0),
        m(0, 1),
        m(1, 1),
        rayon::current_num_threads(),
        cpu_model(),
        loadavg()
    );
}

fn main() {
    let runs = std::env::args()
        .skip(1)
        .find_map(|a| a.parse::<usize>().ok())
        .unwrap_or(7);
    for c in cases() {
        bench_case(&c, runs);
    }
}
