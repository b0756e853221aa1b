//! Run-time SIMD dispatch shared by every hand-written kernel of the workspace
//! (`lasesom-nn`'s packed decoder kernels, `lasesom-planning`'s kNN distance
//! kernel, `lasesom-features`' FPS, Chamfer and Fourier kernels): one kernel
//! source, written against [`pulp::Simd`], compiled for each instruction set and
//! chosen at run time.
//!
//! # Levels
//! | level | CPUs | f32 / f64 lanes |
//! |---|---|---|
//! | [`SimdLevel::Scalar`] | any (portable code, no target features) | 1 / 1 |
//! | [`SimdLevel::Avx2`] | x86-64 with AVX2 + FMA (`pulp::x86::V3`) | 8 / 4 |
//! | [`SimdLevel::Avx512`] | x86-64 with AVX-512 F/BW/CD/DQ/VL (`pulp::x86::V4`) | 16 / 8 |
//! | [`SimdLevel::Neon`] | aarch64 (`pulp::aarch64::Neon`) | 4 / 2 |
//!
//! The active level is the best one the CPU has, capped by the environment
//! variable `LASESOM_SIMD` (`scalar`, `avx2`, `avx512` or `neon`: the highest
//! level allowed; read once, at the first kernel call) or, in process, by
//! [`set_level_cap`] (process-wide; tests use it to run every kernel at every
//! level the machine has and compare each against the general path). A cap
//! names a ceiling: `LASESOM_SIMD=avx512` on an AVX2-only CPU runs AVX2. A value
//! that is not a level of this architecture (`neon` on x86-64, a typo) is
//! reported once on stderr and ignored.

use std::sync::atomic::{AtomicU8, Ordering};

/// An instruction-set level of the kernels (see the [module docs](self)).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum SimdLevel {
    /// Portable code without target features.
    Scalar,
    /// x86-64 AVX2 + FMA (256-bit vectors).
    Avx2,
    /// x86-64 AVX-512 (512-bit vectors).
    Avx512,
    /// aarch64 NEON (128-bit vectors).
    Neon,
}

impl SimdLevel {
    /// The name `LASESOM_SIMD` takes (`scalar`, `avx2`, `avx512`, `neon`).
    pub fn name(self) -> &'static str {
        match self {
            SimdLevel::Scalar => "scalar",
            SimdLevel::Avx2 => "avx2",
            SimdLevel::Avx512 => "avx512",
            SimdLevel::Neon => "neon",
        }
    }

    /// Parses a level name (as [`SimdLevel::name`], case-insensitive).
    pub fn parse(s: &str) -> Option<Self> {
        match s.trim().to_ascii_lowercase().as_str() {
            "scalar" => Some(SimdLevel::Scalar),
            "avx2" => Some(SimdLevel::Avx2),
            "avx512" => Some(SimdLevel::Avx512),
            "neon" => Some(SimdLevel::Neon),
            _ => None,
        }
    }

    fn code(self) -> u8 {
        match self {
            SimdLevel::Scalar => 1,
            SimdLevel::Avx2 => 2,
            SimdLevel::Avx512 => 3,
            SimdLevel::Neon => 4,
        }
    }

    fn from_code(c: u8) -> Self {
        match c {
            2 => SimdLevel::Avx2,
            3 => SimdLevel::Avx512,
            4 => SimdLevel::Neon,
            _ => SimdLevel::Scalar,
        }
    }
}

impl std::fmt::Display for SimdLevel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The levels this CPU can run, ascending (always starts with
/// [`SimdLevel::Scalar`]).
pub fn available_levels() -> Vec<SimdLevel> {
    let mut v = vec![SimdLevel::Scalar];
    #[cfg(target_arch = "x86_64")]
    {
        if pulp::x86::V3::is_available() {
            v.push(SimdLevel::Avx2);
        }
        if pulp::x86::V4::is_available() {
            v.push(SimdLevel::Avx512);
        }
    }
    #[cfg(target_arch = "aarch64")]
    if pulp::aarch64::Neon::is_available() {
        v.push(SimdLevel::Neon);
    }
    v
}

/// The best level this CPU can run (ignoring any cap).
pub fn best_level() -> SimdLevel {
    *available_levels()
        .last()
        .expect("scalar is always available")
}

/// The best available level not above `cap`; `None` if `cap` is no level of
/// this architecture (then the caller falls back to [`best_level`]).
fn capped(cap: SimdLevel) -> Option<SimdLevel> {
    let avail = available_levels();
    let native = cfg!(target_arch = "aarch64");
    let same_family = match cap {
        SimdLevel::Scalar => true,
        SimdLevel::Neon => native,
        SimdLevel::Avx2 | SimdLevel::Avx512 => cfg!(target_arch = "x86_64"),
    };
    same_family.then(|| {
        avail
            .into_iter()
            .rfind(|&l| l <= cap)
            .unwrap_or(SimdLevel::Scalar)
    })
}

/// 0: not decided yet; else [`SimdLevel::code`] of the active level.
static ACTIVE: AtomicU8 = AtomicU8::new(0);

fn from_env() -> SimdLevel {
    let Ok(v) = std::env::var("LASESOM_SIMD") else {
        return best_level();
    };
    match SimdLevel::parse(&v).and_then(capped) {
        Some(l) => l,
        None => {
            eprintln!(
                "lasesom: LASESOM_SIMD={v:?} is not one of scalar|avx2|avx512|neon for this \
                 CPU's architecture; using the best available level ({})",
                best_level()
            );
            best_level()
        }
    }
}

/// The level the kernels run at now.
pub fn active_level() -> SimdLevel {
    match ACTIVE.load(Ordering::Relaxed) {
        0 => {
            let l = from_env();
            // another thread may have decided meanwhile (same answer, or a cap
            // set in process): keep theirs
            match ACTIVE.compare_exchange(0, l.code(), Ordering::Relaxed, Ordering::Relaxed) {
                Ok(_) => l,
                Err(c) => SimdLevel::from_code(c),
            }
        }
        c => SimdLevel::from_code(c),
    }
}

/// Caps the kernels' level for the whole process (`None`: back to the
/// `LASESOM_SIMD` / best-available choice) and returns the level now active.
/// A cap from another architecture (`Neon` on x86-64) leaves the best level.
///
/// Every level computes the same function (up to the summation order and
/// fused multiply-adds); the cap exists to test and measure each level.
pub fn set_level_cap(cap: Option<SimdLevel>) -> SimdLevel {
    let l = match cap {
        None => from_env(),
        Some(c) => capped(c).unwrap_or_else(best_level),
    };
    ACTIVE.store(l.code(), Ordering::Relaxed);
    l
}

/// Runs `op` compiled for the active level ([`active_level`]): the entry point
/// of kernels written against [`pulp::Simd`] in other crates of the workspace.
#[inline]
pub fn dispatch<Op: pulp::WithSimd>(op: Op) -> Op::Output {
    Isa::current().dispatch(op)
}

/// Runs `op` compiled for `level` (scalar code if the CPU lacks it).
#[inline]
pub fn dispatch_at<Op: pulp::WithSimd>(level: SimdLevel, op: Op) -> Op::Output {
    Isa::of(level).dispatch(op)
}

/// A kernel level resolved to its `pulp` token: resolve once ([`Isa::current`],
/// [`Isa::of`]), then dispatch many kernels on it without reading the level again.
#[derive(Clone, Copy, Debug)]
pub enum Isa {
    /// Portable code.
    Scalar,
    /// AVX2 + FMA.
    #[cfg(target_arch = "x86_64")]
    V3(pulp::x86::V3),
    /// AVX-512.
    #[cfg(target_arch = "x86_64")]
    V4(pulp::x86::V4),
    /// NEON.
    #[cfg(target_arch = "aarch64")]
    Neon(pulp::aarch64::Neon),
}

impl Isa {
    /// The token of [`active_level`].
    #[inline]
    pub fn current() -> Self {
        Self::of(active_level())
    }

    /// The token of `level` (scalar if the CPU lacks it).
    pub fn of(level: SimdLevel) -> Self {
        match level {
            #[cfg(target_arch = "x86_64")]
            SimdLevel::Avx512 => pulp::x86::V4::try_new().map_or(Isa::Scalar, Isa::V4),
            #[cfg(target_arch = "x86_64")]
            SimdLevel::Avx2 => pulp::x86::V3::try_new().map_or(Isa::Scalar, Isa::V3),
            #[cfg(target_arch = "aarch64")]
            SimdLevel::Neon => pulp::aarch64::Neon::try_new().map_or(Isa::Scalar, Isa::Neon),
            _ => Isa::Scalar,
        }
    }

    /// Runs `op` compiled for this instruction set.
    #[inline(always)]
    pub fn dispatch<Op: pulp::WithSimd>(self, op: Op) -> Op::Output {
        use pulp::Simd;
        match self {
            Isa::Scalar => Simd::vectorize(pulp::Scalar::new(), op),
            #[cfg(target_arch = "x86_64")]
            Isa::V3(s) => Simd::vectorize(s, op),
            #[cfg(target_arch = "x86_64")]
            Isa::V4(s) => Simd::vectorize(s, op),
            #[cfg(target_arch = "aarch64")]
            Isa::Neon(s) => Simd::vectorize(s, op),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_caps_are_ceilings() {
        for l in [
            SimdLevel::Scalar,
            SimdLevel::Avx2,
            SimdLevel::Avx512,
            SimdLevel::Neon,
        ] {
            assert_eq!(SimdLevel::parse(l.name()), Some(l));
        }
        assert_eq!(SimdLevel::parse(" AVX2 "), Some(SimdLevel::Avx2));
        assert_eq!(SimdLevel::parse("sse"), None);
        assert_eq!(capped(SimdLevel::Scalar), Some(SimdLevel::Scalar));
        let best = best_level();
        #[cfg(target_arch = "x86_64")]
        {
            assert_eq!(capped(SimdLevel::Neon), None);
            assert_eq!(capped(SimdLevel::Avx512), Some(best));
            let want = if pulp::x86::V3::is_available() {
                SimdLevel::Avx2
            } else {
                SimdLevel::Scalar
            };
            assert_eq!(capped(SimdLevel::Avx2), Some(want));
        }
        #[cfg(target_arch = "aarch64")]
        {
            assert_eq!(capped(SimdLevel::Avx2), None);
            assert_eq!(capped(SimdLevel::Neon), Some(best));
        }
        let _ = best;
    }
}

/// A measured FMA throughput of this machine at the active level
/// ([`fma_peak`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FmaPeak {
    /// The level measured.
    pub level: SimdLevel,
    /// Threads that ran the loop at once.
    pub threads: usize,
    /// All threads together, `f32`, GFLOP/s (an FMA counts 2).
    pub f32_gflops: f64,
    /// All threads together, `f64`, GFLOP/s.
    pub f64_gflops: f64,
    /// `f32` GFLOP/s per second of CPU time (the threads' own CPU time, from
    /// `/proc/thread-self/schedstat`; wall time where that is missing): one
    /// core's peak, unaffected by other processes taking turns on the cores.
    pub f32_gflops_per_cpu_s: f64,
    /// `f64` GFLOP/s per second of CPU time.
    pub f64_gflops_per_cpu_s: f64,
}

/// CPU seconds of the calling thread (`/proc/thread-self/schedstat`), if known.
fn thread_cpu_s() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    Some(s.split_whitespace().next()?.parse::<f64>().ok()? * 1e-9)
}

/// Independent FMA chains of the peak loop (≥ latency × FMA ports: 4–5 × 2 on
/// current x86 cores; fits the 16 AVX2 registers).
const PEAK_CHAINS: usize = 12;

struct PeakLoop<T> {
    iters: usize,
    x: T,
}

macro_rules! peak_loop {
    ($t:ty, $splat:ident, $fma:ident, $lanes:ident, $reduce:ident, $add:ident) => {
        impl pulp::WithSimd for PeakLoop<$t> {
            type Output = ($t, usize);
            #[inline(always)]
            fn with_simd<S: pulp::Simd>(self, s: S) -> ($t, usize) {
                let a = s.$splat(std::hint::black_box(0.999_999));
                let b = s.$splat(std::hint::black_box(1e-7));
                let mut acc = [s.$splat(self.x); PEAK_CHAINS];
                for _ in 0..self.iters {
                    for x in &mut acc {
                        *x = s.$fma(*x, a, b);
                    }
                }
                let mut t = acc[0];
                for &x in &acc[1..] {
                    t = s.$add(t, x);
                }
                (s.$reduce(t), 2 * S::$lanes * PEAK_CHAINS * self.iters)
            }
        }
    };
}
peak_loop!(
    f32,
    splat_f32s,
    mul_add_e_f32s,
    F32_LANES,
    reduce_sum_f32s,
    add_f32s
);
peak_loop!(
    f64,
    splat_f64s,
    mul_add_e_f64s,
    F64_LANES,
    reduce_sum_f64s,
    add_f64s
);

/// Measures the FMA peak of the current rayon pool's threads at the active
/// level: every thread runs a register-only loop of independent fused
/// multiply-adds at once for about `seconds` per precision. Per wall second
/// (all threads) that is the FLOP/s the box gave this process (on a shared box,
/// what the others leave); per CPU second it is one core's FMA peak at the clock
/// the cores really run at (`peak = cores × FMA units × lanes × 2 × GHz`,
/// measured instead of guessing the clock).
pub fn fma_peak(seconds: f64) -> FmaPeak {
    let isa = Isa::current();
    let threads = rayon::current_num_threads();
    /// (all threads per wall second, per CPU second) in GFLOP/s
    fn run<T: Copy + Send + Sync>(isa: Isa, seconds: f64, x: T) -> (f64, f64)
    where
        PeakLoop<T>: pulp::WithSimd<Output = (T, usize)>,
    {
        // calibrate the iterations to ≈ seconds on one thread, then run on all
        let mut iters = 1 << 12;
        loop {
            let t = std::time::Instant::now();
            std::hint::black_box(isa.dispatch(PeakLoop { iters, x }));
            let dt = t.elapsed().as_secs_f64();
            if dt > seconds / 8.0 || iters > 1 << 34 {
                iters = ((iters as f64) * seconds / dt.max(1e-9)) as usize;
                break;
            }
            iters *= 4;
        }
        let t = std::time::Instant::now();
        let per: Vec<(usize, f64)> = rayon::broadcast(|_| {
            let (c0, w0) = (thread_cpu_s(), std::time::Instant::now());
            let (v, f) = isa.dispatch(PeakLoop { iters, x });
            std::hint::black_box(v);
            let wall = w0.elapsed().as_secs_f64();
            let cpu = match (c0, thread_cpu_s()) {
                (Some(a), Some(b)) if b > a => b - a,
                _ => wall,
            };
            (f, cpu)
        });
        let wall = t.elapsed().as_secs_f64();
        let flops: usize = per.iter().map(|p| p.0).sum();
        let cpu: f64 = per.iter().map(|p| p.1).sum();
        (flops as f64 / wall / 1e9, flops as f64 / cpu / 1e9)
    }
    let (f32_gflops, f32_gflops_per_cpu_s) = run(isa, seconds, 1.0f32);
    let (f64_gflops, f64_gflops_per_cpu_s) = run(isa, seconds, 1.0f64);
    FmaPeak {
        level: active_level(),
        threads,
        f32_gflops,
        f64_gflops,
        f32_gflops_per_cpu_s,
        f64_gflops_per_cpu_s,
    }
}
