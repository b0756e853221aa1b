//! The shape features: farthest-point sampling, Chamfer distance, Fourier fit.

use crate::arrays::{self, out, out_i64};
use crate::{bad, compute, err};
use lasesom_features::{
    chamfer as chamfer_one, chamfer_batch, farthest_point_sampling, ChamferMethod, ChamferOptions,
    FourierConfig, Reduction,
};
use pyo3::prelude::*;
use pyo3::types::PyDict;

fn feature_err(e: lasesom_features::FeatureError, what: &str) -> PyErr {
    err(lasesom::Error::from(e).context(what))
}

fn is_float32(obj: &Bound<'_, PyAny>) -> bool {
    obj.getattr("dtype")
        .and_then(|d| d.str().map(|s| s == "float32"))
        .unwrap_or(false)
}

/// Exact farthest-point sampling of `k` of the `(n, 3)` `points`, from index
/// `start`. Returns `(k,)` int64 indices. `precision` (`"float32"` or
/// `"float64"`) is the arithmetic; default the input's dtype.
#[pyfunction]
#[pyo3(signature = (points, k, start = 0, precision = None))]
pub fn fps<'py>(
    py: Python<'py>,
    points: &Bound<'py, PyAny>,
    k: usize,
    start: usize,
    precision: Option<&str>,
) -> PyResult<Bound<'py, PyAny>> {
    let single = is_float32(points);
    let p = arrays::points(points, "points")?;
    let f32 = match precision {
        None => single,
        Some("float32") => true,
        Some("float64") => false,
        Some(o) => {
            return Err(bad(format!(
                "precision={o:?}: expected \"float32\" or \"float64\""
            )))
        }
    };
    let idx = compute(py, || {
        let r = if f32 {
            farthest_point_sampling::<f32>(&p, k, start)
        } else {
            farthest_point_sampling::<f64>(&p, k, start)
        };
        r.map_err(|e| feature_err(e, "fps"))
    })?;
    Ok(out_i64(py, idx.into_iter().map(|i| i as i64).collect()))
}

fn chamfer_options(reduction: &str, method: &str) -> PyResult<ChamferOptions> {
    let reduction = match reduction {
        "sum" => Reduction::Sum,
        "mean" => Reduction::Mean,
        o => {
            return Err(bad(format!(
                "reduction={o:?}: expected \"sum\" (Eq. 3) or \"mean\""
            )))
        }
    };
    let method = match method {
        "auto" => ChamferMethod::Auto,
        "brute-force" => ChamferMethod::BruteForce,
        "kd-tree" => ChamferMethod::KdTree,
        o => {
            return Err(bad(format!(
                "method={o:?}: expected \"auto\", \"brute-force\" or \"kd-tree\""
            )))
        }
    };
    Ok(ChamferOptions { method, reduction })
}

/// Chamfer distance (Eq. 3: the two sums of squared nearest distances; or
/// their means) between clouds `a` `(n, 3)` and `b` `(m, 3)` → float, or
/// between batches `(p, n, 3)` and `(p, m, 3)` → `(p,)`.
#[pyfunction]
#[pyo3(signature = (a, b, reduction = "sum", method = "auto"))]
pub fn chamfer<'py>(
    py: Python<'py>,
    a: &Bound<'py, PyAny>,
    b: &Bound<'py, PyAny>,
    reduction: &str,
    method: &str,
) -> PyResult<Bound<'py, PyAny>> {
    let opts = chamfer_options(reduction, method)?;
    let (sa, one_a) = arrays::shapes(a, "a", false)?;
    let (sb, one_b) = arrays::shapes(b, "b", false)?;
    if one_a != one_b || sa.len() != sb.len() {
        return Err(bad(format!(
            "a and b: give two clouds (points, 3) or two batches of the same length, got {} and {} clouds",
            sa.len(),
            sb.len()
        )));
    }
    let values = compute(py, || {
        let r = if one_a {
            chamfer_one(&sa[0], &sb[0], opts).map(|r| vec![r.value])
        } else {
            chamfer_batch(&sa, &sb, opts).map(|v| v.into_iter().map(|r| r.value).collect())
        };
        r.map_err(|e| feature_err(e, "chamfer"))
    })?;
    if one_a {
        Ok(values[0].into_pyobject(py)?.into_any())
    } else {
        out(py, &[values.len()], values)
    }
}

/// Least-squares 3-D Fourier series of ordered shapes `(q, 3)` / `(p, q, 3)`
/// with `harmonics` harmonics (Eq. 2). `param`: `"chord-length"` or
/// `"uniform"`; `periodic`: `"forth-and-back"` (open bars) or `"closed"`.
/// Returns a dict with `coeffs` `(p, 3m)`, `params` `(p, q)` and the fitted
/// series at the markers' parameters, `fitted` `(p, q, 3)`.
#[pyfunction]
#[pyo3(signature = (shapes, harmonics, param = "chord-length", periodic = "forth-and-back", ridge = 0.0))]
pub fn fourier_fit<'py>(
    py: Python<'py>,
    shapes: &Bound<'py, PyAny>,
    harmonics: usize,
    param: &str,
    periodic: &str,
    ridge: f64,
) -> PyResult<Bound<'py, PyDict>> {
    let cfg = FourierConfig {
        param: crate::model::option(param, "param")?,
        periodic: crate::model::option(periodic, "periodic")?,
        ridge,
        ..FourierConfig::new(harmonics)
    };
    cfg.validate().map_err(|e| feature_err(e, "fourier_fit"))?;
    let (s, _) = arrays::shapes(shapes, "shapes", false)?;
    let q = s[0].len();
    let fit = compute(py, || {
        cfg.fit_batch(&s).map_err(|e| feature_err(e, "fourier_fit"))
    })?;
    let p = s.len();
    let params: Vec<f64> = (0..p).flat_map(|i| fit.params(i).to_vec()).collect();
    let fitted: Vec<f64> = (0..p)
        .flat_map(|i| fit.reconstruct_markers(i).into_iter().flatten())
        .collect();
    let d = PyDict::new(py);
    d.set_item(
        "coeffs",
        out(py, &[fit.coeffs.rows, fit.coeffs.cols], fit.coeffs.data)?,
    )?;
    d.set_item("params", out(py, &[p, q], params)?)?;
    d.set_item("fitted", out(py, &[p, q, 3], fitted)?)?;
    d.set_item("harmonics", harmonics)?;
    d.set_item("coeffs_per_axis", cfg.coeffs_per_axis())?;
    Ok(d)
}
