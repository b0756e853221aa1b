//! `load_dataset`: a data-set folder as numpy arrays.

use crate::arrays::{out_i64, out_shapes};
use crate::model::option;
use crate::{compute, err};
use lasesom_core::ShapeKind;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use std::path::PathBuf;

/// Loads and validates a data-set folder (as the commands do, under the
/// missing-marker policy `missing`). Returns a dict: `kind`, `shapes`
/// (`(p, q, 3)` for markers; a list of `(nᵢ, 3)` arrays for clouds),
/// `labels`, `groups`, `classes`, `trajectory` (dict or `None`), `missing`.
#[pyfunction]
#[pyo3(signature = (path, missing = "error"))]
pub fn load_dataset<'py>(
    py: Python<'py>,
    path: PathBuf,
    missing: &str,
) -> PyResult<Bound<'py, PyDict>> {
    let policy = option(missing, "missing")?;
    let (ds, report) = compute(py, || {
        lasesom::load_dataset(&path, policy, None).map_err(err)
    })?;
    let d = PyDict::new(py);
    d.set_item("path", ds.dir.clone())?;
    let markers = ds.kind == ShapeKind::Markers;
    d.set_item("kind", if markers { "markers" } else { "cloud" })?;
    if markers {
        d.set_item("shapes", out_shapes(py, ds.shapes.clone(), false)?)?;
    } else {
        let list = PyList::empty(py);
        for s in &ds.shapes {
            list.append(out_shapes(py, vec![s.clone()], true)?)?;
        }
        d.set_item("shapes", list)?;
    }
    let ints = |v: &Option<Vec<usize>>| -> Option<Vec<i64>> {
        v.as_ref().map(|v| v.iter().map(|&x| x as i64).collect())
    };
    d.set_item("labels", ints(&ds.labels).map(|v| out_i64(py, v)))?;
    d.set_item("groups", ds.groups.clone().map(|v| out_i64(py, v)))?;
    d.set_item("classes", ds.classes.clone())?;
    d.set_item("frame_names", ds.frame_names.clone())?;
    d.set_item("fingerprint", ds.fingerprint())?;
    match &ds.trajectory {
        Some(t) => {
            let td = PyDict::new(py);
            td.set_item("shapes", out_shapes(py, t.shapes.clone(), false)?)?;
            td.set_item("labels", ints(&t.labels).map(|v| out_i64(py, v)))?;
            td.set_item("episode", ints(&t.episode).map(|v| out_i64(py, v)))?;
            d.set_item("trajectory", td)?;
        }
        None => d.set_item("trajectory", py.None())?,
    }
    d.set_item("missing", crate::model::json(py, &report)?)?;
    Ok(d)
}
