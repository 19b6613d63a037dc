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

pub mod brain;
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

pub use brain::{reads_nothing, Builder, Controller, ControllerError, Readable, Recall, StepError};
pub use controller::{build, build_rust, PYTHON_BINARY};
pub use senses::Senses;
pub use shared::controller_config::ControllerConfig;
