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
//! written in the `layout_seed` column. Should the scenario gain a field `placement.seed`
//! (the layout's seed, independent of the run seed), the sweep uses it by itself: it then
//! sets `placement.seed = S` so that the three repetitions of a placement share one layout
//! and differ only by the run seed (see [`layout_seed_supported`]). The same seeds are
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
//! `DIR/sweep.csv` has one row per run that was started (see [`COLUMNS`]);
//! `DIR/means.csv` aggregates the completed runs of each parameter set;
//! `DIR/sweep.json` the command, the grid size and the wall time; `DIR/plots/` the figures
//! ([`crate::lab::plot`]).
//!
//! # Definitions
//!
//! - **time to stabilise** ([`time_to_stabilise`]): the first recorded tick from which on
//!   both `connected` and `subswarms` keep exactly their final values up to the last
//!   recorded tick. A swarm that never changes has 0; one still changing at the end has
//!   the last tick. No tolerance: both are small integers, and a ±1 flicker is exactly the
//!   unrest the thesis calls "never stabilises".
//! - **time to settle** ([`time_to_settle`]): the same with a tolerance of ±1 on
//!   `connected` (sub-swarms still exact): the first tick from which on `connected` stays
//!   within one robot of its final value and `subswarms` equals its final value. It
//!   ignores a single robot flickering across the radius, closer to reading a figure by
//!   eye ("stabilises at about the 150th time step").
//! - **mean speed** ([`mean_speed`]): final distance / final tick, in distance units per
//!   tick, where distance is the displacement of the live robots' centroid from tick 0
//!   (not the path length). The step length `d` (default 0.1) bounds it.
//! - **faults**, **heal_ticks_max**: the run's `summary.json` `recovery` entries and the
//!   longest self-heal time among them (empty when none, or one never healed).

use super::shard::{grid_identity, MergeArgs, Shard};
use crate::run::execute;
use crate::usage::UsageError;
use anyhow::{Context, Result};
use clap::Args;
use shared::scenario::{Algorithm, Noise, Scenario, Transport};
use std::collections::{BTreeMap, HashSet};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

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
/// The longest list `--sizes`, `--alphas` or `--betas` may expand to.
pub const MAX_LIST: usize = 10_000;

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

fn parse_from_str<T: FromStr<Err = String>>(s: &str) -> Result<T, String> {
    s.parse::<T>()
}

/// A comma-separated list of numbers and inclusive ranges, e.g. `1,2,5` or `1-15` or
/// `1-3,8`: in the order given, duplicates dropped.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct NumList(pub Vec<u32>);

impl FromStr for NumList {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        parse_list(s).map(NumList)
    }
}

/// Parses a [`NumList`].
pub fn parse_list(s: &str) -> Result<Vec<u32>, String> {
    let hint = "a comma-separated list of numbers or ranges, e.g. 1,2,5 or 1-15";
    let num = |t: &str| {
        t.trim()
            .parse::<u32>()
            .map_err(|_| format!("{:?} is not a whole number ≥ 0 (expected {hint})", t.trim()))
    };
    let mut out = Vec::new();
    let mut seen = HashSet::new();
    for item in s.split(',') {
        let item = item.trim();
        if item.is_empty() {
            return Err(format!("{s:?} has an empty item (expected {hint})"));
        }
        let (a, b) = match item.split_once('-') {
            Some((a, b)) => (num(a)?, num(b)?),
            None => {
                let v = num(item)?;
                (v, v)
            }
        };
        if a > b {
            return Err(format!("range {item:?} runs backwards (write {b}-{a})"));
        }
        if (b - a) as usize >= MAX_LIST || out.len() + (b - a) as usize >= MAX_LIST {
            return Err(format!("{s:?} has more than {MAX_LIST} values"));
        }
        for v in a..=b {
            if seen.insert(v) {
                out.push(v);
            }
        }
    }
    Ok(out)
}

/// A comma-separated list of algorithm names, duplicates dropped.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct AlgorithmList(pub Vec<Algorithm>);

impl FromStr for AlgorithmList {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let mut out = Vec::new();
        for item in s.split(',') {
            let a: Algorithm = item
                .trim()
                .parse()
                .map_err(|e| format!("{:?} is not an algorithm: {e}", item.trim()))?;
            if a.python().is_some() {
                return Err(format!(
                    "{:?}: a sweep takes built-in algorithms; run a Python controller with `supervisor run`",
                    item.trim()
                ));
            }
            if !out.contains(&a) {
                out.push(a);
            }
        }
        Ok(Self(out))
    }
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

/// The seed of run (placement `p`, repetition `k`): `base + p·repetitions + k`, wrapping.
pub fn run_seed(base: u64, p: u32, k: u32, repetitions: u32) -> u64 {
    base.wrapping_add(u64::from(p) * u64::from(repetitions) + u64::from(k))
}

/// `s` with `placement.seed = layout_seed`, if the scenario type has that field (it makes
/// the layout independent of the run seed); `None` while it does not.
pub fn with_layout_seed(s: &Scenario, layout_seed: u64) -> Option<Scenario> {
    let mut table = toml::Table::try_from(s).ok()?;
    let seed = i64::try_from(layout_seed).ok()?;
    table
        .get_mut("placement")?
        .as_table_mut()?
        .insert("seed".into(), toml::Value::Integer(seed));
    let text = toml::to_string(&table).ok()?;
    Scenario::from_toml(&text).ok()
}

/// Whether the scenario can fix a layout independently of the run seed (`placement.seed`).
pub fn layout_seed_supported() -> bool {
    with_layout_seed(&Scenario::default(), 1).is_some()
}

/// The columns of `sweep.csv`, in order.
pub const COLUMNS: [&str; 32] = [
    "algorithm",
    "robots",
    "alpha",
    "beta",
    "placement",
    "repetition",
    "seed",
    "layout_seed",
    "steps",
    "noise",
    "collision_avoidance",
    "transport",
    "reason",
    "ticks_recorded",
    "final_tick",
    "final_alive",
    "final_subswarms",
    "final_connected",
    "final_distance",
    "max_subswarms",
    "min_connected",
    "time_to_stabilise",
    "time_to_settle",
    "mean_speed",
    "deadline_misses",
    "wall_seconds",
    "dir",
    "variant",
    "near_contacts",
    "min_distance",
    "faults",
    "heal_ticks_max",
];

/// One run of the grid.
#[derive(Clone, Debug)]
pub struct Job {
    /// Folder name under `runs/`.
    pub name: String,
    /// Placement index.
    pub placement: u32,
    /// Repetition index.
    pub repetition: u32,
    /// The seed the layout was drawn from.
    pub layout_seed: u64,
    /// The scenario, validated, `out` set.
    pub scenario: Scenario,
}

/// One row of `sweep.csv`.
#[derive(Clone, Debug, Default, PartialEq)]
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
    /// `completed`, `interrupted`, `medium-died`, `shared-memory-damaged` or `error`.
    pub reason: String,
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
    pub final_distance: f64,
    /// Most sub-swarms at any tick.
    pub max_subswarms: u32,
    /// Fewest connected robots at any tick.
    pub min_connected: u32,
    /// See [`time_to_stabilise`]; empty when nothing was recorded.
    pub time_to_stabilise: Option<u64>,
    /// See [`time_to_settle`]; empty when nothing was recorded.
    pub time_to_settle: Option<u64>,
    /// See [`mean_speed`].
    pub mean_speed: f64,
    /// Deadline misses over the run.
    pub deadline_misses: u64,
    /// Wall time of the run, s.
    pub wall_seconds: f64,
    /// The run's folder, relative to the sweep folder.
    pub dir: String,
    /// The improved algorithm's variant (`thesis` or `robust`).
    pub variant: String,
    /// Near contacts summed over the recorded ticks (pair-ticks; see `metrics.csv`).
    pub near_contacts: u64,
    /// The smallest distance between two live robots at any recorded tick; `None` when
    /// no two were ever within `r`.
    pub min_distance: Option<f64>,
    /// Faults of the run (`summary.json`'s `recovery` entries).
    pub faults: u32,
    /// The longest self-heal time over them; `None` when there was none or one never
    /// healed.
    pub heal_ticks_max: Option<u64>,
}

impl Row {
    fn record(&self) -> Vec<String> {
        vec![
            self.algorithm.clone(),
            self.robots.to_string(),
            self.alpha.to_string(),
            self.beta.to_string(),
            self.placement.to_string(),
            self.repetition.to_string(),
            self.seed.to_string(),
            self.layout_seed.to_string(),
            self.steps.to_string(),
            self.noise.clone(),
            self.collision_avoidance.clone(),
            self.transport.clone(),
            self.reason.clone(),
            self.ticks_recorded.to_string(),
            self.final_tick.to_string(),
            self.final_alive.to_string(),
            self.final_subswarms.to_string(),
            self.final_connected.to_string(),
            self.final_distance.to_string(),
            self.max_subswarms.to_string(),
            self.min_connected.to_string(),
            self.time_to_stabilise
                .map_or(String::new(), |t| t.to_string()),
            self.time_to_settle.map_or(String::new(), |t| t.to_string()),
            self.mean_speed.to_string(),
            self.deadline_misses.to_string(),
            format!("{:.3}", self.wall_seconds),
            self.dir.clone(),
            self.variant.clone(),
            self.near_contacts.to_string(),
            self.min_distance.map_or(String::new(), |d| d.to_string()),
            self.faults.to_string(),
            self.heal_ticks_max.map_or(String::new(), |t| t.to_string()),
        ]
    }
}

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

fn usage(msg: impl Into<String>) -> UsageError {
    UsageError(msg.into())
}

/// The flag a scenario field is set by in a sweep (the settings table says which).
fn flag_of(field: &str) -> String {
    shared::scenario::settings::setting(field)
        .and_then(|s| s.sweep)
        .map_or_else(|| format!("--config (field {field})"), str::to_string)
}

/// Resolves the flags (and the base scenario file) into a plan; nothing is started.
pub fn plan(args: &SweepArgs) -> Result<Plan, UsageError> {
    let (mut base, keys) = match &args.config {
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .map_err(|e| usage(format!("--config {}: {e}", p.display())))?;
            let s = Scenario::from_toml(&text)
                .map_err(|e| usage(format!("--config {}: {e}", p.display())))?;
            let keys: HashSet<String> = toml::from_str::<toml::Table>(&text)
                .map(|t| t.keys().cloned().collect())
                .unwrap_or_default();
            (s, keys)
        }
        None => (Scenario::default(), HashSet::new()),
    };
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
        return Err(usage(format!(
            "--sizes: {n} robots is not a swarm (sizes ≥ 1)"
        )));
    }
    if alphas.contains(&0) {
        return Err(usage("--alphas: α = 0 is not allowed (α ≥ 1)"));
    }
    if betas.contains(&0) {
        return Err(usage("--betas: β = 0 is not allowed (β ≥ 1)"));
    }
    let placements = args.placements.unwrap_or(DEFAULT_PLACEMENTS);
    if placements == 0 {
        return Err(usage("--placements: must be at least 1"));
    }
    let repetitions = args.repetitions.unwrap_or(DEFAULT_REPETITIONS);
    if repetitions == 0 {
        return Err(usage("--repetitions: must be at least 1"));
    }
    let jobs = match args.jobs {
        Some(0) => return Err(usage("--jobs: must be at least 1")),
        Some(j) => j,
        None => std::thread::available_parallelism().map_or(1, |n| n.get()),
    };
    let out = args.out.clone().unwrap_or_else(|| {
        PathBuf::from("runs").join(format!(
            "sweep-{}-{:04x}",
            crate::observe::output::local_stamp(),
            rand::random::<u16>()
        ))
    });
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
    fixed_layouts: bool,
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
        s.out = Some(p.out.join("runs").join(&name));
        let (scenario, layout_seed) = match self
            .fixed_layouts
            .then(|| with_layout_seed(&s, p.seed))
            .flatten()
        {
            Some(fixed) => (fixed, p.seed),
            None => (s, seed),
        };
        Job {
            name,
            placement,
            repetition,
            layout_seed,
            scenario,
        }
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
        return Err(usage(format!(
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
        fixed_layouts: layout_seed_supported(),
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
        let job = g.job(set * g.per_set());
        if job.scenario.has_python() {
            return Err(usage(format!("{}: a sweep takes built-in algorithms; run a Python controller with `supervisor run`", job.name)));
        }
        job.scenario
            .validate()
            .map_err(|e| usage(format!("{}: {e} [flag {}]", job.name, flag_of(&e.field))))?;
    }
    Ok(g)
}

/// The error for a batch past [`MAX_RUNS`](crate::lab::MAX_RUNS): its size as the product
/// of its `factors` (count, what and which flag), naming the flags that multiply past it.
pub(crate) fn too_many_runs(what: &str, runs: u128, factors: &[(u128, &str)]) -> UsageError {
    let product = factors
        .iter()
        .map(|(n, name)| format!("{n} {name}"))
        .collect::<Vec<_>>()
        .join(" × ");
    let largest = factors
        .iter()
        .max_by_key(|(n, _)| *n)
        .map_or("", |(_, name)| name);
    usage(format!(
        "the {what} would be {runs} runs ({product}), more than the {} runs one {what} may plan; lower {}",
        crate::lab::MAX_RUNS,
        largest
            .split_once('(')
            .map_or(largest, |(_, f)| f.trim_end_matches(')'))
    ))
}

/// `(tick, connected, subswarms, distance)` of every row of a run's `metrics.csv`.
pub fn read_metrics(path: &Path) -> Result<Vec<(u64, u32, u32, f64)>> {
    let (mut r, [t, c, s, d]) =
        super::open_csv(path, ["tick", "connected", "subswarms", "distance"])?;
    let mut out = Vec::new();
    for rec in r.records() {
        let rec = rec.with_context(|| format!("reading {}", path.display()))?;
        let f = |i: usize| rec.get(i).unwrap_or("");
        out.push((
            f(t).parse()
                .with_context(|| format!("{}: bad tick", path.display()))?,
            f(c).parse()
                .with_context(|| format!("{}: bad connected", path.display()))?,
            f(s).parse()
                .with_context(|| format!("{}: bad subswarms", path.display()))?,
            f(d).parse()
                .with_context(|| format!("{}: bad distance", path.display()))?,
        ));
    }
    Ok(out)
}

/// The near contacts summed over every row of a run's `metrics.csv` and the smallest
/// `min_distance` of any row.
pub fn read_contacts(path: &Path) -> Result<(u64, Option<f64>)> {
    let (mut r, [n, m]) = super::open_csv(path, ["near_contacts", "min_distance"])?;
    let (mut sum, mut least) = (0u64, None::<f64>);
    for rec in r.records() {
        let rec = rec.with_context(|| format!("reading {}", path.display()))?;
        let near: u64 = rec
            .get(n)
            .unwrap_or("")
            .parse()
            .with_context(|| format!("{}: bad near_contacts", path.display()))?;
        sum += near;
        let d = rec.get(m).unwrap_or("");
        if !d.is_empty() {
            let d: f64 = d
                .parse()
                .with_context(|| format!("{}: bad min_distance", path.display()))?;
            least = Some(least.map_or(d, |l| l.min(d)));
        }
    }
    Ok((sum, least))
}

fn row_for(job: &Job, sweep_dir: &Path) -> Row {
    let s = &job.scenario;
    Row {
        algorithm: s.algorithm.to_string(),
        robots: s.robots,
        alpha: s.alpha,
        beta: s.beta,
        placement: job.placement,
        repetition: job.repetition,
        seed: s.seed,
        layout_seed: job.layout_seed,
        steps: s.steps,
        noise: s.noise.to_string(),
        collision_avoidance: if s.collision_avoidance { "on" } else { "off" }.into(),
        transport: s.transport.to_string(),
        variant: s.variant.to_string(),
        dir: s
            .out
            .as_deref()
            .and_then(|d| d.strip_prefix(sweep_dir).ok())
            .map_or(String::new(), |d| d.to_string_lossy().into_owned()),
        ..Row::default()
    }
}

/// Runs one job; never fails (a failure is the row's `reason`).
fn run_job(
    job: &Job,
    sweep_dir: &Path,
    bin_dir: Option<&Path>,
    stop: &AtomicBool,
) -> (Row, Option<String>) {
    let mut row = row_for(job, sweep_dir);
    let dir = job.scenario.out.clone().unwrap_or_default();
    let outcome = std::fs::create_dir_all(&dir)
        .with_context(|| format!("creating {}", dir.display()))
        .and_then(|_| execute(&job.scenario, &dir, bin_dir, stop));
    let o = match outcome {
        Ok(o) => o,
        Err(e) => {
            row.reason = "error".into();
            return (row, Some(format!("{}: {e:#}", job.name)));
        }
    };
    let sm = &o.summary;
    row.reason = sm.reason.clone();
    row.ticks_recorded = sm.ticks_recorded;
    row.deadline_misses = sm.deadline_misses;
    row.wall_seconds = sm.wall_seconds;
    row.faults = sm.recovery.len() as u32;
    row.heal_ticks_max = sm
        .recovery
        .iter()
        .map(|f| f.heal_ticks)
        .collect::<Option<Vec<u64>>>()
        .and_then(|h| h.into_iter().max());
    let mut note = sm
        .detail
        .clone()
        .map(|d| format!("{}: {} ({d})", job.name, sm.reason));
    match read_metrics(&dir.join("metrics.csv")) {
        Ok(m) if !m.is_empty() => {
            let last = m[m.len() - 1];
            row.final_tick = last.0;
            row.final_connected = last.1;
            row.final_subswarms = last.2;
            row.final_distance = last.3;
            row.final_alive = sm.r#final.map_or(0, |f| f.alive);
            row.max_subswarms = m.iter().map(|r| r.2).max().unwrap_or(0);
            row.min_connected = m.iter().map(|r| r.1).min().unwrap_or(0);
            let cs: Vec<(u64, u32, u32)> = m.iter().map(|r| (r.0, r.1, r.2)).collect();
            row.time_to_stabilise = time_to_stabilise(&cs);
            row.time_to_settle = time_to_settle(&cs);
            row.mean_speed = mean_speed(last.3, last.0);
        }
        Ok(_) => {}
        Err(e) => {
            note.get_or_insert(format!("{}: {e:#}", job.name));
        }
    }
    match read_contacts(&dir.join("metrics.csv")) {
        Ok((near, least)) => (row.near_contacts, row.min_distance) = (near, least),
        Err(e) => {
            note.get_or_insert(format!("{}: {e:#}", job.name));
        }
    }
    (row, note)
}

/// Writes `rows` as `sweep.csv` into `dir` (atomically: write, then rename).
pub fn write_sweep_csv(dir: &Path, rows: &[Row]) -> Result<()> {
    let tmp = dir.join(".sweep.csv.tmp");
    {
        let mut w = csv::Writer::from_path(&tmp).context("writing sweep.csv")?;
        w.write_record(COLUMNS)?;
        for r in rows {
            w.write_record(r.record())?;
        }
        w.flush()?;
    }
    std::fs::rename(&tmp, dir.join("sweep.csv")).context("writing sweep.csv")
}

/// Columns of `means.csv`.
pub const MEANS_COLUMNS: [&str; 26] = [
    "algorithm",
    "robots",
    "alpha",
    "beta",
    "noise",
    "collision_avoidance",
    "steps",
    "runs",
    "final_subswarms_mean",
    "final_subswarms_min",
    "final_subswarms_max",
    "final_connected_mean",
    "final_connected_min",
    "final_connected_max",
    "time_to_stabilise_mean",
    "time_to_stabilise_min",
    "time_to_stabilise_max",
    "time_to_settle_mean",
    "time_to_settle_min",
    "time_to_settle_max",
    "final_distance_mean",
    "mean_speed_mean",
    "max_subswarms_max",
    "variant",
    "near_contacts_per_robot_tick_mean",
    "min_distance_min",
];

/// Writes `means.csv`: per parameter set, the completed runs' mean, min and max.
pub fn write_means_csv(dir: &Path, rows: &[Row]) -> Result<()> {
    type Key = (String, u32, u32, u32, String, String, u64, String);
    let mut groups: BTreeMap<Key, Vec<&Row>> = BTreeMap::new();
    let order: Vec<Key> = {
        let mut seen = HashSet::new();
        let mut v = Vec::new();
        for r in rows.iter().filter(|r| r.reason == "completed") {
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
                v.push(k.clone());
            }
            groups.entry(k).or_default().push(r);
        }
        v
    };
    let tmp = dir.join(".means.csv.tmp");
    {
        let mut w = csv::Writer::from_path(&tmp).context("writing means.csv")?;
        w.write_record(MEANS_COLUMNS)?;
        for k in order {
            let g = &groups[&k];
            let stats = |f: &dyn Fn(&Row) -> f64| {
                let v: Vec<f64> = g.iter().map(|r| f(r)).collect();
                let mean = v.iter().sum::<f64>() / v.len() as f64;
                let min = v.iter().cloned().fold(f64::INFINITY, f64::min);
                let max = v.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
                (mean, min, max)
            };
            let sub = stats(&|r| f64::from(r.final_subswarms));
            let con = stats(&|r| f64::from(r.final_connected));
            let tts = stats(&|r| r.time_to_stabilise.unwrap_or(r.final_tick) as f64);
            let settle = stats(&|r| r.time_to_settle.unwrap_or(r.final_tick) as f64);
            let dist = stats(&|r| r.final_distance);
            let speed = stats(&|r| r.mean_speed);
            let maxsub = stats(&|r| f64::from(r.max_subswarms));
            // Pair-ticks per robot-tick: near contacts over robots × recorded ticks.
            let near = stats(&|r| {
                r.near_contacts as f64 / (f64::from(r.robots) * r.ticks_recorded.max(1) as f64)
            });
            let least = g
                .iter()
                .filter_map(|r| r.min_distance)
                .fold(None::<f64>, |m, d| Some(m.map_or(d, |m| m.min(d))));
            let f = |v: f64| format!("{v:.3}");
            w.write_record([
                k.0.clone(),
                k.1.to_string(),
                k.2.to_string(),
                k.3.to_string(),
                k.4.clone(),
                k.5.clone(),
                k.6.to_string(),
                g.len().to_string(),
                f(sub.0),
                f(sub.1),
                f(sub.2),
                f(con.0),
                f(con.1),
                f(con.2),
                f(tts.0),
                f(tts.1),
                f(tts.2),
                f(settle.0),
                f(settle.1),
                f(settle.2),
                f(dist.0),
                format!("{:.5}", speed.0),
                f(maxsub.2),
                k.7.clone(),
                format!("{:.6}", near.0),
                least.map_or(String::new(), |d| format!("{d:.4}")),
            ])?;
        }
        w.flush()?;
    }
    std::fs::rename(&tmp, dir.join("means.csv")).context("writing means.csv")
}

fn json_escape(s: &str) -> String {
    serde_json::to_string(s).unwrap_or_else(|_| "\"\"".into())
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
    let mut marker = plan.base.clone();
    marker.out = Some(plan.out.clone());
    let dir = crate::observe::output::prepare_out(&marker)?;
    let started = Instant::now();
    let n = shard.len(grid.len());
    let total_work: u64 = (0..n)
        .map(|k| {
            let robots = grid.sets[shard.grid_index(k) / grid.per_set()].1;
            u64::from(robots).saturating_mul(plan.base.steps.saturating_add(1))
        })
        .fold(0, u64::saturating_add);
    let pb = indicatif::ProgressBar::new(total_work);
    pb.set_style(
        indicatif::ProgressStyle::with_template(
            "{elapsed_precise} [{bar:40}] {msg}, {percent}% of the work, about {eta} left",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    pb.set_message(format!("0/{n} runs"));
    let workers = plan.jobs.min(n).max(1);
    let results = crate::lab::pool::run_all(
        n,
        workers,
        stop,
        |k| grid.job(shard.grid_index(k)),
        |job| run_job(job, &dir, args.bin_dir.as_deref(), stop),
        |k, job, (_, note)| {
            if let Some(note) = note {
                pb.println(format!("supervisor sweep: {note}"));
            }
            pb.set_message(format!("{k}/{n} runs"));
            pb.inc(
                u64::from(job.scenario.robots).saturating_mul(job.scenario.steps.saturating_add(1)),
            );
        },
    )?;
    pb.finish_and_clear();
    let rows: Vec<Row> = results.into_iter().flatten().map(|(row, _)| row).collect();
    let wall = started.elapsed().as_secs_f64();
    write_sweep_csv(&dir, &rows)?;
    write_means_csv(&dir, &rows)?;
    let completed = rows.iter().filter(|r| r.reason == "completed").count();
    let failed = rows
        .iter()
        .filter(|r| r.reason != "completed" && r.reason != "interrupted")
        .count();
    let interrupted = stop.load(Ordering::Relaxed);
    let argv: Vec<String> = std::env::args().collect();
    let mut json = String::from("{\n");
    let _ = writeln!(
        json,
        "  \"command\": [{}],",
        argv.iter()
            .map(|a| json_escape(a))
            .collect::<Vec<_>>()
            .join(", ")
    );
    let _ = writeln!(json, "  \"jobs\": {workers},");
    if args.shard.is_some() {
        let _ = writeln!(json, "  \"shard\": \"{shard}\",");
    }
    let _ = writeln!(json, "  \"runs_in_grid\": {},", grid.len());
    let _ = writeln!(json, "  \"runs_planned\": {n},");
    let _ = writeln!(json, "  \"runs_recorded\": {},", rows.len());
    let _ = writeln!(json, "  \"runs_completed\": {completed},");
    let _ = writeln!(json, "  \"interrupted\": {interrupted},");
    let _ = writeln!(json, "  \"fixed_layouts\": {},", layout_seed_supported());
    let _ = writeln!(json, "  \"wall_seconds\": {wall:.3},");
    let _ = writeln!(json, "  \"grid\": {}", grid_identity(&plan));
    json.push_str("}\n");
    std::fs::write(dir.join("sweep.json"), json).context("writing sweep.json")?;
    let mut plot_note = String::new();
    if !args.no_plots && completed > 0 {
        match crate::lab::plot::draw_folder(&dir) {
            Ok(files) => {
                plot_note = format!(
                    "; {} plot files in {}",
                    files.len(),
                    dir.join("plots").display()
                )
            }
            Err(e) => {
                eprintln!("supervisor sweep: drawing the plots failed: {e:#}");
                return Ok(1);
            }
        }
    }
    println!(
        "{} of {} recorded ({completed} completed{}{}) in {wall:.1} s with {workers} at a time; results in {}{plot_note}",
        rows.len(),
        super::count(n, "run", "runs"),
        if failed > 0 { format!(", {failed} failed") } else { String::new() },
        if interrupted { ", interrupted" } else { "" },
        dir.display()
    );
    Ok(if interrupted {
        130
    } else if failed > 0 || completed < n {
        1
    } else {
        0
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lists_take_numbers_and_ranges_in_order_without_duplicates() {
        assert_eq!(parse_list("1,2,5").unwrap(), vec![1, 2, 5]);
        assert_eq!(parse_list("1-4").unwrap(), vec![1, 2, 3, 4]);
        assert_eq!(parse_list(" 8 , 20 ").unwrap(), vec![8, 20]);
        assert_eq!(
            parse_list("10-12,1,11,3-3").unwrap(),
            vec![10, 11, 12, 1, 3]
        );
        assert_eq!(parse_list("7").unwrap(), vec![7]);
        for bad in [
            "", "1,,2", "a", "1-", "-3", "5-2", "1.5", "1-2-3", "0-100000",
        ] {
            assert!(parse_list(bad).is_err(), "{bad:?} should be rejected");
        }
        assert!(parse_list("5-2").unwrap_err().contains("backwards"));
        let a: AlgorithmList = "alpha,improved,alpha-grid".parse().unwrap();
        assert_eq!(a.0, vec![Algorithm::Alpha, Algorithm::Improved]);
        assert!("alpha,gamma"
            .parse::<AlgorithmList>()
            .unwrap_err()
            .contains("gamma"));
    }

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

    #[test]
    fn the_default_grid_is_the_thesis_protocol() {
        let p = plan(&SweepArgs {
            out: Some(PathBuf::from("/nonexistent/x")),
            ..Default::default()
        })
        .unwrap();
        assert_eq!(p.base.steps, DEFAULT_STEPS);
        assert_eq!(p.base.transport, Transport::Inproc);
        let g = grid(&p, &AtomicBool::new(false)).unwrap();
        let jobs: Vec<Job> = (0..g.len()).map(|i| g.job(i)).collect();
        // alpha and improved: α 1-7 at 8 robots, 1-15 at 20; beta: β 1, 2 at both sizes.
        assert_eq!(jobs.len(), (2 * (7 + 15) + 2 * 2) * 9);
        let names: HashSet<&str> = jobs.iter().map(|j| j.name.as_str()).collect();
        assert_eq!(names.len(), jobs.len(), "run folders are unique");
        assert!(jobs
            .iter()
            .all(|j| j.scenario.alpha < j.scenario.robots && j.scenario.beta < j.scenario.robots));
        assert!(jobs
            .iter()
            .filter(|j| j.scenario.algorithm == Algorithm::Beta)
            .all(|j| j.scenario.alpha == 1));
        let seeds: Vec<u64> = jobs[..9].iter().map(|j| j.scenario.seed).collect();
        assert_eq!(seeds, (1..=9).collect::<Vec<_>>());
        assert_eq!(
            (
                jobs[4].placement,
                jobs[4].repetition,
                jobs[4].scenario.placement.index
            ),
            (1, 1, 1)
        );
    }

    #[test]
    fn repetitions_share_a_layout_when_the_scenario_allows_it_and_differ_by_seed() {
        let p = plan(&SweepArgs {
            algorithms: Some(AlgorithmList(vec![Algorithm::Improved])),
            sizes: Some(NumList(vec![8])),
            alphas: Some(NumList(vec![1])),
            out: Some(PathBuf::from("/nonexistent/x")),
            ..Default::default()
        })
        .unwrap();
        let g = grid(&p, &AtomicBool::new(false)).unwrap();
        let jobs: Vec<Job> = (0..g.len()).map(|i| g.job(i)).collect();
        let place = |j: &Job| crate::scenario::placement::place(&j.scenario);
        let (a, b) = (&jobs[0], &jobs[1]);
        assert_eq!((a.placement, b.placement), (0, 0));
        assert_ne!(
            a.scenario.seed, b.scenario.seed,
            "repetitions differ by seed"
        );
        if layout_seed_supported() {
            let pos =
                |v: Vec<(f64, f64, f64)>| v.into_iter().map(|(x, y, _)| (x, y)).collect::<Vec<_>>();
            assert_eq!(pos(place(a)), pos(place(b)), "one layout per placement");
            assert_eq!(a.layout_seed, b.layout_seed);
        } else {
            assert_ne!(place(a), place(b));
            assert_eq!(a.layout_seed, a.scenario.seed);
        }
        assert_ne!(place(a), place(&jobs[3]), "placements differ");
    }

    #[test]
    fn bad_values_name_their_flag() {
        let base = || SweepArgs {
            out: Some(PathBuf::from("/nonexistent/x")),
            ..Default::default()
        };
        let err = |a: SweepArgs| {
            plan(&a)
                .and_then(|p| grid(&p, &AtomicBool::new(false)))
                .unwrap_err()
                .0
        };
        assert!(err(SweepArgs {
            alphas: Some(NumList(vec![0])),
            ..base()
        })
        .contains("--alphas"));
        assert!(err(SweepArgs {
            sizes: Some(NumList(vec![0])),
            ..base()
        })
        .contains("--sizes"));
        assert!(err(SweepArgs {
            jobs: Some(0),
            ..base()
        })
        .contains("--jobs"));
        assert!(err(SweepArgs {
            placements: Some(0),
            ..base()
        })
        .contains("--placements"));
        assert!(err(SweepArgs {
            repetitions: Some(0),
            ..base()
        })
        .contains("--repetitions"));
        assert!(err(SweepArgs {
            sizes: Some(NumList(vec![3])),
            alphas: Some(NumList(vec![5])),
            algorithms: Some(AlgorithmList(vec![Algorithm::Improved])),
            ..base()
        })
        .contains("--alphas"));
        assert!(err(SweepArgs {
            transport: Some(Transport::Matrix),
            algorithms: Some(AlgorithmList(vec![Algorithm::Improved])),
            ..base()
        })
        .contains("--transport"));
        assert!(err(SweepArgs {
            steps: Some(200_000_000),
            ..base()
        })
        .contains("--steps"));
    }

    #[test]
    fn a_grid_past_the_run_limit_is_refused_naming_the_flags_that_multiply_it() {
        let big = |placements, repetitions| SweepArgs {
            placements: Some(placements),
            repetitions: Some(repetitions),
            out: Some(PathBuf::from("/nonexistent/x")),
            ..Default::default()
        };
        let e = grid(&plan(&big(u32::MAX, 3)).unwrap(), &AtomicBool::new(false))
            .unwrap_err()
            .0;
        assert!(
            e.contains("--placements")
                && e.contains("--repetitions")
                && e.contains(&crate::lab::MAX_RUNS.to_string()),
            "{e}"
        );
        assert!(e.contains("lower --placements"), "{e}");
        let e = grid(&plan(&big(3, u32::MAX)).unwrap(), &AtomicBool::new(false))
            .unwrap_err()
            .0;
        assert!(e.contains("lower --repetitions"), "{e}");
        // At the limit itself the grid is planned, and its runs are built one at a time.
        let one = SweepArgs {
            algorithms: Some(AlgorithmList(vec![Algorithm::Improved])),
            sizes: Some(NumList(vec![8])),
            alphas: Some(NumList(vec![1])),
            ..big(1, crate::lab::MAX_RUNS as u32)
        };
        let g = grid(&plan(&one).unwrap(), &AtomicBool::new(false)).unwrap();
        assert_eq!(g.len() as u64, crate::lab::MAX_RUNS);
        assert_eq!(
            g.job(g.len() - 1).repetition,
            crate::lab::MAX_RUNS as u32 - 1
        );
    }
}
