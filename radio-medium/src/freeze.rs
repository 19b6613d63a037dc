//! `sensor-freeze`: a frozen robot's frames repeat the last frame it got before the fault.
//!
//! A sensor-freeze at `at` for `for` ticks keeps a copy of each of its robots' frame of
//! tick `at`; the frames of ticks `at + 1 ..= at + for` are that copy with the current
//! `tick` (a lockstep robot answers the tick it is asked), and everything else as it
//! was: compass, neighbours with their ranges and bearings, broadcasts. Nothing is sensed
//! for a frozen frame, so nothing is truncated or lost. A robot with no frame of tick `at`
//! (dead then) senses afresh. Whoever senses a robot's frames keeps its [`Freezer`]: the
//! medium for the ports it holds, each port worker for its robots, the in-process engine
//! per robot; each sees every frame of its robots, so all keep the same copies.

use shared::faults::{RadioFault, RadioFaultKind};
use shared::wire::Frame;
use std::collections::BTreeMap;

/// The kept frames of the frozen robots one sensing site serves.
#[derive(Debug, Default)]
pub struct Freezer {
    // A B-tree: empty, it is 24 bytes and no allocation, and every in-process robot
    // carries one.
    kept: BTreeMap<u32, Box<Frame>>,
}

/// Whether a sensor-freeze of robot `id` is active at `tick`.
pub fn frozen_at(faults: &[RadioFault], tick: u64, id: u32) -> bool {
    freezes(faults, id).any(|f| f.active(tick))
}

/// The sensor-freezes of robot `id`.
fn freezes(faults: &[RadioFault], id: u32) -> impl Iterator<Item = &RadioFault> {
    faults
        .iter()
        .filter(move |f| f.kind == RadioFaultKind::SensorFreeze && f.robots.contains(&id))
}

/// Whether a sensor-freeze of robot `id` starts after `tick`: its frame of `tick` is kept.
pub fn starts_after(faults: &[RadioFault], tick: u64, id: u32) -> bool {
    freezes(faults, id).any(|f| f.at == tick)
}

impl Freezer {
    /// Robot `id`'s kept frame when a freeze of it is active at `tick`.
    pub fn frozen(&self, faults: &[RadioFault], tick: u64, id: u32) -> Option<&Frame> {
        if self.kept.is_empty() || !frozen_at(faults, tick, id) {
            return None;
        }
        self.kept.get(&id).map(|f| &**f)
    }

    /// Robot `id`'s kept frame, whether or not it is frozen now: the in-process engine
    /// recalls the previous frame of a robot frozen the tick before.
    pub fn kept(&self, id: u32) -> Option<&Frame> {
        self.kept.get(&id).map(|f| &**f)
    }

    /// After robot `id` got `frame` at `tick`: keeps a copy when a freeze of it starts
    /// after `tick` (a frozen frame is kept again as it is), and forgets the copy once no
    /// freeze of it is active at `tick`.
    pub fn after(&mut self, faults: &[RadioFault], tick: u64, id: u32, frame: &Frame) {
        if faults.is_empty() {
            return;
        }
        if starts_after(faults, tick, id) {
            let kept = self.kept.entry(id).or_insert_with(Frame::boxed_zeroed);
            kept.copy_valid_from(frame);
        } else {
            self.forget_thawed(faults, tick, id);
        }
    }

    /// Forgets robot `id`'s kept frame once no freeze of it is active at `tick`.
    pub fn forget_thawed(&mut self, faults: &[RadioFault], tick: u64, id: u32) {
        if !self.kept.is_empty() && !frozen_at(faults, tick, id) {
            self.kept.remove(&id);
        }
    }

    /// Fills `frame` with robot `id`'s frame of `tick`: its kept frame (with this `tick`)
    /// while frozen, else what `fresh` senses; then [`Freezer::after`]. A frozen frame is
    /// not sensed, so its counters are the default.
    pub fn sense<S: Default>(
        &mut self,
        faults: &[RadioFault],
        tick: u64,
        id: u32,
        frame: &mut Frame,
        fresh: impl FnOnce(&mut Frame) -> S,
    ) -> S {
        let stats = match self.frozen(faults, tick, id) {
            Some(kept) => {
                frame.copy_valid_from(kept);
                frame.tick = tick;
                S::default()
            }
            None => fresh(frame),
        };
        self.after(faults, tick, id, frame);
        stats
    }
}

#[cfg(test)]
mod tests {
    use crate::{initial_truth, Medium, MediumParams};
    use shared::faults::{RadioFault, RadioFaultKind};
    use shared::scenario::{Noise, RadioLoss};
    use shared::wire::{Action, Frame, RobotState};

    /// The frames of robots 0 and 1 of three moving, broadcasting robots at ticks 0..=5,
    /// robot 0 frozen from tick 1 for 3 ticks.
    fn frames() -> Vec<[Box<Frame>; 2]> {
        let freeze = RadioFault {
            kind: RadioFaultKind::SensorFreeze,
            robots: vec![0],
            line: None,
            bias: None,
            region: None,
            chaos: false,
            at: 1,
            r#for: 3,
        };
        let params = MediumParams {
            robots: 3,
            radius: 1.0,
            step_length: 0.05,
            noise: Noise::Thesis { percent: 10.0 },
            seed: 7,
            grid: false,
            loss: RadioLoss::default(),
            radio_faults: vec![freeze],
            radio_chaos: vec![],
            delay: None,
        };
        let start = [(0.0, 0.0, 0.0), (0.5, 0.0, 1.0), (0.0, 0.6, 2.0)];
        let mut m = Medium::new(params, initial_truth(&start));
        let mut out = Vec::new();
        for tick in 0..=5u64 {
            let mut both = [Frame::boxed_zeroed(), Frame::boxed_zeroed()];
            for (id, f) in both.iter_mut().enumerate() {
                m.sense_into(tick, id as u32, f);
            }
            out.push(both);
            let actions: Vec<Option<Action>> = (0..3u32)
                .map(|i| {
                    let mut a =
                        Action::new(i, tick, f64::from(i) + tick as f64, RobotState::Forward);
                    a.broadcast.hops = tick as u32;
                    Some(a)
                })
                .collect();
            m.step(&actions);
        }
        out
    }

    /// A frame's readings: everything but its tick.
    fn readings(
        f: &Frame,
    ) -> (
        f64,
        Vec<shared::wire::Neighbour>,
        Vec<shared::wire::Broadcast>,
    ) {
        (f.compass, f.neighbours().to_vec(), f.broadcasts().to_vec())
    }

    #[test]
    fn a_frozen_robot_s_frames_repeat_its_frame_of_the_fault_s_tick_with_a_fresh_tick() {
        let f = frames();
        let at = readings(&f[1][0]);
        assert_eq!(f[1][0].broadcasts().len(), 2, "it heard both at tick 1");
        for (tick, both) in f.iter().enumerate().skip(2).take(3) {
            assert_eq!(readings(&both[0]), at, "tick {tick}");
            assert_eq!(both[0].tick, tick as u64);
        }
        // Its neighbour senses afresh (the world moves), and so does it after the span.
        for tick in 2..=5 {
            assert_ne!(
                readings(&f[tick][1]),
                readings(&f[tick - 1][1]),
                "tick {tick}"
            );
        }
        assert_ne!(readings(&f[5][0]), at);
        assert_ne!(readings(&f[1][0]), readings(&f[0][0]));
    }
}
