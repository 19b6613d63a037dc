//! Running a whole batch: its jobs on the worker pool, one row each, then its tables, its
//! JSON file and its plots, all in the batch folder.

use super::job::{run_job, Job, RunRow};
use crate::lab::BatchDir;
use crate::observe::output::Reason;
use anyhow::{Context, Result};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

/// The labels of the jobs of batch `B`.
pub type Labels<B> = <<B as Batch>::Row as RunRow>::Labels;

/// What a kind of batch (a sweep, a study) says; [`run`] does the rest.
pub trait Batch: Sync {
    /// Its row.
    type Row: RunRow;
    /// Its JSON file's name in the batch folder.
    const JSON: &'static str;

    /// The number of runs.
    fn runs(&self) -> usize;
    /// Run `k` (`k < runs()`), built only when its turn comes: a long batch holds no jobs.
    fn job(&self, k: usize) -> Job<Labels<Self>>;
    /// Shows the progress after each run, `k` counting the finished ones.
    fn finished(&self, k: usize, job: &Job<Labels<Self>>, row: &Self::Row, note: Option<&str>);
    /// Ends the progress display once every run has returned.
    fn all_finished(&self) {}
    /// Writes the tables of `rows` into `dir`.
    fn write_tables(&self, dir: &Path, rows: &[Self::Row]) -> Result<()>;
    /// The fields of the JSON file, in order, each value as JSON text.
    fn json(&self, totals: &Totals) -> Vec<(&'static str, String)>;
    /// Draws the figures of `rows` into `dir/plots/`; returns the files.
    fn draw(&self, dir: &Path, rows: &[Self::Row]) -> Result<Vec<PathBuf>>;
}

/// The counts of a batch that has run.
#[derive(Clone, Copy, Debug)]
pub struct Totals {
    /// Runs planned.
    pub planned: usize,
    /// Runs started (one row each).
    pub recorded: usize,
    /// Runs that completed.
    pub completed: usize,
    /// Runs that failed (neither completed nor interrupted).
    pub failed: usize,
    /// Whether a signal stopped the batch.
    pub interrupted: bool,
    /// Runs at a time.
    pub workers: usize,
    /// Wall time of the batch, s.
    pub wall_seconds: f64,
}

impl Totals {
    /// The exit code: 130 when stopped by a signal, 1 when some run did not complete.
    pub fn exit_code(&self) -> u8 {
        if self.interrupted {
            130
        } else if self.completed < self.planned {
            1
        } else {
            0
        }
    }
}

/// A batch that has run.
pub struct Ran<R> {
    /// One per run started, in job order.
    pub rows: Vec<R>,
    /// Its counts.
    pub totals: Totals,
    /// `; N plot files in DIR/plots` when the plots were drawn, else empty.
    pub plot_note: String,
}

/// Runs the jobs of `batch`, `jobs` at a time, into the prepared folder `dir`, and writes
/// the tables, the JSON file and (unless `no_plots`, or when nothing completed) the plots.
pub fn run<B: Batch>(
    batch: &B,
    dir: &Path,
    jobs: usize,
    bin_dir: Option<&Path>,
    no_plots: bool,
    stop: &AtomicBool,
) -> Result<Ran<B::Row>> {
    let started = Instant::now();
    let planned = batch.runs();
    let workers = workers(jobs, planned);
    let results = crate::lab::pool::run_all(
        planned,
        workers,
        stop,
        |k| batch.job(k),
        |job| run_job::<B::Row>(job, bin_dir, stop),
        |k, job, (row, note)| batch.finished(k, job, row, note.as_deref()),
    )?;
    batch.all_finished();
    let rows: Vec<B::Row> = results.into_iter().flatten().map(|(row, _)| row).collect();
    let wall_seconds = started.elapsed().as_secs_f64();
    batch.write_tables(dir, &rows)?;
    let count = |f: fn(Reason) -> bool| rows.iter().filter(|r| f(r.reason())).count();
    let totals = Totals {
        planned,
        recorded: rows.len(),
        completed: count(|r| r == Reason::Completed),
        failed: count(|r| !matches!(r, Reason::Completed | Reason::Interrupted)),
        interrupted: stop.load(Ordering::Relaxed),
        workers,
        wall_seconds,
    };
    write_json(&dir.join(B::JSON), &batch.json(&totals))?;
    let mut plot_note = String::new();
    if !no_plots && totals.completed > 0 {
        let files = batch.draw(dir, &rows).context("drawing the plots")?;
        plot_note = format!(
            "; {} plot files in {}",
            files.len(),
            dir.join(BatchDir::PLOTS).display()
        );
    }
    Ok(Ran {
        rows,
        totals,
        plot_note,
    })
}

/// Runs at a time: `jobs`, but no more than there are runs, and at least one.
pub fn workers(jobs: usize, runs: usize) -> usize {
    jobs.min(runs).max(1)
}

/// Writes `fields` as a JSON object, one field a line, in their order.
fn write_json(path: &Path, fields: &[(&str, String)]) -> Result<()> {
    let lines: Vec<String> = fields
        .iter()
        .map(|(k, v)| format!("  \"{k}\": {v}"))
        .collect();
    let text = format!("{{\n{}\n}}\n", lines.join(",\n"));
    let name = path.file_name().unwrap_or_default().to_string_lossy();
    std::fs::write(path, text).with_context(|| format!("writing {name}"))
}
