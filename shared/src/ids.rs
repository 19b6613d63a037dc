//! Ids: what names a robot (re-exported at the crate root).

/// A robot's identity: its index in the fleet, `0..robots`.
pub type RobotId = u32;
