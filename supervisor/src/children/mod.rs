//! **children** — a run's child processes on this machine: how a child is started, put in
//! the run's group, watched and reaped ([`process`]), and where its output goes
//! ([`logs`]). Both the local fleet and a host agent's robots start theirs here.
//!
//! May use: nothing of the crate.

pub mod logs;
pub mod process;
