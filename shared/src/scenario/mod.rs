//! The run's configuration: every field has a default, a unit and a validated range.
//!
//! A scenario comes from a TOML file and/or command-line flags (flags win). Unknown keys
//! are rejected, and [`Scenario::validate`] names the field, the value and what is allowed.
//!
//! Each setting is declared once, in the [`settings!`](crate::settings) blocks below and in
//! [`timing`], [`Placement`] and [`crate::faults`]: its key, type, default, doc line and
//! flag; [`settings::table`] is every setting, from which the command line, its help, the
//! validator's plain ranges, the sweep and study hints and the defaults table of
//! `docs/run.md` are made. The rest, one idea a file:
//!
//! - [`algorithm`]: the controller a robot runs ([`Algorithm`]) and the mixed fleet's
//!   [`Override`]s;
//! - [`options`]: the settings that are one of a few names (Follow, transport, timing,
//!   CPU affinity), declared by `named_option!`;
//! - [`values`]: settings written as text with a syntax of their own (noise, control
//!   input, radio delay) and how a flag reads each type;
//! - [`timing`]: the settings of async runs;
//! - [`link`]: the radio's loss model ([`RadioLoss`]);
//! - [`hosts`]: robots on other machines and each one's share of the fleet;
//! - [`validate`](Scenario::validate): the ranges and the relations between fields;
//! - [`error`]: the error that names a field, and how a long value is shown in it.

mod algorithm;
pub(crate) mod error;
mod hosts;
mod link;
mod options;
pub mod rules;
pub mod settings;
mod timing;
mod validate;
mod values;

pub use crate::settings::OutOfType;
pub use algorithm::{Algorithm, Override, PythonController};
pub use error::{shown, ScenarioError};
pub use hosts::RemoteHost;
pub use link::{RadioLoss, GE_MIN_STEP, LOSS_ALLOWED};
pub use options::{
    Affinity, CpuLayout, FollowHeading, FollowPriority, FollowTiming, LoneTurn, Spawn,
};
pub use options::{Timing, Transport};
pub use timing::AsyncTiming;
pub use values::{parse_ms, ControlInput, Delay, DelayShape, Noise, RobotSet, ValueError};
pub use values::{DELAY_ALLOWED, NOISE_ALLOWED};

use crate::faults::FaultSchedule;
use crate::settings::{Allowed, File, Flag, Group, Syntax};
use rules::{
    Annulus, AvoidAgain, AvoidBroadcast, AvoidClosing, AvoidContact, AvoidUntil, BroadcastGap,
    MutualFollow, RangeEstimate, RangeSharing, RegainTurn, RuleChoices, Rules, Start, Vanished,
    Variant,
};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// The largest fleet of robot processes (transport iceoryx2) a scenario may ask for: one
/// pid each under a `kernel.pid_max` of 32,768 (the default), with room for what else
/// runs. File descriptors no longer bound it (port workers hold the medium's side of the
/// ports, 1,024 robots each); whether a machine holds a fleet is the supervisor's limits
/// check (memory, pids, descriptors). On a 24 GiB machine memory comes first, near 25,000
/// robots with Rust controllers (0.9 MiB each) or 3,500 with Python ones (6 MiB each).
pub const MAX_PROCESS_ROBOTS: u32 = 30_000;

/// The largest fleet a scenario may ask for.
pub const MAX_ROBOTS: u32 = 1_000_000;

/// Distances stay well inside f64: squared ranges (spatial queries, placement) must not
/// overflow to infinity, and every other length is below `radius`.
const MAX_DISTANCE: f64 = 1e9;

crate::settings::settings! {
    /// A whole run's configuration. Distances are in the thesis's unitless distance units.
    #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
    #[serde(deny_unknown_fields, default)]
    pub struct Scenario {
        robots: u32 = 20, "Number of robots"
            => Flag::new("N")
                .allowed(Allowed::Text(format!("1..={MAX_ROBOTS}; 1..={MAX_PROCESS_ROBOTS} with transport iceoryx2").into()))
                .sweep("--sizes")
                .study("--robots");
        steps: u64 = 500, "Steps to run; ticks 0..=T are recorded"
            => Flag::new("T").allowed(Allowed::Range(0.0, 1e8)).sweep("--steps").study("--steps");
        seed: u64 = 1, "Run seed" => Flag::new("S").sweep("--seed").study("--seed");
        algorithm: Algorithm = Algorithm::Improved,
            "Controller: alpha (grid alpha; alias alpha-grid), alpha-continuous, beta, improved, or python:FILE.py[:CLASS]"
            => Flag::new("NAME")
                .allowed(Allowed::Text(Algorithm::NAMES.into()))
                .sweep("--algorithms")
                .study("--algorithm");
        overrides: Vec<Override> = Vec::new(),
            "Robots that run another controller (a mixed fleet): [[overrides]] with robots = [ids] and algorithm = \"...\""
            => File::new(Allowed::Text("ids of the fleet, each robot in one override; a controller that moves like `algorithm`".into()));
        alpha: u32 = 1, "α, the neighbours a robot must keep"
            => Flag::new("A").allowed(neighbours()).sweep("--alphas");
        beta: u32 = 1, "β, shared connections the beta algorithm keeps"
            => Flag::new("B").allowed(neighbours()).sweep("--betas");
        radius: f64 = 1.0, "Connectivity radius r"
            => Flag::new("R").allowed(Allowed::Text(format!("0 < r <= {:e}", MAX_DISTANCE).into()));
        step_length: f64 = 0.1, "Step length d per tick"
            => Flag::new("D").allowed(Allowed::Text("0 < d < r".into()));
        noise: Noise = Noise::None, "Range noise: none, thesis:P (±P % with random sign), uniform:P (uniform in ±P %), thesis-pair:P / uniform-pair:P (one draw per pair and tick), gaussian:SIGMA"
            => Flag::new("MODEL").allowed(Allowed::Text(NOISE_ALLOWED.into())).sweep("--noise");
        avoid_radius: f64 = 0.2, "Avoidance radius r_a (§4.1)"
            => Flag::new("RA").allowed(Allowed::Text("0 < r_a < r".into()));
        bridge_inner_radius: f64 = 0.8, "Inner radius of the bridge-avoidance annulus (§5.3)"
            => Flag::new("RB").allowed(Allowed::Text("0 < RB < r".into()));
        collision_avoidance: bool = true, "Collision-avoidance layer"
            => Flag::new("on|off").sweep("--collision-avoidance");
        bridge_avoidance: bool = true, "Bridge-avoidance layer (improved)" => Flag::new("on|off");
        follow_heading: FollowHeading = FollowHeading::Exact,
            "Improved, Follow (§5.3): the heading a follower adopts, exact (the leader's broadcast heading) or bom (its BOM orientation sector, ±11.25°)"
            => Flag::new("exact|bom");
        follow_timing: FollowTiming = FollowTiming::Sensed,
            "Improved, Follow: when a follower knows it is in a bridge robot's annulus, sensed (its own ranges this tick) or signal (the leader's flag, a tick late)"
            => Flag::new("sensed|signal");
        follow_priority: FollowPriority = FollowPriority::Chain,
            "Improved, Follow: priority along chains (highest root) or within a pair (highest id)"
            => Flag::new("chain|pair");
        lone_turn: LoneTurn = LoneTurn::Keep,
            "Improved: the density turn of a lost robot that senses no one, keep (no turn) or uturn (180°)"
            => Flag::new("keep|uturn");
        variant: Variant = Variant::Thesis,
            "Improved: the reading of its rules, thesis or robust (docs/algorithms.md); each rule option below overrides it"
            => Flag::new("thesis|robust");
        range_estimate: Option<RangeEstimate> = None,
            "Improved: the range acted on, raw (this tick's reading) or tracked (last estimate moved by both robots' steps, pulled towards the reading); unset: the variant's"
            => Flag::new("raw|tracked").unset("the variant's");
        range_sharing: Option<RangeSharing> = None,
            "Improved: a track uses own readings only, or shared (also the neighbour's broadcast estimate of the pair); unset: the variant's"
            => Flag::new("own|shared").unset("the variant's");
        vanished: Option<Vanished> = None,
            "Improved: a tracked neighbour not sensed this tick is dropped, or held while its track is within r; unset: the variant's"
            => Flag::new("drop|hold").unset("the variant's");
        avoid_closing: Option<AvoidClosing> = None,
            "Improved: collision avoidance's closing test, range (shorter than last tick) or heading (the BOM bearing and orientation say the steps close in); unset: the variant's"
            => Flag::new("range|heading").unset("the variant's");
        avoid_contact: Option<AvoidContact> = None,
            "Improved: two robots closer than r_a/2 and not moving apart, ignore (only the closing test) or yield (the lower id U-turns); unset: the variant's"
            => Flag::new("ignore|yield").unset("the variant's");
        avoid_until: Option<AvoidUntil> = None,
            "Improved: collision avoidance steers for the U-turn's tick only (turn), until the robots turned from are outside r_a (clear), outside r_a or on its heading (apart), or within a BOM sector of it (along); unset: the variant's"
            => Flag::new("turn|clear|apart|along").unset("the variant's");
        avoid_again: Option<AvoidAgain> = None,
            "Improved: collision avoidance may U-turn a robot on two ticks running (any) or not on the tick after a U-turn (skip); unset: the variant's"
            => Flag::new("any|skip").unset("the variant's");
        regain_turn: Option<RegainTurn> = None,
            "Improved: the ±90° turn of a robot regaining its connection in Coherence, random (left or right), inward (the side of the density it senses) or keep (no turn); unset: the variant's"
            => Flag::new("random|inward|keep").unset("the variant's");
        avoid_broadcast: Option<AvoidBroadcast> = None,
            "Improved: the heading broadcast on an avoidance tick, turned (the U-turn) or kept (the heading before it); unset: the variant's"
            => Flag::new("turned|kept").unset("the variant's");
        annulus: Option<Annulus> = None,
            "Improved: the bridge annulus, fixed or hysteresis (a pair leaves one step length d inside the inner radius); unset: the variant's"
            => Flag::new("fixed|hysteresis").unset("the variant's");
        broadcast_gap: Option<BroadcastGap> = None,
            "Improved: a sensed neighbour's lost broadcast, drop or hold (its last one, a few ticks old at most, stands in); unset: the variant's"
            => Flag::new("drop|hold").unset("the variant's");
        mutual_follow: Option<MutualFollow> = None,
            "Improved, chain priority: who wins a mutual Follow, root (the asker whose root is above my id) or rank (the chain that ranks higher, both broadcasts compared); unset: the variant's"
            => Flag::new("root|rank").unset("the variant's");
        start: Option<Start> = None,
            "Improved: a robot steps from the first tick (move) or stands for its first N ticks, N the fleet size, sensing, broadcasting and turning (settle); unset: the variant's"
            => Flag::new("move|settle").unset("the variant's");
        control: Option<ControlInput> = None,
            "Control input HEADING@TICK (§4.2), heading in degrees (East 0, North 90) or N/S/E/W"
            => Flag::new("HEADING@TICK").allowed(Allowed::Text(
                "a heading in -360..=360 (a multiple of 90 for the grid alpha), a tick within the run".into(),
            ));
        transport: Transport = Transport::Iceoryx2,
            "Transport: iceoryx2 (one process per robot), inproc (one process), matrix (grid alpha's matrix model)"
            => Flag::new("NAME").sweep("--transport");
        timing: Timing = Timing::Lockstep,
            "Timing mode: lockstep (deterministic) or async (free-running robots, real-time medium)"
            => Flag::new("MODE");
        deadline_ms: u64 = 2000, "Lockstep: how long the medium waits for a robot's action, ms (or 2s)"
            => Flag::new("MS").syntax(Syntax::Millis).allowed(Allowed::Range(1.0, 3_600_000.0));
        tick_period_ms: u64 = 0, "Lockstep: shortest wall time of a tick, ms (or 0.5s; 0 = as fast as possible)"
            => Flag::new("MS").syntax(Syntax::Millis).allowed(Allowed::Range(0.0, 60_000.0));
        affinity: Affinity = Affinity::Auto,
            "CPUs of the medium and robots: auto (lockstep: one CPU for a small fleet, split for a big one), single, split, spread"
            => Flag::new("MODE");
        // Fork is the default (measured: BENCHMARKS.md); exec for Python robots and a
        // --bin-dir robot binary that cannot serve as a fork server.
        spawn: Spawn = Spawn::Fork,
            "How robot processes start (transport iceoryx2): fork (from one loaded robot-agent; Python robots and a --bin-dir binary that cannot serve are exec'd) or exec (one exec per robot)"
            => Flag::new("HOW");
        /// iceoryx2 keeps ten descriptors per robot open on the medium's side, so one
        /// process holds at most about 1,900 robots under a hard `RLIMIT_NOFILE` of 20,000.
        robots_per_port_worker: u32 = 0,
            "Robots per port worker process on the medium's side (transport iceoryx2), a multiple of 64; 0: auto (the medium holds them up to 1,024 robots, bigger fleets go in workers of 1,024)"
            => Flag::new("N").allowed(Allowed::Text(format!("0 or a multiple of 64 up to {MAX_PROCESS_ROBOTS}").into()));
        asynchronous: AsyncTiming = AsyncTiming::default(), "Async timing settings (used when timing = \"async\")"
            => Group;
        placement: Placement = Placement::default(), "Initial layout" => Group;
        out: Option<PathBuf> = None, "Output folder; must not exist or be empty"
            => Flag::new("DIR").unset("a fresh folder under runs/");
        poses: bool = false, "Also write poses.csv (every robot's true pose at every tick)"
            => Flag::present();
        trace: Option<PathBuf> = None,
            "Write the run's timeline to FILE: Chrome trace-event JSON for Perfetto or chrome://tracing (docs/timing.md); transports iceoryx2 and inproc"
            => Flag::new("FILE").unset("no trace");
        radio_log: Option<PathBuf> = None,
            "Write a CSV row per broadcast offered on a link (sender, receiver, tick sent and delivered, lost and why) to FILE, at most 5,000,000 rows; lockstep, transports iceoryx2 and inproc (docs/timing.md)"
            => Flag::new("FILE").unset("no log");
        trace_robots: Option<RobotSet> = None,
            "The robots whose timeline the trace holds: ids and ranges, e.g. 0-9,20"
            => Flag::new("IDS").allowed(Allowed::Text("ids of the fleet".into())).unset("every robot");
        trace_limit_mb: u64 = 256,
            "Largest trace, MiB: past it the trace is cut (and says so) and each process's own file is capped at its share"
            => Flag::new("MB").allowed(Allowed::Range(1.0, 1_048_576.0));
        /// Refused by default: every robot process enters a box that refuses them (see
        /// `docs/robots.md`).
        robot_processes: bool = false,
            "Let robot controllers start processes inside their box (fork, exec); refused by default (see docs/robots.md)"
            => Flag::present();
        /// The kernel's CPU wake-up latency target held for the run, on every machine
        /// of it (`shared::cpu_latency`).
        #[serde(skip_serializing_if = "Option::is_none")]
        cpu_latency_us: Option<u32> = None,
            "Hold the kernel's CPU wake-up latency target (PM QoS, /dev/cpu_dma_latency) at US while the run lasts, here and on its hosts: 0 keeps idle CPUs polling instead of halting, so every wake-up of the run's processes is quicker, at a busy core per idle CPU (docs/timing.md); needs write access to the device (root)"
            => Flag::new("US").allowed(Allowed::Range(0.0, 2_147_483_647.0)).unset("the kernel's own");
        faults: FaultSchedule = FaultSchedule::default(), "Faults to inject" => Group;
        #[serde(skip_serializing_if = "Vec::is_empty")]
        hosts: Vec<RemoteHost> = Vec::new(),
            "Run robots on another machine running `supervisor host`: NAME=quic/ADDRESS:PORT[:SHARE], SHARE a count or a percentage (e.g. b=quic/10.0.0.2:7447:20, or :50%), an equal share without; repeatable, the rest stay local ([[hosts]] in the file)"
            => Flag::new("NAME=ENDPOINT[:SHARE]").named("host").syntax(Syntax::Replace);
        #[serde(skip_serializing_if = "Option::is_none")]
        keys: Option<PathBuf> = None,
            "The keys folder of the hosts' QUIC link (`supervisor keys init`: ca.pem, supervisor.pem and .key, seal.key); required with hosts"
            => Flag::new("DIR");
        #[serde(skip_serializing_if = "Option::is_none")]
        secret_file: Option<PathBuf> = None,
            "An extra secret sealing orders to the hosts (a file of 16+ bytes, mode 0600, the same on every machine)"
            => Flag::new("FILE");
    }
}

/// What α and β allow: a frame holds at most `MAX_NEIGHBOURS` neighbours.
fn neighbours() -> Allowed {
    Allowed::Text(
        format!(
            "1..=robots-1, at most {} (1 for a single robot)",
            crate::wire::MAX_NEIGHBOURS
        )
        .into(),
    )
}

crate::settings::settings! {
    /// The seeded initial layout (see the supervisor's placement generator).
    #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
    #[serde(deny_unknown_fields, default)]
    pub struct Placement {
        index: u32 = 0,
            "Which seeded initial layout to use (the thesis uses 3 per parameter set)"
            => Flag::new("K").named("placement").sweep("--placements");
        spread: f64 = 0.8, "Each new robot is put within spread × radius of an earlier one"
            => File::new(Allowed::Text("0 < spread <= 1 (a fraction of radius)".into()));
        min_separation: f64 = 0.25,
            "Smallest distance between two robots at start (above the default avoidance radius)"
            => File::new(Allowed::Text("0 <= min_separation < spread × radius".into()));
        /// Set it to keep one layout across repetitions with different run seeds (the
        /// thesis's "3 readings in each position"); headings then still come from the run
        /// seed.
        seed: Option<u64> = None, "Seed of the positions"
            => File::new(Allowed::Any).unset("the run seed");
    }
}

impl Scenario {
    /// The improved algorithm's rules: the variant's, with the rules given on their own
    /// laid over them.
    pub fn rules(&self) -> Rules {
        RuleChoices {
            range_estimate: self.range_estimate,
            range_sharing: self.range_sharing,
            vanished: self.vanished,
            avoid_closing: self.avoid_closing,
            avoid_contact: self.avoid_contact,
            avoid_until: self.avoid_until,
            avoid_again: self.avoid_again,
            regain_turn: self.regain_turn,
            avoid_broadcast: self.avoid_broadcast,
            annulus: self.annulus,
            broadcast_gap: self.broadcast_gap,
            mutual_follow: self.mutual_follow,
            start: self.start,
        }
        .resolve(self.variant)
    }

    /// The controller robot `id` runs: its override's, else `algorithm`.
    pub fn algorithm_of(&self, id: u32) -> &Algorithm {
        self.overrides
            .iter()
            .find(|o| o.robots.contains(&id))
            .map_or(&self.algorithm, |o| &o.algorithm)
    }

    /// How many robots each of [`Scenario::hosts`] runs, in order.
    pub fn host_shares(&self) -> Vec<u32> {
        hosts::shares(&self.hosts, self.robots)
    }

    /// The robot ids each host runs: the last ids of the fleet, hosts in order.
    pub fn host_ids(&self) -> Vec<std::ops::Range<u32>> {
        hosts::ids(&self.hosts, self.robots)
    }

    /// Whether any robot runs a Python controller.
    pub fn has_python(&self) -> bool {
        self.algorithm.python().is_some()
            || self
                .overrides
                .iter()
                .any(|o| o.algorithm.python().is_some())
    }

    /// Every controller the scenario names: `algorithm`, then the overrides'.
    pub fn algorithms_mut(&mut self) -> impl Iterator<Item = &mut Algorithm> {
        std::iter::once(&mut self.algorithm)
            .chain(self.overrides.iter_mut().map(|o| &mut o.algorithm))
    }

    /// Parses TOML text, rejecting unknown keys.
    pub fn from_toml(text: &str) -> Result<Self, String> {
        // The parser quotes the offending line: a 200 KB line would be echoed whole.
        toml::from_str(text).map_err(|e| {
            e.to_string()
                .lines()
                .map(|l| error::clip(l, 120))
                .collect::<Vec<_>>()
                .join("\n")
        })
    }
}

#[cfg(test)]
mod tests;
