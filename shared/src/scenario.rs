//! The run's configuration: every field has a default, a unit and a validated range.
//!
//! A scenario comes from a TOML file and/or command-line flags (flags win). Unknown keys
//! are rejected, and [`Scenario::validate`] names the field, the value and what is allowed.

use serde::{Deserialize, Serialize};
use std::fmt;
use std::path::PathBuf;
use std::str::FromStr;

/// The controller every robot runs.
///
/// In files and on the command line it is a name (`alpha`, `improved`, ...) or
/// `python:PATH.py[:CLASS]`. The Python form is also written, and read, as a table
/// `{ python = "PATH", class = "CLASS", grid = BOOL }`: that is how a resolved scenario
/// carries whether the class moves on the grid (its `GRID` attribute) to the medium.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub enum Algorithm {
    /// The thesis's alpha algorithm on the grid (chapter 3): headings N/S/E/W. Also
    /// accepted as `alpha-grid`.
    Alpha,
    /// The alpha rules with continuous headings (turns of 180° and ±90°).
    AlphaContinuous,
    /// The beta algorithm (§5.1.2).
    Beta,
    /// The thesis's improved algorithm (chapter 5).
    Improved,
    /// A class in a Python file, run by each robot's embedded interpreter.
    Python(PythonController),
}

/// A Python controller: `python:PATH.py[:CLASS]`.
#[derive(Clone, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PythonController {
    /// The file (made absolute when the supervisor checks it).
    #[serde(rename = "python")]
    pub path: PathBuf,
    /// The class; `None`: the one class the file defines with a `step` method.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub class: Option<String>,
    /// Whether robots move on the grid (the class's `GRID` attribute), set by the
    /// supervisor's check. Default false.
    #[serde(default)]
    pub grid: bool,
}

impl fmt::Display for PythonController {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "python:{}", self.path.display())?;
        match &self.class {
            Some(c) => write!(f, ":{c}"),
            None => Ok(()),
        }
    }
}

impl Algorithm {
    /// The built-in names (the Python form is not among them).
    pub const NAMES: &'static str =
        "alpha (= alpha-grid), alpha-continuous, beta, improved, or python:FILE.py[:CLASS]";

    /// The name used on the command line and in files (`python:PATH[:CLASS]` for Python).
    pub fn name(&self) -> String {
        match self {
            Self::Alpha => "alpha".into(),
            Self::AlphaContinuous => "alpha-continuous".into(),
            Self::Beta => "beta".into(),
            Self::Improved => "improved".into(),
            Self::Python(p) => p.to_string(),
        }
    }

    /// Whether robots move on the grid (exact axis-aligned steps).
    pub fn is_grid(&self) -> bool {
        match self {
            Self::Alpha => true,
            Self::Python(p) => p.grid,
            _ => false,
        }
    }

    /// The Python controller, if it is one.
    pub fn python(&self) -> Option<&PythonController> {
        match self {
            Self::Python(p) => Some(p),
            _ => None,
        }
    }
}

impl FromStr for Algorithm {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        if let Some(rest) = s.strip_prefix("python:") {
            // PATH[:CLASS]: the class is what follows the last ':' after the `.py`.
            let (path, class) = match rest.rfind(':') {
                Some(i) if rest[..i].ends_with(".py") => (&rest[..i], Some(&rest[i + 1..])),
                _ => (rest, None),
            };
            if path.is_empty() {
                return Err("python:FILE.py[:CLASS] with a file".into());
            }
            if let Some(c) = class {
                if c.is_empty() || !c.chars().all(|ch| ch.is_alphanumeric() || ch == '_') {
                    return Err(format!("{c:?} is not a Python class name"));
                }
            }
            return Ok(Self::Python(PythonController {
                path: PathBuf::from(path),
                class: class.map(str::to_string),
                grid: false,
            }));
        }
        Ok(match s {
            "alpha" | "alpha-grid" => Self::Alpha,
            "alpha-continuous" => Self::AlphaContinuous,
            "beta" => Self::Beta,
            "improved" => Self::Improved,
            _ => return Err(format!("one of {}", Self::NAMES)),
        })
    }
}

impl fmt::Display for Algorithm {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.name())
    }
}

impl Serialize for Algorithm {
    fn serialize<S: serde::Serializer>(&self, ser: S) -> Result<S::Ok, S::Error> {
        match self {
            Self::Python(p) => p.serialize(ser),
            other => ser.serialize_str(&other.name()),
        }
    }
}

impl<'de> Deserialize<'de> for Algorithm {
    fn deserialize<D: serde::Deserializer<'de>>(de: D) -> Result<Self, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Form {
            Name(String),
            Python(PythonController),
        }
        match Form::deserialize(de)
            .map_err(|_| serde::de::Error::custom(format!("an algorithm: {}", Algorithm::NAMES)))?
        {
            Form::Name(n) => n.parse().map_err(serde::de::Error::custom),
            Form::Python(p) => Ok(Self::Python(p)),
        }
    }
}

/// Robots that run another controller than the scenario's `algorithm` (a mixed fleet):
/// `[[overrides]]` with `robots = [ids]` and `algorithm = "..."`.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Override {
    /// The robots, by id.
    pub robots: Vec<u32>,
    /// Their controller.
    pub algorithm: Algorithm,
}

/// Defines a scenario option: a kebab-case enum with its names, `FromStr` (the error
/// lists the names) and `Display`.
macro_rules! named_option {
    ($(#[$doc:meta])* $name:ident { $($(#[$vdoc:meta])* $variant:ident = $text:literal),+ $(,)? }) => {
        $(#[$doc])*
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
        #[serde(rename_all = "kebab-case")]
        pub enum $name {
            $($(#[$vdoc])* $variant),+
        }

        impl $name {
            /// The name used on the command line and in files.
            pub fn name(self) -> &'static str {
                match self { $(Self::$variant => $text),+ }
            }
        }

        impl FromStr for $name {
            type Err = String;
            fn from_str(s: &str) -> Result<Self, String> {
                match s {
                    $($text => Ok(Self::$variant),)+
                    _ => Err(format!("one of {}", [$($text),+].join(", "))),
                }
            }
        }

        impl fmt::Display for $name {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(self.name())
            }
        }
    };
}

named_option! {
    /// Which heading a robot asked to Follow turns to (improved, §5.3: robots in the
    /// zone "should change its angle to the same as the bridged robot in the center").
    FollowHeading {
        /// The leader's own compass heading, carried in its broadcast. Default.
        Exact = "exact",
        /// The follower's compass plus the centre of the leader's BOM orientation sector:
        /// the leader's heading to within ±11.25° (the reading before the broadcast
        /// carried the heading).
        Bom = "bom",
    }
}

named_option! {
    /// When a robot knows it is in a bridge robot's annulus (improved, §5.3).
    FollowTiming {
        /// From its own ranges of this tick: it senses the bridge robot at a range in the
        /// annulus (ranges are symmetric), and that robot's broadcast shows it has
        /// another connection. Default.
        Sensed = "sensed",
        /// From the Follow flag in the bridge robot's broadcast, which that robot set
        /// from its frame of the tick before: one tick late.
        Signal = "signal",
    }
}

named_option! {
    /// How "the robot with higher ID gets priority" (improved, §5.3) is applied.
    FollowPriority {
        /// Along chains: each broadcast names the root of the Follow chain its sender is
        /// in and the hops to it; a robot follows the asker with the highest root, and in
        /// a mutual Follow the side whose root is higher wins. Default.
        Chain = "chain",
        /// Within a pair: in a mutual Follow the higher id wins; asked by several, a
        /// robot follows the highest id.
        Pair = "pair",
    }
}

named_option! {
    /// What the density turn of a disconnected robot does when it senses no one now or
    /// at the tick before (improved, transition 2 with an empty neighbourhood).
    LoneTurn {
        /// A 180° U-turn, the thesis's blind turn (§5.3). With α = 1 a lost robot then
        /// turns back every second tick and stays where it is.
        Uturn = "uturn",
        /// No turn: with no neighbour to turn towards the robot keeps the heading it
        /// took towards the last density it saw. Default.
        Keep = "keep",
    }
}

/// How the processes of a run talk.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Transport {
    /// One OS process per robot and one medium, over iceoryx2 shared memory.
    Iceoryx2,
    /// The same controller and medium code in one process.
    Inproc,
    /// The thesis's macroscopic matrix model (grid alpha only).
    Matrix,
}

impl FromStr for Transport {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Ok(match s {
            "iceoryx2" => Self::Iceoryx2,
            "inproc" => Self::Inproc,
            "matrix" => Self::Matrix,
            _ => return Err("one of iceoryx2, inproc, matrix".into()),
        })
    }
}

impl fmt::Display for Transport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Iceoryx2 => "iceoryx2",
            Self::Inproc => "inproc",
            Self::Matrix => "matrix",
        })
    }
}

/// Range-sensor noise model.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub enum Noise {
    /// Exact ranges.
    None,
    /// The thesis's model (§6.5): true distance plus or minus `percent` %, random sign.
    Thesis {
        /// Percentage, `0..100`.
        percent: f64,
    },
    /// True distance plus a normal error with standard deviation `sigma` (distance units).
    Gaussian {
        /// Standard deviation, ≥ 0.
        sigma: f64,
    },
}

impl Noise {
    /// The largest factor by which a measured range can exceed the truth, used to size
    /// the medium's candidate search. Gaussian tails are cut at 6σ.
    pub fn max_excess(&self) -> (f64, f64) {
        match *self {
            Self::None => (1.0, 0.0),
            Self::Thesis { percent } => (1.0 + percent / 100.0, 0.0),
            Self::Gaussian { sigma } => (1.0, 6.0 * sigma),
        }
    }
}

const NOISE_ALLOWED: &str = "none, thesis:P with 0 <= P < 100, or gaussian:SIGMA with SIGMA >= 0";

impl FromStr for Noise {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || format!("{s:?} is not a noise model; allowed: {NOISE_ALLOWED}");
        if s == "none" {
            return Ok(Self::None);
        }
        let (kind, value) = s.split_once(':').ok_or_else(bad)?;
        let v: f64 = value.parse().map_err(|_| bad())?;
        match kind {
            "thesis" if v.is_finite() && (0.0..100.0).contains(&v) => {
                Ok(Self::Thesis { percent: v })
            }
            "gaussian" if v.is_finite() && v >= 0.0 => Ok(Self::Gaussian { sigma: v }),
            _ => Err(bad()),
        }
    }
}

impl TryFrom<String> for Noise {
    type Error = String;
    fn try_from(s: String) -> Result<Self, String> {
        s.parse()
    }
}

impl From<Noise> for String {
    fn from(n: Noise) -> String {
        n.to_string()
    }
}

impl fmt::Display for Noise {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::None => f.write_str("none"),
            Self::Thesis { percent } => write!(f, "thesis:{percent}"),
            Self::Gaussian { sigma } => write!(f, "gaussian:{sigma}"),
        }
    }
}

/// The control input of thesis §4.2: from `from_tick` on, every robot is steered to
/// `heading_deg` (as the layer order allows).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub struct ControlInput {
    /// Desired compass heading, degrees (East 0, North 90).
    pub heading_deg: f64,
    /// First tick at which the input is active.
    pub from_tick: u64,
}

impl FromStr for ControlInput {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || {
            format!(
                "{s:?} is not HEADING@TICK (HEADING in degrees or N/S/E/W, e.g. 90@100 or N@100)"
            )
        };
        let (h, t) = s.split_once('@').ok_or_else(bad)?;
        let heading_deg = match h {
            "N" | "n" => 90.0,
            "S" | "s" => 270.0,
            "E" | "e" => 0.0,
            "W" | "w" => 180.0,
            _ => h.parse::<f64>().map_err(|_| bad())?,
        };
        if !heading_deg.is_finite() {
            return Err(bad());
        }
        let from_tick = t.parse().map_err(|_| bad())?;
        Ok(Self {
            heading_deg,
            from_tick,
        })
    }
}

impl TryFrom<String> for ControlInput {
    type Error = String;
    fn try_from(s: String) -> Result<Self, String> {
        s.parse()
    }
}

impl From<ControlInput> for String {
    fn from(c: ControlInput) -> String {
        format!("{}@{}", c.heading_deg, c.from_tick)
    }
}

/// Where the medium and robot processes may run (transport iceoryx2).
///
/// On this kind of machine (a 2-vCPU VM) waking a process on the other, idle vCPU costs
/// tens of µs, so a small lockstep fleet runs 2.5-3.7x faster on one CPU than spread
/// over two; from about 100 robots both CPUs pay, and a bigger fleet is fastest when
/// the robots a process wakes together share its CPU (measured: BENCHMARKS.md).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Affinity {
    /// `single` for lockstep runs of at most [`Affinity::SINGLE_UP_TO`] robots, `split`
    /// from [`Affinity::SPLIT_FROM`], `spread` between. Async runs spread: their timing is
    /// what they study.
    #[default]
    Auto,
    /// The medium and every robot on one CPU (the one the supervisor is on at start).
    Single,
    /// The robots dealt over the CPUs in blocks that are woken together — each port
    /// worker's robots, with their worker, or else each doorbell group — so that a wake-up
    /// stays on its CPU; the medium wherever the scheduler puts it.
    Split,
    /// Wherever the scheduler puts them.
    Spread,
}

/// What [`Affinity`] comes to for a run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CpuLayout {
    /// Every process of the run on one CPU.
    One,
    /// Robots (and port workers) on the CPU of their block; see [`Affinity::Split`].
    Split,
    /// No pinning.
    Any,
}

impl Affinity {
    /// Largest lockstep fleet `auto` keeps on one CPU.
    pub const SINGLE_UP_TO: u32 = 64;
    /// Smallest lockstep fleet `auto` splits (measured here: split was 3-13 % slower
    /// than spread at 100 robots, 4-29 % faster at 200, and faster at every size up to
    /// 10,000).
    pub const SPLIT_FROM: u32 = 128;

    /// The layout of a run of `robots` with `timing`.
    pub fn layout(self, robots: u32, timing: Timing) -> CpuLayout {
        match self {
            Self::Auto if timing != Timing::Lockstep => CpuLayout::Any,
            Self::Auto if robots <= Self::SINGLE_UP_TO => CpuLayout::One,
            Self::Auto if robots < Self::SPLIT_FROM => CpuLayout::Any,
            Self::Auto | Self::Split => CpuLayout::Split,
            Self::Single => CpuLayout::One,
            Self::Spread => CpuLayout::Any,
        }
    }
}

impl FromStr for Affinity {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "auto" => Ok(Self::Auto),
            "single" => Ok(Self::Single),
            "split" => Ok(Self::Split),
            "spread" => Ok(Self::Spread),
            _ => Err("one of auto, single, split, spread".into()),
        }
    }
}

/// Timing mode.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Timing {
    /// Tick by tick, every live robot answers each frame before the world steps.
    Lockstep,
    /// Free-running robots and a real-time medium (see [`AsyncTiming`]).
    Async,
}

impl FromStr for Timing {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "lockstep" => Ok(Self::Lockstep),
            "async" => Ok(Self::Async),
            _ => Err("one of lockstep, async".into()),
        }
    }
}

/// A per-message delay: `FIXED[+RANDOM]` milliseconds, the random part uniform in
/// `[0, RANDOM]`, e.g. `20+10`.
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub struct Delay {
    /// Fixed part, ms.
    pub fixed_ms: f64,
    /// Upper bound of the uniform random part, ms.
    pub random_ms: f64,
}

impl FromStr for Delay {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || format!("{s:?} is not FIXED[+RANDOM] milliseconds (e.g. 20 or 20+10)");
        let (f, r) = s.split_once('+').unwrap_or((s, "0"));
        let fixed_ms: f64 = f.parse().map_err(|_| bad())?;
        let random_ms: f64 = r.parse().map_err(|_| bad())?;
        if !(fixed_ms.is_finite() && random_ms.is_finite() && fixed_ms >= 0.0 && random_ms >= 0.0) {
            return Err(bad());
        }
        Ok(Self {
            fixed_ms,
            random_ms,
        })
    }
}

impl TryFrom<String> for Delay {
    type Error = String;
    fn try_from(s: String) -> Result<Self, String> {
        s.parse()
    }
}

impl From<Delay> for String {
    fn from(d: Delay) -> String {
        format!("{}+{}", d.fixed_ms, d.random_ms)
    }
}

/// Settings of `timing = "async"`. All rates are in run-clock Hz; the run clock runs
/// `time_scale` times faster than the wall clock.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AsyncTiming {
    /// Physics steps per run-clock second; one step moves a robot `step_length`. Default 50.
    pub physics_hz: f64,
    /// Run clock / wall clock. Default 1.
    pub time_scale: f64,
    /// Frames each robot is sent per run-clock second. Default 50.
    pub sense_hz: f64,
    /// Each robot's control-loop rate. Default 50.
    pub control_hz: f64,
    /// Each control period varies uniformly by ± this fraction of it. Default 0.
    pub jitter: f64,
    /// Each robot's clock runs fast or slow by up to this many ppm (seeded). Default 0.
    pub drift_ppm: f64,
    /// Delay of radio broadcasts and frames. Default none.
    pub radio_delay: Delay,
    /// Probability that a broadcast or a frame is lost. Default 0.
    pub radio_loss: f64,
    /// A robot silent this long (run-clock ms) is declared dead. Default 2000.
    pub liveness_ms: f64,
}

impl Default for AsyncTiming {
    fn default() -> Self {
        Self {
            physics_hz: 50.0,
            time_scale: 1.0,
            sense_hz: 50.0,
            control_hz: 50.0,
            jitter: 0.0,
            drift_ppm: 0.0,
            radio_delay: Delay::default(),
            radio_loss: 0.0,
            liveness_ms: 2000.0,
        }
    }
}

/// The seeded initial layout (see the supervisor's placement generator).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Placement {
    /// Which of the scenario's initial layouts (the thesis uses 3 per parameter set).
    /// Default 0.
    pub index: u32,
    /// Each new robot is put within `spread × radius` of an earlier one. Default 0.8.
    pub spread: f64,
    /// Smallest allowed distance between two robots at start, distance units.
    /// Default 0.25 (above the default avoidance radius).
    pub min_separation: f64,
    /// Seed of the positions. Default: the run seed. Set it to keep one layout across
    /// repetitions with different run seeds (the thesis's "3 readings in each position");
    /// headings then still come from the run seed.
    pub seed: Option<u64>,
}

impl Default for Placement {
    fn default() -> Self {
        Self {
            index: 0,
            seed: None,
            spread: 0.8,
            min_separation: 0.25,
        }
    }
}

/// A whole run's configuration. Distances are in the thesis's unitless distance units.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Scenario {
    /// Number of robots. Default 20; at least 1.
    pub robots: u32,
    /// Number of steps; the run records ticks `0..=steps`. Default 500.
    pub steps: u64,
    /// Run seed. Default 1.
    pub seed: u64,
    /// The controller. Default `improved`.
    pub algorithm: Algorithm,
    /// Robots that run another controller (a mixed fleet). Default none.
    pub overrides: Vec<Override>,
    /// α: minimum number of neighbours to count as connected. Default 1; `1..robots`.
    pub alpha: u32,
    /// β: shared connections to keep (beta only). Default 1; at least 1.
    pub beta: u32,
    /// Connectivity radius `r`. Default 1.0; > 0.
    pub radius: f64,
    /// Step length `d` per tick. Default 0.1; > 0.
    pub step_length: f64,
    /// Range-sensor noise. Default `none`.
    pub noise: Noise,
    /// Avoidance radius `r_a` (§4.1). Default 0.2; `0 < r_a < r`.
    pub avoid_radius: f64,
    /// Inner radius of the bridge-avoidance annulus (§5.3). Default 0.8; `0 < · < r`.
    pub bridge_inner_radius: f64,
    /// Collision-avoidance layer on. Default true.
    pub collision_avoidance: bool,
    /// Bridge-avoidance layer on (improved only). Default true.
    pub bridge_avoidance: bool,
    /// Improved: the heading a follower adopts. Default `exact`.
    pub follow_heading: FollowHeading,
    /// Improved: when a follower knows it is in a bridge robot's annulus. Default `sensed`.
    pub follow_timing: FollowTiming,
    /// Improved: how Follow priority is decided. Default `chain`.
    pub follow_priority: FollowPriority,
    /// Improved: the density turn of a robot that senses no one. Default `keep`.
    pub lone_turn: LoneTurn,
    /// Control input, off by default.
    pub control: Option<ControlInput>,
    /// Transport. Default `iceoryx2`.
    pub transport: Transport,
    /// Timing mode. Default `lockstep`.
    pub timing: Timing,
    /// Lockstep: how long the medium waits for a robot's action, ms. Default 2000; > 0.
    pub deadline_ms: u64,
    /// Lockstep: shortest wall time of one tick, ms; 0 runs as fast as possible. Default 0.
    pub tick_period_ms: u64,
    /// CPUs of the medium and robot processes. Default `auto`.
    pub affinity: Affinity,
    /// Robots whose iceoryx2 ports one port worker process holds on the medium's side
    /// (transport iceoryx2), a multiple of 64; 0 (default): the medium holds them itself
    /// up to 1,024 robots and puts bigger fleets in workers of 1,024. iceoryx2 keeps ten
    /// descriptors per robot open on that side, so one process holds at most about
    /// 1,900 robots under a hard `RLIMIT_NOFILE` of 20,000.
    pub robots_per_port_worker: u32,
    /// Async timing settings (used when `timing = "async"`).
    pub asynchronous: AsyncTiming,
    /// Initial layout.
    pub placement: Placement,
    /// Output folder. Default a fresh folder under `runs/`.
    pub out: Option<PathBuf>,
    /// Write `poses.csv`. Default false.
    pub poses: bool,
    /// Whether a robot's controller may start processes (fork, exec) inside its box.
    /// Default false: every robot process enters a box that refuses them (see
    /// `docs/robots.md`).
    pub robot_processes: bool,
    /// Faults to inject. Default none.
    pub faults: crate::faults::FaultSchedule,
    /// Robots run on other machines (`[[hosts]]`); the rest stay local. Default none.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub hosts: Vec<RemoteHost>,
    /// The keys folder of the hosts' TLS link (`supervisor keys init`); required with
    /// hosts.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub keys: Option<PathBuf>,
    /// An extra secret sealing orders to the hosts (a file, mode 0600, the same on every
    /// machine). Default none.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub secret_file: Option<PathBuf>,
}

/// A machine running some of the robots (a `supervisor host` agent).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RemoteHost {
    /// The host's name, as its agent's `--name` says.
    pub name: String,
    /// Its agent's Zenoh endpoint, `tls/ADDRESS:PORT`.
    pub endpoint: String,
    /// How many robots it runs; with neither this nor `percent`, an equal share of the
    /// fleet among the local machine and every host.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robots: Option<u32>,
    /// Or: the percentage of the fleet it runs (rounded down).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub percent: Option<f64>,
}

impl Scenario {
    /// How many robots each of [`Scenario::hosts`] runs, in order.
    pub fn host_shares(&self) -> Vec<u32> {
        let even = self.robots / (self.hosts.len() as u32 + 1);
        self.hosts
            .iter()
            .map(|h| match (h.robots, h.percent) {
                (Some(n), _) => n,
                (None, Some(p)) if p.is_finite() => {
                    (f64::from(self.robots) * p.clamp(0.0, 100.0) / 100.0).floor() as u32
                }
                _ => even,
            })
            .collect()
    }

    /// The robot ids each host runs: the last ids of the fleet, hosts in order.
    pub fn host_ids(&self) -> Vec<std::ops::Range<u32>> {
        let shares = self.host_shares();
        let mut at = self.robots.saturating_sub(shares.iter().sum());
        shares
            .into_iter()
            .map(|n| {
                let r = at..at.saturating_add(n).min(self.robots);
                at = r.end;
                r
            })
            .collect()
    }

    fn check_hosts(&self) -> Result<(), ScenarioError> {
        if self.hosts.is_empty() {
            return Ok(());
        }
        if self.transport != Transport::Iceoryx2 {
            return Err(err(
                "hosts",
                self.hosts.len(),
                "none with transport inproc (remote robots are processes)",
            ));
        }
        let plain = |n: &str| {
            !n.is_empty()
                && n.len() <= 64
                && n.chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.')
        };
        let mut names = std::collections::BTreeSet::new();
        for h in &self.hosts {
            if !plain(&h.name) {
                return Err(err(
                    "hosts.name",
                    format!("{:?}", clip(&h.name, 40)),
                    "1 to 64 letters, digits, '-', '_' or '.'",
                ));
            }
            if !names.insert(h.name.as_str()) {
                return Err(err("hosts.name", &h.name, "each host once"));
            }
            let port_ok = h
                .endpoint
                .strip_prefix("tls/")
                .and_then(|a| a.rsplit_once(':'))
                .is_some_and(|(addr, port)| {
                    !addr.is_empty() && port.parse::<u16>().is_ok_and(|p| p > 0)
                });
            if !port_ok {
                return Err(err(
                    "hosts.endpoint",
                    format!("{:?}", clip(&h.endpoint, 60)),
                    "tls/ADDRESS:PORT, e.g. tls/10.0.0.2:7447",
                ));
            }
            match (h.robots, h.percent) {
                (Some(_), Some(_)) => {
                    return Err(err("hosts.percent", &h.name, "either robots or percent"))
                }
                (None, Some(p)) if !(p.is_finite() && p > 0.0 && p <= 100.0) => {
                    return Err(err("hosts.percent", shown(&p.to_string()), "(0, 100]"))
                }
                _ => {}
            }
        }
        if self.keys.is_none() {
            return Err(err(
                "keys",
                "none",
                "the folder `supervisor keys init` wrote (ca.pem, supervisor.pem and .key, seal.key)",
            ));
        }
        let shares = self.host_shares();
        if let Some(i) = shares.iter().position(|&n| n == 0) {
            return Err(err(
                "hosts.robots",
                format!("0 for host {}", self.hosts[i].name),
                "at least 1 robot per host",
            ));
        }
        let total: u64 = shares.iter().map(|&n| u64::from(n)).sum();
        if total > u64::from(self.robots) {
            return Err(err(
                "hosts.robots",
                format!("{total} in all"),
                format!("at most the fleet's {}", self.robots),
            ));
        }
        Ok(())
    }
}

impl Default for Scenario {
    fn default() -> Self {
        Self {
            robots: 20,
            steps: 500,
            seed: 1,
            algorithm: Algorithm::Improved,
            overrides: Vec::new(),
            alpha: 1,
            beta: 1,
            radius: 1.0,
            step_length: 0.1,
            noise: Noise::None,
            avoid_radius: 0.2,
            bridge_inner_radius: 0.8,
            collision_avoidance: true,
            bridge_avoidance: true,
            follow_heading: FollowHeading::Exact,
            follow_timing: FollowTiming::Sensed,
            follow_priority: FollowPriority::Chain,
            lone_turn: LoneTurn::Keep,
            control: None,
            transport: Transport::Iceoryx2,
            timing: Timing::Lockstep,
            deadline_ms: 2000,
            tick_period_ms: 0,
            affinity: Affinity::Auto,
            robots_per_port_worker: 0,
            asynchronous: AsyncTiming::default(),
            placement: Placement::default(),
            out: None,
            poses: false,
            robot_processes: false,
            faults: crate::faults::FaultSchedule::default(),
            hosts: Vec::new(),
            keys: None,
            secret_file: None,
        }
    }
}

/// The largest fleet of robot processes (transport iceoryx2) a scenario may ask for: one
/// pid each under a `kernel.pid_max` of 32,768 (the default), with room for what else
/// runs. File descriptors no longer bound it (port workers hold the medium's side of the
/// ports, 1,024 robots each); whether a machine holds a fleet is the supervisor's limits
/// check (memory, pids, descriptors). On a 24 GiB machine memory comes first, near 25,000
/// robots with Rust controllers (0.9 MiB each) or 3,500 with Python ones (6 MiB each).
pub const MAX_PROCESS_ROBOTS: u32 = 30_000;

/// The largest fleet a scenario may ask for.
pub const MAX_ROBOTS: u32 = 1_000_000;

/// A scenario value outside what is allowed.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("invalid value for `{field}`: {value} (allowed: {allowed})")]
pub struct ScenarioError {
    /// The field (TOML key; the flag has the same name with dashes).
    pub field: String,
    /// The value given.
    pub value: String,
    /// What is allowed.
    pub allowed: String,
}

fn err(field: &str, value: impl fmt::Display, allowed: impl Into<String>) -> ScenarioError {
    ScenarioError {
        field: field.into(),
        value: shown(&value.to_string()),
        allowed: allowed.into(),
    }
}

/// A value as an error shows it: a long number in exponent form (`1e308`, not 309
/// digits), anything else longer than 80 characters cut, with its length.
pub fn shown(value: &str) -> String {
    const MOST: usize = 80;
    if value.len() <= MOST {
        return value.to_string();
    }
    if let Ok(v) = value.parse::<f64>() {
        return format!("{v:e}");
    }
    clip(value, MOST)
}

/// `text` cut to its first `most` characters, saying how long it was.
fn clip(text: &str, most: usize) -> String {
    let n = text.chars().count();
    if n <= most {
        return text.to_string();
    }
    let cut: String = text.chars().take(most).collect();
    format!("{cut}… ({n} characters)")
}

fn positive(field: &str, v: f64) -> Result<(), ScenarioError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(err(field, v, "a finite number > 0"))
    }
}

impl Scenario {
    /// The controller robot `id` runs: its override's, else `algorithm`.
    pub fn algorithm_of(&self, id: u32) -> &Algorithm {
        self.overrides
            .iter()
            .find(|o| o.robots.contains(&id))
            .map_or(&self.algorithm, |o| &o.algorithm)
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
                .map(|l| clip(l, 120))
                .collect::<Vec<_>>()
                .join("\n")
        })
    }

    /// Checks every field's range and the relations between fields.
    pub fn validate(&self) -> Result<(), ScenarioError> {
        if self.transport == Transport::Iceoryx2 && self.robots > MAX_PROCESS_ROBOTS {
            return Err(err("robots", self.robots, format!("1..={MAX_PROCESS_ROBOTS} with transport iceoryx2 (one process per robot); use inproc for more")));
        }
        if self.robots < 1 || self.robots > MAX_ROBOTS {
            return Err(err("robots", self.robots, format!("1..={MAX_ROBOTS}")));
        }
        if self.steps > 100_000_000 {
            return Err(err("steps", self.steps, "0..=100000000"));
        }
        // A robot senses at most MAX_NEIGHBOURS neighbours (the frame's capacity), so an
        // α or β above it could never be met; a single robot keeps the neighbourless 1.
        let cap = crate::wire::MAX_NEIGHBOURS as u32;
        let most = self.robots.saturating_sub(1).clamp(1, cap);
        for (field, v) in [("alpha", self.alpha), ("beta", self.beta)] {
            if !(1..=most).contains(&v) {
                let why = if self.robots == 1 {
                    "1 for a single robot".to_string()
                } else if self.robots - 1 > cap {
                    format!("1..={most} (at most the {cap} neighbours a frame holds)")
                } else {
                    format!("1..={most} (1 to robots - 1)")
                };
                return Err(err(field, v, why));
            }
        }
        // Distances stay well inside f64: squared ranges (spatial queries, placement) must
        // not overflow to infinity, and every other length is below `radius`.
        const MAX_DISTANCE: f64 = 1e9;
        positive("radius", self.radius)?;
        if self.radius > MAX_DISTANCE {
            return Err(err(
                "radius",
                self.radius,
                format!("0 < radius <= {MAX_DISTANCE:e}"),
            ));
        }
        positive("step_length", self.step_length)?;
        if self.step_length >= self.radius {
            return Err(err(
                "step_length",
                self.step_length,
                format!("less than radius ({})", self.radius),
            ));
        }
        positive("avoid_radius", self.avoid_radius)?;
        if self.avoid_radius >= self.radius {
            return Err(err(
                "avoid_radius",
                self.avoid_radius,
                format!("less than radius ({})", self.radius),
            ));
        }
        positive("bridge_inner_radius", self.bridge_inner_radius)?;
        if self.bridge_inner_radius >= self.radius {
            return Err(err(
                "bridge_inner_radius",
                self.bridge_inner_radius,
                format!("less than radius ({})", self.radius),
            ));
        }
        match self.noise {
            Noise::Thesis { percent }
                if !(percent.is_finite() && (0.0..100.0).contains(&percent)) =>
            {
                return Err(err("noise", self.noise, NOISE_ALLOWED));
            }
            Noise::Gaussian { sigma } if !(sigma.is_finite() && sigma >= 0.0) => {
                return Err(err("noise", self.noise, NOISE_ALLOWED));
            }
            Noise::Gaussian { sigma } if sigma > MAX_DISTANCE => {
                return Err(err(
                    "noise",
                    self.noise,
                    format!("gaussian:SIGMA with 0 <= SIGMA <= {MAX_DISTANCE:e}"),
                ));
            }
            _ => {}
        }
        if let Some(c) = self.control {
            if !(c.heading_deg.is_finite() && c.heading_deg.abs() <= 360.0) {
                return Err(err(
                    "control",
                    String::from(c),
                    "HEADING@TICK with a heading in degrees, -360..=360",
                ));
            }
            if c.from_tick > self.steps {
                return Err(err(
                    "control",
                    String::from(c),
                    format!("a tick within the run (0..={})", self.steps),
                ));
            }
            if self.algorithm.is_grid() && (c.heading_deg.rem_euclid(90.0) != 0.0) {
                return Err(err(
                    "control",
                    String::from(c),
                    "a multiple of 90 degrees (N/S/E/W) for the grid algorithm",
                ));
            }
        }
        let a = &self.asynchronous;
        for (field, v, lo, hi) in [
            ("asynchronous.physics_hz", a.physics_hz, 0.1, 100_000.0),
            ("asynchronous.time_scale", a.time_scale, 0.001, 1000.0),
            ("asynchronous.sense_hz", a.sense_hz, 0.1, 100_000.0),
            ("asynchronous.control_hz", a.control_hz, 0.1, 100_000.0),
            ("asynchronous.radio_loss", a.radio_loss, 0.0, 1.0),
            ("asynchronous.liveness_ms", a.liveness_ms, 1.0, 3_600_000.0),
            (
                "asynchronous.radio_delay",
                a.radio_delay.fixed_ms + a.radio_delay.random_ms,
                0.0,
                60_000.0,
            ),
        ] {
            if !(v.is_finite() && v >= lo && v <= hi) {
                return Err(err(field, v, format!("{lo}..={hi}")));
            }
        }
        // A jitter of ±100 % allows a control period of zero and a drift of 10^6 ppm a
        // stopped clock; and each part of a delay must be a time by itself, not only
        // their sum.
        for (field, v, hi) in [
            ("asynchronous.jitter", a.jitter, 1.0),
            ("asynchronous.drift_ppm", a.drift_ppm, 1_000_000.0),
        ] {
            if !(v.is_finite() && v >= 0.0 && v < hi) {
                return Err(err(field, v, format!("0..{hi} ({hi} excluded)")));
            }
        }
        let d = a.radio_delay;
        if !(d.fixed_ms.is_finite()
            && d.random_ms.is_finite()
            && d.fixed_ms >= 0.0
            && d.random_ms >= 0.0)
        {
            return Err(err(
                "asynchronous.radio_delay",
                String::from(d),
                "FIXED[+RANDOM] ms with FIXED, RANDOM >= 0 and FIXED + RANDOM <= 60000",
            ));
        }
        if self.timing == Timing::Async && self.transport != Transport::Iceoryx2 {
            return Err(err(
                "timing",
                "async",
                format!("only with transport iceoryx2, not {}", self.transport),
            ));
        }
        if !self.robots_per_port_worker.is_multiple_of(64)
            || self.robots_per_port_worker > MAX_PROCESS_ROBOTS
        {
            return Err(err(
                "robots_per_port_worker",
                self.robots_per_port_worker,
                format!("0 (auto) or a multiple of 64 up to {MAX_PROCESS_ROBOTS}"),
            ));
        }
        if self.tick_period_ms > 60_000 {
            return Err(err("tick_period_ms", self.tick_period_ms, "0..=60000"));
        }
        if self.deadline_ms == 0 || self.deadline_ms > 3_600_000 {
            return Err(err("deadline_ms", self.deadline_ms, "1..=3600000"));
        }
        let mut seen = std::collections::BTreeSet::new();
        for o in &self.overrides {
            if o.robots.is_empty() {
                return Err(err("overrides.robots", "[]", "at least one robot id"));
            }
            for &id in &o.robots {
                if id >= self.robots {
                    return Err(err(
                        "overrides.robots",
                        id,
                        format!("robot ids 0..{}", self.robots),
                    ));
                }
                if !seen.insert(id) {
                    return Err(err(
                        "overrides.robots",
                        id,
                        "each robot in one override only",
                    ));
                }
            }
            // The medium moves the whole fleet one way: on the grid or not.
            if o.algorithm.is_grid() != self.algorithm.is_grid() {
                return Err(err(
                    "overrides.algorithm",
                    &o.algorithm,
                    format!(
                        "a controller that moves like `algorithm` ({}): {}",
                        self.algorithm,
                        if self.algorithm.is_grid() {
                            "on the grid"
                        } else {
                            "off the grid"
                        }
                    ),
                ));
            }
        }
        if self.transport == Transport::Matrix
            && (self.algorithm != Algorithm::Alpha || !self.overrides.is_empty())
        {
            return Err(err(
                "transport",
                "matrix",
                format!(
                    "only with algorithm alpha (the grid alpha), not {}",
                    self.algorithm
                ),
            ));
        }
        self.check_hosts()?;
        if let Err((field, value, allowed)) = self.faults.check(self.robots, self.steps) {
            return Err(ScenarioError {
                field,
                value,
                allowed,
            });
        }
        // Faults signal robot processes; the in-process engines have none, and a run that
        // quietly ignored them would look like a swarm that survived them.
        if self.transport != Transport::Iceoryx2 {
            let f = &self.faults;
            let scheduled = [
                ("faults.kill", !f.kill.is_empty()),
                ("faults.pause", !f.pause.is_empty()),
                ("faults.respawn_after", f.respawn_after.is_some()),
                ("faults.chaos_kill_rate", f.chaos_kill_rate > 0.0),
            ];
            if let Some((field, _)) = scheduled.iter().find(|(_, on)| *on) {
                return Err(err(
                    field,
                    format!("a fault with transport {}", self.transport),
                    "faults only with transport iceoryx2 (they kill, pause and respawn robot processes)",
                ));
            }
        }
        let p = &self.placement;
        if !(p.spread.is_finite() && p.spread > 0.0 && p.spread <= 1.0) {
            return Err(err(
                "placement.spread",
                p.spread,
                "0 < spread <= 1 (a fraction of radius)",
            ));
        }
        if !(p.min_separation.is_finite()
            && p.min_separation >= 0.0
            && p.min_separation < p.spread * self.radius)
        {
            return Err(err(
                "placement.min_separation",
                p.min_separation,
                format!(
                    "0 <= min_separation < spread × radius ({})",
                    p.spread * self.radius
                ),
            ));
        }
        // `placement.index` only seeds the layout generator: every u32 is a valid layout.
        if let Some(out) = &self.out {
            // An empty path would be the current folder: results would land beside the
            // user's files.
            if out.as_os_str().is_empty() {
                return Err(err("out", "\"\"", "a folder path (not empty)"));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn long_values_and_lines_are_shown_short_and_ranges_one_way() {
        assert_eq!(shown("111"), "111");
        let big = format!("1{}", "0".repeat(308));
        assert_eq!(shown(&big), "1e308");
        let long = "x".repeat(1000);
        assert!(shown(&long).ends_with("… (1000 characters)"));
        let text = format!("robots = {}", "9".repeat(200_000));
        let e = Scenario::from_toml(&text).unwrap_err();
        assert!(e.len() < 2000, "{} characters", e.len());
        let s = Scenario {
            timing: Timing::Async,
            ..Scenario::default()
        };
        let jitter = |v: f64| {
            let mut t = s.clone();
            t.asynchronous.jitter = v;
            t.validate().unwrap_err().allowed
        };
        assert_eq!(jitter(f64::NAN), jitter(1.0));
        assert_eq!(jitter(-1.0), "0..1 (1 excluded)");
    }

    #[test]
    fn defaults_are_valid_and_round_trip_through_toml() {
        let s = Scenario::default();
        s.validate().unwrap();
        let text = toml::to_string(&s).unwrap();
        assert_eq!(Scenario::from_toml(&text).unwrap(), s);
    }

    #[test]
    fn a_python_algorithm_parses_from_a_string_and_round_trips_as_a_table() {
        let a: Algorithm = "python:ctl/my.py:Mine".parse().unwrap();
        let p = a.python().unwrap();
        assert_eq!(
            (p.path.to_str(), p.class.as_deref(), p.grid),
            (Some("ctl/my.py"), Some("Mine"), false)
        );
        assert_eq!(a.to_string(), "python:ctl/my.py:Mine");
        let b: Algorithm = "python:/x/y.py".parse().unwrap();
        assert_eq!(b.python().unwrap().class, None);
        assert!("python:".parse::<Algorithm>().is_err());
        assert!("python:a.py:not a class".parse::<Algorithm>().is_err());
        let s = Scenario::from_toml(
            "algorithm = \"python:a.py:A\"\n[[overrides]]\nrobots = [1]\nalgorithm = \"beta\"\n",
        )
        .unwrap();
        assert_eq!(
            s.algorithm,
            Algorithm::Python(PythonController {
                path: "a.py".into(),
                class: Some("A".into()),
                grid: false
            })
        );
        assert_eq!(s.algorithm_of(1), &Algorithm::Beta);
        assert_eq!(s.algorithm_of(0), &s.algorithm);
        let mut g = s.clone();
        if let Algorithm::Python(p) = &mut g.algorithm {
            p.grid = true;
        }
        // The resolved form (with the grid flag) survives TOML and JSON.
        let back = Scenario::from_toml(&toml::to_string(&g).unwrap()).unwrap();
        assert_eq!(back, g);
        assert!(back.algorithm.is_grid());
        let json: Scenario = serde_json::from_str(&serde_json::to_string(&g).unwrap()).unwrap();
        assert_eq!(json, g);
        assert!(Scenario::from_toml("algorithm = \"gamma\"")
            .unwrap_err()
            .contains("python:FILE.py"));
    }

    #[test]
    fn overrides_name_robots_of_the_fleet_once_and_move_like_the_rest() {
        let with = |robots: Vec<u32>, algorithm: Algorithm| Scenario {
            robots: 4,
            alpha: 1,
            overrides: vec![Override { robots, algorithm }],
            ..Scenario::default()
        };
        assert_eq!(with(vec![1, 2], Algorithm::Beta).validate(), Ok(()));
        assert_eq!(
            with(vec![4], Algorithm::Beta).validate().unwrap_err().field,
            "overrides.robots"
        );
        assert_eq!(
            with(vec![], Algorithm::Beta).validate().unwrap_err().field,
            "overrides.robots"
        );
        assert_eq!(
            with(vec![1, 1], Algorithm::Beta)
                .validate()
                .unwrap_err()
                .field,
            "overrides.robots"
        );
        assert_eq!(
            with(vec![1], Algorithm::Alpha)
                .validate()
                .unwrap_err()
                .field,
            "overrides.algorithm"
        );
    }

    #[test]
    fn unknown_keys_and_bad_values_are_named() {
        assert!(Scenario::from_toml("robotz = 3")
            .unwrap_err()
            .contains("robotz"));
        let s = Scenario {
            alpha: 20,
            ..Scenario::default()
        };
        assert_eq!(s.validate().unwrap_err().field, "alpha");
        let s = Scenario {
            avoid_radius: 2.0,
            ..Scenario::default()
        };
        assert_eq!(s.validate().unwrap_err().field, "avoid_radius");
        let s = Scenario {
            radius: f64::NAN,
            ..Scenario::default()
        };
        assert_eq!(s.validate().unwrap_err().field, "radius");
        assert!(Scenario::from_toml("noise = \"thesis:150\"")
            .unwrap_err()
            .contains("noise"));
    }

    #[test]
    fn follow_options_parse_from_their_names_and_todays_reading_is_reachable() {
        let s = Scenario::from_toml(
            "follow_heading = \"bom\"\nfollow_timing = \"signal\"\nfollow_priority = \"pair\"\nlone_turn = \"uturn\"",
        )
        .unwrap();
        assert_eq!(
            (
                s.follow_heading,
                s.follow_timing,
                s.follow_priority,
                s.lone_turn
            ),
            (
                FollowHeading::Bom,
                FollowTiming::Signal,
                FollowPriority::Pair,
                LoneTurn::Uturn
            )
        );
        s.validate().unwrap();
        assert_eq!("exact".parse::<FollowHeading>(), Ok(FollowHeading::Exact));
        assert_eq!(
            "late".parse::<FollowTiming>(),
            Err("one of sensed, signal".to_string())
        );
        assert_eq!(FollowPriority::Chain.to_string(), "chain");
    }

    #[test]
    fn noise_and_control_parse_from_their_flag_syntax() {
        assert_eq!("none".parse::<Noise>().unwrap(), Noise::None);
        assert_eq!(
            "thesis:25".parse::<Noise>().unwrap(),
            Noise::Thesis { percent: 25.0 }
        );
        assert_eq!(
            "gaussian:0.05".parse::<Noise>().unwrap(),
            Noise::Gaussian { sigma: 0.05 }
        );
        assert!("gaussian:-1".parse::<Noise>().is_err());
        assert!("thesis".parse::<Noise>().is_err());
        assert_eq!(
            "N@100".parse::<ControlInput>().unwrap(),
            ControlInput {
                heading_deg: 90.0,
                from_tick: 100
            }
        );
        assert_eq!(
            "45.5@3".parse::<ControlInput>().unwrap(),
            ControlInput {
                heading_deg: 45.5,
                from_tick: 3
            }
        );
        assert!("45".parse::<ControlInput>().is_err());
    }

    /// The field a TOML text is rejected for, by the parser or by `validate`.
    fn rejected_field(text: &str) -> String {
        match Scenario::from_toml(text) {
            Err(e) => format!("parse: {e}"),
            Ok(s) => s
                .validate()
                .map_or_else(|e| e.field, |()| "accepted".into()),
        }
    }

    #[test]
    fn every_hostile_value_is_named_by_its_field() {
        for (text, field) in [
            ("robots = 0", "robots"),
            ("robots = 1000001", "robots"),
            ("steps = 100000001", "steps"),
            ("alpha = 0", "alpha"),
            ("robots = 5\nalpha = 5", "alpha"),
            ("robots = 100\nalpha = 33", "alpha"),
            ("robots = 1\nalpha = 2", "alpha"),
            ("robots = 1\nbeta = 2", "beta"),
            ("beta = 0", "beta"),
            ("robots = 100\nbeta = 40", "beta"),
            ("radius = 0.0", "radius"),
            ("radius = -1.0", "radius"),
            ("radius = nan", "radius"),
            ("radius = inf", "radius"),
            ("radius = -inf", "radius"),
            ("radius = 1e10", "radius"),
            ("step_length = 0.0", "step_length"),
            ("step_length = 1.0", "step_length"),
            ("step_length = nan", "step_length"),
            ("avoid_radius = 1.0", "avoid_radius"),
            ("avoid_radius = -0.0", "avoid_radius"),
            ("avoid_radius = nan", "avoid_radius"),
            ("bridge_inner_radius = 1.5", "bridge_inner_radius"),
            ("bridge_inner_radius = inf", "bridge_inner_radius"),
            ("noise = \"gaussian:1e10\"", "noise"),
            ("control = \"400@1\"", "control"),
            ("control = \"-361@1\"", "control"),
            ("control = \"90@501\"", "control"),
            ("algorithm = \"alpha\"\ncontrol = \"45@10\"", "control"),
            ("deadline_ms = 0", "deadline_ms"),
            ("deadline_ms = 3600001", "deadline_ms"),
            ("transport = \"matrix\"", "transport"),
            ("out = \"\"", "out"),
            ("[placement]\nspread = 0.0", "placement.spread"),
            ("[placement]\nspread = nan", "placement.spread"),
            (
                "[placement]\nmin_separation = 0.8",
                "placement.min_separation",
            ),
            (
                "[placement]\nmin_separation = -inf",
                "placement.min_separation",
            ),
            ("[faults]\nkill = [\"20@5\"]", "faults.kill"),
            ("[faults]\nkill = [\"#21@5\"]", "faults.kill"),
            ("[faults]\nkill = [\"3@501\"]", "faults.kill"),
            ("[faults]\npause = [\"3@5+0\"]", "faults.pause"),
            ("[faults]\npause = [\"3@450+51\"]", "faults.pause"),
            ("[faults]\npause = [\"3@5+10\", \"3@10+1\"]", "faults.pause"),
            ("[faults]\nrespawn_after = 0", "faults.respawn_after"),
            ("[faults]\nrespawn_after = 501", "faults.respawn_after"),
            (
                "[faults]\nrespawn_after = 5\nmax_restarts = 0",
                "faults.max_restarts",
            ),
            ("[faults]\nrestart_window = 0", "faults.restart_window"),
            ("[faults]\nchaos_kill_rate = 2.0", "faults.chaos_kill_rate"),
            ("[faults]\nchaos_kill_rate = nan", "faults.chaos_kill_rate"),
            // Faults signal processes: the in-process engines refuse them.
            (
                "transport = \"inproc\"\n[faults]\nkill = [\"3@5\"]",
                "faults.kill",
            ),
            (
                "transport = \"inproc\"\n[faults]\npause = [\"3@5+2\"]",
                "faults.pause",
            ),
            (
                "transport = \"matrix\"\nalgorithm = \"alpha\"\n[faults]\nrespawn_after = 5",
                "faults.respawn_after",
            ),
            (
                "transport = \"inproc\"\n[faults]\nchaos_kill_rate = 0.1",
                "faults.chaos_kill_rate",
            ),
            ("[[hosts]]\nname = \"b\"\nendpoint = \"tls/h:7447\"", "keys"),
            ("keys = \"k\"\n[[hosts]]\nname = \"b/*\"\nendpoint = \"tls/h:7447\"", "hosts.name"),
            ("keys = \"k\"\n[[hosts]]\nname = \"b\"\nendpoint = \"tcp/h:7447\"", "hosts.endpoint"),
            ("keys = \"k\"\n[[hosts]]\nname = \"b\"\nendpoint = \"tls/h:0\"", "hosts.endpoint"),
            ("keys = \"k\"\n[[hosts]]\nname = \"b\"\nendpoint = \"tls/h:1\"\nrobots = 21", "hosts.robots"),
            ("keys = \"k\"\n[[hosts]]\nname = \"b\"\nendpoint = \"tls/h:1\"\nrobots = 0", "hosts.robots"),
            ("keys = \"k\"\n[[hosts]]\nname = \"b\"\nendpoint = \"tls/h:1\"\npercent = 101.0", "hosts.percent"),
            ("keys = \"k\"\n[[hosts]]\nname = \"b\"\nendpoint = \"tls/h:1\"\npercent = nan", "hosts.percent"),
            ("keys = \"k\"\n[[hosts]]\nname = \"b\"\nendpoint = \"tls/h:1\"\nrobots = 2\npercent = 5.0", "hosts.percent"),
            ("keys = \"k\"\n[[hosts]]\nname = \"b\"\nendpoint = \"tls/h:1\"\n[[hosts]]\nname = \"b\"\nendpoint = \"tls/i:1\"", "hosts.name"),
            ("transport = \"inproc\"\nkeys = \"k\"\n[[hosts]]\nname = \"b\"\nendpoint = \"tls/h:1\"", "hosts"),
        ] {
            assert_eq!(rejected_field(text), field, "{text}");
        }
    }

    #[test]
    fn hosts_take_the_last_ids_by_count_percentage_or_an_equal_share() {
        let s = Scenario::from_toml(
            "robots = 40\nkeys = \"k\"\n[[hosts]]\nname = \"b\"\nendpoint = \"tls/h:1\"\nrobots = 10\n[[hosts]]\nname = \"c\"\nendpoint = \"tls/i:1\"\npercent = 25.0\n[[hosts]]\nname = \"d\"\nendpoint = \"tls/j:1\"",
        )
        .unwrap();
        assert_eq!(s.validate(), Ok(()));
        assert_eq!(s.host_shares(), vec![10, 10, 10]);
        assert_eq!(s.host_ids(), vec![10..20, 20..30, 30..40]);
    }

    #[test]
    fn values_at_the_edges_of_their_ranges_are_accepted() {
        for text in [
            "robots = 1",
            "robots = 1\nalpha = 1\nbeta = 1",
            "robots = 2\nalpha = 1",
            "robots = 33\nalpha = 32\nbeta = 32",
            "robots = 1000\nalpha = 32",
            "steps = 0",
            "steps = 0\ncontrol = \"N@0\"",
            "radius = 1e9\nstep_length = 1.0\navoid_radius = 1.0\nbridge_inner_radius = 2.0",
            "noise = \"thesis:99.9\"",
            "noise = \"gaussian:0\"",
            "control = \"-360@500\"",
            "algorithm = \"alpha\"\ncontrol = \"-90@0\"",
            "deadline_ms = 1",
            "[placement]\nindex = 4294967295\nspread = 1.0\nmin_separation = 0.0",
            "[faults]\nkill = [\"19@500\", \"#20@0\", \"100%@3\"]\npause = [\"7@0+500\"]",
            "[faults]\npause = [\"7@1+10\", \"7@12+1\", \"8@1+10\"]",
            "[faults]\nrespawn_after = 500\nmax_restarts = 1\nrestart_window = 1",
            "[faults]\nchaos_kill_rate = 1.0",
            "seed = 18446744073709551615",
        ] {
            assert_eq!(rejected_field(text), "accepted", "{text}");
        }
    }

    #[test]
    fn unknown_keys_and_wrong_types_are_rejected_by_the_parser_with_the_key() {
        for (text, key) in [
            ("robotz = 3", "robotz"),
            ("[placement]\nindx = 1", "indx"),
            ("[faults]\nkil = []", "kil"),
            ("[extra]\nx = 1", "extra"),
            ("robots = \"many\"", "robots"),
            ("robots = -1", "robots"),
            ("robots = 4294967296", "robots"),
            ("radius = \"1\"", "radius"),
            ("poses = 1", "poses"),
            ("algorithm = \"gamma\"", "algorithm"),
            ("transport = \"tcp\"", "transport"),
            ("follow_heading = \"sector\"", "follow_heading"),
            ("follow_timing = \"late\"", "follow_timing"),
            ("follow_priority = 1", "follow_priority"),
            ("lone_turn = \"spin\"", "lone_turn"),
            ("noise = \"thesis:nan\"", "noise"),
            ("control = \"nan@1\"", "control"),
            ("[faults]\nkill = [\"nan%@1\"]", "kill"),
            ("[faults]\nkill = \"3@1\"", "kill"),
        ] {
            let e = Scenario::from_toml(text).expect_err(text);
            assert!(e.contains(key), "{text}: {e}");
        }
    }

    #[test]
    fn async_settings_that_would_stop_a_clock_or_go_back_in_time_are_rejected() {
        for (text, field) in [
            ("[asynchronous]\njitter = 1.0", "asynchronous.jitter"),
            (
                "[asynchronous]\ndrift_ppm = 1000000.0",
                "asynchronous.drift_ppm",
            ),
            (
                "[asynchronous]\nradio_loss = nan",
                "asynchronous.radio_loss",
            ),
            (
                "[asynchronous]\nradio_delay = \"50000+20000\"",
                "asynchronous.radio_delay",
            ),
        ] {
            assert_eq!(rejected_field(text), field, "{text}");
        }
        for text in [
            "[asynchronous]\njitter = 0.999\ndrift_ppm = 999999.0",
            "[asynchronous]\nradio_delay = \"40000+20000\"",
        ] {
            assert_eq!(rejected_field(text), "accepted", "{text}");
        }
        // A delay built in code with a negative part whose sum looks fine.
        let mut s = Scenario::default();
        s.asynchronous.radio_delay = Delay {
            fixed_ms: -10.0,
            random_ms: 20.0,
        };
        assert_eq!(s.validate().unwrap_err().field, "asynchronous.radio_delay");
    }

    mod properties {
        use super::super::*;
        use proptest::prelude::*;

        /// A TOML value literal of any type, biased toward the ones the scenario uses.
        fn literal() -> BoxedStrategy<String> {
            prop_oneof![
                any::<i64>().prop_map(|v| v.to_string()),
                (0i64..40).prop_map(|v| v.to_string()),
                any::<f64>().prop_map(|v| format!("{v:?}")),
                (0.0f64..2.0).prop_map(|v| format!("{v:?}")),
                prop_oneof![
                    Just("nan"),
                    Just("+inf"),
                    Just("-inf"),
                    Just("-0.0"),
                    Just("1e400"),
                    Just("true"),
                    Just("false"),
                    Just("[]"),
                    Just("{}"),
                ]
                .prop_map(String::from),
                prop_oneof![
                    Just("alpha"),
                    Just("alpha-grid"),
                    Just("alpha-continuous"),
                    Just("beta"),
                    Just("improved"),
                    Just("exact"),
                    Just("bom"),
                    Just("sensed"),
                    Just("signal"),
                    Just("chain"),
                    Just("pair"),
                    Just("uturn"),
                    Just("keep"),
                    Just("iceoryx2"),
                    Just("inproc"),
                    Just("matrix"),
                    Just("lockstep"),
                    Just("async"),
                    Just("20+10"),
                    Just("-1+5"),
                    Just("none"),
                    Just("thesis:25"),
                    Just("thesis:nan"),
                    Just("gaussian:0.05"),
                    Just("gaussian:-1"),
                    Just("N@10"),
                    Just("45@10"),
                    Just("inf@1"),
                    Just("out-folder"),
                    Just(""),
                ]
                .prop_map(|s| format!("{s:?}")),
                "\\PC{0,12}".prop_map(|s| format!("{s:?}")),
                prop::collection::vec(fault_spec(), 0..4)
                    .prop_map(|v| format!("[{}]", v.join(", "))),
            ]
            .boxed()
        }

        /// A kill or pause string, mostly well-formed.
        fn fault_spec() -> BoxedStrategy<String> {
            let target = prop_oneof![
                (0u32..25).prop_map(|i| i.to_string()),
                (0u32..25, 0u32..25).prop_map(|(a, b)| format!("{a},{b}")),
                (0u32..25).prop_map(|n| format!("#{n}")),
                (-10.0f64..120.0).prop_map(|p| format!("{p}%")),
                "\\PC{0,5}",
            ];
            prop_oneof![
                (target.clone(), 0u64..600).prop_map(|(t, k)| format!("{t}@{k}")),
                (target, 0u64..600, 0u64..600).prop_map(|(t, k, d)| format!("{t}@{k}+{d}")),
                any::<u64>().prop_map(|d| format!("1@1+{d}")),
            ]
            .prop_map(|s| format!("{s:?}"))
            .boxed()
        }

        const KEYS: &[&str] = &[
            "robots",
            "steps",
            "seed",
            "algorithm",
            "alpha",
            "beta",
            "radius",
            "step_length",
            "noise",
            "avoid_radius",
            "bridge_inner_radius",
            "collision_avoidance",
            "bridge_avoidance",
            "follow_heading",
            "follow_timing",
            "follow_priority",
            "lone_turn",
            "control",
            "transport",
            "timing",
            "deadline_ms",
            "tick_period_ms",
            "affinity",
            "robots_per_port_worker",
            "out",
            "poses",
            "robot_processes",
            "bogus",
        ];
        const ASYNC: &[&str] = &[
            "physics_hz",
            "time_scale",
            "sense_hz",
            "control_hz",
            "jitter",
            "drift_ppm",
            "radio_delay",
            "radio_loss",
            "liveness_ms",
            "bogus",
        ];
        const PLACEMENT: &[&str] = &["index", "spread", "min_separation", "bogus"];
        const FAULTS: &[&str] = &[
            "kill",
            "pause",
            "respawn_after",
            "max_restarts",
            "restart_window",
            "chaos_kill_rate",
            "bogus",
        ];

        fn lines(keys: &'static [&'static str]) -> impl Strategy<Value = String> {
            prop::collection::vec((prop::sample::select(keys), literal()), 0..6).prop_map(|kv| {
                kv.into_iter()
                    .map(|(k, v)| format!("{k} = {v}\n"))
                    .collect::<String>()
            })
        }

        /// Scenario-shaped TOML: known and unknown keys, any value types, optional tables.
        fn tomlish() -> impl Strategy<Value = String> {
            (
                lines(KEYS),
                prop::option::of(lines(PLACEMENT)),
                prop::option::of(lines(FAULTS)),
                prop::option::of(lines(ASYNC)),
            )
                .prop_map(|(top, placement, faults, asynchronous)| {
                    let mut t = top;
                    if let Some(a) = asynchronous {
                        t.push_str("[asynchronous]\n");
                        t.push_str(&a);
                    }
                    if let Some(p) = placement {
                        t.push_str("[placement]\n");
                        t.push_str(&p);
                    }
                    if let Some(f) = faults {
                        t.push_str("[faults]\n");
                        t.push_str(&f);
                    }
                    t
                })
        }

        /// Any accepted scenario survives a TOML round trip unchanged and still valid.
        fn round_trips(text: &str) -> Result<bool, TestCaseError> {
            let Ok(s) = Scenario::from_toml(text) else {
                return Ok(false);
            };
            if s.validate().is_err() {
                return Ok(false);
            }
            let back = toml::to_string(&s)
                .map_err(|e| TestCaseError::fail(format!("serialising {s:?}: {e}")))?;
            let again = Scenario::from_toml(&back)
                .map_err(|e| TestCaseError::fail(format!("reparsing {back:?}: {e}")))?;
            prop_assert_eq!(&again, &s, "{}", back);
            prop_assert!(again.validate().is_ok());
            Ok(true)
        }

        proptest! {
            #![proptest_config(ProptestConfig::with_cases(512))]

            #[test]
            fn the_parser_never_panics_on_arbitrary_text(text in "\\PC{0,200}") {
                round_trips(&text)?;
            }

            #[test]
            fn the_parser_never_panics_on_arbitrary_bytes(bytes in prop::collection::vec(any::<u8>(), 0..200)) {
                round_trips(&String::from_utf8_lossy(&bytes))?;
            }

            #[test]
            fn accepted_toml_ish_scenarios_survive_a_round_trip(text in tomlish()) {
                round_trips(&text)?;
            }

            #[test]
            fn scenarios_built_from_arbitrary_fields_validate_without_panic_and_round_trip(s in scenario()) {
                if s.validate().is_ok() {
                    let text = toml::to_string(&s).map_err(|e| TestCaseError::fail(e.to_string()))?;
                    prop_assert!(round_trips(&text)?, "{}", text);
                }
            }

            #[test]
            fn edited_scenario_files_never_panic_and_round_trip_when_accepted(
                s in scenario(),
                edits in prop::collection::vec((any::<prop::sample::Index>(), 0u8..4, literal()), 0..3),
            ) {
                let Ok(text) = toml::to_string(&s) else { return Ok(()) };
                let mut lines: Vec<String> = text.lines().map(String::from).collect();
                for (at, how, value) in edits {
                    if lines.is_empty() {
                        break;
                    }
                    let i = at.index(lines.len());
                    match how {
                        // Another value for the same key.
                        0 | 1 => if let Some((k, _)) = lines[i].split_once(" = ") {
                            lines[i] = format!("{k} = {value}");
                        },
                        2 => { lines.remove(i); }
                        _ => lines.insert(i, format!("bogus = {value}")),
                    }
                }
                round_trips(&lines.join("\n"))?;
            }
        }

        /// Each field is the default's or, now and then, an arbitrary (often hostile) one.
        fn scenario() -> BoxedStrategy<Scenario> {
            fn maybe<T: std::fmt::Debug>(
                s: impl Strategy<Value = T>,
            ) -> impl Strategy<Value = Option<T>> {
                prop::option::weighted(0.12, s)
            }
            let small = || prop_oneof![4 => 0u32..40, 1 => any::<u32>()];
            let ticks = || prop_oneof![4 => 0u64..700, 1 => any::<u64>()];
            (
                (
                    maybe(small()),
                    maybe(ticks()),
                    maybe(any::<u64>()),
                    maybe(prop::sample::select(vec![
                        Algorithm::Alpha,
                        Algorithm::AlphaContinuous,
                        Algorithm::Beta,
                        Algorithm::Improved,
                    ])),
                    maybe(small()),
                    maybe(small()),
                )
                    .boxed(),
                (
                    maybe(float()),
                    maybe(float()),
                    maybe(float()),
                    maybe(float()),
                    maybe(prop_oneof![
                        Just(Noise::None),
                        float().prop_map(|percent| Noise::Thesis { percent: percent * 50.0 }),
                        float().prop_map(|sigma| Noise::Gaussian { sigma }),
                    ]),
                    maybe((float(), ticks()).prop_map(|(h, t)| ControlInput {
                        heading_deg: if h.is_finite() { (h * 200.0).round() } else { h },
                        from_tick: t,
                    })),
                )
                    .boxed(),
                (
                    maybe(prop::sample::select(vec![
                        Transport::Iceoryx2,
                        Transport::Inproc,
                        Transport::Matrix,
                    ])),
                    maybe(prop_oneof![0u64..5000, any::<u64>()]),
                    maybe((any::<u32>(), float(), float())),
                    maybe(prop_oneof![
                        Just(std::path::PathBuf::new()),
                        "[a-z/]{1,12}".prop_map(std::path::PathBuf::from),
                    ]),
                    any::<bool>(),
                )
                    .boxed(),
                (
                    maybe(prop::collection::vec(fault_spec(), 1..3)),
                    maybe(prop::collection::vec(fault_spec(), 1..3)),
                    maybe(ticks()),
                    maybe(small()),
                    maybe(ticks()),
                    maybe(float()),
                )
                    .boxed(),
            )
                .prop_map(|(a, b, c, d)| {
                    let mut s = Scenario::default();
                    macro_rules! set {
                        ($($v:expr => $f:expr),* $(,)?) => { $( if let Some(v) = $v { $f = v; } )* };
                    }
                    set!(a.0 => s.robots, a.1 => s.steps, a.2 => s.seed, a.3 => s.algorithm,
                        a.4 => s.alpha, a.5 => s.beta, b.0 => s.radius, b.1 => s.step_length,
                        b.2 => s.avoid_radius, b.3 => s.bridge_inner_radius, b.4 => s.noise,
                        c.0 => s.transport, c.1 => s.deadline_ms,
                        d.3 => s.faults.max_restarts, d.4 => s.faults.restart_window,
                        d.5 => s.faults.chaos_kill_rate);
                    s.faults.respawn_after = d.2;
                    s.control = b.5.or(s.control);
                    if let Some((index, spread, min_separation)) = c.2 {
                        s.placement = Placement { index, spread, min_separation, seed: None };
                    }
                    s.out = c.3.or(s.out);
                    s.poses = c.4;
                    // Kill and pause strings that parse; the others are the parser's business.
                    let unquote = |v: &String| v.trim_matches('"').to_string();
                    s.faults.kill = d.0.unwrap_or_default().iter().filter_map(|k| unquote(k).parse().ok()).collect();
                    s.faults.pause = d.1.unwrap_or_default().iter().filter_map(|p| unquote(p).parse().ok()).collect();
                    s
                })
                .boxed()
        }

        /// Floats with the hostile ones well represented.
        fn float() -> BoxedStrategy<f64> {
            prop_oneof![
                4 => 0.0f64..1.5,
                1 => any::<f64>(),
                1 => prop_oneof![
                    Just(f64::NAN),
                    Just(f64::INFINITY),
                    Just(f64::NEG_INFINITY),
                    Just(-0.0),
                    Just(f64::MIN_POSITIVE),
                    Just(5e-324),
                    Just(f64::MAX),
                ],
            ]
            .boxed()
        }
    }
}
