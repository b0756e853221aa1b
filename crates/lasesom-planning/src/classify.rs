//! kNN classification of codes and stratified k-fold cross-validation.
//!
//! Votes are uniform; a tie between classes goes to the smallest class label and
//! neighbours at equal distance are ordered by index, which is what scikit-learn's
//! `KNeighborsClassifier(weights="uniform")` does. [`stratified_folds`] without
//! shuffling reproduces scikit-learn's `StratifiedKFold(shuffle=False)` exactly.

use lasesom_core::Mat;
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
        return Err(PlanningError::Dim {
            what: "labels (one per point)".into(),
            expected: points.rows,
            got: labels.len(),
        });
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
    /// [`PlanningError::Dim`] when the label count differs from the point count,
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

/// Cross-validated kNN accuracy for each k, on given folds.
///
/// # Shapes
/// `points` is `n × d`; `labels` and `folds` have `n` entries; `folds[i]` is the
/// test fold of sample `i` (`0..F`).
///
/// # Errors
/// [`PlanningError::Dim`] for length mismatches, [`PlanningError::CrossValidation`]
/// for an empty fold or a k larger than a training set,
/// [`PlanningError::Param`] for an empty `k_values` or k = 0.
pub fn cross_validate(
    points: &Mat,
    labels: &[usize],
    folds: &[usize],
    k_values: &[usize],
) -> Result<CvReport> {
    let n_classes = check_labels(points, labels)?;
    if folds.len() != points.rows {
        return Err(PlanningError::Dim {
            what: "fold assignment (one per point)".into(),
            expected: points.rows,
            got: folds.len(),
        });
    }
    let kmax = *k_values
        .iter()
        .max()
        .ok_or_else(|| param("k_values", "is empty"))?;
    if k_values.contains(&0) {
        return Err(param("k_values", "k = 0 is not a classifier"));
    }
    let nf = folds.iter().max().map_or(0, |m| m + 1);
    let d = points.cols;
    let mut fold_scores = vec![vec![0.0; nf]; k_values.len()];
    let mut counts = vec![0u32; n_classes];
    for f in 0..nf {
        let (test, train): (Vec<usize>, Vec<usize>) =
            (0..points.rows).partition(|&i| folds[i] == f);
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
        let gather = |ids: &[usize]| {
            let mut m = Mat::zeros(ids.len(), d);
            for (r, &i) in ids.iter().enumerate() {
                m.row_mut(r).copy_from_slice(points.row(i));
            }
            m
        };
        let train_labels: Vec<usize> = train.iter().map(|&i| labels[i]).collect();
        let index = KnnIndex::new(&gather(&train))?;
        let nb = index.query(&gather(&test), kmax)?;
        for (ki, &k) in k_values.iter().enumerate() {
            let correct = (0..test.len())
                .filter(|&r| vote(&nb.row(r).0[..k], &train_labels, &mut counts) == labels[test[r]])
                .count();
            fold_scores[ki][f] = correct as f64 / test.len() as f64;
        }
    }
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
    Ok(CvReport {
        k_values: k_values.to_vec(),
        folds: nf,
        fold_scores,
        best_k: k_values[best],
        best_accuracy: mean[best],
        mean,
        std,
    })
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
/// [`PlanningError::Dim`] when the row counts differ; otherwise as
/// [`cross_validate_with`].
pub fn compare_spaces(
    features: &Mat,
    codes: &Mat,
    labels: &[usize],
    cfg: &CvConfig,
) -> Result<SpaceComparison> {
    if features.rows != codes.rows {
        return Err(PlanningError::Dim {
            what: "codes (one per feature row)".into(),
            expected: features.rows,
            got: codes.rows,
        });
    }
    let folds = stratified_folds(labels, cfg.folds, cfg.shuffle, cfg.seed)?;
    Ok(SpaceComparison {
        feature: cross_validate(features, labels, &folds, &cfg.k_values)?,
        latent: cross_validate(codes, labels, &folds, &cfg.k_values)?,
    })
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
