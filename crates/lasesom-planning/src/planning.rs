//! Latent shape planning (the paper's Algorithm 3) and the physical-feasibility
//! measures of decoded shape sequences.
//!
//! Given start and target codes, [`Planner::plan`] returns four deformation paths:
//! * `shortest-path` — S_low, the shortest path through the data set's codes on the
//!   symmetrised kNN graph (Euclidean or Riemannian edge costs), decoded to S_high;
//! * `linear` — G_low before refinement: the straight latent line with `steps`
//!   segments;
//! * `geodesic` — G_low refined by the discrete geodesic optimiser (Algorithm 1)
//!   from the straight line, when the decoder is not affine;
//! * `geodesic-from-graph` — beyond the paper: the optimiser started from the graph
//!   path (resampled by latent arc length to `steps` segments).
//!
//! Every path is reported with the same measures ([`MethodReport`]).

use lasesom_core::{CoreError, Decoder, Mat, ShapeKind};
use lasesom_geometry::{
    curve_measures, solve_geodesic, solve_geodesics, straight_line, GeodesicConfig,
    GeodesicProblem, Init, Termination,
};
use nalgebra::{Matrix3, SymmetricEigen};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::classify::KnnClassifier;
use crate::error::{check_finite, param, PlanningError, Result};
use crate::graph::{euclid, smallest_connecting_k, EdgeKind, GraphConfig, KnnGraph};
use crate::knn::KnnIndex;

/// When to run the geodesic optimiser on an interpolated path ("if g is not linear").
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Refine {
    /// Test whether the decoder is affine (PCA) on seeded random segments; refine
    /// only when it is not.
    #[default]
    Auto,
    /// Always refine.
    Always,
    /// Never refine (the geodesic methods then equal their initial paths).
    Never,
}

/// Settings of a planning run. Every field has a default, so a JSON config may
/// name only what it changes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PlanConfig {
    /// Segments `N` of the interpolated paths (`N + 1` shapes); the geodesic has
    /// `N − 1` free points.
    pub steps: usize,
    /// `k` of the kNN graph and of the classifier that labels the visited shapes.
    pub k: usize,
    /// Edge costs of the graph.
    pub edge: EdgeKind,
    /// Sub-steps per edge for Riemannian edge costs.
    pub segment_samples: usize,
    /// Sub-steps per path segment when measuring a path's manifold length (the
    /// graph path's long hops need them; 1 = chord length through the path's points).
    pub measure_substeps: usize,
    /// The geodesic optimiser's settings (`n_interior` is overridden by `steps − 1`).
    pub geodesic: GeodesicConfig,
    /// When to refine.
    pub refine: Refine,
    /// Largest k tried when start and target are disconnected, to suggest a k.
    pub max_connect_k: usize,
    /// Seed of every random choice (the affinity test, [`random_pairs`]).
    pub seed: u64,
}

impl Default for PlanConfig {
    fn default() -> Self {
        Self {
            steps: 20,
            k: 12,
            edge: EdgeKind::Euclidean,
            segment_samples: 8,
            measure_substeps: 8,
            geodesic: GeodesicConfig::default(),
            refine: Refine::Auto,
            max_connect_k: 64,
            seed: 0,
        }
    }
}

/// A start or target of a plan.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Endpoint {
    /// A data-set sample (its code is a graph node).
    Index(usize),
    /// Any code (e.g. an encoded shape file); it enters the graph through its `k`
    /// nearest data codes.
    Code(Vec<f64>),
}

/// Physical feasibility of a decoded shape sequence, relative to its first shape.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", tag = "kind")]
pub enum Feasibility {
    /// Ordered markers along a bar.
    Bar(BarFeasibility),
    /// A point cloud (sheet).
    Cloud(CloudFeasibility),
}

/// Bar (ordered markers): how much the bar stretches. All changes are relative,
/// `|x_i − x_0| / x_0`, over the shapes `i` of the path.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BarFeasibility {
    /// Polyline length of the first shape (metres).
    pub start_length: f64,
    /// Largest relative change of the polyline length.
    pub length_change_max: f64,
    /// Mean relative change of the polyline length.
    pub length_change_mean: f64,
    /// Largest relative change of one inter-marker spacing.
    pub spacing_change_max: f64,
    /// Mean relative change over all spacings and shapes.
    pub spacing_change_mean: f64,
}

/// Cloud: how much the cloud's size changes. All changes are relative to the
/// first shape.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CloudFeasibility {
    /// Bounding-box diagonal of the first shape (metres).
    pub start_extent: f64,
    /// Largest relative change of the bounding-box diagonal.
    pub extent_change_max: f64,
    /// Mean relative change of the bounding-box diagonal.
    pub extent_change_mean: f64,
    /// Principal extents `√12·σ_j` (side lengths of a uniform box with the same
    /// covariance) of the first shape, largest first.
    pub start_principal_extents: [f64; 3],
    /// Largest relative change of any principal extent.
    pub principal_change_max: f64,
    /// Mean relative change of the principal extents.
    pub principal_change_mean: f64,
    /// Area proxy `12·σ₁·σ₂` of the first shape (exact for a flat uniform rectangle).
    pub start_area: f64,
    /// Largest relative change of the area proxy.
    pub area_change_max: f64,
    /// Mean relative change of the area proxy.
    pub area_change_mean: f64,
}

/// What the geodesic optimiser did for a method.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OptimiserInfo {
    /// Accepted steps.
    pub iterations: usize,
    /// Energy + gradient evaluations.
    pub evaluations: usize,
    /// Why it stopped.
    pub reason: Termination,
    /// Chord length of the initial curve.
    pub initial_length: f64,
    /// Energy of the initial curve.
    pub initial_energy: f64,
    /// Seconds.
    pub elapsed_s: f64,
}

/// One planned path and its measures.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MethodReport {
    /// `shortest-path`, `linear`, `geodesic` or `geodesic-from-graph`.
    pub method: String,
    /// The latent path, `m × k` (not in JSON: the CLI writes it as `.npy`).
    #[serde(skip)]
    pub codes: Mat,
    /// The decoded shapes, `m × D` (not in JSON).
    #[serde(skip)]
    pub decoded: Mat,
    /// Number of shapes on the path.
    pub points: usize,
    /// Data-set indices of the graph path's nodes (shortest path only).
    pub graph_nodes: Option<Vec<usize>>,
    /// Manifold (data-space) length of the piecewise-linear latent path, each
    /// segment decoded at `measure_substeps` sub-steps.
    pub manifold_length: f64,
    /// Chord length `Σ ‖g(z_{i+1}) − g(z_i)‖` through the path's own points.
    pub chord_length: f64,
    /// The paper's discrete energy of the path's points, `½ Σ (1/δt) ‖Δg‖²`, `δt = 1/(m−1)`.
    pub energy: f64,
    /// Euclidean length in latent space.
    pub latent_length: f64,
    /// Largest single step `max ‖g(z_{i+1}) − g(z_i)‖` in data space (metres).
    pub max_step: f64,
    /// kNN class of every point (empty without labels).
    pub classes: Vec<usize>,
    /// The classes in the order visited (runs collapsed).
    pub classes_visited: Vec<usize>,
    /// Physical feasibility of the decoded shapes.
    pub feasibility: Feasibility,
    /// Optimiser details (geodesic methods that were refined).
    pub optimiser: Option<OptimiserInfo>,
}

/// The graph search behind the shortest path.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GraphSummary {
    /// Nodes (data-set codes).
    pub nodes: usize,
    /// Undirected edges.
    pub edges: usize,
    /// Connected components.
    pub components: usize,
    /// k.
    pub k: usize,
    /// Edge costs.
    pub edge: EdgeKind,
    /// Path cost in the graph's edge units.
    pub path_cost: f64,
    /// Nodes settled by Dijkstra before it reached the target.
    pub settled: usize,
}

/// A complete planning result (what `plan.json` holds, plus the arrays).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlanReport {
    /// Start code.
    pub start: Vec<f64>,
    /// Target code.
    pub target: Vec<f64>,
    /// Start as a data index, if it was one.
    pub start_index: Option<usize>,
    /// Target as a data index, if it was one.
    pub target_index: Option<usize>,
    /// The settings used.
    pub config: PlanConfig,
    /// Whether the geodesic optimiser ran.
    pub refined: bool,
    /// Why it did or did not run.
    pub refine_note: String,
    /// The graph search.
    pub graph: GraphSummary,
    /// `shortest-path`, `linear`, `geodesic`, `geodesic-from-graph`, in this order.
    pub methods: Vec<MethodReport>,
    /// `geodesic.manifold_length ≤ linear.manifold_length` (up to 1e-9 relative).
    pub geodesic_not_longer_than_linear: bool,
    /// `linear.manifold_length ≤ shortest-path.manifold_length`.
    pub linear_not_longer_than_graph: bool,
}

impl PlanReport {
    /// The report of one method by name.
    pub fn method(&self, name: &str) -> Option<&MethodReport> {
        self.methods.iter().find(|m| m.method == name)
    }
}

/// Builds the graph and classifier once, then plans between any endpoints.
pub struct Planner<'a, D: Decoder + ?Sized> {
    dec: &'a D,
    codes: &'a Mat,
    kind: ShapeKind,
    cfg: PlanConfig,
    graph: KnnGraph,
    index: KnnIndex,
    classifier: Option<KnnClassifier>,
    affine: bool,
}

impl<D: Decoder + ?Sized> std::fmt::Debug for Planner<'_, D> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Planner")
            .field("nodes", &self.graph.num_nodes())
            .field("cfg", &self.cfg)
            .finish()
    }
}

/// True when `g` is affine on seeded random segments spanning the codes' box.
pub fn decoder_is_affine<D: Decoder + ?Sized>(dec: &D, codes: &Mat, seed: u64) -> bool {
    let k = codes.cols;
    let (mut lo, mut hi) = (vec![f64::INFINITY; k], vec![f64::NEG_INFINITY; k]);
    for i in 0..codes.rows {
        for (c, &v) in codes.row(i).iter().enumerate() {
            lo[c] = lo[c].min(v);
            hi[c] = hi[c].max(v);
        }
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    for _ in 0..6 {
        let mut pick = || -> Vec<f64> {
            (0..k)
                .map(|c| lo[c] + (hi[c] - lo[c] + 1e-3) * rng.random::<f64>())
                .collect()
        };
        let (a, b) = (pick(), pick());
        let alpha = 0.2 + 0.6 * rng.random::<f64>();
        let mid: Vec<f64> = a
            .iter()
            .zip(&b)
            .map(|(x, y)| (1.0 - alpha) * x + alpha * y)
            .collect();
        let x = dec.decode(&Mat::from_rows(&[a, b, mid]));
        let scale: f64 = x
            .row(0)
            .iter()
            .chain(x.row(1))
            .map(|v| v.abs())
            .fold(0.0, f64::max)
            + 1e-300;
        let dev = (0..x.cols)
            .map(|j| (x.get(2, j) - ((1.0 - alpha) * x.get(0, j) + alpha * x.get(1, j))).abs())
            .fold(0.0, f64::max);
        if dev.is_nan() || dev > 1e-9 * scale {
            return false;
        }
    }
    true
}

fn runs(classes: &[usize]) -> Vec<usize> {
    let mut v: Vec<usize> = Vec::new();
    for &c in classes {
        if v.last() != Some(&c) {
            v.push(c);
        }
    }
    v
}

/// Relative change `|x − x0| / x0` (0 when `x0 = 0 = x`, infinite when only `x0 = 0`).
fn rel(x: f64, x0: f64) -> f64 {
    if x0 == 0.0 {
        if x == 0.0 {
            0.0
        } else {
            f64::INFINITY
        }
    } else {
        (x - x0).abs() / x0
    }
}

/// Physical feasibility of decoded shapes relative to the first one.
///
/// # Shapes
/// `decoded` is `m × D` with `D = 3 × points`.
///
/// # Errors
/// [`PlanningError::Empty`] for no shapes, [`CoreError::Dim`] when `D` is not a
/// multiple of 3 or a bar has fewer than 2 markers (a cloud fewer than 1 point).
pub fn feasibility(kind: ShapeKind, decoded: &Mat) -> Result<Feasibility> {
    if decoded.rows == 0 {
        return Err(PlanningError::Empty("decoded shapes".into()));
    }
    if !decoded.cols.is_multiple_of(3) || decoded.cols == 0 {
        return Err(CoreError::Dim {
            what: "decoded shape width (3 × points)".into(),
            expected: decoded.cols / 3 * 3 + 3,
            got: decoded.cols,
        }
        .into());
    }
    match kind {
        ShapeKind::Markers => bar_feasibility(decoded).map(Feasibility::Bar),
        ShapeKind::Cloud => Ok(Feasibility::Cloud(cloud_feasibility(decoded))),
    }
}

/// Point `j` of decoded shape `i`.
fn point(decoded: &Mat, i: usize, j: usize) -> [f64; 3] {
    let r = decoded.row(i);
    [r[3 * j], r[3 * j + 1], r[3 * j + 2]]
}

fn dist3(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Length and marker spacings of every bar against the first.
fn bar_feasibility(decoded: &Mat) -> Result<BarFeasibility> {
    let (m, q) = (decoded.rows, decoded.cols / 3);
    if q < 2 {
        return Err(CoreError::Dim {
            what: "markers per bar".into(),
            expected: 2,
            got: q,
        }
        .into());
    }
    let spacings = |i: usize| -> Vec<f64> {
        (0..q - 1)
            .map(|j| dist3(point(decoded, i, j), point(decoded, i, j + 1)))
            .collect()
    };
    let s0 = spacings(0);
    let l0: f64 = s0.iter().sum();
    let (mut lmax, mut lsum, mut smax, mut ssum) = (0.0f64, 0.0, 0.0f64, 0.0);
    for i in 0..m {
        let s = spacings(i);
        let l: f64 = s.iter().sum();
        let rl = rel(l, l0);
        lmax = lmax.max(rl);
        lsum += rl;
        for (a, b) in s.iter().zip(&s0) {
            let r = rel(*a, *b);
            smax = smax.max(r);
            ssum += r;
        }
    }
    Ok(BarFeasibility {
        start_length: l0,
        length_change_max: lmax,
        length_change_mean: lsum / m as f64,
        spacing_change_max: smax,
        spacing_change_mean: ssum / (m * (q - 1)) as f64,
    })
}

/// Bounding-box diagonal, principal extents (`√12 ·` the standard deviations
/// along the principal axes, the side lengths of a uniform box) and the area of
/// the two largest of decoded cloud `i`.
fn cloud_stats(decoded: &Mat, i: usize) -> (f64, [f64; 3], f64) {
    let q = decoded.cols / 3;
    let (mut lo, mut hi, mut mean) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3], [0.0; 3]);
    for j in 0..q {
        let p = point(decoded, i, j);
        for c in 0..3 {
            lo[c] = lo[c].min(p[c]);
            hi[c] = hi[c].max(p[c]);
            mean[c] += p[c] / q as f64;
        }
    }
    let mut cov = Matrix3::<f64>::zeros();
    for j in 0..q {
        let p = point(decoded, i, j);
        for a in 0..3 {
            for b in 0..3 {
                cov[(a, b)] += (p[a] - mean[a]) * (p[b] - mean[b]) / q as f64;
            }
        }
    }
    let mut ev: Vec<f64> = SymmetricEigen::new(cov)
        .eigenvalues
        .iter()
        .map(|v| v.max(0.0).sqrt())
        .collect();
    ev.sort_by(|a, b| b.total_cmp(a));
    let s12 = 12f64.sqrt();
    (
        dist3(lo, hi),
        [s12 * ev[0], s12 * ev[1], s12 * ev[2]],
        12.0 * ev[0] * ev[1],
    )
}

/// Extent, principal extents and area of every cloud against the first.
fn cloud_feasibility(decoded: &Mat) -> CloudFeasibility {
    let m = decoded.rows;
    let (e0, p0, a0) = cloud_stats(decoded, 0);
    let (mut emax, mut esum, mut pmax, mut psum, mut amax, mut asum) =
        (0.0f64, 0.0, 0.0f64, 0.0, 0.0f64, 0.0);
    for i in 0..m {
        let (e, p, a) = cloud_stats(decoded, i);
        let re = rel(e, e0);
        emax = emax.max(re);
        esum += re;
        for c in 0..3 {
            let r = rel(p[c], p0[c]);
            pmax = pmax.max(r);
            psum += r;
        }
        let ra = rel(a, a0);
        amax = amax.max(ra);
        asum += ra;
    }
    CloudFeasibility {
        start_extent: e0,
        extent_change_max: emax,
        extent_change_mean: esum / m as f64,
        start_principal_extents: p0,
        principal_change_max: pmax,
        principal_change_mean: psum / (3 * m) as f64,
        start_area: a0,
        area_change_max: amax,
        area_change_mean: asum / m as f64,
    }
}

/// `count` distinct random index pairs `(a, b)`, `a ≠ b`, from `0..n` (seeded).
///
/// # Errors
/// [`PlanningError::Param`] for `n < 2`.
pub fn random_pairs(n: usize, count: usize, seed: u64) -> Result<Vec<(usize, usize)>> {
    if n < 2 {
        return Err(param(
            "n",
            format!("need at least 2 samples for a pair, got {n}"),
        ));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    Ok((0..count)
        .map(|_| {
            let a = rng.random_range(0..n);
            let mut b = rng.random_range(0..n - 1);
            if b >= a {
                b += 1;
            }
            (a, b)
        })
        .collect())
}

impl<'a, D: Decoder + ?Sized> Planner<'a, D> {
    /// Builds the kNN graph over `codes` and, with labels, the kNN classifier.
    ///
    /// # Shapes
    /// `codes` is `n × k` (the data set's codes), `labels` has `n` entries.
    ///
    /// # Errors
    /// [`CoreError::Dim`] when the decoder's latent width differs from the
    /// codes', [`PlanningError::Param`] for `steps < 1`, `k` out of range or
    /// `measure_substeps = 0`; the errors of [`KnnGraph::build`].
    pub fn new(
        dec: &'a D,
        codes: &'a Mat,
        labels: Option<&[usize]>,
        kind: ShapeKind,
        cfg: &PlanConfig,
    ) -> Result<Self> {
        if dec.latent_dim() != codes.cols {
            return Err(CoreError::Dim {
                what: "decoder latent dimension vs data codes".into(),
                expected: codes.cols,
                got: dec.latent_dim(),
            }
            .into());
        }
        if cfg.steps < 1 {
            return Err(param("steps", "must be at least 1"));
        }
        if cfg.measure_substeps == 0 {
            return Err(param("measure_substeps", "must be at least 1"));
        }
        check_finite("data codes", &codes.data)?;
        let gcfg = GraphConfig {
            k: cfg.k,
            edge_kind: cfg.edge,
            segment_samples: cfg.segment_samples,
        };
        let dyn_dec: Option<&dyn Decoder> = None;
        let graph = match cfg.edge {
            EdgeKind::Euclidean => KnnGraph::build(codes, &gcfg, dyn_dec)?,
            EdgeKind::Riemannian => KnnGraph::build(codes, &gcfg, Some(&DecRef(dec)))?,
        };
        let classifier = match labels {
            Some(l) => Some(KnnClassifier::fit(codes, l, cfg.k.min(codes.rows))?),
            None => None,
        };
        let affine = match cfg.refine {
            Refine::Auto => decoder_is_affine(dec, codes, cfg.seed),
            Refine::Always => false,
            Refine::Never => true,
        };
        Ok(Self {
            dec,
            codes,
            kind,
            cfg: cfg.clone(),
            graph,
            index: KnnIndex::new(codes)?,
            classifier,
            affine,
        })
    }

    /// The kNN graph over the data codes.
    pub fn graph(&self) -> &KnnGraph {
        &self.graph
    }

    fn code_of(&self, e: &Endpoint, what: &str) -> Result<(Vec<f64>, Option<usize>)> {
        match e {
            Endpoint::Index(i) => {
                if *i >= self.codes.rows {
                    return Err(PlanningError::Index {
                        what: format!("data set ({what})"),
                        index: *i,
                        len: self.codes.rows,
                    });
                }
                Ok((self.codes.row(*i).to_vec(), Some(*i)))
            }
            Endpoint::Code(z) => {
                if z.len() != self.codes.cols {
                    return Err(CoreError::Dim {
                        what: format!("{what} code width"),
                        expected: self.codes.cols,
                        got: z.len(),
                    }
                    .into());
                }
                check_finite(what, z)?;
                Ok((z.clone(), None))
            }
        }
    }

    /// Manifold length of a straight segment, decoded at `samples` sub-steps.
    fn segment_lengths(&self, pairs: &[(Vec<f64>, Vec<f64>)], samples: usize) -> Vec<f64> {
        let k = self.codes.cols;
        let mut z = Mat::zeros(pairs.len() * (samples + 1), k);
        for (e, (a, b)) in pairs.iter().enumerate() {
            for s in 0..=samples {
                let t = s as f64 / samples as f64;
                for c in 0..k {
                    z.row_mut(e * (samples + 1) + s)[c] = a[c] + t * (b[c] - a[c]);
                }
            }
        }
        let x = self.dec.decode(&z);
        (0..pairs.len())
            .map(|e| {
                (0..samples)
                    .map(|s| {
                        euclid(
                            x.row(e * (samples + 1) + s),
                            x.row(e * (samples + 1) + s + 1),
                        )
                    })
                    .sum()
            })
            .collect()
    }

    /// How a free code joins the graph: its k nearest data codes and edge costs.
    fn attach(&self, z: &[f64]) -> Result<Vec<(usize, f64)>> {
        let k = self.cfg.k.min(self.codes.rows);
        let nb = self
            .index
            .query(&Mat::new(1, z.len(), z.to_vec()).expect("width"), k)?;
        let (ii, dd) = nb.row(0);
        Ok(match self.cfg.edge {
            EdgeKind::Euclidean => ii.iter().zip(dd).map(|(&i, &d)| (i as usize, d)).collect(),
            EdgeKind::Riemannian => {
                let pairs: Vec<_> = ii
                    .iter()
                    .map(|&i| (z.to_vec(), self.codes.row(i as usize).to_vec()))
                    .collect();
                let l = self.segment_lengths(&pairs, self.cfg.segment_samples);
                ii.iter().zip(l).map(|(&i, l)| (i as usize, l)).collect()
            }
        })
    }

    fn measure(
        &self,
        method: &str,
        codes: Mat,
        graph_nodes: Option<Vec<usize>>,
        optimiser: Option<OptimiserInfo>,
    ) -> Result<MethodReport> {
        let cm = curve_measures(self.dec, &codes)?;
        let decoded = self.dec.decode(&codes);
        let manifold_length = if self.cfg.measure_substeps == 1 {
            cm.length
        } else {
            let pairs: Vec<_> = (0..codes.rows - 1)
                .map(|i| (codes.row(i).to_vec(), codes.row(i + 1).to_vec()))
                .collect();
            self.segment_lengths(&pairs, self.cfg.measure_substeps)
                .iter()
                .sum()
        };
        let classes = match &self.classifier {
            Some(c) => c.predict(&codes)?,
            None => Vec::new(),
        };
        Ok(MethodReport {
            method: method.to_string(),
            points: codes.rows,
            graph_nodes,
            manifold_length,
            chord_length: cm.length,
            energy: cm.energy,
            latent_length: cm.latent_length,
            max_step: cm.max_step,
            classes_visited: runs(&classes),
            classes,
            feasibility: feasibility(self.kind, &decoded)?,
            optimiser,
            codes,
            decoded,
        })
    }

    fn geodesic(&self, a: &[f64], b: &[f64], init: Init) -> Result<(Mat, OptimiserInfo)> {
        let mut gc = self.cfg.geodesic.clone();
        gc.n_interior = self.cfg.steps.saturating_sub(1).max(1);
        let g = solve_geodesic(self.dec, a, b, &init, &gc)?;
        Ok(info_of(g))
    }

    /// Plans from `start` to `target` with all four methods.
    ///
    /// # Errors
    /// [`PlanningError::Index`] / [`CoreError::Dim`] for a bad endpoint,
    /// [`PlanningError::Disconnected`] (with the smallest connecting k up to
    /// `max_connect_k`) when the graph does not join them,
    /// [`PlanningError::Geometry`] when the optimiser rejects its input.
    pub fn plan(&self, start: &Endpoint, target: &Endpoint) -> Result<PlanReport> {
        let p = self.prepare(start, target)?;
        let geo = if p.refine {
            Some([
                self.geodesic(&p.za, &p.zb, Init::Linear)?,
                self.geodesic(&p.za, &p.zb, Init::Path(p.s_low.clone()))?,
            ])
        } else {
            None
        };
        self.finish(p, geo)
    }

    /// Plans many pairs: graph paths pair by pair (in parallel), then the
    /// geodesics of all pairs in lock-step batches on one shared decoder call
    /// per round ([`lasesom_geometry::solve_geodesics`], chunks of
    /// `geodesic.batch_pairs`), then the measures. Each pair gets the report
    /// [`Planner::plan`] gives (up to the decoder's rounding when a row's value
    /// depends on the batch size) or its own error; a failed pair does not
    /// stop the others. `done` is called with the number of finished pairs
    /// after every block of `block` pairs (`block = 0`: one block).
    pub fn plan_many(
        &self,
        pairs: &[(Endpoint, Endpoint)],
        block: usize,
        done: &mut dyn FnMut(usize),
    ) -> Vec<Result<PlanReport>> {
        use rayon::prelude::*;
        let block = if block == 0 {
            pairs.len().max(1)
        } else {
            block
        };
        let mut out = Vec::with_capacity(pairs.len());
        for chunk in pairs.chunks(block) {
            let prepared: Vec<Result<Prepared>> =
                chunk.par_iter().map(|(a, b)| self.prepare(a, b)).collect();
            let mut gc = self.cfg.geodesic.clone();
            gc.n_interior = self.cfg.steps.saturating_sub(1).max(1);
            let problems: Vec<GeodesicProblem> = prepared
                .iter()
                .filter_map(|p| p.as_ref().ok().filter(|p| p.refine))
                .flat_map(|p| {
                    [Init::Linear, Init::Path(p.s_low.clone())].map(|init| GeodesicProblem {
                        start: p.za.clone(),
                        end: p.zb.clone(),
                        init,
                    })
                })
                .collect();
            let mut solved = solve_geodesics(self.dec, &problems, &gc).into_iter();
            type Solved =
                std::result::Result<[(Mat, OptimiserInfo); 2], lasesom_geometry::GeometryError>;
            let jobs: Vec<(Result<Prepared>, Option<Solved>)> = prepared
                .into_iter()
                .map(|p| {
                    let geo = match &p {
                        Ok(q) if q.refine => {
                            let a = solved.next().expect("two solves per refined pair");
                            let b = solved.next().expect("two solves per refined pair");
                            Some(match (a, b) {
                                (Ok(a), Ok(b)) => Ok([info_of(a), info_of(b)]),
                                (Err(e), _) | (_, Err(e)) => Err(e),
                            })
                        }
                        _ => None,
                    };
                    (p, geo)
                })
                .collect();
            let reports: Vec<Result<PlanReport>> = jobs
                .into_par_iter()
                .map(|(p, geo)| {
                    let p = p?;
                    let geo = geo.transpose()?;
                    self.finish(p, geo)
                })
                .collect();
            out.extend(reports);
            done(out.len());
        }
        out
    }

    /// Everything of a plan before the geodesic solves.
    fn prepare(&self, start: &Endpoint, target: &Endpoint) -> Result<Prepared> {
        let (za, ia) = self.code_of(start, "start")?;
        let (zb, ib) = self.code_of(target, "target")?;
        let srcs = match ia {
            Some(i) => vec![(i, 0.0)],
            None => self.attach(&za)?,
        };
        let dsts = match ib {
            Some(i) => vec![(i, 0.0)],
            None => self.attach(&zb)?,
        };
        let path = match self.graph.shortest_path_between(&srcs, &dsts) {
            Ok(p) => p,
            Err(PlanningError::Disconnected { components, .. }) => {
                return Err(self.disconnected(&za, &zb, ia, ib, components));
            }
            Err(e) => return Err(e),
        };
        let s_low = low_path(&za, &zb, ia, ib, &path.nodes, self.codes);
        let summary = GraphSummary {
            nodes: self.graph.num_nodes(),
            edges: self.graph.num_edges(),
            components: self.graph.components().count,
            k: self.cfg.k,
            edge: self.cfg.edge,
            path_cost: path.cost,
            settled: path.settled,
        };
        let (refine, refine_note) = self.refine_choice(za == zb);
        Ok(Prepared {
            za,
            zb,
            ia,
            ib,
            s_low,
            nodes: path.nodes,
            summary,
            refine,
            refine_note,
        })
    }

    /// The error for endpoints the graph does not join, with the smallest `k` that
    /// joins them on the codes with the free endpoints added.
    fn disconnected(
        &self,
        za: &[f64],
        zb: &[f64],
        ia: Option<usize>,
        ib: Option<usize>,
        components: usize,
    ) -> PlanningError {
        let mut rows: Vec<Vec<f64>> = (0..self.codes.rows)
            .map(|i| self.codes.row(i).to_vec())
            .collect();
        let a = ia.unwrap_or_else(|| {
            rows.push(za.to_vec());
            rows.len() - 1
        });
        let b = ib.unwrap_or_else(|| {
            rows.push(zb.to_vec());
            rows.len() - 1
        });
        let aug = Mat::from_rows(&rows);
        let connecting_k = match smallest_connecting_k(&aug, a, b, self.cfg.max_connect_k) {
            Ok(c) => c,
            Err(e) => return e,
        };
        PlanningError::Disconnected {
            start: a,
            target: b,
            k: self.cfg.k,
            components,
            connecting_k,
            max_k: self.cfg.max_connect_k.min(aug.rows - 1),
        }
    }

    /// Whether the graph path is refined by the geodesic optimiser, and why.
    fn refine_choice(&self, degenerate: bool) -> (bool, String) {
        let refine = !self.affine && !degenerate;
        let refine_note = if degenerate {
            "start equals target: nothing to optimise".to_string()
        } else if refine {
            match self.cfg.refine {
                Refine::Always => "refine = always".to_string(),
                _ => {
                    "the decoder is not affine: G_low refined by the geodesic optimiser".to_string()
                }
            }
        } else {
            match self.cfg.refine {
                Refine::Never => {
                    "refine = never: geodesic methods equal their initial paths".to_string()
                }
                _ => "the decoder is affine (e.g. PCA): the straight line is the geodesic"
                    .to_string(),
            }
        };
        (refine, refine_note)
    }

    /// Measures every method of a prepared plan; `geo` holds the two solved
    /// geodesics (from the line, from the graph path) when it is refined.
    fn finish(&self, p: Prepared, geo: Option<[(Mat, OptimiserInfo); 2]>) -> Result<PlanReport> {
        let line = straight_line(&p.za, &p.zb, self.cfg.steps);
        let mut methods = vec![
            self.measure("shortest-path", p.s_low.clone(), Some(p.nodes), None)?,
            self.measure("linear", line.clone(), None, None)?,
        ];
        match geo {
            Some([(g1, i1), (g2, i2)]) => {
                methods.push(self.measure("geodesic", g1, None, Some(i1))?);
                methods.push(self.measure("geodesic-from-graph", g2, None, Some(i2))?);
            }
            None => {
                methods.push(self.measure("geodesic", line, None, None)?);
                let init = lasesom_geometry::resample_polyline(&p.s_low, self.cfg.steps + 1)?;
                methods.push(self.measure("geodesic-from-graph", init, None, None)?);
            }
        }
        let tol = |x: f64| x * (1.0 + 1e-9) + 1e-15;
        let geodesic_not_longer_than_linear =
            methods[2].manifold_length <= tol(methods[1].manifold_length);
        let linear_not_longer_than_graph =
            methods[1].manifold_length <= tol(methods[0].manifold_length);
        Ok(PlanReport {
            start: p.za,
            target: p.zb,
            start_index: p.ia,
            target_index: p.ib,
            config: self.cfg.clone(),
            refined: p.refine,
            refine_note: p.refine_note,
            graph: p.summary,
            methods,
            geodesic_not_longer_than_linear,
            linear_not_longer_than_graph,
        })
    }
}

/// A plan after the graph search, before the geodesic solves.
struct Prepared {
    za: Vec<f64>,
    zb: Vec<f64>,
    ia: Option<usize>,
    ib: Option<usize>,
    s_low: Mat,
    nodes: Vec<usize>,
    summary: GraphSummary,
    refine: bool,
    refine_note: String,
}

/// `S_low`: start code, graph nodes' codes, target code (free endpoints, those
/// without a node, added at the ends); a single point is doubled (start = target).
fn low_path(
    za: &[f64],
    zb: &[f64],
    ia: Option<usize>,
    ib: Option<usize>,
    nodes: &[usize],
    codes: &Mat,
) -> Mat {
    let mut rows = Vec::new();
    if ia.is_none() {
        rows.push(za.to_vec());
    }
    rows.extend(nodes.iter().map(|&v| codes.row(v).to_vec()));
    if ib.is_none() {
        rows.push(zb.to_vec());
    }
    if rows.len() == 1 {
        rows.push(rows[0].clone()); // start = target
    }
    Mat::from_rows(&rows)
}

/// The path and optimiser details of a solved geodesic.
fn info_of(g: lasesom_geometry::Geodesic) -> (Mat, OptimiserInfo) {
    let info = OptimiserInfo {
        iterations: g.iterations,
        evaluations: g.evaluations,
        reason: g.reason,
        initial_length: g.length_history.first().copied().unwrap_or(g.length),
        initial_energy: g.energy_history.first().copied().unwrap_or(g.energy),
        elapsed_s: g.elapsed_s,
    };
    (g.path, info)
}

/// Borrowed decoder as a `dyn Decoder` (for the graph's Riemannian weights).
struct DecRef<'a, D: Decoder + ?Sized>(&'a D);

impl<D: Decoder + ?Sized> Decoder for DecRef<'_, D> {
    fn latent_dim(&self) -> usize {
        self.0.latent_dim()
    }
    fn output_dim(&self) -> usize {
        self.0.output_dim()
    }
    fn decode(&self, z: &Mat) -> Mat {
        self.0.decode(z)
    }
    fn pullback(&self, z: &Mat, v: &Mat) -> Mat {
        self.0.pullback(z, v)
    }
    fn jacobian(&self, z: &Mat) -> Vec<Mat> {
        self.0.jacobian(z)
    }
}

/// One-shot planning: [`Planner::new`] then [`Planner::plan`].
///
/// # Errors
/// As [`Planner::new`] and [`Planner::plan`].
pub fn plan<D: Decoder + ?Sized>(
    dec: &D,
    codes: &Mat,
    labels: Option<&[usize]>,
    kind: ShapeKind,
    start: &Endpoint,
    target: &Endpoint,
    cfg: &PlanConfig,
) -> Result<PlanReport> {
    Planner::new(dec, codes, labels, kind, cfg)?.plan(start, target)
}

/// How often the geodesic drifts less than the straight line, over many plans.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DriftComparison {
    /// Pairs planned successfully.
    pub pairs: usize,
    /// Pairs skipped (disconnected or optimiser errors), with the message.
    pub skipped: Vec<(usize, usize, String)>,
    /// Pairs where the geodesic's largest bar-length (cloud: extent) change is
    /// strictly below the linear path's.
    pub geodesic_below_linear: usize,
    /// Pairs where they are equal (within 1e-12 relative).
    pub ties: usize,
    /// Mean of the geodesic's largest length (extent) change.
    pub geodesic_mean_drift: f64,
    /// Mean of the linear path's largest length (extent) change.
    pub linear_mean_drift: f64,
    /// Pairs where the geodesic's manifold length is not above the linear path's.
    pub geodesic_not_longer: usize,
}

fn drift(f: &Feasibility) -> f64 {
    match f {
        Feasibility::Bar(b) => b.length_change_max,
        Feasibility::Cloud(c) => c.extent_change_max,
    }
}

impl<D: Decoder + ?Sized> Planner<'_, D> {
    /// Plans every index pair and compares the geodesic's physical drift (bar
    /// length change, or cloud extent change) with the linear path's — the
    /// measurement behind "is the geodesic physically more plausible?".
    pub fn compare_drift(&self, pairs: &[(usize, usize)]) -> DriftComparison {
        let mut out = DriftComparison {
            pairs: 0,
            skipped: Vec::new(),
            geodesic_below_linear: 0,
            ties: 0,
            geodesic_mean_drift: 0.0,
            linear_mean_drift: 0.0,
            geodesic_not_longer: 0,
        };
        for &(a, b) in pairs {
            match self.plan(&Endpoint::Index(a), &Endpoint::Index(b)) {
                Ok(rep) => {
                    let (g, l) = (&rep.methods[2], &rep.methods[1]);
                    let (dg, dl) = (drift(&g.feasibility), drift(&l.feasibility));
                    out.pairs += 1;
                    if (dg - dl).abs() <= 1e-12 * dl.abs().max(1e-300) {
                        out.ties += 1;
                    } else if dg < dl {
                        out.geodesic_below_linear += 1;
                    }
                    out.geodesic_mean_drift += dg;
                    out.linear_mean_drift += dl;
                    out.geodesic_not_longer += usize::from(rep.geodesic_not_longer_than_linear);
                }
                Err(e) => out.skipped.push((a, b, e.to_string())),
            }
        }
        if out.pairs > 0 {
            out.geodesic_mean_drift /= out.pairs as f64;
            out.linear_mean_drift /= out.pairs as f64;
        }
        out
    }
}
