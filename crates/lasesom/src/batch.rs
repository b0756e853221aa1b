//! `lasesom-plan batch`: many start/target pairs in one process.
//!
//! The model, the data set, its codes, the kNN graph and the classifier are
//! built once; the geodesics of all pairs are solved in lock-step batches
//! ([`lasesom_planning::Planner::plan_many`] on the geometry crate's batch
//! solver). Each planned pair gets a folder `pair_NNNNNN/` with the arrays
//! `plan` writes (`{method}_codes.npy`, `{method}_shapes.npy`) and `pair.json`;
//! `batch.json` lists every pair (lengths, energies, drift, termination
//! reasons, or the reason it failed) and a summary of how often the geodesic
//! beat the straight line and the graph path. Wall-clock times go to
//! `timings.json`, so that `batch.json` is reproducible byte for byte.

use crate::error::bail;
use crate::error::{Context, Result};
use crate::inputs::{InputCheck, InputOptions};
use crate::load::{endpoint_checked, load, write_mat_npy, write_shapes_npy, Loaded};
use crate::output::{with_out_dir, write_json};
use lasesom_planning::{Endpoint, Feasibility, PlanConfig, PlanReport, Planner};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Pairs planned per block (one progress step, one lock-step round of solves).
const BLOCK: usize = 64;

/// Settings of `lasesom-plan batch`.
#[derive(Clone, Debug, Serialize)]
pub struct BatchJob {
    /// Checkpoint folder.
    pub model: PathBuf,
    /// Data-set folder.
    pub data: PathBuf,
    /// The CSV of pairs (`from,to`).
    pub pairs: PathBuf,
    /// Output folder.
    pub out: PathBuf,
    /// Planning settings (shared by all pairs).
    pub config: PlanConfig,
    /// Input options (missing markers).
    pub inputs: InputOptions,
    /// `--k auto`: a pair whose endpoints `config.k` leaves disconnected is
    /// planned with the smallest k that connects them (its `k_raised`).
    pub auto_k: bool,
}

/// One row of `pairs.csv`.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct PairSpec {
    /// Line in the CSV (1-based).
    pub line: usize,
    /// Start: data-set index or shape file (resolved against the CSV's folder).
    pub from: String,
    /// Target: data-set index or shape file.
    pub to: String,
}

/// Parses `pairs.csv`: a header `from,to`, then one `from,to` row per pair;
/// blank lines and lines starting with `#` are skipped. A value is a data-set
/// index or a shape file; relative file paths are resolved against the CSV's
/// folder.
///
/// # Errors
/// Unreadable file, a missing or other header, a row without exactly two
/// values, an empty value, or no pairs; each naming the file and line.
pub fn read_pairs(path: &Path) -> Result<Vec<PairSpec>> {
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    let text = String::from_utf8(bytes).map_err(|e| {
        crate::error::invalid!(
            "{}: not UTF-8 text (byte {})",
            path.display(),
            e.utf8_error().valid_up_to()
        )
    })?;
    let base = path.parent().unwrap_or(Path::new("."));
    let mut rows = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim()))
        .filter(|(_, l)| !l.is_empty() && !l.starts_with('#'));
    let split = |l: &str| -> Vec<String> { l.split(',').map(|v| v.trim().to_string()).collect() };
    match rows.next() {
        Some((_, h)) if split(h) == ["from", "to"] => {}
        Some((n, h)) => bail!(
            "{}: line {n}: expected the header 'from,to', got '{}'",
            path.display(),
            h.chars().take(60).collect::<String>()
        ),
        None => bail!(
            "{}: empty: expected a header 'from,to' and one row per pair",
            path.display()
        ),
    }
    let resolve = |v: String| -> String {
        if v.parse::<usize>().is_ok() || Path::new(&v).is_absolute() {
            v
        } else {
            base.join(&v).display().to_string()
        }
    };
    let mut out = Vec::new();
    for (n, l) in rows {
        let f = split(l);
        if f.len() != 2 {
            bail!(
                "{}: line {n}: expected 2 values 'from,to', got {}",
                path.display(),
                f.len()
            );
        }
        if f.iter().any(String::is_empty) {
            bail!("{}: line {n}: empty value", path.display());
        }
        let mut f = f.into_iter();
        out.push(PairSpec {
            line: n,
            from: resolve(f.next().expect("2 values")),
            to: resolve(f.next().expect("2 values")),
        });
    }
    if out.is_empty() {
        bail!("{}: holds a header but no pairs", path.display());
    }
    Ok(out)
}

/// What `batch.json` records for one pair.
#[derive(Clone, Debug, Serialize)]
pub struct PairOutcome {
    /// Position in `pairs.csv` (0-based, rows only).
    pub index: usize,
    /// Line in `pairs.csv`.
    pub line: usize,
    /// Start as given.
    pub from: String,
    /// Target as given.
    pub to: String,
    /// `planned` or `failed`.
    pub status: &'static str,
    /// Why it failed.
    pub reason: Option<String>,
    /// Output folder (planned pairs).
    pub folder: Option<String>,
    /// Manifold length per method (metres).
    pub lengths: BTreeMap<String, f64>,
    /// Discrete energy per method.
    pub energies: BTreeMap<String, f64>,
    /// Largest relative bar-length (cloud: extent) change per method.
    pub drift: BTreeMap<String, f64>,
    /// Optimiser termination per refined method.
    pub termination: BTreeMap<String, String>,
    /// Optimiser iterations per refined method.
    pub iterations: BTreeMap<String, usize>,
    /// An endpoint's code lies beyond every training code.
    pub far_off_code: bool,
    /// Input checks of shape-file endpoints.
    pub input_checks: Vec<InputCheck>,
    /// The k this pair was planned with, when `--k auto` raised it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub k_raised: Option<usize>,
}

/// The summary in `batch.json`.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct BatchSummary {
    /// Pairs in `pairs.csv`.
    pub pairs: usize,
    /// Pairs planned.
    pub planned: usize,
    /// Pairs that failed.
    pub failed: usize,
    /// Planned pairs whose geodesic was refined by the optimiser.
    pub refined: usize,
    /// Geodesic strictly shorter than the straight line.
    pub geodesic_shorter_than_linear: usize,
    /// Geodesic not longer than the straight line (1e-9 relative).
    pub geodesic_not_longer_than_linear: usize,
    /// Geodesic strictly shorter than the graph path.
    pub geodesic_shorter_than_graph: usize,
    /// Either geodesic (from the line or from the graph path) shorter than the graph path.
    pub best_geodesic_shorter_than_graph: usize,
    /// Mean of geodesic / linear manifold length.
    pub mean_ratio_geodesic_to_linear: Option<f64>,
    /// Mean of geodesic / graph-path manifold length.
    pub mean_ratio_geodesic_to_graph: Option<f64>,
    /// Planned pairs with a far-off endpoint code.
    pub far_off_code: usize,
}

#[derive(Serialize)]
struct BatchFile<'a> {
    tool: &'static str,
    version: &'static str,
    model: &'a Path,
    data: &'a Path,
    pairs_file: &'a Path,
    data_fingerprint: String,
    model_kind: String,
    class_names: Option<&'a [String]>,
    seed: u64,
    config: &'a PlanConfig,
    inputs: &'a InputOptions,
    missing: &'a crate::missing::MissingReport,
    summary: &'a BatchSummary,
    pairs: &'a [PairOutcome],
}

/// What [`run_batch`] returns.
#[derive(Clone, Debug)]
pub struct BatchResult {
    /// The summary (as in `batch.json`).
    pub summary: BatchSummary,
    /// Every pair.
    pub pairs: Vec<PairOutcome>,
    /// Wall-clock seconds of the planning (after loading), and of the whole run.
    pub plan_seconds: f64,
    /// Wall-clock seconds of the whole command.
    pub total_seconds: f64,
}

fn drift(f: &Feasibility) -> f64 {
    match f {
        Feasibility::Bar(b) => b.length_change_max,
        Feasibility::Cloud(c) => c.extent_change_max,
    }
}

/// `--k auto` in a batch: the pairs that failed as disconnected are planned
/// again, grouped by the smallest k that connects them (one graph per k).
/// Returns `(pair position, k)` of each replanned pair.
///
/// # Errors
/// A graph that cannot be built with a raised k.
fn replan_disconnected(
    l: &Loaded,
    config: &PlanConfig,
    pairs: &[(Endpoint, Endpoint)],
    reports: &mut [lasesom_planning::Result<PlanReport>],
) -> Result<Vec<(usize, usize)>> {
    let mut by_k: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
    for (i, r) in reports.iter().enumerate() {
        if let Err(lasesom_planning::PlanningError::Disconnected {
            connecting_k: Some(k),
            ..
        }) = r
        {
            by_k.entry(*k).or_default().push(i);
        }
    }
    let mut raised = Vec::new();
    for (k, idx) in by_k {
        let cfg = PlanConfig {
            k,
            ..config.clone()
        };
        let planner = Planner::new(
            &l.model,
            &l.codes,
            l.data.labels.as_deref(),
            l.data.kind,
            &cfg,
        )
        .with_context(|| format!("building the kNN graph with k = {k}"))?;
        let sub: Vec<(Endpoint, Endpoint)> = idx.iter().map(|&i| pairs[i].clone()).collect();
        for (&i, r) in idx.iter().zip(planner.plan_many(&sub, BLOCK, &mut |_| {})) {
            reports[i] = r;
            raised.push((i, k));
        }
    }
    Ok(raised)
}

fn outcome(index: usize, spec: &PairSpec) -> PairOutcome {
    PairOutcome {
        index,
        line: spec.line,
        from: spec.from.clone(),
        to: spec.to.clone(),
        status: "failed",
        reason: None,
        folder: None,
        lengths: BTreeMap::new(),
        energies: BTreeMap::new(),
        drift: BTreeMap::new(),
        termination: BTreeMap::new(),
        iterations: BTreeMap::new(),
        far_off_code: false,
        input_checks: Vec::new(),
        k_raised: None,
    }
}

/// Resolves both endpoints of a pair; cached per shape file.
fn endpoints(
    spec: &PairSpec,
    l: &Loaded,
    cache: &mut BTreeMap<String, (Endpoint, Option<InputCheck>)>,
) -> Result<(Endpoint, Endpoint, Vec<InputCheck>)> {
    let mut one = |v: &str, which: &str| -> Result<(Endpoint, Option<InputCheck>)> {
        if let Some(hit) = cache.get(v) {
            let mut hit = hit.clone();
            if let Some(c) = &mut hit.1 {
                c.input = which.to_string();
            }
            return Ok(hit);
        }
        let r = endpoint_checked(v, which, l)?;
        cache.insert(v.to_string(), r.clone());
        Ok(r)
    };
    let (a, ca) = one(&spec.from, "from")?;
    let (b, cb) = one(&spec.to, "to")?;
    let code = |e: &Endpoint| match e {
        Endpoint::Index(i) => l.codes.row(*i).to_vec(),
        Endpoint::Code(c) => c.clone(),
    };
    if code(&a) == code(&b) {
        bail!(
            "from {} and to {} encode to the same latent code: nothing to plan",
            spec.from,
            spec.to
        );
    }
    Ok((a, b, ca.into_iter().chain(cb).collect()))
}

/// Writes a planned pair's arrays and `pair.json`.
fn write_pair(dir: &Path, rep: &PlanReport, o: &PairOutcome) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    for m in &rep.methods {
        write_mat_npy(&dir.join(format!("{}_codes.npy", m.method)), &m.codes)?;
        write_shapes_npy(&dir.join(format!("{}_shapes.npy", m.method)), &m.decoded)?;
    }
    let mut report = serde_json::to_value(rep).context("serialising the plan report")?;
    if let Some(ms) = report.get_mut("methods").and_then(|m| m.as_array_mut()) {
        for m in ms {
            if let Some(opt) = m.get_mut("optimiser").and_then(|o| o.as_object_mut()) {
                opt.remove("elapsed_s");
            }
        }
    }
    write_json(
        &dir.join("pair.json"),
        &serde_json::json!({
            "from": o.from, "to": o.to, "line": o.line,
            "input_checks": o.input_checks, "far_off_code": o.far_off_code,
            "report": report,
        }),
    )
}

fn record(o: &mut PairOutcome, rep: &PlanReport, s: &mut BatchSummary) {
    o.status = "planned";
    for m in &rep.methods {
        o.lengths.insert(m.method.clone(), m.manifold_length);
        o.energies.insert(m.method.clone(), m.energy);
        o.drift.insert(m.method.clone(), drift(&m.feasibility));
        if let Some(opt) = &m.optimiser {
            let r = serde_json::to_value(opt.reason)
                .ok()
                .and_then(|v| v.as_str().map(String::from))
                .unwrap_or_default();
            o.termination.insert(m.method.clone(), r);
            o.iterations.insert(m.method.clone(), opt.iterations);
        }
    }
    let len = |n: &str| rep.method(n).map_or(f64::NAN, |m| m.manifold_length);
    let (g, gg, l, p) = (
        len("geodesic"),
        len("geodesic-from-graph"),
        len("linear"),
        len("shortest-path"),
    );
    s.planned += 1;
    s.refined += usize::from(rep.refined);
    s.geodesic_shorter_than_linear += usize::from(g < l);
    s.geodesic_not_longer_than_linear += usize::from(rep.geodesic_not_longer_than_linear);
    s.geodesic_shorter_than_graph += usize::from(g < p);
    s.best_geodesic_shorter_than_graph += usize::from(g.min(gg) < p);
    s.far_off_code += usize::from(o.far_off_code);
}

/// Plans every pair of `job.pairs` and writes the folders, `batch.json` and
/// `timings.json`. Failed pairs are recorded with their reason; the caller
/// decides the exit code from [`BatchSummary::failed`].
///
/// # Errors
/// An unusable model, data set, pairs file or output folder (nothing is left
/// in `--out` then); per-pair problems are not errors.
pub fn run_batch(job: &BatchJob) -> Result<BatchResult> {
    let t0 = Instant::now();
    with_out_dir(&job.out, |out| {
        let specs = read_pairs(&job.pairs)?;
        let l = load(&job.model, &job.data, &job.inputs)?;
        let t_plan = Instant::now();
        let mut outcomes: Vec<PairOutcome> = specs
            .iter()
            .enumerate()
            .map(|(i, s)| outcome(i, s))
            .collect();
        let todo = resolve_endpoints(&l, &specs, &mut outcomes);
        let reports = plan_pairs(job, &l, &todo, &mut outcomes)?;
        let summary = record_pairs(out, specs.len(), &todo, reports, &mut outcomes)?;
        let plan_seconds = t_plan.elapsed().as_secs_f64();
        write_json(
            &out.join("batch.json"),
            &BatchFile {
                tool: "lasesom-plan batch",
                version: env!("CARGO_PKG_VERSION"),
                model: &job.model,
                data: &job.data,
                pairs_file: &job.pairs,
                data_fingerprint: l.data.fingerprint(),
                model_kind: l.model.kind().to_string(),
                class_names: l.data.classes.as_deref(),
                seed: job.config.seed,
                config: &job.config,
                inputs: &job.inputs,
                missing: &l.missing,
                summary: &summary,
                pairs: &outcomes,
            },
        )?;
        let total_seconds = t0.elapsed().as_secs_f64();
        write_timings(out, &summary, plan_seconds, total_seconds)?;
        Ok(BatchResult {
            summary,
            pairs: outcomes,
            plan_seconds,
            total_seconds,
        })
    })
}

/// The endpoints of every pair (shape files read once each); a pair whose
/// endpoint cannot be read gets its reason. Returns `(pair index, endpoints)`
/// of the pairs to plan.
fn resolve_endpoints(
    l: &Loaded,
    specs: &[PairSpec],
    outcomes: &mut [PairOutcome],
) -> Vec<(usize, (Endpoint, Endpoint))> {
    let mut cache = BTreeMap::new();
    let mut todo = Vec::new();
    for (o, spec) in outcomes.iter_mut().zip(specs) {
        match endpoints(spec, l, &mut cache) {
            Ok((a, b, checks)) => {
                o.far_off_code = checks
                    .iter()
                    .any(|c| c.code.as_ref().is_some_and(|c| c.far_off));
                o.input_checks = checks;
                todo.push((o.index, (a, b)));
            }
            Err(e) => o.reason = Some(format!("{e:#}")),
        }
    }
    todo
}

/// Plans the pairs on one graph in lock-step blocks (with a progress bar);
/// under `--k auto` replans the disconnected ones with a raised k.
///
/// # Errors
/// A graph that cannot be built.
fn plan_pairs(
    job: &BatchJob,
    l: &Loaded,
    todo: &[(usize, (Endpoint, Endpoint))],
    outcomes: &mut [PairOutcome],
) -> Result<Vec<lasesom_planning::Result<PlanReport>>> {
    let planner = Planner::new(
        &l.model,
        &l.codes,
        l.data.labels.as_deref(),
        l.data.kind,
        &job.config,
    )
    .context("building the kNN graph")?;
    let pb = crate::progress::bar(outcomes.len() as u64, "batch");
    let skipped = outcomes.len() - todo.len();
    pb.set_position(skipped as u64);
    pb.set_message("geodesics in lock-step batches");
    let pairs: Vec<(Endpoint, Endpoint)> = todo.iter().map(|(_, p)| p.clone()).collect();
    let mut reports = planner.plan_many(&pairs, BLOCK, &mut |n| {
        pb.set_position((skipped + n) as u64);
    });
    pb.finish_and_clear();
    if job.auto_k {
        for (i, k) in replan_disconnected(l, &job.config, &pairs, &mut reports)? {
            outcomes[todo[i].0].k_raised = Some(k);
        }
    }
    Ok(reports)
}

/// Writes each planned pair's folder and fills the outcomes and the summary.
///
/// # Errors
/// A pair folder that cannot be written.
fn record_pairs(
    out: &Path,
    n_pairs: usize,
    todo: &[(usize, (Endpoint, Endpoint))],
    reports: Vec<lasesom_planning::Result<PlanReport>>,
    outcomes: &mut [PairOutcome],
) -> Result<BatchSummary> {
    let width = n_pairs.saturating_sub(1).to_string().len().max(6);
    let mut summary = BatchSummary {
        pairs: n_pairs,
        ..BatchSummary::default()
    };
    let (mut rl, mut rg) = (Vec::new(), Vec::new());
    for ((i, _), rep) in todo.iter().zip(reports) {
        let o = &mut outcomes[*i];
        match rep {
            Ok(rep) => {
                let name = format!("pair_{i:0width$}");
                record(o, &rep, &mut summary);
                write_pair(&out.join(&name), &rep, o)?;
                o.folder = Some(name);
                let len = |n: &str| rep.method(n).map_or(f64::NAN, |m| m.manifold_length);
                rl.push(len("geodesic") / len("linear"));
                rg.push(len("geodesic") / len("shortest-path"));
            }
            Err(e) => o.reason = Some(e.to_string()),
        }
    }
    let mean = |v: &[f64]| (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64);
    summary.mean_ratio_geodesic_to_linear = mean(&rl);
    summary.mean_ratio_geodesic_to_graph = mean(&rg);
    summary.failed = summary.pairs - summary.planned;
    Ok(summary)
}

fn write_timings(
    out: &Path,
    s: &BatchSummary,
    plan_seconds: f64,
    total_seconds: f64,
) -> Result<()> {
    write_json(
        &out.join("timings.json"),
        &serde_json::json!({
            "plan_seconds": plan_seconds,
            "total_seconds": total_seconds,
            "pairs_per_second": s.planned as f64 / plan_seconds.max(1e-12),
            "pairs_per_second_total": s.planned as f64 / total_seconds.max(1e-12),
            "threads": rayon::current_num_threads(),
        }),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pairs_csv_parses_and_resolves_files() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("pairs.csv");
        std::fs::write(&p, "# a comment\nfrom, to\n12,4000\n\nshape.npy , 7\n").unwrap();
        let v = read_pairs(&p).unwrap();
        assert_eq!(v.len(), 2);
        assert_eq!(
            (v[0].line, v[0].from.as_str(), v[0].to.as_str()),
            (3, "12", "4000")
        );
        assert_eq!(
            v[1].from,
            dir.path().join("shape.npy").display().to_string()
        );
        for (text, needle) in [
            ("12,4000\n", "expected the header 'from,to'"),
            ("from,to\n1,2,3\n", "line 2: expected 2 values"),
            ("from,to\n1,\n", "line 2: empty value"),
            ("from,to\n", "no pairs"),
            ("", "empty"),
        ] {
            std::fs::write(&p, text).unwrap();
            let e = format!("{:#}", read_pairs(&p).unwrap_err());
            assert!(
                e.contains("pairs.csv") && e.contains(needle),
                "{text:?}: {e}"
            );
        }
    }
}
