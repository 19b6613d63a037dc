//! Why a robot's loop ends, in either timing mode.

/// Why the loop ended.
#[derive(Debug, PartialEq, Eq)]
pub enum Exit {
    /// The medium sent a stop frame.
    Stopped,
    /// SIGTERM or SIGINT.
    Signalled,
    /// The supervisor that started us is gone.
    Orphaned,
    /// The medium ended the robot's life (it declared it dead, or gave the life up
    /// before the robot's hello bound it): its services are gone, and a boxed robot
    /// cannot open its next life's.
    LifeEnded,
}

/// Whether `parent` is still our parent (a re-parented orphan has another ppid).
pub(super) fn parent_alive(parent: Option<u32>) -> bool {
    parent.is_none_or(|p| nix::unistd::getppid().as_raw() as u32 == p)
}
