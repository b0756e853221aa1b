//! Arc-length (cumulative chord-length) parametrisation of ordered markers.
//!
//! The paper's parameter `l` of Eq. 2 runs along the length of the object. For
//! ordered markers `x_0 … x_{q-1}` the standard discrete stand-in is the cumulative
//! chord length `s_j = Σ_{i<j} ‖x_{i+1} − x_i‖`, normalised by the total length:
//!
//! * **open** curve (a bar): `l_j = s_j / s_{q-1}`, so `l_0 = 0` and `l_{q-1} = 1`;
//! * **closed** curve (a loop): the closing chord `x_{q-1} → x_0` is added to the total
//!   `L`, and `l_j = s_j / L ∈ [0, 1)` (the anchors' convention, `bench_fourier.py`).

use crate::error::{check_finite, FeatureError, Result};
use lasesom_core::Point;

fn dist(a: &Point, b: &Point) -> f64 {
    let dx = a[0] - b[0];
    let dy = a[1] - b[1];
    let dz = a[2] - b[2];
    (dx * dx + dy * dy + dz * dz).sqrt()
}

/// Un-normalised cumulative chord length `s_j` (metres), `s_0 = 0`.
///
/// # Shapes
/// `points` is `q × 3`; the result has `q` entries.
pub fn cumulative_chord_length(points: &[Point]) -> Vec<f64> {
    let mut out = Vec::with_capacity(points.len());
    let mut s = 0.0;
    for (j, p) in points.iter().enumerate() {
        if j > 0 {
            s += dist(&points[j - 1], p);
        }
        out.push(s);
    }
    out
}

/// Total length of the polyline, including the closing chord when `closed`.
pub fn polyline_length(points: &[Point], closed: bool) -> f64 {
    let open: f64 = points.windows(2).map(|w| dist(&w[0], &w[1])).sum();
    match (closed, points.first(), points.last()) {
        (true, Some(f), Some(l)) if points.len() > 1 => open + dist(l, f),
        _ => open,
    }
}

/// Normalised chord-length parameters `l_j` (see the module docs for open/closed).
///
/// # Shapes
/// `points` is `q × 3`; the result has `q` entries in `[0, 1]` (open) or `[0, 1)` (closed).
///
/// # Errors
/// [`FeatureError::Empty`] for no markers, [`FeatureError::NonFinite`] for NaN/Inf, and
/// [`FeatureError::DegenerateCurve`] when the total length is zero (all markers coincide,
/// including a single marker).
pub fn chord_length_params(points: &[Point], closed: bool) -> Result<Vec<f64>> {
    if points.is_empty() {
        return Err(FeatureError::Empty {
            what: "chord_length_params".into(),
        });
    }
    check_finite("chord_length_params", points)?;
    let total = polyline_length(points, closed);
    if total <= 0.0 || !total.is_finite() {
        return Err(FeatureError::DegenerateCurve {
            what: "chord_length_params".into(),
        });
    }
    let mut l = cumulative_chord_length(points);
    for v in &mut l {
        *v /= total;
    }
    if !closed {
        // exactly 1 at the far end, whatever the rounding of the running sum
        if let Some(last) = l.last_mut() {
            *last = 1.0;
        }
    }
    Ok(l)
}

/// Uniform parameters for `q` markers: `j / (q − 1)` (open, `[0, 1]`) or `j / q` (closed,
/// `[0, 1)`). A single open marker gets `l = 0`.
pub fn uniform_params(q: usize, closed: bool) -> Vec<f64> {
    if closed {
        (0..q).map(|j| j as f64 / q as f64).collect()
    } else if q <= 1 {
        vec![0.0; q]
    } else {
        (0..q).map(|j| j as f64 / (q - 1) as f64).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn open_and_closed_params_of_a_square() {
        let sq = vec![
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [1.0, 1.0, 0.0],
            [0.0, 1.0, 0.0],
        ];
        assert_eq!(
            chord_length_params(&sq, false).unwrap(),
            vec![0.0, 1.0 / 3.0, 2.0 / 3.0, 1.0]
        );
        assert_eq!(
            chord_length_params(&sq, true).unwrap(),
            vec![0.0, 0.25, 0.5, 0.75]
        );
        assert_eq!(polyline_length(&sq, true), 4.0);
        assert_eq!(cumulative_chord_length(&sq), vec![0.0, 1.0, 2.0, 3.0]);
    }

    #[test]
    fn uneven_spacing_follows_length() {
        let pts = vec![[0.0, 0.0, 0.0], [3.0, 0.0, 0.0], [3.0, 4.0, 0.0]];
        assert_eq!(
            chord_length_params(&pts, false).unwrap(),
            vec![0.0, 3.0 / 7.0, 1.0]
        );
    }

    #[test]
    fn degenerate_and_bad_input_are_errors() {
        let same = vec![[1.0, 2.0, 3.0]; 4];
        let e = chord_length_params(&same, false).unwrap_err();
        assert!(e.to_string().contains("zero chord length"), "{e}");
        assert!(matches!(
            chord_length_params(&[], false),
            Err(FeatureError::Empty { .. })
        ));
        let bad = vec![[0.0, 0.0, 0.0], [f64::NAN, 0.0, 0.0]];
        assert_eq!(
            chord_length_params(&bad, false).unwrap_err(),
            FeatureError::NonFinite {
                what: "chord_length_params".into(),
                index: 1,
                axis: 0
            }
        );
    }

    #[test]
    fn uniform_grids() {
        assert_eq!(uniform_params(5, false), vec![0.0, 0.25, 0.5, 0.75, 1.0]);
        assert_eq!(uniform_params(4, true), vec![0.0, 0.25, 0.5, 0.75]);
        assert_eq!(uniform_params(1, false), vec![0.0]);
    }
}
