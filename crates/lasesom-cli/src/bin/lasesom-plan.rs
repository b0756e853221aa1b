//! `lasesom-plan`: latent shape planning, semantic analysis, deformation traces
//! and classification on a trained `lasesom-train` checkpoint.
//!
//! Thin binary: parse, validate into a typed config, call the library.

use anyhow::Result;
use clap::{Args, Parser, Subcommand, ValueEnum};
use lasesom::{
    BatchJob, ClassifyJob, DecodeJob, EncodeJob, InputOptions, KChoice, MissingPolicy, PlanJob,
    PredictJob, SemanticJob, ShapeSource, TraceJob,
};
use lasesom_planning::{EdgeKind, Refine};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser, Debug)]
#[command(
    name = "lasesom-plan",
    version,
    about = "Plan deformations along geodesics of a learned latent shape space; semantic analysis; traces; classification"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
    /// Worker threads (default: RAYON_NUM_THREADS, else one per core).
    #[arg(long, global = true)]
    threads: Option<usize>,
    /// Decoder engine of the autoencoders: native (closed form, faster) or burn
    /// (burn autodiff on the trained module, f64). PCA is affine under either.
    #[arg(long, global = true, default_value = "native", value_parser = lasesom_cli::parse_engine)]
    engine: lasesom_models::Engine,
}

fn parse_k(s: &str) -> Result<KChoice, String> {
    s.parse().map_err(|e: lasesom::Error| e.to_string())
}

/// How `plan` and `batch` build and refine their paths.
#[derive(Args, Debug)]
struct PathOpts {
    /// Segments N of the interpolated paths.
    #[arg(long, default_value_t = 20)]
    steps: usize,
    /// k of the kNN graph and classifier: a number, or auto (12, raised to the
    /// smallest k that connects start and target when 12 does not; recorded in
    /// plan.json / batch.json).
    #[arg(long, default_value = "auto", value_parser = parse_k)]
    k: KChoice,
    /// Edge costs of the kNN graph.
    #[arg(long, value_enum, default_value = "euclidean")]
    edge: Edge,
    /// When to run the geodesic optimiser.
    #[arg(long, value_enum, default_value = "auto")]
    refine: RefineArg,
}

impl PathOpts {
    /// The planner configuration of these options.
    fn config(&self, seed: u64) -> Result<lasesom_planning::PlanConfig> {
        lasesom::plan_config(
            self.steps,
            self.k.start(),
            edge_kind(self.edge),
            refine_kind(self.refine),
            seed,
        )
        .map_err(Into::into)
    }
}

#[derive(Args, Debug)]
struct Common {
    /// Checkpoint folder written by lasesom-train.
    #[arg(long)]
    model: PathBuf,
    /// Data-set folder (default: the bundled bar set for marker models, sheet set for cloud models).
    #[arg(long)]
    data: Option<PathBuf>,
    /// Output folder (default: runs/plan, runs/semantic, runs/trace or runs/classify).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Seed of every random choice.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Missing markers (NaN) in the data set, the trajectory and shape files:
    /// refuse (error), remove the shapes that have any (drop; a shape file is
    /// refused), or reconstruct them by a least-squares Fourier fit (fill).
    #[arg(long, value_enum, default_value = "error")]
    missing: MissingPolicy,
}

impl Common {
    fn inputs(&self) -> InputOptions {
        InputOptions {
            missing: self.missing,
        }
    }
}

/// The model and output folder of encode, decode and predict.
#[derive(Args, Debug)]
struct ModelArgs {
    /// Checkpoint folder written by lasesom-train.
    #[arg(long)]
    model: PathBuf,
    /// Output folder (default: runs/encode, runs/decode or runs/predict).
    #[arg(long)]
    out: Option<PathBuf>,
}

impl ModelArgs {
    fn out(&self, command: &str) -> PathBuf {
        self.out
            .clone()
            .unwrap_or_else(|| PathBuf::from("runs").join(command))
    }
}

/// The shapes of encode and predict.
#[derive(Args, Debug)]
#[group(required = true, multiple = false)]
struct ShapesArgs {
    /// Data-set folder.
    #[arg(long)]
    data: Option<PathBuf>,
    /// Shape file: .npy (q, 3) or (p, q, 3) markers/clouds, or one .ply/.pcd cloud.
    #[arg(long)]
    shapes: Option<PathBuf>,
    /// Missing markers (NaN): refuse (error), remove the shapes that have any
    /// (drop; not for a shape file), or reconstruct them (fill).
    #[arg(long, value_enum, default_value = "error")]
    missing: MissingPolicy,
}

impl ShapesArgs {
    fn source(&self) -> ShapeSource {
        match (&self.data, &self.shapes) {
            (Some(d), _) => ShapeSource::Data(d.clone()),
            (None, Some(f)) => ShapeSource::File(f.clone()),
            (None, None) => unreachable!("clap requires --data or --shapes"),
        }
    }
}

#[derive(Clone, Copy, Debug, ValueEnum)]
enum Edge {
    /// Euclidean latent distance.
    Euclidean,
    /// Manifold length of the straight latent segment (decoded).
    Riemannian,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
enum RefineArg {
    /// Refine with the geodesic optimiser unless the decoder is affine (PCA).
    Auto,
    /// Always refine.
    Always,
    /// Never refine.
    Never,
}

/// `lasesom-plan servo` and `servo-bench` options shared by both.
#[derive(Args, Debug)]
struct ServoOpts {
    /// Checkpoint folder written by lasesom-train.
    #[arg(long)]
    model: PathBuf,
    /// The data set the model was trained on (default: the bundled bar set).
    #[arg(long)]
    data: Option<PathBuf>,
    /// Waypoints: the geodesic plan, the linear latent path, or the target alone.
    #[arg(long, value_enum, default_value = "geodesic")]
    waypoints: lasesom::WaypointMode,
    /// Feedback feature: the decoded shape of the observed code, or the markers.
    #[arg(long, value_enum, default_value = "decoded")]
    feedback: lasesom::FeedbackKind,
    /// Largest number of observations answered.
    #[arg(long, default_value_t = 300)]
    max_steps: usize,
    /// Done within this point RMS of the target (mm).
    #[arg(long, default_value_t = 5.0)]
    tol_mm: f64,
    /// Largest translation per gripper per step (mm).
    #[arg(long, default_value_t = 8.0)]
    max_step_mm: f64,
    /// Largest rotation per gripper per step (degrees).
    #[arg(long, default_value_t = 4.0)]
    max_step_deg: f64,
    /// Lost (NaN) markers: stop (error), keep the grippers still until they
    /// are back (hold), or reconstruct them (fill).
    #[arg(long, default_value = "error", value_parser = parse_missing)]
    missing: lasesom_control::Missing,
    /// Marker noise of the simulated rig (mm, per coordinate).
    #[arg(long, default_value_t = 1.5)]
    noise_mm: f64,
    /// Segments of the planned path.
    #[arg(long, default_value_t = 10)]
    plan_steps: usize,
    /// Seed of every random choice.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// JSON object of further servo settings (fields of
    /// lasesom_control::ServoConfig, e.g. {"explore_mm": 4, "gain": 0.5});
    /// its fields override the flags above.
    #[arg(long)]
    servo_config: Option<PathBuf>,
}

/// `base` with the fields of the JSON object in `path` put over it.
fn overlay(
    base: lasesom_control::ServoConfig,
    path: &std::path::Path,
) -> Result<lasesom_control::ServoConfig> {
    use anyhow::Context as _;
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("--servo-config {}", path.display()))?;
    let over: serde_json::Value = serde_json::from_str(&text)
        .with_context(|| format!("--servo-config {}: not JSON", path.display()))?;
    let serde_json::Value::Object(over) = over else {
        anyhow::bail!("--servo-config {}: not a JSON object", path.display());
    };
    let mut v = serde_json::to_value(base)?;
    for (k, x) in over {
        v[k] = x;
    }
    serde_json::from_value(v).with_context(|| format!("--servo-config {}", path.display()))
}

fn parse_missing(s: &str) -> Result<lasesom_control::Missing, String> {
    s.parse()
}

impl ServoOpts {
    fn servo_config(&self) -> Result<lasesom_control::ServoConfig> {
        let d = lasesom_control::ServoConfig::default();
        let c = lasesom_control::ServoConfig {
            max_steps: self.max_steps,
            tol_mm: self.tol_mm,
            max_step_mm: self.max_step_mm,
            max_step_deg: self.max_step_deg,
            missing: self.missing,
            // exploratory moves as large as the step caps allow
            explore_mm: self.max_step_mm.min(d.explore_mm),
            explore_deg: self.max_step_deg.min(d.explore_deg),
            ..d
        };
        let c = match &self.servo_config {
            Some(p) => overlay(c, p)?,
            None => c,
        };
        c.validate()?;
        if !(self.noise_mm >= 0.0 && self.noise_mm.is_finite()) {
            anyhow::bail!(
                "--noise-mm must be a non-negative number, got {}",
                self.noise_mm
            );
        }
        Ok(c)
    }
    fn data(&self) -> Result<PathBuf> {
        match &self.data {
            Some(d) => Ok(d.clone()),
            None => Ok(lasesom::default_data_for(&self.model)?),
        }
    }
    fn inputs(&self) -> InputOptions {
        InputOptions {
            missing: match self.missing {
                lasesom_control::Missing::Fill => MissingPolicy::Fill,
                _ => MissingPolicy::Error,
            },
        }
    }
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Algorithm 3: shortest path on the kNN graph, linear interpolation, geodesic
    /// (from the line and from the graph path), each measured for length and feasibility.
    Plan {
        #[command(flatten)]
        common: Common,
        /// Start: data-set index, or a shape file (.npy markers/cloud, .ply or .pcd cloud).
        #[arg(long)]
        from: String,
        /// Target: data-set index, or a shape file.
        #[arg(long)]
        to: String,
        #[command(flatten)]
        paths: PathOpts,
    },
    /// Plan many start/target pairs in one process: geodesics solved in lock-step
    /// batches; one folder per planned pair plus batch.json (per-pair lengths,
    /// energies, drift, termination reasons or failure reason; summary of how often
    /// the geodesic beat the line and the graph path).
    ///
    /// A pair that fails (index out of range, unreadable or out-of-range shape,
    /// disconnected graph, optimiser error) is recorded with its reason in
    /// batch.json and the others go on. Exit code 0 only if every pair planned;
    /// 1 if any pair failed (or the model, data set, pairs file or output folder
    /// is unusable: then nothing is written).
    #[command(verbatim_doc_comment)]
    Batch {
        #[command(flatten)]
        common: Common,
        /// CSV with a header `from,to` and one pair per row; each value is a data-set
        /// index or a shape file (.npy/.ply/.pcd; relative paths are resolved against
        /// the CSV's folder). Blank lines and lines starting with # are skipped.
        #[arg(long)]
        pairs: PathBuf,
        #[command(flatten)]
        paths: PathOpts,
    },
    /// Algorithm 2: traverse each latent dimension from a shape, decode, draw (Fig. 6).
    Semantic {
        #[command(flatten)]
        common: Common,
        /// Start shape: data-set index or shape file (default: the sample nearest the mean code).
        #[arg(long)]
        from: Option<String>,
        /// Step δ in latent units (default: T steps span 2 standard deviations).
        #[arg(long)]
        delta: Option<f64>,
        /// Steps T per direction.
        #[arg(long, default_value_t = 10)]
        steps: usize,
    },
    /// Semantic deformation trace of the data set's recorded trajectory (Fig. 11a).
    Trace {
        #[command(flatten)]
        common: Common,
        /// k of the kNN classifier.
        #[arg(long, default_value_t = 12)]
        k: usize,
    },
    /// Encode shapes: writes codes.npy (p × k), poses.npy (p × 8: translation,
    /// quaternion w x y z, scale of the split-off pose) and encode.json (counts,
    /// far-off codes, what the missing-marker policy did).
    Encode {
        #[command(flatten)]
        model: ModelArgs,
        #[command(flatten)]
        shapes: ShapesArgs,
    },
    /// Decode codes: writes shapes.npy (p, q, 3) in the model frame, or in the
    /// world frame with --poses; codes far from the training codes are decoded
    /// with a warning.
    Decode {
        #[command(flatten)]
        model: ModelArgs,
        /// codes.npy: (p, k), or (k,) for one code.
        #[arg(long)]
        codes: PathBuf,
        /// poses.npy as encode writes it (p × 8), one per code.
        #[arg(long)]
        poses: Option<PathBuf>,
    },
    /// Classify shapes by a kNN on the training codes: writes predictions.npy,
    /// votes.npy (vote share per class), nearest_distance.npy and predict.json;
    /// with labels (a data set's labels.npy) also the accuracy and confusion.png.
    Predict {
        #[command(flatten)]
        model: ModelArgs,
        #[command(flatten)]
        shapes: ShapesArgs,
        /// Neighbours that vote.
        #[arg(long, default_value_t = 12)]
        k: usize,
        /// Labelled training data (default: the bundled set of the model's shape kind).
        #[arg(long)]
        train_data: Option<PathBuf>,
    },
    /// kNN cross-validation over k, feature space vs latent space (Fig. 7d).
    Classify {
        #[command(flatten)]
        common: Common,
        /// Folds.
        #[arg(long, default_value_t = 5)]
        folds: usize,
        /// k values: a range `1..30` or a list `1,5,12`.
        #[arg(long, default_value = "1..30")]
        k_values: String,
        /// Also run the nested grouped evaluation: refit the model's training
        /// configuration on each outer fold's training chains, choose k by an
        /// inner grouped CV, classify the held-out chains (writes nested.json).
        #[arg(long)]
        nested: bool,
        /// Epochs of each fold's training under --nested (default: the model's own).
        #[arg(long, requires = "nested")]
        nested_epochs: Option<usize>,
        /// Inner folds that choose k under --nested.
        #[arg(long, default_value_t = 4, requires = "nested")]
        inner_folds: usize,
    },
    /// Writes REPORT.html, one self-contained page to explore the latent space in a
    /// browser (no server, no network): the map coloured by class (hover: the decoded
    /// shape), plans between class representatives, the semantic traversals, a
    /// player for the trajectory.
    Explore(ExploreArgs),
    /// Shape servoing: drive the bar's two grippers until it has the target
    /// shape, on our simulated rod (--rig sim, from the gripper state of the
    /// sample --from) or on an external rig speaking JSON Lines on
    /// stdin/stdout (--rig stdio; see the README's "Shape servoing"). Writes
    /// servo.json, the arrays and figures. Exit 0 when done, 3 when the servo
    /// stopped without reaching the target, 1 for bad inputs.
    Servo {
        #[command(flatten)]
        opts: ServoOpts,
        /// Target: data-set index or shape file (.npy markers).
        #[arg(long)]
        to: String,
        /// Start (--rig sim): data-set index.
        #[arg(long)]
        from: Option<String>,
        /// The rig.
        #[arg(long, value_enum, default_value = "sim")]
        rig: lasesom::RigKind,
        /// Output folder.
        #[arg(long, default_value = "runs/servo")]
        out: PathBuf,
    },
    /// The closed-loop benchmark on the data set's simulated physics: seeded
    /// start/target pairs per tier, each servoed under every waypoint mode;
    /// writes bench.json and bench.md.
    ServoBench {
        #[command(flatten)]
        opts: ServoOpts,
        /// Pairs per tier.
        #[arg(long, default_value_t = 30)]
        pairs: usize,
        /// Waypoint modes to compare (comma-separated).
        #[arg(
            long,
            default_value = "none,linear,geodesic",
            value_delimiter = ',',
            value_enum
        )]
        modes: Vec<lasesom::WaypointMode>,
        /// Output folder.
        #[arg(long, default_value = "runs/servo-bench")]
        out: PathBuf,
    },
}

#[derive(Args, Debug)]
struct ExploreArgs {
    /// Checkpoint folder written by lasesom-train.
    #[arg(long)]
    model: PathBuf,
    /// Data-set folder (default: the bundled bar set for marker models, sheet set for cloud models).
    #[arg(long)]
    data: Option<PathBuf>,
    /// The page to write.
    #[arg(long, default_value = "runs/explore/REPORT.html")]
    out: PathBuf,
    /// Most points on the map (clouds: at most 400).
    #[arg(long, default_value_t = 2500)]
    max_points: usize,
    /// Most planned pairs of class representatives.
    #[arg(long, default_value_t = 15)]
    pairs: usize,
    /// Seed of every random choice.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Missing markers: error, drop or fill (as for the other commands).
    #[arg(long, value_enum, default_value = "error")]
    missing: MissingPolicy,
}

fn data_of(c: &Common) -> Result<PathBuf> {
    match &c.data {
        Some(d) => Ok(d.clone()),
        None => Ok(lasesom::default_data_for(&c.model)?),
    }
}

fn edge_kind(e: Edge) -> EdgeKind {
    match e {
        Edge::Euclidean => EdgeKind::Euclidean,
        Edge::Riemannian => EdgeKind::Riemannian,
    }
}

fn refine_kind(r: RefineArg) -> Refine {
    match r {
        RefineArg::Auto => Refine::Auto,
        RefineArg::Always => Refine::Always,
        RefineArg::Never => Refine::Never,
    }
}

/// `--out`, or `runs/<command>`.
fn out_of(c: &Common, command: &str) -> PathBuf {
    c.out
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs").join(command))
}

/// Prints a confusion matrix as a table (rows: true class, columns: predicted).
fn print_confusion(classes: &[String], m: &[Vec<u64>]) {
    let w = classes.iter().map(String::len).max().unwrap_or(5).max(5);
    print!("{:>w$} |", "true\\pred");
    for c in 0..classes.len() {
        print!(" {c:>6}");
    }
    println!();
    for (name, row) in classes.iter().zip(m) {
        print!("{name:>w$} |");
        for v in row {
            print!(" {v:>6}");
        }
        println!();
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Servo {
            opts,
            to,
            from,
            rig,
            out,
        } => servo(opts, to, from, rig, out),
        Command::ServoBench {
            opts,
            pairs,
            modes,
            out,
        } => servo_bench(opts, pairs, modes, out),
        Command::Batch {
            common,
            pairs,
            paths,
        } => batch(common, pairs, paths),
        Command::Plan {
            common,
            from,
            to,
            paths,
        } => plan(common, from, to, paths),
        Command::Semantic {
            common,
            from,
            delta,
            steps,
        } => semantic(common, from, delta, steps),
        Command::Trace { common, k } => trace(common, k),
        Command::Encode { model, shapes } => encode(model, shapes),
        Command::Decode {
            model,
            codes,
            poses,
        } => decode(model, codes, poses),
        Command::Predict {
            model,
            shapes,
            k,
            train_data,
        } => predict(model, shapes, k, train_data),
        Command::Explore(a) => explore(a),
        Command::Classify {
            common,
            folds,
            k_values,
            nested,
            nested_epochs,
            inner_folds,
        } => classify(
            common,
            folds,
            k_values,
            nested.then_some((nested_epochs, inner_folds)),
        ),
    }
}

/// `lasesom-plan batch`.
fn batch(common: Common, pairs: PathBuf, paths: PathOpts) -> Result<()> {
    let config = paths.config(common.seed)?;
    let job = BatchJob {
        data: data_of(&common)?,
        inputs: common.inputs(),
        model: common.model.clone(),
        pairs,
        out: out_of(&common, "batch"),
        config,
        auto_k: paths.k == KChoice::Auto,
    };
    let r = lasesom::run_batch(&job)?;
    let s = &r.summary;
    println!(
        "planned {} of {} pairs in {:.2} s ({:.1} pairs/s); geodesic shorter than the line in {}, than the graph path in {}",
        s.planned,
        s.pairs,
        r.plan_seconds,
        s.planned as f64 / r.plan_seconds.max(1e-12),
        s.geodesic_shorter_than_linear,
        s.geodesic_shorter_than_graph
    );
    println!("wrote {}", job.out.join("batch.json").display());
    if s.failed > 0 {
        let first = r
            .pairs
            .iter()
            .find(|p| p.status == "failed")
            .and_then(|p| p.reason.clone().map(|why| (p.line, why)));
        let (line, why) = first.unwrap_or_default();
        anyhow::bail!(
            "{} of {} pairs failed (see {}); first, line {line} of {}: {why}",
            s.failed,
            s.pairs,
            job.out.join("batch.json").display(),
            job.pairs.display()
        );
    }
    Ok(())
}

/// `lasesom-plan plan`.
fn plan(common: Common, from: String, to: String, paths: PathOpts) -> Result<()> {
    let job = PlanJob {
        data: data_of(&common)?,
        model: common.model.clone(),
        from,
        to,
        out: out_of(&common, "plan"),
        config: paths.config(common.seed)?,
        auto_k: paths.k == KChoice::Auto,
        inputs: common.inputs(),
    };
    let r = lasesom::run_plan(&job)?;
    for m in &r.methods {
        println!(
            "{:<15} manifold length {:.4} m  energy {:.4e}  max step {:.4} m  classes visited {:?}",
            m.method, m.manifold_length, m.energy, m.max_step, m.classes_visited
        );
    }
    println!("wrote {}", job.out.join("plan.json").display());
    Ok(())
}

/// `lasesom-plan semantic`.
fn semantic(common: Common, from: Option<String>, delta: Option<f64>, steps: usize) -> Result<()> {
    let job = SemanticJob {
        inputs: common.inputs(),
        data: data_of(&common)?,
        model: common.model.clone(),
        from,
        delta,
        steps,
        out: out_of(&common, "semantic"),
        seed: common.seed,
    };
    let t = lasesom::run_semantic(&job)?;
    println!(
        "traversed {} dimensions (δ = {:.4}, T = {}, refined: {}) -> {}",
        t.dims.len(),
        t.delta,
        t.steps,
        t.refined,
        job.out.display()
    );
    Ok(())
}

/// `lasesom-plan trace`.
fn trace(common: Common, k: usize) -> Result<()> {
    let job = TraceJob {
        inputs: common.inputs(),
        data: data_of(&common)?,
        model: common.model.clone(),
        k,
        out: out_of(&common, "trace"),
    };
    let r = lasesom::run_trace(&job)?;
    match &r.agreement {
        Some(a) => println!(
            "{} frames, {} segments, agreement with the trajectory labels {:.1} %",
            r.classes.len(),
            r.segments.len(),
            100.0 * a.accuracy
        ),
        None => println!("{} frames, {} segments", r.classes.len(), r.segments.len()),
    }
    Ok(())
}

/// `lasesom-plan encode`.
fn encode(model: ModelArgs, shapes: ShapesArgs) -> Result<()> {
    let job = EncodeJob {
        model: model.model.clone(),
        source: shapes.source(),
        missing: shapes.missing,
        out: model.out("encode"),
    };
    let r = lasesom::run_encode(&job)?;
    println!(
        "encoded {} shapes to {}-d codes ({} far from the training codes) -> {}",
        r.shapes,
        r.latent_dim,
        r.far_off_code.len(),
        job.out.display()
    );
    Ok(())
}

/// `lasesom-plan decode`.
fn decode(model: ModelArgs, codes: PathBuf, poses: Option<PathBuf>) -> Result<()> {
    let job = DecodeJob {
        model: model.model.clone(),
        codes,
        poses,
        out: model.out("decode"),
    };
    let r = lasesom::run_decode(&job)?;
    println!(
        "decoded {} codes to shapes of {} points ({} frame) -> {}",
        r.shapes,
        r.points,
        r.frame,
        job.out.display()
    );
    Ok(())
}

/// `lasesom-plan predict`.
fn predict(
    model: ModelArgs,
    shapes: ShapesArgs,
    k: usize,
    train_data: Option<PathBuf>,
) -> Result<()> {
    let train_data = match train_data {
        Some(d) => d,
        None => lasesom::default_train_data(&model.model)?,
    };
    let job = PredictJob {
        model: model.model.clone(),
        source: shapes.source(),
        train_data,
        k,
        missing: shapes.missing,
        out: model.out("predict"),
    };
    let r = lasesom::run_predict(&job)?;
    println!(
        "predicted {} shapes (k = {}, training data {})",
        r.shapes, r.k, r.train_data
    );
    if let Some(a) = &r.labelled {
        println!("accuracy against the labels {:.4}", a.accuracy);
        print_confusion(&r.classes, &a.confusion);
    }
    println!("wrote {}", job.out.join("predict.json").display());
    Ok(())
}

/// `lasesom-plan classify`.
/// `nested`: `Some((epochs, inner folds))` under `--nested`.
fn classify(
    common: Common,
    folds: usize,
    k_values: String,
    nested: Option<(Option<usize>, usize)>,
) -> Result<()> {
    let job = ClassifyJob {
        inputs: common.inputs(),
        data: data_of(&common)?,
        model: common.model.clone(),
        folds,
        k_values: lasesom::parse_k_values(&k_values)?,
        seed: common.seed,
        out: out_of(&common, "classify"),
    };
    let r = lasesom::run_classify(&job)?;
    for (name, c) in [
        ("stratified folds", Some(&r.ungrouped)),
        ("group folds", r.grouped.as_ref()),
    ] {
        if let Some(c) = c {
            println!(
                "{name}: feature space best k {} accuracy {:.4}; latent space best k {} accuracy {:.4}",
                c.feature.best_k, c.feature.best_accuracy, c.latent.best_k, c.latent.best_accuracy
            );
        }
    }
    if let Some((epochs, inner)) = nested {
        let n = lasesom::run_classify_nested(&job, epochs, inner)?;
        println!(
            "nested ({}): latent {:.4} ± {:.4}, feature space {:.4} ± {:.4}; k per fold {:?}; held-out RMS {:.2} mm",
            n.protocol,
            n.latent.mean,
            n.latent.se,
            n.feature.mean,
            n.feature.se,
            n.chosen_k(),
            1e3 * n.held_out.rms_m
        );
    }
    Ok(())
}

/// `lasesom-plan explore`.
fn explore(a: ExploreArgs) -> Result<()> {
    let data = match &a.data {
        Some(d) => d.clone(),
        None => lasesom::default_data_for(&a.model)?,
    };
    let job = lasesom::ExploreJob {
        max_points: a.max_points,
        pairs: a.pairs,
        seed: a.seed,
        ..lasesom::ExploreJob::new(a.model, data, a.out)
    };
    let e = lasesom::run_explore(&job, &InputOptions { missing: a.missing })?;
    println!(
        "wrote {} ({:.2} MB): {} points, {} plans, {} traversals, {} trajectory frames",
        e.path.display(),
        e.bytes as f64 / 1e6,
        e.points,
        e.plans,
        e.semantic_dims,
        e.trace_frames
    );
    Ok(())
}

/// `lasesom-plan servo`: exit 0 when done; when the servo stopped without
/// reaching the target, its outputs are written, the reason logged, and the
/// process exits 3.
fn servo(
    opts: ServoOpts,
    to: String,
    from: Option<String>,
    rig: lasesom::RigKind,
    out: PathBuf,
) -> Result<()> {
    let job = lasesom::ServoJob {
        model: opts.model.clone(),
        data: opts.data()?,
        inputs: opts.inputs(),
        from,
        to,
        rig,
        waypoints: opts.waypoints,
        feedback: opts.feedback,
        servo: opts.servo_config()?,
        sim_noise: 1e-3 * opts.noise_mm,
        plan_steps: opts.plan_steps,
        seed: opts.seed,
        out,
    };
    let r = lasesom::run_servo(&job)?;
    if let Some(e) = r.clean_error_mm {
        eprintln!("noise-free marker RMS to the target: {e:.2} mm");
    }
    eprintln!("wrote {}", r.out.join("servo.json").display());
    if r.outcome.status != lasesom_control::Status::Done {
        eprintln!(
            "servo: stopped without reaching the target: {}",
            r.outcome.reason
        );
        use std::io::Write;
        let _ = std::io::stdout().flush();
        std::process::exit(3);
    }
    Ok(())
}

/// `lasesom-plan servo-bench`.
fn servo_bench(
    opts: ServoOpts,
    pairs: usize,
    modes: Vec<lasesom::WaypointMode>,
    out: PathBuf,
) -> Result<()> {
    let job = lasesom::ServoBenchJob {
        model: opts.model.clone(),
        data: opts.data()?,
        inputs: opts.inputs(),
        bench: lasesom::BenchOptions {
            pairs_per_tier: pairs,
            modes,
            feedback: opts.feedback,
            servo: opts.servo_config()?,
            noise: 1e-3 * opts.noise_mm,
            plan_steps: opts.plan_steps,
            seed: opts.seed,
            ..lasesom::BenchOptions::default()
        },
        out,
    };
    let r = lasesom::run_servo_bench(&job)?;
    print!("{}", lasesom::bench_table(&r));
    println!(
        "wrote {} ({:.1} s)",
        job.out.join("bench.json").display(),
        r.wall_s
    );
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let (threads, engine) = (cli.threads, cli.engine);
    lasesom_cli::main_with(cli, threads, engine, run)
}
