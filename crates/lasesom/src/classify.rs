//! `lasesom-plan classify`: kNN cross-validation in the feature space and in the
//! latent space, with random stratified folds and, when the data set records its
//! chains or episodes (`groups.npy`), stratified *group* folds beside them (no group
//! in two folds; the leakage-free number, the headline).
//!
//! The feature space of marker models is their pose-normalised input features
//! (Euclidean kNN). For clouds it is the Chamfer distance (Eq. 3) between the
//! farthest-point-sampled clouds, which does not depend on the order of the points;
//! flattened unordered points would compare noise.

use crate::error::bail;
use crate::error::{Context, Result};
use crate::load::Loaded;
use crate::output::write_json;
use lasesom_core::{Mat, Shape};
use lasesom_data::Dataset;
use lasesom_features::{chamfer, ChamferOptions};
use lasesom_models::FeatureSpec;
use lasesom_planning::{
    compare_on_folds, stratified_folds, stratified_group_folds, CvConfig, FeatureSpace,
    SpaceComparison,
};
use rayon::prelude::*;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Settings of `lasesom-plan classify`.
#[derive(Clone, Debug, Serialize)]
pub struct ClassifyJob {
    /// Checkpoint folder.
    pub model: PathBuf,
    /// Data-set folder (needs labels).
    pub data: PathBuf,
    /// Folds.
    pub folds: usize,
    /// k values.
    pub k_values: Vec<usize>,
    /// Seed of the stratified folds.
    pub seed: u64,
    /// Output folder.
    pub out: PathBuf,
    /// Input options (missing markers).
    pub inputs: crate::inputs::InputOptions,
}

/// Both protocols side by side.
#[derive(Clone, Debug, Serialize)]
pub struct Classified {
    /// Shuffled stratified folds (samples of one chain can sit in train and test).
    pub ungrouped: SpaceComparison,
    /// Stratified group folds, when the data set has groups.
    pub grouped: Option<SpaceComparison>,
    /// Number of groups (`None`: the data set has no `groups.npy`).
    pub n_groups: Option<usize>,
    /// Name of the feature space, with its distance.
    pub feature_space: String,
}

impl Classified {
    /// The leakage-free comparison when there is one, else the ungrouped one.
    pub fn headline(&self) -> &SpaceComparison {
        self.grouped.as_ref().unwrap_or(&self.ungrouped)
    }
}

#[derive(Serialize)]
struct ClassifyFile<'a> {
    tool: &'static str,
    version: &'static str,
    model: &'a Path,
    data: &'a Path,
    config: &'a CvConfig,
    feature_space: &'a str,
    /// Shuffled stratified folds.
    comparison: &'a SpaceComparison,
    /// Stratified group folds (`null` without `groups.npy`).
    grouped: Option<&'a SpaceComparison>,
    n_groups: Option<usize>,
    /// `"grouped"` or `"ungrouped"`: which comparison is the headline.
    headline: &'static str,
}

/// Runs [`classify_loaded`] on a freshly loaded model and data set.
///
/// # Errors
/// A data set without labels, bad inputs, unwritable outputs.
pub fn run_classify(job: &ClassifyJob) -> Result<Classified> {
    crate::output::with_out_dir(&job.out, |out| {
        let l = crate::load::load(&job.model, &job.data, &job.inputs)?;
        classify_loaded(&l, job, out)
    })
}

/// Cross-validates feature and latent space with both fold protocols; writes
/// `classify.json` and `knn_accuracy.png` (the headline protocol).
///
/// # Errors
/// A data set without labels, bad settings, unwritable outputs.
pub fn classify_loaded(l: &Loaded, job: &ClassifyJob, out: &Path) -> Result<Classified> {
    let labels = l.data.labels.as_ref().with_context(|| {
        format!(
            "data set {} has no labels.npy: nothing to classify against",
            l.data.dir.display()
        )
    })?;
    if job.folds < 2 {
        bail!("--folds must be at least 2, got {}", job.folds);
    }
    if job.k_values.is_empty() || job.k_values.contains(&0) {
        bail!("--k-values must list positive integers");
    }
    let cfg = CvConfig {
        folds: job.folds,
        k_values: job.k_values.clone(),
        shuffle: true,
        seed: job.seed,
    };
    let (space, name) = feature_space(l)?;
    let fs = match &space {
        Space::Points(m) => FeatureSpace::Points(m),
        Space::Distances(m) => FeatureSpace::Distances(m),
    };
    let folds = stratified_folds(labels, cfg.folds, true, cfg.seed)?;
    let ungrouped = compare_on_folds(fs, &l.codes, labels, &folds, &cfg.k_values)
        .context("kNN cross-validation")?;
    // a class that lives in one group only would be held out of its own training
    // set: group folds cannot score it (the bundled sheet has one episode per class)
    let groups = groups_of(l).filter(|g| every_class_spans_two_groups(labels, g));
    let grouped = match &groups {
        Some(g) => {
            let gf = stratified_group_folds(labels, g, cfg.folds, true, cfg.seed)
                .context("stratified group folds")?;
            Some(
                compare_on_folds(fs, &l.codes, labels, &gf, &cfg.k_values)
                    .context("grouped kNN cross-validation")?,
            )
        }
        None => None,
    };
    let res = Classified {
        ungrouped,
        grouped,
        n_groups: groups.map(|g| count_distinct(&g)),
        feature_space: name,
    };
    write_outputs(l, job, &cfg, &res, out)?;
    Ok(res)
}

fn write_outputs(
    l: &Loaded,
    job: &ClassifyJob,
    cfg: &CvConfig,
    res: &Classified,
    out: &Path,
) -> Result<()> {
    write_json(
        &out.join("classify.json"),
        &ClassifyFile {
            tool: "lasesom-plan classify",
            version: env!("CARGO_PKG_VERSION"),
            model: &job.model,
            data: &job.data,
            config: cfg,
            feature_space: &res.feature_space,
            comparison: &res.ungrouped,
            grouped: res.grouped.as_ref(),
            n_groups: res.n_groups,
            headline: if res.grouped.is_some() {
                "grouped"
            } else {
                "ungrouped"
            },
        },
    )?;
    let protocol = if res.grouped.is_some() {
        "group folds"
    } else {
        "stratified folds"
    };
    draw_accuracy(
        res.headline(),
        &format!("{} ({protocol})", res.feature_space),
        &format!(
            "latent space ({}, k = {}; {protocol})",
            l.model.kind(),
            l.model.meta().latent_dim
        ),
        &out.join("knn_accuracy.png"),
    )
}

/// True when every class has samples in at least two groups.
pub fn every_class_spans_two_groups(labels: &[usize], groups: &[i64]) -> bool {
    let mut seen: std::collections::BTreeMap<usize, std::collections::BTreeSet<i64>> =
        std::collections::BTreeMap::new();
    for (&c, &g) in labels.iter().zip(groups) {
        seen.entry(c).or_default().insert(g);
    }
    seen.values().all(|s| s.len() >= 2)
}

fn count_distinct(g: &[i64]) -> usize {
    let mut v = g.to_vec();
    v.sort_unstable();
    v.dedup();
    v.len()
}

/// The data set's chain / episode ids, if it has them.
pub fn groups_of(l: &Loaded) -> Option<Vec<i64>> {
    dataset_groups(&l.data).map(<[i64]>::to_vec)
}

/// The chain / episode id of every sample (`groups.npy`), if the data set has them.
pub fn dataset_groups(ds: &Dataset) -> Option<&[i64]> {
    ds.groups.as_deref()
}

/// A feature space as coordinates or as a distance matrix.
pub enum Space {
    /// Euclidean feature vectors.
    Points(Mat),
    /// Pairwise distances.
    Distances(Mat),
}

/// The feature space the latent space is compared with, and its name.
///
/// # Errors
/// Feature extraction failures.
pub fn feature_space(l: &Loaded) -> Result<(Space, String)> {
    let features = l
        .model
        .features_of(&l.data.shapes)
        .context("computing the feature matrix")?;
    let pose = l.model.meta().pose.mode;
    Ok(match &l.model.meta().features {
        FeatureSpec::Cloud { n_points } => (
            Space::Distances(chamfer_matrix(&features)?),
            format!("Chamfer distance between FPS-{n_points} clouds (pose {pose})"),
        ),
        FeatureSpec::Fourier { .. } => (
            Space::Points(features.clone()),
            format!("Fourier coefficients ({} dims, pose {pose})", features.cols),
        ),
        FeatureSpec::Markers { .. } => (
            Space::Points(features.clone()),
            format!("marker coordinates ({} dims, pose {pose})", features.cols),
        ),
    })
}

/// Pairwise Chamfer distances (Eq. 3, sums) between the clouds in the rows of
/// `clouds` (each row `x0 y0 z0 x1 …`), with a progress bar.
///
/// # Shapes
/// `clouds` is `n × 3m`; the result is `n × n`, symmetric, zero diagonal.
///
/// # Errors
/// A cloud the Chamfer distance rejects (empty, non-finite).
pub fn chamfer_matrix(clouds: &Mat) -> Result<Mat> {
    let n = clouds.rows;
    let shapes: Vec<Shape> = (0..n)
        .map(|i| {
            clouds
                .row(i)
                .chunks_exact(3)
                .map(|c| [c[0], c[1], c[2]])
                .collect()
        })
        .collect();
    let pb = crate::progress::bar(n as u64, "chamfer");
    let rows: Vec<Vec<f64>> = (0..n)
        .into_par_iter()
        .map(|i| {
            let r = (i + 1..n)
                .map(|j| Ok(chamfer(&shapes[i], &shapes[j], ChamferOptions::default())?.value))
                .collect::<Result<Vec<f64>>>();
            pb.inc(1);
            r
        })
        .collect::<Result<_>>()?;
    pb.finish_and_clear();
    let mut d = Mat::zeros(n, n);
    for (i, r) in rows.iter().enumerate() {
        for (o, &v) in r.iter().enumerate() {
            let j = i + 1 + o;
            d.data[i * n + j] = v;
            d.data[j * n + i] = v;
        }
    }
    Ok(d)
}

/// Accuracy vs k, feature vs latent space.
///
/// # Errors
/// When the figure cannot be written.
pub fn draw_accuracy(
    cmp: &SpaceComparison,
    feature: &str,
    latent: &str,
    path: &Path,
) -> Result<()> {
    let s = |name: &str, r: &lasesom_planning::CvReport| lasesom_viz::CvCurve {
        name: name.into(),
        x: r.k_values.iter().map(|&k| k as f64).collect(),
        fold_scores: r.fold_scores.clone(),
    };
    let chart = lasesom_viz::CvChart {
        title: "kNN cross-validated accuracy vs k".into(),
        x_label: "k (neighbours)".into(),
        y_label: "accuracy".into(),
        curves: vec![s(feature, &cmp.feature), s(latent, &cmp.latent)],
    };
    lasesom_viz::cv_chart(path, &chart).with_context(|| format!("drawing {}", path.display()))?;
    Ok(())
}

/// Parses `--k-values` like `1..30` or `1,3,5,12`.
///
/// # Errors
/// A message naming the bad token.
pub fn parse_k_values(s: &str) -> Result<Vec<usize>> {
    if let Some((a, b)) = s.split_once("..") {
        let a: usize = a
            .trim()
            .parse()
            .with_context(|| format!("--k-values {s}: bad start"))?;
        let b: usize = b
            .trim()
            .trim_start_matches('=')
            .parse()
            .with_context(|| format!("--k-values {s}: bad end"))?;
        if a == 0 || b < a {
            bail!("--k-values {s}: expected 1 <= start <= end");
        }
        return Ok((a..=b).collect());
    }
    s.split(',')
        .map(|t| {
            t.trim()
                .parse::<usize>()
                .with_context(|| format!("--k-values {s}: bad number {t:?}"))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn k_values_parse() {
        assert_eq!(parse_k_values("1..4").unwrap(), vec![1, 2, 3, 4]);
        assert_eq!(parse_k_values("3, 5,12").unwrap(), vec![3, 5, 12]);
        assert!(parse_k_values("4..1").is_err());
        assert!(parse_k_values("a").is_err());
    }

    #[test]
    fn central_index_and_delta() {
        let m = Mat::from_rows(&[vec![0.0, 0.0], vec![1.0, 1.0], vec![2.0, 2.0]]);
        assert_eq!(crate::semantic::central_index(&m), 1);
        // std of [0,1,2] is sqrt(2/3); δ = 2·std/T
        let d = crate::semantic::default_delta(&m, 4);
        assert!((d - 2.0 * (2.0f64 / 3.0).sqrt() / 4.0).abs() < 1e-12);
    }
}
