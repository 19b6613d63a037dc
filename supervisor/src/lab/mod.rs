//! **lab** — many runs at once: parameter [`sweep`]s (the thesis's chapter-6 protocol),
//! timing [`study`]s, the figures drawn from them ([`plot`]), and the one worker
//! [`pool`] both run their jobs on.
//!
//! May use: `run`, `observe`, `scenario`, `usage`.

pub mod plot;
pub mod pool;
pub mod study;
pub mod sweep;
