//! The run loop shared by every transport, and the in-process transport.
//!
//! A transport produces one truth snapshot per tick; a [`TickSink`] consumes it (metrics,
//! files). The in-process transport runs the very same `radio_medium::Medium` and
//! `robot_agent` controllers as the processes do, so with the same seed both give
//! bit-identical trajectories.

use crate::observe::sink::{Ending, TickSink};
use anyhow::Result;
use radio_medium::{Medium, MediumParams, SenseScratch};
use rayon::prelude::*;
use robot_agent::Controller;
use shared::controller_config::ControllerConfig;
use shared::scenario::Scenario;
use shared::wire::{Action, Frame, SnapshotHeader};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

pub use radio_medium::initial_truth;

/// What deciding one tick counted.
#[derive(Clone, Copy, Debug, Default)]
struct Decided {
    frames: u32,
    truncated: u32,
    wall: Duration,
}

/// One robot's controller.
struct Slot {
    id: u32,
    controller: Box<dyn Controller>,
}

/// The controllers in the order robots are decided: by place, so that a robot's
/// neighbours' poses and broadcasts were mostly just read for the robots before it.
/// The order changes nothing but speed.
struct Fleet {
    slots: Vec<Slot>,
    /// `actions[k]` is the action of `slots[k]`.
    actions: Vec<Option<Action>>,
    /// Robot id → its slot.
    slot_of: Vec<u32>,
    rank: Vec<u32>,
    /// The frame and sensing scratch of the single-threaded path.
    scratch: (Box<Frame>, SenseScratch),
}

impl Fleet {
    fn new(s: &Scenario) -> Self {
        let n = s.robots as usize;
        Self {
            slots: (0..s.robots)
                .map(|id| Slot {
                    id,
                    controller: robot_agent::build(&ControllerConfig::for_robot(s, id)),
                })
                .collect(),
            actions: vec![None; n],
            slot_of: (0..s.robots).collect(),
            rank: vec![0; n],
            scratch: (Box::default(), SenseScratch::default()),
        }
    }

    /// Follows the robots' moves: the medium's place order, dead robots last.
    fn order_by_place(&mut self, medium: &Medium) {
        self.rank.fill(u32::MAX);
        for (k, id) in medium.live_by_place().enumerate() {
            self.rank[id as usize] = k as u32;
        }
        let rank = &self.rank;
        self.slots
            .sort_unstable_by_key(|s| (rank[s.id as usize], s.id));
        for (k, s) in self.slots.iter().enumerate() {
            self.slot_of[s.id as usize] = k as u32;
        }
    }

    /// Whether ticks are decided on the thread pool (see [`PARALLEL_FROM`]).
    fn parallel(&self) -> bool {
        self.slots.len() >= PARALLEL_FROM
    }

    /// Robot `id`'s action.
    fn action(&self, id: usize) -> Option<&Action> {
        self.actions[self.slot_of[id] as usize].as_ref()
    }

    /// Senses every live robot's frame and runs its controller, robots in parallel: each
    /// robot reads only the world and writes only its own controller and action, and
    /// the counters are sums, so the result does not depend on the number of threads.
    fn decide(&mut self, medium: &Medium, tick: u64) -> Decided {
        let t0 = Instant::now();
        let (frames, truncated) = if !self.parallel() {
            let (frame, scratch) = &mut self.scratch;
            self.slots
                .iter_mut()
                .zip(self.actions.iter_mut())
                .map(|(slot, action)| decide_one(medium, tick, slot, action, frame, scratch))
                .fold((0, 0), |a, b| (a.0 + b.0, a.1 + b.1))
        } else {
            self.slots
                .par_iter_mut()
                .zip(self.actions.par_iter_mut())
                // A frame is ~17 KB: one per batch of robots, not one per robot.
                .with_min_len(256)
                .map_init(
                    || (Box::<Frame>::default(), SenseScratch::default()),
                    |(frame, scratch), (slot, action)| {
                        decide_one(medium, tick, slot, action, frame, scratch)
                    },
                )
                .reduce(|| (0, 0), |a, b| (a.0 + b.0, a.1 + b.1))
        };
        Decided {
            frames,
            truncated,
            wall: t0.elapsed(),
        }
    }
}

/// Below this many robots a tick is too short for the thread pool: handing work to the
/// other CPU cost more than it saved (measured here: 8 robots 4x, 20 3x, 300 2.3x slower
/// in parallel; 1,000 1.3x faster).
const PARALLEL_FROM: usize = 700;

/// Senses robot `slot`'s frame and runs its controller; (frames sent, neighbours cut).
fn decide_one(
    medium: &Medium,
    tick: u64,
    slot: &mut Slot,
    action: &mut Option<Action>,
    frame: &mut Frame,
    scratch: &mut SenseScratch,
) -> (u32, u32) {
    if !medium.is_alive(slot.id) {
        *action = None;
        return (0, 0);
    }
    let truncated = medium.sense_with(tick, slot.id, frame, scratch).truncated;
    *action = Some(slot.controller.step(frame));
    (1, truncated)
}

/// Runs `s` in this process.
pub fn run_inproc(
    s: &Scenario,
    initial: &[(f64, f64, f64)],
    sink: &mut dyn TickSink,
    stop: &AtomicBool,
) -> Result<Ending> {
    let mut medium = Medium::new(MediumParams::from_scenario(s), initial_truth(initial));
    let mut fleet = Fleet::new(s);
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
        if tick == s.steps {
            sink.tick(&header, &medium.world().robots)?;
            break;
        }
        let t0 = Instant::now();
        fleet.order_by_place(&medium);
        let ordering = t0.elapsed();
        let mut decided = Decided::default();
        // The sink (metrics, files) reads the same world the robots sense: it runs on
        // this thread while the pool decides.
        let sunk = if fleet.parallel() {
            rayon::in_place_scope(|scope| {
                let (m, f, d) = (&medium, &mut fleet, &mut decided);
                scope.spawn(move |_| *d = f.decide(m, tick));
                sink.tick(&header, &medium.world().robots)
            })
        } else {
            let r = sink.tick(&header, &medium.world().robots);
            decided = fleet.decide(&medium, tick);
            r
        };
        sunk?;
        let t0 = Instant::now();
        medium.step_with(|i| fleet.action(i));
        header = SnapshotHeader {
            robots: s.robots,
            frames_sent: decided.frames,
            actions_received: decided.frames,
            truncated_neighbours: decided.truncated,
            step_wall_ns: (ordering + decided.wall + t0.elapsed()).as_nanos() as u64,
            ..Default::default()
        };
    }
    Ok(Ending::Completed)
}
