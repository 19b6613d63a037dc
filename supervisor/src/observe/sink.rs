//! What a transport feeds, tick by tick ([`TickSink`]), how its run ended ([`Ending`]),
//! and the run's own sink, the [`Recorder`], which turns snapshots into metrics rows and
//! files, and at the end into `summary.json` ([`Recorder::summary`], for a run and for
//! its replay alike).

use super::metrics::{centroid, compute, MetricParams, TickMetrics};
use super::output::{Detection, HostReport, InvalidCounts, Outputs, Reason, Summary};
use super::recovery::{Recovery, SwarmRow};
use anyhow::Result;
use shared::scenario::Scenario;
use shared::wire::{RobotTruth, SnapshotHeader};
use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

/// Consumes the snapshots of a run, tick by tick.
pub trait TickSink {
    /// Called once per tick, ticks in order from 0.
    fn tick(&mut self, header: &SnapshotHeader, truth: &[RobotTruth]) -> Result<()>;
}

/// How a transport's run ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Ending {
    /// Every tick ran.
    Completed,
    /// SIGINT or SIGTERM.
    Interrupted,
    /// The medium process died before the end.
    MediumDied(String),
    /// The run's shared memory was damaged from outside (the supervisor's relay died).
    SharedMemoryDamaged(String),
}

/// One `metrics.csv` row: the truth-derived columns plus the snapshot's counters.
pub fn tick_metrics(
    h: &SnapshotHeader,
    truth: &[RobotTruth],
    p: MetricParams,
    start: Option<(f64, f64)>,
) -> TickMetrics {
    let mut m = compute(h.tick, truth, p, start);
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
    m.delayed_broadcasts = h.delayed_broadcasts;
    m.held_broadcasts = h.held_broadcasts;
    m
}

/// Turns snapshots into metrics rows and files.
pub struct Recorder {
    outputs: Outputs,
    params: MetricParams,
    start: Option<(f64, f64)>,
    first_at: Option<Instant>,
    last_at: Option<Instant>,
    /// Deadline misses so far.
    pub deadline_misses: u64,
    /// Invalid actions so far (as counted by the medium).
    pub invalid_actions: u64,
    /// Foreign ports and samples so far (as counted by the medium).
    pub foreign_ports: u64,
    /// See `foreign_ports`.
    pub foreign_samples: u64,
    swarm: Vec<SwarmRow>,
}

impl Recorder {
    /// A recorder writing into `dir`.
    pub fn new(dir: &Path, s: &Scenario) -> Result<Self> {
        Ok(Self {
            outputs: Outputs::create(dir, s.poses)?,
            params: MetricParams::of(s),
            start: None,
            first_at: None,
            last_at: None,
            deadline_misses: 0,
            invalid_actions: 0,
            foreign_ports: 0,
            foreign_samples: 0,
            swarm: Vec::new(),
        })
    }

    /// The last metrics row written.
    pub fn last(&self) -> Option<TickMetrics> {
        self.outputs.last()
    }

    /// Rows written.
    pub fn rows(&self) -> u64 {
        self.outputs.rows()
    }

    /// Recovery from each fault of `events`, measured on the rows written so far.
    pub fn recovery(&self, events: &[super::events::Event]) -> Vec<Recovery> {
        super::recovery::recovery(&self.swarm, events)
    }

    /// Seconds from the first tick to the last.
    pub fn wall_seconds(&self) -> f64 {
        match (self.first_at, self.last_at) {
            (Some(a), Some(b)) => (b - a).as_secs_f64(),
            _ => 0.0,
        }
    }
}

/// How a run ended and what was measured beside its ticks: what `summary.json` says that
/// the [`Recorder`] does not know. A run and its replay each fill one in.
#[derive(Clone, Debug, Default)]
pub struct Outcome {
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
    /// Steps per second as the run measured it; `None`: from the rows and the wall time.
    pub ticks_per_second: Option<f64>,
    /// Wall time of fleet start-up, s.
    pub startup_seconds: f64,
    /// The one CPU the run was kept on, if it was.
    pub cpu: Option<usize>,
    /// The CPUs a split run dealt its robots round.
    pub cpus: Vec<usize>,
    /// Fault and detection events, per kind.
    pub events: BTreeMap<String, u64>,
    /// How fast the medium detected the deaths the supervisor caused.
    pub detection: Option<Detection>,
    /// Snapshots the supervisor dropped.
    pub invalid_snapshots: u64,
    /// How the swarm came back from each fault ([`Recorder::recovery`]).
    pub recovery: Vec<Recovery>,
    /// The machines that ran robots besides this one.
    pub hosts: Vec<HostReport>,
}

impl Recorder {
    /// The `summary.json` of a run of `s` that ended as `o`: the one place a summary is
    /// made, for a run and for a replay of its recording.
    pub fn summary(&self, s: &Scenario, o: Outcome) -> Summary {
        let ticks_per_second = o.ticks_per_second.unwrap_or(if o.wall_seconds > 0.0 {
            o.ticks_recorded.saturating_sub(1) as f64 / o.wall_seconds
        } else {
            0.0
        });
        Summary {
            robots: s.robots,
            steps: s.steps,
            seed: s.seed,
            algorithm: s.algorithm.to_string(),
            transport: s.transport.to_string(),
            reason: o.reason,
            detail: o.detail,
            r#final: o.r#final,
            ticks_recorded: o.ticks_recorded,
            wall_seconds: o.wall_seconds,
            ticks_per_second,
            startup_seconds: o.startup_seconds,
            cpu: o.cpu,
            cpus: o.cpus,
            deadline_misses: self.deadline_misses,
            events: o.events,
            detection: o.detection,
            recovery: o.recovery,
            invalid_samples: InvalidCounts {
                action: self.invalid_actions,
                foreign_ports: self.foreign_ports,
                foreign_samples: self.foreign_samples,
                snapshot: o.invalid_snapshots,
                network: InvalidCounts::network_of(&o.hosts),
            },
            scenario: s.clone(),
            hosts: o.hosts,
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
        let m = tick_metrics(h, truth, self.params, self.start);
        self.deadline_misses += u64::from(h.deadline_misses);
        self.invalid_actions += u64::from(h.invalid_samples);
        self.foreign_ports += u64::from(h.foreign_ports);
        self.foreign_samples += u64::from(h.foreign_samples);
        self.swarm.push(SwarmRow {
            tick: m.tick,
            alive: m.alive,
            connected: m.connected,
            subswarms: m.subswarms,
            largest: m.largest,
        });
        self.outputs.write_tick(&m, truth)
    }
}
