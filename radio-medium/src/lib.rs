//! The radio medium: sole owner of ground truth, and the only place sensing happens (in
//! its own process, or in its port workers from the world it hands them).
//!
//! - [`World`]: every robot's true pose, state and alive flag.
//! - [`reach`]: who is within whose range (a spatial index, not an O(N²) scan).
//! - [`sensor`]: what a receiver measures of a neighbour — range noise and BOM
//!   quantisation — seeded per (tick, receiver, sender) so nothing depends on arrival order.
//! - [`bom`]: the same BOM sectors computed without an `atan2` per neighbour.
//! - [`Medium`]: one tick's sensing ([`Medium::sense_into`]) and stepping
//!   ([`Medium::step`]), pure functions of (world, actions, seed, tick). Both transports —
//!   the `radio-medium` process and the supervisor's in-process engine — run this code.
//! - [`link`]: whether a message on a link is lost (Bernoulli, Gilbert–Elliott,
//!   distance), from hashes of the seed and who and when.
//! - [`delay`]: lockstep radio delays, whole ticks a broadcast is held on its link.
//! - [`freeze`]: a sensor-freeze's kept frames.
//! - [`radio_log`]: `--radio-log`, a CSV row per broadcast offered on a link.
//! - [`cleanup`]: removing a run's iceoryx2 files when it is over.
//! - [`cpus`]: which CPU a process of a `split` run goes on.
//! - [`fatal`]: a message on stderr before a fault in shared memory ends the process.
//! - [`process`]: the `radio-medium` process loop over iceoryx2.
//!
//! Tick order: at tick `n` the medium senses every live robot's frame from the world at
//! `n` and the broadcasts sent with the actions of `n − 1`; each robot answers with its
//! action for `n`; [`Medium::step`] then turns each robot to its new heading and moves
//! it `d` along it, giving the world at `n + 1`. A robot that did not answer keeps its
//! heading and broadcasts nothing that tick.
#![warn(missing_docs)]

pub mod bom;
pub mod cleanup;
pub mod cpus;
pub mod delay;
pub mod fatal;
pub mod freeze;
pub mod link;
pub mod process;
pub mod radio_log;
pub mod reach;
pub mod run_group;
pub mod sensor;
mod world;

pub use world::{
    cut, initial_truth, Fate, Medium, MediumParams, SenseScratch, SenseStats, Sensing, World,
    WorldView,
};
