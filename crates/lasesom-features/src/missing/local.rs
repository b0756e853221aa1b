//! The local shape prior of the polish: a probabilistic PCA (PPCA) of the
//! reference shapes nearest to the query, conditioned on its present markers.

use nalgebra::{DMatrix, DVector, SymmetricEigen};

use super::References;
use crate::error::{FeatureError, Result};

/// Size of one local model.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) struct Local {
    /// Reference shapes in the neighbourhood (clipped to those available).
    pub neighbours: usize,
    /// Principal components kept (clipped below the coordinates and neighbours).
    pub rank: usize,
}

/// The polish of one shape in two passes: neighbours by the present markers,
/// then again by all markers of the first pass's fill; each pass conditions the
/// local PPCA on the present coordinates only. `skip` leaves out the reference
/// of that id (the query itself in leave-one-out uses).
///
/// # Shapes
/// `flat` is a flattened `q × 3` shape (values at `missing` are ignored);
/// `present ∪ missing = 0..q`. Returns the flattened filled shape.
///
/// # Errors
/// [`FeatureError::Numerical`] when the local posterior is singular.
pub(super) fn polish(
    refs: &References,
    flat: &[f64],
    present: &[usize],
    missing: &[usize],
    cfg: Local,
    skip: Option<usize>,
) -> Result<Vec<f64>> {
    polish_each(refs, flat, present, missing, &[cfg], skip).remove(0)
}

/// [`polish`] for several sizes at once: the first pass's neighbour search is
/// shared (the `k` nearest of the largest size hold those of every smaller one).
pub(super) fn polish_each(
    refs: &References,
    flat: &[f64],
    present: &[usize],
    missing: &[usize],
    cfgs: &[Local],
    skip: Option<usize>,
) -> Vec<Result<Vec<f64>>> {
    let kmax = cfgs.iter().map(|c| c.neighbours).max().unwrap_or(1);
    let near = nearest(refs, flat, present, kmax, skip);
    let all: Vec<usize> = (0..refs.q).collect();
    cfgs.iter()
        .map(|&cfg| {
            let k = cfg.neighbours.min(near.len());
            let first = condition(refs, flat, present, &near[..k], present, missing, cfg)?;
            let again = nearest(refs, &first, &all, cfg.neighbours, skip);
            condition(refs, &first, &all, &again, present, missing, cfg)
        })
        .collect()
}

/// One pass: the weighted PPCA of the neighbours `near` (by the markers `by`)
/// and the conditional mean of the markers `missing` given `present`.
fn condition(
    refs: &References,
    flat: &[f64],
    by: &[usize],
    near: &[(f64, usize)],
    present: &[usize],
    missing: &[usize],
    cfg: Local,
) -> Result<Vec<f64>> {
    if near.is_empty() {
        return Err(FeatureError::Empty {
            what: "missing-marker fill: reference shapes of the local prior".into(),
        });
    }
    let nb = weighted(refs, flat, by, near);
    let (mean, w, sigma2) = ppca(&nb, refs.q * 3, cfg.rank);
    let coords = |m: &[usize]| -> Vec<usize> {
        m.iter()
            .flat_map(|&j| [3 * j, 3 * j + 1, 3 * j + 2])
            .collect()
    };
    let (p, m) = (coords(present), coords(missing));
    let r = w.ncols();
    let wp = DMatrix::from_fn(p.len(), r, |i, c| w[(p[i], c)]);
    let resid = DVector::from_iterator(p.len(), p.iter().map(|&i| flat[i] - mean[i]));
    let a = wp.tr_mul(&wp) + DMatrix::identity(r, r) * sigma2;
    let c = a
        .cholesky()
        .ok_or_else(|| {
            FeatureError::Numerical("missing-marker fill: singular local shape posterior".into())
        })?
        .solve(&wp.tr_mul(&resid));
    let mut out = flat.to_vec();
    for &i in &m {
        out[i] = mean[i] + (0..r).map(|k| w[(i, k)] * c[k]).sum::<f64>();
    }
    Ok(out)
}

/// The `k` references nearest to `flat` by the markers `by`, the centroids of
/// those markers removed: `(squared distance, row)`, nearest first. With
/// `a_j = x_j − f_j` the distance is `Σ|a_j|² − |Σ a_j|² / n`.
fn nearest(
    refs: &References,
    flat: &[f64],
    by: &[usize],
    k: usize,
    skip: Option<usize>,
) -> Vec<(f64, usize)> {
    let n = by.len() as f64;
    let mut d: Vec<(f64, usize)> = (0..refs.len())
        .filter(|&r| Some(refs.ids[r]) != skip)
        .map(|r| {
            let x = refs.row(r);
            let (mut s, mut ss) = ([0.0; 3], 0.0);
            for &j in by {
                for c in 0..3 {
                    let a = x[3 * j + c] - flat[3 * j + c];
                    s[c] += a;
                    ss += a * a;
                }
            }
            (ss - (s[0] * s[0] + s[1] * s[1] + s[2] * s[2]) / n, r)
        })
        .collect();
    let k = k.min(d.len()).max(1);
    if k < d.len() {
        d.select_nth_unstable_by(k - 1, |a, b| a.0.total_cmp(&b.0));
        d.truncate(k);
    }
    d.sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
    d
}

/// The neighbours `near` translated onto the query's centroid of the markers
/// `by`, each with the Gaussian weight `exp(−d²/h)` (`h` their median squared
/// distance).
///
/// # Shapes
/// Returns `(flattened aligned shape, weight)` pairs.
fn weighted(
    refs: &References,
    flat: &[f64],
    by: &[usize],
    near: &[(f64, usize)],
) -> Vec<(Vec<f64>, f64)> {
    let cq = centroid(flat, by);
    let h = near[near.len() / 2].0;
    near.iter()
        .map(|&(dist, r)| {
            let x = refs.row(r);
            let cr = centroid(x, by);
            let y = x
                .iter()
                .enumerate()
                .map(|(i, v)| v - cr[i % 3] + cq[i % 3])
                .collect();
            let weight = if h > 0.0 { (-dist / h).exp() } else { 1.0 };
            (y, weight)
        })
        .collect()
}

/// Weighted PPCA of the neighbourhood: mean, loadings `W = V_r (Λ_r − σ²)^½`
/// (`dims × r`) and the noise variance `σ²`, the mean discarded eigenvalue
/// (floored at a tiny fraction of the largest so that exact data stay solvable).
fn ppca(nb: &[(Vec<f64>, f64)], dims: usize, rank: usize) -> (Vec<f64>, DMatrix<f64>, f64) {
    let total: f64 = nb.iter().map(|(_, w)| w).sum();
    let mean: Vec<f64> = (0..dims)
        .map(|i| nb.iter().map(|(y, w)| w * y[i]).sum::<f64>() / total)
        .collect();
    let mut cov = DMatrix::<f64>::zeros(dims, dims);
    for (y, w) in nb {
        let z = DVector::from_iterator(dims, y.iter().zip(&mean).map(|(a, b)| a - b));
        cov.ger(w / total, &z, &z, 1.0);
    }
    let eig = SymmetricEigen::new(cov);
    let mut order: Vec<usize> = (0..dims).collect();
    order.sort_unstable_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    let r = rank.min(dims - 1).min(nb.len().saturating_sub(1)).max(1);
    let ev = |k: usize| eig.eigenvalues[order[k]].max(0.0);
    let tail = (r..dims).map(ev).sum::<f64>() / (dims - r) as f64;
    let sigma2 = tail.max(1e-12 * ev(0)).max(f64::MIN_POSITIVE);
    let w = DMatrix::from_fn(dims, r, |i, k| {
        eig.eigenvectors[(i, order[k])] * (ev(k) - sigma2).max(0.0).sqrt()
    });
    (mean, w, sigma2)
}

/// Centroid of the markers `idx` of a flattened shape.
fn centroid(flat: &[f64], idx: &[usize]) -> [f64; 3] {
    let n = idx.len() as f64;
    std::array::from_fn(|c| idx.iter().map(|&j| flat[3 * j + c]).sum::<f64>() / n)
}
