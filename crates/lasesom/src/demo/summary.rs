//! The typed summary of a demo run: every number `REPORT.md` states, written as
//! `summary.json`. The report is rendered from it alone.

use crate::nested::{NestedReport, ReconError};
use lasesom_models::TrainReport;
use lasesom_planning::CvReport;
use serde::Serialize;

/// Everything measured in one demo run.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Summary {
    /// Seed of every random choice.
    pub seed: u64,
    /// Quick mode (fewer samples and epochs).
    pub quick: bool,
    /// Bar shapes used.
    pub bar_shapes: usize,
    /// Sheet clouds used.
    pub sheet_clouds: usize,
    /// Bar trajectory frames.
    pub trajectory_frames: usize,
    /// Chains / episodes of the bar set (`None`: no `groups.npy`).
    pub bar_groups: Option<usize>,
    /// Chains / episodes of the sheet set.
    pub sheet_groups: Option<usize>,
    /// Fourier R² per class (Fig. 7a).
    pub r2: Vec<R2Row>,
    /// PCA on Fourier coefficients with the default pose normalisation.
    pub pca: Option<PcaSummary>,
    /// The pose ablation: the same fits with each pose normalisation.
    pub pose_ablation: Vec<PoseRow>,
    /// Marker AE training report.
    pub marker_ae: Option<TrainReport>,
    /// PointNet AE training report.
    pub pointnet_ae: Option<TrainReport>,
    /// kNN cross-validation per model (Fig. 7d) on the codes of the model fitted
    /// on all shapes: in-sample, shown beside the nested numbers.
    pub knn: Vec<KnnRow>,
    /// Nested grouped evaluation per model: the headline.
    pub nested: Vec<NestedRow>,
    /// Semantic deformation traces (Fig. 11a).
    pub trace: Vec<TraceRow>,
    /// Planned paths (Figs. 12, 13).
    pub plans: Vec<PlanRow>,
    /// Geodesic-vs-linear statistics over random pairs.
    pub pairs: Vec<PairStats>,
    /// The development set `bar-dev` (defaults were chosen on it): trained on
    /// the main set, measured on it.
    pub shifted: Option<ShiftedSummary>,
    /// Why there is no shifted check (when `shifted` is `None`).
    pub shifted_note: Option<String>,
    /// The sealed check set (nothing chosen on it): trained on the main set,
    /// measured on it, once, at the end of the demo.
    pub sealed: Option<ShiftedSummary>,
    /// Why there is no sealed check (when `sealed` is `None`).
    pub sealed_note: Option<String>,
    /// The transfer curve on the development set (fine-tuned against from scratch).
    pub transfer: Option<crate::transfer::TransferReport>,
    /// Why there is no transfer curve (when `transfer` is `None`).
    pub transfer_note: Option<String>,
    /// The closed-loop shape-servo suite on the shipped marker AE.
    pub servo: Option<crate::servo::BenchReport>,
    /// Stage wall times in seconds, `total` last.
    pub stages: Vec<(String, f64)>,
}

/// The nested grouped evaluation of one model ([`crate::nested_evaluate`]).
#[derive(Clone, Debug, Serialize)]
pub struct NestedRow {
    /// Model name.
    pub model: String,
    /// Feature space the codes are compared with.
    pub feature_space: String,
    /// Epochs of each fold's training (autoencoders).
    pub fold_epochs: Option<usize>,
    /// Epochs of the model fitted on all shapes.
    pub all_data_epochs: Option<usize>,
    /// Per-fold models, chosen k, held-out accuracies and reconstruction.
    pub report: NestedReport,
    /// The model fitted on all shapes, measured on all shapes (in-sample).
    pub all_data: ReconError,
}

impl NestedRow {
    /// Held-out latent accuracy at k = 12 over the folds, and its fold standard error.
    pub fn at_k12(&self) -> Option<(f64, f64)> {
        let c = &self.report.latent_curve;
        Some((c.at_k(12)?, self.report.curve_se(12)?))
    }
}

/// Fourier R² of one class.
#[derive(Clone, Debug, Serialize)]
pub struct R2Row {
    /// Class name.
    pub class: String,
    /// Harmonics N.
    pub harmonics: Vec<usize>,
    /// R² at the fitted markers.
    pub r2_fit: Vec<f64>,
    /// Leave-one-marker-out R².
    pub r2_holdout: Vec<f64>,
}

/// PCA on the bar's Fourier coefficients.
#[derive(Clone, Debug, Serialize)]
pub struct PcaSummary {
    /// Explained-variance ratios (up to 12 components).
    pub evr: Vec<f64>,
    /// Components reaching 95 %.
    pub k95: usize,
    /// Sum of the first four ratios.
    pub evr_first4: f64,
    /// The fitted model's report.
    pub report: TrainReport,
}

/// One pose normalisation in the ablation.
#[derive(Clone, Debug, Serialize)]
pub struct PoseRow {
    /// `none`, `translation`, `rigid`, `ends` or `ends + length` (`--pose` and,
    /// after a `+`, `--pose-scale`).
    pub pose: String,
    /// PCA on Fourier coefficients: components reaching 95 %.
    pub pca_k95: usize,
    /// PCA: first four ratios summed.
    pub pca_evr_first4: f64,
    /// PCA with 4 components: reconstruction RMS (metres).
    pub pca4_rms_m: f64,
    /// The 4-component PCA fitted on the main set: kNN (k = 12, fitted on the
    /// main set's codes) accuracy on the shifted set, when there is one.
    pub pca4_shifted_knn_k12: Option<f64>,
    /// Marker AE (4-d) reconstruction RMS (metres), when trained in the ablation.
    pub marker_ae_rms_m: Option<f64>,
    /// Marker AE latent kNN accuracy at k = 12 (headline folds).
    pub marker_ae_knn_k12: Option<f64>,
    /// The same marker AE: kNN accuracy on the shifted set, fitted on the main set.
    pub marker_ae_shifted_knn_k12: Option<f64>,
    /// Marker-coordinate feature-space kNN accuracy at k = 12 (headline folds).
    pub markers_knn_k12: f64,
}

/// Cross-validation of one model under one fold protocol.
#[derive(Clone, Debug, Serialize)]
pub struct CvRow {
    /// Feature space: best k, its accuracy, whether every k ties.
    pub feature: CvBest,
    /// Latent space.
    pub latent: CvBest,
}

/// The gist of a [`CvReport`].
#[derive(Clone, Debug, Serialize)]
pub struct CvBest {
    /// The best k (smallest on ties).
    pub best_k: usize,
    /// Its mean accuracy.
    pub best_accuracy: f64,
    /// Accuracy at k = 12 (the paper's choice).
    pub at_k12: Option<f64>,
    /// Every k scores the same: the curve cannot tell.
    pub saturated: bool,
}

impl From<&CvReport> for CvBest {
    fn from(r: &CvReport) -> Self {
        Self {
            best_k: r.best_k,
            best_accuracy: r.best_accuracy,
            at_k12: r.at_k(12),
            saturated: r.saturated(),
        }
    }
}

/// kNN cross-validation of one model, both protocols.
#[derive(Clone, Debug, Serialize)]
pub struct KnnRow {
    /// Model name.
    pub model: String,
    /// Feature space it is compared with.
    pub feature_space: String,
    /// Random stratified folds.
    pub ungrouped: CvRow,
    /// Stratified group folds (the headline), when the data have groups.
    pub grouped: Option<CvRow>,
}

impl KnnRow {
    /// Grouped when available, else ungrouped.
    pub fn headline(&self) -> &CvRow {
        self.grouped.as_ref().unwrap_or(&self.ungrouped)
    }
}

/// A semantic deformation trace.
#[derive(Clone, Debug, Serialize)]
pub struct TraceRow {
    /// Model name.
    pub model: String,
    /// Frames.
    pub frames: usize,
    /// Segments of constant class.
    pub segments: usize,
    /// Share of frames classified as their recorded gripper phase.
    pub agreement: Option<f64>,
}

/// A planned path between two data-set shapes.
#[derive(Clone, Debug, Serialize)]
pub struct PlanRow {
    /// Plan name (`bar_marker-ae`, …).
    pub name: String,
    /// Model kind.
    pub model: String,
    /// Start index.
    pub from: usize,
    /// Target index.
    pub to: usize,
    /// kNN graph k used.
    pub k: usize,
    /// Start class.
    pub from_class: String,
    /// Target class.
    pub to_class: String,
    /// Whether the geodesic optimiser ran (false: affine decoder).
    pub refined: bool,
    /// Why (the planner's note).
    pub refine_note: String,
    /// Per method: name, manifold length, energy, largest step, feasibility.
    pub methods: Vec<(String, f64, f64, f64, String)>,
    /// Geodesic not longer than the line.
    pub geodesic_not_longer_than_linear: bool,
    /// Line not longer than the graph path.
    pub linear_not_longer_than_graph: bool,
}

/// Geodesics between random pairs.
#[derive(Clone, Debug, Serialize)]
pub struct PairStats {
    /// Model name.
    pub model: String,
    /// Pairs attempted.
    pub pairs: usize,
    /// Initialisation of the geodesics counted in `geodesic_not_longer`: the
    /// straight line (the optimiser never raises the energy from there, so
    /// "not longer than the line" nearly holds by construction).
    pub init: String,
    /// Pairs whose geodesic is not longer than the line.
    pub geodesic_not_longer: usize,
    /// Mean geodesic / line length.
    pub mean_length_ratio: f64,
    /// Worst ratio.
    pub max_length_ratio: f64,
    /// Markers: pairs whose geodesic drifts less in bar length than the line.
    pub drift_geodesic_below_linear: Option<usize>,
    /// Mean optimiser iterations.
    pub mean_iterations: f64,
    /// Solver failures.
    pub failures: usize,
    /// kNN graph k of the graph-initialised geodesics (raised until the graph
    /// connects).
    pub graph_k: usize,
    /// Graph-initialised geodesics solved (the shortest kNN-graph path as the
    /// starting curve).
    pub graph_init_solved: usize,
    /// Of those, not longer than the straight line.
    pub graph_init_not_longer: usize,
    /// Mean graph-initialised geodesic / line length.
    pub graph_init_mean_length_ratio: f64,
    /// Mean graph-initialised / line-initialised geodesic length (below 1: the
    /// line start ends in a longer local optimum).
    pub graph_over_line_init_mean_ratio: f64,
    /// Mean shortest graph path / line length.
    pub graph_path_mean_length_ratio: f64,
}

/// Models trained on the main set measured on another bar set (the development
/// set, or the sealed check set).
#[derive(Clone, Debug, Serialize)]
pub struct ShiftedSummary {
    /// Its folder.
    pub data: String,
    /// Shapes.
    pub shapes: usize,
    /// Trajectory frames.
    pub trajectory_frames: usize,
    /// Per model.
    pub models: Vec<ShiftedRow>,
}

/// One model on the shifted set.
#[derive(Clone, Debug, Serialize)]
pub struct ShiftedRow {
    /// Model name.
    pub model: String,
    /// Reconstruction RMS on the main set (metres).
    pub main_rms_m: f64,
    /// Reconstruction RMS on the shifted set (metres).
    pub shifted_rms_m: f64,
    /// Latent kNN (k = 12) fitted on all main codes, scored on the shifted shapes.
    pub knn_accuracy: Option<f64>,
    /// Feature-space kNN the same way (the baseline).
    pub feature_knn_accuracy: Option<f64>,
    /// Trace agreement on the shifted trajectory.
    pub trace_agreement: Option<f64>,
    /// The same model trained afresh on the shifted set (full demo only).
    pub retrained: Option<RetrainedRow>,
}

/// One model trained on the shifted set with the main set's settings: does the
/// method (not the trained model) hold up on data made differently?
#[derive(Clone, Debug, Serialize)]
pub struct RetrainedRow {
    /// Latent size it chose or was given.
    pub latent_dim: usize,
    /// Reconstruction RMS on the shifted set (metres).
    pub rms_m: f64,
    /// kNN cross-validation on the shifted set (group folds when it has groups).
    pub cv: CvRow,
    /// Whether `cv` used group folds.
    pub grouped: bool,
    /// Trace agreement on the shifted trajectory, classifier fitted on its codes.
    pub trace_agreement: Option<f64>,
}
