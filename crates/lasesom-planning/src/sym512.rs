//! Self-kNN candidate search with an AVX-512 distance kernel over the symmetric half
//! of the distance matrix (x86-64 only, chosen at run time).
//!
//! Every pair `i < j` from two different 384-point blocks is computed once, in `f32`,
//! as `‖x_i‖² + ‖x_j‖² − 2 x_i·x_j`, and offered to both rows' candidate lists (pairs
//! inside one block, under 1 % of the work at 100k points, are computed both ways).
//! The kernel keeps a `12 × 32` tile of dot products in registers and compares the
//! tile's distances against each row's and each column's current worst kept
//! candidate, so almost every pair is rejected by two vector compares. Each thread
//! keeps its own lists for all rows (no locking); they are merged at the end. The
//! caller re-ranks the candidates with exact `f64` distances and certifies the
//! result (see `knn::brute_with`).

#![allow(unsafe_code)]

use std::arch::x86_64::*;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Rows per register tile.
const MR: usize = 12;
/// Columns per register tile (two 16-lane vectors).
const NR: usize = 32;
/// Rows (and columns) per cache block; a multiple of `lcm(MR, NR) = 96`.
const BLOCK: usize = 384;
/// Candidate buffer length per row, in multiples of `cap`.
const BUF: usize = 4;

/// True when the CPU has the instructions the kernel needs.
pub(crate) fn available() -> bool {
    is_x86_feature_detected!("avx512f")
}

/// Approximate bytes of the candidate buffers [`self_candidates`] allocates for `n`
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

/// Data laid out for the kernel.
struct Packed {
    d: usize,
    /// Row groups of `MR` points, `[group][c][MR]`.
    rows: Vec<f32>,
    /// Column panels of 16 points, `[panel][c][16]`.
    cols: Vec<f32>,
    /// Squared norms (`+inf` for padding).
    norms: Vec<f32>,
}

/// The `cap` smallest approximate squared distances of every point to the other
/// points, per row sorted ascending, as `(values, indices)` of `n × cap` (rows with
/// fewer than `cap` other points cannot occur: the caller ensures `cap < n`).
///
/// # Shapes
/// `x` is `n × d` (`f32`, ideally centred), `norms` its `n` squared row norms.
pub(crate) fn self_candidates(
    x: &[f32],
    norms: &[f32],
    n: usize,
    d: usize,
    cap: usize,
) -> (Vec<f32>, Vec<u32>) {
    assert!(available() && cap < n && x.len() == n * d && norms.len() == n);
    let np = n.div_ceil(BLOCK) * BLOCK;
    let mut p = Packed {
        d,
        rows: vec![0.0; np * d],
        cols: vec![0.0; np * d],
        norms: vec![f32::INFINITY; np],
    };
    p.norms[..n].copy_from_slice(norms);
    for i in 0..n {
        let (g, r) = (i / MR, i % MR);
        let (pa, l) = (i / 16, i % 16);
        for c in 0..d {
            let v = x[i * d + c];
            p.rows[(g * d + c) * MR + r] = v;
            p.cols[(pa * d + c) * 16 + l] = v;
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
            // SAFETY: `available()` was checked above; all offsets stay inside the
            // padded arrays (blocks are multiples of MR and NR).
            unsafe { block_pair(&p, &mut l, bi * BLOCK, bj * BLOCK) };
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
#[target_feature(enable = "avx512f")]
unsafe fn block_pair(p: &Packed, l: &mut Lists, i0: usize, j0: usize) {
    let diag = i0 == j0;
    let mut i = i0;
    while i < i0 + BLOCK {
        let mut j = j0;
        while j < j0 + BLOCK {
            // SAFETY: forwarded from the caller.
            unsafe { tile(p, l, i, j, diag) };
            j += NR;
        }
        i += MR;
    }
}

#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn tile(p: &Packed, l: &mut Lists, i: usize, j: usize, diag: bool) {
    let d = p.d;
    let a = unsafe { p.rows.as_ptr().add((i / MR) * d * MR) };
    let b0 = unsafe { p.cols.as_ptr().add((j / 16) * d * 16) };
    let b1 = unsafe { b0.add(d * 16) };
    let mut acc = [_mm512_setzero_ps(); 2 * MR];
    for c in 0..d {
        let v0 = unsafe { _mm512_loadu_ps(b0.add(c * 16)) };
        let v1 = unsafe { _mm512_loadu_ps(b1.add(c * 16)) };
        let ar = unsafe { a.add(c * MR) };
        for r in 0..MR {
            let s = _mm512_set1_ps(unsafe { *ar.add(r) });
            acc[2 * r] = _mm512_fmadd_ps(s, v0, acc[2 * r]);
            acc[2 * r + 1] = _mm512_fmadd_ps(s, v1, acc[2 * r + 1]);
        }
    }
    let m2 = _mm512_set1_ps(-2.0);
    let pn0 = unsafe { _mm512_loadu_ps(p.norms.as_ptr().add(j)) };
    let pn1 = unsafe { _mm512_loadu_ps(p.norms.as_ptr().add(j + 16)) };
    let mut cb0 = unsafe { _mm512_loadu_ps(l.bound.as_ptr().add(j)) };
    let mut cb1 = unsafe { _mm512_loadu_ps(l.bound.as_ptr().add(j + 16)) };
    for r in 0..MR {
        let qi = i + r;
        let qn = _mm512_set1_ps(p.norms[qi]);
        let d0 = _mm512_fmadd_ps(acc[2 * r], m2, _mm512_add_ps(qn, pn0));
        let d1 = _mm512_fmadd_ps(acc[2 * r + 1], m2, _mm512_add_ps(qn, pn1));
        let rb = _mm512_set1_ps(l.bound[qi]);
        let rm = (_mm512_cmp_ps_mask::<_CMP_LT_OQ>(d0, rb) as u32)
            | ((_mm512_cmp_ps_mask::<_CMP_LT_OQ>(d1, rb) as u32) << 16);
        let cm = if diag {
            0
        } else {
            (_mm512_cmp_ps_mask::<_CMP_LT_OQ>(d0, cb0) as u32)
                | ((_mm512_cmp_ps_mask::<_CMP_LT_OQ>(d1, cb1) as u32) << 16)
        };
        if rm | cm == 0 {
            continue;
        }
        let mut dist = [0.0f32; NR];
        unsafe {
            _mm512_storeu_ps(dist.as_mut_ptr(), d0);
            _mm512_storeu_ps(dist.as_mut_ptr().add(16), d1);
        }
        let mut bits = rm;
        while bits != 0 {
            let t = bits.trailing_zeros() as usize;
            bits &= bits - 1;
            if diag && j + t == qi {
                continue;
            }
            l.push(qi, dist[t], (j + t) as u32);
        }
        let mut bits = cm;
        if bits != 0 {
            while bits != 0 {
                let t = bits.trailing_zeros() as usize;
                bits &= bits - 1;
                l.push(j + t, dist[t], qi as u32);
            }
            cb0 = unsafe { _mm512_loadu_ps(l.bound.as_ptr().add(j)) };
            cb1 = unsafe { _mm512_loadu_ps(l.bound.as_ptr().add(j + 16)) };
        }
    }
}
