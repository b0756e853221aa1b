//! `lasesom-plan explore` and the demo's `REPORT.html`: builds the data of
//! the latent-space explorer page ([`lasesom_viz::explore_page`]) from a model
//! and a data set, with the planning functions the other jobs use: the codes
//! projected to 2-D (their first two principal components when the latent is
//! wider than 2), the decoded shape of each shown point, plans between the
//! class representatives (Algorithm 3), the semantic traversal of each
//! dimension (Algorithm 2) and the data set's trajectory with the kNN class of
//! every frame.

use crate::error::{bail, Context, Result};
use crate::inputs::InputOptions;
use crate::load::{load, Loaded};
use crate::semantic::{central_index, default_delta};
use lasesom_core::{Decoder, Mat, Shape, ShapeKind};
use lasesom_planning::{
    semantic_trace, semantic_traversal, Endpoint, Pca3, PlanConfig, Planner, SemanticConfig,
};
use lasesom_viz::{
    ExploreData, ExplorePath, ExplorePlan, ExplorePoint, ExploreTrace, ExploreTraversal,
};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Settings of `lasesom-plan explore`.
#[derive(Clone, Debug, Serialize)]
pub struct ExploreJob {
    /// Checkpoint folder.
    pub model: PathBuf,
    /// Data-set folder.
    pub data: PathBuf,
    /// The page to write (`.html`).
    pub out: PathBuf,
    /// Most points shown on the map (a subsample of the data set when larger).
    pub max_points: usize,
    /// Most planned pairs (pairs of class representatives).
    pub pairs: usize,
    /// Most latent dimensions whose traversal is shown.
    pub semantic_dims: usize,
    /// Frames per second of the trajectory (the player's speed).
    pub fps: f64,
    /// Seed of every random choice (the planner's and the traversal's).
    pub seed: u64,
}

impl ExploreJob {
    /// The defaults for `model` on `data`, writing `out`.
    pub fn new(model: PathBuf, data: PathBuf, out: PathBuf) -> Self {
        Self {
            model,
            data,
            out,
            max_points: 2500,
            pairs: 15,
            semantic_dims: 8,
            fps: 30.0,
            seed: 0,
        }
    }
}

/// What was written.
#[derive(Clone, Debug, Serialize)]
pub struct Explored {
    /// The page.
    pub path: PathBuf,
    /// Its size in bytes.
    pub bytes: usize,
    /// Points on the map.
    pub points: usize,
    /// Planned pairs.
    pub plans: usize,
    /// Traversed dimensions.
    pub semantic_dims: usize,
    /// Frames of the trajectory (0: none).
    pub trace_frames: usize,
}

/// Points drawn per cloud on the page (clouds are thinned to keep it small).
const CLOUD_POINTS: usize = 160;
/// Shapes shown along each planned path.
const PATH_SHAPES: usize = 6;
/// Steps of each semantic traversal per direction.
const SEMANTIC_STEPS: usize = 6;
/// Most trajectory frames on the page.
const MAX_FRAMES: usize = 3000;

/// Loads the model and data set and writes the page.
///
/// # Errors
/// Bad inputs (see [`load`]), bad settings, an unwritable page.
pub fn run_explore(job: &ExploreJob, opts: &InputOptions) -> Result<Explored> {
    let l = load(&job.model, &job.data, opts)?;
    explore_loaded(&l, job)
}

/// [`run_explore`] on a loaded model and data set.
///
/// # Errors
/// As [`run_explore`].
pub fn explore_loaded(l: &Loaded, job: &ExploreJob) -> Result<Explored> {
    if job.max_points < 2 {
        bail!("--max-points must be at least 2, got {}", job.max_points);
    }
    if !(job.fps > 0.0 && job.fps.is_finite()) {
        bail!("--fps must be positive, got {}", job.fps);
    }
    let data = explore_data(l, job)?;
    let info = lasesom_viz::explore_page(&job.out, &data)
        .with_context(|| format!("writing {}", job.out.display()))?;
    Ok(Explored {
        path: info.path,
        bytes: info.bytes,
        points: data.points.len(),
        plans: data.plans.len(),
        semantic_dims: data.semantic.len(),
        trace_frames: data.trace.as_ref().map_or(0, |t| t.xy.len()),
    })
}

/// The demo's `REPORT.html` in `out`, for the model `l` (the marker AE on the
/// bar set).
///
/// # Errors
/// As [`explore_loaded`].
pub fn demo_page(out: &Path, l: &Loaded, seed: u64) -> Result<Explored> {
    let job = ExploreJob {
        seed,
        ..ExploreJob::new(
            l.model_dir.clone(),
            l.data.dir.clone(),
            out.join("REPORT.html"),
        )
    };
    let e = explore_loaded(l, &job)?;
    eprintln!(
        "   REPORT.html: {} points, {} plans, {} traversals, {} trajectory frames, {:.2} MB",
        e.points,
        e.plans,
        e.semantic_dims,
        e.trace_frames,
        e.bytes as f64 / 1e6
    );
    Ok(e)
}

/// Names of the principal axes of `k`-D codes, for figure axes: `PC 1 of the
/// 4-D codes (61 % of the variance)`.
pub fn pc_axes(pca: &Pca3, k: usize, count: usize) -> Vec<String> {
    (0..count.min(3))
        .map(|i| {
            format!(
                "PC {} of the {k}-D codes ({:.0} % of the variance)",
                i + 1,
                100.0 * pca.explained_variance_ratio[i]
            )
        })
        .collect()
}

/// The map coordinates: the codes themselves when they are 2-D, else their
/// first two principal components.
struct MapProjection {
    pca: Option<Pca3>,
    axes: [String; 2],
}

impl MapProjection {
    fn fit(codes: &Mat) -> Result<Self> {
        if codes.cols == 2 {
            return Ok(Self {
                pca: None,
                axes: [
                    "z1 (latent dimension 0)".into(),
                    "z2 (latent dimension 1)".into(),
                ],
            });
        }
        let pca = Pca3::fit(codes).context("projecting the codes for the map")?;
        let names = pc_axes(&pca, codes.cols, 2);
        Ok(Self {
            axes: [names[0].clone(), names[1].clone()],
            pca: Some(pca),
        })
    }

    fn xy(&self, codes: &Mat) -> Result<Vec<[f64; 2]>> {
        let p = match &self.pca {
            Some(pca) => pca.transform(codes)?,
            None => codes.clone(),
        };
        Ok((0..p.rows).map(|i| [p.get(i, 0), p.get(i, 1)]).collect())
    }
}

fn row_shape(row: &[f64], kind: ShapeKind) -> Shape {
    let s: Shape = row.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
    thin(s, kind)
}

/// Every n-th point of a cloud so that at most [`CLOUD_POINTS`] remain.
fn thin(s: Shape, kind: ShapeKind) -> Shape {
    if kind == ShapeKind::Markers || s.len() <= CLOUD_POINTS {
        return s;
    }
    let step = s.len().div_ceil(CLOUD_POINTS);
    s.into_iter().step_by(step).collect()
}

/// The sample of each class whose code is closest to its class's mean code.
fn class_representatives(codes: &Mat, labels: &[usize], classes: usize) -> Vec<usize> {
    (0..classes)
        .filter_map(|c| {
            let members: Vec<usize> = (0..codes.rows).filter(|&i| labels[i] == c).collect();
            if members.is_empty() {
                return None;
            }
            let sub = Mat::from_rows(
                &members
                    .iter()
                    .map(|&i| codes.row(i).to_vec())
                    .collect::<Vec<_>>(),
            );
            Some(members[central_index(&sub)])
        })
        .collect()
}

/// The data-set indices shown: evenly spaced, plus every index in `keep`.
fn shown_indices(n: usize, max: usize, keep: &[usize]) -> Vec<usize> {
    let step = n.div_ceil(max.saturating_sub(keep.len()).max(1)).max(1);
    let mut idx: Vec<usize> = (0..n).step_by(step).chain(keep.iter().copied()).collect();
    idx.sort_unstable();
    idx.dedup();
    idx
}

fn labels_of(l: &Loaded) -> (Vec<usize>, Vec<String>) {
    let n = l.codes.rows;
    let labels = l.data.labels.clone().unwrap_or_else(|| vec![0; n]);
    let classes = l.data.classes.clone().unwrap_or_else(|| {
        let c = labels.iter().max().map_or(1, |m| m + 1);
        if l.data.labels.is_some() {
            (0..c).map(|i| format!("class {i}")).collect()
        } else {
            vec!["shapes".into()]
        }
    });
    (labels, classes)
}

/// Builds everything the page shows.
///
/// # Errors
/// Planning, traversal or encoding failures.
pub fn explore_data(l: &Loaded, job: &ExploreJob) -> Result<ExploreData> {
    let kind = l.data.kind;
    let (labels, class_names) = labels_of(l);
    let proj = MapProjection::fit(&l.codes)?;
    let reps = if l.data.labels.is_some() {
        class_representatives(&l.codes, &labels, class_names.len())
    } else {
        vec![0, central_index(&l.codes)]
    };
    let max = if kind == ShapeKind::Cloud {
        job.max_points.min(400)
    } else {
        job.max_points
    };
    let shown = shown_indices(l.codes.rows, max, &reps);
    let sub = Mat::from_rows(
        &shown
            .iter()
            .map(|&i| l.codes.row(i).to_vec())
            .collect::<Vec<_>>(),
    );
    let decoded = l.model.decode(&sub);
    let xy = proj.xy(&sub)?;
    let points: Vec<ExplorePoint> = shown
        .iter()
        .enumerate()
        .map(|(j, &i)| ExplorePoint {
            xy: xy[j],
            label: labels[i],
            index: i,
            shape: row_shape(decoded.row(j), kind),
        })
        .collect();
    let at = |i: usize| shown.binary_search(&i).expect("representatives are shown");
    let (plans, failed) = plans(l, job, &proj, &reps, &at)?;
    let semantic = traversals(l, job)?;
    let trace = trace(l, job, &proj, &labels)?;
    let mut notes = vec![
        format!(
            "model {} ({}, {}-D latent) on {} ({} shapes, {} shown)",
            job.model.display(),
            l.model.kind(),
            l.model.latent_dim(),
            job.data.display(),
            l.codes.rows,
            points.len()
        ),
        format!(
            "Map: {} against {}. Shapes: the decoder's output for each code (model frame). Plans: Algorithm 3 between class representatives (k = 12, seed {}).",
            proj.axes[0], proj.axes[1], job.seed
        ),
    ];
    if failed > 0 {
        notes.push(format!(
            "{failed} pairs could not be planned (disconnected kNN graph) and are left out."
        ));
    }
    Ok(ExploreData {
        title: format!(
            "Latent space of {} ({})",
            l.model.kind(),
            l.data.dir.display()
        ),
        notes,
        shape_kind: kind,
        axes: proj.axes.clone(),
        class_names,
        points,
        plans,
        semantic,
        trace,
    })
}

/// Plans between pairs of class representatives; returns the plans and the
/// number of pairs that failed.
fn plans(
    l: &Loaded,
    job: &ExploreJob,
    proj: &MapProjection,
    reps: &[usize],
    at: &dyn Fn(usize) -> usize,
) -> Result<(Vec<ExplorePlan>, usize)> {
    let pairs: Vec<(usize, usize)> = reps
        .iter()
        .enumerate()
        .flat_map(|(i, &a)| reps[i + 1..].iter().map(move |&b| (a, b)))
        .filter(|(a, b)| a != b)
        .take(job.pairs)
        .collect();
    if pairs.is_empty() {
        return Ok((Vec::new(), 0));
    }
    let cfg = PlanConfig {
        steps: 20,
        k: 12,
        seed: job.seed,
        ..PlanConfig::default()
    };
    let pb = crate::progress::spinner("explore");
    pb.set_message(format!("planning {} pairs", pairs.len()));
    let planner = Planner::new(
        &l.model,
        &l.codes,
        l.data.labels.as_deref(),
        l.data.kind,
        &cfg,
    )
    .context("building the kNN graph for the explorer's plans")?;
    let (mut out, mut failed) = (Vec::new(), 0);
    for (a, b) in pairs {
        let Ok(r) = planner.plan(&Endpoint::Index(a), &Endpoint::Index(b)) else {
            failed += 1;
            continue;
        };
        let mut paths = Vec::new();
        for m in &r.methods {
            let rows = m.decoded.rows;
            let pick = (0..PATH_SHAPES.min(rows))
                .map(|j| j * (rows - 1) / (PATH_SHAPES.min(rows) - 1).max(1));
            paths.push(ExplorePath {
                method: m.method.clone(),
                length: m.manifold_length,
                xy: proj.xy(&m.codes)?,
                shapes: pick
                    .map(|j| row_shape(m.decoded.row(j), l.data.kind))
                    .collect(),
            });
        }
        out.push(ExplorePlan {
            from: at(a),
            to: at(b),
            paths,
        });
    }
    pb.finish_and_clear();
    Ok((out, failed))
}

/// Algorithm 2 from the sample nearest the mean code, for the first
/// `semantic_dims` dimensions; shapes ordered by offset.
fn traversals(l: &Loaded, job: &ExploreJob) -> Result<Vec<ExploreTraversal>> {
    let k = l.model.latent_dim();
    let dims: Vec<usize> = (0..k.min(job.semantic_dims)).collect();
    if dims.is_empty() {
        return Ok(Vec::new());
    }
    let z0 = l.codes.row(central_index(&l.codes)).to_vec();
    let cfg = SemanticConfig {
        delta: default_delta(&l.codes, SEMANTIC_STEPS),
        steps: SEMANTIC_STEPS,
        dims: Some(dims),
        seed: job.seed,
        ..SemanticConfig::default()
    };
    let t =
        semantic_traversal(&l.model, &z0, &cfg).context("semantic traversal for the explorer")?;
    let [nd, _, s, dd] = t.shapes_shape();
    let kind = l.data.kind;
    let shape = |d: usize, dir: usize, j: usize| {
        let off = ((d * 2 + dir) * s + j) * dd;
        row_shape(&t.shapes[off..off + dd], kind)
    };
    let offset = |d: usize, dir: usize, j: usize| {
        t.codes[((d * 2 + dir) * s + j) * k + t.dims[d]] - z0[t.dims[d]]
    };
    Ok((0..nd)
        .map(|d| {
            // decreasing far to near, the start, increasing near to far
            let order: Vec<(usize, usize)> = (0..s)
                .rev()
                .map(|j| (1, j))
                .chain((0..s).map(|j| (0, j)))
                .collect();
            let mut shapes: Vec<Shape> = order.iter().map(|&(dir, j)| shape(d, dir, j)).collect();
            let mut offsets: Vec<f64> = order.iter().map(|&(dir, j)| offset(d, dir, j)).collect();
            shapes.insert(s, row_shape(&t.raw, kind));
            offsets.insert(s, 0.0);
            ExploreTraversal {
                label: format!("dim {}", t.dims[d]),
                offsets,
                shapes,
                raw: s,
            }
        })
        .collect())
}

/// The data set's trajectory: map positions, kNN class per frame, episodes.
fn trace(
    l: &Loaded,
    job: &ExploreJob,
    proj: &MapProjection,
    labels: &[usize],
) -> Result<Option<ExploreTrace>> {
    let (Some(traj), Some(_)) = (&l.data.trajectory, &l.data.labels) else {
        return Ok(None);
    };
    let step = traj.shapes.len().div_ceil(MAX_FRAMES).max(1);
    let frames: Vec<usize> = (0..traj.shapes.len()).step_by(step).collect();
    let shapes: Vec<Shape> = frames.iter().map(|&i| traj.shapes[i].clone()).collect();
    let z = l
        .model
        .encode_shapes(&shapes)
        .context("encoding the trajectory")?;
    let truth = traj
        .labels
        .as_ref()
        .map(|t| frames.iter().map(|&i| t[i]).collect::<Vec<_>>());
    let rep = semantic_trace(&z, &l.codes, labels, 12, truth.as_deref())
        .context("classifying the trajectory's frames")?;
    let episode = traj.episode.as_ref().map_or_else(
        || vec![0; frames.len()],
        |e| frames.iter().map(|&i| e[i]).collect(),
    );
    Ok(Some(ExploreTrace {
        xy: proj.xy(&z)?,
        episode,
        class: rep.classes,
        truth,
        shapes: shapes.into_iter().map(|s| thin(s, l.data.kind)).collect(),
        fps: job.fps / step as f64,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shown_indices_are_spread_and_keep_the_representatives() {
        let idx = shown_indices(1000, 100, &[3, 999]);
        assert!(idx.len() <= 100 && idx.len() >= 90, "{}", idx.len());
        assert!(idx.contains(&3) && idx.contains(&999) && idx.contains(&0));
        assert!(idx.windows(2).all(|w| w[0] < w[1]));
        assert_eq!(shown_indices(5, 100, &[]), vec![0, 1, 2, 3, 4]);
    }

    #[test]
    fn representatives_are_central_in_their_class() {
        let codes = Mat::from_rows(&[
            vec![0.0, 0.0],
            vec![1.0, 0.0],
            vec![0.4, 0.0],
            vec![10.0, 0.0],
            vec![12.0, 0.0],
            vec![11.1, 0.0],
        ]);
        let labels = [0, 0, 0, 1, 1, 1];
        assert_eq!(class_representatives(&codes, &labels, 3), vec![2, 5]);
    }

    #[test]
    fn clouds_are_thinned_markers_kept() {
        let s: Shape = (0..512).map(|i| [i as f64, 0.0, 0.0]).collect();
        assert_eq!(thin(s.clone(), ShapeKind::Cloud).len(), 128);
        assert_eq!(thin(s, ShapeKind::Markers).len(), 512);
    }
}
