//! The table of a study folder: `study.csv`, one [`Record`] per run started. A run's
//! result is held as a [`Row`] (its scenario whole); the file has the settings a
//! timing study varies, flat, beside the figures and how the swarm recovered from the
//! run's faults ([`crate::observe::table`]).

use super::recovery_stats::RecoveryStats;
use super::study_parameter::Parameter;
use super::BatchDir;
use crate::observe::output::Reason;
use crate::observe::recovery::Recovery;
use crate::observe::run_dir::RunDir;
use crate::observe::table::{self, display, fixed};
use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use shared::scenario::Scenario;
use std::path::Path;

/// One row of `study.csv`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Row {
    /// The parameter's value in this run, as the setting shows it.
    pub value: String,
    /// Repetition.
    pub repetition: u32,
    /// The run's scenario.
    pub scenario: Scenario,
    /// How the run ended.
    pub reason: Reason,
    /// Rows of `metrics.csv`.
    pub ticks_recorded: u64,
    /// Last recorded tick.
    pub final_tick: u64,
    /// Live robots then.
    pub final_alive: u32,
    /// Sub-swarms then.
    pub final_subswarms: u32,
    /// Connected robots then.
    pub final_connected: u32,
    /// Centroid displacement then.
    pub final_distance: f64,
    /// Median over ticks of the per-tick medians and 99th percentiles, µs.
    pub aoi: (u64, u64),
    /// The same for the loop latency.
    pub latency: (u64, u64),
    /// Dropped frames and broadcasts over the run.
    pub dropped: (u64, u64),
    /// Deadline misses (lockstep only; 0 here).
    pub deadline_misses: u64,
    /// Wall time of the run, s.
    pub wall_seconds: f64,
    /// The run's folder, relative to the study folder.
    pub dir: String,
    /// How the swarm recovered from each fault (`summary.json`'s `recovery`).
    pub recovery: Vec<Recovery>,
}

impl Row {
    /// Run-clock seconds the physics covered.
    pub fn run_seconds(&self) -> f64 {
        self.final_tick as f64 / self.scenario.asynchronous.physics_hz
    }

    /// Final distance per run-clock second.
    pub fn speed(&self) -> f64 {
        let t = self.run_seconds();
        if t > 0.0 {
            self.final_distance / t
        } else {
            0.0
        }
    }
}

/// One line of `study.csv`; its fields in order are the header.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Record {
    /// The parameter the study varies: a setting's key (`faults.chaos_kill_rate`) or a
    /// timing name (`jitter`, `delay`, `loss`, `control-hz`).
    pub parameter: String,
    /// Its value in this run (a number, or a text such as a loss model).
    pub value: String,
    /// Repetition.
    pub repetition: u32,
    /// Run seed.
    pub seed: u64,
    /// Algorithm name.
    pub algorithm: String,
    /// Robots.
    pub robots: u32,
    /// Physics steps asked for.
    pub steps: u64,
    /// Physics steps per run-clock second (this and the next columns down to
    /// `liveness_ms` are the run's `[asynchronous]` settings).
    #[serde(serialize_with = "display::serialize")]
    pub physics_hz: f64,
    /// Run clock / wall clock.
    #[serde(serialize_with = "display::serialize")]
    pub time_scale: f64,
    /// Frames per robot per run-clock second.
    #[serde(serialize_with = "display::serialize")]
    pub sense_hz: f64,
    /// The robots' control rate, Hz.
    #[serde(serialize_with = "display::serialize")]
    pub control_hz: f64,
    /// Control-period jitter, a fraction of the period.
    #[serde(serialize_with = "display::serialize")]
    pub jitter: f64,
    /// Largest per-robot clock drift, ppm.
    #[serde(serialize_with = "display::serialize")]
    pub drift_ppm: f64,
    /// The radio delay as the scenario writes it (`FIXED[+RANDOM]` ms).
    pub radio_delay: String,
    /// The radio loss as the scenario writes it (a probability, or a model such as `ge:…`).
    pub radio_loss: String,
    /// Silence after which a robot is declared dead, run-clock ms.
    #[serde(serialize_with = "display::serialize")]
    pub liveness_ms: f64,
    /// How the run ended.
    pub reason: Reason,
    /// Rows of `metrics.csv`.
    pub ticks_recorded: u64,
    /// Last recorded tick.
    pub final_tick: u64,
    /// Live robots then.
    pub final_alive: u32,
    /// Sub-swarms then.
    pub final_subswarms: u32,
    /// Connected robots then.
    pub final_connected: u32,
    /// Centroid displacement then.
    #[serde(serialize_with = "display::serialize")]
    pub final_distance: f64,
    /// [`Row::run_seconds`].
    #[serde(serialize_with = "fixed::<3, _>")]
    pub run_seconds: f64,
    /// [`Row::speed`].
    #[serde(serialize_with = "fixed::<5, _>")]
    pub speed: f64,
    /// Age of information: median over ticks of the per-tick median, µs.
    pub aoi_p50_us: u64,
    /// The same of the per-tick 99th percentile.
    pub aoi_p99_us: u64,
    /// Loop latency: median over ticks of the per-tick median, µs.
    pub latency_p50_us: u64,
    /// The same of the per-tick 99th percentile.
    pub latency_p99_us: u64,
    /// Dropped frames over the run.
    pub dropped_frames: u64,
    /// Dropped broadcasts over the run.
    pub dropped_broadcasts: u64,
    /// Deadline misses.
    pub deadline_misses: u64,
    /// Wall time of the run, s.
    #[serde(serialize_with = "fixed::<3, _>")]
    pub wall_seconds: f64,
    /// The run's folder, relative to the study folder.
    pub dir: String,
    /// Faults of the run (`summary.json`'s `recovery` entries; this and the next columns
    /// are [`RecoveryStats`] over them).
    #[serde(default)]
    pub faults: usize,
    /// Median self-heal time over the faults that healed, ticks.
    #[serde(default)]
    pub heal_ticks_median: Option<u64>,
    /// Longest self-heal time.
    #[serde(default)]
    pub heal_ticks_max: Option<u64>,
    /// Faults the swarm never healed from.
    #[serde(default)]
    pub never_healed: usize,
    /// Median over the faults of the fewest connected robots.
    #[serde(default)]
    pub min_connected_median: Option<u32>,
    /// Median over the faults of the robots lost for good.
    #[serde(default)]
    pub lost_median: Option<u32>,
}

/// The recovery columns, which older study folders lack.
const RECOVERY_COLUMNS: &[&str] = &[
    "faults",
    "heal_ticks_median",
    "heal_ticks_max",
    "never_healed",
    "min_connected_median",
    "lost_median",
];

impl Record {
    /// The line of `row` in a study of `parameter`.
    pub fn of(parameter: &str, row: &Row) -> Self {
        let s = &row.scenario;
        let a = &s.asynchronous;
        let r = RecoveryStats::of(&row.recovery);
        Self {
            parameter: parameter.into(),
            value: row.value.clone(),
            repetition: row.repetition,
            seed: s.seed,
            algorithm: s.algorithm.to_string(),
            robots: s.robots,
            steps: s.steps,
            physics_hz: a.physics_hz,
            time_scale: a.time_scale,
            sense_hz: a.sense_hz,
            control_hz: a.control_hz,
            jitter: a.jitter,
            drift_ppm: a.drift_ppm,
            radio_delay: String::from(a.radio_delay),
            radio_loss: a.radio_loss.to_string(),
            liveness_ms: a.liveness_ms,
            reason: row.reason,
            ticks_recorded: row.ticks_recorded,
            final_tick: row.final_tick,
            final_alive: row.final_alive,
            final_subswarms: row.final_subswarms,
            final_connected: row.final_connected,
            final_distance: row.final_distance,
            run_seconds: row.run_seconds(),
            speed: row.speed(),
            aoi_p50_us: row.aoi.0,
            aoi_p99_us: row.aoi.1,
            latency_p50_us: row.latency.0,
            latency_p99_us: row.latency.1,
            dropped_frames: row.dropped.0,
            dropped_broadcasts: row.dropped.1,
            deadline_misses: row.deadline_misses,
            wall_seconds: row.wall_seconds,
            dir: row.dir.clone(),
            faults: r.faults,
            heal_ticks_median: r.heal_median,
            heal_ticks_max: r.heal_max,
            never_healed: r.never_healed,
            min_connected_median: r.min_connected_median,
            lost_median: r.lost_median,
        }
    }

    /// The run's result again, with `scenario` and `recovery` (the line has only the
    /// timing settings and the recovery's statistics).
    fn into_row(self, scenario: Scenario, recovery: Vec<Recovery>) -> Row {
        Row {
            value: self.value,
            repetition: self.repetition,
            scenario,
            reason: self.reason,
            ticks_recorded: self.ticks_recorded,
            final_tick: self.final_tick,
            final_alive: self.final_alive,
            final_subswarms: self.final_subswarms,
            final_connected: self.final_connected,
            final_distance: self.final_distance,
            aoi: (self.aoi_p50_us, self.aoi_p99_us),
            latency: (self.latency_p50_us, self.latency_p99_us),
            dropped: (self.dropped_frames, self.dropped_broadcasts),
            deadline_misses: self.deadline_misses,
            wall_seconds: self.wall_seconds,
            dir: self.dir,
            recovery,
        }
    }
}

/// The header of `study.csv`.
pub fn columns() -> &'static [&'static str] {
    table::columns::<Record>()
}

/// Writes `study.csv` into `dir`, `rows` of a study of `parameter` (write, then rename).
pub fn write_study_csv(dir: &Path, parameter: &Parameter, rows: &[Row]) -> Result<()> {
    let records: Vec<Record> = rows
        .iter()
        .map(|r| Record::of(&parameter.name, r))
        .collect();
    table::write(dir, BatchDir::STUDY_CSV, &records)
}

/// What a study reads of a run's `summary.json`.
#[derive(Deserialize)]
struct SummaryRecovery {
    #[serde(default)]
    recovery: Vec<Recovery>,
}

/// Reads a study folder's `study.csv` back (each run's scenario from its
/// `scenario.toml`); returns the parameter its rows vary and the rows.
pub fn read_study_csv(dir: &Path) -> Result<(String, Vec<Row>)> {
    let path = dir.join(BatchDir::STUDY_CSV);
    let records: Vec<Record> = table::read(&path, RECOVERY_COLUMNS)?;
    let parameter = records
        .first()
        .map(|r| r.parameter.clone())
        .with_context(|| format!("{}: no runs", path.display()))?;
    if records.iter().any(|r| r.parameter != parameter) {
        anyhow::bail!("{}: more than one parameter", path.display());
    }
    let rows = records
        .into_iter()
        .map(|r| {
            let run = RunDir::new(dir.join(&r.dir));
            let scenario = std::fs::read_to_string(run.scenario())
                .ok()
                .and_then(|t| Scenario::from_toml(&t).ok())
                .unwrap_or_default();
            let recovery = std::fs::read_to_string(run.summary())
                .ok()
                .and_then(|t| serde_json::from_str::<SummaryRecovery>(&t).ok())
                .map(|s| s.recovery)
                .unwrap_or_default();
            r.into_row(scenario, recovery)
        })
        .collect();
    Ok((parameter, rows))
}
