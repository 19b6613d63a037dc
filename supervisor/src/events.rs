//! Fault and detection events: injected kills, pauses and respawns, and deaths detected.
//! They go to `events.csv` as they happen and into the recording.

use serde::{Deserialize, Serialize};

/// What happened.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EventKind {
    /// The supervisor sent SIGKILL.
    Kill,
    /// The supervisor sent SIGSTOP.
    Pause,
    /// The supervisor sent SIGCONT.
    Resume,
    /// The supervisor started a dead robot again.
    Respawn,
    /// A robot's death was detected (whoever caused it).
    Death,
    /// A robot reached its restart limit and stays dead.
    RestartLimit,
    /// The medium died.
    MediumDeath,
}

impl EventKind {
    /// The name used in `events.csv`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Kill => "kill",
            Self::Pause => "pause",
            Self::Resume => "resume",
            Self::Respawn => "respawn",
            Self::Death => "death",
            Self::RestartLimit => "restart-limit",
            Self::MediumDeath => "medium-death",
        }
    }
}

/// One event.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Event {
    /// The tick it happened at (the last tick recorded when it happened).
    pub tick: u64,
    /// Seconds since the run started.
    pub wall_seconds: f64,
    /// The robot, if it concerns one.
    pub robot: Option<u32>,
    /// What happened.
    pub kind: EventKind,
    /// Why, or who caused it (`schedule`, `chaos`, `external`, `restart-policy`, ...).
    pub cause: String,
}
