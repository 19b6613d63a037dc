//! **batch** — what a sweep and a study share: a list of [`job::Job`]s (a scenario and the
//! labels its row carries), each run into one row of a caller-given [`job::RunRow`] type on
//! the worker [`pool`](super::pool), then the tables, the JSON file and the plots
//! ([`pipeline::run`]). What planning shares — the base scenario, the limits, the run
//! folder — is [`plan`]. A sweep or a study only says how to build its jobs and its rows.

pub mod job;
pub mod pipeline;
pub mod plan;
