//! numpy arrays in and out: float32 or float64 of any layout in (copied, so
//! non-contiguous and reversed views are fine), float64 C-order arrays out.

use crate::bad;
use lasesom_core::{Mat, Shape};
use numpy::ndarray::{ArrayD, IxDyn};
use numpy::{IntoPyArray, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;

/// An array read from Python: its shape and its values in C order.
pub(crate) struct Array {
    pub shape: Vec<usize>,
    pub data: Vec<f64>,
}

fn shape_str(shape: &[usize]) -> String {
    let parts: Vec<String> = shape.iter().map(ToString::to_string).collect();
    match parts.len() {
        1 => format!("({},)", parts[0]),
        _ => format!("({})", parts.join(", ")),
    }
}

/// Reads a float32/float64 array (a list of floats is turned into one first);
/// `what` names it in messages.
pub(crate) fn read(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<Array> {
    if let Ok(a) = obj.extract::<PyReadonlyArrayDyn<'_, f64>>() {
        return Ok(Array {
            shape: a.shape().to_vec(),
            data: a.as_array().iter().copied().collect(),
        });
    }
    if let Ok(a) = obj.extract::<PyReadonlyArrayDyn<'_, f32>>() {
        return Ok(Array {
            shape: a.shape().to_vec(),
            data: a.as_array().iter().map(|&v| f64::from(v)).collect(),
        });
    }
    let np = obj.py().import("numpy")?;
    if obj.is_instance(&np.getattr("ndarray")?)? {
        let dtype = obj.getattr("dtype")?.str()?.to_string();
        return Err(bad(format!(
            "{what}: dtype {dtype}, expected float32 or float64"
        )));
    }
    let converted = np
        .call_method1("asarray", (obj,))
        .map_err(|e| bad(format!("{what}: not an array of numbers: {e}")))?;
    let kind = converted.getattr("dtype")?.getattr("kind")?.to_string();
    if kind != "f" {
        let dtype = converted.getattr("dtype")?.str()?.to_string();
        return Err(bad(format!(
            "{what}: holds {dtype} values, expected float32 or float64 (give floats)"
        )));
    }
    read(&converted, what)
}

/// Finds the first non-finite value and names its index.
pub(crate) fn check_finite(a: &Array, what: &str) -> PyResult<()> {
    let Some(flat) = a.data.iter().position(|v| !v.is_finite()) else {
        return Ok(());
    };
    let mut idx = Vec::with_capacity(a.shape.len());
    let mut rest = flat;
    for d in a.shape.iter().rev() {
        idx.push(rest % d.max(&1));
        rest /= d.max(&1);
    }
    idx.reverse();
    Err(bad(format!(
        "{what}: non-finite value {} at index {}",
        a.data[flat],
        shape_str(&idx).replace(",)", ")")
    )))
}

/// Shapes: `(points, 3)` (one shape; the flag says so) or `(shapes, points, 3)`.
pub(crate) fn shapes(
    obj: &Bound<'_, PyAny>,
    what: &str,
    finite: bool,
) -> PyResult<(Vec<Shape>, bool)> {
    let a = read(obj, what)?;
    let (p, n, single) = match a.shape.as_slice() {
        [n, 3] => (1, *n, true),
        [p, n, 3] => (*p, *n, false),
        [.., d] if a.shape.len() == 2 || a.shape.len() == 3 => {
            return Err(bad(format!(
                "{what}: last axis has {d} values, expected 3 (x, y, z); got shape {}",
                shape_str(&a.shape)
            )))
        }
        s => {
            return Err(bad(format!(
            "{what}: expected an array of shape (points, 3) or (shapes, points, 3), got shape {}",
            shape_str(s)
        )))
        }
    };
    if p == 0 || n == 0 {
        return Err(bad(format!(
            "{what}: empty array of shape {}",
            shape_str(&a.shape)
        )));
    }
    if finite {
        check_finite(&a, what)?;
    }
    let out = a
        .data
        .chunks_exact(3 * n)
        .map(|s| s.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect())
        .collect();
    Ok((out, single))
}

/// A single cloud or marker set `(points, 3)`.
pub(crate) fn points(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<Shape> {
    match shapes(obj, what, false)? {
        (mut s, true) => Ok(s.remove(0)),
        (s, false) => Err(bad(format!(
            "{what}: expected one array of shape (points, 3), got {} shapes",
            s.len()
        ))),
    }
}

/// Codes: `(k,)` (one code; the flag says so) or `(n, k)`; the library checks
/// their width and values.
pub(crate) fn codes(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<(Mat, bool)> {
    let a = read(obj, what)?;
    let (rows, cols, single) = match a.shape.as_slice() {
        [c] => (1, *c, true),
        [r, c] => (*r, *c, false),
        s => {
            return Err(bad(format!(
                "{what}: expected an array of shape (k,) or (codes, k), got shape {}",
                shape_str(s)
            )))
        }
    };
    if rows == 0 {
        return Err(bad(format!(
            "{what}: no codes (shape {})",
            shape_str(&a.shape)
        )));
    }
    let m = Mat::new(rows, cols, a.data).map_err(|e| bad(format!("{what}: {e}")))?;
    Ok((m, single))
}

/// A float64 numpy array of `shape` holding `data` (C order).
pub(crate) fn out<'py>(
    py: Python<'py>,
    shape: &[usize],
    data: Vec<f64>,
) -> PyResult<Bound<'py, PyAny>> {
    let a = ArrayD::from_shape_vec(IxDyn(shape), data)
        .map_err(|e| pyo3::exceptions::PyRuntimeError::new_err(e.to_string()))?;
    Ok(a.into_pyarray(py).into_any())
}

/// An int64 numpy array.
pub(crate) fn out_i64<'py>(py: Python<'py>, data: Vec<i64>) -> Bound<'py, PyAny> {
    data.into_pyarray(py).into_any()
}

/// A matrix as `(rows, cols)`, or as `(cols,)` when `single`.
pub(crate) fn out_mat<'py>(py: Python<'py>, m: Mat, single: bool) -> PyResult<Bound<'py, PyAny>> {
    if single {
        out(py, &[m.cols], m.data)
    } else {
        out(py, &[m.rows, m.cols], m.data)
    }
}

/// Shapes as `(p, points, 3)`, or `(points, 3)` when `single`.
pub(crate) fn out_shapes<'py>(
    py: Python<'py>,
    shapes: Vec<Shape>,
    single: bool,
) -> PyResult<Bound<'py, PyAny>> {
    let n = shapes.first().map_or(0, Vec::len);
    let p = shapes.len();
    let data: Vec<f64> = shapes.into_iter().flatten().flatten().collect();
    if single {
        out(py, &[n, 3], data)
    } else {
        out(py, &[p, n, 3], data)
    }
}

/// Flattened shape rows (`rows × 3q`) as `(rows, q, 3)`.
pub(crate) fn out_rows<'py>(py: Python<'py>, m: Mat) -> PyResult<Bound<'py, PyAny>> {
    out(py, &[m.rows, m.cols / 3, 3], m.data)
}
