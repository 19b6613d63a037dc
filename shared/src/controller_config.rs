//! What a robot process is told at start: its id, its own seed and the controller's
//! parameters. Never the layout or anyone else's state (rule 1).

use crate::ids::RobotId;
use crate::rng::{derive, Domain};
use crate::rules::Rules;
use crate::scenario::{
    Algorithm, ControlInput, FollowHeading, FollowPriority, FollowTiming, LoneTurn, Scenario,
};
use serde::{Deserialize, Serialize};

/// A robot's configuration, passed to its process as JSON.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerConfig {
    /// The robot's own id.
    pub id: RobotId,
    /// Fleet size, so the robot can reject ids outside it.
    pub robots: u32,
    /// The robot's own seed, derived from (run seed, id).
    pub seed: u64,
    /// Which controller to run.
    pub algorithm: Algorithm,
    /// α.
    pub alpha: u32,
    /// β.
    pub beta: u32,
    /// Connectivity radius `r` (the robot's own sensing threshold).
    pub radius: f64,
    /// Step length `d`: how far the robot moves along its heading each tick.
    pub step_length: f64,
    /// Avoidance radius `r_a`.
    pub avoid_radius: f64,
    /// Inner radius of the bridge-avoidance annulus.
    pub bridge_inner_radius: f64,
    /// Collision-avoidance layer on.
    pub collision_avoidance: bool,
    /// Bridge-avoidance layer on.
    pub bridge_avoidance: bool,
    /// Improved: the heading a follower adopts.
    pub follow_heading: FollowHeading,
    /// Improved: when a follower knows it is in a bridge robot's annulus.
    pub follow_timing: FollowTiming,
    /// Improved: how Follow priority is decided.
    pub follow_priority: FollowPriority,
    /// Improved: the density turn of a robot that senses no one.
    pub lone_turn: LoneTurn,
    /// Improved: its rules, resolved from the scenario's variant and choices.
    pub rules: Rules,
    /// Control input, if any.
    pub control: Option<ControlInput>,
    /// Whether the controller may start processes in its box (the scenario's
    /// `robot_processes`).
    #[serde(default)]
    pub processes: bool,
    /// Its clock-steps (async): (tick, jump in run-clock ms), from the fault schedule.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub clock_steps: Vec<(u64, f64)>,
}

impl ControllerConfig {
    /// The configuration of robot `id` in `scenario`.
    pub fn for_robot(scenario: &Scenario, id: RobotId) -> Self {
        Self {
            id,
            robots: scenario.robots,
            seed: derive(scenario.seed, Domain::Robot, &[u64::from(id)]),
            algorithm: scenario.algorithm_of(id).clone(),
            alpha: scenario.alpha,
            beta: scenario.beta,
            radius: scenario.radius,
            step_length: scenario.step_length,
            avoid_radius: scenario.avoid_radius,
            bridge_inner_radius: scenario.bridge_inner_radius,
            collision_avoidance: scenario.collision_avoidance,
            bridge_avoidance: scenario.bridge_avoidance,
            follow_heading: scenario.follow_heading,
            follow_timing: scenario.follow_timing,
            follow_priority: scenario.follow_priority,
            lone_turn: scenario.lone_turn,
            rules: scenario.rules(),
            control: scenario.control,
            processes: scenario.robot_processes,
            clock_steps: scenario
                .faults
                .clock_steps(scenario.seed, scenario.robots)
                .into_iter()
                .filter(|s| s.0 == id)
                .map(|(_, at, ms)| (at, ms))
                .collect(),
        }
    }
}
