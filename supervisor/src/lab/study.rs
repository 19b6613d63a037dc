//! `supervisor study`: sweeps one scenario setting over values and plots what it does to
//! the swarm and how the swarm recovers from its faults.
//!
//! ```text
//! supervisor study --parameter KEY (--values LIST | --value V ...) [--timing T] [--transport T]
//!     [--algorithm A] [--robots N] [--steps T] [--repetitions K] [--seed S] [--jobs J]
//!     [--out DIR] [--config FILE.toml] [--bin-dir DIR] [--no-plots]
//! supervisor study timing --parameter jitter|delay|loss|control-hz --values LIST [...]
//! supervisor study plot DIR      # redraw a study's plots from its study.csv
//! ```
//!
//! `--parameter` is any setting a `supervisor run` flag sets, by its TOML key in the
//! settings table (`faults.chaos_kill_rate`, `asynchronous.radio_loss`); each value is laid
//! over it as the flag's text would be ([`super::study_parameter`]). `--values` is
//! comma-separated, or `;`-separated when it holds a `;` (values with commas in them, such
//! as `ge:0.01,0.3,0,1`); `--value` gives one value verbatim and repeats. Every run starts
//! from `--config` (or the defaults) with `--timing`/`--transport` laid over it.
//!
//! `study timing` is the same over async iceoryx2 runs, with the timing names:
//!
//! | `--parameter` | sets | a value is |
//! |---|---|---|
//! | `jitter` | `asynchronous.jitter` | a fraction of the control period (`0.25`) or a percentage (`25%`) |
//! | `delay` | `asynchronous.radio_delay` | the fixed delay, ms (the random part is the config's) |
//! | `loss` | `asynchronous.radio_loss` | a probability (`0.1`) or a percentage (`10%`) |
//! | `control-hz` | `asynchronous.control_hz` | the robots' control rate, run-clock Hz |
//!
//! Repetition `k` of every value has seed `S + k` (placement index 0), so the values are
//! compared on the same K layouts and seeds. `--jobs` defaults to 1: async runs are real
//! time, and runs that compete for the CPU would add timing noise of their own.
//!
//! Outputs, as `supervisor sweep` lays them out: `DIR/runs/<parameter>-<value>-r<k>/` (each
//! run's own files), `DIR/study.csv` (one row per run started: [`super::study_csv::Record`]),
//! `DIR/values.csv` and `DIR/values.md` (one row per value: [`super::study_csv::ValueRecord`]),
//! `DIR/study.json` (command, counts, wall time) and in `DIR/plots/` the SVG and PNG
//! figures `{subswarms,connected,speed,aoi,recovery}_vs_<parameter>`
//! ([`super::study_plot`]).
//!
//! Definitions: final values are those of the last recorded tick. **Speed** is the final
//! distance (centroid displacement) over the run time `final_tick / physics_hz` (run-clock
//! seconds), in distance units per run-clock second. The age of information and latency
//! columns are the medians over the run's ticks of the per-tick figures (ticks where they
//! are 0, i.e. unknown, left out); dropped counts are sums over the run. The recovery
//! columns are taken from each run's `summary.json` `recovery` array
//! ([`crate::observe::recovery`]).

use super::batch::job::RunRow;
use super::batch::pipeline::{self, Batch, Totals};
use super::batch::plan::{at_least_one, base_scenario, check, fresh_folder, too_many_runs};
use super::study_csv::{self, write_study_csv, Row};
use super::study_parameter::tag;
pub use super::study_parameter::{Parameter, TimingName, Value};
use super::study_plot::{draw, summary_lines};
use super::study_values::write_values;
use super::BatchDir;
use crate::observe::output::{Reason, Summary};
use crate::observe::run_dir::RunDir;
use crate::usage::UsageError;
use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use shared::scenario::{Algorithm, Scenario, Timing, Transport};
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

/// `supervisor study` flags: a study of any setting, or a subcommand.
#[derive(Args, Debug)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct StudyArgs {
    /// A timing study, or redrawing a study's plots.
    #[command(subcommand)]
    pub study: Option<Study>,
    /// The study of any setting.
    #[command(flatten)]
    pub setting: SettingArgs,
}

/// The subcommands of `supervisor study`.
#[derive(Subcommand, Debug)]
pub enum Study {
    /// Sweep one timing parameter of async runs over values.
    Timing(TimingArgs),
    /// Redraw the plots of a study's folder without rerunning it.
    Plot(PlotArgs),
}

/// `supervisor study plot` flags.
#[derive(Args, Debug, Clone)]
pub struct PlotArgs {
    /// A study's folder (the one holding study.csv); plots go to DIR/plots/.
    #[arg(value_name = "DIR")]
    pub dir: PathBuf,
}

/// `supervisor study --parameter KEY` flags.
#[derive(Args, Debug, Clone, Default)]
pub struct SettingArgs {
    /// The setting to sweep: its TOML key in docs/run.md's settings table (faults.chaos_kill_rate, asynchronous.radio_loss, ...) or a timing name (jitter, delay, loss, control-hz).
    #[arg(long, value_name = "KEY", required = true)]
    pub parameter: Option<String>,
    /// Its values, comma-separated, or ;-separated when one holds a comma (ge:0.01,0.3,0,1;0.1); each as the setting's flag takes it.
    #[arg(long, value_name = "LIST", allow_hyphen_values = true)]
    pub values: Option<String>,
    /// One value, verbatim (repeatable; after those of --values).
    #[arg(long, value_name = "V", allow_hyphen_values = true)]
    pub value: Vec<String>,
    /// Timing mode of every run, lockstep or async [default: the config's, or lockstep].
    #[arg(long, value_name = "MODE")]
    pub timing: Option<String>,
    /// Transport of every run, iceoryx2 or inproc [default: the config's, or iceoryx2].
    #[arg(long, value_name = "NAME")]
    pub transport: Option<String>,
    /// The flags every study takes.
    #[command(flatten)]
    pub common: Common,
}

/// `supervisor study timing` flags.
#[derive(Args, Debug, Clone)]
pub struct TimingArgs {
    /// The parameter to sweep: jitter, delay, loss, control-hz.
    #[arg(long, value_enum)]
    pub parameter: TimingName,
    /// Its values, comma-separated (jitter and loss as fractions or N%, delay in ms of fixed delay, control-hz in Hz).
    #[arg(long, value_name = "LIST", allow_hyphen_values = true)]
    pub values: String,
    /// The flags every study takes.
    #[command(flatten)]
    pub common: Common,
}

/// The flags of every study.
#[derive(Args, Debug, Clone, Default)]
pub struct Common {
    /// Base scenario (TOML); the flags and the swept parameter override its fields.
    #[arg(long, value_name = "FILE.toml")]
    pub config: Option<PathBuf>,
    /// Controller.
    #[arg(long, value_name = "NAME", help = super::with_default("Controller", "algorithm"), value_parser = clap::builder::ValueParser::new(parse_algorithm))]
    pub algorithm: Option<Algorithm>,
    /// Robots per run.
    #[arg(long, value_name = "N", help = super::with_default("Robots per run", "robots"), allow_negative_numbers = true, value_parser = super::whole::<u32>)]
    pub robots: Option<u32>,
    /// Physics steps per run.
    #[arg(long, value_name = "T", help = super::with_default("Physics steps per run", "steps"), allow_negative_numbers = true, value_parser = super::whole::<u64>)]
    pub steps: Option<u64>,
    /// Runs per value; repetition k has seed S + k.
    #[arg(long, value_name = "K", default_value_t = 3, allow_negative_numbers = true, value_parser = super::whole::<u32>)]
    pub repetitions: u32,
    /// Base seed.
    #[arg(long, value_name = "S", help = super::with_default("Base seed S", "seed"), allow_negative_numbers = true, value_parser = super::whole::<u64>)]
    pub seed: Option<u64>,
    /// Runs at a time (async runs are real time: more than one makes them compete for the CPU).
    #[arg(long, value_name = "J", default_value_t = 1, allow_negative_numbers = true, value_parser = super::whole::<usize>)]
    pub jobs: usize,
    /// Results folder; must not exist or be empty [default: a fresh folder under runs/].
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Folder holding radio-medium, robot-agent and robot-agent-python (for Python controllers) [default: next to this executable; env SWARM_BIN_DIR].
    #[arg(long, value_name = "DIR")]
    pub bin_dir: Option<PathBuf>,
    /// Do not draw the plots.
    #[arg(long)]
    pub no_plots: bool,
}

fn parse_algorithm(s: &str) -> Result<Algorithm, String> {
    let a: Algorithm = s.parse()?;
    if a.python().is_some() {
        return Err(
            "a study takes a built-in algorithm; run a Python controller with `supervisor run`"
                .into(),
        );
    }
    Ok(a)
}

/// What a study's row says of a run besides its scenario.
#[derive(Clone, Debug, PartialEq)]
pub struct Labels {
    /// The parameter's value.
    pub value: Value,
    /// Repetition index.
    pub repetition: u32,
}

/// One run of a study (its scenario validated with its value's).
pub type Job = super::batch::job::Job<Labels>;

/// The resolved study: its base scenario, the values, the repetitions and where it goes.
/// Each run's [`Job`] is built when it is asked for ([`Plan::job`]).
#[derive(Clone, Debug)]
pub struct Plan {
    /// The scenario every run starts from.
    pub base: Scenario,
    /// The swept parameter.
    pub parameter: Parameter,
    /// Its values, in the order given, duplicates dropped.
    pub values: Vec<Value>,
    /// Each value's folder-name tag (unique).
    tags: Vec<String>,
    /// Runs per value.
    pub repetitions: u32,
    /// Results folder.
    pub out: PathBuf,
}

impl Plan {
    /// The number of runs.
    pub fn len(&self) -> usize {
        self.values.len() * self.repetitions as usize
    }

    /// Whether there is no run (never, for a plan [`plan`] returned).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Run `i` (`i < len()`): value `i / K`, repetition `i % K`.
    pub fn job(&self, i: usize) -> Job {
        let j = i / self.repetitions as usize;
        let v = &self.values[j];
        let k = (i % self.repetitions as usize) as u32;
        let name = format!("{}-{}-r{k}", tag(&self.parameter.name), self.tags[j]);
        let mut s = self.base.clone();
        s.seed = self.base.seed.wrapping_add(u64::from(k));
        self.parameter.apply(&mut s, v);
        let labels = Labels {
            value: v.clone(),
            repetition: k,
        };
        Job::new(&self.out, name, s, labels)
    }
}

/// A study's values: `--values` split on `;` when it holds one, else on `,`; then each
/// `--value`.
fn value_texts(list: Option<&str>, more: &[String]) -> Vec<String> {
    let mut out: Vec<String> = match list {
        // A trailing `;` (a single value with commas) ends the list.
        Some(l) if l.contains(';') => l
            .split(';')
            .filter(|v| !v.trim().is_empty())
            .map(String::from)
            .collect(),
        Some(l) => l.split(',').map(String::from).collect(),
        None => Vec::new(),
    };
    out.extend(more.iter().cloned());
    out
}

/// The plan of `supervisor study --parameter KEY`.
pub fn plan_setting(a: &SettingArgs) -> Result<Plan, UsageError> {
    let name = a.parameter.as_deref().unwrap_or_default();
    let parameter =
        Parameter::named(name).map_err(|e| UsageError(format!("--parameter {name}: {e}")))?;
    let (mut base, _) = base_scenario(a.common.config.as_deref())?;
    for (flag, key, text) in [
        ("--timing", "timing", &a.timing),
        ("--transport", "transport", &a.transport),
    ] {
        if let (Some(t), Some(row)) = (text, shared::scenario::settings::setting(key)) {
            row.apply(&mut base, std::slice::from_ref(t))
                .map_err(|e| UsageError(format!("{flag} {t}: {e}")))?;
        }
    }
    let texts = value_texts(a.values.as_deref(), &a.value);
    if texts.is_empty() {
        return Err(UsageError(format!(
            "--values: give the values of {} (--values LIST or --value V)",
            parameter.key()
        )));
    }
    plan(base, parameter, &texts, &a.common)
}

/// The plan of `supervisor study timing`: async iceoryx2 runs.
pub fn plan_timing(a: &TimingArgs) -> Result<Plan, UsageError> {
    let (mut base, _) = base_scenario(a.common.config.as_deref())?;
    base.timing = Timing::Async;
    base.transport = Transport::Iceoryx2;
    let texts = value_texts(Some(&a.values), &[]);
    plan(base, Parameter::timing(a.parameter), &texts, &a.common)
}

/// The base scenario and the runs of a study, validated (one run per value: the seed, all
/// a value's repetitions differ by, never makes a scenario invalid); refused when it
/// would be more than [`MAX_RUNS`](crate::lab::MAX_RUNS) runs. Nothing is started.
fn plan(
    mut base: Scenario,
    parameter: Parameter,
    texts: &[String],
    a: &Common,
) -> Result<Plan, UsageError> {
    base.poses = false;
    if let Some(v) = &a.algorithm {
        base.algorithm = v.clone();
    }
    if let Some(v) = a.robots {
        base.robots = v;
    }
    if let Some(v) = a.steps {
        base.steps = v;
    }
    if let Some(v) = a.seed {
        base.seed = v;
    }
    at_least_one("--repetitions", a.repetitions)?;
    at_least_one("--jobs", a.jobs)?;
    let key = parameter.key();
    let mut values: Vec<Value> = Vec::new();
    for item in texts {
        let v = parameter.parse_value(&base, item).map_err(|e| {
            let hint = if item.contains(':') && !item.contains(',') {
                " (a value with commas: separate the values with ';' or give each with --value)"
            } else {
                ""
            };
            UsageError::new(format!("--values: {key}: {e}{hint}"))
        })?;
        if !values.iter().any(|w| w.label == v.label) {
            values.push(v);
        }
        if values.len() > 1000 {
            return Err(UsageError::new("--values: more than 1000 values"));
        }
    }
    let runs = values.len() as u128 * u128::from(a.repetitions);
    if runs > u128::from(crate::lab::MAX_RUNS) {
        return Err(too_many_runs(
            "study",
            runs,
            &[
                (values.len() as u128, "values (--values)"),
                (u128::from(a.repetitions), "repetitions (--repetitions)"),
            ],
        ));
    }
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| fresh_folder(&format!("study-{}", tag(&parameter.name))));
    let mut tags: Vec<String> = Vec::new();
    for (i, v) in values.iter().enumerate() {
        let t = tag(&v.label);
        let t = if tags.contains(&t) {
            format!("{t}-v{i}")
        } else {
            t
        };
        tags.push(t);
    }
    let p = Plan {
        base,
        parameter,
        values,
        tags,
        repetitions: a.repetitions,
        out,
    };
    for i in (0..p.len()).step_by(p.repetitions as usize) {
        let job = p.job(i);
        check("study", &job, |e| {
            match shared::scenario::settings::setting(&e.field).and_then(|s| s.study) {
                _ if e.field == key => format!("--values (setting {key})"),
                Some(f) if !f.starts_with("--parameter") => f.to_string(),
                // α and β are bounded by the size, which a study sets.
                _ if e.field == "alpha" || e.field == "beta" => {
                    format!(
                        "--config (field {}; --robots {})",
                        e.field, job.scenario.robots
                    )
                }
                _ => format!("--config (field {})", e.field),
            }
        })?;
    }
    Ok(p)
}

/// (aoi (p50, p99), latency (p50, p99), dropped (frames, broadcasts)).
type TimingFigures = ((u64, u64), (u64, u64), (u64, u64));

/// Per-run figures read from `metrics.csv`: (aoi p50, aoi p99, latency p50, latency p99)
/// medians over ticks (zeros left out), and the dropped sums.
fn timing_figures(path: &Path) -> Result<TimingFigures> {
    let (mut r, cols) = super::open_csv(
        path,
        [
            "aoi_p50_us",
            "aoi_p99_us",
            "latency_p50_us",
            "latency_p99_us",
            "dropped_frames",
            "dropped_broadcasts",
        ],
    )?;
    let mut series: [Vec<u64>; 4] = Default::default();
    let mut dropped = (0u64, 0u64);
    for rec in r.records() {
        let rec = rec.with_context(|| format!("reading {}", path.display()))?;
        let v = |k: usize| {
            rec.get(cols[k])
                .and_then(|x| x.parse::<u64>().ok())
                .unwrap_or(0)
        };
        for (k, s) in series.iter_mut().enumerate() {
            if v(k) > 0 {
                s.push(v(k));
            }
        }
        dropped.0 += v(4);
        dropped.1 += v(5);
    }
    let median = |v: &mut Vec<u64>| {
        v.sort_unstable();
        if v.is_empty() {
            0
        } else {
            v[(v.len() - 1) / 2]
        }
    };
    let [mut a, mut b, mut c, mut d] = series;
    Ok((
        (median(&mut a), median(&mut b)),
        (median(&mut c), median(&mut d)),
        dropped,
    ))
}

impl RunRow for Row {
    type Labels = Labels;

    fn planned(job: &Job) -> Self {
        Row {
            value: job.labels.value.label.clone(),
            repetition: job.labels.repetition,
            scenario: job.scenario.clone(),
            reason: Reason::Error,
            dir: job.dir(),
            ..Default::default()
        }
    }

    fn ran(&mut self, s: &Summary, run: &RunDir) -> Result<()> {
        self.reason = s.reason;
        self.ticks_recorded = s.ticks_recorded;
        self.wall_seconds = s.wall_seconds;
        self.deadline_misses = s.deadline_misses;
        if let Some(f) = s.r#final {
            self.final_tick = f.tick;
            self.final_alive = f.alive;
            self.final_subswarms = f.subswarms;
            self.final_connected = f.connected;
            self.final_distance = f.distance;
        }
        self.recovery = s.recovery.clone();
        (self.aoi, self.latency, self.dropped) = timing_figures(&run.metrics())?;
        Ok(())
    }

    fn reason(&self) -> Reason {
        self.reason
    }
}

/// A study of one parameter as a batch.
struct Timings<'a> {
    plan: &'a Plan,
}

impl Batch for Timings<'_> {
    type Row = Row;
    const JSON: &'static str = BatchDir::STUDY_JSON;

    fn runs(&self) -> usize {
        self.plan.len()
    }

    fn job(&self, k: usize) -> Job {
        self.plan.job(k)
    }

    fn finished(&self, k: usize, job: &Job, row: &Row, note: Option<&str>) {
        eprintln!(
            "supervisor study: {k}/{} {}: {}, sub-swarms {}, connected {}, speed {:.4}, {}{}",
            self.runs(),
            job.name,
            row.reason,
            row.final_subswarms,
            row.final_connected,
            row.speed(),
            super::count(row.recovery.len(), "fault", "faults"),
            note.map_or(String::new(), |x| format!(" — {x}"))
        );
    }

    fn write_tables(&self, dir: &Path, rows: &[Row]) -> Result<()> {
        write_study_csv(dir, &self.plan.parameter, rows)?;
        write_values(dir, &self.plan.parameter, rows)
    }

    fn json(&self, t: &Totals) -> Vec<(&'static str, String)> {
        let argv: Vec<String> = std::env::args().collect();
        vec![
            (
                "command",
                serde_json::to_string(&argv).unwrap_or_else(|_| "[]".into()),
            ),
            (
                "parameter",
                serde_json::to_string(&self.plan.parameter.name).unwrap_or_default(),
            ),
            ("setting", format!("\"{}\"", self.plan.parameter.key())),
            ("jobs", t.workers.to_string()),
            ("runs_planned", t.planned.to_string()),
            ("runs_recorded", t.recorded.to_string()),
            ("runs_completed", t.completed.to_string()),
            ("interrupted", t.interrupted.to_string()),
            ("wall_seconds", format!("{:.3}", t.wall_seconds)),
        ]
    }

    fn draw(&self, dir: &Path, rows: &[Row]) -> Result<Vec<PathBuf>> {
        draw(dir, &self.plan.parameter, rows)
    }
}

/// Runs a study; returns the exit code: 0 when every run completed, 130 when stopped by a
/// signal, 1 otherwise.
pub fn main(args: &StudyArgs, stop: &AtomicBool) -> anyhow::Result<u8> {
    let (plan, common) = match &args.study {
        Some(Study::Timing(a)) => (plan_timing(a)?, &a.common),
        Some(Study::Plot(p)) => return replot(&p.dir),
        None => (plan_setting(&args.setting)?, &args.setting.common),
    };
    let dir = super::batch::plan::prepare(&plan.base, &plan.out)?;
    let n = plan.len();
    eprintln!(
        "supervisor study: {} ({} of {} × {}), {} at a time, into {}",
        super::count(n, "run", "runs"),
        super::count(plan.values.len(), "value", "values"),
        plan.parameter.key(),
        super::count(common.repetitions as usize, "repetition", "repetitions"),
        pipeline::workers(common.jobs, n),
        dir.display()
    );
    let study = Timings { plan: &plan };
    let ran = pipeline::run(
        &study,
        &dir,
        common.jobs,
        common.bin_dir.as_deref(),
        common.no_plots,
        stop,
    )?;
    let t = ran.totals;
    say!(
        "{} of {} recorded ({} completed{}) in {:.1} s; results in {}{}",
        t.recorded,
        super::count(n, "run", "runs"),
        t.completed,
        if t.interrupted { ", interrupted" } else { "" },
        t.wall_seconds,
        dir.display(),
        ran.plot_note
    );
    for line in summary_lines(&plan.parameter, &ran.rows) {
        say!("  {line}");
    }
    Ok(t.exit_code())
}

/// Reads a study folder's `study.csv` back (each run's scenario from its
/// `scenario.toml`, its recovery from its `summary.json`), with the parameter its rows
/// vary.
pub fn read_study_csv(dir: &Path) -> Result<(Parameter, Vec<Row>)> {
    let (name, rows) = study_csv::read_study_csv(dir)?;
    let parameter = Parameter::named(&name).map_err(|e| {
        anyhow::anyhow!(
            "{}: parameter {name:?}: {e}",
            dir.join(BatchDir::STUDY_CSV).display()
        )
    })?;
    Ok((parameter, rows))
}

/// `supervisor study plot DIR`.
fn replot(dir: &Path) -> Result<u8> {
    if !dir.join(BatchDir::STUDY_CSV).is_file() {
        return Err(UsageError(format!(
            "DIR {}: no study.csv there (give the folder a `supervisor study` wrote)",
            dir.display()
        ))
        .into());
    }
    // A study.csv that does not read is the caller's file: exit 2, naming it.
    let (parameter, rows) = read_study_csv(dir).map_err(|e| UsageError(format!("{e:#}")))?;
    let files = draw(dir, &parameter, &rows)?;
    say!(
        "{} plot files in {}",
        files.len(),
        dir.join(BatchDir::PLOTS).display()
    );
    for line in summary_lines(&parameter, &rows) {
        say!("  {line}");
    }
    Ok(0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::ValueEnum;

    #[test]
    fn every_timing_name_is_a_setting_the_settings_table_says_a_study_varies() {
        for t in TimingName::value_variants() {
            let p = Parameter::timing(*t);
            assert!(
                p.key().starts_with("asynchronous."),
                "{}: {}",
                p.name,
                p.key()
            );
            let mut s = Scenario::default();
            let v = p.parse_value(&s, "0.5").unwrap();
            p.apply(&mut s, &v);
            assert_ne!(p.setting.shown(&s), p.setting.default, "{} sets it", p.name);
        }
    }

    fn common() -> Common {
        Common {
            robots: Some(8),
            steps: Some(50),
            repetitions: 2,
            seed: Some(10),
            jobs: 1,
            out: Some(PathBuf::from("/nonexistent/study")),
            no_plots: true,
            ..Default::default()
        }
    }

    fn args(parameter: TimingName, values: &str) -> TimingArgs {
        TimingArgs {
            parameter,
            values: values.into(),
            common: common(),
        }
    }

    fn any(parameter: &str, values: &str) -> SettingArgs {
        SettingArgs {
            parameter: Some(parameter.into()),
            values: Some(values.into()),
            transport: Some("iceoryx2".into()),
            common: common(),
            ..Default::default()
        }
    }

    #[test]
    fn values_take_fractions_percentages_and_milliseconds() {
        assert_eq!(TimingName::Jitter.parse_value("25%"), Ok(0.25));
        assert_eq!(TimingName::Loss.parse_value(" 0.1 "), Ok(0.1));
        assert_eq!(TimingName::Delay.parse_value("40"), Ok(40.0));
        assert_eq!(TimingName::Delay.parse_value("40ms"), Ok(40.0));
        assert_eq!(TimingName::Delay.parse_value("0.04s"), Ok(40.0));
        assert!(TimingName::Delay.parse_value("40%").is_err());
        assert!(TimingName::ControlHz.parse_value("fast").is_err());
        assert!(TimingName::Jitter.parse_value("nan").is_err());
    }

    #[test]
    fn a_plan_has_one_async_run_per_value_and_repetition_on_shared_seeds() {
        let jobs_of = |p: Plan| (0..p.len()).map(|i| p.job(i)).collect::<Vec<_>>();
        let p = plan_timing(&args(TimingName::Delay, "0,20,20,50")).unwrap();
        let out = p.out.clone();
        let jobs = jobs_of(p);
        assert_eq!(jobs.len(), 3 * 2, "duplicates dropped");
        assert!(jobs
            .iter()
            .all(|j| j.scenario.timing == Timing::Async
                && j.scenario.transport == Transport::Iceoryx2));
        let seeds: Vec<u64> = jobs.iter().map(|j| j.scenario.seed).collect();
        assert_eq!(seeds, [10, 11, 10, 11, 10, 11]);
        assert_eq!(jobs[3].scenario.asynchronous.radio_delay.fixed_ms, 20.0);
        assert_eq!(
            jobs[3].scenario.out,
            Some(out.join("runs").join("delay-20-r1"))
        );
        let jobs = jobs_of(plan_timing(&args(TimingName::ControlHz, "5,25")).unwrap());
        assert_eq!(jobs[2].scenario.asynchronous.control_hz, 25.0);
    }

    #[test]
    fn any_setting_is_swept_by_its_key_with_commas_inside_values_split_on_semicolons() {
        let p = plan_setting(&any("faults.chaos_kill_rate", "0,0.001,0.001")).unwrap();
        assert_eq!(p.len(), 2 * 2);
        let j = p.job(3);
        assert_eq!(j.scenario.faults.chaos_kill_rate, 0.001);
        assert_eq!(j.scenario.transport, Transport::Iceoryx2);
        assert_eq!(j.scenario.timing, Timing::Lockstep, "the config's timing");
        assert!(
            j.name.starts_with("faults.chaos_kill_rate-0.001-r1"),
            "{}",
            j.name
        );
        let p = plan_setting(&any("asynchronous.radio_loss", "ge:0.01,0.3,0,1;0.1;")).unwrap();
        assert_eq!(
            p.values
                .iter()
                .map(|v| v.label.as_str())
                .collect::<Vec<_>>(),
            ["ge:0.01,0.3,0,1", "0.1"]
        );
        assert_eq!(
            p.job(0).scenario.asynchronous.radio_loss.to_string(),
            "ge:0.01,0.3,0,1"
        );
        // One value with commas, given whole.
        let p = plan_setting(&SettingArgs {
            values: None,
            value: vec!["ge:0.01,0.3,0,1".into()],
            ..any("asynchronous.radio_loss", "")
        })
        .unwrap();
        assert_eq!(p.values.len(), 1);
        // A time in the setting's syntax goes by the setting's spelling.
        let p = plan_setting(&any("deadline_ms", "2s,500")).unwrap();
        assert_eq!(
            p.values
                .iter()
                .map(|v| v.label.as_str())
                .collect::<Vec<_>>(),
            ["2000", "500"]
        );
    }

    #[test]
    fn bad_parameters_and_values_name_the_argument_and_the_setting() {
        let e = plan_setting(&any("faults.nope", "0")).unwrap_err().0;
        assert!(e.contains("--parameter faults.nope"), "{e}");
        let e = plan_setting(&any("faults.schedule", "0")).unwrap_err().0;
        assert!(e.contains("--parameter") && e.contains("file only"), "{e}");
        let e = plan_setting(&any("faults.chaos_kill_rate", "0,x"))
            .unwrap_err()
            .0;
        assert!(
            e.contains("--values") && e.contains("faults.chaos_kill_rate"),
            "{e}"
        );
        let e = plan_setting(&any("faults.chaos_kill_rate", "0,2"))
            .unwrap_err()
            .0;
        assert!(
            e.contains("--values") && e.contains("faults.chaos_kill_rate"),
            "{e}"
        );
        let e = plan_setting(&any("asynchronous.radio_loss", "ge:0.1,0.2,0,1"))
            .unwrap_err()
            .0;
        assert!(e.contains("';'"), "{e}");
        let e = plan_setting(&SettingArgs {
            transport: Some("carrier-pigeon".into()),
            ..any("faults.chaos_kill_rate", "0")
        })
        .unwrap_err()
        .0;
        assert!(e.contains("--transport"), "{e}");
    }

    #[test]
    fn out_of_range_values_and_counts_name_their_flag() {
        let e = plan_timing(&args(TimingName::Jitter, "0,150%"))
            .unwrap_err()
            .0;
        assert!(e.contains("--values") && e.contains("jitter"), "{e}");
        let e = plan_timing(&args(TimingName::Loss, "0,x")).unwrap_err().0;
        assert!(e.contains("--values"), "{e}");
        let with = |c: Common| TimingArgs {
            common: c,
            ..args(TimingName::Loss, "0,0.1")
        };
        let e = plan_timing(&with(Common {
            repetitions: 0,
            ..common()
        }))
        .unwrap_err()
        .0;
        assert!(e.contains("--repetitions"), "{e}");
        let e = plan_timing(&with(Common {
            robots: Some(0),
            ..common()
        }))
        .unwrap_err()
        .0;
        assert!(e.contains("--robots"), "{e}");
        let e = plan_timing(&with(Common {
            repetitions: u32::MAX,
            ..common()
        }))
        .unwrap_err()
        .0;
        assert!(
            e.contains("--repetitions")
                && e.contains("--values")
                && e.contains(&crate::lab::MAX_RUNS.to_string()),
            "{e}"
        );
    }

    #[test]
    fn figures_are_drawn_as_svg_and_png() {
        let dir = std::env::temp_dir().join(format!("study-plot-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let s = Scenario {
            timing: Timing::Async,
            ..Scenario::default()
        };
        let fault = |heal| crate::observe::recovery::Recovery {
            kind: "kill".into(),
            cause: "chaos".into(),
            robots: vec![2],
            at: 10,
            heal_ticks: heal,
            min_connected: Some(7),
            lost: 1,
        };
        let rows: Vec<Row> = [
            ("0", 1, None),
            ("0", 2, None),
            ("0.3", 3, Some(4)),
            ("0.3", 5, None),
        ]
        .iter()
        .map(|&(value, sub, heal)| Row {
            value: value.into(),
            final_subswarms: sub,
            final_connected: 10,
            final_tick: 50,
            final_distance: 1.0,
            reason: Reason::Completed,
            scenario: s.clone(),
            recovery: if value == "0" {
                vec![]
            } else {
                vec![fault(heal)]
            },
            ..Default::default()
        })
        .collect();
        let loss = Parameter::timing(TimingName::Loss);
        let files = draw(&dir, &loss, &rows).unwrap();
        assert_eq!(files.len(), 10);
        write_study_csv(&dir, &loss, &rows).unwrap();
        write_values(&dir, &loss, &rows).unwrap();
        let (p, back) = read_study_csv(&dir).unwrap();
        assert_eq!(p, loss);
        assert_eq!(back.len(), 4);
        assert_eq!(
            back.iter()
                .map(|r| (r.value.clone(), r.final_subswarms, r.final_tick))
                .collect::<Vec<_>>(),
            rows.iter()
                .map(|r| (r.value.clone(), r.final_subswarms, r.final_tick))
                .collect::<Vec<_>>()
        );
        let values = std::fs::read_to_string(dir.join("values.csv")).unwrap();
        let lines: Vec<&str> = values.lines().collect();
        assert_eq!(lines.len(), 3, "{values}");
        assert!(lines[0].ends_with(
            "faults,heal_ticks_median,heal_ticks_max,never_healed,min_connected_median,lost_median"
        ));
        assert!(lines[1].ends_with(",0,,,0,,"), "{values}");
        assert!(lines[2].ends_with(",2,4,4,1,7,1"), "{values}");
        assert!(std::fs::read_to_string(dir.join("values.md"))
            .unwrap()
            .contains("| loss | 0.3 |"));
        assert_eq!(replot(&dir).unwrap(), 0);
        for f in &files {
            assert!(
                std::fs::metadata(f).unwrap().len() > 1000,
                "{}",
                f.display()
            );
        }
        assert!(
            std::fs::read_to_string(dir.join("plots/subswarms_vs_loss.svg"))
                .unwrap()
                .contains("Sub-swarms against loss")
        );
        assert!(
            std::fs::read_to_string(dir.join("plots/recovery_vs_loss.svg"))
                .unwrap()
                .contains("self-heal time")
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
