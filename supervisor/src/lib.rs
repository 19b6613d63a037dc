//! The user's entry point: launches a run, computes the swarm metrics, writes results.
//!
//! - [`cli`]: the command line; [`run`]: resolving a scenario, the output folder and the
//!   summary.
//! - [`placement`]: the seeded, connected initial layout.
//! - [`engine`]: the [`engine::TickSink`] every transport feeds, and the in-process transport.
//! - [`multiprocess`] and [`fleet`]: the iceoryx2 transport — starting, watching, reaping.
//! - [`metrics`]: connected robots, sub-swarms and distance travelled, from truth.
//! - [`output`]: `metrics.csv`, `poses.csv`, `summary.json`.
//! - [`events`] and [`faults`]: fault injection and the events log.
//! - [`study`]: timing studies (asynchrony, delay, loss).
//! - [`sweep`] and [`plot`]: parameter sweeps and the thesis's figures.
//! - [`record`], [`replay`] and [`watch`]: recordings and the live view.
//! - [`matrix`] and [`matrix_run`]: the thesis's macroscopic matrix model, as a transport.
#![warn(missing_docs)]

pub mod affinity;
pub mod cli;
pub mod engine;
pub mod events;
pub mod faults;
pub mod fleet;
pub mod matrix;
pub mod matrix_run;
pub mod metrics;
pub mod multiprocess;
pub mod output;
pub mod placement;
pub mod plot;
pub mod pool;
pub mod record;
pub mod replay;
pub mod run;
pub mod study;
pub mod sweep;
pub mod watch;
