//! The thesis's alpha algorithm on the grid (chapter 3), the microscopic model of §3.3.
//!
//! Each tick the robot computes its own row of the macroscopic matrices: `Connect` from
//! its sensed ranges (at least α neighbours within `r`), the next `State` by
//! `(State ∧ Connect) ⊕ Connect` (Table 1), and the next direction from the
//! State-Connect pair (Table 2). Encodings as in the thesis: `Connect` 0 = connected,
//! `State` 0 = Forward, directions N `00`, S `01`, E `10`, W `11`.
//!
//! Layers: collision avoidance (Table 3, a U-turn) beats the control input (Table 4),
//! which beats the coherence rules. The Fw/Coh state always follows Table 1; the state
//! reported for the tick is `Avoidance` when that layer fired.

use super::avoidance::CollisionObserver;
use super::connections::connections;
use super::control_input::active_heading;
use crate::brain::Controller;
use shared::controller_config::ControllerConfig;
use shared::geometry::GridDirection;
use shared::wire::{Action, Frame, RobotState};

/// `State(n+1) = (State(n) ∧ Connect(n)) ⊕ Connect(n)` (Table 1). `true` = Coherence in
/// `state`, `true` = not connected in `connect`.
pub fn next_state(state: bool, connect: bool) -> bool {
    (state & connect) ^ connect
}

/// `Direction(n+1) = State-Connect ⊕ Direction(n)`, with all-ones rows zeroed (Table 2).
pub fn next_direction(state: bool, connect: bool, dir: GridDirection) -> GridDirection {
    let (s, c) = if state && connect {
        (false, false)
    } else {
        (state, connect)
    };
    let (d1, d2) = dir.bits();
    GridDirection::from_bits(d1 ^ s, d2 ^ c)
}

/// `Direction(n+1) = Observer-Dummy ⊕ Direction(n)` for a threatened robot (Table 3):
/// Observer `0` and Dummy `1`, i.e. XOR with `0 1`, a U-turn.
pub fn avoidance_direction(dir: GridDirection) -> GridDirection {
    let (d1, d2) = dir.bits();
    GridDirection::from_bits(d1, !d2)
}

/// `Direction(n+1) = (Input ⊕ Direction(n)) ⊕ Direction(n)` (Table 4).
pub fn input_direction(input: GridDirection, dir: GridDirection) -> GridDirection {
    let ((i1, i2), (d1, d2)) = (input.bits(), dir.bits());
    GridDirection::from_bits((i1 ^ d1) ^ d1, (i2 ^ d2) ^ d2)
}

/// Grid alpha for one robot.
#[derive(Debug)]
pub struct AlphaGrid {
    cfg: ControllerConfig,
    coherence: bool,
    observer: CollisionObserver,
}

impl AlphaGrid {
    /// A robot that starts in the Forward state.
    pub fn new(cfg: &ControllerConfig) -> Self {
        Self {
            cfg: cfg.clone(),
            coherence: false,
            observer: CollisionObserver::new(),
        }
    }
}

impl Controller for AlphaGrid {
    fn step(&mut self, frame: &Frame) -> Action {
        let dir = GridDirection::nearest(frame.compass);
        let connect = connections(frame, self.cfg.radius) < self.cfg.alpha as usize;
        let threatened = self.observer.threatened(frame, self.cfg.avoid_radius);
        let new_dir = if self.cfg.collision_avoidance && threatened {
            avoidance_direction(dir)
        } else if let Some(h) = active_heading(self.cfg.control, frame.tick) {
            input_direction(GridDirection::nearest(h), dir)
        } else {
            next_direction(self.coherence, connect, dir)
        };
        self.coherence = next_state(self.coherence, connect);
        let reported = if self.cfg.collision_avoidance && threatened {
            RobotState::Avoidance
        } else if self.coherence {
            RobotState::Coherence
        } else {
            RobotState::Forward
        };
        Action::new(frame.robot, frame.tick, new_dir.heading(), reported)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::geometry::GridDirection::{East as E, North as N, South as S, West as W};

    #[test]
    fn table_1_every_row() {
        // (State n, Connect n) -> State n+1
        for (s, c, want) in [
            (false, false, false),
            (false, true, true),
            (true, true, false),
            (true, false, false),
        ] {
            assert_eq!(next_state(s, c), want, "state {s} connect {c}");
        }
    }

    #[test]
    fn table_2_every_row() {
        let rows = [
            // Fw + con -> Fw: unchanged
            ((false, false), [(N, N), (S, S), (E, E), (W, W)]),
            // Fw + ~con -> 180°
            ((false, true), [(N, S), (S, N), (E, W), (W, E)]),
            // Coh + ~con -> Fw: row zeroed, unchanged
            ((true, true), [(N, N), (S, S), (E, E), (W, W)]),
            // Coh + con -> right (N, S) or left (E, W)
            ((true, false), [(N, E), (S, W), (E, N), (W, S)]),
        ];
        for ((s, c), cases) in rows {
            for (from, to) in cases {
                assert_eq!(
                    next_direction(s, c, from),
                    to,
                    "state {s} connect {c} from {from:?}"
                );
            }
        }
    }

    #[test]
    fn table_3_every_row() {
        for (from, to) in [(N, S), (S, N), (E, W), (W, E)] {
            assert_eq!(avoidance_direction(from), to);
        }
    }

    #[test]
    fn table_4_every_row() {
        for input in GridDirection::ALL {
            for dir in GridDirection::ALL {
                assert_eq!(
                    input_direction(input, dir),
                    input,
                    "input {input:?} dir {dir:?}"
                );
            }
        }
    }
}
