//! `supervisor run`: resolve the scenario, pick the output folder, run the transport,
//! write the results, print the summary.

use crate::cli::RunArgs;
use crate::engine::{run_inproc, Ending, TickSink};
use crate::events::EventLog;
use crate::fleet::Binaries;
use crate::metrics::{centroid, compute};
use crate::multiprocess::{run_processes, ProcessStats};
use crate::output::{InvalidCounts, Outputs, Summary};
use crate::placement::place;
use anyhow::{Context, Result};
use shared::scenario::{Scenario, Transport};
use shared::wire::{RobotTruth, SnapshotHeader};
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::time::Instant;

/// An error in what the user gave: exit code 2, nothing started, nothing written.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct UsageError(pub String);

/// The scenario a `run` command line describes, validated.
pub fn resolve(args: &RunArgs) -> Result<Scenario, UsageError> {
    let mut s = match &args.config {
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .map_err(|e| UsageError(format!("--config {}: {e}", p.display())))?;
            Scenario::from_toml(&text)
                .map_err(|e| UsageError(format!("--config {}: {e}", p.display())))?
        }
        None => Scenario::default(),
    };
    args.apply(&mut s);
    s.validate().map_err(|e| {
        let hint = match flag_for(&e.field) {
            Some(flag) => format!("flag {flag}, or `{}` in the scenario file", e.field),
            None => format!("`{}` in the scenario file", e.field),
        };
        UsageError(format!("{e} [{hint}]"))
    })?;
    if s.transport == Transport::Iceoryx2 {
        Binaries::locate(args.bin_dir.as_deref()).map_err(|e| UsageError(format!("{e:#}")))?;
    }
    if let Some(r) = &args.record {
        if r.exists() {
            return Err(UsageError(format!(
                "--record {}: file exists; nothing is overwritten (choose another name)",
                r.display()
            )));
        }
    }
    if args.watch && !std::io::IsTerminal::is_terminal(&std::io::stdout()) {
        return Err(UsageError("--watch: stdout is not a terminal".into()));
    }
    Ok(s)
}

/// The command-line flag that sets a scenario field, if one does.
pub fn flag_for(field: &str) -> Option<String> {
    let flag = match field {
        "placement.spread" | "placement.min_separation" => return None,
        "placement.index" => "placement",
        "asynchronous.drift_ppm" => "drift",
        f => f
            .strip_prefix("faults.")
            .or_else(|| f.strip_prefix("asynchronous."))
            .unwrap_or(f),
    };
    Some(format!("--{}", flag.replace('_', "-")))
}

/// Checks the output folder can be used without overwriting anything, and creates it.
pub fn prepare_out(s: &Scenario) -> Result<PathBuf, UsageError> {
    let dir = match &s.out {
        Some(d) => d.clone(),
        None => {
            let secs = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_secs());
            PathBuf::from("runs").join(format!(
                "{secs}-{}-{}r-s{}-{:04x}",
                s.algorithm,
                s.robots,
                s.seed,
                rand::random::<u16>()
            ))
        }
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
    let probe = dir.join(".write-test");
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

/// One `metrics.csv` row: the truth-derived columns plus the snapshot's counters.
pub fn tick_metrics(
    h: &SnapshotHeader,
    truth: &[RobotTruth],
    radius: f64,
    alpha: u32,
    start: Option<(f64, f64)>,
) -> crate::metrics::TickMetrics {
    let mut m = compute(h.tick, truth, radius, alpha, start);
    m.deadline_misses = h.deadline_misses;
    m.invalid_samples = h.invalid_samples;
    m.truncated = h.truncated_neighbours;
    m.step_wall_us = h.step_wall_ns / 1000;
    m.aoi_p50_us = h.aoi_p50_us;
    m.aoi_p99_us = h.aoi_p99_us;
    m.latency_p50_us = h.latency_p50_us;
    m.latency_p99_us = h.latency_p99_us;
    m.dropped_frames = h.dropped_frames;
    m.dropped_broadcasts = h.dropped_broadcasts;
    m
}

/// Turns snapshots into metrics rows and files.
pub struct Recorder {
    outputs: Outputs,
    radius: f64,
    alpha: u32,
    start: Option<(f64, f64)>,
    first_at: Option<Instant>,
    last_at: Option<Instant>,
    /// Deadline misses so far.
    pub deadline_misses: u64,
    /// Invalid actions so far (as counted by the medium).
    pub invalid_actions: u64,
}

impl Recorder {
    /// A recorder writing into `dir`.
    pub fn new(dir: &Path, s: &Scenario) -> Result<Self> {
        Ok(Self {
            outputs: Outputs::create(dir, s.poses)?,
            radius: s.radius,
            alpha: s.alpha,
            start: None,
            first_at: None,
            last_at: None,
            deadline_misses: 0,
            invalid_actions: 0,
        })
    }

    /// The last metrics row written.
    pub fn last(&self) -> Option<crate::metrics::TickMetrics> {
        self.outputs.last()
    }

    /// Rows written.
    pub fn rows(&self) -> u64 {
        self.outputs.rows()
    }

    /// Seconds from the first tick to the last.
    pub fn wall_seconds(&self) -> f64 {
        match (self.first_at, self.last_at) {
            (Some(a), Some(b)) => (b - a).as_secs_f64(),
            _ => 0.0,
        }
    }
}

impl TickSink for Recorder {
    fn tick(&mut self, h: &SnapshotHeader, truth: &[RobotTruth]) -> Result<()> {
        let now = Instant::now();
        self.first_at.get_or_insert(now);
        self.last_at = Some(now);
        if h.tick == 0 {
            self.start = centroid(truth);
        }
        let m = tick_metrics(h, truth, self.radius, self.alpha, self.start);
        self.deadline_misses += u64::from(h.deadline_misses);
        self.invalid_actions += u64::from(h.invalid_samples);
        self.outputs.write_tick(&m, truth)
    }
}

/// What a finished run tells the caller.
#[derive(Debug)]
pub struct RunOutcome {
    /// The output folder.
    pub dir: PathBuf,
    /// The summary written.
    pub summary: Summary,
    /// The process exit code.
    pub exit_code: u8,
}

/// Runs a validated scenario into a prepared folder.
pub fn execute(
    s: &Scenario,
    dir: &Path,
    bin_dir: Option<&Path>,
    stop: &AtomicBool,
) -> Result<RunOutcome> {
    execute_with(s, dir, bin_dir, stop, None, false)
}

/// [`execute`], also recording the run to `record` (or, for `watch`, to
/// `DIR/recording.swarm`) and showing the live view while it runs.
pub fn execute_with(
    s: &Scenario,
    dir: &Path,
    bin_dir: Option<&Path>,
    stop: &AtomicBool,
    record: Option<&Path>,
    watch: bool,
) -> Result<RunOutcome> {
    std::fs::write(
        dir.join("scenario.toml"),
        toml::to_string(s).context("serialising scenario")?,
    )
    .context("writing scenario.toml")?;
    let initial = place(s);
    let mut rec = Recorder::new(dir, s)?;
    let mut stats = ProcessStats::default();
    let mut events = EventLog::create(dir)?;
    let recording = if record.is_some() || watch {
        Some(crate::record::Recording::create_for_run(dir, record, s)?)
    } else {
        None
    };
    let view = match (&recording, watch) {
        (Some(r), true) => Some(crate::watch::LiveView::start(
            r.path(),
            format!("run {}", dir.display()),
        )?),
        _ => None,
    };
    let mut sink = crate::record::Tee::new(&mut rec, recording);
    let ending = match s.transport {
        Transport::Inproc => run_inproc(s, &initial, &mut sink, stop),
        Transport::Iceoryx2 => Binaries::locate(bin_dir)
            .and_then(|b| run_processes(s, &initial, &b, &mut sink, &mut events, stop, &mut stats)),
        Transport::Matrix => crate::matrix_run::run_matrix(s, &initial, &mut sink, stop),
    };
    let recording = sink.into_recording();
    let (reason, detail, code) = match &ending {
        Ok(Ending::Completed) => ("completed", None, 0),
        Ok(Ending::Interrupted) => ("interrupted", None, 130),
        Ok(Ending::MediumDied(d)) => ("medium-died", Some(d.clone()), 1),
        Err(e) => ("error", Some(format!("{e:#}")), 1),
    };
    let wall = rec.wall_seconds();
    let rows = rec.outputs.rows();
    let summary = Summary {
        robots: s.robots,
        steps: s.steps,
        seed: s.seed,
        algorithm: s.algorithm.to_string(),
        transport: s.transport.to_string(),
        reason: reason.into(),
        detail,
        r#final: rec.outputs.last(),
        ticks_recorded: rows,
        wall_seconds: wall,
        ticks_per_second: if wall > 0.0 {
            rows.saturating_sub(1) as f64 / wall
        } else {
            0.0
        },
        startup_seconds: stats.startup_seconds,
        cpu: stats.cpu,
        deadline_misses: rec.deadline_misses,
        events: events
            .counts()
            .iter()
            .map(|(k, v)| (k.to_string(), *v))
            .collect(),
        detection: crate::output::Detection::from(&stats.detection_ticks, &stats.detection_seconds),
        invalid_samples: InvalidCounts {
            action: rec.invalid_actions,
            snapshot: stats.invalid_snapshots,
        },
        scenario: s.clone(),
    };
    summary.write(dir)?;
    if let Some(mut r) = recording {
        for e in events.events() {
            if let Err(err) = r.event(e) {
                tracing::error!("recording: {err:#}");
                break;
            }
        }
        if let Err(err) = r.finish(&summary) {
            tracing::error!("recording: {err:#}");
        }
    }
    if let Some(v) = view {
        // The user closes the view (q); the summary prints after.
        v.wait()?;
    }
    Ok(RunOutcome {
        dir: dir.to_path_buf(),
        summary,
        exit_code: code,
    })
}

/// One line per fact, for the terminal.
pub fn describe(o: &RunOutcome) -> String {
    let s = &o.summary;
    let f = s.r#final.unwrap_or_default();
    let mut out = format!(
        "{} robots, {} steps, {} over {}, seed {}: {}\n  final tick {}: alive {}, connected {}, sub-swarms {}, distance {:.3}\n  {:.0} ticks/s over {:.2} s wall; {} deadline misses; {} invalid samples\n  results in {}",
        s.robots, s.steps, s.algorithm, s.transport, s.seed, s.reason, f.tick, f.alive, f.connected, f.subswarms, f.distance, s.ticks_per_second, s.wall_seconds, s.deadline_misses, s.invalid_samples.action + s.invalid_samples.snapshot, o.dir.display()
    );
    if let Some(d) = &s.detail {
        out.push_str(&format!("\n  {d}"));
    }
    out
}
