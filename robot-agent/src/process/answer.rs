//! How a robot answers a frame, in either loop: its controller's action, an action the
//! medium drops for an answer that is not one, or [`ControllerFailed`] for a raise.

use crate::brain::{ControllerError, StepError};
use anyhow::Result;
use shared::wire::{Action, Frame, RobotState};

/// The robot's controller raised: the robot stops.
#[derive(Debug, thiserror::Error)]
#[error("controller error {}: {error}", at(*.tick))]
pub struct ControllerFailed {
    /// The tick of the frame it raised on; `None` when it raised at construction.
    pub tick: Option<u64>,
    /// What it raised.
    pub error: ControllerError,
}

pub(super) fn at(tick: Option<u64>) -> String {
    tick.map_or("at construction".into(), |t| format!("at tick {t}"))
}

pub(super) static NAME: std::sync::OnceLock<&'static str> = std::sync::OnceLock::new();

/// The robot binary's name, for its messages.
pub fn binary_name() -> &'static str {
    NAME.get().copied().unwrap_or("robot-agent")
}

/// Runs the controller's `step` on one frame: the action to send. An answer that is not an
/// action becomes one the medium drops and counts (reported on stderr the first time);
/// a raise is [`ControllerFailed`].
pub(crate) fn decide(
    frame: &Frame,
    warned: &mut bool,
    step: impl FnOnce(&Frame) -> Result<Action, StepError>,
) -> Result<Action> {
    match step(frame) {
        Ok(a) => Ok(a),
        Err(StepError::Garbage(why)) => {
            if !std::mem::replace(warned, true) {
                eprintln!(
                    "{} {}: tick {}: {why}; the answer is dropped (and every such one after it)",
                    binary_name(),
                    frame.robot,
                    frame.tick
                );
            }
            Ok(Action::new(
                frame.robot,
                frame.tick,
                f64::NAN,
                RobotState::Forward,
            ))
        }
        Err(StepError::Raised(error)) => Err(ControllerFailed {
            tick: Some(frame.tick),
            error,
        }
        .into()),
    }
}
