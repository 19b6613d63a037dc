//! **engines** — the transports that step a whole swarm inside this process: the
//! [`inproc`] engine (the very `radio_medium::Medium` and `robot_agent` controllers the
//! processes run) and the thesis's macroscopic [`matrix`] model (chapters 3-4, grid
//! alpha), run by [`matrix_run`]. Each feeds the run's one
//! [`TickSink`](crate::observe::sink::TickSink).
//!
//! May use: `observe`, `scenario`, `usage`.

pub mod inproc;
pub mod matrix;
pub mod matrix_run;
mod prefetch;
