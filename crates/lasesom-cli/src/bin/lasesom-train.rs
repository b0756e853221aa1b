//! `lasesom-train`: fit latent models, simulate data sets, run the demo.
//!
//! Thin binary: parse, validate into a typed config, call the library.

use anyhow::Result;
use clap::{Parser, Subcommand};
use lasesom::{data_dir_default, DemoConfig, SimSet, SimulateConfig, SimulateOptions, TrainJob};
use lasesom_models::{FeatureKind, LatentSize, ModelKind, PoseMode};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

#[derive(Parser, Debug)]
#[command(
    name = "lasesom-train",
    version,
    about = "Train LaSeSOM latent models (PCA, marker AE, PointNet AE); simulate data sets; run the demo"
)]
#[command(args_conflicts_with_subcommands = true)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    train: TrainArgs,
    /// Worker threads (default: RAYON_NUM_THREADS, else one per core).
    #[arg(long, global = true)]
    threads: Option<usize>,
    /// Decoder engine of the autoencoders: native (closed form, faster) or burn
    /// (burn autodiff on the trained module, f64). PCA is affine under either.
    #[arg(long, global = true, default_value = "native", value_parser = lasesom_cli::parse_engine)]
    engine: lasesom_models::Engine,
}

#[derive(clap::Args, Debug)]
struct TrainArgs {
    /// Data-set folder (default: the bundled foam-bar set for pca/marker-ae, the
    /// bundled foam-sheet set for pointnet-ae).
    #[arg(long)]
    data: Option<PathBuf>,
    /// Model to fit.
    #[arg(long, default_value = "pca", value_parser = parse_model)]
    model: ModelKind,
    /// Features of marker shapes.
    #[arg(long, default_value = "fourier", value_parser = parse_features)]
    features: FeatureKind,
    /// Fourier harmonics N (3·(N+1) coefficients with the forth-and-back scheme).
    #[arg(long, default_value_t = 3)]
    harmonics: usize,
    /// Latent size: K, or auto:F (PCA: fewest components explaining F of the variance).
    #[arg(long, value_parser = parse_latent)]
    latent: Option<LatentSize>,
    /// Epochs (autoencoders).
    #[arg(long)]
    epochs: Option<usize>,
    /// Mini-batch size (autoencoders).
    #[arg(long)]
    batch: Option<usize>,
    /// Adam learning rate (autoencoders).
    #[arg(long)]
    lr: Option<f64>,
    /// Fraction held out for validation.
    #[arg(long, default_value_t = 0.1)]
    val_fraction: f64,
    /// Seed of the split, shuffles and initialisation.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Continue training from this checkpoint folder.
    #[arg(long)]
    resume: Option<PathBuf>,
    /// Fine-tune the trained autoencoder in this folder on --data (transfer
    /// learning): its model, features, architecture, pose and input normaliser,
    /// its weights as the start; --epochs, --batch, --lr, --seed and
    /// --val-fraction set the fine-tuning run.
    #[arg(long, conflicts_with_all = ["resume", "config", "model", "features", "harmonics", "latent", "pose", "pose_up", "pose_scale"])]
    init: Option<PathBuf>,
    /// With --init: keep the encoder fixed and train the decoder only (the
    /// latent space stays the init model's).
    #[arg(long, requires = "init")]
    freeze_encoder: bool,
    /// Pose normalisation before the features: none, translation (centroid),
    /// rigid (centroid + Kabsch rotation onto the Procrustes mean; markers only) or
    /// ends (centroid + the frame of the end markers' chord and the vertical, see
    /// --pose-up; markers only). Default: ends for markers, translation for clouds
    /// (what measured best).
    #[arg(long, value_parser = parse_pose)]
    pose: Option<PoseMode>,
    /// The capture frame's vertical for --pose ends: x, y, z, -x, -y or -z
    /// (default z: gravity along -z; OptiTrack's default frame is y-up).
    #[arg(long, value_parser = parse_axis)]
    pose_up: Option<[f64; 3]>,
    /// Whether the pose also holds each shape's length: length (scale every shape
    /// about its centroid to the training shapes' mean polyline length, so bars of
    /// other lengths share the latent space; markers with a --pose other than
    /// none) or none. Default: length for markers with a pose, none otherwise.
    #[arg(long, value_parser = parse_scale)]
    pose_scale: Option<lasesom_models::ScaleMode>,
    /// Checkpoint folder to write.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Missing markers (NaN in shapes.npy): refuse the data (error), remove the
    /// shapes that have any (drop), or reconstruct them by a least-squares Fourier
    /// fit on the present markers (fill).
    #[arg(long, value_enum, default_value = "error")]
    missing: lasesom::MissingPolicy,
    /// Read model, features, architecture and hyper-parameters from this JSON file
    /// (a `TrainConfig`, e.g. models/configs/marker-ae.json, or the `train` entry of
    /// a model.json) instead of the flags; only --data, --out and --resume combine with it.
    #[arg(long, conflicts_with_all = ["model", "features", "harmonics", "latent", "epochs", "batch", "lr", "val_fraction", "seed"])]
    config: Option<PathBuf>,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Simulate the physically based data sets (foam bar + trajectories, foam sheet,
    /// the development bar set and the sealed bar check set).
    Simulate {
        /// Which data sets.
        #[arg(long, value_enum, default_value = "all")]
        set: SimSet,
        /// Parent folder; `bar/`, `sheet/`, `bar-dev/` and `bar-sealed/` are written inside.
        #[arg(long, default_value = "datasets")]
        out: PathBuf,
        /// Master seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Fraction of Table I's bar counts (1.0 = 8,248 shapes).
        #[arg(long, default_value_t = 1.0)]
        bar_scale: f64,
        /// Trajectory frames in total.
        #[arg(long, default_value_t = 1300)]
        traj_frames: usize,
        /// Sheet frames per class.
        #[arg(long, default_value_t = 40)]
        sheet_per_class: usize,
        /// Probability that a bar marker is lost in a frame (exported as NaN).
        #[arg(long, default_value_t = 0.0)]
        dropout: f64,
        /// Replace existing data-set folders.
        #[arg(long)]
        force: bool,
    },
    /// Run the whole LaSeSOM pipeline on the bundled data and write a report.
    Demo {
        /// Output folder.
        #[arg(long, default_value = "runs/demo")]
        out: PathBuf,
        /// Fewer samples and epochs (about 90 s on 2 cores once built).
        #[arg(long)]
        quick: bool,
        /// Seed of every random choice.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Folder holding the bundled `bar/` and `sheet/` data sets.
        #[arg(long)]
        datasets: Option<PathBuf>,
    },
    /// The transfer curve of a trained autoencoder on a new labelled data set
    /// with chains: fine-tuned (--init) against the same recipe from scratch, on
    /// shares of the chains, each point a nested group-fold evaluation.
    Transfer {
        /// The trained autoencoder (on another data set).
        #[arg(long)]
        init: PathBuf,
        /// The new data set (labels and groups.npy).
        #[arg(long)]
        data: PathBuf,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// Shares of each fold's training chains, comma-separated, in (0, 1].
        #[arg(long, value_delimiter = ',', default_value = "0.02,0.05,0.1,0.25,1")]
        fractions: Vec<f64>,
        /// Epochs of every training.
        #[arg(long, default_value_t = 300)]
        epochs: usize,
        /// Also fine-tune with the encoder frozen.
        #[arg(long)]
        frozen: bool,
        /// Outer group folds.
        #[arg(long, default_value_t = 5)]
        folds: usize,
        /// Seed of the folds and the chain draws.
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
}

fn parse_model(s: &str) -> Result<ModelKind, String> {
    s.parse()
        .map_err(|e: lasesom_models::ModelError| e.to_string())
}
fn parse_features(s: &str) -> Result<FeatureKind, String> {
    s.parse()
        .map_err(|e: lasesom_models::ModelError| e.to_string())
}
fn parse_pose(s: &str) -> Result<PoseMode, String> {
    s.parse()
        .map_err(|e: lasesom_features::FeatureError| e.to_string())
}
fn parse_scale(s: &str) -> Result<lasesom_models::ScaleMode, String> {
    s.parse()
        .map_err(|e: lasesom_features::FeatureError| e.to_string())
}
fn parse_axis(s: &str) -> Result<[f64; 3], String> {
    let (sign, axis) = match s.strip_prefix('-') {
        Some(a) => (-1.0, a),
        None => (1.0, s.strip_prefix('+').unwrap_or(s)),
    };
    let i = ["x", "y", "z"]
        .iter()
        .position(|&a| a == axis)
        .ok_or_else(|| format!("{s:?}: expected x, y, z, -x, -y or -z"))?;
    let mut v = [0.0; 3];
    v[i] = sign;
    Ok(v)
}
fn parse_latent(s: &str) -> Result<LatentSize, String> {
    s.parse()
        .map_err(|e: lasesom_models::ModelError| e.to_string())
}

fn stop_flag() -> Arc<AtomicBool> {
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    // A second Ctrl-C while saving is ignored: the checkpoint writes are atomic anyway.
    let _ = ctrlc::set_handler(move || {
        if !s.swap(true, Ordering::SeqCst) {
            eprintln!(
                "\ninterrupt: finishing the current batch and saving a resumable checkpoint…"
            );
        }
    });
    stop
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Some(Command::Simulate {
            set,
            out,
            seed,
            bar_scale,
            traj_frames,
            sheet_per_class,
            dropout,
            force,
        }) => lasesom::run_simulate(
            &SimulateConfig {
                set,
                out,
                seed,
                bar_scale,
                traj_frames,
                sheet_per_class,
                force,
            },
            &SimulateOptions { dropout },
        )
        .map_err(Into::into),
        Some(Command::Transfer {
            init,
            data,
            out,
            fractions,
            epochs,
            frozen,
            folds,
            seed,
        }) => {
            anyhow::ensure!(epochs >= 1, "--epochs must be at least 1, got 0");
            let job = lasesom::TransferJob {
                data,
                out,
                config: lasesom::TransferConfig {
                    init,
                    fractions,
                    epochs,
                    frozen,
                    nested: lasesom::NestedConfig {
                        folds,
                        seed,
                        ..lasesom::NestedConfig::default()
                    },
                },
            };
            let r = lasesom::run_transfer(&job)?;
            eprintln!("wrote {}", job.out.join("transfer.json").display());
            println!("{}", serde_json::to_string_pretty(&r.points)?);
            Ok(())
        }
        Some(Command::Demo {
            out,
            quick,
            seed,
            datasets,
        }) => {
            let datasets = datasets.unwrap_or_else(data_dir_default);
            lasesom::run_demo(&DemoConfig::new(out, datasets, quick, seed), stop_flag())
                .map_err(Into::into)
        }
        None => train(cli.train),
    }
}

/// `lasesom-train` without a subcommand: fit a model.
fn train(a: TrainArgs) -> Result<()> {
    let mut a = a;
    if let Some(init) = a.init.take() {
        let ft = lasesom::FineTune {
            epochs: a.epochs,
            batch: a.batch,
            lr: a.lr,
            seed: a.seed,
            val_fraction: a.val_fraction,
            freeze_encoder: a.freeze_encoder,
        };
        let cfg = lasesom::fine_tune_config(&init, &ft)?;
        a.model = cfg.model;
        return train_with(a, Some(cfg));
    }
    let file_config = match &a.config {
        Some(path) => {
            let mut c = lasesom_models::TrainConfig::from_file(path)?;
            c.resume = a.resume.take();
            a.model = c.model;
            Some(c)
        }
        None => None,
    };
    train_with(a, file_config)
}

/// Trains with `file_config` (from --config or --init) or the flags.
fn train_with(a: TrainArgs, file_config: Option<lasesom_models::TrainConfig>) -> Result<()> {
    let data = a.data.unwrap_or_else(|| {
        data_dir_default().join(if a.model == ModelKind::PointnetAe {
            "sheet"
        } else {
            "bar"
        })
    });
    let out = a
        .out
        .ok_or_else(|| anyhow::anyhow!("--out DIR is required (the checkpoint folder to write)"))?;
    let config = match file_config {
        Some(c) => c,
        None => lasesom::build_config(
            a.model,
            a.features,
            a.harmonics,
            a.latent,
            a.epochs,
            a.batch,
            a.lr,
            a.seed,
            a.val_fraction,
            a.resume,
        )?,
    };
    // --pose (and --pose-up, --pose-scale) also combine with --config (a file without `pose` takes the
    // shape kind's default)
    let config = lasesom_models::TrainConfig {
        pose: a.pose.or(config.pose),
        pose_up: a.pose_up.or(config.pose_up),
        pose_scale: a.pose_scale.or(config.pose_scale),
        ..config
    };
    let job = TrainJob {
        data,
        out,
        config,
        missing: a.missing,
    };
    let report = lasesom::run_train(&job, stop_flag())?;
    println!("{}", serde_json::to_string_pretty(&report)?);
    if report.interrupted {
        eprintln!(
            "training interrupted after epoch {}; resume with --resume {}",
            report.epochs_done,
            job.out.display()
        );
    }
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let (threads, engine) = (cli.threads, cli.engine);
    lasesom_cli::main_with(cli, threads, engine, run)
}
