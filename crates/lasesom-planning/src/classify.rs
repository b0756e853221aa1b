//! kNN classification of codes and stratified k-fold cross-validation.
//!
//! Votes are uniform; a tie between classes goes to the smallest class label and
//! neighbours at equal distance are ordered by index, which is what scikit-learn's
//! `KNeighborsClassifier(weights="uniform")` does. [`stratified_folds`] without
//! shuffling reproduces scikit-learn's `StratifiedKFold(shuffle=False)` exactly.

use lasesom_core::{CoreError, Mat};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::error::{param, PlanningError, Result};
use crate::knn::{KnnIndex, Neighbors};

/// A k-nearest-neighbour classifier over labelled points (codes or features).
#[derive(Debug)]
pub struct KnnClassifier {
    index: KnnIndex,
    labels: Vec<usize>,
    n_classes: usize,
    k: usize,
}

/// What [`KnnClassifier::predict_votes`] found for each query.
#[derive(Clone, Debug, PartialEq)]
pub struct Votes {
    /// Predicted class (majority vote; ties to the smallest label).
    pub labels: Vec<usize>,
    /// Share of the `k` votes each class got (`m × C`).
    pub shares: Mat,
    /// Distance to the nearest labelled point.
    pub nearest: Vec<f64>,
}

/// Majority label among neighbour labels; ties go to the smallest label.
fn vote(neigh: &[u32], labels: &[usize], counts: &mut [u32]) -> usize {
    counts.iter_mut().for_each(|c| *c = 0);
    for &j in neigh {
        counts[labels[j as usize]] += 1;
    }
    let mut best = 0;
    for (c, &v) in counts.iter().enumerate() {
        if v > counts[best] {
            best = c;
        }
    }
    best
}

fn check_labels(points: &Mat, labels: &[usize]) -> Result<usize> {
    if labels.len() != points.rows {
        return Err(CoreError::Dim {
            what: "labels (one per point)".into(),
            expected: points.rows,
            got: labels.len(),
        }
        .into());
    }
    labels
        .iter()
        .max()
        .map(|m| m + 1)
        .ok_or_else(|| PlanningError::Empty("labels".into()))
}

impl KnnClassifier {
    /// Indexes labelled points.
    ///
    /// # Shapes
    /// `points` is `n × d`, `labels` has `n` entries (class ids `0..C`).
    ///
    /// # Errors
    /// [`CoreError::Dim`] when the label count differs from the point count,
    /// [`PlanningError::Param`] when `k` is 0 or exceeds `n`, and the errors of
    /// [`KnnIndex::new`].
    pub fn fit(points: &Mat, labels: &[usize], k: usize) -> Result<Self> {
        let n_classes = check_labels(points, labels)?;
        if k == 0 || k > points.rows {
            return Err(param(
                "k",
                format!(
                    "must be in 1..={} (the number of labelled points), got {k}",
                    points.rows
                ),
            ));
        }
        Ok(Self {
            index: KnnIndex::new(points)?,
            labels: labels.to_vec(),
            n_classes,
            k,
        })
    }

    /// Number of neighbours that vote.
    pub fn k(&self) -> usize {
        self.k
    }

    /// Number of classes (largest label + 1).
    pub fn n_classes(&self) -> usize {
        self.n_classes
    }

    /// The underlying index.
    pub fn index(&self) -> &KnnIndex {
        &self.index
    }

    /// Predicted class of each query row.
    ///
    /// # Shapes
    /// `queries` is `m × d`; the result has `m` labels.
    ///
    /// # Errors
    /// As [`KnnIndex::query`].
    pub fn predict(&self, queries: &Mat) -> Result<Vec<usize>> {
        let nb = self.index.query(queries, self.k)?;
        Ok(self.vote_all(&nb, self.k))
    }

    /// Predicted class of each query row with the vote shares behind it and
    /// the distance to the nearest labelled point.
    ///
    /// # Shapes
    /// `queries` is `m × d`; `shares` is `m × C` (each row sums to 1).
    ///
    /// # Errors
    /// As [`KnnIndex::query`].
    pub fn predict_votes(&self, queries: &Mat) -> Result<Votes> {
        let nb = self.index.query(queries, self.k)?;
        let labels = self.vote_all(&nb, self.k);
        let mut shares = Mat::zeros(nb.len(), self.n_classes);
        let mut nearest = Vec::with_capacity(nb.len());
        for i in 0..nb.len() {
            let (idx, dist) = nb.row(i);
            for &j in &idx[..self.k] {
                shares.row_mut(i)[self.labels[j as usize]] += 1.0 / self.k as f64;
            }
            nearest.push(dist[0]);
        }
        Ok(Votes {
            labels,
            shares,
            nearest,
        })
    }

    fn vote_all(&self, nb: &Neighbors, k: usize) -> Vec<usize> {
        let mut counts = vec![0u32; self.n_classes];
        (0..nb.len())
            .map(|i| vote(&nb.row(i).0[..k], &self.labels, &mut counts))
            .collect()
    }
}

/// Settings of a cross-validated choice of k.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CvConfig {
    /// Number of folds (≥ 2).
    pub folds: usize,
    /// The k values to evaluate.
    pub k_values: Vec<usize>,
    /// Shuffle each class before assigning folds (scikit-learn's `shuffle=True`).
    pub shuffle: bool,
    /// Seed of the shuffle.
    pub seed: u64,
}

impl Default for CvConfig {
    /// 5 folds, k = 1..=30, no shuffle (the paper's Fig 7d setting), seed 0.
    fn default() -> Self {
        Self {
            folds: 5,
            k_values: (1..=30).collect(),
            shuffle: false,
            seed: 0,
        }
    }
}

/// Per-k cross-validation accuracies.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CvReport {
    /// The evaluated k values.
    pub k_values: Vec<usize>,
    /// Number of folds.
    pub folds: usize,
    /// `fold_scores[i][f]`: accuracy of `k_values[i]` on test fold `f`.
    pub fold_scores: Vec<Vec<f64>>,
    /// Mean accuracy over folds per k.
    pub mean: Vec<f64>,
    /// Population standard deviation over folds per k.
    pub std: Vec<f64>,
    /// The k with the highest mean accuracy (the smallest such k on ties).
    pub best_k: usize,
    /// Mean accuracy of `best_k`.
    pub best_accuracy: f64,
}

/// Cross-validation accuracies in feature space and in latent space (Fig 7d).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SpaceComparison {
    /// Accuracy of kNN on the features (pre-PCA / pre-encoder).
    pub feature: CvReport,
    /// Accuracy of kNN on the latent codes.
    pub latent: CvReport,
}

/// Assigns each sample a test fold, stratified by label.
///
/// Without shuffling this reproduces scikit-learn's `StratifiedKFold`: classes are
/// numbered by first appearance, the sorted class numbers are dealt round-robin to the folds to fix how many samples of each class a
/// fold gets, and each class's samples (in index order, or shuffled with `seed`) fill
/// fold 0 first, then fold 1, and so on.
///
/// # Errors
/// [`PlanningError::CrossValidation`] when `folds < 2` or there are fewer samples
/// than folds.
pub fn stratified_folds(
    labels: &[usize],
    folds: usize,
    shuffle: bool,
    seed: u64,
) -> Result<Vec<usize>> {
    if folds < 2 {
        return Err(PlanningError::CrossValidation(format!(
            "need at least 2 folds, got {folds}"
        )));
    }
    if labels.len() < folds {
        return Err(PlanningError::CrossValidation(format!(
            "{} samples cannot fill {folds} folds",
            labels.len()
        )));
    }
    // classes are numbered in order of first appearance (as scikit-learn does)
    let mut code = std::collections::HashMap::new();
    for &l in labels {
        let next = code.len();
        code.entry(l).or_insert(next);
    }
    let enc = |l: usize| code[&l];
    let mut sorted: Vec<usize> = labels.iter().map(|&l| enc(l)).collect();
    sorted.sort_unstable();
    let nc = code.len();
    // allocation[f][c] = count of class c in sorted[f::folds]
    let mut allocation = vec![vec![0usize; nc]; folds];
    for (i, &c) in sorted.iter().enumerate() {
        allocation[i % folds][c] += 1;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = vec![0usize; labels.len()];
    for c in 0..nc {
        let mut fold_of: Vec<usize> = (0..folds)
            .flat_map(|f| std::iter::repeat_n(f, allocation[f][c]))
            .collect();
        if shuffle {
            fold_of.shuffle(&mut rng);
        }
        let members = labels
            .iter()
            .enumerate()
            .filter(|&(_, &l)| enc(l) == c)
            .map(|(i, _)| i);
        for (i, f) in members.zip(fold_of) {
            out[i] = f;
        }
    }
    Ok(out)
}

/// numpy's pairwise summation (`np.sum` of a contiguous `f64` array, bit for bit),
/// so that [`stratified_group_folds`] breaks ties as scikit-learn does.
fn np_sum(a: &[f64]) -> f64 {
    let n = a.len();
    if n < 8 {
        return a.iter().fold(0.0, |r, &x| r + x);
    }
    if n > 128 {
        let mut n2 = n / 2;
        n2 -= n2 % 8;
        return np_sum(&a[..n2]) + np_sum(&a[n2..]);
    }
    let mut r: [f64; 8] = std::array::from_fn(|j| a[j]);
    let mut i = 8;
    while i < n - n % 8 {
        for j in 0..8 {
            r[j] += a[i + j];
        }
        i += 8;
    }
    let mut res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
    for &x in &a[i..] {
        res += x;
    }
    res
}

/// `np.std` (population) of a contiguous row.
fn np_std(a: &[f64]) -> f64 {
    let n = a.len() as f64;
    let mean = np_sum(a) / n;
    let sq: Vec<f64> = a.iter().map(|x| (x - mean) * (x - mean)).collect();
    (np_sum(&sq) / n).sqrt()
}

/// `np.isclose` with its default tolerances.
fn np_isclose(a: f64, b: f64) -> bool {
    if a.is_infinite() || b.is_infinite() {
        return a == b;
    }
    (a - b).abs() <= 1e-8 + 1e-5 * b.abs()
}

/// The fold that keeps the class proportions of the folds most even when a
/// group with class counts `add` joins it (scikit-learn's `_find_best_fold`).
fn best_fold(per_fold: &mut [Vec<f64>], class_count: &[f64], add: &[f64]) -> usize {
    let (nf, nc) = (per_fold.len(), class_count.len());
    let mut best = 0;
    let (mut min_eval, mut min_samples) = (f64::INFINITY, f64::INFINITY);
    for i in 0..nf {
        per_fold[i].iter_mut().zip(add).for_each(|(a, b)| *a += b);
        // std over folds (axis 0: a sequential sum) of the class fractions
        let std_per_class: Vec<f64> = (0..nc)
            .map(|c| {
                let col: Vec<f64> = (0..nf).map(|f| per_fold[f][c] / class_count[c]).collect();
                let mean = col.iter().fold(0.0, |r, &x| r + x) / nf as f64;
                let sq = col.iter().fold(0.0, |r, &x| r + (x - mean) * (x - mean));
                (sq / nf as f64).sqrt()
            })
            .collect();
        per_fold[i].iter_mut().zip(add).for_each(|(a, b)| *a -= b);
        let eval = np_sum(&std_per_class) / nc as f64;
        let samples = np_sum(&per_fold[i]);
        if eval < min_eval || (np_isclose(eval, min_eval) && samples < min_samples) {
            min_eval = eval;
            min_samples = samples;
            best = i;
        }
    }
    best
}

/// Assigns each sample a test fold so that no group is split between folds and
/// the class proportions of the folds stay as even as the groups allow.
///
/// Without shuffling this reproduces scikit-learn's
/// `StratifiedGroupKFold(shuffle=False)` exactly: groups (numbered in sorted order)
/// are visited by decreasing standard deviation of their class counts (a stable
/// sort), and each joins the fold whose class fractions it leaves most even (mean
/// over classes of the standard deviation over folds), the fold with fewer samples
/// on ties. With `shuffle` the groups are permuted with `seed` before the stable
/// sort (scikit-learn does the same with its own generator).
///
/// # Shapes
/// `labels` and `groups` have one entry per sample; the result too (`0..folds`).
///
/// # Errors
/// [`CoreError::Dim`] for groups of another length,
/// [`PlanningError::CrossValidation`] for `folds < 2`, fewer groups than folds, or
/// every class smaller than `folds`.
pub fn stratified_group_folds(
    labels: &[usize],
    groups: &[i64],
    folds: usize,
    shuffle: bool,
    seed: u64,
) -> Result<Vec<usize>> {
    if groups.len() != labels.len() {
        return Err(CoreError::Dim {
            what: "groups (one per sample)".into(),
            expected: labels.len(),
            got: groups.len(),
        }
        .into());
    }
    if folds < 2 {
        return Err(PlanningError::CrossValidation(format!(
            "need at least 2 folds, got {folds}"
        )));
    }
    let index_of = |v: &mut Vec<i64>| {
        v.sort_unstable();
        v.dedup();
    };
    let mut classes: Vec<i64> = labels.iter().map(|&l| l as i64).collect();
    index_of(&mut classes);
    let mut gids: Vec<i64> = groups.to_vec();
    index_of(&mut gids);
    let (nc, ng) = (classes.len(), gids.len());
    if folds > ng {
        return Err(PlanningError::CrossValidation(format!(
            "{folds} folds need at least {folds} groups, the data have {ng}"
        )));
    }
    let y: Vec<usize> = labels
        .iter()
        .map(|&l| classes.binary_search(&(l as i64)).expect("listed"))
        .collect();
    let mut g: Vec<usize> = groups
        .iter()
        .map(|v| gids.binary_search(v).expect("listed"))
        .collect();
    let mut class_count = vec![0.0; nc];
    y.iter().for_each(|&c| class_count[c] += 1.0);
    if class_count.iter().all(|&c| c < folds as f64) {
        return Err(PlanningError::CrossValidation(format!(
            "{folds} folds exceed the size of every class"
        )));
    }
    if shuffle {
        let mut perm: Vec<usize> = (0..ng).collect();
        perm.shuffle(&mut ChaCha8Rng::seed_from_u64(seed));
        let mut inv = vec![0; ng];
        perm.iter().enumerate().for_each(|(i, &p)| inv[p] = i);
        g.iter_mut().for_each(|x| *x = inv[*x]);
    }
    let mut per_group = vec![vec![0.0; nc]; ng];
    y.iter()
        .zip(&g)
        .for_each(|(&c, &gi)| per_group[gi][c] += 1.0);
    let spread: Vec<f64> = per_group.iter().map(|r| -np_std(r)).collect();
    let mut order: Vec<usize> = (0..ng).collect();
    order.sort_by(|&a, &b| spread[a].total_cmp(&spread[b])); // stable
    let mut per_fold = vec![vec![0.0; nc]; folds];
    let mut fold_of_group = vec![0usize; ng];
    for gi in order {
        let f = best_fold(&mut per_fold, &class_count, &per_group[gi]);
        per_fold[f]
            .iter_mut()
            .zip(&per_group[gi])
            .for_each(|(a, b)| *a += b);
        fold_of_group[gi] = f;
    }
    Ok(g.iter().map(|&gi| fold_of_group[gi]).collect())
}

/// Cross-validated kNN accuracy for each k, on given folds.
///
/// # Shapes
/// `points` is `n × d`; `labels` and `folds` have `n` entries; `folds[i]` is the
/// test fold of sample `i` (`0..F`).
///
/// # Errors
/// [`CoreError::Dim`] for length mismatches, [`PlanningError::CrossValidation`]
/// for an empty fold or a k larger than a training set,
/// [`PlanningError::Param`] for an empty `k_values` or k = 0.
pub fn cross_validate(
    points: &Mat,
    labels: &[usize],
    folds: &[usize],
    k_values: &[usize],
) -> Result<CvReport> {
    check_labels(points, labels)?;
    let d = points.cols;
    let gather = |ids: &[usize]| {
        let mut m = Mat::zeros(ids.len(), d);
        for (r, &i) in ids.iter().enumerate() {
            m.row_mut(r).copy_from_slice(points.row(i));
        }
        m
    };
    cv_core(labels, folds, k_values, &|test, train, kmax| {
        let nb = KnnIndex::new(&gather(train))?.query(&gather(test), kmax)?;
        Ok((0..test.len()).map(|r| nb.row(r).0.to_vec()).collect())
    })
}

/// [`cross_validate`] on a precomputed distance matrix (any dissimilarity, for
/// example the Chamfer distance between clouds): neighbours are the training
/// samples of smallest distance, equal distances ordered by index.
///
/// # Shapes
/// `distances` is `n × n` (`distances[i][j]` from sample `i` to sample `j`);
/// `labels` and `folds` have `n` entries.
///
/// # Errors
/// As [`cross_validate`]; [`CoreError::Dim`] for a non-square matrix.
pub fn cross_validate_distances(
    distances: &Mat,
    labels: &[usize],
    folds: &[usize],
    k_values: &[usize],
) -> Result<CvReport> {
    check_labels(distances, labels)?;
    if distances.cols != distances.rows {
        return Err(CoreError::Dim {
            what: "distance matrix columns (square)".into(),
            expected: distances.rows,
            got: distances.cols,
        }
        .into());
    }
    cv_core(labels, folds, k_values, &|test, train, kmax| {
        Ok(test
            .iter()
            .map(|&i| {
                let row = distances.row(i);
                let mut order: Vec<u32> = (0..train.len() as u32).collect();
                order.sort_by(|&a, &b| {
                    row[train[a as usize]]
                        .total_cmp(&row[train[b as usize]])
                        .then(a.cmp(&b))
                });
                order.truncate(kmax);
                order
            })
            .collect())
    })
}

/// The `kmax` nearest training samples (positions in `train`, nearest first) of
/// each test sample.
type NeighbourFn<'a> = dyn Fn(&[usize], &[usize], usize) -> Result<Vec<Vec<u32>>> + 'a;

/// The fold loop, votes and statistics shared by [`cross_validate`] and
/// [`cross_validate_distances`].
fn cv_core(
    labels: &[usize],
    folds: &[usize],
    k_values: &[usize],
    neighbours: &NeighbourFn,
) -> Result<CvReport> {
    let n_classes = labels.iter().max().map_or(0, |m| m + 1);
    if folds.len() != labels.len() {
        return Err(CoreError::Dim {
            what: "fold assignment (one per point)".into(),
            expected: labels.len(),
            got: folds.len(),
        }
        .into());
    }
    let kmax = *k_values
        .iter()
        .max()
        .ok_or_else(|| param("k_values", "is empty"))?;
    if k_values.contains(&0) {
        return Err(param("k_values", "k = 0 is not a classifier"));
    }
    let nf = folds.iter().max().map_or(0, |m| m + 1);
    let mut fold_scores = vec![vec![0.0; nf]; k_values.len()];
    let mut counts = vec![0u32; n_classes];
    for f in 0..nf {
        let (test, train): (Vec<usize>, Vec<usize>) =
            (0..labels.len()).partition(|&i| folds[i] == f);
        if test.is_empty() {
            return Err(PlanningError::CrossValidation(format!(
                "fold {f} has no samples"
            )));
        }
        if train.len() < kmax {
            return Err(PlanningError::CrossValidation(format!(
                "k = {kmax} exceeds the {} training samples of fold {f}",
                train.len()
            )));
        }
        let train_labels: Vec<usize> = train.iter().map(|&i| labels[i]).collect();
        let nb = neighbours(&test, &train, kmax)?;
        for (ki, &k) in k_values.iter().enumerate() {
            let correct = (0..test.len())
                .filter(|&r| vote(&nb[r][..k], &train_labels, &mut counts) == labels[test[r]])
                .count();
            fold_scores[ki][f] = correct as f64 / test.len() as f64;
        }
    }
    Ok(summarise(k_values, fold_scores))
}

/// Means, standard deviations and the best k of per-fold scores.
fn summarise(k_values: &[usize], fold_scores: Vec<Vec<f64>>) -> CvReport {
    let nf = fold_scores.first().map_or(0, Vec::len);
    let mean: Vec<f64> = fold_scores
        .iter()
        .map(|s| s.iter().sum::<f64>() / nf as f64)
        .collect();
    let std: Vec<f64> = fold_scores
        .iter()
        .zip(&mean)
        .map(|(s, m)| (s.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / nf as f64).sqrt())
        .collect();
    let mut best = 0;
    for i in 0..k_values.len() {
        if mean[i] > mean[best] || (mean[i] == mean[best] && k_values[i] < k_values[best]) {
            best = i;
        }
    }
    CvReport {
        k_values: k_values.to_vec(),
        folds: nf,
        fold_scores,
        best_k: k_values[best],
        best_accuracy: mean[best],
        mean,
        std,
    }
}

/// Stratified cross-validation with folds drawn from `cfg`.
///
/// # Errors
/// As [`stratified_folds`] and [`cross_validate`].
pub fn cross_validate_with(points: &Mat, labels: &[usize], cfg: &CvConfig) -> Result<CvReport> {
    let folds = stratified_folds(labels, cfg.folds, cfg.shuffle, cfg.seed)?;
    cross_validate(points, labels, &folds, &cfg.k_values)
}

/// Cross-validated accuracy on features and on codes of the same samples, with the
/// same folds (the paper's pre-/post-PCA comparison, Fig 7d).
///
/// # Shapes
/// `features` is `n × F`, `codes` is `n × k`, `labels` has `n` entries.
///
/// # Errors
/// [`CoreError::Dim`] when the row counts differ; otherwise as
/// [`cross_validate_with`].
pub fn compare_spaces(
    features: &Mat,
    codes: &Mat,
    labels: &[usize],
    cfg: &CvConfig,
) -> Result<SpaceComparison> {
    let folds = stratified_folds(labels, cfg.folds, cfg.shuffle, cfg.seed)?;
    compare_on_folds(
        FeatureSpace::Points(features),
        codes,
        labels,
        &folds,
        &cfg.k_values,
    )
}

/// The feature space a latent space is compared with.
#[derive(Clone, Copy, Debug)]
pub enum FeatureSpace<'a> {
    /// Feature vectors, `n × F` (Euclidean kNN).
    Points(&'a Mat),
    /// A precomputed `n × n` dissimilarity (e.g. Chamfer between clouds).
    Distances(&'a Mat),
}

/// [`compare_spaces`] on given folds (from [`stratified_folds`] or
/// [`stratified_group_folds`]), with the feature space as points or distances.
///
/// # Shapes
/// The feature space and `codes` have `n` rows; `labels` and `folds` `n` entries.
///
/// # Errors
/// [`CoreError::Dim`] when the row counts differ; as [`cross_validate`].
pub fn compare_on_folds(
    features: FeatureSpace<'_>,
    codes: &Mat,
    labels: &[usize],
    folds: &[usize],
    k_values: &[usize],
) -> Result<SpaceComparison> {
    let rows = match features {
        FeatureSpace::Points(m) | FeatureSpace::Distances(m) => m.rows,
    };
    if rows != codes.rows {
        return Err(CoreError::Dim {
            what: "codes (one per feature row)".into(),
            expected: rows,
            got: codes.rows,
        }
        .into());
    }
    let feature = match features {
        FeatureSpace::Points(m) => cross_validate(m, labels, folds, k_values)?,
        FeatureSpace::Distances(m) => cross_validate_distances(m, labels, folds, k_values)?,
    };
    Ok(SpaceComparison {
        feature,
        latent: cross_validate(codes, labels, folds, k_values)?,
    })
}

impl CvReport {
    /// True when every evaluated k has the same mean accuracy: the curve cannot tell
    /// one k (or one space) from another.
    pub fn saturated(&self) -> bool {
        let (lo, hi) = self
            .mean
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &m| {
                (a.min(m), b.max(m))
            });
        self.mean.len() > 1 && hi - lo < 1e-12
    }

    /// Mean accuracy at `k`, if it was evaluated.
    pub fn at_k(&self, k: usize) -> Option<f64> {
        self.k_values
            .iter()
            .position(|&x| x == k)
            .map(|i| self.mean[i])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vote_ties_go_to_the_smallest_label() {
        let labels = [2, 1, 2, 1, 0];
        let mut counts = vec![0; 3];
        assert_eq!(vote(&[0, 1, 2, 3], &labels, &mut counts), 1);
        assert_eq!(vote(&[4, 0], &labels, &mut counts), 0);
        assert_eq!(vote(&[0, 2, 1], &labels, &mut counts), 2);
    }

    #[test]
    fn folds_are_stratified_and_balanced() {
        let labels: Vec<usize> = (0..103).map(|i| (i * 7) % 4).collect();
        for shuffle in [false, true] {
            let f = stratified_folds(&labels, 5, shuffle, 3).unwrap();
            let mut sizes = [0usize; 5];
            f.iter().for_each(|&x| sizes[x] += 1);
            assert!(
                sizes.iter().max().unwrap() - sizes.iter().min().unwrap() <= 1,
                "{sizes:?}"
            );
            for c in 0..4 {
                let mut per = [0usize; 5];
                f.iter()
                    .zip(&labels)
                    .filter(|(_, &l)| l == c)
                    .for_each(|(&x, _)| per[x] += 1);
                assert!(per.iter().max().unwrap() - per.iter().min().unwrap() <= 1);
            }
        }
        assert!(stratified_folds(&labels, 1, false, 0).is_err());
    }

    #[test]
    fn group_folds_never_split_a_group_and_stay_stratified() {
        // 60 chains of 10 samples, 3 classes; each chain one class
        let groups: Vec<i64> = (0..600).map(|i| (i / 10) as i64 * 7 - 100).collect();
        let labels: Vec<usize> = (0..600).map(|i| (i / 10) % 3).collect();
        for shuffle in [false, true] {
            let f = stratified_group_folds(&labels, &groups, 5, shuffle, 9).unwrap();
            for g in groups.chunks(10).zip(f.chunks(10)) {
                assert!(g.1.iter().all(|&x| x == g.1[0]));
            }
            for c in 0..3 {
                let mut per = [0usize; 5];
                f.iter()
                    .zip(&labels)
                    .filter(|(_, &l)| l == c)
                    .for_each(|(&x, _)| per[x] += 1);
                assert_eq!(per, [40; 5], "class {c}: {per:?}");
            }
        }
        assert!(stratified_group_folds(&labels[..30], &groups[..30], 5, false, 0).is_err());
        assert!(stratified_group_folds(&labels, &groups[..10], 5, false, 0).is_err());
    }

    #[test]
    fn numpy_sum_is_pairwise() {
        let a: Vec<f64> = (0..300).map(|i| 1.0 / (i as f64 + 0.5)).collect();
        for n in [3, 8, 9, 17, 128, 129, 300] {
            let naive: f64 = a[..n].iter().sum();
            assert!((np_sum(&a[..n]) - naive).abs() < 1e-12);
        }
        // the 8-way unrolled order, by hand for n = 9
        let b = &a[..9];
        let r = ((b[0] + b[1]) + (b[2] + b[3])) + ((b[4] + b[5]) + (b[6] + b[7])) + b[8];
        assert_eq!(np_sum(b), r);
    }

    #[test]
    fn distance_cv_equals_point_cv_on_euclidean_distances() {
        let pts = Mat::from_rows(
            &(0..40)
                .map(|i| {
                    vec![
                        (i % 4) as f64 + 0.01 * (i as f64).sin(),
                        (i / 4) as f64 * 0.1,
                    ]
                })
                .collect::<Vec<_>>(),
        );
        let labels: Vec<usize> = (0..40).map(|i| (i % 4) / 2).collect();
        let mut d = Mat::zeros(40, 40);
        for i in 0..40 {
            for j in 0..40 {
                d.data[i * 40 + j] = crate::graph::euclid(pts.row(i), pts.row(j));
            }
        }
        let folds = stratified_folds(&labels, 4, true, 1).unwrap();
        let ks = [1, 3, 5, 9];
        let a = cross_validate(&pts, &labels, &folds, &ks).unwrap();
        let b = cross_validate_distances(&d, &labels, &folds, &ks).unwrap();
        assert_eq!(a, b);
        assert!(cross_validate_distances(&pts, &labels, &folds, &ks).is_err());
    }

    #[test]
    fn classifier_separates_two_clusters() {
        let pts = Mat::from_rows(&[
            vec![0.0],
            vec![0.1],
            vec![0.2],
            vec![5.0],
            vec![5.1],
            vec![5.2],
        ]);
        let clf = KnnClassifier::fit(&pts, &[0, 0, 0, 1, 1, 1], 3).unwrap();
        assert_eq!(
            clf.predict(&Mat::from_rows(&[vec![0.05], vec![4.0], vec![2.6]]))
                .unwrap(),
            vec![0, 1, 1]
        );
        assert!(KnnClassifier::fit(&pts, &[0, 1], 3).is_err());
    }
}
