//! Helpers shared by the `lasesom-nn` benches: CPU description, load, CPU time,
//! the FMA peak, FLOP counts and busy-loop threads for oversubscription runs.

#![allow(dead_code)]

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use lasesom_kernels::simd;
use lasesom_nn::{Layer, Mlp};
use serde_json::{json, Value};

/// Seconds on CPU of all threads of this process (`/proc/self/task/*/schedstat`).
///
/// On a shared, oversubscribed box the wall time of a run includes the time other
/// jobs held the cores; the CPU time of a 1-thread run does not, so it estimates
/// the quiet-box wall time (for 2-thread runs it also counts waiting helpers).
pub fn process_cpu_s() -> f64 {
    let Ok(dir) = std::fs::read_dir("/proc/self/task") else {
        return f64::NAN;
    };
    dir.filter_map(Result::ok)
        .filter_map(|e| std::fs::read_to_string(e.path().join("schedstat")).ok())
        .filter_map(|s| {
            s.split_whitespace()
                .next()
                .and_then(|x| x.parse::<f64>().ok())
        })
        .sum::<f64>()
        * 1e-9
}

/// The 1-minute load average.
pub fn loadavg() -> f64 {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next().and_then(|x| x.parse().ok()))
        .unwrap_or(f64::NAN)
}

/// `(model name, SIMD flags of interest)` from `/proc/cpuinfo` (empty off Linux).
pub fn cpu() -> (String, String) {
    let text = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let field = |name: &str| {
        text.lines()
            .find(|l| l.starts_with(name))
            .and_then(|l| l.split_once(':'))
            .map(|(_, v)| v.trim().to_string())
            .unwrap_or_default()
    };
    let flags = field("flags");
    let features = field("Features");
    let want = [
        "sse4_2", "avx", "avx2", "fma", "avx512f", "avx512vl", "avx512bw", "asimd",
    ];
    let isa: Vec<&str> = flags
        .split_whitespace()
        .chain(features.split_whitespace())
        .filter(|f| want.contains(f))
        .collect::<Vec<_>>();
    let model = field("model name");
    (model, isa.join(" "))
}

/// Fields every JSON line carries about the machine and the SIMD level.
pub fn machine_fields(peak: &simd::FmaPeak) -> Value {
    let (model, isa) = cpu();
    json!({
        "cpu": model, "cpu_isa": isa, "simd_level": simd::active_level().name(),
        "peak_f32_gflops": peak.f32_gflops, "peak_f64_gflops": peak.f64_gflops,
        "peak_f32_gflops_per_cpu_s": peak.f32_gflops_per_cpu_s,
        "peak_f64_gflops_per_cpu_s": peak.f64_gflops_per_cpu_s,
        "peak_threads": peak.threads,
    })
}

/// Multiply-adds of one row through each `Linear` layer: `[(in, out)]`.
pub fn dense_shapes(mlp: &Mlp) -> Vec<(usize, usize)> {
    mlp.layers()
        .iter()
        .filter_map(|l| match l {
            Layer::Linear { w, .. } => Some((w.cols, w.rows)),
            _ => None,
        })
        .collect()
}

/// FLOPs (an FMA = 2) of decoding `n` rows and pulling a cotangent back
/// through every layer (`4 n Σ in·out`; pointwise work not counted).
pub fn decode_pullback_flop(mlp: &Mlp, n: usize) -> f64 {
    4.0 * n as f64
        * dense_shapes(mlp)
            .iter()
            .map(|&(i, o)| (i * o) as f64)
            .sum::<f64>()
}

/// FLOPs of the Jacobians of `n` codes by forward mode: the forward pass
/// (`2 Σ in·out` per code) plus `input_dim` tangents through every layer after
/// the first (`2 k Σ_{l>1} in·out`; the first layer's product with the identity
/// is a copy).
pub fn jacobian_flop(mlp: &Mlp, n: usize) -> f64 {
    let s = dense_shapes(mlp);
    let all: f64 = s.iter().map(|&(i, o)| (i * o) as f64).sum();
    let rest: f64 = s.iter().skip(1).map(|&(i, o)| (i * o) as f64).sum();
    n as f64 * (2.0 * all + 2.0 * mlp.input_dim() as f64 * rest)
}

/// `count` threads spinning on busy work until dropped (oversubscription runs:
/// `EVAL_BUSY=2` on 2 cores gives 4 busy threads with the 2 of the pool).
pub struct Busy {
    stop: Arc<AtomicBool>,
    threads: Vec<std::thread::JoinHandle<()>>,
}

impl Busy {
    pub fn new(count: usize) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let threads = (0..count)
            .map(|_| {
                let stop = stop.clone();
                std::thread::spawn(move || {
                    let mut x = 1u64;
                    while !stop.load(Ordering::Relaxed) {
                        for _ in 0..1000 {
                            x = std::hint::black_box(
                                x.wrapping_mul(6364136223846793005).wrapping_add(1),
                            );
                        }
                    }
                })
            })
            .collect();
        Self { stop, threads }
    }

    pub fn count(&self) -> usize {
        self.threads.len()
    }
}

impl Drop for Busy {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

/// The SIMD levels a bench runs at: `EVAL_SIMD=scalar,avx2` (names as
/// `LASESOM_SIMD`), `all` for every level the CPU has, default the active one.
pub fn levels() -> Vec<simd::SimdLevel> {
    match std::env::var("EVAL_SIMD").ok().as_deref() {
        None | Some("") => vec![simd::active_level()],
        Some("all") => simd::available_levels(),
        Some(list) => list
            .split(',')
            .filter_map(|s| {
                let l = simd::SimdLevel::parse(s);
                if l.is_none() {
                    eprintln!("EVAL_SIMD: unknown level {s:?} ignored");
                }
                l
            })
            .filter(|l| simd::available_levels().contains(l))
            .collect(),
    }
}

/// Throughput fields of a row: GFLOP/s per wall second and per CPU second
/// (all threads), and each against the matching peak (`f32` or `f64`): the wall
/// one against the pool's wall peak in the same process, the CPU one against a
/// core's peak per CPU second (the load-independent figure; waiting threads'
/// CPU time counts against it).
pub fn throughput_fields(
    flop: f64,
    wall_s: f64,
    cpu_s: f64,
    peak: &simd::FmaPeak,
    f32: bool,
) -> Value {
    let (pw, pc) = if f32 {
        (peak.f32_gflops, peak.f32_gflops_per_cpu_s)
    } else {
        (peak.f64_gflops, peak.f64_gflops_per_cpu_s)
    };
    let (gw, gc) = (flop / wall_s / 1e9, flop / cpu_s / 1e9);
    json!({
        "flop": flop, "gflops": gw, "fraction_of_fma_peak": gw / pw,
        "gflops_per_cpu_s": gc, "fraction_of_core_fma_peak": gc / pc,
    })
}
