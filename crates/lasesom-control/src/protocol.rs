//! The JSON Lines protocol between the servo and an external rig.
//!
//! The rig writes one observation per line:
//! `{"markers": [[x,y,z], …], "grippers": [[x,y,z,qw,qx,qy,qz], [x,y,z,qw,qx,qy,qz]]}`
//! (world metres, the model's marker order, `null` for a lost marker; gripper 0
//! holds the end next to marker 0). The servo answers each line with exactly one
//! [`Answer`] line: `{"grippers": […], "status": "move"|"done"|"fail", "step": n,
//! "waypoint": k, "error_mm": e, "reason": "…"}`. A malformed line is answered
//! by `fail` with the reason.

use crate::pose::GripperPose;
use crate::ControlError;
use lasesom_core::Point;
use serde::{Deserialize, Serialize};
use serde_json::Value;

/// One observation of the rig.
#[derive(Clone, Debug, PartialEq)]
pub struct Observation {
    /// Markers (world, m); a lost marker is NaN on all three axes.
    pub markers: Vec<Point>,
    /// The two grippers (unit quaternions, w first).
    pub grippers: [GripperPose; 2],
}

/// What the servo tells the rig.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    /// Move both clamps to the poses, let the object settle, observe again.
    Move,
    /// Within tolerance of the target: stop.
    Done,
    /// Stopped without reaching the target (the reason says why).
    Fail,
}

/// One answer line.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Answer {
    /// Absolute gripper poses to move to (the current ones on `done`/`fail`).
    pub grippers: [GripperPose; 2],
    /// What to do.
    pub status: Status,
    /// Observations answered so far, this one included (1, 2, …).
    pub step: usize,
    /// Index of the waypoint being tracked.
    pub waypoint: usize,
    /// Feature error to that waypoint (mm); `null` before one was measured.
    pub error_mm: Option<f64>,
    /// Why (`explore`, `servo`, `hold`, or the reason of `done`/`fail`).
    pub reason: String,
}

impl Answer {
    /// The answer as one JSON line (no newline).
    pub fn to_line(&self) -> String {
        serde_json::to_string(self).expect("an answer always serialises")
    }
}

/// Largest accepted deviation of a quaternion's norm from 1.
pub const QUAT_NORM_TOL: f64 = 1e-3;

/// Parses one observation line, expecting `points` markers. Lost markers
/// (`null`, or `[null, null, null]`) become NaN; quaternions are normalised.
///
/// # Errors
/// [`ControlError::Protocol`] naming the field and the problem: not JSON, a
/// missing or mistyped field, another number of markers, a non-finite number, a
/// quaternion whose norm is not 1 (within [`QUAT_NORM_TOL`]).
pub fn parse_observation(line: &str, points: usize) -> Result<Observation, ControlError> {
    let bad = |m: String| ControlError::Protocol(m);
    let v: Value =
        serde_json::from_str(line.trim()).map_err(|e| bad(format!("not a JSON object ({e})")))?;
    let obj = v
        .as_object()
        .ok_or_else(|| bad("not a JSON object".into()))?;
    let markers = obj
        .get("markers")
        .ok_or_else(|| bad("no \"markers\" field".into()))?
        .as_array()
        .ok_or_else(|| bad("\"markers\" is not an array".into()))?;
    if markers.len() != points {
        return Err(bad(format!(
            "\"markers\" has {} entries, the model needs {points}",
            markers.len()
        )));
    }
    let markers = markers
        .iter()
        .enumerate()
        .map(|(i, m)| marker(m).map_err(|e| bad(format!("markers[{i}]: {e}"))))
        .collect::<Result<Vec<_>, _>>()?;
    let grippers = obj
        .get("grippers")
        .ok_or_else(|| bad("no \"grippers\" field".into()))?
        .as_array()
        .ok_or_else(|| bad("\"grippers\" is not an array".into()))?;
    if grippers.len() != 2 {
        return Err(bad(format!(
            "\"grippers\" has {} entries, expected 2",
            grippers.len()
        )));
    }
    let g0 = gripper(&grippers[0]).map_err(|e| bad(format!("grippers[0]: {e}")))?;
    let g1 = gripper(&grippers[1]).map_err(|e| bad(format!("grippers[1]: {e}")))?;
    Ok(Observation {
        markers,
        grippers: [g0, g1],
    })
}

fn numbers(v: &Value, n: usize) -> Result<Vec<f64>, String> {
    let a = v
        .as_array()
        .ok_or_else(|| format!("expected an array of {n} numbers"))?;
    if a.len() != n {
        return Err(format!("expected {n} numbers, got {}", a.len()));
    }
    a.iter()
        .map(|x| {
            x.as_f64()
                .filter(|f| f.is_finite())
                .ok_or_else(|| format!("{x} is not a finite number"))
        })
        .collect()
}

fn marker(v: &Value) -> Result<Point, String> {
    if v.is_null() {
        return Ok([f64::NAN; 3]);
    }
    if let Some(a) = v.as_array() {
        if a.len() == 3 && a.iter().all(Value::is_null) {
            return Ok([f64::NAN; 3]);
        }
    }
    let x = numbers(v, 3)?;
    Ok([x[0], x[1], x[2]])
}

fn gripper(v: &Value) -> Result<GripperPose, String> {
    let x = numbers(v, 7)?;
    let n = (x[3] * x[3] + x[4] * x[4] + x[5] * x[5] + x[6] * x[6]).sqrt();
    if (n - 1.0).abs() > QUAT_NORM_TOL {
        return Err(format!(
            "the quaternion [qw, qx, qy, qz] has norm {n:.6}, not 1"
        ));
    }
    Ok([x[0], x[1], x[2], x[3] / n, x[4] / n, x[5] / n, x[6] / n])
}

/// One observation as a line (what a rig writes; NaN markers as `null`).
pub fn observation_line(o: &Observation) -> String {
    let markers: Vec<Value> = o
        .markers
        .iter()
        .map(|m| {
            if m.iter().all(|v| v.is_finite()) {
                serde_json::json!(m)
            } else {
                Value::Null
            }
        })
        .collect();
    serde_json::json!({"markers": markers, "grippers": o.grippers}).to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn obs() -> Observation {
        Observation {
            markers: vec![[0.1, 0.2, 0.3], [f64::NAN; 3], [-0.25, 0.0, 1e-3]],
            grippers: [
                [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0],
                [0.5, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0],
            ],
        }
    }

    #[test]
    fn observation_round_trip() {
        let o = obs();
        let back = parse_observation(&observation_line(&o), 3).unwrap();
        assert_eq!(back.grippers, o.grippers);
        assert_eq!(back.markers[0], o.markers[0]);
        assert!(back.markers[1].iter().all(|v| v.is_nan()));
        assert_eq!(back.markers[2], o.markers[2]);
    }

    #[test]
    fn answer_round_trip() {
        let a = Answer {
            grippers: obs().grippers,
            status: Status::Move,
            step: 3,
            waypoint: 1,
            error_mm: Some(12.5),
            reason: "servo".into(),
        };
        let line = a.to_line();
        assert!(line.contains("\"status\":\"move\""), "{line}");
        let back: Answer = serde_json::from_str(&line).unwrap();
        assert_eq!(back, a);
        let none = Answer {
            error_mm: None,
            ..a
        };
        assert!(none.to_line().contains("\"error_mm\":null"));
    }

    #[test]
    fn malformed_lines_name_the_problem() {
        let g = "[[0,0,0,1,0,0,0],[0.5,0,0,1,0,0,0]]";
        let cases = [
            ("", "not a JSON object"),
            ("{\"markers\": [[0,0,0]", "not a JSON object"),
            ("[1, 2]", "not a JSON object"),
            (&format!("{{\"grippers\": {g}}}"), "no \"markers\""),
            ("{\"markers\": [[0,0,0],[1,0,0]]}", "no \"grippers\""),
            (
                &format!("{{\"markers\": [[0,0,0]], \"grippers\": {g}}}"),
                "has 1 entries, the model needs 2",
            ),
            (
                &format!("{{\"markers\": [[0,0,0],[1,\"a\",0]], \"grippers\": {g}}}"),
                "markers[1]",
            ),
            (
                &format!("{{\"markers\": [[0,0,0],[1,0]], \"grippers\": {g}}}"),
                "expected 3 numbers",
            ),
            (
                &format!("{{\"markers\": 5, \"grippers\": {g}}}"),
                "\"markers\" is not an array",
            ),
            (
                "{\"markers\": [[0,0,0],[1,0,0]], \"grippers\": [[0,0,0,1,0,0,0]]}",
                "has 1 entries, expected 2",
            ),
            (
                "{\"markers\": [[0,0,0],[1,0,0]], \"grippers\": [[0,0,0,1,0,0,0],[0,0,0,2,0,0,0]]}",
                "grippers[1]: the quaternion",
            ),
            (
                "{\"markers\": [[0,0,0],[1,0,0]], \"grippers\": [[0,0,0,1,0,0],[0,0,0,1,0,0,0]]}",
                "grippers[0]: expected 7",
            ),
        ];
        for (line, want) in cases {
            match parse_observation(line, 2) {
                Err(ControlError::Protocol(m)) => {
                    assert!(m.contains(want), "{line:?}: got {m:?}, want {want:?}")
                }
                other => panic!("{line:?}: expected a protocol error, got {other:?}"),
            }
        }
    }

    #[test]
    fn lost_markers_parse_as_nan() {
        let l = "{\"markers\": [null, [null,null,null], [1,2,3]], \"grippers\": [[0,0,0,1,0,0,0],[0,0,0,0,0,0,1]]}";
        let o = parse_observation(l, 3).unwrap();
        assert!(o.markers[0][0].is_nan() && o.markers[1][2].is_nan());
        assert_eq!(o.markers[2], [1.0, 2.0, 3.0]);
    }
}
