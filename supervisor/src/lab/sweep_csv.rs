//! The tables of a sweep folder: `sweep.csv` ([`Row`], one per run started) and
//! `means.csv` ([`Means`], one per parameter set over its completed runs). Each is one
//! struct; its header is the struct's fields ([`crate::observe::table`]).

use super::BatchDir;
use crate::observe::output::Reason;
use crate::observe::table::{self, display, display_opt, fixed, fixed_opt, Progress};
use anyhow::Result;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashSet};
use std::path::Path;

/// One row of `sweep.csv`: one run that was started. The header is these fields in order.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Row {
    /// Algorithm name.
    pub algorithm: String,
    /// Swarm size.
    pub robots: u32,
    /// α of the scenario.
    pub alpha: u32,
    /// β of the scenario.
    pub beta: u32,
    /// Placement index.
    pub placement: u32,
    /// Repetition index.
    pub repetition: u32,
    /// Run seed.
    pub seed: u64,
    /// Seed of the layout.
    pub layout_seed: u64,
    /// Steps asked for.
    pub steps: u64,
    /// Noise model.
    pub noise: String,
    /// `on` or `off`.
    pub collision_avoidance: String,
    /// Transport name.
    pub transport: String,
    /// How the run ended.
    pub reason: Reason,
    /// Rows of the run's `metrics.csv`.
    pub ticks_recorded: u64,
    /// Last recorded tick.
    pub final_tick: u64,
    /// Live robots at the last tick.
    pub final_alive: u32,
    /// Sub-swarms at the last tick.
    pub final_subswarms: u32,
    /// Connected robots at the last tick.
    pub final_connected: u32,
    /// Centroid displacement at the last tick.
    #[serde(serialize_with = "display::serialize")]
    pub final_distance: f64,
    /// Most sub-swarms at any tick.
    pub max_subswarms: u32,
    /// Fewest connected robots at any tick.
    pub min_connected: u32,
    /// See [`time_to_stabilise`]; empty when nothing was recorded.
    pub time_to_stabilise: Option<u64>,
    /// See [`time_to_settle`]; empty when nothing was recorded.
    #[serde(default)]
    pub time_to_settle: Option<u64>,
    /// See [`mean_speed`].
    #[serde(serialize_with = "display::serialize")]
    pub mean_speed: f64,
    /// Deadline misses over the run.
    pub deadline_misses: u64,
    /// Wall time of the run, s.
    #[serde(serialize_with = "fixed::<3, _>")]
    pub wall_seconds: f64,
    /// The run's folder, relative to the sweep folder.
    pub dir: String,
    /// The improved algorithm's variant (`thesis` or `robust`).
    #[serde(default)]
    pub variant: String,
    /// Near contacts summed over the recorded ticks (pair-ticks; see `metrics.csv`).
    #[serde(default)]
    pub near_contacts: u64,
    /// The smallest distance between two live robots at any recorded tick; `None` when
    /// no two were ever within `r`.
    #[serde(default, serialize_with = "display_opt::serialize")]
    pub min_distance: Option<f64>,
    /// Faults of the run (`summary.json`'s `recovery` entries).
    #[serde(default)]
    pub faults: u32,
    /// The longest self-heal time over them; `None` when there was none or one never
    /// healed.
    #[serde(default)]
    pub heal_ticks_max: Option<u64>,
    /// The fewest connected robots while the swarm healed from any of them (the least of
    /// their `min_connected`); `None` when there was none.
    #[serde(default)]
    pub fault_min_connected: Option<u32>,
    /// The most robots one of them lost for good (`lost`); `None` when there was none.
    #[serde(default)]
    pub fault_lost_max: Option<u32>,
}

impl Row {
    /// Fills in the figures of a run's `metrics.csv` ticks `m` (in tick order, at least
    /// one): the last tick's, the extremes and the times to stabilise and settle.
    pub fn measure(&mut self, m: &[Progress]) {
        let Some(&last) = m.last() else { return };
        self.final_tick = last.tick;
        self.final_connected = last.connected;
        self.final_subswarms = last.subswarms;
        self.final_distance = last.distance;
        self.max_subswarms = m.iter().map(|r| r.subswarms).max().unwrap_or(0);
        self.min_connected = m.iter().map(|r| r.connected).min().unwrap_or(0);
        let cs: Vec<(u64, u32, u32)> = m
            .iter()
            .map(|r| (r.tick, r.connected, r.subswarms))
            .collect();
        self.time_to_stabilise = time_to_stabilise(&cs);
        self.time_to_settle = time_to_settle(&cs);
        self.mean_speed = mean_speed(last.distance, last.tick);
    }

    /// The columns sweeps written before them lack (e.g. `results/ch6-iceoryx2`): a
    /// redraw reads such a `sweep.csv` with their defaults.
    pub const LATER: [&'static str; 8] = [
        "time_to_settle",
        "variant",
        "near_contacts",
        "min_distance",
        "faults",
        "heal_ticks_max",
        "fault_min_connected",
        "fault_lost_max",
    ];
}

/// The first tick from which on `connected` and `subswarms` keep their final values up to
/// the end; `rows` are `(tick, connected, subswarms)` in tick order. `None` for no rows.
pub fn time_to_stabilise(rows: &[(u64, u32, u32)]) -> Option<u64> {
    settled_within(rows, 0)
}

/// Like [`time_to_stabilise`], but `connected` may differ from its final value by one.
pub fn time_to_settle(rows: &[(u64, u32, u32)]) -> Option<u64> {
    settled_within(rows, 1)
}

fn settled_within(rows: &[(u64, u32, u32)], tolerance: u32) -> Option<u64> {
    let &(_, c, s) = rows.last()?;
    let first_stable = rows
        .iter()
        .rposition(|&(_, ci, si)| ci.abs_diff(c) > tolerance || si != s)
        .map_or(0, |i| i + 1);
    Some(rows[first_stable].0)
}

/// Final distance over the final tick (distance units per tick); 0 at tick 0.
pub fn mean_speed(final_distance: f64, final_tick: u64) -> f64 {
    if final_tick == 0 {
        0.0
    } else {
        final_distance / final_tick as f64
    }
}

/// The header of `sweep.csv`.
pub fn columns() -> &'static [&'static str] {
    table::columns::<Row>()
}

/// Writes `rows` as `sweep.csv` into `dir` (atomically: write, then rename).
pub fn write_sweep_csv(dir: &Path, rows: &[Row]) -> Result<()> {
    table::write(dir, BatchDir::SWEEP_CSV, rows)
}

/// The rows of the `sweep.csv` at `path`. With `all_columns` every column must be there
/// (a part to merge is written by this build); without, [`Row::LATER`] may be missing.
pub fn read_sweep_csv(path: &Path, all_columns: bool) -> Result<Vec<Row>> {
    table::read(path, if all_columns { &[] } else { &Row::LATER })
}

/// One row of `means.csv`: one parameter set, over its completed runs.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Means {
    /// Algorithm name.
    pub algorithm: String,
    /// Swarm size.
    pub robots: u32,
    /// α.
    pub alpha: u32,
    /// β.
    pub beta: u32,
    /// Noise model.
    pub noise: String,
    /// `on` or `off`.
    pub collision_avoidance: String,
    /// Steps asked for.
    pub steps: u64,
    /// Completed runs of the set.
    pub runs: usize,
    /// Final sub-swarms: mean, min, max.
    #[serde(serialize_with = "fixed::<3, _>")]
    pub final_subswarms_mean: f64,
    #[serde(serialize_with = "fixed::<3, _>")]
    /// Its minimum.
    pub final_subswarms_min: f64,
    #[serde(serialize_with = "fixed::<3, _>")]
    /// Its maximum.
    pub final_subswarms_max: f64,
    /// Final connected robots: mean, min, max.
    #[serde(serialize_with = "fixed::<3, _>")]
    pub final_connected_mean: f64,
    #[serde(serialize_with = "fixed::<3, _>")]
    /// Its minimum.
    pub final_connected_min: f64,
    #[serde(serialize_with = "fixed::<3, _>")]
    /// Its maximum.
    pub final_connected_max: f64,
    /// Time to stabilise (the final tick when it never did): mean, min, max.
    #[serde(serialize_with = "fixed::<3, _>")]
    pub time_to_stabilise_mean: f64,
    #[serde(serialize_with = "fixed::<3, _>")]
    /// Its minimum.
    pub time_to_stabilise_min: f64,
    #[serde(serialize_with = "fixed::<3, _>")]
    /// Its maximum.
    pub time_to_stabilise_max: f64,
    /// Time to settle (the final tick when it never did): mean, min, max.
    #[serde(serialize_with = "fixed::<3, _>")]
    pub time_to_settle_mean: f64,
    #[serde(serialize_with = "fixed::<3, _>")]
    /// Its minimum.
    pub time_to_settle_min: f64,
    #[serde(serialize_with = "fixed::<3, _>")]
    /// Its maximum.
    pub time_to_settle_max: f64,
    /// Mean final distance.
    #[serde(serialize_with = "fixed::<3, _>")]
    pub final_distance_mean: f64,
    /// Mean of the runs' mean speeds.
    #[serde(serialize_with = "fixed::<5, _>")]
    pub mean_speed_mean: f64,
    /// Most sub-swarms at any tick of any run.
    #[serde(serialize_with = "fixed::<3, _>")]
    pub max_subswarms_max: f64,
    /// The improved algorithm's variant.
    pub variant: String,
    /// Near contacts per robot and recorded tick, mean over the runs (pair-ticks).
    #[serde(serialize_with = "fixed::<6, _>")]
    pub near_contacts_per_robot_tick_mean: f64,
    /// The smallest distance between two live robots in any run; `None` when none came
    /// within `r`.
    #[serde(serialize_with = "fixed_opt::<4, _>")]
    pub min_distance_min: Option<f64>,
}

/// Mean, minimum and maximum of `f` over `g`.
fn stats(g: &[&Row], f: impl Fn(&Row) -> f64) -> (f64, f64, f64) {
    let v: Vec<f64> = g.iter().map(|r| f(r)).collect();
    let mean = v.iter().sum::<f64>() / v.len() as f64;
    let min = v.iter().cloned().fold(f64::INFINITY, f64::min);
    let max = v.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    (mean, min, max)
}

/// Per parameter set (in the order `rows` first lists it), the completed runs' figures.
pub fn means(rows: &[Row]) -> Vec<Means> {
    type Key = (String, u32, u32, u32, String, String, u64, String);
    let mut groups: BTreeMap<Key, Vec<&Row>> = BTreeMap::new();
    let mut order: Vec<Key> = Vec::new();
    let mut seen = HashSet::new();
    for r in rows.iter().filter(|r| r.reason == Reason::Completed) {
        let k = (
            r.algorithm.clone(),
            r.robots,
            r.alpha,
            r.beta,
            r.noise.clone(),
            r.collision_avoidance.clone(),
            r.steps,
            r.variant.clone(),
        );
        if seen.insert(k.clone()) {
            order.push(k.clone());
        }
        groups.entry(k).or_default().push(r);
    }
    order
        .into_iter()
        .map(|k| {
            let g = &groups[&k];
            let sub = stats(g, |r| f64::from(r.final_subswarms));
            let con = stats(g, |r| f64::from(r.final_connected));
            let tts = stats(g, |r| r.time_to_stabilise.unwrap_or(r.final_tick) as f64);
            let settle = stats(g, |r| r.time_to_settle.unwrap_or(r.final_tick) as f64);
            // Pair-ticks per robot-tick: near contacts over robots × recorded ticks.
            let near = stats(g, |r| {
                r.near_contacts as f64 / (f64::from(r.robots) * r.ticks_recorded.max(1) as f64)
            });
            Means {
                runs: g.len(),
                final_subswarms_mean: sub.0,
                final_subswarms_min: sub.1,
                final_subswarms_max: sub.2,
                final_connected_mean: con.0,
                final_connected_min: con.1,
                final_connected_max: con.2,
                time_to_stabilise_mean: tts.0,
                time_to_stabilise_min: tts.1,
                time_to_stabilise_max: tts.2,
                time_to_settle_mean: settle.0,
                time_to_settle_min: settle.1,
                time_to_settle_max: settle.2,
                final_distance_mean: stats(g, |r| r.final_distance).0,
                mean_speed_mean: stats(g, |r| r.mean_speed).0,
                max_subswarms_max: stats(g, |r| f64::from(r.max_subswarms)).2,
                near_contacts_per_robot_tick_mean: near.0,
                min_distance_min: g
                    .iter()
                    .filter_map(|r| r.min_distance)
                    .fold(None::<f64>, |m, d| Some(m.map_or(d, |m| m.min(d)))),
                algorithm: k.0,
                robots: k.1,
                alpha: k.2,
                beta: k.3,
                noise: k.4,
                collision_avoidance: k.5,
                steps: k.6,
                variant: k.7,
            }
        })
        .collect()
}

/// Writes `means.csv` into `dir`: per parameter set, the completed runs' mean, min and max.
pub fn write_means_csv(dir: &Path, rows: &[Row]) -> Result<()> {
    table::write(dir, BatchDir::MEANS_CSV, &means(rows))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stabilisation_is_the_first_tick_after_the_last_change() {
        let rows = |v: &[(u32, u32)]| -> Vec<(u64, u32, u32)> {
            v.iter()
                .enumerate()
                .map(|(t, &(c, s))| (t as u64, c, s))
                .collect()
        };
        assert_eq!(time_to_stabilise(&[]), None);
        // Never changes: stable from the start.
        assert_eq!(time_to_stabilise(&rows(&[(8, 1); 5])), Some(0));
        // Connected settles at tick 3.
        assert_eq!(
            time_to_stabilise(&rows(&[(5, 1), (6, 1), (5, 1), (7, 1), (7, 1)])),
            Some(3)
        );
        // A sub-swarm change alone counts too, and an earlier visit of the final value
        // does not.
        assert_eq!(
            time_to_stabilise(&rows(&[(7, 1), (7, 2), (7, 1), (7, 1)])),
            Some(2)
        );
        // Still changing at the last tick: the last tick.
        assert_eq!(time_to_stabilise(&rows(&[(1, 1), (2, 1), (3, 1)])), Some(2));
        // With ±1 on connected, a one-robot flicker is settled; a sub-swarm change is not.
        let flicker = rows(&[(3, 2), (5, 1), (6, 1), (5, 1), (6, 1), (6, 1)]);
        assert_eq!(time_to_stabilise(&flicker), Some(4));
        assert_eq!(time_to_settle(&flicker), Some(1));
        assert_eq!(time_to_settle(&rows(&[(6, 1), (6, 2), (6, 1)])), Some(2));
        assert_eq!(time_to_settle(&rows(&[(4, 1), (6, 1), (6, 1)])), Some(1));
        assert_eq!(time_to_settle(&[]), None);
        // Ticks are read from the rows, not their positions.
        assert_eq!(
            time_to_stabilise(&[(10, 1, 1), (20, 2, 1), (30, 2, 1)]),
            Some(20)
        );
    }

    #[test]
    fn mean_speed_is_final_distance_per_tick() {
        assert_eq!(mean_speed(30.0, 500), 0.06);
        assert_eq!(mean_speed(5.0, 0), 0.0);
        assert_eq!(mean_speed(0.0, 100), 0.0);
    }

    /// The committed `results/*/sweep.csv` (written by earlier builds, some without the
    /// later columns) and their `means.csv`.
    fn committed() -> Vec<std::path::PathBuf> {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../results");
        let mut found = Vec::new();
        let mut stack = vec![root];
        while let Some(d) = stack.pop() {
            for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
                let p = e.path();
                if p.is_dir() {
                    stack.push(p);
                } else if p.file_name().is_some_and(|n| n == "sweep.csv") {
                    found.push(p);
                }
            }
        }
        found
    }

    /// Each column of `a` that `b` also has, value for value.
    fn same_columns(a: &Path, b: &Path) {
        let read = |p: &Path| {
            let mut r = csv::Reader::from_path(p).unwrap();
            let h = r.headers().unwrap().clone();
            let rows: Vec<csv::StringRecord> = r.records().map(Result::unwrap).collect();
            (h, rows)
        };
        let ((ha, ra), (hb, rb)) = (read(a), read(b));
        assert_eq!(ra.len(), rb.len(), "{}", a.display());
        for (i, name) in ha.iter().enumerate() {
            let j = hb.iter().position(|h| h == name).unwrap();
            for (x, y) in ra.iter().zip(&rb) {
                assert_eq!(x.get(i), y.get(j), "{} column {name}", a.display());
            }
        }
    }

    #[test]
    fn a_row_whose_reason_is_not_a_known_word_is_refused_with_its_line_and_word() {
        let tmp = std::env::temp_dir().join(format!("sweep-reason-{}", std::process::id()));
        std::fs::create_dir_all(&tmp).unwrap();
        let rows = [
            Row {
                reason: Reason::Completed,
                ..Row::default()
            },
            Row {
                reason: Reason::MediumDied,
                ..Row::default()
            },
        ];
        write_sweep_csv(&tmp, &rows).unwrap();
        let path = tmp.join("sweep.csv");
        assert_eq!(read_sweep_csv(&path, true).unwrap(), rows);
        let text = std::fs::read_to_string(&path).unwrap();
        std::fs::write(&path, text.replace(",medium-died,", ",medium-dead,")).unwrap();
        let e = format!("{:#}", read_sweep_csv(&path, true).unwrap_err());
        assert!(
            e.contains("row 3: \"medium-dead\" is not a run's reason"),
            "{e}"
        );
        let _ = std::fs::remove_dir_all(&tmp);
    }

    #[test]
    fn committed_sweeps_read_and_write_back_their_values_and_means_digit_for_digit() {
        let files = committed();
        assert!(files.len() > 20, "{files:?}");
        let tmp = std::env::temp_dir().join(format!("sweep-csv-{}", std::process::id()));
        std::fs::create_dir_all(&tmp).unwrap();
        for f in files {
            let rows = read_sweep_csv(&f, false).unwrap();
            write_sweep_csv(&tmp, &rows).unwrap();
            same_columns(&f, &tmp.join("sweep.csv"));
            write_means_csv(&tmp, &rows).unwrap();
            same_columns(&f.with_file_name("means.csv"), &tmp.join("means.csv"));
            // A part to merge must have every column.
            let text = std::fs::read_to_string(&f).unwrap();
            let header: Vec<&str> = text.lines().next().unwrap_or("").split(',').collect();
            if columns().iter().any(|c| !header.contains(c)) {
                assert!(read_sweep_csv(&f, true).is_err());
            }
        }
        let _ = std::fs::remove_dir_all(&tmp);
    }
}
