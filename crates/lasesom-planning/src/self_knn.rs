//! Self-kNN candidate search with a portable SIMD distance kernel over the symmetric
//! half of the distance matrix (one source for AVX-512, AVX2+FMA, NEON and scalar
//! code, written against `pulp` and dispatched at run time by `lasesom_kernels::simd`,
//! which honours the `LASESOM_SIMD` cap).
//!
//! Every pair `i < j` from two different 384-point blocks is computed once, in `f32`,
//! as `‖x_i‖² + ‖x_j‖² − 2 x_i·x_j`, and offered to both rows' candidate lists (pairs
//! inside one block, under 1 % of the work at 100k points, are computed both ways).
//! The kernel keeps an `MR × 2L` tile of dot products in registers (`L` the `f32`
//! lanes: 12 × 32 on AVX-512, 6 × 16 on AVX2, 12 × 8 on NEON, 6 × 2 scalar) and
//! compares the tile's distances against each row's and each column's current worst
//! kept candidate, so almost every pair is rejected by a few vector compares. Each
//! thread keeps its own lists for all rows (no locking); they are merged at the end.
//! The caller re-ranks the candidates with exact `f64` distances and certifies the
//! result (see `knn::brute_with`).

#![allow(unsafe_code)]

use std::sync::atomic::{AtomicUsize, Ordering};

use lasesom_kernels::simd::{self, SimdLevel};
use pulp::Simd;

/// Rows (and columns) per cache block; a multiple of every level's `MR` (6, 12)
/// and `2L` (2, 8, 16, 32).
const BLOCK: usize = 384;
/// Candidate buffer length per row, in multiples of `cap`.
const BUF: usize = 4;
/// Most `f32` lanes of any level (AVX-512).
const MAX_LANES: usize = 16;

/// True when the kernel runs vectorised at the active SIMD level (at the scalar
/// level the `gemm` proposer is faster).
pub(crate) fn available() -> bool {
    simd::active_level() != SimdLevel::Scalar
}

/// Approximate bytes of the candidate buffers [`self_candidates_at`] allocates for `n`
/// points and `cap` candidates (one set per thread).
pub(crate) fn lists_bytes(n: usize, cap: usize) -> usize {
    n * BUF * cap * std::mem::size_of::<(f32, u32)>() * rayon::current_num_threads()
}

/// Candidate buffers of one thread: per (padded) row up to `BUF · cap` unsorted
/// `(value, index)` pairs, all below `bound`. A full buffer is cut back to its `cap`
/// smallest, whose largest becomes the new bound (amortised O(1) per insertion).
/// Every rejected pair is ≥ the bound at its time, hence ≥ the final `cap`-th
/// smallest of the row: the buffers always hold the row's `cap` smallest pairs.
struct Lists {
    cap: usize,
    buf: Vec<(f32, u32)>,
    len: Vec<u32>,
    /// Rejection threshold: `+inf` until the first cut.
    bound: Vec<f32>,
}

impl Lists {
    fn new(rows: usize, cap: usize) -> Self {
        Self {
            cap,
            buf: vec![(0.0, 0); rows * BUF * cap],
            len: vec![0; rows],
            bound: vec![f32::INFINITY; rows],
        }
    }

    #[inline]
    fn push(&mut self, row: usize, v: f32, j: u32) {
        // (no NaN reaches here: the kernel's ordered compares reject it)
        if v >= self.bound[row] {
            return;
        }
        let (cap, l) = (self.cap, self.len[row] as usize);
        let b = &mut self.buf[row * BUF * cap..(row + 1) * BUF * cap];
        b[l] = (v, j);
        if l + 1 < BUF * cap {
            self.len[row] += 1;
        } else {
            self.cut(row);
        }
    }

    #[cold]
    fn cut(&mut self, row: usize) {
        let cap = self.cap;
        let b = &mut self.buf[row * BUF * cap..(row + 1) * BUF * cap];
        b.select_nth_unstable_by(cap - 1, |x, y| x.0.total_cmp(&y.0));
        self.bound[row] = b[cap - 1].0;
        self.len[row] = cap as u32;
    }

    fn row(&self, row: usize) -> &[(f32, u32)] {
        let b = row * BUF * self.cap;
        &self.buf[b..b + self.len[row] as usize]
    }
}

/// Data laid out for the kernel of one level.
struct Packed {
    d: usize,
    /// Rows per register tile.
    mr: usize,
    /// `f32` lanes of a vector (a tile has two vectors of columns).
    lanes: usize,
    /// Row groups of `mr` points, `[group][c][mr]`.
    rows: Vec<f32>,
    /// Column panels of `lanes` points, `[panel][c][lanes]`.
    cols: Vec<f32>,
    /// Squared norms (`+inf` for padding).
    norms: Vec<f32>,
}

/// `(rows per tile, f32 lanes)` of instruction set `S`: `2 · MR` accumulators,
/// two column vectors and a broadcast fit its registers.
#[inline(always)]
fn geometry<S: Simd>() -> (usize, usize) {
    (if S::REGISTER_COUNT >= 32 { 12 } else { 6 }, S::F32_LANES)
}

struct Geometry;

impl pulp::WithSimd for Geometry {
    type Output = (usize, usize);
    #[inline(always)]
    fn with_simd<S: Simd>(self, _: S) -> (usize, usize) {
        geometry::<S>()
    }
}

/// The `cap` smallest approximate squared distances of every point to the other
/// points, per row sorted ascending, as `(values, indices)` of `n × cap` (rows with
/// fewer than `cap` other points cannot occur: the caller ensures `cap < n`),
/// computed at SIMD level `level` (scalar code if the CPU lacks it).
pub(crate) fn self_candidates_at(
    level: SimdLevel,
    x: &[f32],
    norms: &[f32],
    n: usize,
    d: usize,
    cap: usize,
) -> (Vec<f32>, Vec<u32>) {
    assert!(cap < n && x.len() == n * d && norms.len() == n);
    let (mr, lanes) = simd::dispatch_at(level, Geometry);
    let np = n.div_ceil(BLOCK) * BLOCK;
    let mut p = Packed {
        d,
        mr,
        lanes,
        rows: vec![0.0; np * d],
        cols: vec![0.0; np * d],
        norms: vec![f32::INFINITY; np],
    };
    p.norms[..n].copy_from_slice(norms);
    for i in 0..n {
        let (g, r) = (i / mr, i % mr);
        let (pa, l) = (i / lanes, i % lanes);
        for c in 0..d {
            let v = x[i * d + c];
            p.rows[(g * d + c) * mr + r] = v;
            p.cols[(pa * d + c) * lanes + l] = v;
        }
    }
    let nb = np / BLOCK;
    let tiles: Vec<(usize, usize)> = (0..nb)
        .flat_map(|bi| (bi..nb).map(move |bj| (bi, bj)))
        .collect();
    let next = AtomicUsize::new(0);
    let threads = rayon::current_num_threads().max(1).min(tiles.len());
    let lists: Vec<Lists> = rayon::broadcast(|ctx| {
        if ctx.index() >= threads {
            return None;
        }
        let mut l = Lists::new(np, cap);
        loop {
            let t = next.fetch_add(1, Ordering::Relaxed);
            let Some(&(bi, bj)) = tiles.get(t) else {
                break;
            };
            simd::dispatch_at(
                level,
                BlockPair {
                    p: &p,
                    l: &mut l,
                    i0: bi * BLOCK,
                    j0: bj * BLOCK,
                },
            );
        }
        Some(l)
    })
    .into_iter()
    .flatten()
    .collect();
    merge(&lists, n, cap)
}

/// Merges the threads' lists row by row into the `cap` smallest.
fn merge(lists: &[Lists], n: usize, cap: usize) -> (Vec<f32>, Vec<u32>) {
    use rayon::prelude::*;
    let mut vals = vec![0.0f32; n * cap];
    let mut idx = vec![0u32; n * cap];
    vals.par_chunks_mut(cap)
        .zip(idx.par_chunks_mut(cap))
        .enumerate()
        .with_min_len(1024)
        .for_each_init(
            || Vec::with_capacity(BUF * cap * lists.len()),
            |all: &mut Vec<(f32, u32)>, (i, (vr, ir))| {
                all.clear();
                for l in lists {
                    all.extend_from_slice(l.row(i));
                }
                assert!(all.len() >= cap, "every row sees n - 1 >= cap candidates");
                let cmp = |a: &(f32, u32), b: &(f32, u32)| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1));
                if all.len() > cap {
                    all.select_nth_unstable_by(cap - 1, cmp);
                    all.truncate(cap);
                }
                all.sort_unstable_by(cmp);
                for (t, &(v, j)) in all.iter().take(cap).enumerate() {
                    vr[t] = v;
                    ir[t] = j;
                }
            },
        );
    (vals, idx)
}

/// All register tiles of the block pair (rows `i0..i0+BLOCK`, columns
/// `j0..j0+BLOCK`), `i0 ≤ j0`. On the diagonal only row lists are fed (each pair
/// appears twice there); off it both the row's and the column's.
struct BlockPair<'a> {
    p: &'a Packed,
    l: &'a mut Lists,
    i0: usize,
    j0: usize,
}

impl pulp::WithSimd for BlockPair<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: Simd>(self, s: S) {
        let BlockPair { p, l, i0, j0 } = self;
        let diag = i0 == j0;
        debug_assert_eq!((p.mr, p.lanes), geometry::<S>());
        let mut i = i0;
        while i < i0 + BLOCK {
            let mut j = j0;
            while j < j0 + BLOCK {
                // SAFETY: the packing matches this level's geometry (asserted
                // above in debug builds; both come from `geometry::<S>`); blocks
                // are multiples of MR and 2L, so every offset stays inside the
                // padded arrays.
                unsafe {
                    if p.mr == 12 {
                        tile::<S, 12>(s, p, l, i, j, diag)
                    } else {
                        tile::<S, 6>(s, p, l, i, j, diag)
                    }
                };
                j += 2 * p.lanes;
            }
            i += p.mr;
        }
    }
}

/// Whether any lane of `m` is set.
#[inline(always)]
fn any<S: Simd>(s: S, m: S::m32s) -> bool {
    s.first_true_m32s(m) < S::F32_LANES
}

/// The `MR × 2L` dot products of rows `i..i+MR` with columns `j..j+2L`, in
/// registers (two vectors of `L` columns per row).
///
/// # Safety
/// As [`tile`]'s.
#[inline(always)]
unsafe fn tile_dots<S: Simd, const MR: usize>(
    s: S,
    p: &Packed,
    i: usize,
    j: usize,
) -> [[S::f32s; 2]; MR] {
    let (d, lanes) = (p.d, S::F32_LANES);
    let ld = |q: *const f32| -> S::f32s {
        // SAFETY: callers pass pointers to `lanes` readable values.
        unsafe { q.cast::<S::f32s>().read_unaligned() }
    };
    // SAFETY: (caller's contract) group i/MR and panels j/L, j/L + 1 exist.
    let (a, b0) = unsafe {
        (
            p.rows.as_ptr().add((i / MR) * d * MR),
            p.cols.as_ptr().add((j / lanes) * d * lanes),
        )
    };
    // SAFETY: as above.
    let b1 = unsafe { b0.add(d * lanes) };
    let zero = s.splat_f32s(0.0);
    let mut acc = [[zero; 2]; MR];
    for c in 0..d {
        // SAFETY: panel rows c < d of `lanes` values; group rows of MR values.
        let (v0, v1, ar) = unsafe { (ld(b0.add(c * lanes)), ld(b1.add(c * lanes)), a.add(c * MR)) };
        for (r, acc_r) in acc.iter_mut().enumerate() {
            // SAFETY: r < MR.
            let x = s.splat_f32s(unsafe { *ar.add(r) });
            acc_r[0] = s.mul_add_e_f32s(x, v0, acc_r[0]);
            acc_r[1] = s.mul_add_e_f32s(x, v1, acc_r[1]);
        }
    }
    acc
}

/// One `MR × 2L` tile: dot products in registers, then each row's distances
/// offered to the row's list and (off the diagonal) to the columns' lists.
///
/// # Safety
/// `p` is packed with `MR` rows per group and `S::F32_LANES` lanes per panel;
/// rows `i..i+MR` and columns `j..j+2L` lie inside the padded arrays.
#[inline(always)]
unsafe fn tile<S: Simd, const MR: usize>(
    s: S,
    p: &Packed,
    l: &mut Lists,
    i: usize,
    j: usize,
    diag: bool,
) {
    let lanes = S::F32_LANES;
    let ld = |q: *const f32| -> S::f32s {
        // SAFETY: callers pass pointers to `lanes` readable values.
        unsafe { q.cast::<S::f32s>().read_unaligned() }
    };
    // SAFETY: (caller's contract) as this function's.
    let acc = unsafe { tile_dots::<S, MR>(s, p, i, j) };
    let m2 = s.splat_f32s(-2.0);
    // SAFETY: columns j..j+2L of the padded norms and bounds exist.
    let (pn0, pn1) = unsafe {
        (
            ld(p.norms.as_ptr().add(j)),
            ld(p.norms.as_ptr().add(j + lanes)),
        )
    };
    let bounds = |l: &Lists| -> (S::f32s, S::f32s) {
        // SAFETY: as above.
        unsafe {
            (
                ld(l.bound.as_ptr().add(j)),
                ld(l.bound.as_ptr().add(j + lanes)),
            )
        }
    };
    let (mut cb0, mut cb1) = bounds(l);
    let mut dist = [0.0f32; 2 * MAX_LANES];
    for (r, acc_r) in acc.iter().enumerate() {
        let qi = i + r;
        let qn = s.splat_f32s(p.norms[qi]);
        let d0 = s.mul_add_e_f32s(acc_r[0], m2, s.add_f32s(qn, pn0));
        let d1 = s.mul_add_e_f32s(acc_r[1], m2, s.add_f32s(qn, pn1));
        let rb = s.splat_f32s(l.bound[qi]);
        // ordered compares: NaN is rejected everywhere
        let row = any(s, s.less_than_f32s(d0, rb)) || any(s, s.less_than_f32s(d1, rb));
        let col = !diag && (any(s, s.less_than_f32s(d0, cb0)) || any(s, s.less_than_f32s(d1, cb1)));
        if !(row || col) {
            continue;
        }
        // SAFETY: dist holds 2 · MAX_LANES ≥ 2L values.
        unsafe {
            dist.as_mut_ptr().cast::<S::f32s>().write_unaligned(d0);
            dist.as_mut_ptr()
                .add(lanes)
                .cast::<S::f32s>()
                .write_unaligned(d1);
        }
        if row {
            for (t, &v) in dist[..2 * lanes].iter().enumerate() {
                if v < l.bound[qi] && !(diag && j + t == qi) {
                    l.push(qi, v, (j + t) as u32);
                }
            }
        }
        if col {
            for (t, &v) in dist[..2 * lanes].iter().enumerate() {
                if v < l.bound[j + t] {
                    l.push(j + t, v, qi as u32);
                }
            }
            (cb0, cb1) = bounds(l);
        }
    }
}
