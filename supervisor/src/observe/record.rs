//! Recording a run to a file as it happens: `supervisor run --record FILE`.
//!
//! A [`Recording`] is a [`TickSink`]: fed every tick's snapshot, it appends one frame per
//! tick (every robot's true pose, state and alive flag, and the snapshot counters) with a
//! single `write`, so a run killed at any moment leaves a file readable up to its last
//! complete tick. Fault and detection events go in with [`Recording::event`]; the end of
//! the run (what `summary.json` needs beyond the ticks) with [`Recording::finish`].
//!
//! The layout is in [`format`]; the structured parts go through [`codec`], the only module
//! that names the serialisation library. [`Reader`] and [`scan`] read a recording back,
//! stopping at the first torn or corrupt frame and saying up to which tick it is readable;
//! a [`Source`] opens one for viewers (watch, serve, render): indexed as it grows, any
//! tick loaded on demand.

pub mod codec;
pub mod format;
pub mod reader;
pub mod source;

pub use format::{FileHeader, RunEnd, TickMeta};
pub use reader::{scan, Damage, Item, ReadError, Reader, Scan, TickRecord};
pub use source::Source;

use crate::observe::events::{Event, EventKind};
use crate::observe::output::Summary;
use crate::observe::sink::TickSink;
use anyhow::{bail, Context, Result};
use format::{kind, FrameError, TruthCodec, KEYFRAME_INTERVAL};
use shared::scenario::Scenario;
use shared::wire::{RobotTruth, SnapshotHeader};
use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The file name a run's recording has in its output folder (or a link of that name to
/// the `--record` file elsewhere), where `supervisor watch --run DIR` looks.
pub const RUN_RECORDING: &str = "recording.swarm";

/// How a recording is written (the defaults are what `--record` uses).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RecordOptions {
    /// Compress frames with lz4 when that makes them smaller.
    pub compress: bool,
    /// Ticks per group (1: every tick a key frame, no deltas).
    pub keyframe_interval: u32,
}

impl Default for RecordOptions {
    fn default() -> Self {
        Self {
            compress: true,
            keyframe_interval: KEYFRAME_INTERVAL,
        }
    }
}

/// What a recording wrote.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RecordingStats {
    /// Tick frames.
    pub ticks: u64,
    /// Event frames.
    pub events: u64,
    /// Bytes in the file.
    pub bytes: u64,
    /// What the frames would take uncompressed and without deltas (26 bytes a robot).
    pub plain_bytes: u64,
    /// Time spent in [`Recording`]'s `tick` (encoding, compressing, writing), ns.
    pub tick_ns: u64,
}

/// Writes a recording.
pub struct Recording {
    file: File,
    path: PathBuf,
    opts: RecordOptions,
    codec: TruthCodec,
    cols: Vec<u8>,
    raw: Vec<u8>,
    frame: Vec<u8>,
    t0: Option<Instant>,
    next_tick: u64,
    since_key: u32,
    stats: RecordingStats,
    failed: Option<String>,
}

/// The code an event kind has in a recording.
pub fn event_code(k: EventKind) -> u8 {
    match k {
        EventKind::Kill => 1,
        EventKind::Pause => 2,
        EventKind::Resume => 3,
        EventKind::Respawn => 4,
        EventKind::Death => 5,
        EventKind::RestartLimit => 6,
        EventKind::MediumDeath => 7,
        EventKind::ControllerError => 8,
        EventKind::Mute => 9,
        EventKind::Deaf => 10,
        EventKind::Partition => 11,
        EventKind::FaultEnd => 12,
        EventKind::SensorBias => 13,
    }
}

fn event_kind(code: u8) -> Option<EventKind> {
    Some(match code {
        1 => EventKind::Kill,
        2 => EventKind::Pause,
        3 => EventKind::Resume,
        4 => EventKind::Respawn,
        5 => EventKind::Death,
        6 => EventKind::RestartLimit,
        7 => EventKind::MediumDeath,
        8 => EventKind::ControllerError,
        9 => EventKind::Mute,
        10 => EventKind::Deaf,
        11 => EventKind::Partition,
        12 => EventKind::FaultEnd,
        13 => EventKind::SensorBias,
        _ => return None,
    })
}

pub(crate) fn event_from_record(tick: u64, r: &format::EventRecord) -> Result<Event, FrameError> {
    Ok(Event {
        tick,
        wall_seconds: r.wall_seconds,
        robot: r.robot,
        kind: event_kind(r.kind)
            .ok_or_else(|| FrameError::Corrupt(format!("unknown event kind {}", r.kind)))?,
        cause: r.cause.clone(),
    })
}

/// Declares the snapshot counters a recording keeps, with their stable tags (never reuse
/// or renumber a tag; add new counters with new tags).
macro_rules! counters {
    ($($tag:literal => $field:ident: $t:ty),* $(,)?) => {
        /// (tag, field) of every `SnapshotHeader` counter a recording keeps.
        pub const COUNTERS: &[(u8, &str)] = &[$(($tag, stringify!($field))),*];

        fn meta_from_header(h: &SnapshotHeader, wall_ns: u64, n: usize) -> TickMeta {
            let mut counters = vec![];
            $(
                if h.$field != 0 {
                    counters.push(($tag, u64::from(h.$field)));
                }
            )*
            TickMeta { wall_ns, n: n as u32, counters }
        }

        pub(crate) fn header_from_meta(tick: u64, m: &TickMeta) -> Result<SnapshotHeader, FrameError> {
            let mut h = SnapshotHeader { tick, ..Default::default() };
            for &(tag, v) in &m.counters {
                match tag {
                    $(
                        $tag => {
                            h.$field = <$t>::try_from(v).map_err(|_| {
                                FrameError::Corrupt(format!("counter {} = {v} out of range", stringify!($field)))
                            })?
                        }
                    )*
                    _ => {} // written by a newer program: not ours to show
                }
            }
            Ok(h)
        }
    };
}

counters! {
    1 => step_wall_ns: u64,
    2 => published_at_ns: u64,
    3 => robots: u32,
    4 => live: u32,
    5 => deadline_misses: u32,
    6 => invalid_samples: u32,
    7 => frames_sent: u32,
    8 => actions_received: u32,
    9 => truncated_neighbours: u32,
    10 => last: u32,
    11 => aoi_p50_us: u32,
    12 => aoi_p99_us: u32,
    13 => latency_p50_us: u32,
    14 => latency_p99_us: u32,
    15 => dropped_frames: u32,
    16 => dropped_broadcasts: u32,
    17 => foreign_ports: u32,
    18 => foreign_samples: u32,
}

/// The tag of a tick's world hash ([`world_hash`]) among its counters (outside
/// [`COUNTERS`]: it is no `SnapshotHeader` field; older readers ignore it).
pub const WORLD_HASH_TAG: u8 = 200;

/// A hash of one tick's world: FNV-1a over every robot's x, y, heading bits, state and
/// alive flag, in id order. Equal worlds hash equal on every machine; `supervisor verify`
/// compares a rerun's with a recording's.
pub fn world_hash(truth: &[RobotTruth]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |bytes: &[u8]| {
        for &b in bytes {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    };
    for t in truth {
        eat(&t.x.to_bits().to_le_bytes());
        eat(&t.y.to_bits().to_le_bytes());
        eat(&t.heading.to_bits().to_le_bytes());
        eat(&[t.state, t.alive]);
    }
    h
}

/// The world hash a tick's counters carry, if they do.
pub(crate) fn hash_from_meta(m: &TickMeta) -> Option<u64> {
    m.counters
        .iter()
        .find(|&&(tag, _)| tag == WORLD_HASH_TAG)
        .map(|&(_, v)| v)
}

/// The files a run writes into its output folder, which `--record` may not name.
pub const RUN_FILES: [&str; 7] = [
    "scenario.toml",
    "metrics.csv",
    "events.csv",
    "poses.csv",
    "summary.json",
    ".summary.json.tmp",
    ".write-test",
];

/// Checks a `--record FILE` before anything is written: its folder exists (or is the
/// run's `out` folder, which the run is about to create), the file does not (nothing is
/// overwritten), and inside `out` it is none of the run's own files ([`RUN_FILES`]).
pub fn check_record_path(
    record: &Path,
    out: Option<&Path>,
) -> std::result::Result<(), crate::usage::UsageError> {
    let bad = |why: String| {
        Err(crate::usage::UsageError(format!(
            "--record {}: {why}; nothing was written",
            record.display()
        )))
    };
    let lexical = |p: &Path| -> PathBuf {
        std::path::absolute(p)
            .unwrap_or_else(|_| p.to_path_buf())
            .components()
            .filter(|c| !matches!(c, std::path::Component::CurDir))
            .collect()
    };
    if record.exists() || record.is_symlink() {
        return bad("exists (a recording never overwrites a file; choose another name)".into());
    }
    let Some(name) = record.file_name() else {
        return bad("not a file name".into());
    };
    let parent = match record.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    let in_out = out.is_some_and(|o| lexical(o) == lexical(parent));
    if in_out {
        if let Some(own) = RUN_FILES.iter().find(|f| name == **f) {
            return bad(format!(
                "{own} is one of the run's own files in --out; choose another name"
            ));
        }
    } else if !parent.is_dir() {
        return bad(format!(
            "folder {} does not exist (create it first, or record into --out)",
            parent.display()
        ));
    }
    Ok(())
}

impl Recording {
    /// Creates `path` (which must not exist: nothing is overwritten) and writes the header.
    pub fn create(path: &Path, s: &Scenario) -> Result<Self> {
        Self::with_options(path, s, RecordOptions::default())
    }

    /// Creates the recording of a run whose output folder is `dir`: at `record` if given
    /// (then `dir/recording.swarm` links to it when it is elsewhere), else at
    /// `dir/recording.swarm`.
    pub fn create_for_run(dir: &Path, record: Option<&Path>, s: &Scenario) -> Result<Self> {
        let default = dir.join(RUN_RECORDING);
        let path = record.map_or_else(|| default.clone(), Path::to_path_buf);
        let rec = Self::create(&path, s)?;
        if record.is_some() {
            let abs = std::fs::canonicalize(&path).unwrap_or_else(|_| path.clone());
            let same = std::fs::canonicalize(&default).is_ok_and(|d| d == abs);
            if !same {
                if let Err(e) = std::os::unix::fs::symlink(&abs, &default) {
                    tracing::warn!(
                        "cannot link {} to {}: {e}",
                        default.display(),
                        abs.display()
                    );
                }
            }
        }
        Ok(rec)
    }

    /// [`Recording::create`] with explicit options.
    pub fn with_options(path: &Path, s: &Scenario, opts: RecordOptions) -> Result<Self> {
        let header = FileHeader {
            program: "supervisor".into(),
            program_version: env!("CARGO_PKG_VERSION").into(),
            seed: s.seed,
            robots: s.robots,
            keyframe_interval: opts.keyframe_interval.max(1),
            step_length: s.step_length,
            created_unix_s: std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_secs()),
            scenario_json: serde_json::to_string(s).context("serialising the scenario")?,
        };
        let prefix = format::encode_prefix(&header)?;
        let mut file = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(path)
            .with_context(|| {
                if path.exists() {
                    format!(
                        "--record {}: file exists; nothing is overwritten",
                        path.display()
                    )
                } else {
                    format!("--record {}: cannot create the recording", path.display())
                }
            })?;
        file.write_all(&prefix)
            .with_context(|| format!("writing {}", path.display()))?;
        Ok(Self {
            file,
            path: path.to_path_buf(),
            opts: RecordOptions {
                keyframe_interval: opts.keyframe_interval.max(1),
                ..opts
            },
            codec: TruthCodec::new(s.step_length),
            cols: vec![],
            raw: vec![],
            frame: vec![],
            t0: None,
            next_tick: 0,
            since_key: 0,
            stats: RecordingStats {
                bytes: prefix.len() as u64,
                plain_bytes: prefix.len() as u64,
                ..Default::default()
            },
            failed: None,
        })
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// What was written so far.
    pub fn stats(&self) -> RecordingStats {
        self.stats
    }

    /// Why the recording stopped early, if it did (a write failed).
    pub fn failed(&self) -> Option<&str> {
        self.failed.as_deref()
    }

    fn write_frame(&mut self) -> Result<()> {
        if let Some(f) = &self.failed {
            bail!("recording {} stopped earlier: {f}", self.path.display());
        }
        if let Err(e) = self.file.write_all(&self.frame) {
            let msg = format!("writing {}: {e}", self.path.display());
            self.failed = Some(msg.clone());
            bail!(msg);
        }
        self.stats.bytes += self.frame.len() as u64;
        Ok(())
    }

    /// Appends a fault or detection event.
    pub fn event(&mut self, e: &Event) -> Result<()> {
        let rec = format::EventRecord {
            wall_seconds: e.wall_seconds,
            robot: e.robot,
            kind: event_code(e.kind),
            cause: e.cause.clone(),
        };
        self.raw.clear();
        codec::encode(&rec, &mut self.raw)?;
        self.frame.clear();
        format::push_frame(&mut self.frame, kind::EVENT, e.tick, &self.raw, false);
        self.stats.plain_bytes += self.frame.len() as u64;
        self.write_frame()?;
        self.stats.events += 1;
        Ok(())
    }

    /// Writes the end record from the run's summary and syncs the file to disk. If a write
    /// failed earlier, returns that failure (the file is readable up to its last tick).
    pub fn finish(mut self, summary: &Summary) -> Result<RecordingStats> {
        let end = RunEnd {
            reason: summary.reason.clone(),
            detail: summary.detail.clone(),
            ticks_recorded: summary.ticks_recorded,
            wall_seconds: summary.wall_seconds,
            ticks_per_second: summary.ticks_per_second,
            startup_seconds: summary.startup_seconds,
            invalid_snapshots: summary.invalid_samples.snapshot,
            summary_json: serde_json::to_string(summary).unwrap_or_default(),
        };
        self.raw.clear();
        codec::encode(&end, &mut self.raw)?;
        self.frame.clear();
        let last = self.next_tick.saturating_sub(1);
        format::push_frame(&mut self.frame, kind::END, last, &self.raw, false);
        self.stats.plain_bytes += self.frame.len() as u64;
        self.write_frame()?;
        self.file
            .sync_data()
            .with_context(|| format!("syncing {}", self.path.display()))?;
        Ok(self.stats)
    }
}

impl TickSink for Recording {
    fn tick(&mut self, h: &SnapshotHeader, truth: &[RobotTruth]) -> Result<()> {
        let started = Instant::now();
        if h.tick != self.next_tick {
            bail!(
                "recording {}: tick {} arrived where tick {} was due",
                self.path.display(),
                h.tick,
                self.next_tick
            );
        }
        let t0 = *self.t0.get_or_insert(started);
        let wall_ns = started.duration_since(t0).as_nanos() as u64;
        let key = self.since_key == 0 || !self.codec.can_delta(truth.len());
        if key {
            self.since_key = 0;
        }
        self.cols.clear();
        self.codec.encode(truth, key, &mut self.cols);
        let mut meta = meta_from_header(h, wall_ns, truth.len());
        meta.counters.push((WORLD_HASH_TAG, world_hash(truth)));
        format::build_tick(&meta, &self.cols, &mut self.raw)?;
        self.frame.clear();
        let k = if key { kind::KEY } else { kind::DELTA };
        format::push_frame(&mut self.frame, k, h.tick, &self.raw, self.opts.compress);
        self.stats.plain_bytes += (format::FRAME_HEAD + self.raw.len()) as u64;
        self.write_frame()?;
        self.since_key = (self.since_key + 1) % self.opts.keyframe_interval;
        self.next_tick += 1;
        self.stats.ticks += 1;
        self.stats.tick_ns += started.elapsed().as_nanos() as u64;
        Ok(())
    }
}

/// Feeds every tick to a sink (the run's `Recorder`) and then to an optional recording.
/// The sink comes first so metrics reach disk whatever the recording does; a recording
/// that fails is logged, stops, and reports its failure from [`Recording::finish`] — the
/// run goes on.
pub struct Tee<'a> {
    sink: &'a mut dyn TickSink,
    recording: Option<Recording>,
}

impl<'a> Tee<'a> {
    /// Tees `sink` and `recording`.
    pub fn new(sink: &'a mut dyn TickSink, recording: Option<Recording>) -> Self {
        Self { sink, recording }
    }

    /// Records an event (a failure is logged; the run goes on).
    pub fn event(&mut self, e: &Event) {
        if let Some(r) = &mut self.recording {
            if r.failed.is_none() {
                if let Err(err) = r.event(e) {
                    tracing::error!("{err:#}; the recording stops here, the run goes on");
                }
            }
        }
    }

    /// Gives the recording back (to [`Recording::finish`] it).
    pub fn into_recording(self) -> Option<Recording> {
        self.recording
    }
}

impl TickSink for Tee<'_> {
    fn tick(&mut self, h: &SnapshotHeader, truth: &[RobotTruth]) -> Result<()> {
        self.sink.tick(h, truth)?;
        if let Some(r) = &mut self.recording {
            if r.failed.is_none() {
                if let Err(e) = r.tick(h, truth) {
                    tracing::error!("{e:#}; the recording stops here, the run goes on");
                    r.failed.get_or_insert_with(|| format!("{e:#}"));
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::observe::output::InvalidCounts;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A synthetic run: robots going straight at 0.1 a tick, turning now and then,
    /// changing state, a few dying.
    #[allow(clippy::needless_update)] // SnapshotHeader may grow
    pub(crate) fn synthetic(n: usize, ticks: u64, seed: u64) -> World {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut t: Vec<RobotTruth> = (0..n)
            .map(|_| RobotTruth {
                x: rng.random_range(-10.0..10.0),
                y: rng.random_range(-10.0..10.0),
                heading: rng.random_range(0.0..std::f64::consts::TAU),
                state: 0,
                alive: 1,
                _pad: [0; 6],
            })
            .collect();
        let mut out = vec![];
        for tick in 0..ticks {
            let h = SnapshotHeader {
                tick,
                step_wall_ns: rng.random_range(1_000..100_000),
                published_at_ns: tick * 1_000_000,
                robots: n as u32,
                live: t.iter().filter(|r| r.alive == 1).count() as u32,
                deadline_misses: u32::from(rng.random_bool(0.01)),
                frames_sent: n as u32,
                actions_received: n as u32,
                last: u32::from(tick + 1 == ticks),
                aoi_p50_us: rng.random_range(0..300),
                aoi_p99_us: rng.random_range(300..3000),
                latency_p50_us: rng.random_range(0..300),
                latency_p99_us: rng.random_range(300..3000),
                dropped_frames: u32::from(rng.random_bool(0.1)),
                dropped_broadcasts: u32::from(rng.random_bool(0.1)),
                truncated_neighbours: u32::from(rng.random_bool(0.02)),
                invalid_samples: u32::from(rng.random_bool(0.02)),
                ..Default::default()
            };
            out.push((h, t.clone()));
            for r in &mut t {
                if r.alive == 0 {
                    continue;
                }
                if rng.random_bool(0.0005) {
                    r.alive = 0;
                    continue;
                }
                if rng.random_bool(0.05) {
                    r.heading = rng.random_range(0.0..std::f64::consts::TAU);
                    r.state = rng.random_range(0..4);
                } else if rng.random_bool(0.05) {
                    r.state = 0;
                }
                r.x += 0.1 * r.heading.cos();
                r.y += 0.1 * r.heading.sin();
            }
        }
        out
    }

    pub(crate) fn summary_for(s: &Scenario, ticks: u64) -> Summary {
        Summary {
            robots: s.robots,
            steps: s.steps,
            seed: s.seed,
            algorithm: s.algorithm.to_string(),
            transport: s.transport.to_string(),
            reason: "completed".into(),
            detail: None,
            r#final: None,
            ticks_recorded: ticks,
            wall_seconds: 1.25,
            ticks_per_second: 1234.5,
            startup_seconds: 0.5,
            cpu: None,
            cpus: vec![],
            deadline_misses: 0,
            invalid_samples: InvalidCounts {
                action: 0,
                snapshot: 3,
                network: None,
                ..Default::default()
            },
            events: Default::default(),
            detection: None,
            recovery: vec![],
            scenario: s.clone(),
            hosts: vec![],
        }
    }

    pub(crate) fn event_at(tick: u64, i: u32) -> Event {
        Event {
            tick,
            wall_seconds: tick as f64 * 0.01,
            robot: Some(i),
            kind: EventKind::Kill,
            cause: "schedule".into(),
        }
    }

    /// Writes a synthetic recording (events after ticks 5 and 17) and returns its bytes
    /// and the ticks.
    pub(crate) type World = Vec<(SnapshotHeader, Vec<RobotTruth>)>;

    pub(crate) fn sample(
        n: usize,
        ticks: u64,
        opts: RecordOptions,
        finish: bool,
    ) -> (Vec<u8>, Scenario, World) {
        let dir = tempdir("sample");
        let path = dir.join("r.swarm");
        let s = Scenario {
            robots: n as u32,
            steps: ticks.saturating_sub(1),
            seed: 42,
            ..Default::default()
        };
        let world = synthetic(n, ticks, 9);
        let mut rec = Recording::with_options(&path, &s, opts).unwrap();
        for (h, t) in &world {
            rec.tick(h, t).unwrap();
            if h.tick == 5 || h.tick == 17 {
                rec.event(&event_at(h.tick, 1)).unwrap();
            }
        }
        if finish {
            rec.finish(&summary_for(&s, ticks)).unwrap();
        } else {
            drop(rec);
        }
        let bytes = std::fs::read(&path).unwrap();
        let _ = std::fs::remove_dir_all(&dir);
        (bytes, s, world)
    }

    pub(crate) fn tempdir(name: &str) -> PathBuf {
        use std::sync::atomic::{AtomicU32, Ordering};
        static N: AtomicU32 = AtomicU32::new(0);
        let d = std::env::temp_dir().join(format!(
            "swarm-rec-{}-{name}-{}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        ));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn same_truth(a: &[RobotTruth], b: &[RobotTruth]) -> bool {
        a.len() == b.len()
            && a.iter().zip(b).all(|(p, q)| {
                p.x.to_bits() == q.x.to_bits()
                    && p.y.to_bits() == q.y.to_bits()
                    && p.heading.to_bits() == q.heading.to_bits()
                    && p.state == q.state
                    && p.alive == q.alive
            })
    }

    #[test]
    fn a_recording_reads_back_bit_for_bit_with_its_events_and_end() {
        for opts in [
            RecordOptions::default(),
            RecordOptions {
                compress: false,
                keyframe_interval: 1,
            },
            RecordOptions {
                compress: true,
                keyframe_interval: 7,
            },
        ] {
            let (bytes, s, world) = sample(30, 150, opts, true);
            let mut rd = Reader::new(&bytes[..]).unwrap();
            assert_eq!(rd.scenario(), &s);
            assert_eq!(rd.header().seed, 42);
            assert_eq!(rd.header().program_version, env!("CARGO_PKG_VERSION"));
            let (mut ticks, mut events) = (0usize, vec![]);
            while let Some(it) = rd.next_item().unwrap() {
                match it {
                    Item::Tick(t) => {
                        let (h, truth) = &world[ticks];
                        assert_eq!(&t.header, h);
                        assert!(same_truth(&t.truth, truth), "tick {ticks}");
                        ticks += 1;
                    }
                    Item::Event(e) => {
                        assert_eq!(e.tick + 1, ticks as u64, "an event follows its tick");
                        events.push(e);
                    }
                    Item::End(end) => {
                        assert_eq!(end.reason, "completed");
                        assert_eq!(end.ticks_recorded, 150);
                        assert_eq!(end.invalid_snapshots, 3);
                    }
                }
            }
            assert_eq!(ticks, 150);
            assert_eq!(events, vec![event_at(5, 1), event_at(17, 1)]);
            let sc = scan(&bytes[..]).unwrap();
            assert!(sc.complete(), "{:?}", sc.problem);
            assert_eq!(sc.ticks(), 150);
            assert_eq!(sc.good_bytes, bytes.len() as u64);
        }
    }

    #[test]
    fn every_snapshot_header_field_is_recorded() {
        // The tick plus the counters: 3 u64 and the rest u32. If this fails, a field was
        // added to SnapshotHeader: give it a new tag in `counters!` and update the count.
        let u64s = 3;
        assert_eq!(
            std::mem::size_of::<SnapshotHeader>(),
            8 * u64s + 4 * (COUNTERS.len() + 1 - u64s),
            "SnapshotHeader changed: record the new field in record.rs `counters!`"
        );
        let mut tags: Vec<u8> = COUNTERS.iter().map(|c| c.0).collect();
        tags.sort_unstable();
        tags.dedup();
        assert_eq!(tags.len(), COUNTERS.len(), "tags are unique");
    }

    #[test]
    fn odd_values_survive_the_deltas() {
        let dir = tempdir("odd");
        let path = dir.join("r.swarm");
        let s = Scenario::default();
        let vals = [
            0.0,
            -0.0,
            f64::MAX,
            -f64::MAX,
            f64::MIN_POSITIVE,
            1e-310,
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            1.0,
        ];
        let mut world = vec![];
        for tick in 0..20u64 {
            let truth: Vec<RobotTruth> = (0..vals.len())
                .map(|i| RobotTruth {
                    x: vals[(i + tick as usize) % vals.len()],
                    y: vals[(i * 3 + tick as usize) % vals.len()],
                    heading: vals[(i * 7 + 2 * tick as usize) % vals.len()],
                    state: (i + tick as usize) as u8,
                    alive: (i % 2) as u8,
                    _pad: [0; 6],
                })
                .collect();
            world.push((
                SnapshotHeader {
                    tick,
                    ..Default::default()
                },
                truth,
            ));
        }
        // The fleet size changes too (a key frame is forced).
        world.push((
            SnapshotHeader {
                tick: 20,
                ..Default::default()
            },
            world[3].1[..4].to_vec(),
        ));
        let mut rec = Recording::create(&path, &s).unwrap();
        for (h, t) in &world {
            rec.tick(h, t).unwrap();
        }
        assert!(
            rec.tick(
                &SnapshotHeader {
                    tick: 30,
                    ..Default::default()
                },
                &[]
            )
            .is_err(),
            "a tick out of order is refused"
        );
        drop(rec);
        assert!(
            Recording::create(&path, &s).is_err(),
            "an existing file is not overwritten"
        );
        let bytes = std::fs::read(&path).unwrap();
        let mut rd = Reader::new(&bytes[..]).unwrap();
        let mut i = 0;
        while let Some(Item::Tick(t)) = rd.next_item().unwrap() {
            assert!(same_truth(&t.truth, &world[i].1), "tick {i}");
            i += 1;
        }
        assert_eq!(i, world.len());
        assert!(rd.end().is_none());
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// (end offset, tick) of every tick frame, and the header's length.
    pub(crate) fn tick_ends(bytes: &[u8]) -> (u64, Vec<(u64, u64)>) {
        let mut rd = Reader::new(bytes).unwrap();
        let start = rd.offset();
        let mut ends = vec![];
        while let Some(it) = rd.next_item().unwrap() {
            if let Item::Tick(t) = it {
                ends.push((rd.offset(), t.header.tick));
            }
        }
        (start, ends)
    }

    pub(crate) fn expected_last(ends: &[(u64, u64)], cut: u64) -> Option<u64> {
        ends.iter()
            .take_while(|(e, _)| *e <= cut)
            .last()
            .map(|&(_, t)| t)
    }

    #[test]
    fn a_recording_cut_anywhere_reads_up_to_its_last_complete_tick() {
        let (bytes, _, _) = sample(6, 80, RecordOptions::default(), true);
        let (start, ends) = tick_ends(&bytes);
        for cut in 0..bytes.len() as u64 {
            let part = &bytes[..cut as usize];
            match scan(part) {
                Err(e) => {
                    assert!(cut < start, "cut {cut}: {e}");
                    assert_eq!(e.last_tick, None);
                    assert!(e.to_string().contains("no tick is readable"), "{e}");
                }
                Ok(sc) => {
                    assert!(cut >= start);
                    assert!(!sc.complete(), "cut {cut}");
                    let want = expected_last(&ends, cut);
                    assert_eq!(sc.last_tick, want, "cut {cut}");
                    let text = sc.problem_text().unwrap();
                    match want {
                        Some(t) => assert!(
                            text.contains(&format!("readable up to tick {t} ")),
                            "{text}"
                        ),
                        None => assert!(text.contains("no tick"), "{text}"),
                    }
                    if let Some(p) = &sc.problem {
                        assert_eq!(p.damage, Damage::Torn, "cut {cut}: {p}");
                    }
                }
            }
        }
        assert!(scan(&bytes[..]).unwrap().complete());
    }

    #[test]
    fn bytes_after_the_end_record_are_reported_not_dropped() {
        let (mut bytes, _, _) = sample(5, 40, RecordOptions::default(), true);
        assert!(scan(&bytes[..]).unwrap().complete());
        bytes.extend_from_slice(b"appended");
        let sc = scan(&bytes[..]).unwrap();
        assert!(!sc.complete());
        assert_eq!(sc.trailing, 8);
        let text = sc.problem_text().unwrap();
        assert!(text.contains("8 bytes follow the end record"), "{text}");
        assert!(text.contains("readable up to tick 39"), "{text}");
    }

    #[test]
    fn a_flipped_byte_anywhere_is_detected_and_the_ticks_before_it_stay_readable() {
        let (bytes, _, _) = sample(5, 40, RecordOptions::default(), true);
        let (start, ends) = tick_ends(&bytes);
        // Frame starts: the header end and every frame end.
        let mut rd = Reader::new(&bytes[..]).unwrap();
        let mut starts = vec![rd.offset()];
        while rd.next_item().unwrap().is_some() {
            starts.push(rd.offset());
        }
        for pos in 0..bytes.len() {
            for flip in [0x01u8, 0x80, 0xff] {
                let mut b = bytes.clone();
                b[pos] ^= flip;
                match scan(&b[..]) {
                    Err(e) => assert!((pos as u64) < start, "byte {pos}: {e}"),
                    Ok(sc) => {
                        assert!(
                            pos as u64 >= start,
                            "byte {pos} in the header went unnoticed"
                        );
                        let frame_start = *starts.iter().rfind(|&&s| s <= pos as u64).unwrap();
                        let p = sc
                            .problem
                            .as_ref()
                            .unwrap_or_else(|| panic!("byte {pos} ^ {flip:#x} went unnoticed"));
                        assert_eq!(p.offset, frame_start, "byte {pos}");
                        assert_eq!(
                            sc.last_tick,
                            expected_last(&ends, frame_start),
                            "byte {pos}"
                        );
                    }
                }
            }
        }
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(2000))]
        #[test]
        fn any_bytes_never_panic(data in proptest::collection::vec(proptest::prelude::any::<u8>(), 0..4000), magic in proptest::prelude::any::<bool>()) {
            let mut b = if magic { bytes_prefix() } else { vec![] };
            b.extend_from_slice(&data);
            let _ = scan(&b[..]);
        }

        #[test]
        fn mutated_recordings_never_panic(edits in proptest::collection::vec((0usize..100_000, proptest::prelude::any::<u8>()), 1..8), cut in 0usize..100_000) {
            let base = sample_bytes();
            let mut b = base.to_vec();
            for (p, v) in edits {
                let i = p % b.len();
                b[i] = v;
            }
            b.truncate(cut % (b.len() + 1));
            if let Ok(sc) = scan(&b[..]) {
                let _ = sc.problem_text();
            }
        }
    }

    fn sample_bytes() -> &'static [u8] {
        static B: std::sync::OnceLock<Vec<u8>> = std::sync::OnceLock::new();
        B.get_or_init(|| sample(7, 70, RecordOptions::default(), true).0)
    }

    /// A valid prefix and header followed by frames (so random data reaches the frame code).
    fn bytes_prefix() -> Vec<u8> {
        let b = sample_bytes();
        let (start, _) = tick_ends(b);
        b[..start as usize].to_vec()
    }
}
