//! A balanced KD-tree for exact k-nearest-neighbour search in low dimension.
//!
//! Points are stored in leaf order (a permutation of the input), so a leaf is a
//! contiguous run and consecutive self-queries walk the same part of the tree. The
//! tree is complete: every internal node splits its run at the median of its widest
//! coordinate, and all leaves sit at the same depth, so node positions and leaf runs
//! follow from the run bounds and need not be stored.
//!
//! Exactness: distances are computed exactly as the linear scan does (`Σ (q_c − p_c)²`
//! in coordinate order, `f64`), candidates compare by `(distance, index)`, and a
//! subtree is skipped only when a lower bound of its distances — formed from terms
//! that are each at most the corresponding term of any point inside, summed in the
//! same order, hence never above the point's computed distance — is strictly worse
//! than the current k-th. The result therefore equals the linear scan, ties included.

use rayon::prelude::*;

/// Largest leaf run.
const LEAF: usize = 32;
const _: () = assert!(LEAF <= 64);

pub(crate) struct KdTree<const D: usize> {
    n: usize,
    depth: u32,
    /// Points in leaf order.
    pts: Vec<[f64; D]>,
    /// The same points leaf by leaf, coordinate-major: leaf `l`'s coordinate `c`
    /// of its `t`-th point at `(l · D + c) · LEAF + t` (so a leaf's distances
    /// vectorise across its points).
    soa: Vec<f64>,
    /// Original index of each stored point.
    ids: Vec<u32>,
    /// Internal nodes in depth-first order: split coordinate and value.
    split_dim: Vec<u8>,
    split_val: Vec<f64>,
}

/// The `k` best `(squared distance, index)` pairs seen so far, sorted. Each pair
/// is one `u128` key: the distance's bits (a non-negative `f64` orders like its
/// bits) above the index, so one comparison orders by distance, then index.
pub(crate) struct Top {
    k: usize,
    len: usize,
    keys: Vec<u128>,
    /// Squared distance of the k-th (`+inf` while fewer than `k`).
    bound: f64,
}

#[inline]
fn key(s: f64, j: u32) -> u128 {
    (u128::from(s.to_bits()) << 32) | u128::from(j)
}

impl Top {
    pub(crate) fn new(k: usize) -> Self {
        Self {
            k,
            len: 0,
            keys: vec![0; k],
            bound: f64::INFINITY,
        }
    }

    fn clear(&mut self) {
        self.len = 0;
        self.bound = f64::INFINITY;
    }

    /// Inserts `(s, j)` when it beats the k-th in `(distance, index)` order; callers
    /// only offer `s ≤ bound`.
    #[inline]
    fn offer(&mut self, s: f64, j: u32) {
        let (k, x) = (self.k, key(s, j));
        let keys = &mut self.keys[..k];
        let mut pos = if self.len == k {
            if x > keys[k - 1] {
                return;
            }
            k - 1
        } else {
            self.len += 1;
            self.len - 1
        };
        while pos > 0 && keys[pos - 1] > x {
            keys[pos] = keys[pos - 1];
            pos -= 1;
        }
        keys[pos] = x;
        if self.len == k {
            self.bound = f64::from_bits((keys[k - 1] >> 32) as u64);
        }
    }

    /// Writes the indices and squared distances.
    fn write(&self, ids: &mut [u32], d2: &mut [f64]) {
        for ((&x, i), d) in self.keys[..self.k].iter().zip(ids).zip(d2) {
            *i = x as u32;
            *d = f64::from_bits((x >> 32) as u64);
        }
    }
}

impl<const D: usize> KdTree<D> {
    /// Builds the tree over the rows of `points` (`n × d`, `d ≤ D`, zero-padded).
    pub(crate) fn new(points: &[f64], n: usize, d: usize) -> Self {
        assert!(d <= D && D <= 255 && points.len() == n * d && n > 0);
        let mut depth = 0u32;
        while n.div_ceil(1 << depth) > LEAF {
            depth += 1;
        }
        // (point, index) records, permuted in place into leaf order
        let mut recs: Vec<([f64; D], u32)> = (0..n)
            .into_par_iter()
            .map(|i| {
                let mut a = [0.0; D];
                a[..d].copy_from_slice(&points[i * d..(i + 1) * d]);
                (a, i as u32)
            })
            .collect();
        let internal = (1usize << depth) - 1;
        let mut split_dim = vec![0u8; internal];
        let mut split_val = vec![0.0f64; internal];
        build_rec(&mut recs, &mut split_dim, &mut split_val, d);
        let ids: Vec<u32> = recs.iter().map(|r| r.1).collect();
        let pts: Vec<[f64; D]> = recs.into_iter().map(|r| r.0).collect();
        let leaves = 1usize << depth;
        let mut soa = vec![0.0f64; leaves * D * LEAF];
        leaf_runs(0, n, depth, &mut |l, lo, hi| {
            for t in lo..hi {
                for c in 0..D {
                    soa[(l * D + c) * LEAF + t - lo] = pts[t][c];
                }
            }
        });
        Self {
            n,
            depth,
            pts,
            soa,
            ids,
            split_dim,
            split_val,
        }
    }

    /// Nearest `top.k` points to `q`, skipping stored index `skip`.
    fn search(&self, q: &[f64; D], skip: u32, top: &mut Top) {
        let mut off = [0.0f64; D];
        self.rec(q, skip, top, &mut off, 0, 0, self.depth, 0, self.n);
    }

    #[allow(clippy::too_many_arguments)]
    fn rec(
        &self,
        q: &[f64; D],
        skip: u32,
        top: &mut Top,
        off: &mut [f64; D],
        node: usize,
        leaf: usize,
        levels: u32,
        lo: usize,
        hi: usize,
    ) {
        if levels == 0 {
            // all LEAF slots at once (same per-point operations and order as the
            // linear scan, so the same values), then the few that can enter
            let base = &self.soa[leaf * D * LEAF..(leaf + 1) * D * LEAF];
            let mut s = [0.0f64; LEAF];
            for c in 0..D {
                let col = &base[c * LEAF..(c + 1) * LEAF];
                for t in 0..LEAF {
                    let e = q[c] - col[t];
                    s[t] += e * e;
                }
            }
            let bound = top.bound;
            let mut mask = 0u64;
            for t in 0..LEAF {
                mask |= u64::from(s[t] <= bound) << t;
            }
            mask &= (1u64 << (hi - lo)) - 1;
            while mask != 0 {
                let t = mask.trailing_zeros() as usize;
                mask &= mask - 1;
                if s[t] <= top.bound {
                    let j = self.ids[lo + t];
                    if j != skip {
                        top.offer(s[t], j);
                    }
                }
            }
            return;
        }
        let dim = self.split_dim[node] as usize;
        let diff = q[dim] - self.split_val[node];
        let mid = lo + (hi - lo) / 2;
        let (left, right) = (node + 1, node + (1 << (levels - 1)));
        let half = 1usize << (levels - 1);
        let (near, far, nr, fr) = if diff < 0.0 {
            (left, right, (leaf, lo, mid), (leaf + half, mid, hi))
        } else {
            (right, left, (leaf + half, mid, hi), (leaf, lo, mid))
        };
        self.rec(q, skip, top, off, near, nr.0, levels - 1, nr.1, nr.2);
        // (the new offset from a register: no store-to-load round trip)
        let mut rd = 0.0;
        for c in 0..D {
            let o = if c == dim { diff } else { off[c] };
            rd += o * o;
        }
        if rd <= top.bound {
            let old = off[dim];
            off[dim] = diff;
            self.rec(q, skip, top, off, far, fr.0, levels - 1, fr.1, fr.2);
            off[dim] = old;
        }
    }

    /// The `k` nearest other points of every point (`n × k`, nearest first, ties by
    /// index), as `(indices, squared distances)`.
    pub(crate) fn self_knn(&self, k: usize) -> (Vec<u32>, Vec<f64>) {
        let n = self.n;
        let mut io = vec![0u32; n * k];
        let mut d2o = vec![0.0f64; n * k];
        const CH: usize = 512;
        io.par_chunks_mut(CH * k)
            .zip(d2o.par_chunks_mut(CH * k))
            .enumerate()
            .for_each(|(c, (ib, db))| {
                let mut top = Top::new(k);
                for r in 0..ib.len() / k {
                    let t = c * CH + r;
                    top.clear();
                    self.search(&self.pts[t], self.ids[t], &mut top);
                    top.write(&mut ib[r * k..(r + 1) * k], &mut db[r * k..(r + 1) * k]);
                }
            });
        // back from leaf order to input order
        to_input_order(&self.ids, k, &io, &d2o)
    }

    /// The `k` nearest points of each query row (`m × d` with `d ≤ D`), visited in
    /// the given order (a spatially coherent one keeps the tree in cache).
    pub(crate) fn query(
        &self,
        queries: &[f64],
        d: usize,
        order: &[u32],
        k: usize,
    ) -> (Vec<u32>, Vec<f64>) {
        let m = order.len();
        let mut io = vec![0u32; m * k];
        let mut d2o = vec![0.0f64; m * k];
        const CH: usize = 256;
        io.par_chunks_mut(CH * k)
            .zip(d2o.par_chunks_mut(CH * k))
            .zip(order.par_chunks(CH))
            .for_each(|((ib, db), oc)| {
                let mut top = Top::new(k);
                for (r, &qi) in oc.iter().enumerate() {
                    let qi = qi as usize;
                    let mut q = [0.0f64; D];
                    q[..d].copy_from_slice(&queries[qi * d..(qi + 1) * d]);
                    top.clear();
                    self.search(&q, u32::MAX, &mut top);
                    top.write(&mut ib[r * k..(r + 1) * k], &mut db[r * k..(r + 1) * k]);
                }
            });
        to_input_order(order, k, &io, &d2o)
    }
}

/// Rows of `k` results computed in a visit order (row `r` belongs to input row
/// `order[r]`, `order` a permutation) put back in input order.
pub(crate) fn to_input_order(
    order: &[u32],
    k: usize,
    idx: &[u32],
    d2: &[f64],
) -> (Vec<u32>, Vec<f64>) {
    let m = order.len();
    let mut inv = vec![0u32; m];
    for (r, &i) in order.iter().enumerate() {
        inv[i as usize] = r as u32;
    }
    let mut io = vec![0u32; m * k];
    let mut d2o = vec![0.0f64; m * k];
    io.par_chunks_mut(k)
        .zip(d2o.par_chunks_mut(k))
        .zip(inv.par_iter())
        .for_each(|((ir, dr), &r)| {
            let r = r as usize;
            ir.copy_from_slice(&idx[r * k..(r + 1) * k]);
            dr.copy_from_slice(&d2[r * k..(r + 1) * k]);
        });
    (io, d2o)
}

/// Calls `f(leaf, lo, hi)` for every leaf run of a complete tree of `levels` over
/// `lo..hi`, left to right.
fn leaf_runs(lo: usize, hi: usize, levels: u32, f: &mut impl FnMut(usize, usize, usize)) {
    fn go(lo: usize, hi: usize, levels: u32, leaf: usize, f: &mut impl FnMut(usize, usize, usize)) {
        if levels == 0 {
            f(leaf, lo, hi);
            return;
        }
        let mid = lo + (hi - lo) / 2;
        go(lo, mid, levels - 1, leaf, f);
        go(mid, hi, levels - 1, leaf + (1 << (levels - 1)), f);
    }
    go(lo, hi, levels, 0, f);
}

/// Splits `recs` at the median of its widest coordinate (estimated from a sample;
/// any choice keeps the search exact), recursively, writing the splits in
/// depth-first order (`dims.len() = 2^levels − 1`).
fn build_rec<const D: usize>(
    recs: &mut [([f64; D], u32)],
    dims: &mut [u8],
    vals: &mut [f64],
    d: usize,
) {
    if dims.is_empty() {
        return;
    }
    let mut best = (0usize, f64::NEG_INFINITY);
    let step = (recs.len() / 256).max(1);
    for c in 0..d {
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for r in recs.iter().step_by(step) {
            lo = lo.min(r.0[c]);
            hi = hi.max(r.0[c]);
        }
        if hi - lo > best.1 {
            best = (c, hi - lo);
        }
    }
    let c = best.0;
    let mid = recs.len() / 2;
    recs.select_nth_unstable_by(mid, |a, b| a.0[c].total_cmp(&b.0[c]));
    dims[0] = c as u8;
    vals[0] = recs[mid].0[c];
    let half = (dims.len() - 1) / 2;
    let (ld, rd) = dims[1..].split_at_mut(half);
    let (lv, rv) = vals[1..].split_at_mut(half);
    let (lr, rr) = recs.split_at_mut(mid);
    if lr.len() > 16_384 {
        rayon::join(|| build_rec(lr, ld, lv, d), || build_rec(rr, rd, rv, d));
    } else {
        build_rec(lr, ld, lv, d);
        build_rec(rr, rd, rv, d);
    }
}
