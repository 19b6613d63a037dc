//! **fleet** — the iceoryx2 transport: starting one `radio-medium` and N `robot-agent`
//! processes ([`multiprocess`]; each started and reaped by [`crate::children`]), the one process that maps the run's shared
//! memory ([`relay`]), their CPUs
//! ([`affinity`]), what the machine must have for them ([`limits`]), the robots' output
//! ([`crate::children::logs`]) and the faults injected into them ([`faults`]). It feeds the run's
//! [`TickSink`](crate::observe::sink::TickSink) and logs to its
//! [`EventLog`](crate::observe::events::EventLog).
//!
//! May use: `hosts`, `children`, `observe`, `scenario`, `usage`.

pub mod affinity;
pub mod faults;
pub mod limits;
pub mod multiprocess;
pub mod relay;
