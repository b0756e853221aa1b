//! Chamfer loss for training: nearest neighbours outside the autodiff graph,
//! back-propagation through the gathered pairs only.
//!
//! `CD(P, T) = Σ_{p∈P} min_{t∈T} ‖p − t‖² + Σ_{t∈T} min_{p∈P} ‖p − t‖²` (paper,
//! Eq. 3), averaged over the batch. Away from ties the `min` is a selection, so
//! the gradient of the gathered form equals that of the `N × M` matrix form, at
//! `O(B·(N + M))` autodiff cost instead of `O(B·N·M)`.
//!
//! The nearest neighbours are those of [`lasesom_features::chamfer`] (the one
//! nearest-neighbour search for Chamfer in the workspace; [`ChamferMethod::Auto`]
//! picks its tiled brute force or its kd-trees), on the batch's `f32`
//! coordinates widened to `f64`.

use burn::prelude::*;
use lasesom_core::Shape;
use lasesom_features::chamfer::{chamfer_batch, ChamferMethod, ChamferOptions};

use crate::ModelError;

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

/// The clouds of a flat `[B·N·3]` batch, widened to `f64`.
fn clouds(flat: &[f32], batch: usize) -> Vec<Shape> {
    let n = flat.len() / 3 / batch.max(1);
    flat.chunks_exact(3 * n.max(1))
        .take(batch)
        .map(|c| {
            c.chunks_exact(3)
                .map(|p| [f64::from(p[0]), f64::from(p[1]), f64::from(p[2])])
                .collect()
        })
        .collect()
}

/// Nearest neighbours both ways for `batch` pairs of clouds given as flat
/// `[B·N·3]` / `[B·M·3]` coordinates, by [`chamfer_batch`] (parallel over the
/// batch; `Auto` method, so brute force with ties to the lowest index at the
/// training sizes).
///
/// # Shapes
/// `pred`: `B·N·3`, `target`: `B·M·3` values, `N, M ≥ 1`.
///
/// # Errors
/// [`ModelError::Features`] when a cloud holds a non-finite coordinate or is
/// empty.
pub fn nearest_pairs(
    pred: &[f32],
    target: &[f32],
    batch: usize,
) -> Result<NearestPairs, ModelError> {
    let n = pred.len() / 3 / batch.max(1);
    let m = target.len() / 3 / batch.max(1);
    let opts = ChamferOptions {
        method: ChamferMethod::Auto,
        ..ChamferOptions::default()
    };
    let per =
        chamfer_batch(&clouds(pred, batch), &clouds(target, batch), opts).map_err(|source| {
            ModelError::FeatureStep {
                step: "Chamfer loss",
                source,
            }
        })?;
    let mut out = NearestPairs {
        pred_to_target: Vec::with_capacity(batch * n),
        target_to_pred: Vec::with_capacity(batch * m),
    };
    for (b, r) in per.iter().enumerate() {
        out.pred_to_target
            .extend(r.a_to_b.iter().map(|&j| (b * m + j) as i64));
        out.target_to_pred
            .extend(r.b_to_a.iter().map(|&i| (b * n + i) as i64));
    }
    Ok(out)
}

fn to_f32<const D: usize>(t: &Tensor<D>) -> Vec<f32> {
    t.clone()
        .into_data()
        .convert::<f32>()
        .try_to_vec::<f32>()
        .expect("f32 data")
}

/// Chamfer loss (mean over the batch of the per-pair sum both ways) by gathering
/// nearest pairs found outside the graph ([`nearest_pairs`]). `target` is
/// treated as a constant. When a cloud holds a non-finite coordinate (a
/// diverging network), the loss is non-finite too (the sum of both batches),
/// which the training loop reports as divergence.
///
/// # Shapes
/// `pred`: `[B, N, 3]`, `target`: `[B, M, 3]` → scalar `[1]`.
pub fn chamfer_gathered(pred: Tensor<3>, target: Tensor<3>) -> Tensor<1> {
    let [b, n, _] = pred.dims();
    let m = target.dims()[1];
    let (pv, tv) = (to_f32(&pred), to_f32(&target));
    let Ok(pairs) = nearest_pairs(&pv, &tv, b) else {
        return pred.sum() + target.sum();
    };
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
