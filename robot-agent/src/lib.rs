//! One robot's brain, and the process that hosts it.
//!
//! A [`Controller`] sees only a [`Frame`] — its own compass, the neighbours its IR/BOM
//! sensors report and the broadcasts its radio heard — and answers with an [`Action`]:
//! the heading to turn to, its state and what to broadcast. This crate depends on
//! `shared` only, so Cargo's dependency graph keeps world truth out of reach (rule 1).
//!
//! - [`controller`]: the thesis's controllers (grid alpha, continuous alpha, beta,
//!   improved) and the layers they share (collision avoidance, control input).
//! - [`python`]: the Python door: a class in a user's file as a controller, run by an
//!   embedded CPython that is handed the same frame, as plain values. Only with the cargo
//!   feature `python` (it needs libpython); [`python_door`] is what callers use, and
//!   refuses a Python controller with how to build the door when it is not built.
//! - [`build`]: picks the controller a [`ControllerConfig`] names; [`build_rust`] the
//!   same without the Python door.
//! - [`port`]: the robot's side of the transport (its two services and the doorbell).
//! - [`Recall`]: a host that keeps a robot's previous frame hands it over on request
//!   ([`Controller::try_step_recalling`]); the in-process engine does, so that no
//!   controller copies every frame it sees.
//! - [`Senses`]: what a controller reads — a frame, or the in-process engine's view of
//!   the medium's buffers ([`Controller::try_step_senses`]), so that no frame is filled.
//! - [`sandbox`]: the box a robot process enters before its controller's first line.
//! - [`fork_server`]: a loaded robot binary that starts a run's robots by forking itself
//!   (`supervisor run --spawn fork`), each child then a robot as [`process`] runs one.
//! - [`process`]: the robot process loop over iceoryx2, and [`cli`] its command line,
//!   shared by the two robot binaries: `robot-agent` (Rust controllers; it never loads
//!   libpython, ~1.2 MiB less private memory per robot) and `robot-agent-python` (built only
//!   with the feature `python`).
#![warn(missing_docs)]

pub mod cli;
pub mod controller;
pub mod fork_server;
pub mod port;
pub mod process;
#[cfg(feature = "python")]
pub mod python;
pub mod python_door;
pub mod sandbox;
pub mod senses;

pub use controller::{build, build_rust, PYTHON_BINARY};
pub use senses::Senses;
pub use shared::controller_config::ControllerConfig;
use shared::wire::{Action, Frame};

/// Makes the controller a configuration names: what a robot binary can run.
pub type Builder = fn(&ControllerConfig) -> Result<Box<dyn Controller>, ControllerError>;

/// What the controller a configuration names may read inside its box (see [`sandbox`]):
/// nothing for a Rust one, `python::readable` for a Python one.
pub type Readable = fn(&ControllerConfig) -> Vec<std::path::PathBuf>;

/// The [`Readable`] of controllers that read no file.
pub fn reads_nothing(_: &ControllerConfig) -> Vec<std::path::PathBuf> {
    Vec::new()
}

/// A robot controller, in the spirit of ARGoS's `CCI_Controller`: sensors in, actuators
/// out, nothing else.
pub trait Controller: Send {
    /// One control step: the frame sensed at tick `n` in, the action for tick `n` out.
    /// The action takes effect in the step from `n` to `n + 1`.
    fn step(&mut self, frame: &Frame) -> Action;

    /// [`Controller::step`] for hosts that must survive their controller: a controller
    /// written outside Rust can raise, or answer with something that is not an action.
    /// The robot hosts call this; Rust controllers cannot fail, and keep the default.
    fn try_step(&mut self, frame: &Frame) -> Result<Action, StepError> {
        Ok(self.step(frame))
    }

    /// [`Controller::try_step`] for a host that keeps the robot's previous frame itself
    /// and hands it over through `recall` when asked, so that the controller need not
    /// copy every frame (the in-process engine: 17 KB per robot-tick). A host calls either
    /// this or the other steps for a robot, never both. Controllers that remember no
    /// frame keep the default.
    fn try_step_recalling(
        &mut self,
        frame: &Frame,
        recall: &mut dyn Recall,
    ) -> Result<Action, StepError> {
        let _ = recall;
        self.try_step(frame)
    }

    /// [`Controller::try_step_recalling`] for a host that holds the readings elsewhere
    /// (the in-process engine reads the medium's buffers in place). The default fills
    /// `frame`, the host's scratch, from `senses` and steps on it; a controller that
    /// reads [`Senses`] directly overrides it and never touches `frame`.
    fn try_step_senses(
        &mut self,
        senses: &dyn Senses,
        recall: &mut dyn Recall,
        frame: &mut Frame,
    ) -> Result<Action, StepError> {
        senses::fill_frame(senses, frame);
        self.try_step_recalling(frame, recall)
    }
}

/// The frame a robot stepped on before this one, kept by its host (rule 1 holds: it is
/// what the robot itself sensed and heard).
pub trait Recall {
    /// The previous frame, `None` before the first step.
    fn previous(&mut self) -> Option<&Frame>;
}

/// Why a controller gave no action for a frame.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum StepError {
    /// It raised: the robot stops (its process exits; in-process it is marked dead).
    #[error("{0}")]
    Raised(ControllerError),
    /// It answered with something that is not a valid action: the answer is dropped and
    /// counted as an invalid sample, as the medium does with any garbage sample.
    #[error("not an action: {0}")]
    Garbage(String),
}

/// An error raised inside a controller (a Python exception), with its traceback.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{last_line}")]
pub struct ControllerError {
    /// The exception's last line, e.g. `ZeroDivisionError: division by zero`.
    pub last_line: String,
    /// The whole traceback, as Python prints it.
    pub traceback: String,
}
