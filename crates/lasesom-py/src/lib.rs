//! `lasesom._lasesom`: the compiled half of the Python package `lasesom`.
//!
//! A thin layer over the application API (`lasesom`) and the feature crate:
//! every function converts numpy arrays to the library's types, releases the
//! GIL, makes one library call and converts the result back. Nothing here
//! decides anything about shapes, codes or plans.
//!
//! At the boundary: bad input is a Python exception with the library's message
//! (`ValueError` for bad values, `OSError` for files, `RuntimeError` for a
//! computation that failed), and a Rust panic never reaches Python: every
//! computing call runs under [`compute`], which catches it and raises
//! `RuntimeError` naming it as an internal error.

use pyo3::exceptions::{PyOSError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use std::panic::{catch_unwind, AssertUnwindSafe};

mod arrays;
mod dataset;
mod features;
mod model;
mod train;

/// Runs `f` with the GIL released and any panic turned into `RuntimeError`.
pub(crate) fn compute<T, F>(py: Python<'_>, f: F) -> PyResult<T>
where
    F: FnOnce() -> PyResult<T> + Send,
    T: Send,
{
    py.detach(|| match catch_unwind(AssertUnwindSafe(f)) {
        Ok(r) => r,
        Err(payload) => Err(internal_error(&*payload)),
    })
}

/// The exception for a caught panic.
fn internal_error(payload: &(dyn std::any::Any + Send)) -> PyErr {
    let msg = payload
        .downcast_ref::<&str>()
        .map(|s| (*s).to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".into());
    PyRuntimeError::new_err(format!(
        "lasesom internal error (a bug in lasesom, please report it): {msg}"
    ))
}

/// A library error as a Python exception, by [`lasesom::Error::kind`]: files
/// → `OSError`, a failed computation → `RuntimeError`, bad input →
/// `ValueError`. The message is the library's whole chain (`context: cause`).
pub(crate) fn err(e: impl Into<lasesom::Error>) -> PyErr {
    let e: lasesom::Error = e.into();
    let msg = message(&e);
    match e.kind() {
        lasesom::ErrorKind::Io => PyOSError::new_err(msg),
        lasesom::ErrorKind::Compute => PyRuntimeError::new_err(msg),
        lasesom::ErrorKind::Input => PyValueError::new_err(msg),
    }
}

/// The whole chain of an error, `context: cause: ...`.
pub(crate) fn message(e: &lasesom::Error) -> String {
    let mut msg = e.to_string();
    let mut cause = std::error::Error::source(e);
    while let Some(c) = cause {
        let m = c.to_string();
        if !msg.ends_with(&m) {
            msg.push_str(": ");
            msg.push_str(&m);
        }
        cause = c.source();
    }
    msg
}

/// Bad input found at the boundary.
pub(crate) fn bad(msg: impl Into<String>) -> PyErr {
    PyValueError::new_err(msg.into())
}

/// Checks the panic boundary: panics inside [`compute`] on purpose, so the
/// test suite can see that Python gets `RuntimeError`, never a panic.
#[pyfunction]
fn _panic_boundary_check(py: Python<'_>) -> PyResult<()> {
    compute(py, || -> PyResult<()> {
        panic!("deliberate panic raised by _panic_boundary_check")
    })
}

/// Number of worker threads of the library's pool (`RAYON_NUM_THREADS`, else
/// one per core; read once per process).
#[pyfunction]
fn threads() -> usize {
    rayon::current_num_threads()
}

#[pymodule]
fn _lasesom(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<model::Model>()?;
    m.add_class::<model::Poses>()?;
    m.add_function(wrap_pyfunction!(model::load_model, m)?)?;
    m.add_function(wrap_pyfunction!(dataset::load_dataset, m)?)?;
    m.add_function(wrap_pyfunction!(features::fps, m)?)?;
    m.add_function(wrap_pyfunction!(features::chamfer, m)?)?;
    m.add_function(wrap_pyfunction!(features::fourier_fit, m)?)?;
    m.add_function(wrap_pyfunction!(train::train, m)?)?;
    m.add_function(wrap_pyfunction!(threads, m)?)?;
    m.add_function(wrap_pyfunction!(_panic_boundary_check, m)?)?;
    Ok(())
}
