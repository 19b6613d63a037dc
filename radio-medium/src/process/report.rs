//! What the medium reports at the end of a run, filled by both timing loops.

use serde::Serialize;

/// Counters the medium reports at the end.
#[derive(Debug, Default, Clone, Serialize)]
pub struct MediumReport {
    /// Ticks completed.
    pub ticks: u64,
    /// Deadline misses over the run (lockstep).
    pub deadline_misses: u64,
    /// Invalid samples dropped over the run.
    pub invalid_samples: u64,
    /// Frames published to robots.
    pub frames_sent: u64,
    /// Frames the channel model dropped (async).
    pub frames_dropped: u64,
    /// Broadcasts the robots sent (one per valid action).
    pub broadcasts_sent: u64,
    /// Broadcasts the channel model dropped (async).
    pub broadcasts_dropped: u64,
    /// Physics steps that started more than one period late (async).
    pub late_steps: u64,
    /// Robots declared dead because they stopped answering (async liveness).
    pub silent_deaths: u64,
}
