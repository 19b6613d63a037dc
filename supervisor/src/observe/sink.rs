//! What a transport feeds, tick by tick ([`TickSink`]), how its run ended ([`Ending`]),
//! and the run's own sink, the [`Recorder`], which turns snapshots into metrics rows and
//! files.

use super::metrics::{centroid, compute, MetricParams, TickMetrics};
use super::output::Outputs;
use super::recovery::SwarmRow;
use anyhow::Result;
use shared::scenario::Scenario;
use shared::wire::{RobotTruth, SnapshotHeader};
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
    pub fn recovery(&self, events: &[super::events::Event]) -> Vec<super::recovery::Recovery> {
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
