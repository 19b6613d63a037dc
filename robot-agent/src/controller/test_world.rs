//! A tiny world for controller tests: true poses in, the frames the robots would sense
//! out, as the medium would build them (ranges, BOM sectors, heard broadcasts).
//!
//! As in the medium, ranges get the thesis's noise (`±noise` of the truth, random sign per
//! tick and ordered pair) and a robot senses those whose measured range is within `radius`,
//! hearing the broadcasts of exactly those.

use crate::brain::Controller;
use shared::controller_config::ControllerConfig;
use shared::geometry::{bom_sector, distance, within_radius};
use shared::rng::{unit, Domain};
use shared::scenario::Algorithm;
use shared::wire::{Action, Broadcast, Frame, Neighbour};

/// A robot's true pose; its id is its index in [`World::robots`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Pose {
    pub x: f64,
    pub y: f64,
    pub heading: f64,
}

/// True poses and a sensing model.
#[derive(Clone, Debug)]
pub(crate) struct World {
    pub robots: Vec<Pose>,
    pub radius: f64,
    pub noise: f64,
    pub seed: u64,
}

impl World {
    /// Robots at `(x, y, heading)`, ids in order, exact ranges.
    pub fn new(radius: f64, robots: &[(f64, f64, f64)]) -> Self {
        Self {
            robots: robots
                .iter()
                .map(|&(x, y, heading)| Pose { x, y, heading })
                .collect(),
            radius,
            noise: 0.0,
            seed: 0,
        }
    }

    /// The same world with range noise of `fraction` (0.25 = the thesis's 25 %).
    pub fn with_noise(mut self, fraction: f64, seed: u64) -> Self {
        self.noise = fraction;
        self.seed = seed;
        self
    }

    /// What robot `from` senses of robot `to` at `tick`: as the medium, a neighbour whose
    /// measured range is within the radius.
    pub fn sense(&self, tick: u64, from: usize, to: usize) -> Option<Neighbour> {
        let (a, b) = (self.robots[from], self.robots[to]);
        let d = distance(a.x, a.y, b.x, b.y);
        let up = unit(
            self.seed,
            Domain::RangeNoise,
            &[tick, from as u64, to as u64],
        ) >= 0.5;
        let range = d * (1.0 + if up { self.noise } else { -self.noise });
        if from == to || !within_radius(range, self.radius) {
            return None;
        }
        Some(Neighbour {
            id: to as u32,
            bearing_sector: bom_sector((b.y - a.y).atan2(b.x - a.x) - a.heading),
            orientation_sector: bom_sector(b.heading - a.heading),
            range,
            ..Neighbour::EMPTY
        })
    }

    /// Robot `id`'s frame at `tick`, hearing those of `heard` whose sender it senses.
    pub fn frame(&self, id: usize, tick: u64, heard: &[Broadcast]) -> Frame {
        let mut f = Frame::empty(id as u32, tick);
        f.compass = self.robots[id].heading;
        let mut ns: Vec<Neighbour> = (0..self.robots.len())
            .filter_map(|j| self.sense(tick, id, j))
            .collect();
        ns.sort_by(|a, b| a.range.total_cmp(&b.range).then(a.id.cmp(&b.id)));
        for (slot, n) in f.neighbours.iter_mut().zip(&ns) {
            *slot = *n;
        }
        f.neighbour_count = ns.len().min(f.neighbours.len()) as u32;
        let mut count = 0;
        for b in heard {
            if ns.iter().any(|n| n.id == b.sender) && count < f.broadcasts.len() {
                f.broadcasts[count] = *b;
                count += 1;
            }
        }
        f.broadcast_count = count as u32;
        f
    }

    /// Every robot's broadcast of its own neighbour list (no Follow flags) at `tick`.
    pub fn neighbour_lists(&self, tick: u64) -> Vec<Broadcast> {
        (0..self.robots.len())
            .map(|i| {
                let f = self.frame(i, tick, &[]);
                let mut a = Action::new(i as u32, tick, 0.0, shared::wire::RobotState::Forward);
                super::lcs::fill_broadcast(&mut a, &f, |_| false);
                a.broadcast
            })
            .collect()
    }

    /// Steps every controller on its frame at `tick`, hearing `heard`.
    pub fn step(
        &self,
        controllers: &mut [Box<dyn Controller>],
        tick: u64,
        heard: &[Broadcast],
    ) -> Vec<Action> {
        controllers
            .iter_mut()
            .enumerate()
            .map(|(i, c)| c.step(&self.frame(i, tick, heard)))
            .collect()
    }
}

/// A configuration for robot `id` with the scenario defaults (α = β = 1, r = 1,
/// r_a = 0.2, bridge annulus from 0.8, both avoidance layers on).
pub(crate) fn config(id: u32, algorithm: Algorithm) -> ControllerConfig {
    ControllerConfig {
        id,
        robots: 16,
        seed: 1000 + u64::from(id),
        algorithm,
        alpha: 1,
        beta: 1,
        radius: 1.0,
        step_length: 0.1,
        avoid_radius: 0.2,
        bridge_inner_radius: 0.8,
        collision_avoidance: true,
        bridge_avoidance: true,
        follow_heading: shared::scenario::FollowHeading::Exact,
        follow_timing: shared::scenario::FollowTiming::Sensed,
        follow_priority: shared::scenario::FollowPriority::Chain,
        lone_turn: shared::scenario::LoneTurn::Keep,
        rules: shared::rules::Rules::default(),
        control: None,
        processes: false,
        clock_steps: vec![],
    }
}

/// The broadcasts of some actions.
pub(crate) fn broadcasts(actions: &[Action]) -> Vec<Broadcast> {
    actions.iter().map(|a| a.broadcast).collect()
}
