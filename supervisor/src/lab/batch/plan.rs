//! What planning a sweep or a study shares: the base scenario from `--config`, the
//! counts a flag may not set to 0, the limit on runs, the check of a job's scenario and
//! the results folder.

use super::job::Job;
use crate::lab::{BatchDir, MAX_RUNS};
use crate::usage::UsageError;
use shared::scenario::{Scenario, ScenarioError};
use std::collections::HashSet;
use std::path::{Path, PathBuf};

/// The base scenario of `--config FILE` (the defaults without one) and the top-level keys
/// the file sets, so that a batch's own defaults yield to them.
pub fn base_scenario(config: Option<&Path>) -> Result<(Scenario, HashSet<String>), UsageError> {
    let Some(p) = config else {
        return Ok((Scenario::default(), HashSet::new()));
    };
    let bad = |e: &dyn std::fmt::Display| UsageError(format!("--config {}: {e}", p.display()));
    let text = std::fs::read_to_string(p).map_err(|e| bad(&e))?;
    let s = Scenario::from_toml(&text).map_err(|e| bad(&e))?;
    let keys = toml::from_str::<toml::Table>(&text)
        .map(|t| t.keys().cloned().collect())
        .unwrap_or_default();
    Ok((s, keys))
}

/// `value` of `flag`, refused when it is 0.
pub fn at_least_one<T: Default + PartialEq>(flag: &str, value: T) -> Result<T, UsageError> {
    if value == T::default() {
        return Err(UsageError(format!("{flag}: must be at least 1")));
    }
    Ok(value)
}

/// The error for a batch past [`MAX_RUNS`]: its size as the product of its `factors`
/// (count, what and which flag), naming the flags that multiply past it.
pub fn too_many_runs(what: &str, runs: u128, factors: &[(u128, &str)]) -> UsageError {
    let product = factors
        .iter()
        .map(|(n, name)| format!("{n} {name}"))
        .collect::<Vec<_>>()
        .join(" × ");
    let largest = factors
        .iter()
        .max_by_key(|(n, _)| *n)
        .map_or("", |(_, name)| name);
    UsageError(format!(
        "the {what} would be {runs} runs ({product}), more than the {MAX_RUNS} runs one {what} may plan; lower {}",
        largest
            .split_once('(')
            .map_or(largest, |(_, f)| f.trim_end_matches(')'))
    ))
}

/// Refuses `job` of a `what` ("sweep", "study") when its scenario is not one a batch runs:
/// a Python controller, or a scenario that does not validate (naming the `flag` that set
/// the field at fault).
pub fn check<L>(
    what: &str,
    job: &Job<L>,
    flag: impl Fn(&ScenarioError) -> String,
) -> Result<(), UsageError> {
    if job.scenario.has_python() {
        return Err(UsageError(format!(
            "{}: a {what} takes built-in algorithms; run a Python controller with `supervisor run`",
            job.name
        )));
    }
    job.scenario
        .validate()
        .map_err(|e| UsageError(format!("{}: {e} [flag {}]", job.name, flag(&e))))
}

/// A fresh results folder under `runs/` whose name starts with `prefix`.
pub fn fresh_folder(prefix: &str) -> PathBuf {
    PathBuf::from(BatchDir::RUNS).join(format!(
        "{prefix}-{}-{:04x}",
        crate::observe::output::local_stamp(),
        rand::random::<u16>()
    ))
}

/// The folder `out` of a batch of `base` runs, made ready (empty, writable).
pub fn prepare(base: &Scenario, out: &Path) -> Result<PathBuf, UsageError> {
    let mut marker = base.clone();
    marker.out = Some(out.to_path_buf());
    crate::observe::output::prepare_out(&marker)
}
