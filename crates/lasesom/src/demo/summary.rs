//! The typed summary of a demo run: every number `REPORT.md` states, written as
//! `summary.json`. The report is rendered from it alone.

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
    /// kNN cross-validation per model (Fig. 7d).
    pub knn: Vec<KnnRow>,
    /// Semantic deformation traces (Fig. 11a).
    pub trace: Vec<TraceRow>,
    /// Planned paths (Figs. 12, 13).
    pub plans: Vec<PlanRow>,
    /// Geodesic-vs-linear statistics over random pairs.
    pub pairs: Vec<PairStats>,
    /// The shifted check set: trained on the main set, measured on it.
    pub shifted: Option<ShiftedSummary>,
    /// Why there is no shifted check (when `shifted` is `None`).
    pub shifted_note: Option<String>,
    /// The closed-loop shape-servo suite on the shipped marker AE.
    pub servo: Option<crate::servo::BenchReport>,
    /// Stage wall times in seconds, `total` last.
    pub stages: Vec<(String, f64)>,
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
    /// Pairs solved.
    pub pairs: usize,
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
}

/// The shifted check set (other seed and physics), never tuned on.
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
