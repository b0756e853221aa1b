//! `Model`: a loaded checkpoint, and the data set its plans, traversals,
//! classifications and traces run on (loaded and encoded once, at the first
//! call that needs it).

use crate::arrays::{self, out, out_mat, out_rows};
use crate::{bad, compute, err};
use lasesom::{InputOptions, Loaded};
use lasesom::{PlanInput, Planned};
use lasesom_core::Mat;
use lasesom_features::Pose;
use lasesom_planning::PlanConfig;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

/// Wrapped types are shared between Python threads: checked here.
const _: () = {
    const fn send_sync<T: Send + Sync>() {}
    send_sync::<Model>();
    send_sync::<Poses>();
};

/// Parses a kebab-case option the way the library's config files spell it.
pub(crate) fn option<T: serde::de::DeserializeOwned>(value: &str, what: &str) -> PyResult<T> {
    serde_json::from_value(serde_json::Value::String(value.to_string()))
        .map_err(|e| bad(format!("{what}={value:?}: {e}")))
}

/// A trained model (PCA, marker AE or PointNet AE) loaded from its checkpoint
/// folder. Shapes are in metres: `(points, 3)` or `(shapes, points, 3)`,
/// float32 or float64; codes are `(k,)` or `(n, k)`. Results are float64.
#[pyclass(frozen, module = "lasesom._lasesom")]
pub struct Model {
    dir: PathBuf,
    model: lasesom::Model,
    inputs: InputOptions,
    data_dir: Mutex<Option<PathBuf>>,
    loaded: Mutex<Option<Arc<Loaded>>>,
}

/// World poses of encoded shapes (`x_world = s·R·x_model + t`), as returned by
/// `Model.encode(..., return_poses=True)` and taken by `Model.decode`.
#[pyclass(frozen, module = "lasesom._lasesom")]
pub struct Poses {
    poses: Vec<Pose>,
}

#[pymethods]
impl Poses {
    fn __len__(&self) -> usize {
        self.poses.len()
    }

    /// `(n, 4, 4)` homogeneous matrices `[[s·R, t], [0, 1]]`.
    #[getter]
    fn matrices<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let mut v = Vec::with_capacity(16 * self.poses.len());
        for p in &self.poses {
            for i in 0..3 {
                v.extend((0..3).map(|j| p.scale * p.rotation[i][j]));
                v.push(p.translation[i]);
            }
            v.extend([0.0, 0.0, 0.0, 1.0]);
        }
        out(py, &[self.poses.len(), 4, 4], v)
    }

    /// `(n,)` scales (the shape's length over the model's canonical length).
    #[getter]
    fn scales<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        out(
            py,
            &[self.poses.len()],
            self.poses.iter().map(|p| p.scale).collect(),
        )
    }

    fn __repr__(&self) -> String {
        format!("Poses({} poses)", self.poses.len())
    }
}

/// Loads a checkpoint folder (`model.json`, weights, `latent.npy`, ...).
///
/// `data` is the data set that plans and the other data-set calls use (default:
/// the bundled set for the model's kind); `missing` is the missing-marker
/// policy (`"error"`, `"drop"`, `"fill"`), as `lasesom-plan --missing`.
#[pyfunction]
#[pyo3(signature = (path, data = None, missing = "error"))]
pub fn load_model(
    py: Python<'_>,
    path: PathBuf,
    data: Option<PathBuf>,
    missing: &str,
) -> PyResult<Model> {
    let inputs = InputOptions {
        missing: option(missing, "missing")?,
    };
    let model = compute(py, || {
        lasesom::Model::load(&path, inputs.missing).map_err(err)
    })?;
    Ok(Model {
        dir: path,
        model,
        inputs,
        data_dir: Mutex::new(data),
        loaded: Mutex::new(None),
    })
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

impl Model {
    /// The loaded and encoded data set (loaded at the first call).
    fn loaded(&self) -> PyResult<Arc<Loaded>> {
        let mut slot = lock(&self.loaded);
        if let Some(l) = slot.as_ref() {
            return Ok(Arc::clone(l));
        }
        let dir = match lock(&self.data_dir).clone() {
            Some(d) => d,
            None => lasesom::default_data_for(&self.dir).map_err(err)?,
        };
        let l = Arc::new(lasesom::load(&self.dir, &dir, &self.inputs).map_err(err)?);
        *lock(&self.data_dir) = Some(dir);
        *slot = Some(Arc::clone(&l));
        Ok(l)
    }

    fn plan_config(
        steps: usize,
        k: usize,
        edge: &str,
        refine: &str,
        seed: u64,
    ) -> PyResult<PlanConfig> {
        let edge = option(edge, "edge")?;
        let refine = option(refine, "refine")?;
        lasesom::plan_config(steps, k, edge, refine, seed).map_err(err)
    }
}

/// A start or target: a data-set index or a shape array.
fn plan_input(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<PlanInput> {
    if let Ok(i) = obj.extract::<i64>() {
        return usize::try_from(i)
            .map(PlanInput::Index)
            .map_err(|_| bad(format!("{what}: index {i} is negative")));
    }
    Ok(PlanInput::Shape(arrays::points(obj, what)?))
}

/// A plan as a dict: `methods` → {name: {codes, shapes, length, ...}}, plus the
/// whole report (JSON-like) and the placement.
fn planned_dict<'py>(py: Python<'py>, p: Planned) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let methods = PyDict::new(py);
    for m in &p.report.methods {
        let md = PyDict::new(py);
        md.set_item("codes", out_mat(py, m.codes.clone(), false)?)?;
        md.set_item("shapes", out_rows(py, m.decoded.clone())?)?;
        md.set_item("length", m.manifold_length)?;
        md.set_item("energy", m.energy)?;
        md.set_item("latent_length", m.latent_length)?;
        md.set_item("classes", m.classes.clone())?;
        methods.set_item(&m.method, md)?;
    }
    d.set_item("methods", methods)?;
    let mut report = serde_json::to_value(&p.report).map_err(|e| bad(e.to_string()))?;
    if let Some(ms) = report.get_mut("methods").and_then(|m| m.as_array_mut()) {
        for m in ms.iter_mut().filter_map(|m| m.as_object_mut()) {
            m.remove("codes");
            m.remove("decoded");
        }
    }
    d.set_item("report", json(py, &report)?)?;
    d.set_item("placement", json(py, &p.placement)?)?;
    d.set_item("input_checks", json(py, &p.input_checks)?)?;
    d.set_item("far_off_code", p.far_off_code)?;
    Ok(d)
}

/// A serialisable value as Python objects (through `json.loads`).
pub(crate) fn json<'py, T: serde::Serialize + ?Sized>(
    py: Python<'py>,
    v: &T,
) -> PyResult<Bound<'py, PyAny>> {
    let s = serde_json::to_string(v).map_err(|e| bad(e.to_string()))?;
    py.import("json")?.call_method1("loads", (s,))
}

/// An output folder for a data-set call: the caller's, or a temporary one
/// that is removed afterwards.
fn out_dir(out: Option<PathBuf>) -> PyResult<(PathBuf, Option<tempfile::TempDir>)> {
    match out {
        Some(o) => {
            lasesom::prepare_out_dir(&o).map_err(err)?;
            Ok((o, None))
        }
        None => {
            let t = tempfile::tempdir().map_err(|e| {
                pyo3::exceptions::PyOSError::new_err(format!("temporary folder: {e}"))
            })?;
            Ok((t.path().to_path_buf(), Some(t)))
        }
    }
}

#[pymethods]
impl Model {
    /// `"pca"`, `"marker-ae"` or `"pointnet-ae"`.
    #[getter]
    fn kind(&self) -> String {
        self.model.kind().to_string()
    }

    /// Size `k` of the codes.
    #[getter]
    fn latent_dim(&self) -> usize {
        self.model.latent_dim()
    }

    /// Points per decoded shape.
    #[getter]
    fn points(&self) -> usize {
        self.model.output_points()
    }

    /// `"markers"` (ordered markers) or `"cloud"` (unordered points).
    #[getter]
    fn shape_kind(&self) -> PyResult<String> {
        let v = serde_json::to_value(self.model.shape_kind()).map_err(err)?;
        Ok(v.as_str().unwrap_or("?").to_lowercase())
    }

    /// The frame decoded shapes are in (the model frame).
    #[getter]
    fn frame(&self) -> String {
        self.model.latent_model().frame()
    }

    /// The checkpoint folder.
    #[getter]
    fn path(&self) -> PathBuf {
        self.dir.clone()
    }

    /// The data set of plans and the other data-set calls (`None` until chosen:
    /// the bundled set for the model's kind is loaded at the first such call).
    #[getter]
    fn data_dir(&self) -> Option<PathBuf> {
        lock(&self.data_dir).clone()
    }

    fn __repr__(&self) -> String {
        format!(
            "Model(kind={:?}, latent_dim={}, path={:?})",
            self.kind(),
            self.latent_dim(),
            self.dir.display().to_string()
        )
    }

    /// Encodes shapes (world frame, metres): `(points, 3)` → `(k,)`,
    /// `(p, points, 3)` → `(p, k)`. With `return_poses=True` also the world
    /// poses (`Poses`), which `decode` puts back.
    #[pyo3(signature = (shapes, return_poses = false))]
    fn encode<'py>(
        &self,
        py: Python<'py>,
        shapes: &Bound<'py, PyAny>,
        return_poses: bool,
    ) -> PyResult<Bound<'py, PyAny>> {
        let (s, single) = arrays::shapes(shapes, "shapes", true)?;
        let enc = compute(py, || self.model.encode(&s).map_err(err))?;
        let (z, poses) = (enc.codes, return_poses.then_some(enc.poses));
        let codes = out_mat(py, z, single)?;
        match poses {
            None => Ok(codes),
            Some(poses) => {
                let p = Bound::new(py, Poses { poses })?;
                Ok((codes, p).into_pyobject(py)?.into_any())
            }
        }
    }

    /// Decodes codes `(k,)` / `(n, k)` to shapes `(points, 3)` / `(n, points, 3)`:
    /// in the model frame, or in the world when `poses` (one per code, from
    /// `encode(..., return_poses=True)`) are given.
    #[pyo3(signature = (codes, poses = None))]
    fn decode<'py>(
        &self,
        py: Python<'py>,
        codes: &Bound<'py, PyAny>,
        poses: Option<PyRef<'py, Poses>>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let (z, single) = arrays::codes(codes, "codes")?;
        let poses: Option<Vec<Pose>> = poses.map(|p| p.poses.clone());
        let dec = compute(py, || self.model.decode(&z, poses.as_deref()).map_err(err))?;
        if single {
            let q = dec.shapes.cols / 3;
            return arrays::out(py, &[q, 3], dec.shapes.data);
        }
        out_rows(py, dec.shapes)
    }

    /// The decoder's Jacobian `∂g/∂z` (model frame, metres per latent unit):
    /// `(k,)` → `(3·points, k)`, `(n, k)` → `(n, 3·points, k)`; rows are
    /// `x0, y0, z0, x1, ...`.
    fn jacobian<'py>(
        &self,
        py: Python<'py>,
        codes: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let (z, single) = arrays::codes(codes, "codes")?;
        let js = compute(py, || self.model.jacobian(&z).map_err(err))?;
        stack(py, js, single)
    }

    /// The pull-back metric `G(z) = JᵀJ`: `(k,)` → `(k, k)`, `(n, k)` → `(n, k, k)`.
    fn metric<'py>(
        &self,
        py: Python<'py>,
        codes: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let (z, single) = arrays::codes(codes, "codes")?;
        let gs = compute(py, || self.model.metric(&z).map_err(err))?;
        stack(py, gs, single)
    }

    /// Plans from `start` to `target` (Algorithm 3, as `lasesom-plan plan`):
    /// each a data-set index or a shape `(points, 3)` in the world. Returns a
    /// dict (wrapped by `lasesom.Plan` in Python).
    #[pyo3(signature = (start, target, steps = 20, k = 12, edge = "euclidean", refine = "auto", seed = 0))]
    #[allow(clippy::too_many_arguments)]
    fn _plan<'py>(
        &self,
        py: Python<'py>,
        start: &Bound<'py, PyAny>,
        target: &Bound<'py, PyAny>,
        steps: usize,
        k: usize,
        edge: &str,
        refine: &str,
        seed: u64,
    ) -> PyResult<Bound<'py, PyDict>> {
        let cfg = Self::plan_config(steps, k, edge, refine, seed)?;
        let (a, b) = (plan_input(start, "start")?, plan_input(target, "target")?);
        let planned = compute(py, || {
            let l = self.loaded()?;
            lasesom::plan_inputs(&l, &a, &b, &cfg).map_err(err)
        })?;
        planned_dict(py, planned)
    }

    /// Plans many pairs with one kNN graph and the lock-step batch solver (as
    /// `lasesom-plan batch`): `pairs` is an `(n, 2)` integer array of data-set
    /// indices or a list of `(start, target)`. Returns a list of dicts, or of
    /// error messages for the pairs that failed.
    #[pyo3(signature = (pairs, steps = 20, k = 12, edge = "euclidean", refine = "auto", seed = 0, block = 64))]
    #[allow(clippy::too_many_arguments)]
    fn _plan_batch<'py>(
        &self,
        py: Python<'py>,
        pairs: &Bound<'py, PyAny>,
        steps: usize,
        k: usize,
        edge: &str,
        refine: &str,
        seed: u64,
        block: usize,
    ) -> PyResult<Bound<'py, PyList>> {
        let cfg = Self::plan_config(steps, k, edge, refine, seed)?;
        let mut todo = Vec::new();
        for (i, pair) in pairs.try_iter()?.enumerate() {
            let pair = pair?;
            let two: Vec<Bound<'py, PyAny>> = pair.extract().unwrap_or_default();
            let [a, b] = two.as_slice() else {
                return Err(bad(format!("pairs[{i}]: expected a (start, target) pair")));
            };
            todo.push((
                plan_input(a, &format!("pairs[{i}] start"))?,
                plan_input(b, &format!("pairs[{i}] target"))?,
            ));
        }
        if todo.is_empty() {
            return Err(bad("pairs: no pairs given"));
        }
        let results = compute(py, || {
            let l = self.loaded()?;
            lasesom::plan_input_pairs(&l, &todo, &cfg, block, &mut |_| {}).map_err(err)
        })?;
        let list = PyList::empty(py);
        for r in results {
            match r {
                Ok(p) => list.append(planned_dict(py, p)?)?,
                Err(e) => list.append(crate::message(&e))?,
            }
        }
        Ok(list)
    }

    /// Semantic feature analysis (Algorithm 2, as `lasesom-plan semantic`):
    /// every latent dimension walked both ways from `start` (a data-set index;
    /// default the shape closest to the mean code). Returns a dict with
    /// `shapes` `(dims, 2, steps, points, 3)` (model frame), `codes`
    /// `(dims, 2, steps, k)` and the report; `out` also gets the command's files.
    #[pyo3(signature = (start = None, delta = None, steps = 10, seed = 0, out = None))]
    fn semantic<'py>(
        &self,
        py: Python<'py>,
        start: Option<usize>,
        delta: Option<f64>,
        steps: usize,
        seed: u64,
        out: Option<PathBuf>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let t = compute(py, || {
            let l = self.loaded()?;
            let (dir, _tmp) = out_dir(out)?;
            let job = lasesom::SemanticJob {
                inputs: self.inputs,
                model: self.dir.clone(),
                data: l.data.dir.clone(),
                from: start.map(|s| s.to_string()),
                delta,
                steps,
                out: dir.clone(),
                seed,
            };
            lasesom::semantic_loaded(&l, &job, &dir).map_err(err)
        })?;
        let d = PyDict::new(py);
        let [dims, two, s, dd] = t.shapes_shape();
        let cs = t.codes_shape();
        d.set_item(
            "shapes",
            arrays::out(py, &[dims, two, s, dd / 3, 3], t.shapes.clone())?,
        )?;
        d.set_item("codes", arrays::out(py, &cs, t.codes.clone())?)?;
        d.set_item("start_code", t.z0.clone())?;
        d.set_item("start_shape", arrays::out(py, &[dd / 3, 3], t.raw.clone())?)?;
        d.set_item("dims", t.dims.clone())?;
        d.set_item("delta", t.delta)?;
        d.set_item("refined", t.refined)?;
        d.set_item("info", json(py, &t.info)?)?;
        d.set_item("frame", self.model.latent_model().frame())?;
        Ok(d)
    }

    /// kNN cross-validation in the feature and the latent space (as
    /// `lasesom-plan classify`), random stratified folds and, when the data set
    /// has groups, group folds. Returns the report as a dict.
    #[pyo3(signature = (k = None, folds = 5, seed = 0, out = None))]
    fn classify<'py>(
        &self,
        py: Python<'py>,
        k: Option<Vec<usize>>,
        folds: usize,
        seed: u64,
        out: Option<PathBuf>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let k_values = k.unwrap_or_else(|| (1..=30).collect());
        let c = compute(py, || {
            let l = self.loaded()?;
            let (dir, _tmp) = out_dir(out)?;
            let job = lasesom::ClassifyJob {
                inputs: self.inputs,
                model: self.dir.clone(),
                data: l.data.dir.clone(),
                folds,
                k_values,
                seed,
                out: dir.clone(),
            };
            lasesom::classify_loaded(&l, &job, &dir).map_err(err)
        })?;
        json(py, &c)
    }

    /// Semantic deformation trace: classifies every frame of `trajectory`
    /// (`(t, points, 3)`, world frame; default the data set's recorded one with
    /// its labels, as `lasesom-plan trace`) against the data set's labels with
    /// kNN `k`. `labels` are the frames' own labels (for the agreement).
    #[pyo3(signature = (trajectory = None, k = 12, labels = None))]
    fn trace<'py>(
        &self,
        py: Python<'py>,
        trajectory: Option<&Bound<'py, PyAny>>,
        k: usize,
        labels: Option<Vec<usize>>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let frames = match trajectory {
            Some(t) => Some(arrays::shapes(t, "trajectory", true)?.0),
            None => None,
        };
        let (rep, z, far) = compute(py, || {
            let l = self.loaded()?;
            match &frames {
                Some(f) => lasesom::trace_shapes(&l, f, k, labels.as_deref()).map_err(err),
                None => {
                    let t = l.data.trajectory.as_ref().ok_or_else(|| {
                        bad(format!(
                            "data set {} has no trajectory (traj_shapes.npy): give one",
                            l.data.dir.display()
                        ))
                    })?;
                    let own = labels.as_deref().or(t.labels.as_deref());
                    lasesom::trace_shapes(&l, &t.shapes, k, own).map_err(err)
                }
            }
        })?;
        let d = json(py, &rep)?;
        d.set_item("codes", out_mat(py, z, false)?)?;
        d.set_item("far_off_frames", far)?;
        Ok(d)
    }
}

/// Matrices of one size as `(n, rows, cols)`, or `(rows, cols)` when `single`.
fn stack<'py>(py: Python<'py>, ms: Vec<Mat>, single: bool) -> PyResult<Bound<'py, PyAny>> {
    let (r, c) = ms.first().map_or((0, 0), |m| (m.rows, m.cols));
    let n = ms.len();
    let data: Vec<f64> = ms.into_iter().flat_map(|m| m.data).collect();
    if single {
        out(py, &[r, c], data)
    } else {
        out(py, &[n, r, c], data)
    }
}
