//! The swarm's vocabulary, shared by every process of a run.
//!
//! - [`wire`]: the `#[repr(C)]` messages that cross shared memory — [`wire::Frame`]
//!   (medium → robot: only what the robot can sense and hear), [`wire::Action`]
//!   (robot → medium: the heading it turns to and what it broadcasts) and
//!   [`wire::RobotTruth`]/[`wire::SnapshotHeader`] (medium → supervisor: ground truth).
//!   Each has a validator, because a sample in shared memory is input from outside.
//! - [`scenario`]: the run's configuration as read from TOML and flags, and its validation.
//! - [`settings`]: how a setting is declared once (key, type, default, doc, flag), for the
//!   scenario and the faults alike.
//! - [`rules`]: the improved algorithm's variants (`thesis`, `robust`) and their rules.
//! - [`faults`]: the fault schedule (kill, pause, respawn, chaos) and its syntax.
//! - [`controller_config`]: the part of the scenario a robot is allowed to know.
//! - [`geometry`]: angles, BOM sectors, grid directions and the connectivity predicate.
//! - [`rng`]: deterministic seed derivation, so results do not depend on message order.
//! - [`ipc`]: iceoryx2 configuration and service names for one isolated run.
//! - [`lives`]: which life (generation of its services) each robot of a run is in.
//! - [`timeline`]: the marks a traced process records for `--trace`, and their file.
//! - [`doorbell`]: the run's wake-ups, futex words in one shared-memory segment.
//! - [`segment`]: how such a segment is made, opened and checked (the doorbell's, the
//!   lives').
//!
//! Stepping, sensing and control live in their own crates. What runs here is what every
//! process of a run must do the same way: validate, derive seeds, convert the run clock,
//! write and read a traced process's timeline file, and map the two shared-memory
//! segments they all share ([`doorbell`], [`lives`]).
#![warn(missing_docs)]

pub mod clock;
pub mod controller_config;
pub mod cpu_latency;
pub mod doorbell;
pub mod faults;
pub mod geometry;
pub mod ids;
pub mod ipc;
pub mod lives;
pub mod rng;
pub mod scenario;
pub mod segment;
pub mod settings;
pub use scenario::rules;
pub mod timeline;
pub mod wire;

pub use ids::RobotId;
