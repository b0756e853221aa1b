//! Chamfer loss for training: nearest neighbours outside the autodiff graph,
//! back-propagation through the gathered pairs only.
//!
//! `CD(P, T) = Σ_{p∈P} min_{t∈T} ‖p − t‖² + Σ_{t∈T} min_{p∈P} ‖p − t‖²` (paper,
//! Eq. 2), averaged over the batch. Away from ties the `min` is a selection, so
//! the gradient of the gathered form equals that of the `N × M` matrix form
//! ([`chamfer_matrix`]), at `O(B·(N + M))` autodiff cost instead of `O(B·N·M)`.

use burn::prelude::*;
use rayon::prelude::*;

/// Nearest-neighbour indices between the clouds of a batch.
#[derive(Clone, Debug, PartialEq)]
pub struct NearestPairs {
    /// For every predicted point (flat index `b·N + i`), the flat index
    /// `b·M + j` of its nearest target point.
    pub pred_to_target: Vec<i64>,
    /// For every target point (flat index `b·M + j`), the flat index `b·N + i`
    /// of its nearest predicted point.
    pub target_to_pred: Vec<i64>,
}

/// Brute-force nearest neighbours both ways for `batch` pairs of clouds given
/// as flat `[B·N·3]` / `[B·M·3]` coordinates (parallel over the batch). Ties go
/// to the lowest index.
///
/// # Shapes
/// `pred`: `B·N·3`, `target`: `B·M·3` values.
pub fn nearest_pairs(pred: &[f32], target: &[f32], batch: usize) -> NearestPairs {
    let n = pred.len() / 3 / batch.max(1);
    let m = target.len() / 3 / batch.max(1);
    let per: Vec<(Vec<i64>, Vec<i64>)> = (0..batch)
        .into_par_iter()
        .map(|b| {
            let p = &pred[b * n * 3..(b + 1) * n * 3];
            let t = &target[b * m * 3..(b + 1) * m * 3];
            let mut best_p = vec![(f32::INFINITY, 0usize); n];
            let mut best_t = vec![(f32::INFINITY, 0usize); m];
            for (i, pi) in p.chunks_exact(3).enumerate() {
                let (mut bd, mut bj) = (f32::INFINITY, 0usize);
                for (j, tj) in t.chunks_exact(3).enumerate() {
                    let dx = pi[0] - tj[0];
                    let dy = pi[1] - tj[1];
                    let dz = pi[2] - tj[2];
                    let d = dx * dx + dy * dy + dz * dz;
                    if d < bd {
                        bd = d;
                        bj = j;
                    }
                    if d < best_t[j].0 {
                        best_t[j] = (d, i);
                    }
                }
                best_p[i] = (bd, bj);
            }
            (
                best_p.iter().map(|&(_, j)| (b * m + j) as i64).collect(),
                best_t.iter().map(|&(_, i)| (b * n + i) as i64).collect(),
            )
        })
        .collect();
    let mut out = NearestPairs {
        pred_to_target: Vec::with_capacity(batch * n),
        target_to_pred: Vec::with_capacity(batch * m),
    };
    for (a, b) in per {
        out.pred_to_target.extend(a);
        out.target_to_pred.extend(b);
    }
    out
}

/// Chamfer loss (mean over the batch of the per-pair sum both ways) by gathering
/// nearest pairs found outside the graph. `target` is treated as a constant.
///
/// # Shapes
/// `pred`: `[B, N, 3]`, `target`: `[B, M, 3]` → scalar `[1]`.
pub fn chamfer_gathered(pred: Tensor<3>, target: Tensor<3>) -> Tensor<1> {
    let [b, n, _] = pred.dims();
    let m = target.dims()[1];
    let pv = pred
        .clone()
        .into_data()
        .convert::<f32>()
        .try_to_vec::<f32>()
        .expect("f32 data");
    let tv = target
        .clone()
        .into_data()
        .convert::<f32>()
        .try_to_vec::<f32>()
        .expect("f32 data");
    let pairs = nearest_pairs(&pv, &tv, b);
    let device = pred.device();
    let pf = pred.reshape([b * n, 3]);
    let tf = target.reshape([b * m, 3]);
    // the target side is constant: gather it on the host
    let gathered_t: Vec<f32> = pairs
        .pred_to_target
        .iter()
        .flat_map(|&j| tv[j as usize * 3..j as usize * 3 + 3].iter().copied())
        .collect();
    let t1 = Tensor::<2>::from_data(TensorData::new(gathered_t, [b * n, 3]), &device);
    let idx = Tensor::<1, Int>::from_data(TensorData::new(pairs.target_to_pred, [b * m]), &device);
    let p2 = pf.clone().select(0, idx);
    let term1 = (pf - t1).square().sum();
    let term2 = (p2 - tf).square().sum();
    (term1 + term2).div_scalar(b as f64)
}

/// Chamfer loss by the full `[B, N, M]` squared-distance matrix (the reference
/// formulation; memory- and time-hungry, used to check [`chamfer_gathered`]).
///
/// # Shapes
/// `pred`: `[B, N, 3]`, `target`: `[B, M, 3]` → scalar `[1]`.
pub fn chamfer_matrix(pred: Tensor<3>, target: Tensor<3>) -> Tensor<1> {
    let b = pred.dims()[0];
    let a2 = pred.clone().square().sum_dim(2); // [B,N,1]
    let b2 = target.clone().square().sum_dim(2).swap_dims(1, 2); // [B,1,M]
    let d = (a2 + b2 - pred.matmul(target.swap_dims(1, 2)).mul_scalar(2.0)).clamp_min(0.0);
    (d.clone().min_dim(2).sum() + d.min_dim(1).sum()).div_scalar(b as f64)
}

/// Chamfer distance of two clouds in `f64` (brute force), sum both ways.
pub fn chamfer_f64(a: &[[f64; 3]], b: &[[f64; 3]]) -> f64 {
    let nearest = |p: &[f64; 3], set: &[[f64; 3]]| {
        set.iter()
            .map(|q| (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2))
            .fold(f64::INFINITY, f64::min)
    };
    a.iter().map(|p| nearest(p, b)).sum::<f64>() + b.iter().map(|q| nearest(q, a)).sum::<f64>()
}
