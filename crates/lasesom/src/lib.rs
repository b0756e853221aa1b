//! The lasesom application API: one typed request and one call per job
//! (`train`, `simulate`, `plan`, `batch`, `semantic`, `trace`, `classify`,
//! `encode`, `decode`, `predict`, `demo`), and a [`Model`] handle for the
//! day-to-day verbs. The `lasesom-train` / `lasesom-plan` binaries and the
//! Python package are front ends over exactly these calls: they parse, call,
//! and format.
//!
//! Every job on a trained model goes through one input policy ([`load`],
//! [`Model::read_shapes`]): missing markers under the [`MissingPolicy`], the
//! model's range check on every shape, the far-off-code check on every code.
//! Errors are one [`Error`] whose chain keeps each lower crate's error.

mod batch;
mod classify;
mod codes;
mod demo;
mod embed;
mod error;
mod explore;
mod inputs;
mod load;
mod missing;
mod model;
mod nested;
mod output;
mod plan;
mod progress;
mod semantic;
mod servo;
mod simulate;
mod trace;
mod train;
mod transfer;

pub use batch::{
    read_pairs, run_batch, BatchJob, BatchResult, BatchSummary, PairOutcome, PairSpec,
};
pub use classify::{
    classify_loaded, parse_k_values, run_classify, run_classify_nested, Classified, ClassifyJob,
};
pub use codes::{
    default_train_data, read_codes, run_decode, run_encode, run_predict, DecodeJob, DecodeReport,
    EncodeJob, EncodeReport, PredictAccuracy, PredictJob, PredictReport,
};
pub use demo::{run as run_demo, DemoConfig};
pub use error::{Context, Error, ErrorKind, Result};
pub use explore::{run_explore, ExploreJob, Explored};
pub use inputs::{InputCheck, InputOptions};
pub use load::{
    default_data_for, endpoint, load, read_shape_file, read_shapes_file, Loaded, Placement,
};
pub use missing::{load_dataset, MissingPolicy, MissingReport};
pub use model::{
    pose_rows, read_poses, Classifier, Decoded, Encoded, Model, ShapeSource, Shapes, POSE_COLUMNS,
};
pub use nested::{
    nested_evaluate, reconstruction_error, FitFn, FoldContext, FoldResult, FoldScore, MeanSe,
    NestedConfig, NestedReport, ReconError,
};
pub use output::prepare_out_dir;
pub use plan::{plan_config, run_plan, KChoice, KRaised, PlanJob, AUTO_K_FLOOR};
pub use semantic::{run_semantic, semantic_loaded, SemanticJob};
pub use servo::{
    bar_config_of, bench_table, run_servo, run_servo_bench, servo_bench, sim_sample, BenchOptions,
    BenchReport, FeedbackKind, RigKind, ServoBenchJob, ServoJob, ServoReport, SimSample,
    WaypointMode, SPAN_MARGIN,
};
pub use simulate::{
    dirs as dataset_dirs, run as run_simulate, sheet_config, BarPreset, SimSet, SimulateConfig,
    SimulateOptions, DEV_ROLE, SEALED_ROLE,
};
pub use trace::{run_trace, TraceJob};
pub use train::{build_config, fine_tune_config, run as run_train, FineTune, TrainJob};
pub use transfer::{
    draw_transfer, run_transfer, transfer_curve, TransferConfig, TransferJob, TransferPoint,
    TransferReport,
};

/// Everything a job returns that comes from the lower crates, so that users of
/// the application API need no other dependency.
pub use lasesom_core::{Mat, Shape, ShapeKind};
pub use lasesom_features::Pose;
pub use lasesom_models::{
    Engine, FeatureKind, LatentSize, ModelKind, PoseMode, ScaleMode, TrainConfig, TrainReport,
};
pub use lasesom_planning::{
    EdgeKind, PlanConfig, PlanReport, Refine, SemanticTraversal, TraceReport,
};

pub use embed::{
    plan_input_pairs, plan_inputs, resolve_input, trace_shapes, train_with_callback, PlanInput,
    Planned, ResolvedInput,
};

use std::path::PathBuf;

/// Sets up the process-wide rayon pool with the calling (main) thread as
/// worker 0, and returns the number of threads.
///
/// burn-ndarray sends every matmul through rayon. Called from a thread
/// outside the pool, each of those calls is injected into the pool and the
/// caller blocks on a latch until a sleeping worker wakes up: with the marker
/// AE's small tensors that round trip cost more than the arithmetic (perf:
/// most of an epoch in futex wake-ups and `sched_yield`). With the main
/// thread inside the pool, calls that do not split run inline and only real
/// parallel work is handed to the other workers.
///
/// `threads`: `None` or `Some(0)` = rayon's default (`RAYON_NUM_THREADS`, else
/// one per core). Call once, before anything else uses rayon; a second call
/// (or a pool set up earlier) leaves the existing pool in place.
pub fn init_thread_pool(threads: Option<usize>) -> usize {
    let _ = rayon::ThreadPoolBuilder::new()
        .num_threads(threads.unwrap_or(0))
        .use_current_thread()
        .build_global();
    rayon::current_num_threads()
}

/// Where the bundled data sets live: `$LASESOM_DATASETS`, else `./datasets` when it
/// holds `bar/`, else the `datasets/` folder of the source tree this binary was
/// built from.
pub fn data_dir_default() -> PathBuf {
    if let Some(p) = std::env::var_os("LASESOM_DATASETS") {
        return PathBuf::from(p);
    }
    let local = PathBuf::from("datasets");
    if local.join("bar").is_dir() {
        return local;
    }
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../datasets"))
}
