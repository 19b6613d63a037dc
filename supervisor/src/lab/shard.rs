//! A sweep split over machines: `supervisor sweep … --shard I/N` runs part `I` of `N`
//! of the grid, and `supervisor sweep merge DIR…` joins the parts into the folder the
//! unsharded sweep would have written.
//!
//! Part `I` takes the runs whose grid index `i` has `i mod N = I − 1`: dealt out like
//! cards, so every part gets a share of every swarm size and the parts take about the
//! same time. A part writes what a sweep writes for its runs, and its `sweep.json` names
//! the part (`"shard"`) and the whole grid (`"grid"`: the base scenario and the axes).
//! The merge checks that the parts are the `N` parts of one grid, each complete, then
//! deals the rows back into grid order, so `sweep.csv` has the unsharded sweep's rows in
//! its order (only `wall_seconds`, a measurement, differs) and `means.csv` is the
//! unsharded one byte for byte. The run folders are linked (or copied) into the merged
//! folder's `runs/`.

use super::sweep_csv::{read_sweep_csv, write_means_csv, write_sweep_csv, Row};
use super::BatchDir;
use crate::observe::output::Reason;
use crate::observe::run_dir::RunDir;
use crate::usage::UsageError;
use anyhow::{Context, Result};
use clap::Args;
use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use std::str::FromStr;

/// `--shard I/N`: part `index` (1-based) of `count`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    /// Which part, `1..=count`.
    pub index: usize,
    /// How many parts.
    pub count: usize,
}

impl FromStr for Shard {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || format!("{s:?} is not I/N with 1 ≤ I ≤ N (e.g. 2/8)");
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let index: usize = i.trim().parse().map_err(|_| bad())?;
        let count: usize = n.trim().parse().map_err(|_| bad())?;
        if index == 0 || index > count {
            return Err(bad());
        }
        Ok(Self { index, count })
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

impl Shard {
    /// The whole grid as one part.
    pub const WHOLE: Shard = Shard { index: 1, count: 1 };

    /// How many of a grid of `runs` runs this part takes.
    pub fn len(&self, runs: usize) -> usize {
        runs.saturating_sub(self.index - 1).div_ceil(self.count)
    }

    /// The grid index of this part's `k`-th run.
    pub fn grid_index(&self, k: usize) -> usize {
        k * self.count + self.index - 1
    }
}

/// `supervisor sweep merge` arguments.
#[derive(Args, Debug)]
pub struct MergeArgs {
    /// The parts' folders (written by `sweep --shard I/N`), in any order.
    #[arg(required = true, value_name = "DIR")]
    pub parts: Vec<PathBuf>,
    /// The merged folder; must not exist or be empty [default: runs/sweep-merge-<date>-<hex>].
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Do not draw the plots (`supervisor plot DIR` draws them later).
    #[arg(long)]
    pub no_plots: bool,
}

/// One part as read from its folder.
struct Part {
    dir: PathBuf,
    shard: Shard,
    runs_in_grid: usize,
    grid: Value,
    meta: Value,
    rows: Vec<Row>,
}

fn read_part(dir: &Path) -> Result<Part, UsageError> {
    let json_path = dir.join(BatchDir::SWEEP_JSON);
    let text = std::fs::read_to_string(&json_path).map_err(|e| {
        UsageError::new(format!(
            "{}: not a sweep part ({}: {e})",
            dir.display(),
            json_path.display()
        ))
    })?;
    let meta: Value = serde_json::from_str(&text)
        .map_err(|e| UsageError::new(format!("{}: {e}", json_path.display())))?;
    let field = |name: &str| {
        meta.get(name).ok_or_else(|| {
            UsageError::new(format!(
                "{}: no \"{name}\"; is {} a part written by `sweep --shard I/N`?",
                json_path.display(),
                dir.display()
            ))
        })
    };
    let shard: Shard = field("shard")?
        .as_str()
        .unwrap_or_default()
        .parse()
        .map_err(|e| UsageError::new(format!("{}: \"shard\": {e}", json_path.display())))?;
    let count = |name: &str| -> Result<usize, UsageError> {
        field(name)?.as_u64().map(|v| v as usize).ok_or_else(|| {
            UsageError::new(format!(
                "{}: \"{name}\" is not a count",
                json_path.display()
            ))
        })
    };
    let (runs_in_grid, planned, recorded, completed) = (
        count("runs_in_grid")?,
        count("runs_planned")?,
        count("runs_recorded")?,
        count("runs_completed")?,
    );
    let grid = field("grid")?.clone();
    if planned != shard.len(runs_in_grid) {
        return Err(UsageError::new(format!(
            "{}: part {shard} of a {runs_in_grid}-run grid plans {planned} runs, not {}",
            json_path.display(),
            shard.len(runs_in_grid)
        )));
    }
    if meta.get("interrupted") == Some(&Value::Bool(true)) || recorded != planned {
        return Err(UsageError::new(format!(
            "{}: part {shard} is incomplete ({recorded} of {planned} runs recorded); run it again",
            dir.display()
        )));
    }
    let rows = read_sweep_csv(&dir.join(BatchDir::SWEEP_CSV), true)
        .map_err(|e| UsageError::new(format!("{e:#}")))?;
    if rows.len() != planned
        || rows
            .iter()
            .filter(|r| r.reason == Reason::Completed)
            .count()
            != completed
    {
        return Err(UsageError::new(format!(
            "{}: sweep.csv has {} rows, sweep.json says {planned} ({completed} completed)",
            dir.display(),
            rows.len()
        )));
    }
    Ok(Part {
        dir: dir.to_path_buf(),
        shard,
        runs_in_grid,
        grid,
        meta,
        rows,
    })
}

/// The parts sorted by index, checked to be all `N` parts of one grid.
fn check_parts(mut parts: Vec<Part>) -> Result<Vec<Part>, UsageError> {
    parts.sort_by_key(|p| p.shard.index);
    let first = &parts[0];
    let n = first.shard.count;
    for p in &parts[1..] {
        if p.grid != first.grid || p.runs_in_grid != first.runs_in_grid {
            return Err(UsageError::new(format!(
                "{} and {} are parts of different sweeps (their grids differ)",
                first.dir.display(),
                p.dir.display()
            )));
        }
        if p.shard.count != n {
            return Err(UsageError::new(format!(
                "{} is part {} but {} is part {}: not one split",
                first.dir.display(),
                first.shard,
                p.dir.display(),
                p.shard
            )));
        }
    }
    for w in parts.windows(2) {
        if w[0].shard == w[1].shard {
            return Err(UsageError::new(format!(
                "{} and {} are both part {}",
                w[0].dir.display(),
                w[1].dir.display(),
                w[0].shard
            )));
        }
    }
    let missing: Vec<String> = (1..=n)
        .filter(|i| !parts.iter().any(|p| p.shard.index == *i))
        .map(|i| format!("{i}/{n}"))
        .collect();
    if !missing.is_empty() {
        let (what, verb) = if missing.len() == 1 {
            ("part", "is")
        } else {
            ("parts", "are")
        };
        return Err(UsageError::new(format!(
            "{what} {} {verb} missing: merge takes all {n} parts",
            missing.join(", ")
        )));
    }
    Ok(parts)
}

/// Hard-links (or, across file systems, copies) the tree `from` to `to`.
fn link_tree(from: &Path, to: &Path) -> Result<()> {
    std::fs::create_dir_all(to).with_context(|| format!("creating {}", to.display()))?;
    for entry in std::fs::read_dir(from).with_context(|| format!("reading {}", from.display()))? {
        let entry = entry?;
        let (src, dst) = (entry.path(), to.join(entry.file_name()));
        if entry.file_type()?.is_dir() {
            link_tree(&src, &dst)?;
        } else if std::fs::hard_link(&src, &dst).is_err() {
            std::fs::copy(&src, &dst)
                .with_context(|| format!("copying {} to {}", src.display(), dst.display()))?;
        }
    }
    Ok(())
}

/// Checks that every row's run folder is in its part: `runs/<name>`, a real folder (not a
/// link) holding a regular `metrics.csv` (what the merged plots read).
fn check_run_folders(p: &Part) -> Result<(), UsageError> {
    let runs = crate::observe::files::Folder::open(&p.dir.join(BatchDir::RUNS));
    for (i, row) in p.rows.iter().enumerate() {
        let at = || {
            format!(
                "{} row {}",
                p.dir.join(BatchDir::SWEEP_CSV).display(),
                i + 2
            )
        };
        let name = row
            .dir
            .strip_prefix(BatchDir::RUNS)
            .and_then(|n| n.strip_prefix('/'))
            .filter(|n| crate::observe::files::plain_name(n))
            .ok_or_else(|| {
                UsageError::new(format!("{}: dir {:?} is not runs/<name>", at(), row.dir))
            })?;
        let folder = runs
            .as_ref()
            .map_err(|e| {
                UsageError::new(format!(
                    "{}: {}: {e}",
                    at(),
                    p.dir.join(BatchDir::RUNS).display()
                ))
            })?
            .folder(name)
            .map_err(|e| {
                UsageError::new(format!(
                    "{}: its run folder {} {e}",
                    at(),
                    p.dir.join(&row.dir).display()
                ))
            })?;
        folder.file(RunDir::METRICS).map_err(|e| {
            UsageError::new(format!(
                "{}: {} {e}",
                at(),
                RunDir::new(p.dir.join(&row.dir)).metrics().display()
            ))
        })?;
    }
    Ok(())
}

/// `supervisor sweep merge`: exit 0 when every run of the grid completed, 1 otherwise.
/// Every part is checked whole (its `sweep.json`, `sweep.csv` and each run folder)
/// before anything is written, and the merged folder is written under a hidden name and
/// renamed into place at the end, so a merge that fails leaves nothing.
pub fn merge(args: &MergeArgs) -> Result<u8> {
    let parts = args
        .parts
        .iter()
        .map(|d| read_part(d))
        .collect::<Result<Vec<_>, _>>()?;
    let parts = check_parts(parts)?;
    for p in &parts {
        check_run_folders(p)?;
    }
    let n = parts[0].runs_in_grid;
    let rows: Vec<Row> = (0..n)
        .map(|i| {
            let part = &parts[i % parts.len()];
            part.rows[i / parts.len()].clone()
        })
        .collect();
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| super::batch::plan::fresh_folder("sweep-merge"));
    let staged = crate::observe::output::Staged::create(&out, "--out")?;
    let dir = staged.path();
    for p in &parts {
        let runs = p.dir.join(BatchDir::RUNS);
        if runs.is_dir() {
            link_tree(&runs, &dir.join(BatchDir::RUNS))?;
        }
    }
    write_sweep_csv(dir, &rows)?;
    write_means_csv(dir, &rows)?;
    let completed = rows
        .iter()
        .filter(|r| r.reason == Reason::Completed)
        .count();
    let wall = parts
        .iter()
        .filter_map(|p| p.meta.get("wall_seconds").and_then(Value::as_f64))
        .fold(0.0, f64::max);
    let meta = json!({
        "command": std::env::args().collect::<Vec<_>>(),
        "merged_from": parts.iter().map(|p| p.dir.display().to_string()).collect::<Vec<_>>(),
        "runs_planned": n,
        "runs_recorded": rows.len(),
        "runs_completed": completed,
        "interrupted": false,
        "fixed_layouts": parts[0].meta.get("fixed_layouts").cloned().unwrap_or(Value::Null),
        "wall_seconds_longest_part": wall,
        "grid": parts[0].grid.clone(),
    });
    std::fs::write(
        dir.join(BatchDir::SWEEP_JSON),
        serde_json::to_string_pretty(&meta)? + "\n",
    )
    .context("writing sweep.json")?;
    let mut plot_note = String::new();
    if !args.no_plots && completed > 0 {
        let files = crate::lab::plot::draw_rows(dir, &rows)?;
        plot_note = format!("; {} plot files", files.len());
    }
    let dir = staged.commit()?;
    say!(
        "{} parts merged: {} ({completed} completed); results in {}{plot_note}",
        parts.len(),
        super::count(n, "run", "runs"),
        dir.display()
    );
    Ok(if completed == n { 0 } else { 1 })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parts_deal_the_grid_out_once_each() {
        for runs in [0usize, 1, 5, 12, 13] {
            for count in 1..=6 {
                let mut seen = vec![0; runs];
                for index in 1..=count {
                    let s = Shard { index, count };
                    for k in 0..s.len(runs) {
                        seen[s.grid_index(k)] += 1;
                    }
                }
                assert!(seen.iter().all(|&c| c == 1), "{runs} runs in {count} parts");
            }
        }
    }

    #[test]
    fn a_shard_is_i_of_n_with_i_from_1_to_n() {
        assert_eq!("2/8".parse(), Ok(Shard { index: 2, count: 8 }));
        for bad in ["0/3", "4/3", "1/0", "3", "a/b", "-1/3", ""] {
            assert!(bad.parse::<Shard>().is_err(), "{bad}");
        }
    }
}
