//! The alpha algorithm (thesis §3.1, transitions 1-4) with continuous headings.
//!
//! `Fw + ~con` turns 180° into Coherence; `Coh + con` turns ±90° into Forward; the other
//! two keep the heading. Layers as in the grid model (§4.4): collision avoidance (a
//! U-turn) beats the control input, which beats the coherence rules.
//!
//! Choices the thesis leaves open:
//! - The ±90° of transition 4 is a fair coin from the robot's own generator (Table 2
//!   keys it on the grid direction, which continuous headings do not have).
//! - The Fw/Coh state follows Table 1 even on ticks a higher layer steers, as on the grid.
//! - The robot broadcasts every sensed neighbour (id, range), unused by alpha itself, so
//!   the radio carries the same load under every controller.

use super::avoidance::CollisionObserver;
use super::connections::connections;
use super::control_input::active_heading;
use super::lcs::fill_broadcast;
use crate::brain::Controller;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use shared::controller_config::ControllerConfig;
use shared::geometry::wrap_angle;
use shared::wire::{Action, Frame, RobotState};
use std::f64::consts::{FRAC_PI_2, PI};

/// Continuous-heading alpha for one robot.
#[derive(Debug)]
pub struct AlphaContinuous {
    cfg: ControllerConfig,
    coherence: bool,
    observer: CollisionObserver,
    rng: ChaCha8Rng,
}

impl AlphaContinuous {
    /// A robot that starts in the Forward state, its coin seeded from `cfg.seed`.
    pub fn new(cfg: &ControllerConfig) -> Self {
        Self {
            cfg: cfg.clone(),
            coherence: false,
            observer: CollisionObserver::new(),
            rng: ChaCha8Rng::seed_from_u64(cfg.seed),
        }
    }
}

impl Controller for AlphaContinuous {
    fn step(&mut self, frame: &Frame) -> Action {
        let connected = connections(frame, self.cfg.radius) >= self.cfg.alpha as usize;
        let threatened = self.observer.threatened(frame, self.cfg.avoid_radius);
        let avoiding = self.cfg.collision_avoidance && threatened;
        let heading = if avoiding {
            frame.compass + PI
        } else if let Some(h) = active_heading(self.cfg.control, frame.tick) {
            h
        } else {
            match (self.coherence, connected) {
                (false, false) => frame.compass + PI,
                (true, true) => {
                    let turn = if self.rng.random_bool(0.5) {
                        FRAC_PI_2
                    } else {
                        -FRAC_PI_2
                    };
                    frame.compass + turn
                }
                _ => frame.compass,
            }
        };
        self.coherence = !self.coherence && !connected;
        let state = if avoiding {
            RobotState::Avoidance
        } else if self.coherence {
            RobotState::Coherence
        } else {
            RobotState::Forward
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
    use shared::scenario::{Algorithm, ControlInput};

    fn robot() -> AlphaContinuous {
        AlphaContinuous::new(&config(0, Algorithm::AlphaContinuous))
    }

    /// Robot 0 heading 1 rad, with a neighbour at `d` when `Some`.
    fn frame(tick: u64, d: Option<f64>) -> Frame {
        let mut robots = vec![(0.0, 0.0, 1.0)];
        robots.extend(d.map(|d| (d, 0.0, 0.0)));
        World::new(1.0, &robots).frame(0, tick, &[])
    }

    fn close(a: f64, b: f64) -> bool {
        wrap_signed(a - b).abs() < 1e-9
    }

    #[test]
    fn a_connected_forward_robot_keeps_its_heading_and_broadcasts_its_neighbours() {
        let a = robot().step(&frame(0, Some(0.5)));
        assert!(close(a.heading, 1.0));
        assert_eq!(a.robot_state(), RobotState::Forward);
        let e = a.broadcast.entries();
        assert_eq!((e.len(), e[0].id, e[0].follow), (1, 1, 0));
        assert!((e[0].range - 0.5).abs() < 1e-12);
    }

    #[test]
    fn losing_connection_turns_back_then_the_next_tick_goes_forward() {
        let mut r = robot();
        let a = r.step(&frame(0, None));
        assert!(close(a.heading, 1.0 + PI));
        assert_eq!(a.robot_state(), RobotState::Coherence);
        // Coh + ~con → Fw, heading unchanged.
        let b = r.step(&frame(1, None));
        assert!(close(b.heading, 1.0));
        assert_eq!(b.robot_state(), RobotState::Forward);
    }

    #[test]
    fn regaining_connection_in_coherence_turns_a_quarter_either_way() {
        let (mut left, mut right) = (false, false);
        for seed in 0..32 {
            let mut cfg = config(0, Algorithm::AlphaContinuous);
            cfg.seed = seed;
            let mut r = AlphaContinuous::new(&cfg);
            r.step(&frame(0, None));
            let a = r.step(&frame(1, Some(0.5)));
            assert_eq!(a.robot_state(), RobotState::Forward);
            left |= close(a.heading, 1.0 + FRAC_PI_2);
            right |= close(a.heading, 1.0 - FRAC_PI_2);
            assert!(close(a.heading, 1.0 + FRAC_PI_2) || close(a.heading, 1.0 - FRAC_PI_2));
        }
        assert!(left && right, "both turns occur over seeds");
    }

    #[test]
    fn collision_avoidance_beats_the_control_input_which_beats_coherence() {
        let mut cfg = config(0, Algorithm::AlphaContinuous);
        cfg.control = Some(ControlInput {
            heading_deg: 90.0,
            from_tick: 0,
        });
        let mut r = AlphaContinuous::new(&cfg);
        // Disconnected, but the input steers.
        let a = r.step(&frame(0, None));
        assert!(close(a.heading, FRAC_PI_2));
        // A neighbour closing in inside r_a: U-turn.
        r.step(&frame(1, Some(0.5)));
        let b = r.step(&frame(2, Some(0.1)));
        assert_eq!(b.robot_state(), RobotState::Avoidance);
        assert!(close(b.heading, 1.0 + PI));
    }

    #[test]
    fn the_same_seed_and_frames_give_the_same_actions() {
        let frames: Vec<Frame> = (0..20)
            .map(|t| frame(t, if t % 3 == 0 { None } else { Some(0.5) }))
            .collect();
        let run = || {
            let mut r = robot();
            frames.iter().map(|f| r.step(f)).collect::<Vec<_>>()
        };
        assert_eq!(run(), run());
    }
}
