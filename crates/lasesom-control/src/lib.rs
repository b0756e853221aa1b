//! Shape servoing of a bar held by two grippers, in the latent space of a
//! learned shape model.
//!
//! A user gives the current markers and a sequence of world-frame waypoint
//! shapes (a geodesic plan put back into the world, or only the target); the
//! servo answers each observation with the next absolute gripper poses until
//! the bar has the target shape. The object is unknown: the deformation
//! Jacobian `J = ∂s/∂u` of the feature `s` with respect to the twelve gripper
//! DoFs `u` (per gripper a world-frame translation and rotation vector,
//! `p ← p + δp`, `q ← exp(δθ)·q`) is estimated online.
//!
//! * **Feedback feature** ([`feature`]): the decoded shape of the observed
//!   markers' latent code, placed at their observed pose
//!   ([`LatentFeedback`]), or the raw markers ([`MarkerFeedback`]). A latent
//!   code alone is pose-free (the models remove the rig pose and the bar's
//!   length before encoding), so it cannot steer where the bar is; both
//!   features are therefore world-frame shapes. Chosen by measurement on the
//!   tier benchmark (`docs/servo.md`): the decoded feature drives the
//!   Jacobian (exploration and Broyden updates; the decoder projects the
//!   marker noise onto the model's few latent dimensions, so the finite
//!   differences learn less noise) and the intermediate waypoints (decoded
//!   shapes, compared with decoded shapes); the target itself is tracked on
//!   the observed markers ([`ServoConfig::raw_final`]). Decoded all the way,
//!   the servo stops within `tol_mm` of the *decoded* target and keeps the
//!   model's reconstruction error (tier 1: median final noise-free error
//!   7.1 mm, 87 %); with the markers on the last waypoint 4.0 mm, 90 %. The
//!   decoded code is also checked against the training codes: a bar driven
//!   off the learned manifold stops the servo as *lost*.
//! * **Jacobian** ([`jacobian`]): twelve exploratory moves, one DoF each,
//!   as large as the step caps (8 mm, 4°: smaller moves gave columns that
//!   were mostly marker noise), alternating signs, never going back; each
//!   move's Broyden update with `α = 1` sets its column to the finite
//!   difference. Later moves update it with `α = ServoConfig::broyden_alpha`
//!   (0.7; 0.1 and 0.3 learnt too slowly, measured). When the error stalls it
//!   is explored again, once per waypoint and up to `max_explorations`: a
//!   Jacobian learnt on a taut or differently bent bar is the usual cause.
//!   DoFs are scaled by the exploration step sizes (mm against radians)
//!   before any solve.
//! * **Step**: damped least squares on the scaled DoFs, `u = (JᵀJ + λI)⁻¹ Jᵀ k e`
//!   with `λ` relative to `tr(JᵀJ)`, then scaled as a whole into the
//!   per-gripper translation and rotation caps and shortened by bisection until
//!   the gripper span stays within the bar's rest length (a span already beyond
//!   it may shrink, never grow). The command is checked finite.
//! * **Waypoints**: advance when within `waypoint_tol_mm`; on a stall at an
//!   intermediate waypoint, advance; replan (a callback, so the servo does not
//!   know how plans are made) when the error to the current waypoint has
//!   doubled beyond `replan_mm`. Done within `tol_mm` of the last waypoint.
//! * **Rigs** ([`rig`]): [`SimRig`] over our Cosserat rod, [`StdioRig`] over
//!   the JSON Lines protocol ([`protocol`]); [`drive`] runs the loop.
#![warn(missing_docs)]
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod controller;
mod error;
pub mod feature;
pub mod jacobian;
pub mod pose;
pub mod protocol;
pub mod rig;

pub use controller::{
    limit_step, step_taken, Missing, Phase, Replanner, Servo, ServoConfig, StepRecord,
};
pub use error::ControlError;
pub use feature::{rms_distance, CodeGuard, Feedback, LatentFeedback, MarkerFeedback, Measured};
pub use jacobian::Jacobian;
pub use pose::{GripperPose, DOFS};
pub use protocol::{parse_observation, Answer, Observation, Status};
pub use rig::{Rig, SimRig, SimRigConfig, StdioRig};

/// How a run ended.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Outcome {
    /// `done` or `fail`.
    pub status: Status,
    /// Why.
    pub reason: String,
    /// Observations answered.
    pub steps: usize,
    /// Feature error to the target at the end (mm), when measured.
    pub final_error_mm: Option<f64>,
}

/// Runs the loop: observe, answer, hand the answer to the rig, until `done` or
/// `fail`. A rig error (closed stream, malformed line, a bar that does not
/// settle) is answered by `fail` with its reason.
pub fn drive(rig: &mut dyn Rig, servo: &mut Servo<'_>) -> Outcome {
    loop {
        let answer = match rig.observe() {
            Ok(o) => servo.step(&o),
            Err(e) => servo.fail(e.to_string()),
        };
        let sent = rig.send(&answer);
        let answer = match (answer.status, sent) {
            (Status::Move, Ok(())) => continue,
            (Status::Move, Err(e)) => {
                let a = servo.fail(e.to_string());
                let _ = rig.send(&a);
                a
            }
            _ => answer,
        };
        let final_error_mm = servo.history.iter().rev().find_map(|r| r.target_error_mm);
        return Outcome {
            status: answer.status,
            reason: answer.reason,
            steps: answer.step,
            final_error_mm,
        };
    }
}
