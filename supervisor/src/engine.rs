//! The run loop shared by every transport, and the in-process transport.
//!
//! A transport produces one truth snapshot per tick; a [`TickSink`] consumes it (metrics,
//! files). The in-process transport runs the very same `radio_medium::Medium` and
//! `robot_agent` controllers as the processes do, so with the same seed both give
//! bit-identical trajectories.

use anyhow::Result;
use radio_medium::{Medium, MediumParams};
use shared::controller_config::ControllerConfig;
use shared::scenario::Scenario;
use shared::wire::{Action, Frame, RobotTruth, SnapshotHeader};
use std::sync::atomic::{AtomicBool, Ordering};

/// Consumes the snapshots of a run, tick by tick.
pub trait TickSink {
    /// Called once per tick, ticks in order from 0.
    fn tick(&mut self, header: &SnapshotHeader, truth: &[RobotTruth]) -> Result<()>;
}

/// How a transport's run ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Ending {
    /// Every tick ran.
    Completed,
    /// SIGINT or SIGTERM.
    Interrupted,
    /// The medium process died before the end.
    MediumDied(String),
}

pub use radio_medium::initial_truth;

/// Runs `s` in this process.
pub fn run_inproc(
    s: &Scenario,
    initial: &[(f64, f64, f64)],
    sink: &mut dyn TickSink,
    stop: &AtomicBool,
) -> Result<Ending> {
    let n = s.robots as usize;
    let mut medium = Medium::new(MediumParams::from_scenario(s), initial_truth(initial));
    let mut controllers: Vec<_> = (0..s.robots)
        .map(|i| robot_agent::build(&ControllerConfig::for_robot(s, i)))
        .collect();
    let mut frame = Box::<Frame>::default();
    let mut actions: Vec<Option<Action>> = vec![None; n];
    let mut header = SnapshotHeader {
        robots: s.robots,
        ..Default::default()
    };
    for tick in 0..=s.steps {
        if stop.load(Ordering::Relaxed) {
            return Ok(Ending::Interrupted);
        }
        header.tick = tick;
        header.live = medium.live();
        header.last = u32::from(tick == s.steps);
        sink.tick(&header, &medium.world().robots)?;
        if tick == s.steps {
            break;
        }
        let t0 = std::time::Instant::now();
        header = SnapshotHeader {
            robots: s.robots,
            ..Default::default()
        };
        for (i, c) in controllers.iter_mut().enumerate() {
            actions[i] = if medium.is_alive(i as u32) {
                header.truncated_neighbours +=
                    medium.sense_into(tick, i as u32, &mut frame).truncated;
                header.frames_sent += 1;
                Some(c.step(&frame))
            } else {
                None
            };
        }
        header.actions_received = header.frames_sent;
        medium.step(&actions);
        header.step_wall_ns = t0.elapsed().as_nanos() as u64;
    }
    Ok(Ending::Completed)
}
