//! Fault and detection events: injected kills, pauses and respawns, deaths detected, and
//! controllers that raised. They go to `events.csv` as they happen and into the
//! recording; a controller's traceback goes to `logs/robot-<id>.traceback` beside it.

use serde::{Deserialize, Serialize};

/// What happened.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EventKind {
    /// The supervisor sent SIGKILL.
    Kill,
    /// The supervisor sent SIGSTOP.
    Pause,
    /// The supervisor sent SIGCONT.
    Resume,
    /// The supervisor started a dead robot again.
    Respawn,
    /// A robot's death was detected (whoever caused it).
    Death,
    /// A robot reached its restart limit and stays dead.
    RestartLimit,
    /// The medium died.
    MediumDeath,
    /// A robot's controller raised (cause: the exception's last line); the robot stops.
    ControllerError,
    /// A mute fault started on the robot.
    Mute,
    /// A deaf fault started on the robot.
    Deaf,
    /// A partition started (no robot; the cause names the line).
    Partition,
    /// A mute, deaf, partition, sensor-bias or sensor-freeze fault ended (cause: which).
    FaultEnd,
    /// A sensor bias started on the robot.
    SensorBias,
    /// A sensor freeze started on the robot.
    SensorFreeze,
    /// The robot's clock was stepped (async; cause: by how much).
    ClockStep,
}

impl EventKind {
    /// The name used in `events.csv`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Kill => "kill",
            Self::Pause => "pause",
            Self::Resume => "resume",
            Self::Respawn => "respawn",
            Self::Death => "death",
            Self::RestartLimit => "restart-limit",
            Self::MediumDeath => "medium-death",
            Self::ControllerError => "controller-error",
            Self::Mute => "mute",
            Self::Deaf => "deaf",
            Self::Partition => "partition",
            Self::FaultEnd => "fault-end",
            Self::SensorBias => "sensor-bias",
            Self::SensorFreeze => "sensor-freeze",
            Self::ClockStep => "clock-step",
        }
    }
}

/// One event.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Event {
    /// The tick it happened at (the last tick recorded when it happened).
    pub tick: u64,
    /// Seconds since the run started.
    pub wall_seconds: f64,
    /// The robot, if it concerns one.
    pub robot: Option<u32>,
    /// What happened.
    pub kind: EventKind,
    /// Why, or who caused it (`schedule`, `chaos`, `external`, `restart-policy`, ...).
    pub cause: String,
}

/// The machine of robot `id` among `hosts` (id ranges and names): `local` if none.
fn host_in(hosts: &[(std::ops::Range<u32>, String)], id: u32) -> &str {
    hosts
        .iter()
        .find(|(r, _)| r.contains(&id))
        .map_or("local", |(_, n)| n.as_str())
}

/// One line of `events.csv`.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EventRow<'a> {
    /// [`Event::tick`].
    pub tick: u64,
    /// [`Event::wall_seconds`], to the µs.
    #[serde(serialize_with = "crate::observe::table::fixed::<6, _>")]
    pub wall_seconds: f64,
    /// [`Event::robot`]; empty when it concerns none.
    pub robot: Option<u32>,
    /// [`EventKind::name`].
    pub kind: std::borrow::Cow<'a, str>,
    /// [`Event::cause`].
    pub cause: std::borrow::Cow<'a, str>,
    /// The robot's machine (`local` or a host's name); empty without a robot.
    pub host: std::borrow::Cow<'a, str>,
}

/// `events.csv`, flushed after every event, and the counts for `summary.json`.
pub struct EventLog {
    dir: Option<std::path::PathBuf>,
    writer: Option<csv::Writer<std::fs::File>>,
    counts: std::collections::BTreeMap<&'static str, u64>,
    all: Vec<Event>,
    hosts: Vec<(std::ops::Range<u32>, String)>,
}

impl EventLog {
    /// A log writing `events.csv` in `dir`.
    pub fn create(dir: &std::path::Path) -> anyhow::Result<Self> {
        use anyhow::Context;
        let f = std::fs::File::create(crate::observe::run_dir::RunDir::new(dir).events())
            .context("creating events.csv")?;
        let mut w = crate::observe::table::writer::<EventRow<'static>, _>(f)?;
        w.flush()?;
        Ok(Self {
            dir: Some(dir.to_path_buf()),
            writer: Some(w),
            counts: Default::default(),
            all: vec![],
            hosts: vec![],
        })
    }

    /// A log that keeps events in memory only.
    pub fn in_memory() -> Self {
        Self {
            dir: None,
            writer: None,
            counts: Default::default(),
            all: vec![],
            hosts: vec![],
        }
    }

    /// Names the machine of every robot of `s` that runs on one of its hosts (the others
    /// run here, `local`).
    pub fn name_hosts(&mut self, s: &shared::scenario::Scenario) {
        for (h, ids) in s.hosts.iter().zip(s.host_ids()) {
            self.hosts.push((ids, h.name.clone()));
        }
    }

    /// The machine robot `id` runs on: a host's name, or `local`.
    pub fn host_of(&self, id: u32) -> &str {
        host_in(&self.hosts, id)
    }

    /// The run's log folder (`logs/` beside `events.csv`), for controllers' tracebacks;
    /// `None` for a log kept in memory.
    pub fn log_dir(&self) -> Option<std::path::PathBuf> {
        self.dir
            .as_ref()
            .map(|d| crate::observe::run_dir::RunDir::new(d).logs())
    }

    /// Appends an event and flushes it.
    pub fn push(&mut self, e: Event) -> anyhow::Result<()> {
        if let Some(w) = &mut self.writer {
            w.serialize(EventRow {
                tick: e.tick,
                wall_seconds: e.wall_seconds,
                robot: e.robot,
                kind: e.kind.name().into(),
                cause: e.cause.as_str().into(),
                host: e.robot.map_or("", |r| host_in(&self.hosts, r)).into(),
            })?;
            w.flush()?;
        }
        *self.counts.entry(e.kind.name()).or_default() += 1;
        self.all.push(e);
        Ok(())
    }

    /// Events per kind.
    pub fn counts(&self) -> &std::collections::BTreeMap<&'static str, u64> {
        &self.counts
    }

    /// Every event so far.
    pub fn events(&self) -> &[Event] {
        &self.all
    }
}

/// Logs the starts and ends of the radio faults `faults` at `tick` (recorded): a fault
/// at `at` starts after tick `at` and ends after tick `at + for`.
pub fn radio_fault_events(
    faults: &[shared::faults::RadioFault],
    tick: u64,
    wall_seconds: f64,
    log: &mut EventLog,
) -> anyhow::Result<()> {
    use shared::faults::{Line, RadioFaultKind};
    for f in faults {
        let name = f.kind.name();
        let kind = match f.kind {
            RadioFaultKind::Mute => EventKind::Mute,
            RadioFaultKind::Deaf => EventKind::Deaf,
            RadioFaultKind::Partition => EventKind::Partition,
            RadioFaultKind::SensorBias => EventKind::SensorBias,
            RadioFaultKind::SensorFreeze => EventKind::SensorFreeze,
        };
        if f.region.is_some() && f.robots.is_empty() {
            // A region that held no live robot at `at`: the fault hits no one.
            continue;
        }
        let (kind, cause) = if tick == f.at {
            let cause = match f.line {
                Some(Line::X(x)) => format!("schedule, x = {x}, {} ticks", f.r#for),
                Some(Line::Y(y)) => format!("schedule, y = {y}, {} ticks", f.r#for),
                None => match f.bias {
                    Some(b) => format!(
                        "schedule, range × {} + {}, {} ticks",
                        b.scale, b.offset, f.r#for
                    ),
                    None => match f.region {
                        Some(r) => format!("schedule, {r}, {} ticks", f.r#for),
                        None if f.chaos => format!("chaos, {} ticks", f.r#for),
                        None => format!("schedule, {} ticks", f.r#for),
                    },
                },
            };
            (kind, cause)
        } else if tick == f.at.saturating_add(f.r#for) {
            (EventKind::FaultEnd, name.to_string())
        } else {
            continue;
        };
        let robots: Vec<Option<u32>> = if f.robots.is_empty() {
            vec![None]
        } else {
            f.robots.iter().copied().map(Some).collect()
        };
        for robot in robots {
            log.push(Event {
                tick,
                wall_seconds,
                robot,
                kind,
                cause: cause.clone(),
            })?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::scenario::{RemoteHost, Scenario};

    #[test]
    fn robots_of_the_scenario_s_hosts_are_named_by_host_and_the_rest_local() {
        let s = Scenario {
            robots: 10,
            hosts: vec![RemoteHost {
                name: "b".into(),
                endpoint: "tcp/10.0.0.2:7447".into(),
                robots: Some(4),
                percent: None,
            }],
            ..Scenario::default()
        };
        let mut log = EventLog::in_memory();
        log.name_hosts(&s);
        let hosts: Vec<&str> = (0..10).map(|i| log.host_of(i)).collect();
        assert_eq!(hosts, [&["local"; 6][..], &["b"; 4][..]].concat());
    }
}
