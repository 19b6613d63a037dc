//! **view** — looking at runs in a browser and as video: the web [`server`]
//! (`supervisor serve`, and `supervisor run --serve`) over the [`runs`] under a folder
//! (their CSV files a [`table`] page at a time),
//! and [`render`] (`supervisor render`), which draws frames with [`draw`]. Both draw the
//! [`Scene`](crate::observe::scene::Scene) of a tick, so the page and a video frame show
//! the same swarm. Viewers only read a run's files; they never slow or change it.
//!
//! May use: `observe`, `scenario`, `usage`.

pub mod draw;
pub mod listener;
pub mod refusal;
pub mod render;
pub mod runs;
pub mod server;
pub mod table;
