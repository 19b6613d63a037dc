//! The fault schedule: kills, pauses, respawns, radio and sensor faults, and random chaos.
//!
//! Syntax (flags and TOML strings alike):
//! - `--kill ID@TICK`, `--kill ID,ID,...@TICK`: SIGKILL those robots at TICK;
//!   `--kill #N@TICK`: N robots drawn at random among the live; `--kill P%@TICK`: P % of
//!   the live robots (rounded down, at least one when P > 0); `--kill region(X0..X1,Y0..Y1)@TICK`:
//!   the live robots inside that rectangle (bounds included) in the snapshot of TICK.
//! - `--pause TARGET@TICK+DURATION`: SIGSTOP at TICK, SIGCONT DURATION ticks later.
//! - `--respawn-after T`: every dead robot is started again T ticks after it died, with
//!   its identity and its last true pose, at most `max_restarts` times within
//!   `restart_window` ticks (then it stays dead).
//! - `--chaos-kill-rate R`: each live robot is killed with probability R per tick (seeded).
//! - `--chaos KIND:RATE[:FOR]`: each live robot starts a fault of KIND with probability RATE
//!   per tick ([`chaos`]).

use crate::scenario::error::ScenarioError;
use crate::settings::{Allowed, File, Flag, Parsed, Shown, Syntax, Value};
use crate::wire::RobotTruth;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// Which robots a fault hits.
#[derive(Clone, Debug, PartialEq)]
pub enum Target {
    /// These robots.
    Ids(Vec<u32>),
    /// This many live robots, drawn at random.
    Count(u32),
    /// This percentage of the live robots, drawn at random.
    Percent(f64),
    /// The live robots inside this region at the fault's tick.
    Region(Region),
}

/// A rectangle of the arena, bounds included: `x[0] <= x <= x[1]`, `y[0] <= y <= y[1]`
/// (TOML `{ x = [X0, X1], y = [Y0, Y1] }`, text `region(X0..X1,Y0..Y1)`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Region {
    /// From, to.
    pub x: [f64; 2],
    /// From, to.
    pub y: [f64; 2],
}

impl Region {
    /// Whether its bounds are finite and it is not empty (`X0 < X1`, `Y0 < Y1`).
    pub fn valid(&self) -> bool {
        let [x0, x1] = self.x;
        let [y0, y1] = self.y;
        [x0, x1, y0, y1].iter().all(|v| v.is_finite()) && x0 < x1 && y0 < y1
    }

    /// The live robots of `truths` (robot `i` the `i`-th) inside it, ascending.
    pub fn robots_in<'a>(&self, truths: impl IntoIterator<Item = &'a RobotTruth>) -> Vec<u32> {
        let inside = |t: &RobotTruth| {
            (self.x[0]..=self.x[1]).contains(&t.x) && (self.y[0]..=self.y[1]).contains(&t.y)
        };
        truths
            .into_iter()
            .enumerate()
            .filter(|(_, t)| t.alive == 1 && inside(t))
            .map(|(i, _)| i as u32)
            .collect()
    }
}

impl FromStr for Region {
    type Err = SpecError;
    fn from_str(s: &str) -> Result<Self, SpecError> {
        let bad = || SpecError::Region(s.into());
        let body = s
            .strip_prefix("region(")
            .and_then(|b| b.strip_suffix(')'))
            .ok_or_else(bad)?;
        let (x, y) = body.split_once(',').ok_or_else(bad)?;
        let span = |t: &str| -> Result<[f64; 2], SpecError> {
            let (a, b) = t.split_once("..").ok_or_else(bad)?;
            Ok([a.parse().map_err(|_| bad())?, b.parse().map_err(|_| bad())?])
        };
        let r = Region {
            x: span(x)?,
            y: span(y)?,
        };
        if !r.valid() {
            return Err(bad());
        }
        Ok(r)
    }
}

impl fmt::Display for Region {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "region({}..{},{}..{})",
            self.x[0], self.x[1], self.y[0], self.y[1]
        )
    }
}

impl FromStr for Target {
    type Err = SpecError;
    fn from_str(s: &str) -> Result<Self, SpecError> {
        if let Some(n) = s.strip_prefix('#') {
            return n
                .parse()
                .map(Target::Count)
                .map_err(|_| SpecError::Count(s.into()));
        }
        if s.starts_with("region(") {
            return s.parse().map(Target::Region);
        }
        if let Some(p) = s.strip_suffix('%') {
            let v: f64 = p.parse().map_err(|_| SpecError::Percent(s.into()))?;
            if !(v.is_finite() && v > 0.0 && v <= 100.0) {
                return Err(SpecError::PercentRange(s.into()));
            }
            return Ok(Target::Percent(v));
        }
        let ids: Result<Vec<u32>, _> = s.split(',').map(str::parse).collect();
        ids.map(Target::Ids)
            .map_err(|_| SpecError::Target(s.into()))
    }
}

impl fmt::Display for Target {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Target::Ids(ids) => {
                f.write_str(&ids.iter().map(u32::to_string).collect::<Vec<_>>().join(","))
            }
            Target::Count(n) => write!(f, "#{n}"),
            Target::Percent(p) => write!(f, "{p}%"),
            Target::Region(r) => write!(f, "{r}"),
        }
    }
}

/// `TARGET@TICK`: kill.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub struct KillSpec {
    /// Who.
    pub target: Target,
    /// When.
    pub tick: u64,
}

/// `TARGET@TICK+DURATION`: pause, then resume.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub struct PauseSpec {
    /// Who.
    pub target: Target,
    /// When the pause starts.
    pub tick: u64,
    /// How many ticks it lasts.
    pub duration: u64,
}

impl FromStr for KillSpec {
    type Err = SpecError;
    fn from_str(s: &str) -> Result<Self, SpecError> {
        let (t, tick) = s
            .rsplit_once('@')
            .ok_or_else(|| SpecError::Kill(s.into()))?;
        Ok(Self {
            target: t.parse()?,
            tick: tick.parse().map_err(|_| SpecError::KillTick(s.into()))?,
        })
    }
}

impl FromStr for PauseSpec {
    type Err = SpecError;
    fn from_str(s: &str) -> Result<Self, SpecError> {
        let bad = || SpecError::Pause(s.into());
        let (t, rest) = s.rsplit_once('@').ok_or_else(bad)?;
        let (tick, dur) = rest.split_once('+').ok_or_else(bad)?;
        Ok(Self {
            target: t.parse()?,
            tick: tick.parse().map_err(|_| bad())?,
            duration: dur.parse().map_err(|_| bad())?,
        })
    }
}

macro_rules! string_serde {
    ($t:ty, $fmt:expr) => {
        impl TryFrom<String> for $t {
            type Error = SpecError;
            fn try_from(s: String) -> Result<Self, SpecError> {
                s.parse()
            }
        }
        impl From<$t> for String {
            fn from(v: $t) -> String {
                #[allow(clippy::redundant_closure_call)]
                ($fmt)(&v)
            }
        }
    };
}
string_serde!(KillSpec, |k: &KillSpec| format!("{}@{}", k.target, k.tick));
string_serde!(PauseSpec, |p: &PauseSpec| format!(
    "{}@{}+{}",
    p.target, p.tick, p.duration
));

/// What a radio fault does to broadcasts, in lockstep.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RadioFaultKind {
    /// The robots' broadcasts are lost to everyone; they still hear.
    Mute,
    /// The robots' frames carry no broadcasts; they are still heard.
    Deaf,
    /// No broadcast crosses the line.
    Partition,
    /// The robots measure every range as `range × scale + offset`.
    SensorBias,
    /// The robots' frames repeat the last frame they got before the fault.
    SensorFreeze,
}

impl RadioFaultKind {
    /// The kind as a schedule names it (`kind = "sensor-bias"`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Mute => "mute",
            Self::Deaf => "deaf",
            Self::Partition => "partition",
            Self::SensorBias => "sensor-bias",
            Self::SensorFreeze => "sensor-freeze",
        }
    }
}

/// A sensor bias: a measured range becomes `range × scale + offset`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Bias {
    /// Factor, > 0.
    pub scale: f64,
    /// Offset, in the units of `r`.
    pub offset: f64,
}

/// A line across the arena: `x = X` or `y = Y`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Line {
    /// The vertical line `x = X`.
    X(f64),
    /// The horizontal line `y = Y`.
    Y(f64),
}

/// A radio fault over a span of ticks: it acts on the frames of ticks
/// `at + 1 ..= at + for` (like a kill at `at`, applied after tick `at` is recorded).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RadioFault {
    /// What it does.
    pub kind: RadioFaultKind,
    /// The robots it hits (mute, deaf).
    #[serde(default)]
    pub robots: Vec<u32>,
    /// The line no broadcast crosses (partition).
    #[serde(default)]
    pub line: Option<Line>,
    /// The bias of a sensor-bias.
    #[serde(default)]
    pub bias: Option<Bias>,
    /// The region whose live robots at tick `at` it hits, `robots` then filled by
    /// [`RadioFault::resolve`].
    #[serde(default)]
    pub region: Option<Region>,
    /// Whether `--chaos` drew it (else the schedule holds it).
    #[serde(default)]
    pub chaos: bool,
    /// The tick it starts after.
    pub at: u64,
    /// How many ticks it lasts.
    pub r#for: u64,
}

impl RadioFault {
    /// Whether it acts on the frames of `tick`.
    pub fn active(&self, tick: u64) -> bool {
        tick > self.at && tick - self.at <= self.r#for
    }

    /// At tick `at`, a region's fault takes as its robots the live robots inside the
    /// region in `truths`, the world of that tick (robot `i` the `i`-th).
    pub fn resolve<'a>(&mut self, tick: u64, truths: impl IntoIterator<Item = &'a RobotTruth>) {
        if let (Some(r), true) = (self.region, tick == self.at) {
            self.robots = r.robots_in(truths);
        }
    }
}

/// The radio faults of `tick`, in the world `truths` gives of it (robot `i` the
/// `i`-th, asked for only when needed): the regions of the faults starting after `tick`
/// resolved ([`RadioFault::resolve`]), the faults `chaos` draws at `tick` added, and
/// drawn ones over before `tick` dropped. Every process that senses or logs calls it at
/// every tick, so all hold the same faults.
pub fn radio_faults_at<'a, I: IntoIterator<Item = &'a RobotTruth>>(
    faults: &mut Vec<RadioFault>,
    chaos: &[ChaosDraw],
    seed: u64,
    tick: u64,
    truths: impl FnOnce() -> I,
) {
    let regions = faults.iter().any(|f| f.region.is_some() && f.at == tick);
    if !regions && chaos.is_empty() {
        return;
    }
    let truths: Vec<&RobotTruth> = truths().into_iter().collect();
    for f in faults.iter_mut() {
        f.resolve(tick, truths.iter().copied());
    }
    faults.retain(|f| !(f.chaos && f.at.saturating_add(f.r#for) < tick));
    faults.extend(
        chaos
            .iter()
            .filter_map(|c| c.radio_at(seed, tick, truths.iter().copied())),
    );
}

/// The most kills, and the most pauses, one schedule may hold (a scheduled fault per
/// tick of a 100,000-tick run; a chaos rate covers anything denser).
pub const MAX_SCHEDULED: usize = 100_000;

crate::settings::settings! {
    /// All faults of a run (`[faults]`).
    #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
    #[serde(deny_unknown_fields, default)]
    pub struct FaultSchedule {
        kill: Vec<KillSpec> = Vec::new(),
            "Kill robots: ID[,ID...]@TICK, #N@TICK (N random live robots), P%@TICK or region(X0..X1,Y0..Y1)@TICK (the live robots inside); repeatable"
            => Flag::new("TARGET@TICK")
                .syntax(Syntax::Append)
                .allowed(Allowed::Text("ticks within the run, robots of the fleet".into()));
        pause: Vec<PauseSpec> = Vec::new(),
            "Pause robots (SIGSTOP, then SIGCONT): TARGET@TICK+DURATION, e.g. 7@100+50; repeatable"
            => Flag::new("TARGET@TICK+D").syntax(Syntax::Append).allowed(Allowed::Text(
                "whole pauses within the run; one robot's pauses neither overlap nor touch".into(),
            ));
        respawn_after: Option<u64> = None,
            "Respawn every dead robot this many ticks after its death, at its last pose"
            => Flag::new("TICKS").unset("never").allowed(Allowed::Text("1..=steps".into()));
        max_restarts: u32 = 3,
            "Restart limit: at most K respawns of one robot within --restart-window ticks"
            => Flag::new("K").allowed(Allowed::Text("at least 1 with respawn_after".into()));
        restart_window: u64 = 1000, "Window of the restart limit, ticks"
            => Flag::new("TICKS").allowed(Allowed::Text("at least 1".into()));
        chaos_kill_rate: f64 = 0.0, "Random kills: probability per live robot per tick, seeded (= --chaos kill:RATE)"
            => Flag::new("RATE").allowed(Allowed::Text("a probability in [0, 1]".into()));
        chaos: Vec<ChaosSpec> = Vec::new(),
            "Random faults: each live robot starts one of KIND with probability RATE per tick, lasting FOR ticks, seeded; KIND kill (no FOR), pause, mute, deaf or sensor-freeze; repeatable"
            => Flag::new("KIND:RATE[:FOR]").syntax(Syntax::Append).allowed(Allowed::Text(
                "RATE in [0, 1], FOR 1..=steps; mute, deaf and sensor-freeze in lockstep only".into(),
            ));
        schedule: Vec<FaultEntry> = Vec::new(),
            "Faults as data: [[faults.schedule]] with kind (kill, pause, respawn, mute, deaf, partition, sensor-bias, sensor-freeze, clock-step), robots, at, for, line, scale, offset, offset_ms"
            => File::new(Allowed::Text("see docs/faults.md".into()));
    }
}

/// What a `[[faults.schedule]]` entry does.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FaultKind {
    /// SIGKILL `robots` at `at` (as `--kill`).
    Kill,
    /// SIGSTOP `robots` at `at`, SIGCONT `for` ticks later (as `--pause`).
    Pause,
    /// Respawn every dead robot `for` ticks after its death (as `--respawn-after`).
    Respawn,
    /// `robots`' broadcasts are lost to everyone for `for` ticks (lockstep).
    Mute,
    /// `robots` hear no broadcast for `for` ticks (lockstep).
    Deaf,
    /// No broadcast crosses `line` for `for` ticks (lockstep).
    Partition,
    /// `robots` measure ranges as `range × scale + offset` for `for` ticks (lockstep).
    SensorBias,
    /// `robots`' frames repeat their frame of tick `at` for `for` ticks (lockstep).
    SensorFreeze,
    /// `robots`' clocks jump by `offset_ms` at tick `at` (async).
    ClockStep,
}

/// The robots of an entry: ids, `"#N"` (N drawn from the seed), or a region.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Robots {
    /// These robots.
    Ids(Vec<u32>),
    /// `"#N"`.
    Drawn(String),
    /// `{ region = { x = [X0, X1], y = [Y0, Y1] } }`: the live robots inside at `at`.
    Area {
        /// The region.
        region: Region,
    },
}

impl Robots {
    /// The robots known before the run, of schedule entry `entry`: ids, or `"#N"` drawn
    /// from the seed (the same draw in every process, whatever is alive); none for a
    /// region (resolved at its tick).
    fn fixed(&self, seed: u64, fleet: u32, entry: u64) -> Vec<u32> {
        match self {
            Robots::Ids(ids) => ids.clone(),
            Robots::Drawn(s) => match s.parse() {
                Ok(Target::Count(n)) => drawn(seed, fleet, entry, n),
                _ => vec![],
            },
            Robots::Area { .. } => vec![],
        }
    }
}

impl Default for Robots {
    fn default() -> Self {
        Self::Ids(Vec::new())
    }
}

/// One `[[faults.schedule]]` entry.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultEntry {
    /// What it does.
    pub kind: FaultKind,
    /// Whom it hits (kill, pause, mute, deaf).
    #[serde(default)]
    pub robots: Robots,
    /// The line of a partition: `{ x = X }` or `{ y = Y }`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub line: Option<Line>,
    /// A sensor-bias's factor (default 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scale: Option<f64>,
    /// A sensor-bias's offset (default 0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub offset: Option<f64>,
    /// A clock-step's jump, ms (run clock): > 0 forward, < 0 back.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub offset_ms: Option<f64>,
    /// The tick it starts after (kill, pause, mute, deaf, partition).
    #[serde(default)]
    pub at: u64,
    /// How many ticks it lasts (pause, mute, deaf, partition; respawn: the delay).
    #[serde(default)]
    pub r#for: u64,
}

impl Shown for FaultEntry {
    fn show(&self) -> String {
        format!("{self:?}")
    }
}

impl FaultSchedule {
    /// Whether any fault is scheduled.
    pub fn is_empty(&self) -> bool {
        self.kill.is_empty()
            && self.pause.is_empty()
            && self.respawn_after.is_none()
            && self.chaos_kill_rate == 0.0
            && self.chaos.is_empty()
            && self.schedule.is_empty()
    }

    /// The schedule with its `[[faults.schedule]]` kills, pauses and respawn laid into
    /// `kill`, `pause` and `respawn_after` (what the fleet carries out); radio faults
    /// are [`FaultSchedule::radio`]'s. Call on a checked schedule.
    pub fn expanded(&self) -> FaultSchedule {
        let mut f = self.clone();
        for e in std::mem::take(&mut f.schedule) {
            let target = match &e.robots {
                Robots::Ids(ids) => Target::Ids(ids.clone()),
                Robots::Drawn(s) => s.parse().unwrap_or(Target::Ids(vec![])),
                Robots::Area { region } => Target::Region(*region),
            };
            match e.kind {
                FaultKind::Kill => f.kill.push(KillSpec { target, tick: e.at }),
                FaultKind::Pause => f.pause.push(PauseSpec {
                    target,
                    tick: e.at,
                    duration: e.r#for,
                }),
                FaultKind::Respawn => f.respawn_after = Some(e.r#for),
                FaultKind::Mute
                | FaultKind::Deaf
                | FaultKind::Partition
                | FaultKind::SensorBias
                | FaultKind::SensorFreeze
                | FaultKind::ClockStep => {}
            }
        }
        f
    }

    /// The `[[faults.schedule]]` radio faults (mute, deaf, partition, sensor faults) of a run with
    /// this `seed` and fleet size: a `"#N"` is N robots drawn from the seed (the same
    /// draw in every process, whatever is alive).
    pub fn radio(&self, seed: u64, fleet: u32) -> Vec<RadioFault> {
        self.schedule
            .iter()
            .enumerate()
            .filter_map(|(i, e)| {
                let kind = match e.kind {
                    FaultKind::Mute => RadioFaultKind::Mute,
                    FaultKind::Deaf => RadioFaultKind::Deaf,
                    FaultKind::Partition => RadioFaultKind::Partition,
                    FaultKind::SensorBias => RadioFaultKind::SensorBias,
                    FaultKind::SensorFreeze => RadioFaultKind::SensorFreeze,
                    _ => return None,
                };
                let robots = e.robots.fixed(seed, fleet, i as u64);
                let region = match &e.robots {
                    Robots::Area { region } => Some(*region),
                    _ => None,
                };
                Some(RadioFault {
                    kind,
                    robots,
                    line: e.line,
                    bias: (e.kind == FaultKind::SensorBias).then(|| Bias {
                        scale: e.scale.unwrap_or(1.0),
                        offset: e.offset.unwrap_or(0.0),
                    }),
                    region,
                    chaos: false,
                    at: e.at,
                    r#for: e.r#for,
                })
            })
            .collect()
    }

    /// The chaos draws of the run: `chaos_kill_rate` first (as `kill:RATE`), then `chaos`.
    pub fn chaos_draws(&self) -> Vec<ChaosDraw> {
        let mut specs = Vec::new();
        if self.chaos_kill_rate > 0.0 {
            specs.push(ChaosSpec {
                kind: ChaosKind::Kill,
                rate: self.chaos_kill_rate,
                r#for: 0,
            });
        }
        specs.extend(self.chaos.iter().cloned());
        ChaosDraw::of(&specs)
    }

    /// The chaos draws the medium carries out (mute, deaf, sensor-freeze).
    pub fn radio_chaos(&self) -> Vec<ChaosDraw> {
        let mut d = self.chaos_draws();
        d.retain(|c| c.spec.kind.radio().is_some());
        d
    }

    /// The clock-steps of a run with this `seed` and fleet size: (robot, at, offset_ms),
    /// a `"#N"` drawn as [`FaultSchedule::radio`] draws it.
    pub fn clock_steps(&self, seed: u64, fleet: u32) -> Vec<(u32, u64, f64)> {
        let mut out = Vec::new();
        for (i, e) in self.schedule.iter().enumerate() {
            if e.kind != FaultKind::ClockStep {
                continue;
            }
            let robots = e.robots.fixed(seed, fleet, i as u64);
            let offset = e.offset_ms.unwrap_or(0.0);
            out.extend(robots.into_iter().map(|id| (id, e.at, offset)));
        }
        out
    }

    /// Checks the `[[faults.schedule]]` entries; the error names the entry's key.
    fn check_entries(&self, robots: u32, steps: u64) -> Result<(), ScenarioError> {
        for (i, e) in self.schedule.iter().enumerate() {
            let key = |k: &str| format!("faults.schedule[{i}].{k}");
            if e.at > steps {
                return Err(fault(
                    &key("at"),
                    e.at.to_string(),
                    format!("a tick within the run (0..={steps})"),
                ));
            }
            let spans = !matches!(e.kind, FaultKind::Kill | FaultKind::ClockStep);
            if spans && (e.r#for == 0 || e.at.saturating_add(e.r#for) > steps) {
                return Err(fault(
                    &key("for"),
                    e.r#for.to_string(),
                    format!("at least 1 tick, ending within the run (at + for <= {steps})"),
                ));
            }
            if !spans && e.r#for != 0 {
                return Err(fault(
                    &key("for"),
                    e.r#for.to_string(),
                    "none for a kill or a clock-step",
                ));
            }
            let hits = matches!(
                e.kind,
                FaultKind::Kill
                    | FaultKind::Pause
                    | FaultKind::Mute
                    | FaultKind::Deaf
                    | FaultKind::SensorBias
                    | FaultKind::SensorFreeze
                    | FaultKind::ClockStep
            );
            match &e.robots {
                Robots::Ids(ids) if hits && ids.is_empty() => {
                    return Err(fault(&key("robots"), "[]", "at least one robot id"));
                }
                Robots::Ids(ids) if !hits && !ids.is_empty() => {
                    return Err(fault(
                        &key("robots"),
                        format!("{ids:?}"),
                        "no robots for a respawn or a partition",
                    ));
                }
                Robots::Ids(ids) => {
                    if let Some(i) = ids.iter().find(|&&i| i >= robots) {
                        return Err(fault(
                            &key("robots"),
                            format!("{ids:?}"),
                            format!("robot ids below {robots}; robot {i} does not exist"),
                        ));
                    }
                }
                Robots::Area { region } => {
                    if !hits || !region.valid() || e.kind == FaultKind::ClockStep {
                        return Err(fault(
                            &key("robots"),
                            format!("{region:?}"),
                            "a region { x = [X0, X1], y = [Y0, Y1] } with finite X0 < X1 and Y0 < Y1, for a fault that hits robots",
                        ));
                    }
                }
                Robots::Drawn(s) => {
                    let ok = matches!(s.parse(), Ok(Target::Count(n)) if n >= 1 && n <= robots);
                    if !hits || !ok {
                        return Err(fault(
                            &key("robots"),
                            s.clone(),
                            format!("a list of ids, or \"#N\" with 1 <= N <= {robots}"),
                        ));
                    }
                }
            }
            let line_ok = match e.line {
                Some(Line::X(v) | Line::Y(v)) => e.kind == FaultKind::Partition && v.is_finite(),
                None => e.kind != FaultKind::Partition,
            };
            let biased = e.kind == FaultKind::SensorBias;
            for (k, v, ok) in [
                (
                    "scale",
                    e.scale,
                    e.scale.is_none_or(|v| v.is_finite() && v > 0.0),
                ),
                ("offset", e.offset, e.offset.is_none_or(f64::is_finite)),
            ] {
                if let Some(v) = v {
                    if !biased || !ok {
                        return Err(fault(
                            &key(k),
                            v.to_string(),
                            "for a sensor-bias only: scale > 0, offset finite",
                        ));
                    }
                }
            }
            let stepped = e.kind == FaultKind::ClockStep;
            match e.offset_ms {
                Some(v) if stepped && v.is_finite() && v != 0.0 => {}
                None if !stepped => {}
                v => {
                    return Err(fault(
                        &key("offset_ms"),
                        format!("{v:?}"),
                        "a finite, non-zero number of ms, for a clock-step only (and needed there)",
                    ))
                }
            }
            if !line_ok {
                return Err(fault(
                    &key("line"),
                    format!("{:?}", e.line),
                    "{ x = X } or { y = Y }, a finite number, for a partition only",
                ));
            }
        }
        Ok(())
    }

    /// Checks the schedule against the run; the error names the field.
    ///
    /// Every kill and every whole pause (start and resume) falls within ticks
    /// `0..=steps`, every robot named exists, counts and percentages are in range, two
    /// pauses of the same robot neither overlap nor touch (a resume and a new pause at
    /// the same tick would depend on the order they are applied in), a respawn delay and
    /// restart window are at least one tick, and the chaos rate is a probability.
    pub fn check(&self, robots: u32, steps: u64) -> Result<(), ScenarioError> {
        self.check_entries(robots, steps)?;
        if !self.schedule.is_empty() {
            return self.expanded().check(robots, steps);
        }
        let target_ok = |t: &Target| match t {
            Target::Ids(ids) if ids.is_empty() => Some("at least one robot id".to_string()),
            Target::Ids(ids) => ids
                .iter()
                .find(|&&i| i >= robots)
                .map(|i| format!("robot ids below {robots}; robot {i} does not exist")),
            Target::Count(n) if *n == 0 || *n > robots => {
                Some(format!("#N with 1 <= N <= {robots} (the fleet size)"))
            }
            Target::Percent(p) if !(p.is_finite() && *p > 0.0 && *p <= 100.0) => {
                Some("P% with 0 < P <= 100".to_string())
            }
            Target::Region(r) if !r.valid() => {
                Some("region(X0..X1,Y0..Y1) with finite X0 < X1 and Y0 < Y1".to_string())
            }
            _ => None,
        };
        for (field, n) in [
            ("faults.kill", self.kill.len()),
            ("faults.pause", self.pause.len()),
        ] {
            if n > MAX_SCHEDULED {
                return Err(fault(
                    field,
                    format!("{n} entries"),
                    format!("at most {MAX_SCHEDULED} entries (use chaos_kill_rate for more)"),
                ));
            }
        }
        for k in &self.kill {
            if k.tick > steps {
                return Err(fault(
                    "faults.kill",
                    String::from(k.clone()),
                    format!("a tick within the run (0..={steps})"),
                ));
            }
            if let Some(why) = target_ok(&k.target) {
                return Err(fault("faults.kill", String::from(k.clone()), why));
            }
        }
        // (robot, start, resume, entry) of every pause naming its robots, to find overlaps.
        let mut spans: Vec<(u32, u64, u64, usize)> = Vec::new();
        for (i, p) in self.pause.iter().enumerate() {
            let resume = p.tick.checked_add(p.duration);
            if p.duration == 0 || resume.is_none_or(|r| r > steps) {
                return Err(fault(
                    "faults.pause",
                    String::from(p.clone()),
                    format!(
                        "TARGET@TICK+DURATION with DURATION >= 1 and TICK + DURATION <= {steps} (the pause ends within the run)"
                    ),
                ));
            }
            if let Some(why) = target_ok(&p.target) {
                return Err(fault("faults.pause", String::from(p.clone()), why));
            }
            if let Target::Ids(ids) = &p.target {
                let resume = p.tick + p.duration;
                spans.extend(ids.iter().map(|&id| (id, p.tick, resume, i)));
            }
        }
        spans.sort_unstable();
        for w in spans.windows(2) {
            let ((id, _, resume, a), (next_id, start, _, b)) = (w[0], w[1]);
            if id == next_id && start <= resume {
                return Err(fault(
                    "faults.pause",
                    String::from(self.pause[b].clone()),
                    format!(
                        "pauses of robot {id} that do not overlap: {} resumes it at tick {resume}, so the next pause must start after it",
                        String::from(self.pause[a].clone())
                    ),
                ));
            }
        }
        if let Some(after) = self.respawn_after {
            if after == 0 || after > steps {
                return Err(fault(
                    "faults.respawn_after",
                    after.to_string(),
                    format!("1..={steps} ticks (at least 1, and within the run)"),
                ));
            }
            if self.max_restarts == 0 {
                return Err(fault(
                    "faults.max_restarts",
                    "0",
                    "at least 1 when respawn_after is set",
                ));
            }
        }
        if self.restart_window == 0 {
            return Err(fault("faults.restart_window", "0", "at least 1 tick"));
        }
        if let Some(c) = self.chaos.iter().find(|c| c.r#for > steps) {
            return Err(fault(
                "faults.chaos",
                c.to_string(),
                format!("FOR within the run (1..={steps})"),
            ));
        }
        if !(self.chaos_kill_rate.is_finite() && (0.0..=1.0).contains(&self.chaos_kill_rate)) {
            return Err(fault(
                "faults.chaos_kill_rate",
                self.chaos_kill_rate.to_string(),
                "a probability in [0, 1]",
            ));
        }
        Ok(())
    }
}

/// `n` of robots `0..fleet` drawn for schedule entry `entry`, ascending.
fn drawn(seed: u64, fleet: u32, entry: u64, n: u32) -> Vec<u32> {
    use crate::rng::{derive, Domain};
    // Apart from the fleet's own fault draws, which hash (tick, salt).
    const RADIO: u64 = 0x5241_4449_4f00_0000;
    let mut ids: Vec<u32> = (0..fleet).collect();
    ids.sort_by_key(|&id| derive(seed, Domain::Faults, &[RADIO, entry, u64::from(id)]));
    ids.truncate(n as usize);
    ids.sort_unstable();
    ids
}

/// A fault setting's error, the value as given (a schedule's text is the user's own).
fn fault(field: &str, value: impl Into<String>, allowed: impl Into<String>) -> ScenarioError {
    ScenarioError {
        field: field.into(),
        value: value.into(),
        allowed: allowed.into(),
    }
}

macro_rules! spec_value {
    ($($t:ty),*) => {$(
        impl Shown for $t {
            fn show(&self) -> String {
                String::from(self.clone())
            }
        }
        impl Value for $t {
            fn parse(text: &str) -> Parsed<Self> {
                text.parse()
                    .map(|v| (v, None))
                    .map_err(|e: SpecError| e.to_string())
            }
        }
    )*};
}
spec_value!(KillSpec, PauseSpec);

pub mod chaos;
pub use chaos::{ChaosDraw, ChaosKind, ChaosSpec};

mod spec_error;
pub use spec_error::SpecError;

impl ChaosKind {
    /// The medium's fault a chaos kind is, if the medium carries it out (else the fleet does).
    pub fn radio(self) -> Option<RadioFaultKind> {
        match self {
            Self::Mute => Some(RadioFaultKind::Mute),
            Self::Deaf => Some(RadioFaultKind::Deaf),
            Self::SensorFreeze => Some(RadioFaultKind::SensorFreeze),
            Self::Kill | Self::Pause => None,
        }
    }
}

impl ChaosDraw {
    /// The radio fault this spec starts at `tick` among the live robots of `truths`
    /// (robot `i` the `i`-th), if it is a radio kind and any robot drew it.
    pub fn radio_at<'a>(
        &self,
        seed: u64,
        tick: u64,
        truths: impl IntoIterator<Item = &'a RobotTruth>,
    ) -> Option<RadioFault> {
        let kind = self.spec.kind.radio()?;
        let robots: Vec<u32> = truths
            .into_iter()
            .enumerate()
            .map(|(i, t)| (i as u32, t))
            .filter(|(i, t)| t.alive == 1 && self.hits(seed, tick, *i))
            .map(|(i, _)| i)
            .collect();
        (!robots.is_empty()).then_some(RadioFault {
            kind,
            robots,
            line: None,
            bias: None,
            region: None,
            chaos: true,
            at: tick,
            r#for: self.spec.r#for,
        })
    }
}

#[cfg(test)]
mod tests;

#[cfg(test)]
mod schedule_tests;
