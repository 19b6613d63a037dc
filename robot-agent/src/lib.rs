//! One robot's brain, and the process that hosts it.
//!
//! A [`Controller`] sees only a [`Frame`] — its own compass, the neighbours its IR/BOM
//! sensors report and the broadcasts its radio heard — and answers with an [`Action`]:
//! the heading to turn to, its state and what to broadcast. This crate depends on
//! `shared` only, so Cargo's dependency graph keeps world truth out of reach (rule 1).
//!
//! - [`controller`]: the thesis's controllers (grid alpha, continuous alpha, beta,
//!   improved) and the layers they share (collision avoidance, control input).
//! - [`build`]: picks the controller a [`ControllerConfig`] names.
//! - [`process`]: the `robot-agent` process loop over iceoryx2.
#![warn(missing_docs)]

pub mod controller;
pub mod process;

pub use controller::build;
pub use shared::controller_config::ControllerConfig;
use shared::wire::{Action, Frame};

/// A robot controller, in the spirit of ARGoS's `CCI_Controller`: sensors in, actuators
/// out, nothing else.
pub trait Controller: Send {
    /// One control step: the frame sensed at tick `n` in, the action for tick `n` out.
    /// The action takes effect in the step from `n` to `n + 1`.
    fn step(&mut self, frame: &Frame) -> Action;
}
