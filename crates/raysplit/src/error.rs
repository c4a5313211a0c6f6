//! The one error type of the core library.

/// Everything the core can refuse. Messages name the offending parameter and value.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Error {
    /// A parameter is out of its domain (NaN, wrong size, unsorted, ...).
    #[error("invalid {field}: {reason}")]
    InvalidArgument {
        /// The parameter's name as the public API spells it (`tf.density`, `camera.up`, ...).
        field: String,
        /// What is wrong with it, with the value where that helps.
        reason: String,
    },
    /// The caller asked the render to stop (Ctrl-C, a cancel flag).
    #[error("render cancelled")]
    Cancelled,
}

/// Result with the core's [`Error`].
pub type Result<T> = std::result::Result<T, Error>;

/// Shorthand for an [`Error::InvalidArgument`].
pub(crate) fn invalid(field: impl Into<String>, reason: impl Into<String>) -> Error {
    Error::InvalidArgument { field: field.into(), reason: reason.into() }
}
