//! Medium → supervisor: the ground truth after each tick, as a slice of [`RobotTruth`]
//! with a [`SnapshotHeader`] as iceoryx2 user header.

use super::sample::{check_finite, InvalidSample, RobotState};
use iceoryx2::prelude::ZeroCopySend;

/// One robot's true pose and status.
#[derive(Clone, Copy, Debug, PartialEq, Default, ZeroCopySend)]
#[type_name("swarm::RobotTruth")]
#[repr(C)]
pub struct RobotTruth {
    /// World x.
    pub x: f64,
    /// World y.
    pub y: f64,
    /// Heading, radians in `[0, 2π)`.
    pub heading: f64,
    /// [`RobotState`] byte of the robot's last action.
    pub state: u8,
    /// 1 while alive.
    pub alive: u8,
    /// Explicit padding.
    pub _pad: [u8; 6],
}

impl RobotTruth {
    /// Checks a received truth record.
    pub fn validate(&self) -> Result<(), InvalidSample> {
        check_finite(self.x, "truth.x")?;
        check_finite(self.y, "truth.y")?;
        check_finite(self.heading, "truth.heading")?;
        if RobotState::from_u8(self.state).is_none() {
            return Err(InvalidSample::UnknownCode {
                field: "truth.state",
                code: self.state,
            });
        }
        if self.alive > 1 {
            return Err(InvalidSample::UnknownCode {
                field: "truth.alive",
                code: self.alive,
            });
        }
        Ok(())
    }
}

/// Per-tick counters the medium reports with the truth.
#[derive(Clone, Copy, Debug, PartialEq, Default, ZeroCopySend)]
#[type_name("swarm::SnapshotHeader")]
#[repr(C)]
pub struct SnapshotHeader {
    /// The tick the truth is for (state after `tick` steps).
    pub tick: u64,
    /// Wall time the medium spent on the step that led here, ns.
    pub step_wall_ns: u64,
    /// Run-clock time the snapshot was published, ns.
    pub published_at_ns: u64,
    /// Fleet size.
    pub robots: u32,
    /// Robots the medium considers alive.
    pub live: u32,
    /// Live robots whose action for the previous tick missed the deadline.
    pub deadline_misses: u32,
    /// Samples dropped as invalid during the previous tick.
    pub invalid_samples: u32,
    /// Frames sent during the previous tick.
    pub frames_sent: u32,
    /// Valid actions received during the previous tick.
    pub actions_received: u32,
    /// Neighbours left out of frames for lack of capacity during the previous tick.
    pub truncated_neighbours: u32,
    /// 1 on the last snapshot of the run.
    pub last: u32,
    /// Age of information: median over live robots of (now − send time of the frame their
    /// current action was based on), µs. 0 when unknown.
    pub aoi_p50_us: u32,
    /// Age of information, 99th percentile over live robots, µs.
    pub aoi_p99_us: u32,
    /// Control-loop latency (frame sent → action received), median over the actions
    /// received during the previous tick, µs.
    pub latency_p50_us: u32,
    /// Control-loop latency, 99th percentile, µs.
    pub latency_p99_us: u32,
    /// Frames dropped by the channel model during the previous tick.
    pub dropped_frames: u32,
    /// Broadcasts dropped by the channel model during the previous tick.
    pub dropped_broadcasts: u32,
    /// Ports of processes that are not the run's found on robots' services during the
    /// previous tick (someone tried to take a robot's place; the life they held was
    /// given up).
    pub foreign_ports: u32,
    /// Samples of processes that are not the run's dropped during the previous tick.
    pub foreign_samples: u32,
    /// Broadcasts heard during the previous tick after a lockstep radio delay held them.
    pub delayed_broadcasts: u32,
    /// Broadcasts held on their links after the previous tick's frames, still to arrive.
    pub held_broadcasts: u32,
}
