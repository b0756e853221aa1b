//! Nested, grouped evaluation of a latent model: the numbers a reader can take
//! to data the model has not seen.
//!
//! For each outer fold (stratified *group* folds when the data set records its
//! chains in `groups.npy` and every class spans two chains; stratified random
//! folds otherwise):
//! 1. the model — pose normaliser, features, PCA or network — is fitted on the
//!    training chains only, by a caller-supplied fit function ([`FitFn`]);
//! 2. the held-out chains are encoded with that fold's model;
//! 3. k is chosen by an inner grouped cross-validation on the training chains'
//!    codes (the fold's model is fitted once, on all its training chains: the
//!    inner folds choose k, not the model);
//! 4. a kNN classifier fitted on the training codes with that k classifies the
//!    held-out codes.
//!
//! The same is done in the model's feature space (features through the fold's
//! pose normaliser), so that latent and feature space are compared on equal
//! terms. Reconstruction is measured on the held-out chains and, for
//! comparison, on each fold's own training chains: ordered markers as the RMS
//! coordinate error (metres), clouds as the per-point RMS nearest-neighbour
//! distance beside the summed Chamfer distance (Eq. 3).
//!
//! The fit function is a parameter, so any training recipe can be measured the
//! same way (PCA, either autoencoder, a fine-tuned model, a model trained on a
//! fraction of the chains).

use crate::error::{bail, ensure, Context, Result};
use lasesom_core::{Mat, ShapeKind};
use lasesom_data::Dataset;
use lasesom_features::{chamfer, ChamferOptions};
use lasesom_models::{FeatureSpec, LatentModel};
use lasesom_planning::{stratified_folds, stratified_group_folds, CvReport, KnnIndex};
use rayon::prelude::*;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Settings of [`nested_evaluate`].
#[derive(Clone, Debug, Serialize)]
pub struct NestedConfig {
    /// Outer folds (≥ 2).
    pub folds: usize,
    /// Inner folds on each outer training set, to choose k (≥ 2).
    pub inner_folds: usize,
    /// The k values the inner cross-validation chooses from (and the held-out
    /// curve is measured at).
    pub k_values: Vec<usize>,
    /// Seed of the outer folds; inner folds of outer fold `f` use `seed + 1 + f`.
    pub seed: u64,
    /// Fit the folds' models in parallel (rayon); `false`: one after another.
    pub parallel: bool,
}

impl Default for NestedConfig {
    /// 5 outer folds, 4 inner folds, k = 1…30, seed 0, parallel.
    fn default() -> Self {
        Self {
            folds: 5,
            inner_folds: 4,
            k_values: (1..=30).collect(),
            seed: 0,
            parallel: true,
        }
    }
}

/// What a fit function is given for one outer fold.
#[derive(Clone, Debug)]
pub struct FoldContext {
    /// Outer fold (0-based).
    pub fold: usize,
    /// A folder of its own for the fold's checkpoint (created).
    pub dir: PathBuf,
}

/// Fits a model on the training chains of one fold and returns it.
pub type FitFn<'a> = dyn Fn(&Dataset, &FoldContext) -> Result<LatentModel> + Sync + 'a;

/// Reconstruction error of a set of shapes.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ReconError {
    /// Markers: RMS coordinate error; clouds: RMS distance from each point of
    /// either cloud to its nearest point in the other (metres, world scale).
    pub rms_m: f64,
    /// Clouds: the summed Chamfer distance (Eq. 3) averaged over shapes (m²).
    pub chamfer_m2: Option<f64>,
    /// Shapes measured.
    pub shapes: usize,
}

/// One space (latent or feature) on one outer fold.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FoldScore {
    /// k chosen by the inner cross-validation.
    pub chosen_k: usize,
    /// Its inner cross-validated accuracy.
    pub inner_accuracy: f64,
    /// Held-out accuracy at the chosen k.
    pub accuracy: f64,
    /// Held-out accuracy at every k of the configuration.
    pub accuracy_by_k: Vec<f64>,
}

/// One outer fold.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FoldResult {
    /// Outer fold.
    pub fold: usize,
    /// Training shapes / held-out shapes.
    pub train_shapes: usize,
    /// Held-out shapes.
    pub test_shapes: usize,
    /// Training groups (chains) and held-out groups (`None` without groups).
    pub train_groups: Option<usize>,
    /// Held-out groups.
    pub test_groups: Option<usize>,
    /// Latent space.
    pub latent: FoldScore,
    /// Feature space.
    pub feature: FoldScore,
    /// Reconstruction of the held-out shapes.
    pub held_out: ReconError,
    /// Reconstruction of the fold's own training shapes.
    pub train: ReconError,
}

/// Mean and standard error over folds.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct MeanSe {
    /// Mean over folds.
    pub mean: f64,
    /// Sample standard deviation over folds divided by √folds.
    pub se: f64,
}

impl MeanSe {
    fn of(v: &[f64]) -> Self {
        let n = v.len() as f64;
        let mean = v.iter().sum::<f64>() / n;
        let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
        Self {
            mean,
            se: (var / n).sqrt(),
        }
    }
}

/// Everything [`nested_evaluate`] measured.
#[derive(Clone, Debug, Serialize)]
pub struct NestedReport {
    /// `"group folds"` or `"stratified folds"` (no usable groups).
    pub protocol: String,
    /// The settings.
    pub config: NestedConfig,
    /// Per outer fold.
    pub per_fold: Vec<FoldResult>,
    /// The headline: held-out latent kNN accuracy at each fold's chosen k.
    pub latent: MeanSe,
    /// The same in the feature space.
    pub feature: MeanSe,
    /// Held-out latent accuracy at every fixed k (folds × k), for the k curve.
    pub latent_curve: CvReport,
    /// The same in the feature space.
    pub feature_curve: CvReport,
    /// Held-out reconstruction, pooled over folds.
    pub held_out: ReconError,
    /// Each fold model on its own training shapes, pooled over folds.
    pub train: ReconError,
}

impl NestedReport {
    /// The k chosen by the inner cross-validation on each fold (latent space).
    pub fn chosen_k(&self) -> Vec<usize> {
        self.per_fold.iter().map(|f| f.latent.chosen_k).collect()
    }

    /// Fold standard error of the held-out latent accuracy at `k`.
    pub fn curve_se(&self, k: usize) -> Option<f64> {
        let i = self.latent_curve.k_values.iter().position(|&x| x == k)?;
        Some(MeanSe::of(&self.latent_curve.fold_scores[i]).se)
    }
}

/// Nested, grouped evaluation of the model `fit` makes (see the module docs).
/// Fold checkpoints go to `out/fold<f>/`.
///
/// # Example
/// Transfer learning measured the same way: a model fine-tuned from a trained
/// one against the same recipe from scratch, on a fraction of the chains.
/// ```no_run
/// use lasesom::{nested_evaluate, FoldContext, NestedConfig, TrainConfig, ModelKind};
/// # fn fine_tune(c: &TrainConfig, d: &lasesom_data::Dataset, out: &std::path::Path)
/// #     -> lasesom::Result<lasesom_models::LatentModel> { unimplemented!() }
/// let dev = lasesom_data::Dataset::load("datasets/bar-dev".as_ref())?;
/// let cfg = TrainConfig { model: ModelKind::MarkerAe, ..TrainConfig::default() };
/// let tuned = |train: &lasesom_data::Dataset, ctx: &FoldContext| fine_tune(&cfg, train, &ctx.dir);
/// let r = nested_evaluate(&dev, &NestedConfig::default(), &tuned, "runs/transfer/tuned".as_ref())?;
/// println!("fine-tuned: {:.3} ± {:.3}, {:.2} mm held out", r.latent.mean, r.latent.se, 1e3 * r.held_out.rms_m);
/// # Ok::<(), lasesom::Error>(())
/// ```
///
/// # Errors
/// A data set without labels, too few groups or samples for the folds, k
/// values that exceed a training set, and whatever `fit` returns.
pub fn nested_evaluate(
    data: &Dataset,
    cfg: &NestedConfig,
    fit: &FitFn,
    out: &Path,
) -> Result<NestedReport> {
    let labels = data.labels.as_deref().with_context(|| {
        format!(
            "data set {} has no labels.npy: nothing to classify against",
            data.dir.display()
        )
    })?;
    ensure!(
        cfg.folds >= 2 && cfg.inner_folds >= 2,
        "nested evaluation needs at least 2 outer and 2 inner folds, got {} and {}",
        cfg.folds,
        cfg.inner_folds
    );
    ensure!(
        !cfg.k_values.is_empty() && !cfg.k_values.contains(&0),
        "the k values must be positive integers"
    );
    let groups = usable_groups(data, labels);
    let folds = assign_folds(labels, groups, cfg.folds, cfg.seed)?;
    let pb = crate::progress::bar(cfg.folds as u64, "nested folds");
    let run = |f: usize| -> Result<FoldResult> {
        let r = one_fold(data, labels, groups, &folds, f, cfg, fit, out)
            .with_context(|| format!("outer fold {f} of {}", cfg.folds));
        pb.inc(1);
        r
    };
    let per_fold: Vec<FoldResult> = if cfg.parallel {
        (0..cfg.folds)
            .into_par_iter()
            .map(run)
            .collect::<Result<_>>()?
    } else {
        (0..cfg.folds).map(run).collect::<Result<_>>()?
    };
    pb.finish_and_clear();
    Ok(summarise(per_fold, groups.is_some(), cfg))
}

fn summarise(per_fold: Vec<FoldResult>, grouped: bool, cfg: &NestedConfig) -> NestedReport {
    let pick = |f: &dyn Fn(&FoldResult) -> f64| per_fold.iter().map(f).collect::<Vec<f64>>();
    let curve = |space: &dyn Fn(&FoldResult) -> &FoldScore| {
        let scores: Vec<Vec<f64>> = (0..cfg.k_values.len())
            .map(|i| per_fold.iter().map(|f| space(f).accuracy_by_k[i]).collect())
            .collect();
        cv_curve(&cfg.k_values, scores)
    };
    NestedReport {
        protocol: if grouped {
            "group folds"
        } else {
            "stratified folds"
        }
        .into(),
        config: cfg.clone(),
        latent: MeanSe::of(&pick(&|f| f.latent.accuracy)),
        feature: MeanSe::of(&pick(&|f| f.feature.accuracy)),
        latent_curve: curve(&|f| &f.latent),
        feature_curve: curve(&|f| &f.feature),
        held_out: pool(per_fold.iter().map(|f| f.held_out)),
        train: pool(per_fold.iter().map(|f| f.train)),
        per_fold,
    }
}

/// Per-fold scores at each k as a [`CvReport`] (best k: highest mean, smallest on ties).
fn cv_curve(k_values: &[usize], fold_scores: Vec<Vec<f64>>) -> CvReport {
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
    let best = (0..k_values.len())
        .max_by(|&a, &b| mean[a].total_cmp(&mean[b]).then(b.cmp(&a)))
        .unwrap_or(0);
    CvReport {
        k_values: k_values.to_vec(),
        folds: nf,
        best_k: k_values[best],
        best_accuracy: mean[best],
        fold_scores,
        mean,
        std,
    }
}

/// Pools reconstruction errors of disjoint shape sets of equal point counts.
fn pool(parts: impl Iterator<Item = ReconError>) -> ReconError {
    let (mut sq, mut ch, mut n, mut any_ch) = (0.0, 0.0, 0usize, false);
    for p in parts {
        sq += p.rms_m * p.rms_m * p.shapes as f64;
        if let Some(c) = p.chamfer_m2 {
            ch += c * p.shapes as f64;
            any_ch = true;
        }
        n += p.shapes;
    }
    let n_f = n.max(1) as f64;
    ReconError {
        rms_m: (sq / n_f).sqrt(),
        chamfer_m2: any_ch.then_some(ch / n_f),
        shapes: n,
    }
}

/// The data set's groups when group folds can score every class: each class in
/// at least two groups.
fn usable_groups<'a>(data: &'a Dataset, labels: &[usize]) -> Option<&'a [i64]> {
    crate::classify::dataset_groups(data)
        .filter(|g| crate::classify::every_class_spans_two_groups(labels, g))
}

fn assign_folds(
    labels: &[usize],
    groups: Option<&[i64]>,
    folds: usize,
    seed: u64,
) -> Result<Vec<usize>> {
    Ok(match groups {
        Some(g) => stratified_group_folds(labels, g, folds, true, seed)
            .context("stratified group folds")?,
        None => stratified_folds(labels, folds, true, seed).context("stratified folds")?,
    })
}

/// Fits, encodes and scores one outer fold.
#[allow(clippy::too_many_arguments)]
fn one_fold(
    data: &Dataset,
    labels: &[usize],
    groups: Option<&[i64]>,
    folds: &[usize],
    f: usize,
    cfg: &NestedConfig,
    fit: &FitFn,
    out: &Path,
) -> Result<FoldResult> {
    let (test, train): (Vec<usize>, Vec<usize>) = (0..labels.len()).partition(|&i| folds[i] == f);
    ensure!(!test.is_empty(), "outer fold {f} holds no samples");
    let train_ds = subset(data, &train);
    let test_ds = subset(data, &test);
    let dir = out.join(format!("fold{f}"));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let model = fit(&train_ds, &FoldContext { fold: f, dir })?;
    let pick = |ids: &[usize]| -> Vec<usize> { ids.iter().map(|&i| labels[i]).collect() };
    let (y_train, y_test) = (pick(&train), pick(&test));
    let inner = {
        let g = groups.map(|g| train.iter().map(|&i| g[i]).collect::<Vec<i64>>());
        assign_folds(
            &y_train,
            g.as_deref(),
            cfg.inner_folds,
            cfg.seed + 1 + f as u64,
        )?
    };
    let (z_train, z_test) = (
        model.encode_shapes(&train_ds.shapes)?,
        model.encode_shapes(&test_ds.shapes)?,
    );
    let space = |a: &Space, b: &Space| score_space(a, b, &y_train, &y_test, &inner, cfg);
    let latent = space(&Space::Points(z_train), &Space::Points(z_test))?;
    let (f_train, f_test) = feature_spaces(&model, &train_ds, &test_ds)?;
    let feature = space(&f_train, &f_test)?;
    let count = |ids: &[usize]| groups.map(|g| distinct(ids.iter().map(|&i| g[i])));
    Ok(FoldResult {
        fold: f,
        train_shapes: train.len(),
        test_shapes: test.len(),
        train_groups: count(&train),
        test_groups: count(&test),
        latent,
        feature,
        held_out: reconstruction_error(&model, &test_ds.shapes)?,
        train: reconstruction_error(&model, &train_ds.shapes)?,
    })
}

fn distinct(it: impl Iterator<Item = i64>) -> usize {
    it.collect::<std::collections::BTreeSet<i64>>().len()
}

/// The samples `keep` of `ds`, with their labels, groups and frame names (no
/// trajectory: it is not part of the folds).
pub(crate) fn subset(ds: &Dataset, keep: &[usize]) -> Dataset {
    let pick = |v: &Vec<usize>| keep.iter().map(|&i| v[i]).collect();
    Dataset {
        dir: ds.dir.clone(),
        kind: ds.kind,
        shapes: keep.iter().map(|&i| ds.shapes[i].clone()).collect(),
        labels: ds.labels.as_ref().map(pick),
        classes: ds.classes.clone(),
        frame_names: ds
            .frame_names
            .as_ref()
            .map(|f| keep.iter().map(|&i| f[i].clone()).collect()),
        trajectory: None,
        groups: ds
            .groups
            .as_ref()
            .map(|g| keep.iter().map(|&i| g[i]).collect()),
    }
}

/// A space to classify in: coordinates (Euclidean kNN) or, for clouds, the
/// FPS clouds themselves (Chamfer kNN).
enum Space {
    Points(Mat),
    Clouds(Vec<Vec<[f64; 3]>>),
}

impl Space {
    fn len(&self) -> usize {
        match self {
            Space::Points(m) => m.rows,
            Space::Clouds(c) => c.len(),
        }
    }
}

/// The fold model's feature space for the training and the held-out shapes.
fn feature_spaces(model: &LatentModel, train: &Dataset, test: &Dataset) -> Result<(Space, Space)> {
    let ftr = model.features_of(&train.shapes)?;
    let fte = model.features_of(&test.shapes)?;
    Ok(match model.meta().features {
        FeatureSpec::Cloud { .. } => (Space::Clouds(clouds(&ftr)), Space::Clouds(clouds(&fte))),
        _ => (Space::Points(ftr), Space::Points(fte)),
    })
}

fn clouds(m: &Mat) -> Vec<Vec<[f64; 3]>> {
    (0..m.rows)
        .map(|r| {
            m.row(r)
                .chunks_exact(3)
                .map(|c| [c[0], c[1], c[2]])
                .collect()
        })
        .collect()
}

/// Inner CV on `train` chooses k; held-out accuracy at that k and at every k.
fn score_space(
    train: &Space,
    test: &Space,
    y_train: &[usize],
    y_test: &[usize],
    inner: &[usize],
    cfg: &NestedConfig,
) -> Result<FoldScore> {
    let kmax = *cfg.k_values.iter().max().expect("checked non-empty");
    let nf = inner.iter().max().map_or(0, |m| m + 1);
    let mut inner_scores = vec![0.0; cfg.k_values.len()];
    for g in 0..nf {
        let (itest, itrain): (Vec<usize>, Vec<usize>) =
            (0..y_train.len()).partition(|&i| inner[i] == g);
        ensure!(
            itrain.len() >= kmax && !itest.is_empty(),
            "inner fold {g}: {} training samples cannot serve k = {kmax}",
            itrain.len()
        );
        let nb = neighbours(&train.select(&itrain), &train.select(&itest), kmax)?;
        let yl: Vec<usize> = itrain.iter().map(|&i| y_train[i]).collect();
        let yt: Vec<usize> = itest.iter().map(|&i| y_train[i]).collect();
        for (s, a) in inner_scores
            .iter_mut()
            .zip(accuracy_by_k(&nb, &yl, &yt, cfg))
        {
            *s += a / nf as f64;
        }
    }
    let best = (0..cfg.k_values.len())
        .max_by(|&a, &b| inner_scores[a].total_cmp(&inner_scores[b]).then(b.cmp(&a)))
        .expect("non-empty");
    ensure!(
        train.len() >= kmax,
        "{} training samples cannot serve k = {kmax}",
        train.len()
    );
    let by_k = accuracy_by_k(&neighbours(train, test, kmax)?, y_train, y_test, cfg);
    Ok(FoldScore {
        chosen_k: cfg.k_values[best],
        inner_accuracy: inner_scores[best],
        accuracy: by_k[best],
        accuracy_by_k: by_k,
    })
}

impl Space {
    fn select(&self, ids: &[usize]) -> Space {
        match self {
            Space::Points(m) => Space::Points(Mat::from_rows(
                &ids.iter().map(|&i| m.row(i).to_vec()).collect::<Vec<_>>(),
            )),
            Space::Clouds(c) => Space::Clouds(ids.iter().map(|&i| c[i].clone()).collect()),
        }
    }
}

/// The `kmax` nearest training samples of each query, nearest first; equal
/// distances in index order (as `lasesom_planning`'s classifier).
fn neighbours(train: &Space, query: &Space, kmax: usize) -> Result<Vec<Vec<u32>>> {
    match (train, query) {
        (Space::Points(a), Space::Points(q)) => {
            let nb = KnnIndex::new(a)?.query(q, kmax)?;
            Ok((0..nb.len()).map(|r| nb.row(r).0.to_vec()).collect())
        }
        (Space::Clouds(a), Space::Clouds(q)) => q
            .par_iter()
            .map(|c| {
                let d: Vec<f64> = a
                    .iter()
                    .map(|t| Ok(chamfer(c, t, ChamferOptions::default())?.value))
                    .collect::<Result<_>>()?;
                let mut order: Vec<u32> = (0..a.len() as u32).collect();
                order.sort_by(|&x, &y| d[x as usize].total_cmp(&d[y as usize]).then(x.cmp(&y)));
                order.truncate(kmax);
                Ok(order)
            })
            .collect(),
        _ => bail!("training and held-out samples live in different spaces"),
    }
}

/// Held-out accuracy for each k of `cfg`: uniform votes, a tie to the smallest
/// label (the rule of `lasesom_planning::KnnClassifier`).
fn accuracy_by_k(
    nb: &[Vec<u32>],
    y_train: &[usize],
    y_test: &[usize],
    cfg: &NestedConfig,
) -> Vec<f64> {
    let nc = y_train.iter().chain(y_test).max().map_or(0, |m| m + 1);
    let mut counts = vec![0u32; nc];
    cfg.k_values
        .iter()
        .map(|&k| {
            let ok = nb
                .iter()
                .zip(y_test)
                .filter(|(row, &y)| {
                    counts.iter_mut().for_each(|c| *c = 0);
                    row[..k]
                        .iter()
                        .for_each(|&j| counts[y_train[j as usize]] += 1);
                    let mut best = 0;
                    for (c, &v) in counts.iter().enumerate() {
                        if v > counts[best] {
                            best = c;
                        }
                    }
                    best == y
                })
                .count();
            ok as f64 / y_test.len().max(1) as f64
        })
        .collect()
}

/// Reconstruction error of `shapes` through `model` (see [`ReconError`]).
///
/// # Errors
/// Shapes the model cannot encode; an empty set.
pub fn reconstruction_error(
    model: &LatentModel,
    shapes: &[lasesom_core::Shape],
) -> Result<ReconError> {
    ensure!(!shapes.is_empty(), "no shapes to reconstruct");
    if model.shape_kind() == ShapeKind::Markers {
        return Ok(ReconError {
            rms_m: model.reconstruction_rms(shapes)?,
            chamfer_m2: None,
            shapes: shapes.len(),
        });
    }
    let (canon, poses) = model.canonical_shapes(shapes)?;
    let x = model.meta().features.extract(&canon)?;
    let dec = lasesom_core::Decoder::decode(model, &model.encode_features(&x)?);
    let target = clouds(&x);
    let decoded = clouds(&dec);
    let per: Vec<(f64, f64, usize)> = target
        .par_iter()
        .zip(&decoded)
        .zip(&poses)
        .map(|((t, d), p)| {
            let c = chamfer(d, t, ChamferOptions::default())?;
            let s2 = p.scale * p.scale;
            Ok((
                c.value * s2,
                (c.sum_a_to_b + c.sum_b_to_a) * s2,
                d.len() + t.len(),
            ))
        })
        .collect::<Result<_>>()?;
    let n = per.len() as f64;
    let (ch, sq, pts) = per
        .iter()
        .fold((0.0, 0.0, 0usize), |a, p| (a.0 + p.0, a.1 + p.1, a.2 + p.2));
    Ok(ReconError {
        rms_m: (sq / pts.max(1) as f64).sqrt(),
        chamfer_m2: Some(ch / n),
        shapes: shapes.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use lasesom_planning::KnnClassifier;

    #[test]
    fn held_out_votes_match_the_classifier() {
        let rows: Vec<Vec<f64>> = (0..60)
            .map(|i| vec![(i as f64 * 0.37).sin(), (i as f64 * 0.11).cos()])
            .collect();
        let labels: Vec<usize> = (0..60).map(|i| (i * 7 / 3) % 3).collect();
        let (train, test) = (Mat::from_rows(&rows[..45]), Mat::from_rows(&rows[45..]));
        let cfg = NestedConfig {
            k_values: vec![1, 3, 4, 7],
            ..NestedConfig::default()
        };
        let nb = neighbours(
            &Space::Points(train.clone()),
            &Space::Points(test.clone()),
            7,
        )
        .unwrap();
        let acc = accuracy_by_k(&nb, &labels[..45], &labels[45..], &cfg);
        for (i, &k) in cfg.k_values.iter().enumerate() {
            let pred = KnnClassifier::fit(&train, &labels[..45], k)
                .unwrap()
                .predict(&test)
                .unwrap();
            let ok = pred
                .iter()
                .zip(&labels[45..])
                .filter(|(a, b)| a == b)
                .count();
            assert!((acc[i] - ok as f64 / 15.0).abs() < 1e-15, "k = {k}");
        }
    }

    /// 3 classes × 6 chains × 8 bars: bends of a class-dependent shape, a
    /// chain-dependent amplitude and a little seeded jitter.
    fn chains() -> Dataset {
        let (mut shapes, mut labels, mut groups) = (Vec::new(), Vec::new(), Vec::new());
        for c in 0..3usize {
            for g in 0..6i64 {
                for i in 0..8 {
                    let a = 0.02 + 0.004 * g as f64 + 0.001 * i as f64;
                    let shape = (0..8)
                        .map(|j| {
                            let t = j as f64 / 7.0;
                            let w = std::f64::consts::PI * t * (c + 1) as f64;
                            let jitter = 1e-4 * ((i * 31 + j * 7 + c * 3) as f64).sin();
                            [0.5 * t, jitter, a * w.sin()]
                        })
                        .collect();
                    shapes.push(shape);
                    labels.push(c);
                    groups.push(10 * c as i64 + g);
                }
            }
        }
        let mut ds = Dataset::from_shapes(ShapeKind::Markers, shapes);
        ds.labels = Some(labels);
        ds.groups = Some(groups);
        ds
    }

    #[test]
    fn every_chain_is_held_out_once_and_never_trained_on_there() {
        let ds = chains();
        let tmp = tempfile::tempdir().unwrap();
        let seen = std::sync::Mutex::new(Vec::new());
        let fit = |train: &Dataset, ctx: &FoldContext| -> Result<LatentModel> {
            let g: std::collections::BTreeSet<i64> =
                train.groups.as_ref().unwrap().iter().copied().collect();
            seen.lock().unwrap().push((ctx.fold, g));
            let tc = lasesom_models::TrainConfig::default();
            let stop = std::sync::atomic::AtomicBool::new(false);
            lasesom_models::train(&tc, train, &ctx.dir, &mut |_| {}, &stop)?;
            Ok(LatentModel::load(&ctx.dir)?)
        };
        let cfg = NestedConfig {
            folds: 3,
            inner_folds: 2,
            k_values: vec![1, 3, 5],
            ..NestedConfig::default()
        };
        let r = nested_evaluate(&ds, &cfg, &fit, tmp.path()).unwrap();
        assert_eq!(r.protocol, "group folds");
        let seen = seen.into_inner().unwrap();
        let all: std::collections::BTreeSet<i64> = ds.groups.clone().unwrap().into_iter().collect();
        for g in &all {
            let held_out = seen.iter().filter(|(_, t)| !t.contains(g)).count();
            assert_eq!(held_out, 1, "chain {g} held out {held_out} times");
        }
        for f in &r.per_fold {
            let train = &seen.iter().find(|(k, _)| *k == f.fold).unwrap().1;
            assert_eq!(f.train_groups, Some(train.len()));
            assert_eq!(f.train_groups.unwrap() + f.test_groups.unwrap(), all.len());
            assert_eq!(f.train_shapes + f.test_shapes, ds.len());
            assert!(cfg.k_values.contains(&f.latent.chosen_k));
            // the reported accuracy is the held-out curve at the chosen k
            let i = cfg
                .k_values
                .iter()
                .position(|&k| k == f.latent.chosen_k)
                .unwrap();
            assert_eq!(f.latent.accuracy, f.latent.accuracy_by_k[i]);
        }
        // three well separated bend classes: held out, nearly every bar is right
        assert!(
            r.latent.mean > 0.9 && r.feature.mean > 0.9,
            "{:?} {:?}",
            r.latent,
            r.feature
        );
        assert!(r.held_out.rms_m.is_finite() && r.held_out.shapes == ds.len());
    }

    #[test]
    fn standard_error_and_pooling() {
        let m = MeanSe::of(&[0.9, 1.0, 0.8, 0.9]);
        assert!((m.mean - 0.9).abs() < 1e-12);
        // sample std sqrt(0.02 / 3), over sqrt(4)
        assert!((m.se - (0.02f64 / 3.0).sqrt() / 2.0).abs() < 1e-12);
        let p = pool(
            [
                ReconError {
                    rms_m: 3.0,
                    chamfer_m2: None,
                    shapes: 1,
                },
                ReconError {
                    rms_m: 1.0,
                    chamfer_m2: None,
                    shapes: 3,
                },
            ]
            .into_iter(),
        );
        assert!((p.rms_m - 3f64.sqrt()).abs() < 1e-12 && p.shapes == 4);
    }
}
