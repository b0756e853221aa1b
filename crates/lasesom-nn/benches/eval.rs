//! One geodesic-solver evaluation on the anchors' PointNet decoder (64 → 1536) and
//! marker decoder (4 → 24): decode `n` codes and pull a cotangent back
//! (`Decoder::decode_and_pullback`), `n = 10, 12, 50, 52` (and 128, 256), for
//! * `general f64`: the general path (`Mlp::forward_with_cache` + `Mlp::vjp`,
//!   `gemm` crate, which packs the weights on every product);
//! * `MlpDecoder f64` / `MlpDecoder f32`: `MlpDecoder` with [`Precision::F64`] / `F32`
//!   (weights packed once, pulp tiles at the active SIMD level, buffers reused).
//!
//! One JSON line per row (workload name `decode_and_pullback:<decoder>:<n>`;
//! the torch peer of one geodesic iteration of `N` interior codes is the row
//! `n = N + 2`, run beside it by `scripts/bench-vs-peers`): median / min wall
//! seconds per evaluation, CPU seconds per evaluation (all threads, from
//! `/proc/self/task/*/schedstat`), load average, rayon threads
//! (`RAYON_NUM_THREADS`; the anchors use 2), the SIMD level, the CPU and its ISA
//! flags, the FLOPs of one evaluation (`4 n Σ in·out`), the GFLOP/s reached and
//! the fraction of the machine's FMA peak (measured at start by a register-only
//! FMA loop on all pool threads at the same level: `lasesom_kernels::simd::fma_peak`).
//! No peer figures are compiled in.
//!
//! Env: `EVAL_REPS` (evaluations per timed run, default 200), `EVAL_RUNS` (default 7),
//! `EVAL_ONLY` (`pointnet`, `pointnet:50`, …: rows whose `decoder:n` starts with it),
//! `EVAL_METHOD` (rows whose method label contains it, e.g. `f32`), `EVAL_SIMD`
//! (`all` or a list such as `scalar,avx2`: each row is run at each level in
//! turn, same window; default the active level), `EVAL_BUSY` (that many extra
//! busy-loop threads during the timing: oversubscription, e.g. 2 on 2 cores).
//!
//! `EVAL_OUTSIDE_POOL=1` keeps the main thread outside the rayon pool (the
//! arrangement before the binaries joined it).
//!
//! Run: `cargo bench -p lasesom-nn --bench eval`.

mod common;

use std::hint::black_box;
use std::time::Instant;

use common::{
    decode_pullback_flop, loadavg, machine_fields, process_cpu_s, throughput_fields, Busy,
};
use lasesom_core::{Decoder, Mat};
use lasesom_kernels::simd;
use lasesom_nn::{anchor_marker_decoder, anchor_pointnet_decoder, MlpDecoder, Precision};
use serde_json::json;

const FIX: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../tests/fixtures/anchors/");

fn env(name: &str, default: usize) -> usize {
    std::env::var(name)
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(default)
}

/// A curve-like batch: `n` codes on a line in `[0, 1]^k`.
fn codes(n: usize, k: usize) -> Mat {
    let mut z = Mat::zeros(n, k);
    for i in 0..n {
        for j in 0..k {
            let t = (i + 1) as f64 / (n + 1) as f64;
            z.data[i * k + j] = (0.1 + 0.8 * t) * ((j * 7 % 11) as f64 / 11.0) + 0.05;
        }
    }
    z
}

fn main() {
    // As in the lasesom binaries (`lasesom::init_thread_pool`): the main
    // thread joins the global pool as worker 0, so a product that is split hands
    // work to the other worker without waking the caller's own thread through
    // an injection queue. `EVAL_OUTSIDE_POOL=1` measures the main thread outside the pool.
    if std::env::var_os("EVAL_OUTSIDE_POOL").is_none() {
        rayon::ThreadPoolBuilder::new()
            .use_current_thread()
            .build_global()
            .expect("global pool");
    }
    let reps = env("EVAL_REPS", 200);
    let runs = env("EVAL_RUNS", 7);
    let pointnet = MlpDecoder::new(
        anchor_pointnet_decoder(format!("{FIX}pointnet_decoder.npz")).expect("pointnet"),
        None,
    )
    .expect("pointnet");
    let marker = MlpDecoder::new(
        anchor_marker_decoder(format!("{FIX}marker_decoder.npz")).expect("marker"),
        None,
    )
    .expect("marker");
    let levels = common::levels();
    let peaks: Vec<(simd::SimdLevel, simd::FmaPeak)> = levels
        .iter()
        .map(|&l| {
            simd::set_level_cap(Some(l));
            (l, simd::fma_peak(0.3))
        })
        .collect();
    let busy = Busy::new(env("EVAL_BUSY", 0));
    let only = std::env::var("EVAL_ONLY").unwrap_or_default();
    let method = std::env::var("EVAL_METHOD").unwrap_or_default();
    for (name, dec) in [("pointnet", &pointnet), ("marker", &marker)] {
        for n in [10usize, 12, 50, 52, 128, 256] {
            if !only.is_empty() && !format!("{name}:{n}").starts_with(&only) {
                continue;
            }
            let z = codes(n, dec.latent_dim());
            let target = Mat::zeros(n, dec.output_dim());
            let f64d = dec.clone();
            let f32d = dec.clone().with_precision(Precision::F32);
            let mlp = dec.mlp();
            let general = || {
                let c = mlp.forward_with_cache(&z);
                let v = c.output().clone();
                mlp.vjp(&c, &v)
            };
            let packed = |d: &MlpDecoder| {
                d.decode_and_pullback(&z, &mut |y: &Mat| {
                    let mut v = y.clone();
                    v.data
                        .iter_mut()
                        .zip(&target.data)
                        .for_each(|(a, b)| *a -= b);
                    v
                })
                .1
            };
            let rows: [(&str, &dyn Fn() -> Mat); 3] = [
                ("general f64 (forward_with_cache + vjp)", &general),
                (
                    "MlpDecoder f64 (packed; general path from 256 rows on wide nets)",
                    &|| packed(&f64d),
                ),
                ("MlpDecoder f32 (Precision::F32, packed)", &|| packed(&f32d)),
            ];
            for (label, f) in rows {
                if !method.is_empty() && !label.contains(&method) {
                    continue;
                }
                // the general path (the gemm crate) does not use the levels
                let row_levels = if label.starts_with("general") {
                    &peaks[peaks.len() - 1..]
                } else {
                    &peaks[..]
                };
                for (level, peak) in row_levels {
                    simd::set_level_cap(Some(*level));
                    black_box(f());
                    let mut times = Vec::new();
                    let c0 = process_cpu_s();
                    for _ in 0..runs {
                        let t = Instant::now();
                        for _ in 0..reps {
                            black_box(f());
                        }
                        times.push(t.elapsed().as_secs_f64() / reps as f64);
                    }
                    let cpu = (process_cpu_s() - c0) / (runs * reps) as f64;
                    times.sort_by(|a, b| a.total_cmp(b));
                    let med = times[times.len() / 2];
                    let flop = decode_pullback_flop(mlp, n);
                    let mut row = json!({
                        "bench": "decode_and_pullback", "decoder": name, "n_codes": n, "method": label,
                        "workload": format!("decode_and_pullback:{name}:{n}"),
                        "median_s": med, "min_s": times[0], "cpu_s": cpu, "runs": runs, "reps": reps,
                        "threads": rayon::current_num_threads(), "loadavg_1m": loadavg(),
                        "busy_threads": busy.count(),
                    });
                    let tp = throughput_fields(flop, med, cpu, peak, label.contains("f32"));
                    if let (Some(o), serde_json::Value::Object(t)) = (row.as_object_mut(), tp) {
                        o.extend(t);
                    }
                    if let (Some(o), serde_json::Value::Object(m)) =
                        (row.as_object_mut(), machine_fields(peak))
                    {
                        o.extend(m);
                    }
                    println!("{row}");
                }
            }
        }
    }
    simd::set_level_cap(None);
}
