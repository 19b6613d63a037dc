//! `supervisor sweep`: runs a grid of scenarios — algorithm × swarm size × α (or β) ×
//! initial placement × repetition — several at a time, into one results folder.
//!
//! # The grid
//!
//! For every algorithm in `--algorithms`, every size `N` in `--sizes`, every parameter
//! value, every placement `p` in `0..--placements` and every repetition `k` in
//! `0..--repetitions` there is one run, at most [`MAX_RUNS`](crate::lab::MAX_RUNS) in
//! all (a larger grid is refused, naming the flags that multiply past it). The parameter is α (from `--alphas`) for alpha,
//! alpha-continuous and improved, and β (from `--betas`) for beta, whose runs use α = 1 for
//! the "connected" metric. Values above `N − 1` are skipped for size `N` (so the default
//! `1-15` means α 1-7 at size 8 and 1-15 at size 20).
//!
//! # Seeds and layouts
//!
//! Run `(p, k)` has seed `S + p·K + k` (`S` = `--seed`, `K` = `--repetitions`, wrapping),
//! and `placement.index = p`. The placement generator derives the layout (positions and
//! headings) from (seed, placement index), so with the current generator every
//! (placement, repetition) pair is its own random layout; the seed of the layout is
//! written in the `layout_seed` column. The sweep sets `placement.seed = S` (the layout's
//! seed, independent of the run seed), so that the repetitions of a placement share one
//! layout and differ only by the run seed (see [`with_layout_seed`]). The same seeds are
//! used for every algorithm, size and α, so α values are compared on the same layouts.
//!
//! # Defaults (the thesis's chapter-6 protocol, Table 1)
//!
//! Algorithms alpha, beta, improved; sizes 8 and 20; α 1-15 as the size allows; β 1 and 2;
//! 3 placements × 3 repetitions; random initial headings (the generator's); 1000 steps
//! (the thesis's Figs 13-20 read values at and around tick 500; its beta distance figure
//! needs about 4000 ticks: pass `--steps 4000` for that); transport inproc (bit-identical
//! to iceoryx2 and much faster; `--transport iceoryx2` runs every robot as a process);
//! as many runs at a time as the machine has cores.
//!
//! # Outputs
//!
//! `DIR/runs/<name>/` holds each run's own files (as `supervisor run` writes them);
//! `DIR/sweep.csv` has one row per run that was started (see [`super::sweep_csv::Row`]);
//! `DIR/means.csv` aggregates the completed runs of each parameter set
//! ([`super::sweep_csv::Means`]);
//! `DIR/sweep.json` the command, the grid size and the wall time; `DIR/plots/` the figures
//! ([`crate::lab::plot`]).
//!
//! # Definitions
//!
//! - **time to stabilise** ([`super::sweep_csv::time_to_stabilise`]): the first recorded
//!   tick from which on both `connected` and `subswarms` keep exactly their final values
//!   up to the last recorded tick. A swarm that never changes has 0; one still changing
//!   at the end has the last tick. No tolerance: both are small integers, and a ±1
//!   flicker is exactly the unrest the thesis calls "never stabilises".
//! - **time to settle** ([`super::sweep_csv::time_to_settle`]): the same with a tolerance
//!   of ±1 on `connected` (sub-swarms still exact): the first tick from which on
//!   `connected` stays within one robot of its final value and `subswarms` equals its
//!   final value. It ignores a single robot flickering across the radius, closer to
//!   reading a figure by eye ("stabilises at about the 150th time step").
//! - **mean speed** ([`super::sweep_csv::mean_speed`]): final distance / final tick, in
//!   distance units per tick, where distance is the displacement of the live robots'
//!   centroid from tick 0 (not the path length). The step length `d` (default 0.1)
//!   bounds it.

use super::batch::job::RunRow;
use super::batch::pipeline::{self, Batch, Totals};
use super::batch::plan::{at_least_one, base_scenario, check, fresh_folder, too_many_runs};
use super::lists::{AlgorithmList, NumList};
use super::recovery_stats::RecoveryStats;
use super::shard::{MergeArgs, Shard};
use super::sweep_csv::{write_means_csv, write_sweep_csv, Row};
use super::BatchDir;
use crate::observe::output::{Reason, Summary};
use crate::observe::run_dir::RunDir;
use crate::observe::table::{read_contacts, read_progress};
use crate::usage::UsageError;
use anyhow::Result;
use clap::Args;
use shared::scenario::{Algorithm, Noise, Scenario, Transport};
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::sync::atomic::{AtomicBool, Ordering};

/// Default `--steps`.
pub const DEFAULT_STEPS: u64 = 1000;
/// Default `--algorithms`.
pub const DEFAULT_ALGORITHMS: [Algorithm; 3] =
    [Algorithm::Alpha, Algorithm::Beta, Algorithm::Improved];
/// Default `--sizes`.
pub const DEFAULT_SIZES: [u32; 2] = [8, 20];
/// Default `--betas`.
pub const DEFAULT_BETAS: [u32; 2] = [1, 2];
/// Default `--alphas` (1-15).
pub const DEFAULT_ALPHA_MAX: u32 = 15;
/// Default `--transport`.
pub const DEFAULT_TRANSPORT: Transport = Transport::Inproc;
/// Default `--placements`.
pub const DEFAULT_PLACEMENTS: u32 = 3;
/// Default `--repetitions`.
pub const DEFAULT_REPETITIONS: u32 = 3;

/// `supervisor sweep` flags.
#[derive(Args, Debug, Default)]
#[command(args_conflicts_with_subcommands = true)]
pub struct SweepArgs {
    /// `sweep merge`: join the parts of a sharded sweep.
    #[command(subcommand)]
    pub command: Option<SweepCommand>,
    /// Base scenario (TOML) for every run; the flags and the grid override its fields.
    #[arg(long, value_name = "FILE.toml")]
    pub config: Option<PathBuf>,
    /// Controllers, comma-separated.
    #[arg(long, value_name = "LIST", help = format!("Controllers, comma-separated: alpha (grid), alpha-continuous, beta, improved [default: {}]", DEFAULT_ALGORITHMS.map(|a| a.name()).join(",")), value_parser = clap::builder::ValueParser::new(parse_from_str::<AlgorithmList>))]
    pub algorithms: Option<AlgorithmList>,
    /// Swarm sizes.
    #[arg(long, value_name = "LIST", help = format!("Swarm sizes: numbers and ranges, comma-separated (8,20 or 5-10) [default: {}]", DEFAULT_SIZES.map(|n| n.to_string()).join(",")), allow_hyphen_values = true, value_parser = clap::builder::ValueParser::new(parse_from_str::<NumList>))]
    pub sizes: Option<NumList>,
    /// α values.
    #[arg(long, value_name = "LIST", help = format!("α values for alpha, alpha-continuous and improved; those above size-1 are skipped for that size [default: 1-{DEFAULT_ALPHA_MAX}]"), allow_hyphen_values = true, value_parser = clap::builder::ValueParser::new(parse_from_str::<NumList>))]
    pub alphas: Option<NumList>,
    /// β values.
    #[arg(long, value_name = "LIST", help = format!("β values for beta (whose runs count connected robots with α = 1) [default: {}]", DEFAULT_BETAS.map(|n| n.to_string()).join(",")), allow_hyphen_values = true, value_parser = clap::builder::ValueParser::new(parse_from_str::<NumList>))]
    pub betas: Option<NumList>,
    /// Initial layouts per parameter set.
    #[arg(long, value_name = "K", help = format!("Initial layouts per parameter set (placement index 0..K) [default: {DEFAULT_PLACEMENTS}]"), allow_negative_numbers = true, value_parser = super::whole::<u32>)]
    pub placements: Option<u32>,
    /// Runs per layout.
    #[arg(long, value_name = "K", help = format!("Runs per layout, differing by seed [default: {DEFAULT_REPETITIONS}]"), allow_negative_numbers = true, value_parser = super::whole::<u32>)]
    pub repetitions: Option<u32>,
    /// Steps per run.
    #[arg(long, value_name = "T", help = format!("Steps per run; ticks 0..=T are recorded [default: {DEFAULT_STEPS}, or the config's]"), allow_negative_numbers = true, value_parser = super::whole::<u64>)]
    pub steps: Option<u64>,
    /// Base seed.
    #[arg(long, value_name = "S", help = super::with_default("Base seed S; run (placement p, repetition k) has seed S + p·K + k", "seed"), allow_negative_numbers = true, value_parser = super::whole::<u64>)]
    pub seed: Option<u64>,
    /// Range noise.
    #[arg(long, value_name = "MODEL", help = super::with_default("Range noise: none, thesis:P (±P % with random sign), uniform:P (uniform in ±P %), thesis-pair:P / uniform-pair:P (one draw per pair and tick), gaussian:SIGMA", "noise"), value_parser = clap::builder::ValueParser::new(parse_from_str::<Noise>))]
    pub noise: Option<Noise>,
    /// Collision-avoidance layer.
    #[arg(long, value_name = "on|off", help = super::with_default("Collision-avoidance layer", "collision_avoidance"))]
    pub collision_avoidance: Option<Switch>,
    /// Transport.
    #[arg(long, value_name = "NAME", help = format!("Transport: inproc (one process, bit-identical to iceoryx2), iceoryx2 (one process per robot), matrix (grid alpha only) [default: {DEFAULT_TRANSPORT}, or the config's]"), value_parser = clap::builder::ValueParser::new(parse_from_str::<Transport>))]
    pub transport: Option<Transport>,
    /// Runs at a time [default: the number of cores].
    #[arg(long, value_name = "J", allow_negative_numbers = true, value_parser = super::whole::<usize>)]
    pub jobs: Option<usize>,
    /// Results folder; must not exist or be empty [default: a fresh folder under runs/].
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Folder holding radio-medium, robot-agent and robot-agent-python (iceoryx2 transport) [default: next to this executable; env SWARM_BIN_DIR].
    #[arg(long, value_name = "DIR")]
    pub bin_dir: Option<PathBuf>,
    /// Do not draw the plots at the end (`supervisor plot DIR` draws them later).
    #[arg(long)]
    pub no_plots: bool,
    /// Run only part I of N of the grid (runs i with i mod N = I-1); `sweep merge` joins the parts [default: 1/1].
    #[arg(long, value_name = "I/N", allow_hyphen_values = true, value_parser = clap::builder::ValueParser::new(parse_from_str::<Shard>))]
    pub shard: Option<Shard>,
}

/// What `supervisor sweep` can do besides running a grid.
#[derive(clap::Subcommand, Debug)]
pub enum SweepCommand {
    /// Join the folders of `sweep --shard 1/N` … `N/N` into the one the whole sweep writes.
    Merge(MergeArgs),
}

/// `on` or `off`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Switch {
    /// Enabled.
    On,
    /// Disabled.
    Off,
}

fn parse_from_str<T: FromStr<Err: std::fmt::Display>>(s: &str) -> Result<T, String> {
    s.parse::<T>().map_err(|e| e.to_string())
}

/// The seed of run (placement `p`, repetition `k`): `base + p·repetitions + k`, wrapping.
pub fn run_seed(base: u64, p: u32, k: u32, repetitions: u32) -> u64 {
    base.wrapping_add(u64::from(p) * u64::from(repetitions) + u64::from(k))
}

/// `s` with `placement.seed = layout_seed` (the layout then does not follow the run seed);
/// `None` for a seed TOML cannot write (above `i64::MAX`), as `scenario.toml` must hold it.
pub fn with_layout_seed(s: &Scenario, layout_seed: u64) -> Option<Scenario> {
    i64::try_from(layout_seed).ok()?;
    let mut fixed = s.clone();
    fixed.placement.seed = Some(layout_seed);
    Some(fixed)
}

/// What a sweep's row says of a run besides its scenario.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Labels {
    /// Placement index.
    pub placement: u32,
    /// Repetition index.
    pub repetition: u32,
    /// The seed the layout was drawn from.
    pub layout_seed: u64,
}

/// One run of the grid (its scenario validated with its parameter set's).
pub type Job = super::batch::job::Job<Labels>;

/// The resolved sweep: its base scenario, its grid axes and where it goes.
#[derive(Clone, Debug)]
pub struct Plan {
    /// The scenario every run starts from.
    pub base: Scenario,
    /// Algorithms.
    pub algorithms: Vec<Algorithm>,
    /// Swarm sizes.
    pub sizes: Vec<u32>,
    /// α values.
    pub alphas: Vec<u32>,
    /// β values.
    pub betas: Vec<u32>,
    /// Placements per parameter set.
    pub placements: u32,
    /// Repetitions per placement.
    pub repetitions: u32,
    /// Base seed.
    pub seed: u64,
    /// Runs at a time.
    pub jobs: usize,
    /// Results folder.
    pub out: PathBuf,
}

impl Plan {
    /// What makes two sweeps the same grid: the base scenario (without its folder) and
    /// the axes. Parts of one sweep carry equal values (`sweep.json`'s `"grid"`).
    pub fn identity(&self) -> serde_json::Value {
        let mut base = self.base.clone();
        base.out = None;
        serde_json::json!({
            "base": serde_json::to_value(&base).unwrap_or(serde_json::Value::Null),
            "algorithms": self.algorithms.iter().map(|a| a.to_string()).collect::<Vec<_>>(),
            "sizes": self.sizes,
            "alphas": self.alphas,
            "betas": self.betas,
            "placements": self.placements,
            "repetitions": self.repetitions,
            "seed": self.seed,
        })
    }
}

/// The flag a scenario field is set by in a sweep (the settings table says which).
fn flag_of(field: &str) -> String {
    shared::scenario::settings::setting(field)
        .and_then(|s| s.sweep)
        .map_or_else(|| format!("--config (field {field})"), str::to_string)
}

/// Resolves the flags (and the base scenario file) into a plan; nothing is started.
pub fn plan(args: &SweepArgs) -> Result<Plan, UsageError> {
    let (mut base, keys) = base_scenario(args.config.as_deref())?;
    // The sweep's own defaults where neither a flag nor the file says otherwise.
    base.steps = args.steps.unwrap_or(if keys.contains("steps") {
        base.steps
    } else {
        DEFAULT_STEPS
    });
    base.transport = args.transport.unwrap_or(if keys.contains("transport") {
        base.transport
    } else {
        DEFAULT_TRANSPORT
    });
    if let Some(n) = args.noise {
        base.noise = n;
    }
    if let Some(c) = args.collision_avoidance {
        base.collision_avoidance = c == Switch::On;
    }
    let seed = args.seed.unwrap_or(base.seed);
    let algorithms = args
        .algorithms
        .clone()
        .map_or(DEFAULT_ALGORITHMS.to_vec(), |l| l.0);
    let sizes = args.sizes.clone().map_or(DEFAULT_SIZES.to_vec(), |l| l.0);
    let alphas = args
        .alphas
        .clone()
        .map_or((1..=DEFAULT_ALPHA_MAX).collect(), |l| l.0);
    let betas = args.betas.clone().map_or(DEFAULT_BETAS.to_vec(), |l| l.0);
    if let Some(&n) = sizes.iter().find(|&&n| n == 0) {
        return Err(UsageError::new(format!(
            "--sizes: {n} robots is not a swarm (sizes ≥ 1)"
        )));
    }
    if alphas.contains(&0) {
        return Err(UsageError::new("--alphas: α = 0 is not allowed (α ≥ 1)"));
    }
    if betas.contains(&0) {
        return Err(UsageError::new("--betas: β = 0 is not allowed (β ≥ 1)"));
    }
    let placements = at_least_one(
        "--placements",
        args.placements.unwrap_or(DEFAULT_PLACEMENTS),
    )?;
    let repetitions = at_least_one(
        "--repetitions",
        args.repetitions.unwrap_or(DEFAULT_REPETITIONS),
    )?;
    let jobs = match args.jobs {
        Some(j) => at_least_one("--jobs", j)?,
        None => std::thread::available_parallelism().map_or(1, |n| n.get()),
    };
    let out = args.out.clone().unwrap_or_else(|| fresh_folder("sweep"));
    Ok(Plan {
        base,
        algorithms,
        sizes,
        alphas,
        betas,
        placements,
        repetitions,
        seed,
        jobs,
        out,
    })
}

/// The parameter values swept for `algorithm` at size `n`: `(α, β)` pairs.
fn parameters(p: &Plan, algorithm: &Algorithm, n: u32) -> Vec<(u32, u32)> {
    let cap = n.saturating_sub(1).max(1);
    if *algorithm == Algorithm::Beta {
        p.betas
            .iter()
            .filter(|&&b| b <= cap)
            .map(|&b| (1, b))
            .collect()
    } else {
        let beta = p.base.beta.min(cap);
        p.alphas
            .iter()
            .filter(|&&a| a <= cap)
            .map(|&a| (a, beta))
            .collect()
    }
}

/// The runs of a plan, in grid order. Only the parameter sets (algorithm, size, α, β) are
/// held; each run's [`Job`] is built when it is asked for ([`Grid::job`]).
#[derive(Clone, Debug)]
pub struct Grid {
    plan: Plan,
    /// `(algorithm, size, α, β)` of every parameter set, in grid order.
    sets: Vec<(Algorithm, u32, u32, u32)>,
}

impl Grid {
    /// The number of runs.
    pub fn len(&self) -> usize {
        self.sets.len() * self.per_set()
    }

    /// Whether there is no run (never, for a grid [`grid`] returned).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn per_set(&self) -> usize {
        self.plan.placements as usize * self.plan.repetitions as usize
    }

    /// Run `i` (`i < len()`): parameter set `i / (P·K)`, then placement, then repetition.
    pub fn job(&self, i: usize) -> Job {
        let p = &self.plan;
        let (algorithm, n, alpha, beta) = self.sets[i / self.per_set()].clone();
        let within = i % self.per_set();
        let placement = (within / p.repetitions as usize) as u32;
        let repetition = (within % p.repetitions as usize) as u32;
        let seed = run_seed(p.seed, placement, repetition, p.repetitions);
        let name = format!("{algorithm}-n{n}-a{alpha}-b{beta}-p{placement}-r{repetition}");
        let mut s = p.base.clone();
        s.robots = n;
        s.algorithm = algorithm;
        s.alpha = alpha;
        s.beta = beta;
        s.seed = seed;
        s.placement.index = placement;
        let (scenario, layout_seed) = match with_layout_seed(&s, p.seed) {
            Some(fixed) => (fixed, p.seed),
            None => (s, seed),
        };
        let labels = Labels {
            placement,
            repetition,
            layout_seed,
        };
        Job::new(&p.out, name, scenario, labels)
    }

    /// The plan it was built from.
    pub fn plan(&self) -> &Plan {
        &self.plan
    }
}

/// The runs of the plan: refused (naming the flags) when the grid is empty or larger than
/// [`MAX_RUNS`](crate::lab::MAX_RUNS), and one run of every parameter set validated
/// (the seed and the placement index, all a set's runs differ by, never make a scenario
/// invalid). Stops early, with what it has, once `stop` is set: the caller checks it.
pub fn grid(p: &Plan, stop: &AtomicBool) -> Result<Grid, UsageError> {
    // Count before building anything: the axes' product can be far beyond memory.
    let sorted = |v: &[u32]| {
        let mut v = v.to_vec();
        v.sort_unstable();
        v
    };
    let (alphas, betas) = (sorted(&p.alphas), sorted(&p.betas));
    let mut sets: u128 = 0;
    for algorithm in &p.algorithms {
        for &n in &p.sizes {
            let cap = n.saturating_sub(1).max(1);
            let values = if *algorithm == Algorithm::Beta {
                &betas
            } else {
                &alphas
            };
            sets += values.partition_point(|&v| v <= cap) as u128;
        }
    }
    if sets == 0 {
        return Err(UsageError::new(format!(
            "--alphas/--betas: no value is ≤ size − 1 for any of --sizes {:?}; the grid is empty",
            p.sizes
        )));
    }
    let runs = sets * u128::from(p.placements) * u128::from(p.repetitions);
    if runs > u128::from(crate::lab::MAX_RUNS) {
        return Err(too_many_runs(
            "sweep",
            runs,
            &[
                (
                    sets,
                    "parameter sets (--algorithms × --sizes × --alphas/--betas)",
                ),
                (u128::from(p.placements), "placements (--placements)"),
                (u128::from(p.repetitions), "repetitions (--repetitions)"),
            ],
        ));
    }
    let mut g = Grid {
        plan: p.clone(),
        sets: Vec::with_capacity(sets as usize),
    };
    for algorithm in &p.algorithms {
        for &n in &p.sizes {
            for (alpha, beta) in parameters(p, algorithm, n) {
                g.sets.push((algorithm.clone(), n, alpha, beta));
            }
        }
    }
    for set in 0..g.sets.len() {
        if stop.load(Ordering::Relaxed) {
            break;
        }
        check("sweep", &g.job(set * g.per_set()), |e| flag_of(&e.field))?;
    }
    Ok(g)
}

impl RunRow for Row {
    type Labels = Labels;

    fn planned(job: &Job) -> Self {
        let s = &job.scenario;
        Row {
            algorithm: s.algorithm.to_string(),
            robots: s.robots,
            alpha: s.alpha,
            beta: s.beta,
            placement: job.labels.placement,
            repetition: job.labels.repetition,
            seed: s.seed,
            layout_seed: job.labels.layout_seed,
            steps: s.steps,
            noise: s.noise.to_string(),
            collision_avoidance: if s.collision_avoidance { "on" } else { "off" }.into(),
            transport: s.transport.to_string(),
            variant: s.variant.to_string(),
            reason: Reason::Error,
            dir: job.dir(),
            ..Row::default()
        }
    }

    fn ran(&mut self, sm: &Summary, run: &RunDir) -> Result<()> {
        self.reason = sm.reason;
        self.ticks_recorded = sm.ticks_recorded;
        self.deadline_misses = sm.deadline_misses;
        self.wall_seconds = sm.wall_seconds;
        self.faults = sm.recovery.len() as u32;
        self.heal_ticks_max = sm
            .recovery
            .iter()
            .map(|f| f.heal_ticks)
            .collect::<Option<Vec<u64>>>()
            .and_then(|h| h.into_iter().max());
        let r = RecoveryStats::of(&sm.recovery);
        (self.fault_min_connected, self.fault_lost_max) = (r.min_connected_min, r.lost_max);
        let metrics = run.metrics();
        let progress = read_progress(&metrics).map(|m| {
            if !m.is_empty() {
                self.measure(&m);
                self.final_alive = sm.r#final.map_or(0, |f| f.alive);
            }
        });
        let contacts = read_contacts(&metrics)
            .map(|(near, least)| (self.near_contacts, self.min_distance) = (near, least));
        progress.and(contacts)
    }

    fn reason(&self) -> Reason {
        self.reason
    }
}

/// The runs of one part of a grid (all of it, unsharded) as a batch, with its progress
/// bar weighted by robots × ticks.
struct Sweep<'a> {
    grid: &'a Grid,
    shard: Shard,
    /// Whether `--shard` was given (the JSON file then names the part).
    sharded: bool,
    bar: indicatif::ProgressBar,
}

/// The work of a run for the progress bar: robot-ticks.
fn work(s: &Scenario) -> u64 {
    u64::from(s.robots).saturating_mul(s.steps.saturating_add(1))
}

impl<'a> Sweep<'a> {
    fn new(grid: &'a Grid, shard: Shard, sharded: bool) -> Self {
        let n = shard.len(grid.len());
        let total_work: u64 = (0..n)
            .map(|k| {
                let robots = grid.sets[shard.grid_index(k) / grid.per_set()].1;
                u64::from(robots).saturating_mul(grid.plan.base.steps.saturating_add(1))
            })
            .fold(0, u64::saturating_add);
        let bar = indicatif::ProgressBar::new(total_work);
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{elapsed_precise} [{bar:40}] {msg}, {percent}% of the work, about {eta} left",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
        bar.set_message(format!("0/{n} runs"));
        Self {
            grid,
            shard,
            sharded,
            bar,
        }
    }
}

impl Batch for Sweep<'_> {
    type Row = Row;
    const JSON: &'static str = BatchDir::SWEEP_JSON;

    fn runs(&self) -> usize {
        self.shard.len(self.grid.len())
    }

    fn job(&self, k: usize) -> Job {
        self.grid.job(self.shard.grid_index(k))
    }

    fn finished(&self, k: usize, job: &Job, _: &Row, note: Option<&str>) {
        if let Some(note) = note {
            self.bar.println(format!("supervisor sweep: {note}"));
        }
        self.bar.set_message(format!("{k}/{} runs", self.runs()));
        self.bar.inc(work(&job.scenario));
    }

    fn all_finished(&self) {
        self.bar.finish_and_clear();
    }

    fn write_tables(&self, dir: &Path, rows: &[Row]) -> Result<()> {
        write_sweep_csv(dir, rows)?;
        write_means_csv(dir, rows)
    }

    fn json(&self, t: &Totals) -> Vec<(&'static str, String)> {
        // The command as sweeps have always written it: `", "` between the arguments.
        let command: Vec<String> = std::env::args()
            .map(|a| serde_json::to_string(&a).unwrap_or_else(|_| "\"\"".into()))
            .collect();
        let mut fields = vec![
            ("command", format!("[{}]", command.join(", "))),
            ("jobs", t.workers.to_string()),
        ];
        if self.sharded {
            fields.push(("shard", format!("\"{}\"", self.shard)));
        }
        fields.extend([
            ("runs_in_grid", self.grid.len().to_string()),
            ("runs_planned", t.planned.to_string()),
            ("runs_recorded", t.recorded.to_string()),
            ("runs_completed", t.completed.to_string()),
            ("interrupted", t.interrupted.to_string()),
            ("fixed_layouts", "true".into()),
            ("wall_seconds", format!("{:.3}", t.wall_seconds)),
            ("grid", self.grid.plan.identity().to_string()),
        ]);
        fields
    }

    fn draw(&self, dir: &Path, rows: &[Row]) -> Result<Vec<PathBuf>> {
        crate::lab::plot::draw_rows(dir, rows)
    }
}

/// Runs a sweep; returns the exit code: 0 when every run completed, 130 when stopped by
/// a signal, 1 when some run failed.
pub fn main(args: &SweepArgs, stop: &AtomicBool) -> anyhow::Result<u8> {
    if let Some(SweepCommand::Merge(m)) = &args.command {
        return super::shard::merge(m);
    }
    let plan = plan(args)?;
    let shard = args.shard.unwrap_or(Shard::WHOLE);
    let grid = grid(&plan, stop)?;
    if stop.load(Ordering::Relaxed) {
        eprintln!("supervisor sweep: interrupted while planning; nothing was started");
        return Ok(130);
    }
    if args.shard.is_some() && shard.index > grid.len() {
        return Err(crate::usage::UsageError(format!(
            "--shard {shard}: the grid has {}, so part {} would be empty; split it into at \
             most {} parts; nothing was written",
            super::count(grid.len(), "run", "runs"),
            shard.index,
            grid.len().max(1)
        ))
        .into());
    }
    let dir = super::batch::plan::prepare(&plan.base, &plan.out)?;
    let sweep = Sweep::new(&grid, shard, args.shard.is_some());
    let ran = pipeline::run(
        &sweep,
        &dir,
        plan.jobs,
        args.bin_dir.as_deref(),
        args.no_plots,
        stop,
    )?;
    let t = ran.totals;
    say!(
        "{} of {} recorded ({} completed{}{}) in {:.1} s with {} at a time; results in {}{}",
        t.recorded,
        super::count(t.planned, "run", "runs"),
        t.completed,
        if t.failed > 0 {
            format!(", {} failed", t.failed)
        } else {
            String::new()
        },
        if t.interrupted { ", interrupted" } else { "" },
        t.wall_seconds,
        t.workers,
        dir.display(),
        ran.plot_note
    );
    Ok(t.exit_code())
}

#[cfg(test)]
mod tests;
