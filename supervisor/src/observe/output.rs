//! The run's files: `metrics.csv` and `poses.csv`, written and flushed every tick, and
//! `summary.json` at the end, however the run ends.

use crate::observe::metrics::TickMetrics;
use crate::observe::run_dir::RunDir;
use crate::observe::table::{self, display, display_opt};
use crate::usage::UsageError;
use anyhow::{Context, Result};
use serde::Serialize;
use shared::wire::{RobotState, RobotTruth};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

/// One line of `metrics.csv`: a tick's [`TickMetrics`] in the file's column order.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, serde::Deserialize)]
pub struct MetricsRow {
    /// Tick.
    pub tick: u64,
    /// Live robots.
    pub alive: u32,
    /// Connected robots.
    pub connected: u32,
    /// Sub-swarms.
    pub subswarms: u32,
    /// Centroid displacement from tick 0.
    #[serde(serialize_with = "display::serialize")]
    pub distance: f64,
    /// Deadline misses in the step into this tick.
    pub deadline_misses: u32,
    /// Samples dropped as invalid.
    pub invalid_samples: u32,
    /// Neighbours left out of frames.
    pub truncated: u32,
    /// Wall time of the step, µs.
    pub step_wall_us: u64,
    /// Age of information, median, µs.
    pub aoi_p50_us: u32,
    /// Age of information, 99th percentile, µs.
    pub aoi_p99_us: u32,
    /// Loop latency, median, µs.
    pub latency_p50_us: u32,
    /// Loop latency, 99th percentile, µs.
    pub latency_p99_us: u32,
    /// Frames dropped.
    pub dropped_frames: u32,
    /// Broadcasts dropped.
    pub dropped_broadcasts: u32,
    /// Near contacts (pairs).
    pub near_contacts: u32,
    /// The smallest distance between two live robots; empty when none are within `r`.
    #[serde(serialize_with = "display_opt::serialize")]
    pub min_distance: Option<f64>,
    /// Broadcasts heard after a lockstep delay held them.
    pub delayed_broadcasts: u32,
    /// Broadcasts held on their links, still to arrive.
    pub held_broadcasts: u32,
}

impl From<&TickMetrics> for MetricsRow {
    fn from(m: &TickMetrics) -> Self {
        Self {
            tick: m.tick,
            alive: m.alive,
            connected: m.connected,
            subswarms: m.subswarms,
            distance: m.distance,
            deadline_misses: m.deadline_misses,
            invalid_samples: m.invalid_samples,
            truncated: m.truncated,
            step_wall_us: m.step_wall_us,
            aoi_p50_us: m.aoi_p50_us,
            aoi_p99_us: m.aoi_p99_us,
            latency_p50_us: m.latency_p50_us,
            latency_p99_us: m.latency_p99_us,
            dropped_frames: m.dropped_frames,
            dropped_broadcasts: m.dropped_broadcasts,
            near_contacts: m.near_contacts,
            min_distance: m.min_distance,
            delayed_broadcasts: m.delayed_broadcasts,
            held_broadcasts: m.held_broadcasts,
        }
    }
}

/// One line of `poses.csv`: one robot at one tick.
#[derive(Clone, Debug, PartialEq, Serialize, serde::Deserialize)]
pub struct PoseRow {
    /// Tick.
    pub tick: u64,
    /// Robot id.
    pub id: usize,
    /// Position; floats as `{}` prints them (Rust's shortest round-trip form), so files
    /// compare byte for byte.
    #[serde(serialize_with = "display::serialize")]
    pub x: f64,
    /// See `x`.
    #[serde(serialize_with = "display::serialize")]
    pub y: f64,
    /// Heading, rad.
    #[serde(serialize_with = "display::serialize")]
    pub heading: f64,
    /// The robot's state by name (`?` for a value that is none).
    pub state: std::borrow::Cow<'static, str>,
    /// 1 when alive.
    pub alive: u8,
}

/// Writes `metrics.csv` (and `poses.csv` when asked), one flush per tick.
pub struct Outputs {
    dir: PathBuf,
    metrics: csv::Writer<File>,
    poses: Option<csv::Writer<BufWriter<File>>>,
    last: Option<TickMetrics>,
    rows: u64,
}

impl Outputs {
    /// Creates the files in `dir` (which must exist).
    pub fn create(dir: &Path, poses: bool) -> Result<Self> {
        let f = File::create(RunDir::new(dir).metrics()).context("creating metrics.csv")?;
        let mut metrics = table::writer::<MetricsRow, _>(f)?;
        metrics.flush()?;
        let poses = if poses {
            let f = File::create(RunDir::new(dir).poses()).context("creating poses.csv")?;
            Some(table::writer::<PoseRow, _>(BufWriter::new(f))?)
        } else {
            None
        };
        Ok(Self {
            dir: dir.to_path_buf(),
            metrics,
            poses,
            last: None,
            rows: 0,
        })
    }

    /// The output folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Appends one tick and flushes it to disk.
    pub fn write_tick(&mut self, m: &TickMetrics, truth: &[RobotTruth]) -> Result<()> {
        self.metrics
            .serialize(MetricsRow::from(m))
            .and_then(|()| Ok(self.metrics.flush()?))
            .context("writing metrics.csv")?;
        if let Some(p) = &mut self.poses {
            for (i, r) in truth.iter().enumerate() {
                p.serialize(PoseRow {
                    tick: m.tick,
                    id: i,
                    x: r.x,
                    y: r.y,
                    heading: r.heading,
                    state: RobotState::from_u8(r.state)
                        .map_or("?", |s| s.name())
                        .into(),
                    alive: r.alive,
                })
                .context("writing poses.csv")?;
            }
            p.flush().context("writing poses.csv")?;
        }
        self.last = Some(*m);
        self.rows += 1;
        Ok(())
    }

    /// The last row written.
    pub fn last(&self) -> Option<TickMetrics> {
        self.last
    }

    /// Rows written.
    pub fn rows(&self) -> u64 {
        self.rows
    }
}

/// How a run ended: `summary.json`'s `reason`, the `reason` column of `sweep.csv` and
/// `study.csv`, and the recording's end record. Each file holds it as its word
/// ([`Reason::word`]), serialised as a string by hand: a derived enum would be a variant
/// number in the recording's bincode, not the word it has always held.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum Reason {
    /// Every step ran (exit 0).
    Completed,
    /// A signal stopped the run (exit 130).
    Interrupted,
    /// The medium process died; `detail` says how.
    MediumDied,
    /// The run's shared memory was damaged from outside; `detail` names the signal.
    SharedMemoryDamaged,
    /// A replay's recording ends before its end record; `detail` says what is missing.
    PartialRecording,
    /// Anything else stopped the run; also a batch row whose run never reported.
    #[default]
    Error,
}

impl Reason {
    /// Every reason, in the order of the enum.
    pub const ALL: [Reason; 6] = [
        Reason::Completed,
        Reason::Interrupted,
        Reason::MediumDied,
        Reason::SharedMemoryDamaged,
        Reason::PartialRecording,
        Reason::Error,
    ];

    /// The word the files hold.
    pub fn word(self) -> &'static str {
        match self {
            Reason::Completed => "completed",
            Reason::Interrupted => "interrupted",
            Reason::MediumDied => "medium-died",
            Reason::SharedMemoryDamaged => "shared-memory-damaged",
            Reason::PartialRecording => "partial-recording",
            Reason::Error => "error",
        }
    }
}

impl std::fmt::Display for Reason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.word())
    }
}

/// A word that is not a [`Reason`] (a damaged file, or one from another build).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ReasonParseError(String);

impl std::fmt::Display for ReasonParseError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let known: Vec<&str> = Reason::ALL.iter().map(|r| r.word()).collect();
        write!(
            f,
            "{:?} is not a run's reason ({})",
            self.0,
            known.join(", ")
        )
    }
}

impl std::error::Error for ReasonParseError {}

impl std::str::FromStr for Reason {
    type Err = ReasonParseError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Reason::ALL
            .into_iter()
            .find(|r| r.word() == s)
            .ok_or_else(|| ReasonParseError(s.to_string()))
    }
}

impl Serialize for Reason {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.word())
    }
}

impl<'de> serde::Deserialize<'de> for Reason {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let word = String::deserialize(d)?;
        word.parse().map_err(serde::de::Error::custom)
    }
}

/// `summary.json`.
#[derive(Debug, Serialize)]
pub struct Summary {
    /// Fleet size.
    pub robots: u32,
    /// Steps asked for.
    pub steps: u64,
    /// Run seed.
    pub seed: u64,
    /// Algorithm name.
    pub algorithm: String,
    /// Transport name.
    pub transport: String,
    /// How the run ended.
    pub reason: Reason,
    /// Details of the reason, if any.
    pub detail: Option<String>,
    /// The last metrics row.
    pub r#final: Option<TickMetrics>,
    /// Rows in `metrics.csv`.
    pub ticks_recorded: u64,
    /// Wall time from the first to the last tick, s.
    pub wall_seconds: f64,
    /// Steps per second over `wall_seconds`.
    pub ticks_per_second: f64,
    /// Wall time of fleet start-up (spawn to every robot registered), s.
    pub startup_seconds: f64,
    /// The one CPU the medium and robots were kept on (`affinity`), if they were.
    pub cpu: Option<usize>,
    /// The CPUs a split run dealt its robots' blocks round (`affinity` split; left out
    /// of the file otherwise).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub cpus: Vec<usize>,
    /// Deadline misses over the run.
    pub deadline_misses: u64,
    /// Invalid samples dropped, per service family.
    pub invalid_samples: InvalidCounts,
    /// Fault and detection events, per kind (see `events.csv`).
    pub events: std::collections::BTreeMap<String, u64>,
    /// How fast the medium detected the deaths the supervisor caused.
    pub detection: Option<Detection>,
    /// How the swarm recovered from each fault, in event order (see
    /// [`recovery`](crate::observe::recovery)).
    pub recovery: Vec<crate::observe::recovery::Recovery>,
    /// The resolved scenario.
    pub scenario: shared::scenario::Scenario,
    /// The machines that ran robots besides this one (none: all ran here).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub hosts: Vec<HostReport>,
}

/// One remote host of a run, as `summary.json` names it.
#[derive(Clone, Debug, Default, Serialize, serde::Deserialize)]
pub struct HostReport {
    /// Its name.
    pub name: String,
    /// Its agent's endpoint.
    pub endpoint: String,
    /// The robots it ran (every other robot ran on this machine, named `local`).
    pub robots: Vec<u32>,
    /// Its clock minus this machine's, estimated from request/response pairs, ns.
    pub clock_offset_ns: i64,
    /// The true offset is within ± this (half the fastest round trip), ns.
    pub clock_uncertainty_ns: u64,
    /// Round trips the estimate used.
    pub clock_samples: u32,
    /// Whether the host was lost during the run (its robots' deaths have cause `host-lost`).
    pub lost: bool,
    /// Messages of the run the host agent dropped as invalid.
    pub invalid_messages_host: u64,
    /// Messages from the host the bridge dropped as invalid.
    pub invalid_messages_bridge: u64,
    /// Frames the bridge relayed to the host.
    pub frames_relayed: u64,
    /// Messages of frames the bridge sent the host (one a tick).
    #[serde(default)]
    pub messages_to_host: u64,
    /// Messages of actions the bridge took from the host (one a tick).
    #[serde(default)]
    pub messages_from_host: u64,
    /// Times the link to the host dropped and came back within the grace (messages in
    /// flight then are lost; see `hosts::presence`).
    #[serde(default)]
    pub link_drops: u64,
    /// CPU time of the bridge process (this machine), s.
    pub bridge_cpu_seconds: f64,
    /// CPU time of the host agent during the run (not its robots'), s.
    pub host_cpu_seconds: f64,
}

/// Detection latency of injected kills: kill sent → death seen in the truth.
#[derive(Debug, Clone, Serialize)]
pub struct Detection {
    /// Kills measured.
    pub kills: usize,
    /// Median, ticks.
    pub median_ticks: f64,
    /// Worst, ticks.
    pub max_ticks: u64,
    /// Median, ms.
    pub median_ms: f64,
    /// Worst, ms.
    pub max_ms: f64,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        0.0
    } else if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    }
}

impl Detection {
    /// Summarises latencies, if there are any.
    pub fn from(ticks: &[u64], seconds: &[f64]) -> Option<Self> {
        (!ticks.is_empty()).then(|| Self {
            kills: ticks.len(),
            median_ticks: median(ticks.iter().map(|&t| t as f64).collect()),
            max_ticks: ticks.iter().copied().max().unwrap_or(0),
            median_ms: median(seconds.iter().map(|s| s * 1e3).collect()),
            max_ms: seconds.iter().copied().fold(0.0, f64::max) * 1e3,
        })
    }
}

/// Invalid samples dropped, per service family, and what processes that are not the
/// run's tried on the robots' services.
#[derive(Debug, Default, Clone, Serialize)]
pub struct InvalidCounts {
    /// Actions dropped by the medium.
    pub action: u64,
    /// Snapshots dropped by the supervisor.
    pub snapshot: u64,
    /// Ports of processes that are not the run's found on a robot's services (someone
    /// tried to take a robot's place; every life they held was given up).
    pub foreign_ports: u64,
    /// Samples of such processes the medium dropped.
    pub foreign_samples: u64,
    /// Messages from the network dropped by the hosts' agents and bridges (forged,
    /// replayed, of another run or robot, malformed); omitted without hosts.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub network: Option<u64>,
}

impl InvalidCounts {
    /// What the hosts of a run dropped, all sides together (`None` without hosts).
    pub fn network_of(hosts: &[HostReport]) -> Option<u64> {
        (!hosts.is_empty()).then(|| {
            hosts
                .iter()
                .map(|h| h.invalid_messages_host + h.invalid_messages_bridge)
                .sum()
        })
    }
}

impl Summary {
    /// Writes `summary.json` into `dir` atomically (write, then rename).
    pub fn write(&self, dir: &Path) -> Result<()> {
        let (tmp, to) = (RunDir::new(dir).summary_tmp(), RunDir::new(dir).summary());
        let written = std::fs::write(&tmp, serde_json::to_string_pretty(self)? + "\n")
            .and_then(|()| std::fs::rename(&tmp, &to));
        if let Err(e) = written {
            // A full disk: leave no half file behind.
            let _ = std::fs::remove_file(&tmp);
            return Err(anyhow::Error::from(e).context("writing summary.json"));
        }
        Ok(())
    }
}

/// Now as a sortable local date-time for folder names, `2026-12-14T22-05-31` (dashes,
/// not colons, so that the name is a valid file name everywhere). UTC, marked `Z`, when
/// the local offset cannot be known (the `time` crate refuses to read it once the process
/// has several threads).
pub fn local_stamp() -> String {
    let (t, zone) = match time::OffsetDateTime::now_local() {
        Ok(t) => (t, ""),
        Err(_) => (time::OffsetDateTime::now_utc(), "Z"),
    };
    format!(
        "{:04}-{:02}-{:02}T{:02}-{:02}-{:02}{zone}",
        t.year(),
        u8::from(t.month()),
        t.day(),
        t.hour(),
        t.minute(),
        t.second()
    )
}

/// Checks the output folder can be used without overwriting anything, and creates it.
pub fn prepare_out(s: &shared::scenario::Scenario) -> Result<PathBuf, UsageError> {
    let dir = match &s.out {
        Some(d) => d.clone(),
        None => PathBuf::from("runs").join(format!(
            "{}-{}-{}r-s{}-{:04x}",
            local_stamp(),
            s.algorithm,
            s.robots,
            s.seed,
            rand::random::<u16>()
        )),
    };
    if dir.exists() {
        let empty = std::fs::read_dir(&dir)
            .map_err(|e| UsageError(format!("--out {}: {e}", dir.display())))?
            .next()
            .is_none();
        if !empty {
            return Err(UsageError(format!("--out {}: folder exists and is not empty; nothing is overwritten (choose another folder)", dir.display())));
        }
    }
    let created = !dir.exists();
    std::fs::create_dir_all(&dir).map_err(|e| {
        UsageError(format!(
            "--out {}: cannot create folder: {e}",
            dir.display()
        ))
    })?;
    let probe = RunDir::new(&dir).write_test();
    std::fs::write(&probe, b"").map_err(|e| {
        if created {
            // Leave nothing behind: remove the folder this call made.
            let _ = std::fs::remove_dir(&dir);
        }
        UsageError(format!(
            "--out {}: folder is not writable: {e}",
            dir.display()
        ))
    })?;
    let _ = std::fs::remove_file(probe);
    Ok(dir)
}

/// An output folder written whole or not at all: filled under a hidden name beside it,
/// renamed into place by [`Staged::commit`], removed if dropped before (an error, a
/// panic, Ctrl-C). The folder it becomes must not exist or be empty, as [`prepare_out`]
/// wants.
#[derive(Debug)]
pub struct Staged {
    tmp: PathBuf,
    out: PathBuf,
    flag: &'static str,
}

impl Staged {
    /// Checks `out` (named `flag` in messages) and creates the hidden folder beside it.
    pub fn create(out: &Path, flag: &'static str) -> Result<Self, UsageError> {
        let bad = |why: String| UsageError(format!("{flag} {}: {why}", out.display()));
        if out.is_symlink() {
            return Err(bad(
                "is a symbolic link; nothing is written through one".into()
            ));
        }
        if out.exists() {
            let empty = std::fs::read_dir(out)
                .map_err(|e| bad(e.to_string()))?
                .next()
                .is_none();
            if !empty {
                return Err(bad("folder exists and is not empty; nothing is overwritten (choose another folder)".into()));
            }
        }
        let name = out
            .file_name()
            .ok_or_else(|| bad("not a folder name".into()))?
            .to_string_lossy()
            .into_owned();
        let parent = match out.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        std::fs::create_dir_all(&parent)
            .map_err(|e| bad(format!("cannot create {}: {e}", parent.display())))?;
        let tmp = parent.join(format!(".{name}.{}.partial", std::process::id()));
        std::fs::create_dir(&tmp)
            .map_err(|e| bad(format!("cannot write in {}: {e}", parent.display())))?;
        Ok(Self {
            tmp,
            out: out.to_path_buf(),
            flag,
        })
    }

    /// Where to write meanwhile.
    pub fn path(&self) -> &Path {
        &self.tmp
    }

    /// Where it goes.
    pub fn out(&self) -> &Path {
        &self.out
    }

    /// Renames the written folder into place (over an empty folder, never a full one).
    pub fn commit(self) -> Result<PathBuf> {
        std::fs::rename(&self.tmp, &self.out).with_context(|| {
            format!(
                "{} {}: moving the finished folder into place (nothing was written there)",
                self.flag,
                self.out.display()
            )
        })?;
        let out = self.out.clone();
        // Renamed: nothing left to remove.
        std::mem::forget(self);
        Ok(out)
    }
}

impl Drop for Staged {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.tmp);
    }
}

#[cfg(test)]
mod staged_tests {
    use super::*;

    #[test]
    fn a_staged_folder_appears_whole_or_not_at_all() {
        let root = std::env::temp_dir().join(format!("staged-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let out = root.join("merged");
        let s = Staged::create(&out, "--out").unwrap();
        std::fs::write(s.path().join("a"), b"1").unwrap();
        assert!(!out.exists());
        drop(s);
        assert_eq!(std::fs::read_dir(&root).unwrap().count(), 0, "nothing left");
        std::fs::create_dir(&out).unwrap();
        let s = Staged::create(&out, "--out").unwrap();
        std::fs::write(s.path().join("a"), b"1").unwrap();
        assert_eq!(s.commit().unwrap(), out);
        assert_eq!(std::fs::read(out.join("a")).unwrap(), b"1");
        assert_eq!(std::fs::read_dir(&root).unwrap().count(), 1);
        assert!(Staged::create(&out, "--out").is_err(), "not empty");
        let _ = std::fs::remove_dir_all(&root);
    }
}

#[cfg(test)]
mod stamp_tests {
    #[test]
    fn run_folders_are_stamped_with_a_sortable_date_time() {
        let t = super::local_stamp();
        let b = t.as_bytes();
        assert!(t.len() == 19 || (t.len() == 20 && t.ends_with('Z')), "{t}");
        for (i, c) in b[..19].iter().enumerate() {
            match i {
                4 | 7 | 13 | 16 => assert_eq!(*c, b'-', "{t}"),
                10 => assert_eq!(*c, b'T', "{t}"),
                _ => assert!(c.is_ascii_digit(), "{t}"),
            }
        }
        let year: i32 = t[..4].parse().unwrap();
        assert!(year >= 2024, "{t}");
    }
}

#[cfg(test)]
mod reason_tests {
    use super::Reason;
    use crate::observe::record::codec;

    #[test]
    fn each_reason_is_its_word_in_json_display_and_the_recording() {
        let words = [
            "completed",
            "interrupted",
            "medium-died",
            "shared-memory-damaged",
            "partial-recording",
            "error",
        ];
        for (r, w) in Reason::ALL.into_iter().zip(words) {
            assert_eq!(r.to_string(), w);
            assert_eq!(w.parse::<Reason>(), Ok(r));
            assert_eq!(serde_json::to_string(&r).unwrap(), format!("\"{w}\""));
            assert_eq!(
                serde_json::from_str::<Reason>(&format!("\"{w}\"")).unwrap(),
                r
            );
            // The end record of recordings written when the field was a string.
            let (mut ours, mut before) = (Vec::new(), Vec::new());
            codec::encode(&r, &mut ours).unwrap();
            codec::encode(&w, &mut before).unwrap();
            assert_eq!(ours, before, "{w}");
            assert_eq!(codec::decode::<Reason>(&before), Ok(r));
        }
    }

    #[test]
    fn an_unknown_word_is_an_error_that_names_it() {
        let e = "Completed".parse::<Reason>().unwrap_err().to_string();
        assert!(e.contains("\"Completed\" is not a run's reason"), "{e}");
        assert!(e.contains("medium-died"), "{e}");
        let e = serde_json::from_str::<Reason>("\"exploded\"").unwrap_err();
        assert!(e.to_string().contains("\"exploded\""), "{e}");
        let mut bytes = Vec::new();
        codec::encode(&"exploded", &mut bytes).unwrap();
        assert!(codec::decode::<Reason>(&bytes).is_err());
    }
}
