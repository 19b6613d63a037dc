//! One run of a batch: the [`Job`] (a scenario and its labels), the row type a batch
//! collects ([`RunRow`]) and running the one into the other ([`run_job`]).

use crate::lab::BatchDir;
use crate::observe::output::{Reason, Summary};
use crate::observe::run_dir::RunDir;
use crate::run::execute;
use anyhow::{Context, Result};
use shared::scenario::Scenario;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

/// One run of a batch.
#[derive(Clone, Debug)]
pub struct Job<L> {
    /// Folder name under `runs/`.
    pub name: String,
    /// The scenario, `out` set to the run's folder.
    pub scenario: Scenario,
    /// What the row says of the run besides its scenario (a sweep's placement, a study's
    /// value).
    pub labels: L,
}

impl<L> Job<L> {
    /// A job run into `batch_dir/runs/name`. Its radio log and trace, if the scenario
    /// asks for them, go into that folder under their file names: one path for every run
    /// would have the runs write one file over the other, at the same time.
    pub fn new(batch_dir: &Path, name: String, mut scenario: Scenario, labels: L) -> Self {
        let dir = batch_dir.join(BatchDir::RUNS).join(&name);
        let own = |file: &Option<PathBuf>| {
            file.as_ref()
                .map(|f| dir.join(f.file_name().unwrap_or(f.as_os_str())))
        };
        scenario.radio_log = own(&scenario.radio_log);
        scenario.trace = own(&scenario.trace);
        scenario.out = Some(dir);
        Self {
            name,
            scenario,
            labels,
        }
    }

    /// The run's folder relative to the batch folder (the rows' `dir` column).
    pub fn dir(&self) -> String {
        format!("{}/{}", BatchDir::RUNS, self.name)
    }
}

/// A row of a batch's table: one run that was started.
pub trait RunRow: Send + Sized {
    /// The labels of the jobs the rows are of.
    type Labels;

    /// The row of `job` before it runs; it stays so, ended by [`Reason::Error`], when the
    /// run cannot start.
    fn planned(job: &Job<Self::Labels>) -> Self;

    /// Fills in what the run's `summary` and its folder `run` say. An error names a file
    /// that could not be read; the figures that could are filled in all the same.
    fn ran(&mut self, summary: &Summary, run: &RunDir) -> Result<()>;

    /// How the run ended.
    fn reason(&self) -> Reason;
}

/// Runs `job` into its row; never fails: a failure is the row's reason, and the note (for
/// the progress display) says why.
pub fn run_job<R: RunRow>(
    job: &Job<R::Labels>,
    bin_dir: Option<&Path>,
    stop: &AtomicBool,
) -> (R, Option<String>) {
    let mut row = R::planned(job);
    let dir = job.scenario.out.clone().unwrap_or_default();
    let outcome = std::fs::create_dir_all(&dir)
        .with_context(|| format!("creating {}", dir.display()))
        .and_then(|_| execute(&job.scenario, &dir, bin_dir, stop));
    let summary = match outcome {
        Ok(o) => o.summary,
        Err(e) => return (row, Some(format!("{}: {e:#}", job.name))),
    };
    // Why the run ended early says more than a figure missing because of it.
    let ended = summary
        .detail
        .as_ref()
        .map(|d| format!("{}: {} ({d})", job.name, summary.reason));
    let unread = row
        .ran(&summary, &RunDir::new(&dir))
        .err()
        .map(|e| format!("{}: {e:#}", job.name));
    (row, ended.or(unread))
}
