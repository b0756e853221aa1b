//! The held-out estimate of the fill error and the choice of the local prior's
//! size by it ([`super::MarkerFill::tune`]).

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::local::{polish_each, Local};
use super::{missing_markers, References};
use lasesom_core::Shape;

/// Complete shapes held out by [`super::MarkerFill::tune`] (at most).
pub const HELD_OUT_SHAPES: usize = 800;

/// Ranks of the local PPCA tried by [`super::MarkerFill::tune`].
pub const RANKS: [usize; 5] = [4, 6, 8, 10, 12];

/// Neighbourhood sizes tried by [`super::MarkerFill::tune`].
pub const NEIGHBOURS: [usize; 3] = [75, 150, 300];

/// The fill error measured by hiding markers on complete shapes (metres, 3-D RMS).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FillEstimate {
    /// RMS 3-D error over every hidden marker.
    pub rms: f64,
    /// Standard error of `rms` (from the spread of the squared errors).
    pub rms_se: f64,
    /// Over the hidden interior markers (`None` without any).
    pub interior: Option<f64>,
    /// Over the hidden end markers (first and last; `None` without any).
    pub ends: Option<f64>,
    /// Markers hidden.
    pub markers: usize,
    /// Complete shapes they were hidden on.
    pub shapes: usize,
    /// Rank of the local PPCA chosen (the lowest RMS of [`RANKS`]).
    pub rank: usize,
    /// Neighbourhood size chosen (of [`NEIGHBOURS`], clipped to the references).
    pub neighbours: usize,
}

/// Errors of one configuration, for the interior and the ends.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct Sum {
    /// Sum of the squared errors.
    e2: f64,
    /// Sum of their squares.
    e4: f64,
    /// Markers.
    n: usize,
}

impl Sum {
    fn add(self, o: Sum) -> Sum {
        Sum {
            e2: self.e2 + o.e2,
            e4: self.e4 + o.e4,
            n: self.n + o.n,
        }
    }

    fn rms(self) -> f64 {
        (self.e2 / self.n as f64).sqrt()
    }
}

type Sums = [Sum; 2];

/// Held-out shapes (reference row, hidden markers): `n` rows drawn without
/// replacement, each given a missing pattern drawn from `patterns`.
pub(super) fn held_out(
    refs: &References,
    patterns: &[Vec<usize>],
    seed: u64,
) -> Vec<(usize, Vec<usize>)> {
    let mut rng = SplitMix(seed);
    let mut rows: Vec<usize> = (0..refs.len()).collect();
    let n = HELD_OUT_SHAPES.min(rows.len());
    for i in 0..n {
        let j = i + rng.below(rows.len() - i);
        rows.swap(i, j);
    }
    rows.truncate(n);
    rows.into_iter()
        .map(|r| (r, patterns[rng.below(patterns.len())].clone()))
        .collect()
}

/// Missing patterns to hide: those of the holed shapes with at least 3 markers
/// left, else every single marker.
pub(super) fn patterns(shapes: &[Shape], q: usize) -> Vec<Vec<usize>> {
    let holed: Vec<Vec<usize>> = shapes
        .iter()
        .filter(|s| s.len() == q)
        .filter_map(|s| missing_markers(s).ok())
        .filter(|m| !m.is_empty() && q - m.len() >= 3)
        .collect();
    if holed.is_empty() {
        (0..q).map(|j| vec![j]).collect()
    } else {
        holed
    }
}

/// Errors of the polish of each size of `cfgs` on the held-out shapes (each
/// filled from the other references).
pub(super) fn score(refs: &References, held: &[(usize, Vec<usize>)], cfgs: &[Local]) -> Vec<Sums> {
    let q = refs.q;
    let per: Vec<Vec<Sums>> = held
        .par_iter()
        .map(|(r, hide)| {
            let truth = refs.row(*r);
            let present: Vec<usize> = (0..q).filter(|j| !hide.contains(j)).collect();
            let fills = polish_each(refs, truth, &present, hide, cfgs, Some(refs.ids[*r]));
            fills
                .iter()
                .map(|fill| {
                    let mut s = [Sum::default(); 2];
                    for &j in hide {
                        // a singular posterior scores as infinitely bad
                        let e2: f64 = fill.as_ref().map_or(f64::INFINITY, |f| {
                            (0..3)
                                .map(|c| (f[3 * j + c] - truth[3 * j + c]).powi(2))
                                .sum()
                        });
                        let end = usize::from(j == 0 || j == q - 1);
                        s[end] = s[end].add(Sum {
                            e2,
                            e4: e2 * e2,
                            n: 1,
                        });
                    }
                    s
                })
                .collect()
        })
        .collect();
    (0..cfgs.len())
        .map(|c| {
            per.iter().fold([Sum::default(); 2], |a, s| {
                [a[0].add(s[c][0]), a[1].add(s[c][1])]
            })
        })
        .collect()
}

/// The estimate of one configuration's sums.
pub(super) fn estimate(s: Sums, shapes: usize, cfg: Local) -> FillEstimate {
    let all = s[0].add(s[1]);
    let n = all.n as f64;
    let (m2, m4) = (all.e2 / n, all.e4 / n);
    FillEstimate {
        rms: all.rms(),
        // delta method: se(√m) = se(m) / (2√m)
        rms_se: ((m4 - m2 * m2).max(0.0) / n).sqrt() / (2.0 * m2.sqrt()),
        interior: (s[0].n > 0).then(|| s[0].rms()),
        ends: (s[1].n > 0).then(|| s[1].rms()),
        markers: all.n,
        shapes,
        rank: cfg.rank,
        neighbours: cfg.neighbours,
    }
}

/// SplitMix64: a small seeded generator (this crate has no `rand`).
struct SplitMix(u64);

impl SplitMix {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `0..n` (`n > 0`; the modulo bias is negligible here).
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}
