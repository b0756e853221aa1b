//! Anchor group 5 (`scripts/peers/bench_geodesic.py`, copied from
//! `../shared/anchors`): discrete geodesics through the anchors' fixed random
//! decoders. Prints one JSON line per row, our timings only: `scripts/bench-vs-peers`
//! runs the torch / stochman peer in the same window and computes the ratios.
//!
//! Workloads (same as the Python script):
//! * decoders `tests/fixtures/anchors/{marker,pointnet}_decoder.npz` (marker 4 → 24,
//!   PointNet 64 → 1536, eval mode) through `lasesom_nn` as `f64` MLPs;
//! * endpoints `torch.Generator().manual_seed(2)`, `z_a = torch.rand(D)`,
//!   `z_b = torch.rand(D)`, reproduced exactly in `benches/data/*_endpoints.npy`
//!   (2 × k, rows z_a, z_b) by this snippet (MT19937 `init_genrand(2)` = torch's CPU
//!   generator; a float is `(u32 & (2²⁴−1))·2⁻²⁴`; checked: the straight-line
//!   energies agree with the anchor's `energy_straight_line` to 6 digits):
//!   ```python
//!   import numpy as np
//!   def endpoints(D):
//!       u = np.random.RandomState(2).randint(0, 2**32, size=2*D, dtype=np.uint64)  # = mt19937(2)
//!       z = (u & np.uint64(2**24 - 1)).astype(np.float64) * 2.0**-24
//!       return np.stack([z[:D], z[D:]])
//!   np.save("marker_endpoints.npy", endpoints(4)); np.save("pointnet_endpoints.npy", endpoints(64))
//!   ```
//! * `N = 10, 50` interior points, straight-line start.
//!
//! Rows (`GEO_ROWS`, comma-separated, default all: `eval,gd,lbfgs,target,refined,batch`),
//! each of the first two for the `f64` decoder and (`"precision": "f32"`) the same
//! decoder with `Precision::F32` (both through `lasesom_nn`'s packed kernels):
//! * `eval`: one energy+gradient evaluation (decode of the `N + 2` curve points, as
//!   torch's forward, + pullback of the `N` interior ones) — the work of one torch
//!   iteration (1 forward + 1 backward);
//! * `gd`: the paper's gradient descent (Armijo, no preconditioner) for exactly 2,000
//!   iterations (the per-iteration anchor "B fixed-2000"; an iteration is ≈1.6
//!   evaluations because of the backtracking);
//! * `lbfgs`: L-BFGS + Laplacian preconditioner (the default) to convergence, without
//!   the preconditioner, to 1e-9, and on the `f32` decoder to 1e-4, each with its
//!   E/E_line history length;
//! * `target`: **time to the same energy**: for every target E/E_line given in
//!   `GEO_TARGETS` (a JSON object `{"<case>": {"<label>": ratio, ...}, ...}`, written
//!   by `scripts/bench-vs-peers` from the peer's lines of the same window: the energy
//!   torch Adam / SGD / stochman ended at), the default L-BFGS (f64) solve stopped at
//!   the first iteration whose E/E_line is within `REACH_SLACK` of it, timed;
//! * `refined`: the two-stage `solve_geodesic_refined` (f32 to 1e-4, f64 polish to
//!   1e-6) with its deviation from the pure-f64 solve;
//! * `batch`: 16 pairs through `solve_geodesics` (N = 10 only).
//!
//! `E/E_line` is scale-free, so the paper's `½·(1/δt)` factor (absent from the
//! Python energy) cancels.
//!
//! Env: `GEO_REPEATS` (timed runs per row, default 5), `GEO_GD_REPEATS` (timed
//! runs of the 2,000-iteration gradient-descent rows, default 3), `GEO_GD_ITERS` (default
//! 2000), `GEO_ONLY` (`marker` or `pointnet`), `GEO_N` (`10` or `50`), `RAYON_NUM_THREADS`
//! (the anchors use 2 threads), `GEO_OUTSIDE_POOL=1` (main thread outside the rayon
//! pool; by default it joins the pool as the binaries do). Each row has
//! `cpu_s_per_run` (process CPU time, all threads).

use std::path::PathBuf;
use std::time::Instant;

use lasesom_core::Decoder;
use lasesom_geometry::metric::straight_line;
use lasesom_geometry::{
    curve_measures, energy_gradient, solve_geodesic, solve_geodesic_refined, solve_geodesics,
    Geodesic, GeodesicConfig, GeodesicProblem, Init, Method, Preconditioner,
};
use lasesom_nn::{anchor_marker_decoder, anchor_pointnet_decoder, MlpDecoder, Precision};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn load_endpoints(name: &str) -> (Vec<f64>, Vec<f64>) {
    let path = root()
        .join("benches/data")
        .join(format!("{name}_endpoints.npy"));
    let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let npy = npyz::NpyFile::new(&bytes[..]).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let shape = npy.shape().to_vec();
    let data: Vec<f64> = npy
        .into_vec()
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!(shape.len(), 2, "{}: expected 2 × k", path.display());
    let k = shape[1] as usize;
    (data[..k].to_vec(), data[k..].to_vec())
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

fn loadavg() -> f64 {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next().and_then(|x| x.parse().ok()))
        .unwrap_or(f64::NAN)
}

/// Warm-up once, then `repeats` timed runs; returns (median s, min s, last result).
fn bench<T>(repeats: usize, mut f: impl FnMut() -> T) -> (f64, f64, T) {
    let _ = f();
    bench_cold(repeats, f)
}

/// Process CPU time (user + system, all threads) in seconds, from
/// `/proc/self/stat` (clock ticks of 10 ms: only meaningful over many runs).
fn cpu_time_s() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    // fields after the parenthesised command name; utime, stime are fields 14, 15
    let rest = stat.rsplit_once(')').map(|(_, r)| r).unwrap_or("");
    // `rest` starts at field 3 (state), so utime/stime are its items 11 and 12
    let f: Vec<&str> = rest.split_whitespace().collect();
    let field = |i: usize| f.get(i).and_then(|x| x.parse::<f64>().ok());
    match (field(11), field(12)) {
        (Some(u), Some(s)) => (u + s) / 100.0,
        _ => f64::NAN,
    }
}

thread_local! {
    /// CPU seconds per run of the last `bench_cold` call.
    static LAST_CPU: std::cell::Cell<f64> = const { std::cell::Cell::new(f64::NAN) };
}

/// `repeats` timed runs without a warm-up (the caller warmed up).
fn bench_cold<T>(repeats: usize, mut f: impl FnMut() -> T) -> (f64, f64, T) {
    let mut times = Vec::new();
    let mut out = None;
    let c0 = cpu_time_s();
    for _ in 0..repeats.max(1) {
        let t = Instant::now();
        out = Some(f());
        times.push(t.elapsed().as_secs_f64());
    }
    LAST_CPU.with(|c| c.set((cpu_time_s() - c0) / repeats.max(1) as f64));
    let mn = times.iter().cloned().fold(f64::INFINITY, f64::min);
    (median(times), mn, out.expect("at least one run"))
}

/// CPU seconds per run of the last benchmark.
fn last_cpu() -> f64 {
    LAST_CPU.with(|c| c.get())
}

/// Slack on "reached the same E/E_line": the torch ratios are evaluated in
/// float32 (the straight-line energies differ from our f64 ones by ≈5e-6
/// relative; the ratios, whose errors correlate, agree with our converged optima
/// to ≈5e-9), so a ratio within 1e-8 of the peer's figure counts as reached.
const REACH_SLACK: f64 = 1e-8;

/// First iteration whose energy ratio is ≤ `target + REACH_SLACK` (0 = the
/// straight line already is).
fn iters_to_reach(g: &Geodesic, e_line: f64, target: f64) -> Option<usize> {
    g.energy_history
        .iter()
        .position(|&e| e / e_line <= target + REACH_SLACK)
}

fn threads() -> usize {
    rayon::current_num_threads()
}

fn emit(v: serde_json::Value) {
    println!("{v}");
}

/// The target energy ratios of `GEO_TARGETS` for `case`, as (label, E/E_line).
fn targets(case: &str) -> Vec<(String, f64)> {
    let Ok(text) = std::env::var("GEO_TARGETS") else {
        return Vec::new();
    };
    let all: serde_json::Value = serde_json::from_str(&text).expect("GEO_TARGETS: a JSON object");
    all.get(case)
        .and_then(|v| v.as_object())
        .map(|m| {
            m.iter()
                .filter_map(|(k, v)| Some((k.clone(), v.as_f64()?)))
                .collect()
        })
        .unwrap_or_default()
}

/// Whether row kind `kind` is selected by `GEO_ROWS` (default: all).
fn row_on(kind: &str) -> bool {
    std::env::var("GEO_ROWS")
        .map(|v| v.split(',').any(|k| k.trim() == kind))
        .unwrap_or(true)
}

fn main() {
    // As in the lasesom binaries (`lasesom::init_thread_pool`): the main
    // thread joins the global pool as worker 0, so a product that is split hands
    // work to the other worker without waking the caller's own thread through
    // an injection queue. `GEO_OUTSIDE_POOL=1` measures the main thread outside the pool.
    if std::env::var_os("GEO_OUTSIDE_POOL").is_none() {
        rayon::ThreadPoolBuilder::new()
            .use_current_thread()
            .build_global()
            .expect("global pool");
    }
    let repeats: usize = std::env::var("GEO_REPEATS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(5);
    let gd_repeats: usize = std::env::var("GEO_GD_REPEATS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(3);
    let gd_iters: usize = std::env::var("GEO_GD_ITERS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(2000);
    let fixtures = root().join("../../tests/fixtures/anchors");
    let marker = MlpDecoder::new(
        anchor_marker_decoder(fixtures.join("marker_decoder.npz")).expect("marker decoder"),
        None,
    )
    .expect("marker decoder");
    let pointnet = MlpDecoder::new(
        anchor_pointnet_decoder(fixtures.join("pointnet_decoder.npz")).expect("pointnet decoder"),
        None,
    )
    .expect("pointnet decoder");
    let decs: [(&str, &str, &MlpDecoder); 2] = [
        ("marker", "marker 4->24", &marker),
        ("pointnet", "PointNet 64->1536", &pointnet),
    ];

    let only = std::env::var("GEO_ONLY").unwrap_or_default();
    let only_n: Option<usize> = std::env::var("GEO_N").ok().and_then(|v| v.parse().ok());
    for (key, label, dec) in decs {
        if !only.is_empty() && only != key {
            continue;
        }
        let (za, zb) = load_endpoints(key);
        assert_eq!(za.len(), dec.latent_dim());
        for n in [10usize, 50] {
            if only_n.is_some_and(|m| m != n) {
                continue;
            }
            let case = format!("{label}, N={n} interior");
            let line = straight_line(&za, &zb, n + 1);
            let lm = curve_measures(dec, &line).expect("line measures");
            let base = serde_json::json!({
                "bench": "geodesic", "case": case, "threads": threads(), "loadavg_1m": loadavg(),
                "energy_straight_line": lm.energy, "length_straight_line": lm.length,
            });
            let row = |extra: serde_json::Value| {
                let mut b = base.clone();
                b.as_object_mut()
                    .unwrap()
                    .extend(extra.as_object().unwrap().clone());
                b.as_object_mut()
                    .unwrap()
                    .insert("loadavg_1m".into(), loadavg().into());
                b.as_object_mut()
                    .unwrap()
                    .insert("cpu_s_per_run".into(), last_cpu().into());
                emit(b);
            };

            let dec32 = dec.clone().with_precision(Precision::F32);
            for (prec, d) in [("f64", dec), ("f32", &dec32)] {
                // 1. one energy + gradient evaluation (decode + pull-back of n codes,
                //    plus the 2 endpoints: the same n + 2 codes as torch's forward)
                if !row_on("eval") {
                    continue;
                }
                let inner = 200usize.max(2000 / n);
                let (med, mn, eg) = bench(repeats, || {
                    let mut e = 0.0;
                    for _ in 0..inner {
                        e += energy_gradient(d, &line).unwrap().energy;
                    }
                    e
                });
                let spe = med / inner as f64;
                row(
                    serde_json::json!({"method": "one energy+gradient evaluation (decode n+2 codes + pullback n)", "precision": prec,
                    "median_s": spe, "min_s": mn / inner as f64,
                    "check": eg / inner as f64 / lm.energy, "cpu_s_per_evaluation": last_cpu() / inner as f64}),
                );
            }
            for (prec, d) in [("f64", dec), ("f32", &dec32)] {
                if !row_on("gd") {
                    continue;
                }

                // 2. the paper's gradient descent (Armijo), exactly gd_iters iterations
                let gd = GeodesicConfig {
                    n_interior: n,
                    method: Method::GradientDescent,
                    preconditioner: Preconditioner::None,
                    grad_tol_rel: 0.0,
                    grad_tol_abs: None,
                    energy_window: 0,
                    max_iterations: gd_iters,
                    ..GeodesicConfig::default()
                };
                // warm-up: 20 iterations (as the Python script), then timed full runs
                let warm = GeodesicConfig {
                    max_iterations: 20,
                    ..gd.clone()
                };
                let _ = solve_geodesic(d, &za, &zb, &Init::Linear, &warm).unwrap();
                let (med, mn, g) = bench_cold(gd_repeats, || {
                    solve_geodesic(d, &za, &zb, &Init::Linear, &gd).unwrap()
                });
                let spi = med / g.iterations.max(1) as f64;
                let spe = med / g.evaluations as f64;
                let cpu_spi = last_cpu() / g.iterations.max(1) as f64;
                row(
                    serde_json::json!({"method": format!("GD fixed-{gd_iters}: paper gradient descent + Armijo, no preconditioner"), "precision": prec,
                    "median_s": med, "min_s": mn,
                    "iterations": g.iterations, "evaluations": g.evaluations, "reason": g.reason, "s_per_iteration": spi, "s_per_evaluation": spe,
                    "cpu_s_per_iteration": cpu_spi, "cpu_s_per_evaluation": last_cpu() / g.evaluations as f64,
                    "energy_ratio": g.energy / g.energy_line, "length_ratio": g.length / g.length_line, "grad_rel": g.grad_rel}),
                );
            }

            // 3. L-BFGS (+ Laplacian preconditioner: the default) to convergence, and
            //    variants; f32 alone (coarse tolerance), f32 + f64 polish
            let runs: [(&str, &MlpDecoder, Preconditioner, f64); 4] = [
                ("f64", dec, Preconditioner::Laplacian, 1e-6),
                ("f64", dec, Preconditioner::None, 1e-6),
                ("f64", dec, Preconditioner::Laplacian, 1e-9),
                ("f32", &dec32, Preconditioner::Laplacian, 1e-4),
            ];
            for (prec, d, pre, tol) in runs {
                if !row_on("lbfgs") {
                    continue;
                }
                let cfg = GeodesicConfig {
                    n_interior: n,
                    preconditioner: pre,
                    grad_tol_rel: tol,
                    max_iterations: 5000,
                    ..GeodesicConfig::default()
                };
                let (med, mn, g) = bench(repeats, || {
                    solve_geodesic(d, &za, &zb, &Init::Linear, &cfg).unwrap()
                });
                let cpu = last_cpu();
                let spi = med / g.iterations.max(1) as f64;
                row(
                    serde_json::json!({"method": format!("L-BFGS m=8, preconditioner {pre:?}, grad_tol_rel {tol:e}"), "precision": prec,
                    "median_s": med, "min_s": mn, "cpu_s": cpu,
                    "iterations": g.iterations, "evaluations": g.evaluations, "reason": g.reason, "s_per_iteration": spi, "s_per_evaluation": med / g.evaluations as f64,
                    "cpu_s_per_iteration": cpu / g.iterations.max(1) as f64,
                    "energy_ratio": g.energy / g.energy_line, "length_ratio": g.length / g.length_line, "grad_rel": g.grad_rel}),
                );
            }
            // 4. time to the same energy as each peer (GEO_TARGETS): the default
            //    L-BFGS (f64) stopped at the first iteration that reaches it (the
            //    iterates are deterministic, so this is the same solve, shorter)
            let goals = targets(&case);
            if row_on("target") && !goals.is_empty() {
                let cfg = GeodesicConfig {
                    n_interior: n,
                    max_iterations: 5000,
                    ..GeodesicConfig::default()
                };
                let full = solve_geodesic(dec, &za, &zb, &Init::Linear, &cfg).unwrap();
                for (label, goal) in goals {
                    let it = iters_to_reach(&full, full.energy_line, goal);
                    let timed = it.map(|it| {
                        let c = GeodesicConfig {
                            max_iterations: it.max(1),
                            ..cfg.clone()
                        };
                        let (m, mn, gt) = bench(repeats, || {
                            solve_geodesic(dec, &za, &zb, &Init::Linear, &c).unwrap()
                        });
                        (m, mn, gt)
                    });
                    row(serde_json::json!({
                        "method": "L-BFGS default (f64, Laplacian preconditioner) to the peer's energy",
                        "precision": "f64", "target": label, "target_energy_ratio": goal,
                        "reached": it.is_some(), "iterations_to_target": it,
                        "median_s": timed.as_ref().map(|t| t.0), "min_s": timed.as_ref().map(|t| t.1),
                        "evaluations": timed.as_ref().map(|t| t.2.evaluations),
                        "energy_ratio": timed.as_ref().map(|t| t.2.energy / t.2.energy_line),
                        "converged_energy_ratio": full.energy / full.energy_line,
                        "converged_iterations": full.iterations}));
                }
            }
            if row_on("refined") {
                let cfg = GeodesicConfig {
                    n_interior: n,
                    max_iterations: 5000,
                    ..GeodesicConfig::default()
                };
                let (med, mn, r) = bench(repeats, || {
                    solve_geodesic_refined(&dec32, dec, &za, &zb, &Init::Linear, &cfg, 1e-4)
                        .unwrap()
                });
                let exact = solve_geodesic(dec, &za, &zb, &Init::Linear, &cfg).unwrap();
                let ell = za
                    .iter()
                    .zip(&zb)
                    .map(|(a, b)| (a - b) * (a - b))
                    .sum::<f64>()
                    .sqrt();
                let dz = r
                    .geodesic
                    .path
                    .data
                    .iter()
                    .zip(&exact.path.data)
                    .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()))
                    / ell;
                let g = &r.geodesic;
                row(
                    serde_json::json!({"method": "L-BFGS default, f32 stage to grad_tol_rel 1e-4 then f64 polish to 1e-6 (solve_geodesic_refined)", "precision": "f32+f64",
                    "median_s": med, "min_s": mn, "cpu_s": last_cpu(),
                    "iterations_f32": r.coarse.iterations, "evaluations_f32": r.coarse.evaluations,
                    "iterations_f64": g.iterations, "evaluations_f64": g.evaluations, "reason": g.reason,
                    "energy_ratio": g.energy / g.energy_line, "length_ratio": g.length / g.length_line, "grad_rel": g.grad_rel,
                    "energy_rel_diff_vs_pure_f64_solve": (g.energy - exact.energy).abs() / exact.energy,
                    "path_max_diff_vs_pure_f64_solve_over_latent_distance": dz,
                    "pure_f64_iterations": exact.iterations, "pure_f64_evaluations": exact.evaluations}),
                );
            }

            // 5. batch: 16 endpoint pairs (the anchor pair and 15 seeded variations)
            if n == 10 && row_on("batch") {
                let problems: Vec<GeodesicProblem> = (0..16)
                    .map(|i| {
                        let t = i as f64 / 16.0;
                        let start: Vec<f64> = za
                            .iter()
                            .zip(&zb)
                            .map(|(a, b)| a + 0.2 * t * (b - a))
                            .collect();
                        let end: Vec<f64> = zb
                            .iter()
                            .enumerate()
                            .map(|(j, b)| b - 0.1 * t * ((j % 3) as f64 - 1.0))
                            .collect();
                        GeodesicProblem {
                            start,
                            end,
                            init: Init::Linear,
                        }
                    })
                    .collect();
                let cfg = GeodesicConfig {
                    n_interior: n,
                    ..GeodesicConfig::default()
                };
                let lockstep = GeodesicConfig {
                    batch_pairs: 16,
                    ..cfg.clone()
                };
                let per_pair = GeodesicConfig {
                    batch_pairs: 1,
                    ..cfg.clone()
                };
                let (med_l, _, res) = bench(repeats, || solve_geodesics(dec, &problems, &lockstep));
                let (med_p, _, _) = bench(repeats, || solve_geodesics(dec, &problems, &per_pair));
                let (med_s, _, _) = bench(repeats, || {
                    problems
                        .iter()
                        .map(|p| solve_geodesic(dec, &p.start, &p.end, &p.init, &cfg).unwrap())
                        .collect::<Vec<_>>()
                });
                let its: usize = res.iter().map(|r| r.as_ref().unwrap().iterations).sum();
                let evals: usize = res.iter().map(|r| r.as_ref().unwrap().evaluations).sum();
                row(
                    serde_json::json!({"method": "batch of 16 pairs, L-BFGS default: solve_geodesics lock-step (one decode per round) vs rayon per pair vs sequential",
                    "lockstep_s": med_l, "rayon_per_pair_s": med_p, "sequential_s": med_s,
                    "lockstep_speedup_vs_sequential": med_s / med_l, "per_pair_speedup_vs_sequential": med_s / med_p,
                    "total_iterations": its, "total_evaluations": evals, "lockstep_s_per_pair": med_l / 16.0}),
                );
            }
        }
    }
}
