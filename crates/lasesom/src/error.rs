//! The one error type of the application API.
//!
//! Every lower crate's error arrives through a `#[from]` variant, so its type and
//! its `source()` chain survive; [`Context`] adds what the job was doing (the
//! file, the input) as an outer layer whose `source()` is the cause. Front ends
//! print the whole chain (`{:#}` through `anyhow` in the binaries) and map
//! [`Error::kind`] to their own vocabulary (exit codes, Python exceptions).

use std::fmt::Display;

/// The result type of the application API.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// An error of a `lasesom` job.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A request that cannot be carried out as given (bad flag value, index out
    /// of range, shapes that do not fit the model).
    #[error("{0}")]
    Invalid(String),
    /// What the job was doing when `source` happened.
    #[error("{context}")]
    Context {
        /// The outer message (the file, the input, the stage).
        context: String,
        /// The cause.
        #[source]
        source: Box<Error>,
    },
    /// Shared vocabulary (dimension mismatches).
    #[error(transparent)]
    Core(#[from] lasesom_core::CoreError),
    /// Data sets and shape files.
    #[error(transparent)]
    Data(#[from] lasesom_data::DataError),
    /// Features (Fourier fit, FPS, Chamfer, pose).
    #[error(transparent)]
    Features(#[from] lasesom_features::FeatureError),
    /// The simulators.
    #[error(transparent)]
    Sim(#[from] lasesom_sim::SimError),
    /// Models: training, checkpoints, encoding.
    #[error(transparent)]
    Model(#[from] lasesom_models::ModelError),
    /// The geodesic optimiser.
    #[error(transparent)]
    Geometry(#[from] lasesom_geometry::GeometryError),
    /// Graphs, planning, classification.
    #[error(transparent)]
    Planning(#[from] lasesom_planning::PlanningError),
    /// The shape servo and its rigs.
    #[error(transparent)]
    Control(#[from] lasesom_control::ControlError),
    /// Figures.
    #[error(transparent)]
    Viz(#[from] lasesom_viz::VizError),
    /// The file system.
    #[error(transparent)]
    Io(#[from] std::io::Error),
    /// JSON reports and configs.
    #[error(transparent)]
    Json(#[from] serde_json::Error),
    /// A number in a flag value.
    #[error(transparent)]
    ParseInt(#[from] std::num::ParseIntError),
}

/// What kind of failure an [`Error`] is, for front ends that map errors to their
/// own vocabulary (Python: `OSError`, `ValueError`, `RuntimeError`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ErrorKind {
    /// A file or folder could not be read or written (missing, not a folder,
    /// permissions, a full disk).
    Io,
    /// The input is unusable: a bad value, a malformed file, shapes that do not
    /// fit the model.
    Input,
    /// The computation failed on valid input (an optimiser that diverged).
    Compute,
}

impl Error {
    /// An [`Error::Invalid`] with this message.
    pub fn invalid(msg: impl Display) -> Self {
        Self::Invalid(msg.to_string())
    }

    /// Wraps `self` in an outer message.
    pub fn context(self, context: impl Display) -> Self {
        Self::Context {
            context: context.to_string(),
            source: Box::new(self),
        }
    }

    /// The innermost `lasesom` error (below every [`Error::Context`] layer).
    pub fn root(&self) -> &Error {
        match self {
            Self::Context { source, .. } => source.root(),
            e => e,
        }
    }

    /// The first error of type `E` in the chain (through [`Error::Context`]
    /// layers and the wrapped lower-crate errors, then their sources).
    pub fn find<E: std::error::Error + 'static>(&self) -> Option<&E> {
        let mut cur: Option<&(dyn std::error::Error + 'static)> = Some(self);
        while let Some(e) = cur {
            if let Some(x) = e.downcast_ref::<E>() {
                return Some(x);
            }
            // a `Context` layer's source is its `Box<Error>`
            let app = e
                .downcast_ref::<Error>()
                .or_else(|| e.downcast_ref::<Box<Error>>().map(|b| &**b));
            if let Some(x) = app
                .and_then(Error::wrapped)
                .and_then(|i| i.downcast_ref::<E>())
            {
                return Some(x);
            }
            cur = e.source();
        }
        None
    }

    /// The lower-crate error a transparent variant wraps.
    fn wrapped(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::Invalid(_) | Self::Context { .. } => None,
            Self::Core(e) => Some(e),
            Self::Data(e) => Some(e),
            Self::Features(e) => Some(e),
            Self::Sim(e) => Some(e),
            Self::Model(e) => Some(e),
            Self::Geometry(e) => Some(e),
            Self::Planning(e) => Some(e),
            Self::Control(e) => Some(e),
            Self::Viz(e) => Some(e),
            Self::Io(e) => Some(e),
            Self::Json(e) => Some(e),
            Self::ParseInt(e) => Some(e),
        }
    }

    /// The kind of failure: [`ErrorKind::Io`] when a file-system error is the
    /// cause anywhere in the chain, [`ErrorKind::Compute`] for optimiser and
    /// training failures, else [`ErrorKind::Input`].
    pub fn kind(&self) -> ErrorKind {
        use lasesom_data::DataError as D;
        use lasesom_models::ModelError as M;
        let data_io = matches!(
            self.find::<D>(),
            Some(D::Io { .. } | D::NotFound { .. } | D::NotADirectory { .. } | D::NotAFile { .. })
        );
        let model_io = matches!(self.find::<M>(), Some(M::Io { .. }));
        if data_io || model_io || self.find::<std::io::Error>().is_some() {
            return ErrorKind::Io;
        }
        match self.root() {
            Self::Geometry(lasesom_geometry::GeometryError::DecoderNonFinite { .. })
            | Self::Model(M::Diverged { .. } | M::WeightsDiverged { .. }) => ErrorKind::Compute,
            _ => ErrorKind::Input,
        }
    }
}

/// Adds an outer message to the error of a `Result` (or turns a `None` into an
/// [`Error::Invalid`]), as `anyhow::Context` does, keeping the cause's type.
pub trait Context<T> {
    /// Wraps the error with `context`.
    fn context<C: Display>(self, context: C) -> Result<T>;
    /// Wraps the error with the message `f` makes (only called on failure).
    fn with_context<C: Display, F: FnOnce() -> C>(self, f: F) -> Result<T>;
}

impl<T, E: Into<Error>> Context<T> for std::result::Result<T, E> {
    fn context<C: Display>(self, context: C) -> Result<T> {
        self.map_err(|e| e.into().context(context))
    }
    fn with_context<C: Display, F: FnOnce() -> C>(self, f: F) -> Result<T> {
        self.map_err(|e| e.into().context(f()))
    }
}

impl<T> Context<T> for Option<T> {
    fn context<C: Display>(self, context: C) -> Result<T> {
        self.ok_or_else(|| Error::invalid(context))
    }
    fn with_context<C: Display, F: FnOnce() -> C>(self, f: F) -> Result<T> {
        self.ok_or_else(|| Error::invalid(f()))
    }
}

/// Returns early with an [`Error::Invalid`] made by `format!`.
macro_rules! bail {
    ($($arg:tt)*) => {
        return Err($crate::error::Error::Invalid(format!($($arg)*)))
    };
}

/// Returns early with an [`Error::Invalid`] unless the condition holds.
macro_rules! ensure {
    ($cond:expr, $($arg:tt)*) => {
        // not `!$cond`: a NaN fails a float condition either way
        if $cond {
        } else {
            return Err($crate::error::Error::Invalid(format!($($arg)*)));
        }
    };
}

/// An [`Error::Invalid`] made by `format!`.
macro_rules! invalid {
    ($($arg:tt)*) => {
        $crate::error::Error::Invalid(format!($($arg)*))
    };
}

pub(crate) use {bail, ensure, invalid};

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chain_keeps_cause_and_kind() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "no such file");
        let e: Result<()> = Err(io).context("reading models/x/model.json");
        let e = e.unwrap_err();
        assert_eq!(e.to_string(), "reading models/x/model.json");
        let chain = anyhow::Error::from(e);
        assert_eq!(
            format!("{chain:#}"),
            "reading models/x/model.json: no such file"
        );
        let e = Error::invalid("--k 0: k must be at least 1");
        assert_eq!(e.kind(), ErrorKind::Input);
        let io = std::io::Error::other("disk full");
        assert_eq!(Error::from(io).context("writing").kind(), ErrorKind::Io);
    }

    #[test]
    fn option_context_is_invalid() {
        let r: Result<u8> = None.context("no shape 9 in a set of 4");
        assert!(matches!(r, Err(Error::Invalid(m)) if m == "no shape 9 in a set of 4"));
    }
}
