//! `semantic`: Algorithm 2, each latent dimension traversed from a shape and
//! decoded (Fig. 6).

use crate::error::bail;
use crate::error::{Context, Result};
use crate::load::*;
use crate::output::{with_out_dir, write_json};
use lasesom_core::{Decoder, Mat, Shape};
use lasesom_data::npy;
use lasesom_planning::{semantic_traversal, SemanticConfig, SemanticTraversal};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Settings of `lasesom-plan semantic`.
#[derive(Clone, Debug, Serialize)]
pub struct SemanticJob {
    /// Checkpoint folder.
    pub model: PathBuf,
    /// Data-set folder.
    pub data: PathBuf,
    /// The shape to start from: index or file (default: the data set's medoid-like
    /// sample closest to the mean code).
    pub from: Option<String>,
    /// Step δ in latent units; `None`: 2 standard deviations of each dimension over `T` steps.
    pub delta: Option<f64>,
    /// Steps T per direction.
    pub steps: usize,
    /// Output folder.
    pub out: PathBuf,
    /// Seed.
    pub seed: u64,
    /// Input options (missing markers).
    pub inputs: crate::inputs::InputOptions,
}

#[derive(Serialize)]
struct SemanticFile<'a> {
    tool: &'static str,
    version: &'static str,
    model: &'a Path,
    data: &'a Path,
    from: String,
    z0: Vec<f64>,
    delta: f64,
    config: &'a SemanticConfig,
    refined: bool,
    info: &'a [lasesom_planning::TraversalInfo],
    shapes_npy_shape: [usize; 4],
    /// Frame of `semantic_shapes.npy` (the model frame).
    frame: String,
}

/// Index of the sample whose code is closest to the mean code.
pub fn central_index(codes: &Mat) -> usize {
    let k = codes.cols;
    let mut mean = vec![0.0; k];
    for i in 0..codes.rows {
        for (m, v) in mean.iter_mut().zip(codes.row(i)) {
            *m += v / codes.rows as f64;
        }
    }
    (0..codes.rows)
        .map(|i| {
            (
                i,
                codes
                    .row(i)
                    .iter()
                    .zip(&mean)
                    .map(|(a, b)| (a - b) * (a - b))
                    .sum::<f64>(),
            )
        })
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map_or(0, |(i, _)| i)
}

/// Default step δ: `T` steps span two standard deviations of the median
/// per-dimension spread of the codes.
pub fn default_delta(codes: &Mat, steps: usize) -> f64 {
    let k = codes.cols;
    let n = codes.rows as f64;
    let mut stds: Vec<f64> = (0..k)
        .map(|j| {
            let m = (0..codes.rows).map(|i| codes.get(i, j)).sum::<f64>() / n;
            ((0..codes.rows)
                .map(|i| (codes.get(i, j) - m).powi(2))
                .sum::<f64>()
                / n)
                .sqrt()
        })
        .collect();
    stds.sort_by(f64::total_cmp);
    let med = stds[k / 2].max(1e-12);
    2.0 * med / steps.max(1) as f64
}

/// Runs Algorithm 2 for every latent dimension; writes `semantic_shapes.npy`
/// `[dims, 2, T, points, 3]` (steps `t = 1..=T`; the start shape `g(z₀)` is not
/// repeated in it), `semantic_codes.npy` `[dims, 2, T, k]`, `semantic.json` and the figure.
///
/// # Errors
/// Bad inputs or unwritable outputs.
pub fn run_semantic(job: &SemanticJob) -> Result<SemanticTraversal> {
    with_out_dir(&job.out, |out| {
        let l = load(&job.model, &job.data, &job.inputs)?;
        semantic_loaded(&l, job, out)
    })
}

/// [`run_semantic`] on a loaded model.
///
/// # Errors
/// As [`run_semantic`].
pub fn semantic_loaded(l: &Loaded, job: &SemanticJob, out: &Path) -> Result<SemanticTraversal> {
    if job.steps == 0 {
        bail!("--steps must be at least 1");
    }
    let from = job
        .from
        .clone()
        .unwrap_or_else(|| central_index(&l.codes).to_string());
    let z0 = code_of(l, &endpoint(&from, "from", l)?);
    let delta = match job.delta {
        Some(d) if d > 0.0 && d.is_finite() => d,
        Some(d) => bail!("--delta must be positive and finite, got {d}"),
        None => default_delta(&l.codes, job.steps),
    };
    let cfg = SemanticConfig {
        delta,
        steps: job.steps,
        seed: job.seed,
        ..SemanticConfig::default()
    };
    let pb = crate::progress::spinner("semantic");
    pb.set_message(format!(
        "{} dimensions × 2 directions × {} steps",
        l.model.latent_dim(),
        job.steps
    ));
    let t = semantic_traversal(&l.model, &z0, &cfg).context("semantic feature analysis")?;
    pb.finish_and_clear();
    let [d, two, s, dd] = t.shapes_shape();
    npy::write_f64(
        &out.join("semantic_shapes.npy"),
        &[d, two, s, dd / 3, 3],
        &t.shapes,
    )?;
    let cs = t.codes_shape();
    npy::write_f64(&out.join("semantic_codes.npy"), &cs, &t.codes)?;
    write_json(
        &out.join("semantic.json"),
        &SemanticFile {
            tool: "lasesom-plan semantic",
            version: env!("CARGO_PKG_VERSION"),
            model: &job.model,
            data: &job.data,
            from,
            z0: z0.clone(),
            delta,
            config: &cfg,
            refined: t.refined,
            info: &t.info,
            shapes_npy_shape: [d, two, s, dd],
            frame: l.model.frame(),
        },
    )?;
    draw_semantic(l, &t, &out.join("semantic.png"))?;
    Ok(t)
}

/// Draws the Fig. 6 analogue: one panel per latent dimension.
///
/// # Errors
/// When the figure cannot be written.
pub fn draw_semantic(l: &Loaded, t: &SemanticTraversal, path: &Path) -> Result<()> {
    let [d, _, s, dd] = t.shapes_shape();
    let shape_at = |dim: usize, dir: usize, step: usize| -> Shape {
        let off = ((dim * 2 + dir) * s + step) * dd;
        t.shapes[off..off + dd]
            .chunks_exact(3)
            .map(|c| [c[0], c[1], c[2]])
            .collect()
    };
    let raw: Shape = t.raw.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
    let dims: Vec<lasesom_viz::SemanticDim> = (0..d)
        .map(|i| lasesom_viz::SemanticDim {
            label: format!("dim {}", t.dims[i]),
            // step index j holds t = j + 1: every step is drawn
            increasing: (0..s).map(|j| shape_at(i, 0, j)).collect(),
            decreasing: (0..s).map(|j| shape_at(i, 1, j)).collect(),
            raw: raw.clone(),
        })
        .collect();
    let title = format!(
        "Semantic feature analysis ({}, δ = {:.3e}, T = {})",
        l.model.kind(),
        t.delta,
        t.steps
    );
    let style = lasesom_viz::ShapeStyle {
        center_each: false,
        ..lasesom_viz::ShapeStyle::new(l.data.kind)
    };
    lasesom_viz::semantic_grid(path, &title, &dims, style)
        .with_context(|| format!("drawing {}", path.display()))?;
    Ok(())
}
