//! **children** — a run's child processes on this machine: how a child is started, put in
//! the run's group, watched and reaped ([`process`]), where its output goes ([`logs`]),
//! and robots forked from a run's fork server instead of exec'd ([`fork_server`]). Both
//! the local fleet and a host agent's robots start theirs here.
//!
//! May use: nothing of the crate.

pub mod fork_server;
pub mod logs;
pub mod process;
