//! The one error every room may raise for bad input: exit code 2, nothing started,
//! nothing written.

/// An error in what the user gave: exit code 2, nothing started, nothing written.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct UsageError(pub String);

impl UsageError {
    /// The error saying `msg`.
    pub fn new(msg: impl Into<String>) -> Self {
        Self(msg.into())
    }
}
