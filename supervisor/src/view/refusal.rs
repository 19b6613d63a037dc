//! Why a request about runs fails, shared by the [`runs`](super::runs) it reads and the
//! [`table`](super::table) pages it serves (here, so neither names the other for it).

/// Why a request about runs fails: the status it answers with and a message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Refusal {
    /// HTTP status.
    pub status: u16,
    /// What is wrong, for the user.
    pub message: String,
}

/// A [`Refusal`].
pub fn refuse(status: u16, message: impl Into<String>) -> Refusal {
    Refusal {
        status,
        message: message.into(),
    }
}
