//! Small-batch evaluation of an [`Mlp`](crate::Mlp) with weights packed once, in
//! `f64` or `f32` ([`PackedMlp`]): the hot path of the geodesic solver (decode a
//! curve of 10–50 codes and pull a cotangent back, thousands of times).
//!
//! # Why
//! A general GEMM (the `gemm` crate) packs its right-hand side on every call; for
//! the PointNet decoder's `512 → 1536` layer that is a copy of the whole weight
//! matrix per product, which dominates when the batch has only 10–50 rows. Here
//! every `Linear` layer's weights are packed **once**, into column panels of
//! `NR` columns (`NR` = two SIMD vectors), in the two layouts the two sweeps need:
//! `Wᵀ` (forward, `y = x Wᵀ`) and `W` (pullback, `g_in = g_out W`). One
//! register-tiled micro-kernel source ([`tile`], written against
//! [`pulp::Simd`]) is compiled for every instruction set and picked at run time
//! ([`lasesom_kernels::simd`]): `R` rows × 2 vectors, `R ≤ 14` on the 32-register AVX-512
//! and NEON files (28 accumulators), `R ≤ 6` on AVX2 and scalar (12 of 16
//! registers), one broadcast per row and two vector loads per step of the
//! contraction; it streams a panel while the batch rows stay in L1. The left-hand
//! side is read in place (row-major, no copy). A decode + pullback of a batch of
//! ≥ 24 rows through a big network runs as **one** fork-join
//! ([`PackedMlp::sweep`]), not one per product: up to 128 rows every layer is
//! split by output columns among the team with a barrier per layer
//! ([`panels`]: each weight streamed by one thread, against all the rows);
//! bigger batches go in one row block per thread (each helper keeps its block
//! from the forward sweep to the backward one, waiting for the cotangent in
//! between). Smaller batches split each big enough product across the rayon
//! pool by panels, so each thread streams only its share of the weights. The
//! weights' next block is prefetched into L2 while a block is in use
//! ([`Real::PREFETCH`]). Either way a row's value does not depend on the batch:
//! every output is summed in the same order.
//!
//! # Choice of kernel
//! One portable tile replaces both an AVX-512-only tile and the scalar fallback
//! that CPUs without AVX-512 (AMD EPYC with AVX2+FMA, the project's CI box) ran
//! before. A `gemm` call packs the weights on every product, so on these
//! small-batch shapes the tile, which packs them once, is ahead of the `gemm`
//! crate's kernels; on AVX-512 it is the same loop with the same tile shape. Full
//! Jacobians stay on the `gemm` crate, which was measured faster for them than a
//! Jacobian on the packed weights (the tangents as rows). The measurements (old
//! and new kernels alternated in one window, `benches/eval.rs`) are in
//! `docs/benchmarks.md`, "lasesom-nn: the packed small-batch kernels".
//!
//! # Precision
//! `f64` packs evaluate the same function as [`Mlp::forward`](crate::Mlp::forward)
//! (same `f64` operations; only the summation order of each dot product differs,
//! ≈1e-16 relative). `f32` packs round the weights, activations and derivatives to
//! `f32` and accumulate in `f32` (relative error ≈1e-7 per layer; the sigmoid uses
//! a vectorised `exp` with relative error < 2e-7). Inputs and outputs are `f64`.

use std::ops::{Add, AddAssign, Mul};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Condvar, Mutex, OnceLock, PoisonError};
use std::time::{Duration, Instant};

use pulp::Simd;
use rayon::prelude::*;

use lasesom_kernels::simd::Isa;

mod panels;

/// Pointwise nonlinearities (shared with [`crate::mlp`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum ActFn {
    Relu,
    Sigmoid,
    Tanh,
    Leaky(f64),
}

/// The scalar types a [`PackedMlp`] evaluates in, with the vector operations
/// of the one kernel source ([`tile`]) for every instruction set `S`.
pub(crate) trait Real:
    Copy
    + Default
    + Send
    + Sync
    + Add<Output = Self>
    + Mul<Output = Self>
    + AddAssign
    + std::fmt::Debug
    + 'static
{
    /// Columns per packed panel: a multiple of every level's tile width
    /// (two vectors: 32 / 16 / 8 / 2 `f32` columns on AVX-512 / AVX2 / NEON /
    /// scalar).
    const NR: usize;
    /// Whether the tiles prefetch the next block of weights into L2 (for packed
    /// weights of at least [`PREFETCH_MIN_BYTES`]). Measured on the AVX2 EPYC
    /// (one thread, prefetch off / on alternated 40 times, medians): `f64`
    /// 26 × 512 × 1536 +10–29 %, 52 × 512 × 1536 +8 %, a 256 × 512 layer
    /// (1 MB) −6 % (hence the size floor); `f32` within ±3 % on the big layers
    /// and down to −9 % at 12 rows, so `f32` does not prefetch.
    const PREFETCH: bool;
    /// A vector of `Self` on instruction set `S`.
    type V<S: Simd>: Copy;
    fn from_f64(x: f64) -> Self;
    fn to_f64(self) -> f64;
    /// `v ← f(v)` and, when given, `d ← f'(v)` (pre-activation `v`).
    fn activate(f: ActFn, v: &mut [Self], d: Option<&mut [Self]>);
    /// Lanes of [`Real::V`].
    fn lanes<S: Simd>() -> usize;
    fn splat<S: Simd>(s: S, x: Self) -> Self::V<S>;
    /// `a · b + c`, fused where the instruction set has FMA.
    fn fma<S: Simd>(s: S, a: Self::V<S>, b: Self::V<S>, c: Self::V<S>) -> Self::V<S>;
    fn vadd<S: Simd>(s: S, a: Self::V<S>, b: Self::V<S>) -> Self::V<S>;
    /// The first `n ≤ lanes` values at `p` (the rest zero; nothing past them read).
    ///
    /// # Safety
    /// `p` points to `n` readable values.
    unsafe fn load_n<S: Simd>(s: S, p: *const Self, n: usize) -> Self::V<S>;
    /// Writes the first `n ≤ lanes` lanes of `x` to `p` (nothing past them).
    ///
    /// # Safety
    /// `p` points to `n` writable values.
    unsafe fn store_n<S: Simd>(s: S, p: *mut Self, n: usize, x: Self::V<S>);
}

/// A full unaligned vector load.
///
/// # Safety
/// `p` points to `lanes` readable values.
#[inline(always)]
unsafe fn load<S: Simd, T: Real>(p: *const T) -> T::V<S> {
    // SAFETY: caller's contract; `V<S>` is a plain array of lanes `T`.
    unsafe { p.cast::<T::V<S>>().read_unaligned() }
}

/// A full unaligned vector store.
///
/// # Safety
/// `p` points to `lanes` writable values.
#[inline(always)]
unsafe fn store<S: Simd, T: Real>(p: *mut T, x: T::V<S>) {
    // SAFETY: caller's contract.
    unsafe { p.cast::<T::V<S>>().write_unaligned(x) }
}

/// Most rows of a register tile on `S`: `2 · R` accumulators plus two panel
/// vectors and a broadcast fit its registers (14 on the 32-register AVX-512 and
/// NEON files, 6 on the 16 AVX2 / scalar registers).
#[inline(always)]
pub(crate) fn max_rows<S: Simd>() -> usize {
    if S::REGISTER_COUNT >= 32 {
        14
    } else {
        6
    }
}

/// The register tile, one source for every instruction set: `C[r][c] (+)= Σ_k
/// A[r][k] · panel[k][c]` for `r < R`, `c < nc ≤ V · lanes`, summed in
/// increasing `k` (one broadcast per row and `V` panel loads per step).
///
/// # Safety
/// `a` points to an `R × p` block packed by rows of the tile (`A[r][k]` at
/// `a[k · R + r]`, [`pack_rows`]); `panel` to `p` rows of stride `ldp` holding
/// `V · lanes` readable values each; `c` to `R` rows of stride `ldc` with `nc`
/// writable values each.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn tile<S: Simd, T: Real, const R: usize, const V: usize>(
    s: S,
    a: *const T,
    panel: *const T,
    ldp: usize,
    p: usize,
    c: *mut T,
    ldc: usize,
    nc: usize,
    accumulate: bool,
) {
    let l = T::lanes::<S>();
    let zero = T::splat(s, T::default());
    let mut acc = [[zero; V]; R];
    for k in 0..p {
        let mut b = [zero; V];
        for (v, bv) in b.iter_mut().enumerate() {
            // SAFETY: panel row k has V · lanes values.
            *bv = unsafe { load::<S, T>(panel.add(k * ldp + v * l)) };
        }
        for (r, acc_r) in acc.iter_mut().enumerate() {
            // SAFETY: the packed block holds R values per k < p.
            let av = T::splat(s, unsafe { *a.add(k * R + r) });
            for (x, &bv) in acc_r.iter_mut().zip(&b) {
                *x = T::fma(s, av, bv, *x);
            }
        }
    }
    // SAFETY: forwarded (C's rows and columns).
    unsafe { store_tile::<S, T, R, V>(s, &acc, c, ldc, nc, accumulate) }
}

/// Writes (or adds) a tile's accumulators to `C`.
///
/// # Safety
/// `c` points to `R` rows of stride `ldc` with `nc ≤ V · lanes` writable values.
#[inline(always)]
unsafe fn store_tile<S: Simd, T: Real, const R: usize, const V: usize>(
    s: S,
    acc: &[[T::V<S>; V]; R],
    c: *mut T,
    ldc: usize,
    nc: usize,
    accumulate: bool,
) {
    let l = T::lanes::<S>();
    for (r, acc_r) in acc.iter().enumerate() {
        for (v, &x) in acc_r.iter().enumerate() {
            let col = v * l;
            if col >= nc {
                break;
            }
            let left = (nc - col).min(l);
            // SAFETY: row r of C has nc writable values; `left` of them from col.
            unsafe {
                let dst = c.add(r * ldc + col);
                if left == l {
                    let x = if accumulate {
                        T::vadd(s, x, load::<S, T>(dst))
                    } else {
                        x
                    };
                    store::<S, T>(dst, x);
                } else {
                    let x = if accumulate {
                        T::vadd(s, x, T::load_n(s, dst, left))
                    } else {
                        x
                    };
                    T::store_n(s, dst, left, x);
                }
            }
        }
    }
}

/// Vectors per tile row (the tile is `R × 2` vectors on every level).
pub(crate) const TILE_V: usize = 2;

/// [`tile`] with `mr ∈ 1..=14` rows.
///
/// # Safety
/// As [`tile`] with `R = mr`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(crate) unsafe fn tile_rows<S: Simd, T: Real>(
    s: S,
    mr: usize,
    a: *const T,
    panel: *const T,
    ldp: usize,
    p: usize,
    c: *mut T,
    ldc: usize,
    nc: usize,
    accumulate: bool,
) {
    macro_rules! go {
        ($($r:literal)*) => {
            match mr {
                // SAFETY: forwarded.
                $($r => unsafe { tile::<S, T, $r, TILE_V>(s, a, panel, ldp, p, c, ldc, nc, accumulate) },)*
                _ => unreachable!("tile rows must be 1..=14"),
            }
        };
    }
    go!(1 2 3 4 5 6 7 8 9 10 11 12 13 14)
}

/// The row groups of the tiles for `m` rows, at most `max` rows each, as equal
/// as can be (26 rows by 6: 6, 5, 5, 5, 5): `(first row, rows)`, in order.
#[inline(always)]
pub(crate) fn row_groups(m: usize, max: usize) -> impl Iterator<Item = (usize, usize)> {
    let g = m.div_ceil(max).max(1);
    let (base, extra) = (m / g, m % g);
    (0..g).map(move |i| (i * base + i.min(extra), base + usize::from(i < extra)))
}

/// Packs the row-major `m × p` matrix `a` by the row groups of [`row_groups`]
/// into `out`: group `(r0, mr)` starts at `r0 · p` and holds `A[r0 + r][k]` at
/// `k · mr + r`, so that a tile's broadcasts read one contiguous stream.
pub(crate) fn pack_rows<T: Real>(a: &[T], m: usize, p: usize, max: usize, out: &mut Vec<T>) {
    out.clear();
    out.resize(m * p, T::default());
    for (r0, mr) in row_groups(m, max) {
        let dst = &mut out[r0 * p..(r0 + mr) * p];
        for r in 0..mr {
            let src = &a[(r0 + r) * p..(r0 + r + 1) * p];
            for (k, &x) in src.iter().enumerate() {
                dst[k * mr + r] = x;
            }
        }
    }
}

/// The most rows of a tile at the instruction set it is dispatched to.
pub(crate) struct MaxRows;

impl pulp::WithSimd for MaxRows {
    type Output = usize;
    #[inline(always)]
    fn with_simd<S: Simd>(self, _: S) -> usize {
        max_rows::<S>()
    }
}

/// Panels `j0..j1` of `C (+)= A · B` ([`gemm_packed`]) on one thread, compiled
/// for the instruction set it is dispatched to, with `A` packed by
/// [`pack_rows`] in row groups of at most `max` rows (the level's
/// [`max_rows`]). `c` points to column `j0 · NR` of row 0 of `C` (row stride
/// `ldc`). Panels are taken `group` at a time, each contraction block of the
/// group's panels before the next block (so a block of `A` is reused across
/// the group); the block of the weights that comes next is prefetched into L2
/// while a block is in use.
struct PanelJob<'a, T> {
    ap: &'a [T],
    m: usize,
    max: usize,
    b: &'a Packed<T>,
    c: SendPtr<T>,
    ldc: usize,
    accumulate: bool,
    j0: usize,
    j1: usize,
    group: usize,
}

impl<T: Real> pulp::WithSimd for PanelJob<'_, T> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: Simd>(self, s: S) {
        assert!(self.max == max_rows::<S>() && self.ap.len() == self.m * self.b.p);
        assert!(self.group > 0 && self.j1 <= self.b.panels());
        // SAFETY: `ap` is A packed with this level's row groups (asserted).
        unsafe { self.run::<S>(s) }
    }
}

impl<T: Real> PanelJob<'_, T> {
    /// The panels `j0..j1`.
    ///
    /// # Safety
    /// `ap` is A packed by [`pack_rows`] with `max = max_rows::<S>()`;
    /// `self.c` points to the `m` rows (stride `ldc`) of the output's columns
    /// `j0 · NR ..` (`min(n, j1 · NR) − j0 · NR` of them), which only this job
    /// writes.
    #[inline(always)]
    unsafe fn run<S: Simd>(&self, s: S) {
        let (p, nr) = (self.b.p, T::NR);
        let prefetch =
            T::PREFETCH && self.b.data.len() * std::mem::size_of::<T>() >= PREFETCH_MIN_BYTES;
        for g0 in (self.j0..self.j1).step_by(self.group) {
            let g1 = (g0 + self.group).min(self.j1);
            for k0 in (0..p).step_by(KC) {
                for j in g0..g1 {
                    // the block processed after (j, k0), prefetched meanwhile
                    let next = if j + 1 < g1 {
                        (j + 1, k0)
                    } else if k0 + KC < p {
                        (g0, k0 + KC)
                    } else {
                        (g1, 0)
                    };
                    let ahead = prefetch
                        .then(|| (next.0 * p + next.1) * nr..(next.0 * p + next.1 + KC) * nr);
                    // SAFETY: forwarded (block (j, k0) of a panel of this job).
                    unsafe { self.block::<S>(s, j, k0, ahead) };
                }
            }
        }
    }

    /// Contraction block `k0..k0 + KC` of panel `j` for every row group, with
    /// the weights `ahead`, if any (indices into the packed data, clipped to
    /// it), prefetched in shares before the tiles.
    ///
    /// # Safety
    /// As [`PanelJob::run`], `j0 ≤ j < j1`.
    #[inline(always)]
    unsafe fn block<S: Simd>(
        &self,
        s: S,
        j: usize,
        k0: usize,
        ahead: Option<std::ops::Range<usize>>,
    ) {
        let (m, p, n, nr, max, ap) = (self.m, self.b.p, self.b.n, T::NR, self.max, self.ap);
        let w = TILE_V * T::lanes::<S>();
        debug_assert_eq!(nr % w, 0);
        let nc = (n - j * nr).min(nr);
        let kc = (p - k0).min(KC);
        let panel = &self.b.data[j * p * nr..(j + 1) * p * nr];
        let data = &self.b.data;
        let ahead = ahead.map_or(0..0, |a| a.start.min(data.len())..a.end.min(data.len()));
        let line = (64 / std::mem::size_of::<T>()).max(1);
        let lines = ahead.len().div_ceil(line);
        let tiles = m.div_ceil(max).max(1) * nc.div_ceil(w);
        let mut t = 0;
        for (r0, mr) in row_groups(m, max) {
            for col in (0..nc).step_by(w) {
                if lines > 0 {
                    for l in t * lines / tiles..(t + 1) * lines / tiles {
                        lasesom_kernels::prefetch(
                            &data[ahead.start + l * line],
                            lasesom_kernels::Prefetch::L2,
                        );
                    }
                }
                t += 1;
                // SAFETY: group (r0, mr) of the packed A starts at r0·p and
                // holds mr values per k, k0 + kc ≤ p; the panel has p rows of NR
                // values, w of them from col; C rows r0..r0+mr, columns
                // (j − j0)·NR + col.. (nc − col of them) are in bounds (stride
                // ldc) and written by this job only.
                unsafe {
                    tile_rows::<S, T>(
                        s,
                        mr,
                        ap.as_ptr().add(r0 * p + k0 * mr),
                        panel.as_ptr().add(k0 * nr + col),
                        nr,
                        kc,
                        self.c.ptr().add(r0 * self.ldc + (j - self.j0) * nr + col),
                        self.ldc,
                        (nc - col).min(w),
                        self.accumulate || k0 > 0,
                    );
                }
            }
        }
    }
}

/// Packed weights of at least this size are prefetched ([`Real::PREFETCH`];
/// smaller ones stay in L2 between products).
const PREFETCH_MIN_BYTES: usize = 2 << 20;

/// Implements [`Real`]'s vector operations for `$t` with pulp's `$x` ops.
macro_rules! real_vec_ops {
    ($t:ty, $vs:ident, $lanes:ident, $splat:ident, $fma:ident, $add:ident, $mask:ident,
     $mload:ident, $mstore:ident, $mt:ty) => {
        type V<S: Simd> = S::$vs;
        #[inline(always)]
        fn lanes<S: Simd>() -> usize {
            S::$lanes
        }
        #[inline(always)]
        fn splat<S: Simd>(s: S, x: $t) -> S::$vs {
            s.$splat(x)
        }
        #[inline(always)]
        fn fma<S: Simd>(s: S, a: S::$vs, b: S::$vs, c: S::$vs) -> S::$vs {
            s.$fma(a, b, c)
        }
        #[inline(always)]
        fn vadd<S: Simd>(s: S, a: S::$vs, b: S::$vs) -> S::$vs {
            s.$add(a, b)
        }
        #[inline(always)]
        unsafe fn load_n<S: Simd>(s: S, p: *const $t, n: usize) -> S::$vs {
            // SAFETY: the mask covers the n readable values only.
            unsafe { s.$mload(s.$mask(0, n as $mt), p) }
        }
        #[inline(always)]
        unsafe fn store_n<S: Simd>(s: S, p: *mut $t, n: usize, x: S::$vs) {
            // SAFETY: the mask covers the n writable values only.
            unsafe { s.$mstore(s.$mask(0, n as $mt), p, x) }
        }
    };
}

impl Real for f64 {
    const NR: usize = 16;
    const PREFETCH: bool = true;
    fn from_f64(x: f64) -> Self {
        x
    }
    fn to_f64(self) -> f64 {
        self
    }
    fn activate(f: ActFn, v: &mut [f64], d: Option<&mut [f64]>) {
        activate_f64(f, v, d)
    }
    real_vec_ops!(
        f64,
        f64s,
        F64_LANES,
        splat_f64s,
        mul_add_e_f64s,
        add_f64s,
        mask_between_m64s,
        mask_load_ptr_f64s,
        mask_store_ptr_f64s,
        u64
    );
}

impl Real for f32 {
    const NR: usize = 32;
    const PREFETCH: bool = false;
    fn from_f64(x: f64) -> Self {
        x as f32
    }
    fn to_f64(self) -> f64 {
        f64::from(self)
    }
    fn activate(f: ActFn, v: &mut [f32], d: Option<&mut [f32]>) {
        activate_f32(f, v, d)
    }
    real_vec_ops!(
        f32,
        f32s,
        F32_LANES,
        splat_f32s,
        mul_add_e_f32s,
        add_f32s,
        mask_between_m32s,
        mask_load_ptr_f32s,
        mask_store_ptr_f32s,
        u32
    );
}

/// σ(x) and σ'(x) in `f64`, accurate for large |x| (no `1 − σ` cancellation).
#[inline]
pub(crate) fn sigmoid_and_deriv(x: f64) -> (f64, f64) {
    let e = (-x.abs()).exp();
    let r = 1.0 / (1.0 + e);
    let y = if x >= 0.0 { r } else { e * r };
    (y, e * r * r)
}

/// `$name(v, d)`: `v ← σ(v)` and, when given, `d ← σ'(v)`, with the point
/// function `$point` (branch-free, so the loop vectorises), compiled for the
/// active SIMD level ([`Isa::current`]).
macro_rules! sigmoid_slice {
    ($name:ident, $t:ty, $point:ident) => {
        fn $name(v: &mut [$t], d: Option<&mut [$t]>) {
            struct Job<'a>(&'a mut [$t], Option<&'a mut [$t]>);
            impl pulp::WithSimd for Job<'_> {
                type Output = ();
                #[inline(always)]
                fn with_simd<S: Simd>(self, _: S) {
                    match self.1 {
                        Some(d) => self
                            .0
                            .iter_mut()
                            .zip(d)
                            .for_each(|(x, d)| (*x, *d) = $point(*x)),
                        None => self.0.iter_mut().for_each(|x| *x = $point(*x).0),
                    }
                }
            }
            Isa::current().dispatch(Job(v, d))
        }
    };
}

/// `f64` activations: the vectorised sigmoid, the others as [`crate::Mlp`]
/// evaluates them.
fn activate_f64(f: ActFn, v: &mut [f64], d: Option<&mut [f64]>) {
    match (f, d) {
        (ActFn::Sigmoid, d) => sigmoid_slice_f64(v, d),
        (f, None) => f.apply(v),
        (f, Some(d)) => f.apply_with_deriv(v, d),
    }
}

/// `e^x` for `x ≤ 0` in `f64` (Cody–Waite reduction with a two-part `ln 2`,
/// degree-13 Taylor polynomial — truncation < 1e-17 on `|r| ≤ ln2/2` — and the
/// exponent by bit assembly): within a few ulp of `f64::exp` for `x ≥ −708`,
/// and ≈2⁻¹⁰²² (instead of a subnormal or 0) below. Branch-free, so loops over
/// it vectorise.
#[inline(always)]
fn exp_nonpos_f64(x: f64) -> f64 {
    const LOG2E: f64 = std::f64::consts::LOG2_E;
    // fdlibm's split of ln 2 (the high part has 32 trailing zero bits)
    const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
    const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
    // adding 1.5·2⁵² rounds x·log₂e to an integer (ties to even) held in the low
    // mantissa bits: no float → int conversion, which would not vectorise
    const SHIFT: f64 = 6_755_399_441_055_744.0;
    let x = x.max(-708.0);
    let t = x * LOG2E + SHIFT;
    let n = t - SHIFT;
    let r = (x - n * LN2_HI) - n * LN2_LO;
    // 1/k! for k = 13 … 2
    const C: [f64; 12] = [
        1.0 / 6_227_020_800.0,
        1.0 / 479_001_600.0,
        1.0 / 39_916_800.0,
        1.0 / 3_628_800.0,
        1.0 / 362_880.0,
        1.0 / 40_320.0,
        1.0 / 5_040.0,
        1.0 / 720.0,
        1.0 / 120.0,
        1.0 / 24.0,
        1.0 / 6.0,
        0.5,
    ];
    let mut p = C[0];
    for &c in &C[1..] {
        p = p * r + c;
    }
    p = p * r + 1.0;
    p = p * r + 1.0;
    // the integer n = t − SHIFT read off the bits (|n| ≤ 1022 < 2⁵¹)
    let scale = f64::from_bits(t.to_bits().wrapping_sub(SHIFT.to_bits()).wrapping_add(1023) << 52);
    p * scale
}

#[inline(always)]
fn sigmoid_f64_fast(x: f64) -> (f64, f64) {
    let e = exp_nonpos_f64(-x.abs());
    let r = 1.0 / (1.0 + e);
    let y = if x >= 0.0 { r } else { e * r };
    (y, e * r * r)
}

sigmoid_slice!(sigmoid_slice_f64, f64, sigmoid_f64_fast);

/// `e^x` for `x ≤ 0` in `f32` (Cody–Waite reduction, degree-7 Taylor polynomial,
/// exponent by bit assembly): relative error < 2e-7 for `x ≥ −87`, and ≤ 2⁻¹²⁵
/// (instead of 0 or a subnormal) below. Written branch-free so that loops over it
/// vectorise.
#[inline(always)]
fn exp_nonpos_f32(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_145_75;
    const LN2_LO: f32 = 1.428_606_8e-6;
    // adding 1.5·2²³ rounds x·log₂e to an integer (ties to even) held in the low
    // mantissa bits: no float → int conversion, which would not vectorise
    const SHIFT: f32 = 12_582_912.0;
    let x = x.max(-87.0);
    let t = x * LOG2E + SHIFT;
    let n = t - SHIFT;
    let r = (x - n * LN2_HI) - n * LN2_LO;
    let mut p = 1.0 / 5040.0;
    p = p * r + 1.0 / 720.0;
    p = p * r + 1.0 / 120.0;
    p = p * r + 1.0 / 24.0;
    p = p * r + 1.0 / 6.0;
    p = p * r + 0.5;
    p = p * r + 1.0;
    p = p * r + 1.0;
    // the integer n = t − SHIFT read off the bits (|n| ≤ 126 < 2²²)
    let scale = f32::from_bits(t.to_bits().wrapping_sub(SHIFT.to_bits()).wrapping_add(127) << 23);
    p * scale
}

#[inline(always)]
fn sigmoid_f32(x: f32) -> (f32, f32) {
    let e = exp_nonpos_f32(-x.abs());
    let r = 1.0 / (1.0 + e);
    let y = if x >= 0.0 { r } else { e * r };
    (y, e * r * r)
}

sigmoid_slice!(sigmoid_slice_f32, f32, sigmoid_f32);

fn activate_f32(f: ActFn, v: &mut [f32], d: Option<&mut [f32]>) {
    match (f, d) {
        (ActFn::Sigmoid, d) => sigmoid_slice_f32(v, d),
        (ActFn::Relu, None) => v
            .iter_mut()
            .for_each(|x| *x = if *x > 0.0 { *x } else { 0.0 }),
        (ActFn::Leaky(s), None) => {
            let s = s as f32;
            v.iter_mut()
                .for_each(|x| *x = if *x > 0.0 { *x } else { s * *x })
        }
        (ActFn::Tanh, None) => v.iter_mut().for_each(|x| *x = x.tanh()),
        (ActFn::Relu, Some(d)) => v.iter_mut().zip(d).for_each(|(x, d)| {
            (*x, *d) = if *x > 0.0 { (*x, 1.0) } else { (0.0, 0.0) };
        }),
        (ActFn::Leaky(s), Some(d)) => {
            let s = s as f32;
            v.iter_mut().zip(d).for_each(|(x, d)| {
                (*x, *d) = if *x > 0.0 { (*x, 1.0) } else { (s * *x, s) };
            })
        }
        (ActFn::Tanh, Some(d)) => v.iter_mut().zip(d).for_each(|(x, d)| {
            let y = x.tanh();
            (*x, *d) = (y, 1.0 - y * y);
        }),
    }
}

/// A `p × n` right-hand side packed into `⌈n / NR⌉` column panels, each `p × NR`
/// contiguous (zero-padded past column `n`).
#[derive(Clone, Debug)]
pub(crate) struct Packed<T> {
    data: Vec<T>,
    p: usize,
    n: usize,
}

impl<T: Real> Packed<T> {
    /// Packs `B` with entries `get(k, j)`, `k < p`, `j < n`.
    pub fn new(p: usize, n: usize, get: impl Fn(usize, usize) -> f64) -> Self {
        let nr = T::NR;
        let panels = n.div_ceil(nr);
        let mut data = vec![T::default(); panels * p * nr];
        for j in 0..panels {
            for k in 0..p {
                let row = &mut data[(j * p + k) * nr..(j * p + k + 1) * nr];
                for (c, x) in row.iter_mut().enumerate() {
                    let col = j * nr + c;
                    if col < n {
                        *x = T::from_f64(get(k, col));
                    }
                }
            }
        }
        Self { data, p, n }
    }

    fn panels(&self) -> usize {
        self.n.div_ceil(T::NR)
    }
}

/// A raw pointer that may cross threads (writes go to disjoint column or row
/// ranges).
#[derive(Clone, Copy)]
pub(crate) struct SendPtr<T>(pub(crate) *mut T);
// SAFETY: only used to write disjoint column panels or row blocks of one output
// from several threads inside a scope that outlives the borrow it came from.
unsafe impl<T> Send for SendPtr<T> {}
// SAFETY: as above.
unsafe impl<T> Sync for SendPtr<T> {}

impl<T> SendPtr<T> {
    /// The pointer (a method, so that closures capture the `SendPtr`, not the
    /// raw field).
    pub(crate) fn ptr(&self) -> *mut T {
        self.0
    }
}

/// Raises its flag when dropped armed (a panic unwinding through a block of
/// [`PackedMlp::sweep_team`]) and wakes the waiters, so that they stop.
struct Alarm<'a>(&'a AtomicBool, &'a Signal);

impl Alarm<'_> {
    fn disarm(self) {
        std::mem::forget(self);
    }
}

impl Drop for Alarm<'_> {
    fn drop(&mut self) {
        self.0.store(true, Ordering::Release);
        self.1.notify();
    }
}

/// How long a waiter of a team sweep spins before it sleeps (a block's sweep
/// takes 0.1–2 ms; a wake-up from sleep costs some 10 µs).
const SPIN: Duration = Duration::from_micros(50);
/// Longest sleep between two checks of a sleeping helper (it then runs pending
/// pool work once: a safety net, wake-ups come from [`Signal::notify`]).
const NAP: Duration = Duration::from_micros(500);

/// The wake-up of the threads of one team sweep: a waiter spins for at most
/// [`SPIN`], then sleeps on a condition variable; every change of the state
/// the waiters look at (a block done, the cotangent set, a panic) notifies. No
/// waiter spins unboundedly, so oversubscribed cores are handed back.
#[derive(Default)]
struct Signal {
    lock: Mutex<()>,
    cv: Condvar,
    /// Threads asleep (or about to be) on `cv`: no syscall when there are none.
    sleepers: AtomicUsize,
}

impl Signal {
    /// Call after each change of the waited-for state.
    fn notify(&self) {
        // Dekker pair with the fence in `wait_until`: either this sees the
        // sleeper, or the sleeper sees the new state
        std::sync::atomic::fence(Ordering::SeqCst);
        if self.sleepers.load(Ordering::SeqCst) == 0 {
            return;
        }
        // taking the lock orders this notification after a sleeper's last check
        drop(self.lock.lock().unwrap_or_else(PoisonError::into_inner));
        self.cv.notify_all();
    }

    /// Returns once `ready()` holds. `help`: run other rayon work while
    /// waiting (helpers do; the caller must not, since it could pick up a
    /// helper job of its own sweep that waits for the caller).
    fn wait_until(&self, help: bool, ready: impl Fn() -> bool) {
        let t0 = Instant::now();
        while !ready() {
            if t0.elapsed() < SPIN {
                if !help || rayon::yield_now() != Some(rayon::Yield::Executed) {
                    std::hint::spin_loop();
                }
                continue;
            }
            let g = self.lock.lock().unwrap_or_else(PoisonError::into_inner);
            self.sleepers.fetch_add(1, Ordering::SeqCst);
            std::sync::atomic::fence(Ordering::SeqCst);
            if !ready() {
                drop(self.cv.wait_timeout(g, NAP));
            } else {
                drop(g);
            }
            self.sleepers.fetch_sub(1, Ordering::SeqCst);
            if help {
                rayon::yield_now();
            }
        }
    }
}

/// Contraction block (rows of a panel kept in L1: `KC · NR` values, 16 KiB).
pub(crate) const KC: usize = 128;

/// Multiply-adds below which a product runs on the calling thread only.
const PAR_MIN_FMA: usize = 1 << 18;

/// `C (+)= A · B` with `A` row-major `m × p`, `B` packed `p × n`, `C` row-major
/// `m × n`; split across the rayon pool by panels when `parallel` and big enough.
/// `scratch` holds `A` repacked for the tiles (reused between calls).
///
/// # Panics
/// If the slice lengths disagree with the shapes.
pub(crate) fn gemm_packed<T: Real>(
    a: &[T],
    m: usize,
    b: &Packed<T>,
    c: &mut [T],
    accumulate: bool,
    parallel: bool,
    scratch: &mut Vec<T>,
) {
    gemm_packed_at(Isa::current(), a, m, b, c, accumulate, parallel, scratch);
}

/// [`gemm_packed`] at the instruction set `isa`.
///
/// # Panics
/// If the slice lengths disagree with the shapes.
#[allow(clippy::too_many_arguments)]
pub(crate) fn gemm_packed_at<T: Real>(
    isa: Isa,
    a: &[T],
    m: usize,
    b: &Packed<T>,
    c: &mut [T],
    accumulate: bool,
    parallel: bool,
    scratch: &mut Vec<T>,
) {
    let (p, n) = (b.p, b.n);
    assert_eq!(a.len(), m * p, "gemm_packed: A is m × p");
    assert_eq!(c.len(), m * n, "gemm_packed: C is m × n");
    if m == 0 || n == 0 {
        return;
    }
    let max = isa.dispatch(MaxRows);
    pack_rows(a, m, p, max, scratch);
    let (ap, panels, cp) = (&scratch[..], b.panels(), SendPtr(c.as_mut_ptr()));
    let run = |j0: usize, j1: usize| {
        isa.dispatch(PanelJob {
            ap,
            m,
            max,
            b,
            // SAFETY: column j0·NR ≤ n of row 0 (the pointer stays in C)
            c: SendPtr(unsafe { cp.ptr().add(j0 * T::NR) }),
            ldc: n,
            accumulate,
            j0,
            j1,
            group: 1,
        })
    };
    let threads = rayon::current_num_threads();
    if !parallel || threads < 2 || panels < 2 || m * p * n < PAR_MIN_FMA {
        run(0, panels);
    } else {
        let tasks = threads.min(panels);
        (0..tasks)
            .into_par_iter()
            .for_each(|t| run(t * panels / tasks, (t + 1) * panels / tasks));
    }
}

/// Batches of at least this many rows are decoded in parallel row blocks.
const ROW_SPLIT_MIN: usize = 256;

/// Forward sweeps kept for a pullback split into row blocks (one per thread)
/// from this many rows on, for networks with at least [`ROW_SPLIT_MIN_WORK`]
/// multiply-adds per row.
const ROW_SPLIT_SWEEP_MIN: usize = 24;
const ROW_SPLIT_MIN_WORK: usize = 1 << 16;

/// Team sweeps of at most this many rows split each layer by columns
/// ([`PackedMlp::sweep_panels`]); bigger ones by rows ([`PackedMlp::sweep_team`]).
/// The panel split measured faster up to 128 rows; at 256 rows neither wins and
/// the packed left-hand sides outgrow L2 (`docs/benchmarks.md`, "lasesom-nn:
/// thresholds").
const PANEL_TEAM_MAX_ROWS: usize = 128;

/// Workspaces holding more values than this are not kept for reuse.
const POOL_MAX_VALUES: usize = 1 << 22;

/// Compiled operation of a [`PackedMlp`].
#[derive(Clone, Debug)]
pub(crate) enum POp<T> {
    /// `y = x Wᵀ + b`: `fwd` packs `Wᵀ` (`inp × out`), `bwd` packs `W` (`out × inp`).
    Dense {
        fwd: Packed<T>,
        bwd: Packed<T>,
        b: Vec<T>,
    },
    /// `y = s ⊙ x + t`.
    Diag { s: Vec<T>, t: Vec<T> },
    /// Pointwise nonlinearity with derivative slot `slot`.
    Act { f: ActFn, slot: usize },
}

/// Reusable buffers of one evaluation.
#[derive(Debug, Default)]
pub(crate) struct Work<T> {
    cur: Vec<T>,
    next: Vec<T>,
    derivs: Vec<Vec<T>>,
    /// The left-hand side of the current product packed for the tiles.
    pack: Vec<T>,
}

/// An MLP plan with packed weights in precision `T`, plus a pool of reusable
/// workspaces (so repeated evaluations allocate nothing after the first).
#[derive(Debug)]
pub(crate) struct PackedMlp<T> {
    ops: Vec<POp<T>>,
    input_dim: usize,
    output_dim: usize,
    slots: usize,
    /// Multiply-adds of one row through the network.
    work_per_row: usize,
    pool: Mutex<Vec<Work<T>>>,
    /// Workspaces of the panel team sweep ([`PackedMlp::sweep_panels`]).
    panel_pool: Mutex<Vec<panels::PanelWork<T>>>,
}

/// The shared state of one [`PackedMlp::sweep_team`]: the row blocks' workspaces
/// and claims, the completion counts, the cotangent once the caller has it, and
/// the wake-ups. `yp`, `gp` point at the outputs `y` (`m × d`) and `g` (`m × k`).
struct Team<'a, T> {
    net: &'a PackedMlp<T>,
    x: &'a [f64],
    m: usize,
    /// Rows per block.
    rows: usize,
    /// Blocks.
    nb: usize,
    yp: SendPtr<f64>,
    gp: SendPtr<f64>,
    works: Vec<Mutex<Option<Work<T>>>>,
    fwd_claim: Vec<AtomicBool>,
    bwd_claim: Vec<AtomicBool>,
    fwd_done: AtomicUsize,
    bwd_done: AtomicUsize,
    cot: OnceLock<Vec<f64>>,
    failed: AtomicBool,
    signal: Signal,
}

impl<T: Real> Team<'_, T> {
    /// The rows `r0..r1` of block `b`.
    #[inline]
    fn range(&self, b: usize) -> (usize, usize) {
        (b * self.rows, ((b + 1) * self.rows).min(self.m))
    }

    fn take(&self, b: usize) -> Work<T> {
        self.works[b]
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .take()
            .expect("a claimed block has its workspace")
    }

    fn put(&self, b: usize, w: Work<T>) {
        *self.works[b]
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner) = Some(w);
    }

    /// Takes block `b` forward, unless another thread has claimed it.
    fn run_fwd(&self, b: usize) {
        if self.fwd_claim[b].swap(true, Ordering::AcqRel) {
            return;
        }
        let (k, d) = (self.net.input_dim, self.net.output_dim);
        let armed = Alarm(&self.failed, &self.signal);
        let (r0, r1) = self.range(b);
        let mut w = self.take(b);
        self.net
            .forward_work(&self.x[r0 * k..r1 * k], r1 - r0, &mut w, true, false);
        assert_eq!(w.cur.len(), (r1 - r0) * d);
        for (i, &v) in w.cur.iter().enumerate() {
            // SAFETY: rows r0..r1 of y (m × d) belong to the claimer of block
            // b only; y outlives the scope; the Release below publishes the
            // writes to the caller, which reads y after its Acquire.
            unsafe { *self.yp.ptr().add(r0 * d + i) = v.to_f64() };
        }
        self.put(b, w);
        armed.disarm();
        self.fwd_done.fetch_add(1, Ordering::Release);
        self.signal.notify();
    }

    /// Takes block `b` backward with cotangent `v`, unless another thread has
    /// claimed it.
    fn run_bwd(&self, b: usize, v: &[f64]) {
        if self.bwd_claim[b].swap(true, Ordering::AcqRel) {
            return;
        }
        let (k, d) = (self.net.input_dim, self.net.output_dim);
        let armed = Alarm(&self.failed, &self.signal);
        let (r0, r1) = self.range(b);
        let mut w = self.take(b);
        w.cur.clear();
        w.cur
            .extend(v[r0 * d..r1 * d].iter().map(|&x| T::from_f64(x)));
        self.net.backward_work(r1 - r0, &mut w, false);
        assert_eq!(w.cur.len(), (r1 - r0) * k);
        for (i, &v) in w.cur.iter().enumerate() {
            // SAFETY: as for y: rows r0..r1 of g are this block's.
            unsafe { *self.gp.ptr().add(r0 * k + i) = v.to_f64() };
        }
        self.put(b, w);
        armed.disarm();
        self.bwd_done.fetch_add(1, Ordering::Release);
        self.signal.notify();
    }

    /// Waits until every block has passed `done`, or one has failed (a panic).
    fn wait(&self, done: &AtomicUsize) {
        self.signal.wait_until(false, || {
            done.load(Ordering::Acquire) >= self.nb || self.failed.load(Ordering::Acquire)
        });
        assert!(
            !self.failed.load(Ordering::Acquire),
            "lasesom-nn: a block of a packed sweep panicked"
        );
    }

    /// Helper `h`'s job: block `h` forward, then (once the caller has the
    /// cotangent) backward.
    fn help(&self, h: usize) {
        self.run_fwd(h);
        // the caller computes the cotangent; help with its parallel
        // work, if any, while waiting (bounded spin, then sleep)
        self.signal.wait_until(true, || {
            self.cot.get().is_some() || self.failed.load(Ordering::Acquire)
        });
        if let Some(v) = self.cot.get() {
            self.run_bwd(h, v);
        }
    }

    /// Returns the workspaces to the network's pool.
    fn give_back(self) {
        // back in reverse, so that the next sweep's block b (taken in order from
        // the top of the pool) gets block b's workspace again: its buffers are
        // in the cache of the core that runs block b
        for wm in self.works.into_iter().rev() {
            if let Some(w) = wm
                .into_inner()
                .unwrap_or_else(std::sync::PoisonError::into_inner)
            {
                self.net.give_work(w);
            }
        }
    }
}

impl<T: Real> PackedMlp<T> {
    pub fn new(ops: Vec<POp<T>>, input_dim: usize, output_dim: usize) -> Self {
        let slots = ops.iter().filter(|o| matches!(o, POp::Act { .. })).count();
        let work_per_row = ops
            .iter()
            .map(|op| match op {
                POp::Dense { fwd, .. } => fwd.p * fwd.n,
                _ => 0,
            })
            .sum();
        Self {
            ops,
            input_dim,
            output_dim,
            slots,
            work_per_row,
            pool: Mutex::new(Vec::new()),
            panel_pool: Mutex::new(Vec::new()),
        }
    }

    fn take_work(&self) -> Work<T> {
        let w = self.pool.lock().ok().and_then(|mut p| p.pop());
        w.unwrap_or_else(|| Work {
            derivs: vec![Vec::new(); self.slots],
            ..Work::default()
        })
    }

    fn give_work(&self, w: Work<T>) {
        // keep the buffers of small batches only (a decode of 10⁵ codes should
        // not pin gigabytes)
        let held = w.cur.capacity()
            + w.next.capacity()
            + w.pack.capacity()
            + w.derivs.iter().map(Vec::capacity).sum::<usize>();
        if held > POOL_MAX_VALUES {
            return;
        }
        if let Ok(mut p) = self.pool.lock() {
            if p.len() < 2 * rayon::current_num_threads().max(2) {
                p.push(w);
            }
        }
    }

    /// Forward pass of `m` rows; leaves the output in `w.cur` and, when
    /// `keep_derivs`, the activation derivatives in `w.derivs`.
    fn forward_work(
        &self,
        x: &[f64],
        m: usize,
        w: &mut Work<T>,
        keep_derivs: bool,
        parallel: bool,
    ) {
        w.cur.clear();
        w.cur.extend(x.iter().map(|&v| T::from_f64(v)));
        let mut width = self.input_dim;
        for op in &self.ops {
            match op {
                POp::Dense { fwd, b, .. } => {
                    let out = fwd.n;
                    w.next.clear();
                    for _ in 0..m {
                        w.next.extend_from_slice(b);
                    }
                    gemm_packed(&w.cur, m, fwd, &mut w.next, true, parallel, &mut w.pack);
                    std::mem::swap(&mut w.cur, &mut w.next);
                    width = out;
                }
                POp::Diag { s, t } => {
                    for row in w.cur.chunks_exact_mut(width) {
                        for ((y, &s), &t) in row.iter_mut().zip(s).zip(t) {
                            *y = *y * s + t;
                        }
                    }
                }
                POp::Act { f, slot } => {
                    if keep_derivs {
                        let d = &mut w.derivs[*slot];
                        d.clear();
                        d.resize(w.cur.len(), T::default());
                        T::activate(*f, &mut w.cur, Some(d));
                    } else {
                        T::activate(*f, &mut w.cur, None);
                    }
                }
            }
        }
    }

    /// Decodes `m` rows `x` (`m × input_dim`) into `out` (`m × output_dim`).
    pub fn forward(&self, x: &[f64], m: usize, out: &mut [f64]) {
        debug_assert_eq!(x.len(), m * self.input_dim);
        let threads = rayon::current_num_threads();
        let blocks = self.sweep_blocks(m);
        if threads > 1 && (m >= ROW_SPLIT_MIN || blocks > 1) {
            // row blocks through the whole network on separate threads: one
            // fork-join per decode (narrow layers have too few panels to split)
            let rows = if m >= ROW_SPLIT_MIN {
                m.div_ceil(2 * threads).max(ROW_SPLIT_MIN / 4)
            } else {
                m.div_ceil(blocks)
            };
            let (k, d) = (self.input_dim, self.output_dim);
            out.par_chunks_mut(rows * d)
                .zip(x.par_chunks(rows * k))
                .for_each(|(o, xb)| {
                    let mut w = self.take_work();
                    self.forward_work(xb, xb.len() / k, &mut w, false, false);
                    o.iter_mut().zip(&w.cur).for_each(|(o, &v)| *o = v.to_f64());
                    self.give_work(w);
                });
            return;
        }
        let mut w = self.take_work();
        self.forward_work(x, m, &mut w, false, true);
        out.iter_mut()
            .zip(&w.cur)
            .for_each(|(o, &v)| *o = v.to_f64());
        self.give_work(w);
    }

    /// Row blocks of a sweep: one block (each big product split over the pool
    /// by panels) for small batches or small networks, else one block per
    /// thread running the whole network on its rows. On the anchors' PointNet
    /// decoder at 50 rows, row blocks measured faster than the panel split, and
    /// one fork-join for both sweeps ([`PackedMlp::sweep_team`]) faster than one
    /// per sweep; with 10–12 rows the panel split stays faster
    /// (`docs/benchmarks.md`, "lasesom-nn: thresholds").
    /// Up to [`PANEL_TEAM_MAX_ROWS`] rows the one fork-join splits every layer
    /// by columns instead ([`PackedMlp::sweep_panels`]).
    fn sweep_blocks(&self, m: usize) -> usize {
        let threads = rayon::current_num_threads();
        if threads < 2 || m < ROW_SPLIT_SWEEP_MIN || self.work_per_row < ROW_SPLIT_MIN_WORK {
            1
        } else {
            threads.min(m / (ROW_SPLIT_SWEEP_MIN / 2))
        }
    }

    /// Decodes `m` rows `x` (`m × input_dim`), hands the decoded rows
    /// (`m × output_dim`) to `mid`, which gives them back with the cotangent
    /// (`m × output_dim`), and pulls that back: returns `(y, Jᵀ v)` (`m ×
    /// output_dim`, `m × input_dim`). One forward sweep (activation derivatives
    /// kept) and one backward sweep.
    ///
    /// # Panics
    /// If `mid` returns vectors of the wrong length (or panics itself).
    pub fn sweep(
        &self,
        x: &[f64],
        m: usize,
        mid: &mut dyn FnMut(Vec<f64>) -> (Vec<f64>, Vec<f64>),
    ) -> (Vec<f64>, Vec<f64>) {
        let (k, d) = (self.input_dim, self.output_dim);
        debug_assert_eq!(x.len(), m * k);
        let blocks = self.sweep_blocks(m);
        if blocks > 1 {
            if let Some(layers) = self.panel_layers().filter(|_| m <= PANEL_TEAM_MAX_ROWS) {
                return self.sweep_panels(&layers, x, m, rayon::current_num_threads(), mid);
            }
            return self.sweep_team(x, m, blocks, mid);
        }
        let mut w = self.take_work();
        self.forward_work(x, m, &mut w, true, true);
        let y: Vec<f64> = w.cur.iter().map(|&v| v.to_f64()).collect();
        let (y, v) = mid(y);
        assert!(
            y.len() == m * d && v.len() == m * d,
            "lasesom-nn: cotangent must be n × output_dim"
        );
        w.cur.clear();
        w.cur.extend(v.iter().map(|&x| T::from_f64(x)));
        self.backward_work(m, &mut w, true);
        let g = w.cur.iter().map(|&v| v.to_f64()).collect();
        self.give_work(w);
        (y, g)
    }

    /// [`PackedMlp::sweep`] in `blocks` row blocks, each through the whole
    /// network on one thread, inside **one** fork-join: helper `h` (a scoped
    /// rayon job) takes block `h` forward, waits (spinning, and running other
    /// pool work meanwhile — the cotangent's own parallel chunks) until the
    /// caller has computed the cotangent, then takes block `h` backward, so a
    /// block's activations stay in the cache of the core that made them. Blocks
    /// are claimed, never assigned: whatever a helper has not started when the
    /// caller gets to it, the caller runs itself, so a late or absent helper
    /// costs time, never progress. The caller waits only for blocks that some
    /// thread is running.
    fn sweep_team(
        &self,
        x: &[f64],
        m: usize,
        blocks: usize,
        mid: &mut dyn FnMut(Vec<f64>) -> (Vec<f64>, Vec<f64>),
    ) -> (Vec<f64>, Vec<f64>) {
        let (k, d) = (self.input_dim, self.output_dim);
        let rows = m.div_ceil(blocks);
        let nb = m.div_ceil(rows);
        let mut y = vec![0.0; m * d];
        let mut g = vec![0.0; m * k];
        let team = Team {
            net: self,
            x,
            m,
            rows,
            nb,
            yp: SendPtr(y.as_mut_ptr()),
            gp: SendPtr(g.as_mut_ptr()),
            works: (0..nb)
                .map(|_| Mutex::new(Some(self.take_work())))
                .collect(),
            fwd_claim: (0..nb).map(|_| AtomicBool::new(false)).collect(),
            bwd_claim: (0..nb).map(|_| AtomicBool::new(false)).collect(),
            fwd_done: AtomicUsize::new(0),
            bwd_done: AtomicUsize::new(0),
            cot: OnceLock::new(),
            failed: AtomicBool::new(false),
            signal: Signal::default(),
        };
        let team_ref = &team;
        let mut out = None;
        rayon::in_place_scope(|s| {
            for h in 1..nb {
                s.spawn(move |_| team_ref.help(h));
            }
            let armed = Alarm(&team.failed, &team.signal);
            (0..nb).for_each(|b| team.run_fwd(b));
            team.wait(&team.fwd_done);
            let (y2, v) = mid(std::mem::take(&mut y));
            assert!(
                y2.len() == m * d && v.len() == m * d,
                "lasesom-nn: cotangent must be n × output_dim"
            );
            let v = team.cot.get_or_init(|| v);
            team.signal.notify();
            (0..nb).for_each(|b| team.run_bwd(b, v));
            team.wait(&team.bwd_done);
            armed.disarm();
            out = Some(y2);
        });
        team.give_back();
        (out.expect("the scope ran"), g)
    }

    /// Pulls the cotangent in `w.cur` back through the layers (derivatives from
    /// the forward sweep); leaves `Jᵀ v` in `w.cur`.
    fn backward_work(&self, m: usize, w: &mut Work<T>, parallel: bool) {
        for op in self.ops.iter().rev() {
            match op {
                POp::Dense { bwd, .. } => {
                    // overwritten (accumulate = false): no need to zero it
                    w.next.resize(m * bwd.n, T::default());
                    gemm_packed(&w.cur, m, bwd, &mut w.next, false, parallel, &mut w.pack);
                    std::mem::swap(&mut w.cur, &mut w.next);
                }
                POp::Diag { s, .. } => {
                    for row in w.cur.chunks_exact_mut(s.len()) {
                        row.iter_mut().zip(s).for_each(|(x, &s)| *x = *x * s);
                    }
                }
                POp::Act { slot, .. } => {
                    w.cur
                        .iter_mut()
                        .zip(&w.derivs[*slot])
                        .for_each(|(x, &d)| *x = *x * d);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn uniform(seed: u64) -> impl FnMut() -> f64 {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        move || rng.random_range(-1.0..1.0)
    }

    fn naive(a: &[f64], m: usize, p: usize, b: &[f64], n: usize) -> Vec<f64> {
        let mut c = vec![0.0; m * n];
        for i in 0..m {
            for j in 0..n {
                c[i * n + j] = (0..p).map(|k| a[i * p + k] * b[k * n + j]).sum();
            }
        }
        c
    }

    /// Packed GEMM at every SIMD level the CPU has (all row counts 1..=20 and
    /// the big shapes, ragged last panel and ragged sub-tiles, overwrite and
    /// accumulate, serial and parallel) against the naive triple loop: f64
    /// within 1e-12 absolute (entries O(1), p ≤ 300), f32 within 1e-4.
    #[test]
    fn packed_gemm_matches_naive_at_every_level() {
        let mut r = uniform(7);
        let mut shapes: Vec<(usize, usize, usize)> = (1..=20).map(|m| (m, 9, 37)).collect();
        shapes.extend([
            (1, 5, 3),
            (12, 64, 256),
            (14, 33, 40),
            (15, 300, 70),
            (27, 129, 100),
            (52, 130, 1536 / 8),
        ]);
        for level in lasesom_kernels::simd::available_levels() {
            let isa = Isa::of(level);
            for &(m, p, n) in &shapes {
                let a: Vec<f64> = (0..m * p).map(|_| r()).collect();
                let b: Vec<f64> = (0..p * n).map(|_| r()).collect();
                let c0: Vec<f64> = (0..m * n).map(|_| r()).collect();
                let want = naive(&a, m, p, &b, n);
                let pk = Packed::<f64>::new(p, n, |k, j| b[k * n + j]);
                for &par in &[false, true] {
                    let mut c = vec![9.0; m * n];
                    gemm_packed_at(isa, &a, m, &pk, &mut c, false, par, &mut Vec::new());
                    let worst = c
                        .iter()
                        .zip(&want)
                        .map(|(x, w)| (x - w).abs())
                        .fold(0.0, f64::max);
                    assert!(worst < 1e-12, "{level} {m}x{p}x{n} par={par}: {worst}");
                    let mut c = c0.clone();
                    gemm_packed_at(isa, &a, m, &pk, &mut c, true, par, &mut Vec::new());
                    assert!(
                        c.iter()
                            .zip(&want)
                            .zip(&c0)
                            .all(|((x, w), z)| (x - w - z).abs() < 1e-12),
                        "{level} accumulate {m}x{p}x{n}"
                    );
                }
                let a32: Vec<f32> = a.iter().map(|&x| x as f32).collect();
                let pk32 = Packed::<f32>::new(p, n, |k, j| b[k * n + j]);
                for &par in &[false, true] {
                    let mut c = vec![0f32; m * n];
                    gemm_packed_at(isa, &a32, m, &pk32, &mut c, false, par, &mut Vec::new());
                    assert!(
                        c.iter()
                            .zip(&want)
                            .all(|(x, w)| (f64::from(*x) - w).abs() < 1e-4),
                        "{level} f32 {m}x{p}x{n}"
                    );
                }
            }
        }
    }

    /// The f64 and f32 sigmoids at every level agree bit for bit with the
    /// scalar level's (the same branch-free point function, vectorised).
    #[test]
    fn sigmoid_is_the_same_at_every_level() {
        let xs: Vec<f64> = (0..4001).map(|i| (i as f64 - 2000.0) * 0.0173).collect();
        let run = |level| {
            let _g = crate::tests_lock();
            lasesom_kernels::simd::set_level_cap(Some(level));
            let (mut v, mut d) = (xs.clone(), vec![0.0; xs.len()]);
            sigmoid_slice_f64(&mut v, Some(&mut d));
            let mut v32: Vec<f32> = xs.iter().map(|&x| x as f32).collect();
            let mut d32 = vec![0f32; xs.len()];
            sigmoid_slice_f32(&mut v32, Some(&mut d32));
            lasesom_kernels::simd::set_level_cap(None);
            (v, d, v32, d32)
        };
        let want = run(lasesom_kernels::simd::SimdLevel::Scalar);
        for level in lasesom_kernels::simd::available_levels() {
            let got = run(level);
            assert!(got.0 == want.0 && got.1 == want.1, "{level} f64");
            assert!(got.2 == want.2 && got.3 == want.3, "{level} f32");
        }
    }

    /// The vectorised f64 sigmoid against the scalar one (`f64::exp`): relative
    /// error of σ and σ' < 1e-15 on [−40, 40], limits far out.
    #[test]
    fn f64_fast_sigmoid_matches_scalar() {
        let xs: Vec<f64> = (0..80001).map(|i| (i as f64 - 40000.0) * 1e-3).collect();
        let mut v = xs.clone();
        let mut d = vec![0.0; v.len()];
        activate_f64(ActFn::Sigmoid, &mut v, Some(&mut d));
        let mut worst: f64 = 0.0;
        for ((&x, &y), &dy) in xs.iter().zip(&v).zip(&d) {
            let (ye, de) = sigmoid_and_deriv(x);
            worst = worst.max((y - ye).abs() / ye).max((dy - de).abs() / de);
        }
        assert!(worst < 1e-15, "worst relative error {worst}");
        let mut far = vec![-800.0, 800.0, 0.0];
        activate_f64(ActFn::Sigmoid, &mut far, None);
        assert!(far[0] < 1e-300 && far[1] == 1.0 && far[2] == 0.5);
    }

    /// The vectorised f32 sigmoid against the f64 one: relative error of σ and σ'
    /// < 1e-6 on [−30, 30], exact limits far out.
    #[test]
    fn f32_sigmoid_matches_f64() {
        let xs: Vec<f32> = (0..60001).map(|i| (i as f32 - 30000.0) * 1e-3).collect();
        let mut v = xs.clone();
        let mut d = vec![0f32; v.len()];
        activate_f32(ActFn::Sigmoid, &mut v, Some(&mut d));
        let mut worst: f64 = 0.0;
        for ((&x, &y), &dy) in xs.iter().zip(&v).zip(&d) {
            let (ye, de) = sigmoid_and_deriv(f64::from(x));
            worst = worst
                .max((f64::from(y) - ye).abs() / ye)
                .max((f64::from(dy) - de).abs() / de);
        }
        assert!(worst < 1e-6, "worst relative error {worst}");
        let mut far = vec![-200f32, 200.0, 0.0];
        activate_f32(ActFn::Sigmoid, &mut far, None);
        assert!(far[0] < 1e-37 && far[1] == 1.0 && far[2] == 0.5);
    }
}

#[cfg(test)]
mod timing {
    use super::*;
    use lasesom_kernels::simd::{available_levels, SimdLevel};

    /// Fastest wall seconds per call of `f` over 15 runs of `reps` calls (on a
    /// shared box the fastest run is the one other jobs disturbed least).
    fn time(reps: usize, mut f: impl FnMut()) -> f64 {
        f();
        (0..15)
            .map(|_| {
                let t0 = std::time::Instant::now();
                (0..reps).for_each(|_| f());
                t0.elapsed().as_secs_f64() / reps as f64
            })
            .fold(f64::INFINITY, f64::min)
    }

    /// The levels to time: `PACKED_TIMING_LEVELS` (comma-separated names) or
    /// every level the CPU has.
    fn timed_levels() -> Vec<SimdLevel> {
        let want = std::env::var("PACKED_TIMING_LEVELS").unwrap_or_default();
        available_levels()
            .into_iter()
            .filter(|l| want.is_empty() || want.split(',').any(|w| w.trim() == l.name()))
            .collect()
    }

    /// `C = A·B` by the `gemm` crate (packs B on every call), `T` = f32 or f64,
    /// row-major `m×p`, `p×n` and `m×n`.
    fn gemm_crate<T: lasesom_kernels::gemm::Element>(
        a: &[T],
        b: &[T],
        c: &mut [T],
        m: usize,
        p: usize,
        n: usize,
    ) {
        use lasesom_kernels::gemm::{gemm, View};
        gemm(
            View::row_major(a, m, p),
            View::row_major(b, p, n),
            T::ZERO,
            c,
        );
    }

    /// One GEMM of the PointNet decoder's layers (12 and 52 rows, forward
    /// `x Wᵀ` and backward `g W` shapes), single thread: the packed kernel at
    /// every SIMD level against the `gemm` crate: the same values (1e-12
    /// relative in f64, 1e-5 in f32), and the timings printed for the measured
    /// choice in the module docs (`cargo test --workspace --lib
    /// packed_vs_gemm_crate_by_level -- --nocapture`; few repetitions here, so
    /// the suite stays fast: set `PACKED_TIMING_FLOP=1e9` for a measurement).
    #[test]
    fn packed_vs_gemm_crate_by_level() {
        let reps_flop: f64 = std::env::var("PACKED_TIMING_FLOP")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(2e7);
        let mut shapes = Vec::new();
        for m in [12, 26, 52] {
            // the PointNet decoder's forward (x Wᵀ) and backward (g W) products
            for (p, n) in [(64, 256), (256, 512), (512, 1536)] {
                shapes.extend([(m, p, n), (m, n, p)]);
            }
        }
        for &(m, p, n) in &shapes {
            let a: Vec<f64> = (0..m * p).map(|i| (i % 7) as f64 * 0.1).collect();
            let b: Vec<f64> = (0..p * n).map(|i| (i % 5) as f64 * 0.1).collect();
            let a32: Vec<f32> = a.iter().map(|&x| x as f32).collect();
            let b32: Vec<f32> = b.iter().map(|&x| x as f32).collect();
            let reps = (reps_flop / (m * p * n) as f64).ceil() as usize;
            let gf = |t: f64| 2.0 * (m * p * n) as f64 / t / 1e9;
            let mut c = vec![0.0; m * n];
            let mut c32 = vec![0f32; m * n];
            let t64 = time(reps, || gemm_crate(&a, &b, &mut c, m, p, n));
            let t32 = time(reps, || gemm_crate(&a32, &b32, &mut c32, m, p, n));
            eprintln!(
                "{m}x{p}x{n} gemm crate: f64 {:.1} us {:.1} GF/s, f32 {:.1} us {:.1} GF/s",
                t64 * 1e6,
                gf(t64),
                t32 * 1e6,
                gf(t32)
            );
            let pk = Packed::<f64>::new(p, n, |k, j| b[k * n + j]);
            let pk32 = Packed::<f32>::new(p, n, |k, j| b[k * n + j]);
            for level in timed_levels() {
                let isa = Isa::of(level);
                let (mut s64, mut s32) = (Vec::new(), Vec::new());
                let t64 = time(reps, || {
                    gemm_packed_at(isa, &a, m, &pk, &mut c, false, false, &mut s64)
                });
                let t32 = time(reps, || {
                    gemm_packed_at(isa, &a32, m, &pk32, &mut c32, false, false, &mut s32)
                });
                let (mut r, mut r32) = (vec![0.0; m * n], vec![0f32; m * n]);
                gemm_crate(&a, &b, &mut r, m, p, n);
                gemm_crate(&a32, &b32, &mut r32, m, p, n);
                for (x, y) in c.iter().zip(&r) {
                    assert!(
                        (x - y).abs() <= 1e-12 * y.abs().max(1.0),
                        "{level} f64: {x} vs {y}"
                    );
                }
                for (x, y) in c32.iter().zip(&r32) {
                    assert!(
                        (x - y).abs() <= 1e-5 * y.abs().max(1.0),
                        "{level} f32: {x} vs {y}"
                    );
                }
                eprintln!(
                    "{m}x{p}x{n} packed {level}: f64 {:.1} us {:.1} GF/s, f32 {:.1} us {:.1} GF/s",
                    t64 * 1e6,
                    gf(t64),
                    t32 * 1e6,
                    gf(t32)
                );
            }
        }
    }
}
