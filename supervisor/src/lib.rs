//! The user's entry point: launches a run, computes the swarm metrics, writes results.
//!
//! The folders are the rooms a run goes through, in the order it meets them:
//!
//! - [`cli`]: the top of the command line; it only composes each room's arguments.
//! - [`lab`]: many runs at once — sweeps, timing studies, their plots and worker pool.
//! - [`run`]: one run, start to end (`supervisor run`).
//! - [`engines`]: the in-process transports — the inproc engine and the matrix model.
//! - [`fleet`]: the iceoryx2 transport — medium and robot processes, CPUs, faults.
//! - [`view`]: the browser view (`serve`) and video export (`render`).
//! - [`hosts`]: robots on other machines over Zenoh — the host agent (`supervisor host`),
//!   the bridge that stands in for a host's robots, sealed orders, the clock offset.
//! - [`children`]: a child process of a run — started in the run's group, reaped, its log.
//! - [`observe`]: what looks at a run — the tick sink, metrics, files, events,
//!   recordings, replay and the terminal view.
//! - [`scenario`]: what the user asked for — flags and TOML resolved into a `Scenario`,
//!   where the binaries are, the initial layout.
//! - [`usage`]: the bad-input error every room may raise.
//!
//! **Dependency direction:** each room uses only rooms below it in this list, except
//! that `engines`, `fleet` and `view` are peers that never use each other (`cli` → `lab` →
//! `run` → `engines` | `fleet` | `view` → `hosts` → `children` → `observe` → `scenario` → `usage`). The unit test
//! `rooms::no_room_uses_a_room_above_it` reads every `crate::` path in the crate's
//! non-test code and fails on any that points the other way.
#![warn(missing_docs)]

/// `println!` that a closed stdout cannot make panic: when the reader has gone
/// (`supervisor study plot DIR | head -1`) the printing stops, not the command's work.
macro_rules! say {
    ($($line:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stdout(), $($line)*);
    }};
}

pub mod children;
pub mod cli;
pub mod engines;
pub mod fleet;
pub mod hosts;
pub mod lab;
pub mod observe;
pub mod run;
pub mod scenario;
pub mod usage;
pub mod view;

#[cfg(test)]
mod rooms;
