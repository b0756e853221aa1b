//! Random draws of gripper states inside a class box `lo ..= hi` (one range per
//! gripper coordinate), shared by the bar and the sheet generators.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// A uniform draw in the box; a degenerate range (`hi <= lo`) gives `lo`.
pub(crate) fn uniform<const N: usize>(
    lo: &[f64; N],
    hi: &[f64; N],
    rng: &mut ChaCha8Rng,
) -> [f64; N] {
    std::array::from_fn(|k| {
        if hi[k] > lo[k] {
            rng.random_range(lo[k]..=hi[k])
        } else {
            lo[k]
        }
    })
}

/// A reflected random-walk step from `cur` of relative size `step` (a fraction
/// of each range): a normal step, reflected at the box walls (up to four times),
/// then clamped. A degenerate range gives `lo`.
pub(crate) fn reflected_step<const N: usize>(
    cur: &[f64; N],
    lo: &[f64; N],
    hi: &[f64; N],
    step: f64,
    rng: &mut ChaCha8Rng,
) -> [f64; N] {
    let n = Normal::new(0.0, 1.0).expect("unit normal");
    std::array::from_fn(|k| {
        let w = hi[k] - lo[k];
        if w <= 0.0 {
            return lo[k];
        }
        let mut x = cur[k] + step * w * n.sample(rng);
        for _ in 0..4 {
            if x < lo[k] {
                x = 2.0 * lo[k] - x;
            }
            if x > hi[k] {
                x = 2.0 * hi[k] - x;
            }
        }
        x.clamp(lo[k], hi[k])
    })
}
