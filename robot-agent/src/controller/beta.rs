//! The beta algorithm (thesis §5.1.2, after Nembrini): for each connection lost since the
//! previous tick, count the remaining neighbours that still have the lost robot in their
//! neighbourhood; if that count is at most β for any lost connection, U-turn (Coherence).
//! Otherwise, if the number of connections rose, take a uniformly random heading.
//!
//! Layers as in §4.4: collision avoidance (a U-turn) beats the control input, which beats
//! the beta rules. Choices the thesis leaves open:
//! - Connections are sensed neighbours with measured range ≤ `r`; a neighbour "still has"
//!   the lost robot when its broadcast heard this tick lists it with a range ≤ `r`.
//! - The first tick has no previous set, so nothing is lost or gained then; the previous
//!   set is updated every tick, whichever layer steers.
//! - Coherence lasts only the tick of the U-turn (beta has no Coh + con rule).
//! - The robot broadcasts every sensed neighbour (id, range), no Follow flags.

use super::avoidance::CollisionObserver;
use super::control_input::active_heading;
use super::lcs::fill_broadcast;
use crate::brain::Controller;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use shared::controller_config::ControllerConfig;
use shared::geometry::{within_radius, wrap_angle};
use shared::wire::{Action, Frame, RobotState};
use std::f64::consts::{PI, TAU};

/// What the beta rules ask for at one tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum BetaTurn {
    /// A lost connection was shared by at most β neighbours: turn back.
    UTurn,
    /// Connections rose: take a random heading.
    Random,
    /// Keep going.
    Keep,
}

/// The beta decision from the previous connection set `previous` (sorted ids), this
/// frame and β.
pub fn beta_turn(previous: &[u32], frame: &Frame, radius: f64, beta: u32) -> BetaTurn {
    let now = connected_ids(frame, radius);
    let shared_by = |lost: u32| {
        now.iter()
            .filter(|&&k| {
                frame.broadcasts().iter().any(|b| {
                    b.sender == k
                        && b.entries()
                            .iter()
                            .any(|e| e.id == lost && within_radius(e.range, radius))
                })
            })
            .count()
    };
    let lost_unshared = previous
        .iter()
        .filter(|id| now.binary_search(id).is_err())
        .any(|&lost| shared_by(lost) <= beta as usize);
    if lost_unshared {
        BetaTurn::UTurn
    } else if now.len() > previous.len() {
        BetaTurn::Random
    } else {
        BetaTurn::Keep
    }
}

/// Sorted, deduplicated ids of the neighbours with measured range within `radius`.
fn connected_ids(frame: &Frame, radius: f64) -> Vec<u32> {
    let mut ids: Vec<u32> = frame
        .neighbours()
        .iter()
        .filter(|n| n.id != frame.robot && within_radius(n.range, radius))
        .map(|n| n.id)
        .collect();
    ids.sort_unstable();
    ids.dedup();
    ids
}

/// Beta for one robot.
#[derive(Debug)]
pub struct Beta {
    cfg: ControllerConfig,
    previous: Option<Vec<u32>>,
    observer: CollisionObserver,
    rng: ChaCha8Rng,
}

impl Beta {
    /// A robot with no previous connection set, its generator seeded from `cfg.seed`.
    pub fn new(cfg: &ControllerConfig) -> Self {
        Self {
            cfg: cfg.clone(),
            previous: None,
            observer: CollisionObserver::new(),
            rng: ChaCha8Rng::seed_from_u64(cfg.seed),
        }
    }
}

impl Controller for Beta {
    fn step(&mut self, frame: &Frame) -> Action {
        let threatened = self.observer.threatened(frame, self.cfg.avoid_radius);
        let turn = match &self.previous {
            Some(prev) => beta_turn(prev, frame, self.cfg.radius, self.cfg.beta),
            None => BetaTurn::Keep,
        };
        self.previous = Some(connected_ids(frame, self.cfg.radius));
        let (heading, state) = if self.cfg.collision_avoidance && threatened {
            (frame.compass + PI, RobotState::Avoidance)
        } else if let Some(h) = active_heading(self.cfg.control, frame.tick) {
            (h, RobotState::Forward)
        } else {
            match turn {
                BetaTurn::UTurn => (frame.compass + PI, RobotState::Coherence),
                BetaTurn::Random => (self.rng.random::<f64>() * TAU, RobotState::Forward),
                BetaTurn::Keep => (frame.compass, RobotState::Forward),
            }
        };
        let mut action = Action::new(frame.robot, frame.tick, wrap_angle(heading), state);
        fill_broadcast(&mut action, frame, |_| false);
        action
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controller::test_world::{config, World};
    use shared::geometry::wrap_signed;
    use shared::scenario::Algorithm;

    const HEADING: f64 = 0.4;

    /// Robot 0 at the origin heading 0.4 rad; 1 at (0.5, 0), 2 at (−0.5, 0); 3 near 1,
    /// leaving at tick 1; with `fourth`, robot 4 at (0.6, 0.6) also senses 3.
    fn worlds(fourth: bool) -> (World, World) {
        let mut before = vec![
            (0.0, 0.0, HEADING),
            (0.5, 0.0, 0.0),
            (-0.5, 0.0, 0.0),
            (0.9, 0.3, 0.0),
        ];
        if fourth {
            before.push((0.6, 0.6, 0.0));
        }
        let mut after = before.clone();
        after[3] = (1.6, 0.3, 0.0);
        (World::new(1.0, &before), World::new(1.0, &after))
    }

    /// Robot 0's actions at ticks 0 and 1; at tick 1 it hears the lists sent at tick 0.
    fn run(cfg: &ControllerConfig, before: &World, after: &World) -> (Action, Action) {
        let mut r = Beta::new(cfg);
        let a0 = r.step(&before.frame(0, 0, &[]));
        let heard = before.neighbour_lists(0);
        let a1 = r.step(&after.frame(0, 1, &heard));
        (a0, a1)
    }

    #[test]
    fn a_lost_connection_shared_by_at_most_beta_neighbours_makes_a_u_turn() {
        let (before, after) = worlds(false);
        let (_, a) = run(&config(0, Algorithm::Beta), &before, &after);
        assert_eq!(a.robot_state(), RobotState::Coherence);
        assert!(wrap_signed(a.heading - (HEADING + PI)).abs() < 1e-9);
    }

    #[test]
    fn a_lost_connection_shared_by_more_than_beta_neighbours_does_not() {
        let (before, after) = worlds(true);
        let (_, a) = run(&config(0, Algorithm::Beta), &before, &after);
        assert_eq!(a.robot_state(), RobotState::Forward);
        assert!(wrap_signed(a.heading - HEADING).abs() < 1e-9);
        // With β = 2 the same two sharers are too few.
        let mut cfg = config(0, Algorithm::Beta);
        cfg.beta = 2;
        let (_, b) = run(&cfg, &before, &after);
        assert_eq!(b.robot_state(), RobotState::Coherence);
    }

    #[test]
    fn rising_connections_give_a_new_random_heading() {
        // Robot 3 arrives instead of leaving.
        let (before, after) = worlds(false);
        let cfg = config(0, Algorithm::Beta);
        let (_, a) = run(&cfg, &after, &before);
        let (_, b) = run(&cfg, &after, &before);
        assert_eq!(a.robot_state(), RobotState::Forward);
        assert!(
            wrap_signed(a.heading - HEADING).abs() > 1e-6,
            "heading changed"
        );
        assert!((0.0..TAU).contains(&a.heading));
        assert_eq!(a.heading, b.heading, "deterministic for a seed");
    }

    #[test]
    fn a_steady_neighbourhood_keeps_the_heading_and_is_broadcast() {
        let (before, _) = worlds(false);
        let (a0, a1) = run(&config(0, Algorithm::Beta), &before, &before);
        for a in [a0, a1] {
            assert_eq!(a.robot_state(), RobotState::Forward);
            assert!(wrap_signed(a.heading - HEADING).abs() < 1e-9);
        }
        let mut ids: Vec<u32> = a1.broadcast.entries().iter().map(|e| e.id).collect();
        ids.sort_unstable();
        assert_eq!(ids, vec![1, 2, 3]);
    }
}
