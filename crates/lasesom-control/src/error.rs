//! The errors of the control crate.

/// Errors of the servo, its rigs and its protocol.
#[derive(Debug, thiserror::Error)]
pub enum ControlError {
    /// A setting is out of range.
    #[error("invalid servo config: {0}")]
    Config(String),
    /// An observation line or value that does not follow the protocol.
    #[error("malformed observation: {0}")]
    Protocol(String),
    /// The rig closed its stream before the servo finished.
    #[error("the rig closed its stream after {0} observations")]
    RigClosed(usize),
    /// The rig could not carry out a command (the simulated bar did not settle).
    #[error("rig: {0}")]
    Rig(String),
    /// The feedback feature could not be computed from an observation (the
    /// encoder's own error, whatever model it is).
    #[error("feedback feature: {0}")]
    Feature(#[source] Box<dyn std::error::Error + Send + Sync>),
    /// Pose normalisation or missing-marker fill failed.
    #[error(transparent)]
    Features(#[from] lasesom_features::FeatureError),
    /// The rig's simulator rejected a setting.
    #[error(transparent)]
    Sim(#[from] lasesom_sim::SimError),
    /// Reading or writing the protocol stream failed.
    #[error("rig stream: {0}")]
    Io(#[from] std::io::Error),
}
