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
pub mod translate;

pub use format::{FileHeader, RunEnd, TickMeta};
pub use reader::{scan, Damage, Item, ReadError, Reader, Scan, TickRecord};
pub use source::{LoadError, Source};
pub use translate::{event_code, world_hash, COUNTERS, WORLD_HASH_TAG};

use crate::observe::events::Event;
use crate::observe::output::Summary;
use crate::observe::run_dir::RunDir;
use crate::observe::sink::TickSink;
use anyhow::{bail, Context, Result};
use format::{kind, TruthCodec, KEYFRAME_INTERVAL};
use shared::scenario::Scenario;
use shared::wire::{RobotTruth, SnapshotHeader};
use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;
use translate::meta_from_header;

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

/// Checks a `--record FILE` before anything is written: its folder exists (or is the
/// run's `out` folder, which the run is about to create), the file does not (nothing is
/// overwritten), and inside `out` it is none of the run's own files ([`RunDir::OWN`]).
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
        if let Some(own) = RunDir::OWN.iter().find(|f| name == **f) {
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
        let default = RunDir::new(dir).recording();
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
            reason: summary.reason,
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
pub(crate) mod tests;
