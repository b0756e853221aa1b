//! Semantic feature analysis (the paper's Algorithm 2) and the semantic deformation
//! trace of a recorded trajectory.
//!
//! Algorithm 2, for every latent dimension `p`: the straight traversal
//! `z_t = z₀ ± δ·t·e_p`, `t = 0..T`, is G_low; when the decoder is not affine it is
//! updated with the geodesic optimiser (Algorithm 1) between its fixed endpoints
//! `z₀` and `z₀ ± δ·T·e_p`; then every point is decoded (G_high).

use lasesom_core::{CoreError, Decoder, Mat};
use lasesom_geometry::{solve_geodesic, straight_line, GeodesicConfig, Init, Termination};
use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

use crate::classify::KnnClassifier;
use crate::error::{check_finite, param, PlanningError, Result};
use crate::planning::{decoder_is_affine, Refine};

/// Settings of Algorithm 2.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SemanticConfig {
    /// Step `δ` in latent units.
    pub delta: f64,
    /// Steps `T` per direction.
    pub steps: usize,
    /// Dimensions to traverse (`None`: all).
    pub dims: Option<Vec<usize>>,
    /// When to apply the geodesic update.
    pub refine: Refine,
    /// Optimiser settings (`n_interior` is overridden by `steps − 1`).
    pub geodesic: GeodesicConfig,
    /// Seed of the affinity test.
    pub seed: u64,
}

impl Default for SemanticConfig {
    /// `δ = 1`, `T = 10` (the paper's setting), all dimensions, automatic refinement.
    fn default() -> Self {
        Self {
            delta: 1.0,
            steps: 10,
            dims: None,
            refine: Refine::Auto,
            geodesic: GeodesicConfig::default(),
            seed: 0,
        }
    }
}

/// The optimiser's outcome for one dimension and direction.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TraversalInfo {
    /// Latent dimension.
    pub dim: usize,
    /// +1 (increasing) or −1 (decreasing).
    pub direction: i8,
    /// Manifold length of the straight traversal.
    pub length_line: f64,
    /// Manifold length after the update (= `length_line` when not refined).
    pub length: f64,
    /// Optimiser iterations (0 when not refined).
    pub iterations: usize,
    /// Why the optimiser stopped (`None` when not refined).
    pub reason: Option<Termination>,
}

/// The traversals of Algorithm 2.
///
/// # Shapes
/// `codes` is `[dims, 2, T, k]` and `shapes` is `[dims, 2, T, D]`, row-major, with
/// direction 0 = increasing (`+δ`) and 1 = decreasing (`−δ`), and `t = 1..T`;
/// `raw` is the decoded `z₀` (`D`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SemanticTraversal {
    /// The traversed dimensions.
    pub dims: Vec<usize>,
    /// `T`.
    pub steps: usize,
    /// `k`.
    pub latent_dim: usize,
    /// `D`.
    pub output_dim: usize,
    /// `δ`.
    pub delta: f64,
    /// `z₀`.
    pub z0: Vec<f64>,
    /// `g(z₀)`, `D` values.
    #[serde(skip)]
    pub raw: Vec<f64>,
    /// Latent points, `[dims, 2, T, k]`.
    #[serde(skip)]
    pub codes: Vec<f64>,
    /// Decoded shapes, `[dims, 2, T, D]`.
    #[serde(skip)]
    pub shapes: Vec<f64>,
    /// Whether the geodesic update ran.
    pub refined: bool,
    /// Per dimension and direction.
    pub info: Vec<TraversalInfo>,
}

impl SemanticTraversal {
    /// The array shape of [`Self::shapes`]: `[dims, 2, T, D]`.
    pub fn shapes_shape(&self) -> [usize; 4] {
        [self.dims.len(), 2, self.steps, self.output_dim]
    }

    /// The array shape of [`Self::codes`]: `[dims, 2, T, k]`.
    pub fn codes_shape(&self) -> [usize; 4] {
        [self.dims.len(), 2, self.steps, self.latent_dim]
    }
}

fn chord(x: &Mat) -> f64 {
    (0..x.rows - 1)
        .map(|i| crate::graph::euclid(x.row(i), x.row(i + 1)))
        .sum()
}

/// Algorithm 2 around `z0` for every chosen dimension.
///
/// # Shapes
/// `z0` has `k = dec.latent_dim()` entries.
///
/// # Errors
/// [`CoreError::Dim`] for a code of the wrong width,
/// [`PlanningError::Param`] for `δ ≤ 0`, `T = 0` or a dimension ≥ `k`,
/// [`PlanningError::Geometry`] when the optimiser rejects its input.
pub fn semantic_traversal<D: Decoder + ?Sized>(
    dec: &D,
    z0: &[f64],
    cfg: &SemanticConfig,
) -> Result<SemanticTraversal> {
    let k = dec.latent_dim();
    let dims = checked_dims(k, z0, cfg)?;
    let t = cfg.steps;
    let refine = match cfg.refine {
        Refine::Always => true,
        Refine::Never => false,
        Refine::Auto => !affine_around(dec, z0, cfg),
    };
    let dd = dec.output_dim();
    let mut codes = Vec::with_capacity(dims.len() * 2 * t * k);
    let mut info = Vec::new();
    for &p in &dims {
        for dir in [1i8, -1] {
            info.push(traverse(dec, z0, cfg, p, dir, refine, &mut codes)?);
        }
    }
    let all = Mat::new(codes.len() / k, k, codes.clone()).expect("whole rows");
    let shapes = dec.decode(&all).data;
    let raw = dec
        .decode(&Mat::new(1, k, z0.to_vec()).expect("one row"))
        .data;
    Ok(SemanticTraversal {
        dims,
        steps: t,
        latent_dim: k,
        output_dim: dd,
        delta: cfg.delta,
        z0: z0.to_vec(),
        raw,
        codes,
        shapes,
        refined: refine,
        info,
    })
}

/// Checks `z0` (width `k`, finite) and the configuration; returns the
/// dimensions to traverse.
fn checked_dims(k: usize, z0: &[f64], cfg: &SemanticConfig) -> Result<Vec<usize>> {
    if z0.len() != k {
        return Err(CoreError::Dim {
            what: "z0 width (decoder latent dimension)".into(),
            expected: k,
            got: z0.len(),
        }
        .into());
    }
    check_finite("z0", z0)?;
    if !(cfg.delta.is_finite() && cfg.delta > 0.0) {
        return Err(param(
            "delta",
            format!("must be finite and > 0, got {}", cfg.delta),
        ));
    }
    if cfg.steps == 0 {
        return Err(param("steps", "must be at least 1"));
    }
    let dims: Vec<usize> = cfg.dims.clone().unwrap_or_else(|| (0..k).collect());
    if let Some(&bad) = dims.iter().find(|&&p| p >= k) {
        return Err(param(
            "dims",
            format!("dimension {bad} does not exist in a {k}-dimensional latent space"),
        ));
    }
    Ok(dims)
}

/// The affinity test of the decoder on the box the traversals span.
fn affine_around<D: Decoder + ?Sized>(dec: &D, z0: &[f64], cfg: &SemanticConfig) -> bool {
    let span = cfg.delta * cfg.steps as f64;
    let rows: Vec<Vec<f64>> = (0..dec.latent_dim())
        .flat_map(|p| {
            [-1.0, 1.0].map(|s| {
                let mut z = z0.to_vec();
                z[p] += s * span;
                z
            })
        })
        .collect();
    decoder_is_affine(dec, &Mat::from_rows(&rows), cfg.seed)
}

/// One traversal from `z0` along dimension `p` in direction `dir`: its `T`
/// codes after `z0` appended to `codes`, and its measures.
fn traverse<D: Decoder + ?Sized>(
    dec: &D,
    z0: &[f64],
    cfg: &SemanticConfig,
    p: usize,
    dir: i8,
    refine: bool,
    codes: &mut Vec<f64>,
) -> Result<TraversalInfo> {
    let (k, t) = (dec.latent_dim(), cfg.steps);
    let mut end = z0.to_vec();
    end[p] += f64::from(dir) * cfg.delta * t as f64;
    let line = straight_line(z0, &end, t);
    let length_line = chord(&dec.decode(&line));
    let (path, it) = if refine && t >= 2 {
        let mut gc = cfg.geodesic.clone();
        gc.n_interior = t - 1;
        let g = solve_geodesic(dec, z0, &end, &Init::Linear, &gc)?;
        let l = g.length;
        (g.path, (l, g.iterations, Some(g.reason)))
    } else {
        (line, (length_line, 0, None))
    };
    codes.extend_from_slice(&path.data[k..(t + 1) * k]);
    Ok(TraversalInfo {
        dim: p,
        direction: dir,
        length_line,
        length: it.0,
        iterations: it.1,
        reason: it.2,
    })
}

/// A PCA projection of codes to 3-D (fit on the data set's codes).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pca3 {
    /// Mean code, `k`.
    pub mean: Vec<f64>,
    /// Principal axes as rows, `3 × k` (zero rows when `k < 3`); each axis's largest
    /// entry is positive.
    pub components: Mat,
    /// Variance along each axis.
    pub explained_variance: [f64; 3],
    /// Share of the total variance along each axis.
    pub explained_variance_ratio: [f64; 3],
}

impl Pca3 {
    /// Fits by SVD of the centred codes.
    ///
    /// # Shapes
    /// `codes` is `n × k`, `n ≥ 2`.
    ///
    /// # Errors
    /// [`PlanningError::Empty`] for fewer than two codes, [`PlanningError::NonFinite`].
    pub fn fit(codes: &Mat) -> Result<Self> {
        let (n, k) = (codes.rows, codes.cols);
        if n < 2 || k == 0 {
            return Err(PlanningError::Empty(format!(
                "PCA needs at least 2 codes, got {n} × {k}"
            )));
        }
        check_finite("codes for PCA", &codes.data)?;
        let mut mean = vec![0.0; k];
        for i in 0..n {
            for (m, v) in mean.iter_mut().zip(codes.row(i)) {
                *m += v / n as f64;
            }
        }
        let x = DMatrix::from_fn(n, k, |i, j| codes.get(i, j) - mean[j]);
        let svd = x.svd(false, true);
        let vt = svd.v_t.expect("v_t requested");
        let mut order: Vec<usize> = (0..svd.singular_values.len()).collect();
        order.sort_by(|&a, &b| svd.singular_values[b].total_cmp(&svd.singular_values[a]));
        let total: f64 = svd.singular_values.iter().map(|s| s * s).sum::<f64>() / (n - 1) as f64;
        let mut components = Mat::zeros(3, k);
        let (mut ev, mut evr) = ([0.0; 3], [0.0; 3]);
        for (r, &c) in order.iter().take(3).enumerate() {
            let row: Vec<f64> = (0..k).map(|j| vt[(c, j)]).collect();
            let big = row
                .iter()
                .copied()
                .fold(0.0f64, |a, b| if b.abs() > a.abs() { b } else { a });
            let sign = if big < 0.0 { -1.0 } else { 1.0 };
            components
                .row_mut(r)
                .iter_mut()
                .zip(&row)
                .for_each(|(o, v)| *o = sign * v);
            ev[r] = svd.singular_values[c].powi(2) / (n - 1) as f64;
            evr[r] = if total > 0.0 { ev[r] / total } else { 0.0 };
        }
        Ok(Self {
            mean,
            components,
            explained_variance: ev,
            explained_variance_ratio: evr,
        })
    }

    /// Projects codes onto the three axes.
    ///
    /// # Shapes
    /// `codes` is `m × k`; the result `m × 3`.
    ///
    /// # Errors
    /// [`CoreError::Dim`] for a different `k`.
    pub fn transform(&self, codes: &Mat) -> Result<Mat> {
        if codes.cols != self.mean.len() {
            return Err(CoreError::Dim {
                what: "code width for the PCA projection".into(),
                expected: self.mean.len(),
                got: codes.cols,
            }
            .into());
        }
        let mut out = Mat::zeros(codes.rows, 3);
        for i in 0..codes.rows {
            for r in 0..3 {
                out.row_mut(i)[r] = codes
                    .row(i)
                    .iter()
                    .zip(&self.mean)
                    .zip(self.components.row(r))
                    .map(|((z, m), c)| (z - m) * c)
                    .sum();
            }
        }
        Ok(out)
    }
}

/// A run of consecutive frames with the same class.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Segment {
    /// The class.
    pub class: usize,
    /// First frame.
    pub start: usize,
    /// Number of frames.
    pub len: usize,
}

/// Agreement of predicted and recorded classes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Agreement {
    /// Share of frames whose predicted class equals the recorded label.
    pub accuracy: f64,
    /// `confusion[true][predicted]` counts.
    pub confusion: Vec<Vec<usize>>,
}

/// The semantic deformation trace of a trajectory (Fig 11a).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TraceReport {
    /// kNN class of every frame.
    pub classes: Vec<usize>,
    /// Runs of equal class.
    pub segments: Vec<Segment>,
    /// The trace projected to 3-D, `frames × 3` (not in JSON).
    #[serde(skip)]
    pub projected: Mat,
    /// The data set's codes projected to 3-D, `n × 3` (not in JSON).
    #[serde(skip)]
    pub data_projected: Mat,
    /// The projection.
    pub pca: Pca3,
    /// Agreement with the trajectory's labels, when given.
    pub agreement: Option<Agreement>,
}

/// Runs of equal values.
pub fn segments(classes: &[usize]) -> Vec<Segment> {
    let mut out: Vec<Segment> = Vec::new();
    for (i, &c) in classes.iter().enumerate() {
        match out.last_mut() {
            Some(s) if s.class == c => s.len += 1,
            _ => out.push(Segment {
                class: c,
                start: i,
                len: 1,
            }),
        }
    }
    out
}

/// Classifies every frame of a trajectory's codes against the data set's labelled
/// codes, projects both to 3-D (PCA fit on the data set) and compares with the
/// trajectory's own labels.
///
/// # Shapes
/// `trace` is `frames × k`, `data` is `n × k`, `data_labels` has `n` entries,
/// `trace_labels` (optional) `frames` entries.
///
/// # Errors
/// [`CoreError::Dim`] for width or length mismatches, and the errors of
/// [`KnnClassifier::fit`] and [`Pca3::fit`].
pub fn semantic_trace(
    trace: &Mat,
    data: &Mat,
    data_labels: &[usize],
    k: usize,
    trace_labels: Option<&[usize]>,
) -> Result<TraceReport> {
    if trace.cols != data.cols {
        return Err(CoreError::Dim {
            what: "trajectory code width vs data codes".into(),
            expected: data.cols,
            got: trace.cols,
        }
        .into());
    }
    if trace.rows == 0 {
        return Err(PlanningError::Empty("trajectory frames".into()));
    }
    let clf = KnnClassifier::fit(data, data_labels, k)?;
    let classes = clf.predict(trace)?;
    let pca = Pca3::fit(data)?;
    let agreement = match trace_labels {
        None => None,
        Some(t) => {
            if t.len() != trace.rows {
                return Err(CoreError::Dim {
                    what: "trajectory labels (one per frame)".into(),
                    expected: trace.rows,
                    got: t.len(),
                }
                .into());
            }
            let nc = t
                .iter()
                .chain(&classes)
                .max()
                .map_or(0, |m| m + 1)
                .max(clf.n_classes());
            let mut confusion = vec![vec![0usize; nc]; nc];
            for (&a, &b) in t.iter().zip(&classes) {
                confusion[a][b] += 1;
            }
            let correct = t.iter().zip(&classes).filter(|(a, b)| a == b).count();
            Some(Agreement {
                accuracy: correct as f64 / t.len() as f64,
                confusion,
            })
        }
    };
    Ok(TraceReport {
        segments: segments(&classes),
        classes,
        projected: pca.transform(trace)?,
        data_projected: pca.transform(data)?,
        pca,
        agreement,
    })
}
