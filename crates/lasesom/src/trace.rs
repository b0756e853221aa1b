//! `trace`: the semantic deformation trace of a recorded trajectory (Fig. 11a).

use crate::error::{Context, Result};
use crate::load::*;
use crate::output::{with_out_dir, write_json};
use lasesom_core::Mat;
use lasesom_data::npy;
use lasesom_planning::{semantic_trace, TraceReport};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Settings of `lasesom-plan trace`.
#[derive(Clone, Debug, Serialize)]
pub struct TraceJob {
    /// Checkpoint folder.
    pub model: PathBuf,
    /// Data-set folder (its `traj_*.npy` are traced).
    pub data: PathBuf,
    /// kNN k.
    pub k: usize,
    /// Output folder.
    pub out: PathBuf,
    /// Input options (missing markers).
    pub inputs: crate::inputs::InputOptions,
}

#[derive(Serialize)]
struct TraceFile<'a> {
    tool: &'static str,
    version: &'static str,
    model: &'a Path,
    data: &'a Path,
    k: usize,
    frames: usize,
    class_names: Option<&'a [String]>,
    classes: &'a [usize],
    segments: Vec<SegmentOut>,
    agreement: Option<&'a lasesom_planning::Agreement>,
    explained_variance_ratio_3d: [f64; 3],
    /// Frames whose code lies beyond every training code (far-off-code guard).
    far_off_frames: Vec<usize>,
    /// Frame the traced shapes were encoded in (the model frame).
    frame: String,
}

#[derive(Serialize)]
struct SegmentOut {
    class: usize,
    name: String,
    start: usize,
    len: usize,
}

/// Encodes the data set's trajectory, classifies every frame and projects it to 3-D;
/// writes `trace.json`, `trace_classes.npy`, `trace_projected.npy`,
/// `data_projected.npy` and `trace.png` (Fig. 11a analogue).
///
/// # Errors
/// No trajectory or labels in the data set, bad inputs, unwritable outputs.
pub fn run_trace(job: &TraceJob) -> Result<TraceReport> {
    with_out_dir(&job.out, |out| {
        let l = load(&job.model, &job.data, &job.inputs)?;
        trace_loaded(&l, job, out)
    })
}

/// [`run_trace`] on a loaded model.
///
/// # Errors
/// As [`run_trace`].
pub fn trace_loaded(l: &Loaded, job: &TraceJob, out: &Path) -> Result<TraceReport> {
    let traj = l.data.trajectory.as_ref().with_context(|| {
        format!(
            "data set {} has no trajectory (traj_shapes.npy)",
            l.data.dir.display()
        )
    })?;
    let labels = l.data.labels.as_ref().with_context(|| {
        format!(
            "data set {} has no labels.npy: cannot classify the trace",
            l.data.dir.display()
        )
    })?;
    let z = l
        .model
        .encode_shapes(&traj.shapes)
        .context("encoding the trajectory")?;
    let far_off_frames = l.guard.far_off_rows(
        &z,
        &format!(
            "trajectory {}",
            l.data.dir.join(lasesom_data::files::TRAJ_SHAPES).display()
        ),
    );
    let rep = semantic_trace(&z, &l.codes, labels, job.k, traj.labels.as_deref())
        .context("semantic deformation trace")?;
    write_trace(l, job, &rep, &z, far_off_frames, out)?;
    draw_trace(l, &rep, labels, traj, out)?;
    Ok(rep)
}

/// Writes the trace's arrays and `trace.json`.
fn write_trace(
    l: &Loaded,
    job: &TraceJob,
    rep: &TraceReport,
    z: &Mat,
    far_off_frames: Vec<usize>,
    out: &Path,
) -> Result<()> {
    let name = |c: usize| {
        l.data
            .classes
            .as_ref()
            .and_then(|n| n.get(c).cloned())
            .unwrap_or_else(|| c.to_string())
    };
    npy::write_i64(
        &out.join("trace_classes.npy"),
        &[rep.classes.len()],
        &rep.classes.iter().map(|&c| c as i64).collect::<Vec<_>>(),
    )?;
    write_mat_npy(&out.join("trace_projected.npy"), &rep.projected)?;
    write_mat_npy(&out.join("data_projected.npy"), &rep.data_projected)?;
    write_mat_npy(&out.join("trace_codes.npy"), z)?;
    write_json(
        &out.join("trace.json"),
        &TraceFile {
            tool: "lasesom-plan trace",
            version: env!("CARGO_PKG_VERSION"),
            model: &job.model,
            data: &job.data,
            k: job.k,
            frames: rep.classes.len(),
            class_names: l.data.classes.as_deref(),
            classes: &rep.classes,
            segments: rep
                .segments
                .iter()
                .map(|s| SegmentOut {
                    class: s.class,
                    name: name(s.class),
                    start: s.start,
                    len: s.len,
                })
                .collect(),
            agreement: rep.agreement.as_ref(),
            explained_variance_ratio_3d: rep.pca.explained_variance_ratio,
            far_off_frames,
            frame: l.model.frame(),
        },
    )?;
    Ok(())
}

/// Draws `trace.png`: the frames over the class regions of the codes.
fn draw_trace(
    l: &Loaded,
    rep: &TraceReport,
    labels: &[usize],
    traj: &lasesom_data::Trajectory,
    out: &Path,
) -> Result<()> {
    let names = l.data.classes.clone();
    let to2 = |m: &Mat| -> Vec<Vec<f64>> { (0..m.rows).map(|i| m.row(i)[..2].to_vec()).collect() };
    let map = lasesom_viz::LatentMap {
        title: format!(
            "Semantic deformation trace ({}): {} frames over the class regions",
            l.model.kind(),
            rep.classes.len()
        ),
        points: to2(&rep.data_projected),
        labels: labels.to_vec(),
        class_names: names.clone().unwrap_or_else(|| {
            (0..l.data.num_classes().unwrap_or(1))
                .map(|c| c.to_string())
                .collect()
        }),
        axes: crate::explore::pc_axes(&rep.pca, l.codes.cols, 2),
        trace_episodes: traj.episode.clone(),
        trace: Some(to2(&rep.projected)),
        trace_labels: Some(rep.classes.clone()),
        paths: Vec::new(),
    };
    lasesom_viz::latent_map(out.join("trace.png"), &map).context("drawing trace.png")?;
    Ok(())
}
