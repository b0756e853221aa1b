//! Decoder-derivative benchmarks on the anchors' group-4 workload (JSON lines).
//!
//! * PointNet decoder 64 → 1536 (the anchors' fixed decoder): full Jacobian for
//!   one z (`z0` of `jacobian_fixture.npz`) and for the batch of 32 (`Z`);
//!   the same into reused buffers; VJP (pullback) for 256 codes; decode throughput.
//! * Marker decoder 4 → 24: Jacobian for one z and for 32; decode throughput.
//!
//! `decode`, `pullback` and `decode_and_pullback` go through `MlpDecoder`'s packed
//! small-batch path (f64); `vjp only` is the general `Mlp::vjp`. The per-evaluation
//! comparison of the general and packed paths in both precisions is `benches/eval.rs`.
//!
//! Each row runs in a rayon pool of 1 and of 2 threads (the anchors' standard
//! setting is 2 threads). No peer figures are compiled in: `scripts/bench-vs-peers`
//! runs the torch peers beside this bench and matches rows by `case`
//! (workload names: `PointNet decoder 64->1536, one z`, `PointNet decoder
//! 64->1536, batch of 32 z`, `marker decoder 4->24, one z` / `batch of 32 z`,
//! … as printed). Jacobian rows also carry the FLOPs (forward pass plus
//! `input_dim` tangents through every layer after the first), the GFLOP/s and
//! the fraction of the `f64` FMA peak of the same pool, measured at start
//! (`lasesom_kernels::simd::fma_peak`), plus the CPU, its ISA flags and the SIMD
//! level. `EVAL_BUSY=n` adds `n` busy-loop threads (oversubscription).
//! `MlpDecoder::jacobian` is `Mlp::jacobian` (the `gemm` crate; a Jacobian on
//! the packed weights, tangents as rows, measured slower: `docs/benchmarks.md`).
//!
//! Run: `cargo bench -p lasesom-nn --bench jacobian` (add `-- --quick` for fewer
//! repetitions).

mod common;

use std::hint::black_box;
use std::time::Instant;

use common::{jacobian_flop, loadavg, machine_fields, process_cpu_s, throughput_fields, Busy};
use lasesom_core::{Decoder, Mat};
use lasesom_kernels::simd;
use lasesom_nn::{
    anchor_marker_decoder, anchor_pointnet_decoder, read_npz_array, MlpDecoder, Precision,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::{json, Value};

const FIX: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../tests/fixtures/anchors/");

struct Stats {
    median_s: f64,
    min_s: f64,
    runs: usize,
    /// CPU time of all the process's threads per run (from /proc schedstat).
    cpu_per_run_s: f64,
}

fn bench<T>(repeats: usize, mut f: impl FnMut() -> T) -> Stats {
    black_box(f());
    let cpu0 = process_cpu_s();
    let mut t: Vec<f64> = (0..repeats)
        .map(|_| {
            let t0 = Instant::now();
            black_box(f());
            t0.elapsed().as_secs_f64()
        })
        .collect();
    let cpu_per_run_s = (process_cpu_s() - cpu0) / repeats as f64;
    t.sort_by(f64::total_cmp);
    Stats {
        median_s: t[t.len() / 2],
        min_s: t[0],
        runs: t.len(),
        cpu_per_run_s,
    }
}

/// [`bench`] of several functions, called in turn (`f₀, f₁, …, f₀, f₁, …`) so
/// that a change of the machine's load hits them alike.
fn bench_interleaved(repeats: usize, fs: &mut [&mut dyn FnMut()]) -> Vec<Stats> {
    fs.iter_mut().for_each(|f| f());
    let mut wall = vec![Vec::with_capacity(repeats); fs.len()];
    let mut cpu = vec![0.0; fs.len()];
    for _ in 0..repeats {
        for (i, f) in fs.iter_mut().enumerate() {
            let (c0, t0) = (process_cpu_s(), Instant::now());
            f();
            wall[i].push(t0.elapsed().as_secs_f64());
            cpu[i] += process_cpu_s() - c0;
        }
    }
    wall.into_iter()
        .zip(cpu)
        .map(|(mut t, c)| {
            t.sort_by(f64::total_cmp);
            Stats {
                median_s: t[t.len() / 2],
                min_s: t[0],
                runs: t.len(),
                cpu_per_run_s: c / repeats as f64,
            }
        })
        .collect()
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).fold(0.0, |m, (x, y)| m.max((x - y).abs()))
}

fn max_abs(a: &[f64]) -> f64 {
    a.iter().fold(0.0, |m, x| m.max(x.abs()))
}

fn main() {
    let quick = std::env::args().any(|a| a == "--quick");
    let reps = |n: usize| if quick { n.div_ceil(3).max(3) } else { n };
    let busy = Busy::new(
        std::env::var("EVAL_BUSY")
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or(0),
    );

    let pn = MlpDecoder::new(
        anchor_pointnet_decoder(format!("{FIX}pointnet_decoder.npz")).unwrap(),
        None,
    )
    .unwrap();
    let pn32 = pn.clone().with_precision(Precision::F32);
    let mk = MlpDecoder::new(
        anchor_marker_decoder(format!("{FIX}marker_decoder.npz")).unwrap(),
        None,
    )
    .unwrap();
    let fx = format!("{FIX}jacobian_fixture.npz");
    let z0 = Mat::new(1, 64, read_npz_array(&fx, "z0").unwrap().data).unwrap();
    let zb = Mat::new(32, 64, read_npz_array(&fx, "Z").unwrap().data).unwrap();
    let j0_ref = read_npz_array(&fx, "J0").unwrap().data;
    let jz_ref = read_npz_array(&fx, "JZ_first2").unwrap().data;
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let z256 = Mat {
        rows: 256,
        cols: 64,
        data: (0..256 * 64).map(|_| rng.random::<f64>()).collect(),
    };
    let v256 = Mat {
        rows: 256,
        cols: 1536,
        data: (0..256 * 1536).map(|_| rng.random::<f64>() - 0.5).collect(),
    };
    let zm1 = Mat {
        rows: 1,
        cols: 4,
        data: (0..4).map(|_| rng.random::<f64>()).collect(),
    };
    let zm32 = Mat {
        rows: 32,
        cols: 4,
        data: (0..32 * 4).map(|_| rng.random::<f64>()).collect(),
    };
    let zm8000 = Mat {
        rows: 8000,
        cols: 4,
        data: (0..8000 * 4).map(|_| rng.random::<f64>()).collect(),
    };

    const ONE: &str = "PointNet decoder 64->1536, one z";
    const B32: &str = "PointNet decoder 64->1536, batch of 32 z";

    // both pools live for the whole run: a pool's threads exiting mid-measurement
    // would make the schedstat CPU sums jump
    let pools: Vec<(usize, rayon::ThreadPool)> = [1usize, 2]
        .into_iter()
        .map(|t| {
            (
                t,
                rayon::ThreadPoolBuilder::new()
                    .num_threads(t)
                    .build()
                    .unwrap(),
            )
        })
        .collect();
    for (threads, pool) in &pools {
        let threads = *threads;
        pool.install(|| {
            let peak = simd::fma_peak(0.3);
            let machine = machine_fields(&peak);
            let emit = |case: &str, method: &str, st: &Stats, extra: Value| {
                let mut r = json!({
                    "bench": "jacobian", "impl": "lasesom-nn (f64)", "case": case, "method": method,
                    "median_s": st.median_s, "min_s": st.min_s, "runs": st.runs,
                    "cpu_per_run_s": st.cpu_per_run_s,
                    "threads": threads, "loadavg_1m": loadavg(), "busy_threads": busy.count(),
                });
                let o = r.as_object_mut().unwrap();
                if let Value::Object(e) = extra {
                    o.extend(e);
                }
                if let Some(f) = o.get("flop").and_then(Value::as_f64) {
                    let f32_row = o.get("precision").and_then(Value::as_str) == Some("f32");
                    let t = throughput_fields(f, st.median_s, st.cpu_per_run_s, &peak, f32_row);
                    if let Value::Object(t) = t {
                        o.extend(t);
                    }
                }
                if let Value::Object(m) = &machine {
                    o.extend(m.clone());
                }
                println!("{r}");
            };
            let pflop = |n: usize| jacobian_flop(pn.mlp(), n);

            // --- PointNet Jacobian, one z
            let mut j = Vec::new();
            let st = bench(reps(41), || {
                j = pn.jacobian(&z0);
            });
            emit(
                ONE,
                "forward-mode closed form (MlpDecoder::jacobian, packed f64)",
                &st,
                json!({"max_abs_diff_vs_fixture_f32": max_abs_diff(&j[0].data, &j0_ref), "flop": pflop(1)}),
            );
            let cache = pn.mlp().forward_with_cache(&z0);
            let mut buf = Vec::new();
            let st = bench(reps(41), || pn.jacobian_into(&cache, &mut buf));
            emit(
                ONE,
                "jacobian_into, reused buffer, cached forward",
                &st,
                json!({"flop": pflop(1) - 2.0 * common::dense_shapes(pn.mlp()).iter().map(|&(i, o)| (i * o) as f64).sum::<f64>()}),
            );

            // --- PointNet Jacobian, batch of 32: packed kernels in f64 and f32,
            // and the general path (gemm crate), interleaved run by run
            let want = pn.mlp().jacobian(&zb);
            let (mut j64, mut j32) = (Vec::new(), Vec::new());
            let st = bench_interleaved(
                reps(15),
                &mut [
                    &mut || j64 = pn.jacobian(&zb),
                    &mut || j32 = pn32.jacobian(&zb),
                    &mut || drop(black_box(pn.mlp().jacobian(&zb))),
                ],
            );
            for ((prec, jb), st) in [("f64", &j64), ("f32", &j32)].into_iter().zip(&st) {
                let diff = max_abs_diff(&jb[0].data, &jz_ref[..1536 * 64])
                    .max(max_abs_diff(&jb[1].data, &jz_ref[1536 * 64..]));
                let rel = jb
                    .iter()
                    .zip(&want)
                    .map(|(a, b)| max_abs_diff(&a.data, &b.data) / max_abs(&b.data))
                    .fold(0.0, f64::max);
                emit(
                    B32,
                    &format!("forward-mode closed form (MlpDecoder::jacobian, packed {prec})"),
                    st,
                    json!({"precision": prec, "max_abs_diff_vs_fixture_f32_first2": diff,
                           "max_rel_diff_vs_general_f64": rel, "flop": pflop(32)}),
                );
            }
            emit(
                B32,
                "forward-mode closed form, general path (Mlp::jacobian, gemm crate)",
                &st[2],
                json!({"precision": "f64", "flop": pflop(32)}),
            );
            let cache = pn.mlp().forward_with_cache(&zb);
            let mut buf = Vec::new();
            let st = bench(reps(15), || pn.jacobian_into(&cache, &mut buf));
            emit(
                B32,
                "jacobian_into, reused buffers, cached forward",
                &st,
                json!({"flop": pflop(32) - 64.0 * common::dense_shapes(pn.mlp()).iter().map(|&(i, o)| (i * o) as f64).sum::<f64>()}),
            );

            // --- PointNet VJP, 256 codes
            let st = bench(reps(21), || pn.pullback(&z256, &v256));
            emit(
                "PointNet decoder 64->1536, 256 codes",
                "pullback J^T v (MlpDecoder::pullback: packed f64 forward + backward)",
                &st,
                json!({}),
            );
            let cache = pn.mlp().forward_with_cache(&z256);
            let st = bench(reps(21), || pn.mlp().vjp(&cache, &v256));
            emit(
                "PointNet decoder 64->1536, 256 codes",
                "vjp only (cached forward)",
                &st,
                json!({}),
            );

            // --- one geodesic energy-gradient evaluation: decode N codes, cotangent
            // from the decoded batch, one pullback (reuses the forward cache)
            for n in [10usize, 50] {
                let z = Mat {
                    rows: n,
                    cols: 64,
                    data: z256.data[..n * 64].to_vec(),
                };
                let st = bench(reps(41), || {
                    pn.decode_and_pullback(&z, &mut |x: &Mat| {
                        let mut v = x.clone();
                        v.data.iter_mut().for_each(|e| *e *= 2.0);
                        v
                    })
                });
                emit(
                    &format!("PointNet decoder 64->1536, {n} codes"),
                    "decode_and_pullback (packed f64 forward + backward)",
                    &st,
                    json!({}),
                );
            }

            // --- decode throughput
            let st = bench(reps(21), || pn.decode(&z256));
            emit(
                "PointNet decoder 64->1536, 256 codes",
                "decode (packed f64)",
                &st,
                json!({"codes_per_s": 256.0 / st.median_s}),
            );
            let st = bench(reps(21), || mk.decode(&zm8000));
            emit(
                "marker decoder 4->24, 8000 codes",
                "decode (packed f64)",
                &st,
                json!({"codes_per_s": 8000.0 / st.median_s}),
            );

            // --- marker Jacobian
            let st = bench(reps(201), || mk.jacobian(&zm1));
            emit(
                "marker decoder 4->24, one z",
                "forward-mode closed form (MlpDecoder::jacobian, packed f64)",
                &st,
                json!({}),
            );
            let st = bench(reps(101), || mk.jacobian(&zm32));
            emit(
                "marker decoder 4->24, batch of 32 z",
                "forward-mode closed form (MlpDecoder::jacobian, packed f64)",
                &st,
                json!({}),
            );
        });
    }
}
