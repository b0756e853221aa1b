//! `lasesom-plan`: latent shape planning, semantic analysis, deformation traces
//! and classification on a trained `lasesom-train` checkpoint.
//!
//! Thin binary: parse, validate into a typed config, call the library.

use anyhow::Result;
use clap::{Args, Parser, Subcommand, ValueEnum};
use lasesom_cli::plan::{self, ClassifyJob, PlanJob, SemanticJob, TraceJob};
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
}

#[derive(Args, Debug)]
struct Common {
    /// Checkpoint folder written by lasesom-train.
    #[arg(long)]
    model: PathBuf,
    /// Data-set folder (default: the bundled bar set for marker models, sheet set for cloud models).
    #[arg(long)]
    data: Option<PathBuf>,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Seed of every random choice.
    #[arg(long, default_value_t = 0)]
    seed: u64,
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

#[derive(Subcommand, Debug)]
enum Command {
    /// Algorithm 3: shortest path on the kNN graph, linear interpolation, geodesic
    /// (from the line and from the graph path), each measured for length and feasibility.
    Plan {
        #[command(flatten)]
        common: Common,
        /// Start: data-set index, or a shape file (.npy markers/cloud, .ply cloud).
        #[arg(long)]
        from: String,
        /// Target: data-set index, or a shape file.
        #[arg(long)]
        to: String,
        /// Segments N of the interpolated paths.
        #[arg(long, default_value_t = 20)]
        steps: usize,
        /// k of the kNN graph and classifier.
        #[arg(long, default_value_t = 12)]
        k: usize,
        /// Edge costs of the kNN graph.
        #[arg(long, value_enum, default_value = "euclidean")]
        edge: Edge,
        /// When to run the geodesic optimiser.
        #[arg(long, value_enum, default_value = "auto")]
        refine: RefineArg,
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
    },
}

fn data_of(c: &Common) -> Result<PathBuf> {
    match &c.data {
        Some(d) => Ok(d.clone()),
        None => plan::default_data_for(&c.model),
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Plan {
            common,
            from,
            to,
            steps,
            k,
            edge,
            refine,
        } => {
            let edge = match edge {
                Edge::Euclidean => EdgeKind::Euclidean,
                Edge::Riemannian => EdgeKind::Riemannian,
            };
            let refine = match refine {
                RefineArg::Auto => Refine::Auto,
                RefineArg::Always => Refine::Always,
                RefineArg::Never => Refine::Never,
            };
            let config = plan::plan_config(steps, k, edge, refine, common.seed)?;
            let job = PlanJob {
                data: data_of(&common)?,
                model: common.model,
                from,
                to,
                out: common.out,
                config,
            };
            let r = plan::run_plan(&job)?;
            for m in &r.methods {
                println!("{:<15} manifold length {:.4} m  energy {:.4e}  max step {:.4} m  classes visited {:?}", m.method, m.manifold_length, m.energy, m.max_step, m.classes_visited);
            }
            println!("wrote {}", job.out.join("plan.json").display());
            Ok(())
        }
        Command::Semantic {
            common,
            from,
            delta,
            steps,
        } => {
            let job = SemanticJob {
                data: data_of(&common)?,
                model: common.model,
                from,
                delta,
                steps,
                out: common.out,
                seed: common.seed,
            };
            let t = plan::run_semantic(&job)?;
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
        Command::Trace { common, k } => {
            let job = TraceJob {
                data: data_of(&common)?,
                model: common.model,
                k,
                out: common.out,
            };
            let r = plan::run_trace(&job)?;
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
        Command::Classify {
            common,
            folds,
            k_values,
        } => {
            let job = ClassifyJob {
                data: data_of(&common)?,
                model: common.model,
                folds,
                k_values: plan::parse_k_values(&k_values)?,
                seed: common.seed,
                out: common.out,
            };
            let r = plan::run_classify(&job)?;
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
            Ok(())
        }
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    lasesom_cli::init_thread_pool(cli.threads);
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
