//! **lab** — many runs at once: parameter [`sweep`]s (the thesis's chapter-6 protocol),
//! timing [`study`]s, the one [`batch`] pipeline both are (jobs run on the worker
//! [`pool`], rows, tables, JSON, plots), the figures drawn from them ([`plot`]), and
//! [`verify`] (a recording's scenario rerun and compared tick by tick). The tables they write are one row type each
//! ([`sweep_csv`], [`study_csv`]), read and written by header name through [`crate::observe::table`];
//! the recovery figures over a set of faults are [`recovery_stats`].
//!
//! May use: `run`, `observe`, `scenario`, `usage`.

pub mod batch;
pub mod lists;
pub mod plot;
pub mod pool;
pub mod recovery_stats;
pub mod shard;
pub mod study;
pub mod study_csv;
pub mod study_parameter;
pub mod study_plot;
pub mod study_values;
pub mod sweep;
pub mod sweep_csv;

pub mod verify;

use anyhow::{Context, Result};

/// The names of a batch folder's own files (a sweep's or a study's); each run's folder
/// under [`BatchDir::RUNS`] is a [`crate::observe::run_dir::RunDir`].
pub struct BatchDir;

impl BatchDir {
    /// One row per run of a sweep ([`sweep_csv::Row`]).
    pub const SWEEP_CSV: &'static str = "sweep.csv";
    /// One row per parameter set of a sweep ([`sweep_csv::Means`]).
    pub const MEANS_CSV: &'static str = "means.csv";
    /// A sweep's command, grid and counts.
    pub const SWEEP_JSON: &'static str = "sweep.json";
    /// One row per run of a study ([`study_csv::Record`]).
    pub const STUDY_CSV: &'static str = "study.csv";
    /// One row per value of a study ([`study_values::ValueRecord`]).
    pub const VALUES_CSV: &'static str = "values.csv";
    /// The same as a Markdown table.
    pub const VALUES_MD: &'static str = "values.md";
    /// A study's command and counts.
    pub const STUDY_JSON: &'static str = "study.json";
    /// The figures.
    pub const PLOTS: &'static str = "plots";
    /// The runs' own folders.
    pub const RUNS: &'static str = "runs";
}

/// The most runs one sweep or one study may plan. A larger grid is refused before
/// anything is written (exit 2, naming the flags whose product passes it): each run
/// leaves a folder and a row held in memory until the end, and 100,000 runs like the
/// default sweep's (1000 steps, inproc) already take well over an hour on two cores.
pub const MAX_RUNS: u64 = 100_000;
use std::fs::File;
use std::path::Path;

/// The help of a batch flag that sets scenario setting `key`: `what`, and the default the
/// settings table gives it (a `--config` file's value wins).
pub(crate) fn with_default(what: &str, key: &str) -> String {
    let default = shared::scenario::settings::setting(key).map_or("?", |s| s.default.as_str());
    format!("{what} [default: {default}, or the config's]")
}

/// `n` and the noun, singular for one: `1 run`, `3 runs`.
pub(crate) fn count(n: usize, one: &str, many: &str) -> String {
    format!("{n} {}", if n == 1 { one } else { many })
}

/// A whole-number flag of a sweep or study (all unsigned): a negative or too large value
/// is refused with what is allowed (clap then names the flag and exits 2), instead of
/// clap reading `-3` as an unknown flag.
pub(crate) fn whole<T: TryFrom<i128>>(s: &str) -> Result<T, String> {
    let v: i128 = s
        .trim()
        .parse()
        .map_err(|_| format!("{s:?} is not a whole number"))?;
    if v < 0 {
        return Err(format!("{v} is out of range: a whole number >= 0"));
    }
    T::try_from(v).map_err(|_| format!("{v} is out of range: too large"))
}

/// A CSV file with the positions of the named columns; a missing column is an error
/// naming the file and the column.
fn open_csv<const N: usize>(
    path: &Path,
    names: [&str; N],
) -> Result<(csv::Reader<File>, [usize; N])> {
    let mut r =
        csv::Reader::from_path(path).with_context(|| format!("reading {}", path.display()))?;
    let h = r.headers()?;
    let mut cols = [0; N];
    for (c, name) in cols.iter_mut().zip(names) {
        *c = h
            .iter()
            .position(|h| h == name)
            .with_context(|| format!("{}: no column {name}", path.display()))?;
    }
    Ok((r, cols))
}
