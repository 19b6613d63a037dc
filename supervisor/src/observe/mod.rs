//! **observe** — everything that looks at a run without steering it: the [`sink`] every
//! transport feeds, the swarm [`metrics`] from truth (thesis §6.2), the run's files
//! ([`output`]: `metrics.csv`, `poses.csv`, `summary.json`, the output folder), the
//! [`events`] log, [`record`]ings, their [`replay`], the terminal view ([`watch`]), and
//! the display list every picture of a tick is drawn from ([`scene`]), and how a reader
//! opens the files it is pointed at ([`files`]: no link followed, only regular files,
//! bounded reads; the run folder's lock that says a run is live), and the run's
//! [`timeline`] trace (`--trace`), how the swarm came back from each fault
//! ([`recovery`]), and the faults that last as [`spans`] of ticks. A run folder's file names are said once, in [`run_dir`].
//!
//! May use: `scenario`, `usage`.

pub mod events;
pub mod files;
pub mod font;
pub mod metrics;
pub mod output;
pub mod record;
pub mod recovery;
pub mod replay;
pub mod run_dir;
pub mod scene;
pub mod sink;
pub mod spans;
pub mod table;
pub mod timeline;
pub mod watch;
