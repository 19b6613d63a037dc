//! What a controller is to the host that runs it: the [`Controller`] trait, the
//! [`Recall`] of the previous frame, why a step gives no action, and how a robot binary
//! builds one. Apart from the crate root, which re-exports it, so the controllers and
//! their hosts name it without naming the root that names them.

use crate::senses::{self, Senses};
use shared::controller_config::ControllerConfig;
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
