//! **observe** — everything that looks at a run without steering it: the [`sink`] every
//! transport feeds, the swarm [`metrics`] from truth (thesis §6.2), the run's files
//! ([`output`]: `metrics.csv`, `poses.csv`, `summary.json`, the output folder), the
//! [`events`] log, [`record`]ings, their [`replay`], and the terminal view ([`watch`]).
//!
//! May use: `scenario`, `usage`.

pub mod events;
pub mod metrics;
pub mod output;
pub mod record;
pub mod replay;
pub mod sink;
pub mod watch;
