//! The files of one run's folder, named once: what `supervisor run` writes there, what
//! `replay` rebuilds, and what the readers (`watch`, `serve`, `sweep`, `study`, `merge`)
//! look for.

use std::path::{Path, PathBuf};

/// A run's output folder and the names of its files.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RunDir(PathBuf);

impl RunDir {
    /// The resolved scenario the run ran.
    pub const SCENARIO: &'static str = "scenario.toml";
    /// One row per recorded tick.
    pub const METRICS: &'static str = "metrics.csv";
    /// Fault and detection events.
    pub const EVENTS: &'static str = "events.csv";
    /// Every robot's pose per tick (`--poses`).
    pub const POSES: &'static str = "poses.csv";
    /// How the run ended, written last.
    pub const SUMMARY: &'static str = "summary.json";
    /// `summary.json` while it is written (then renamed).
    pub const SUMMARY_TMP: &'static str = ".summary.json.tmp";
    /// The probe that the folder is writable, removed at once.
    pub const WRITE_TEST: &'static str = ".write-test";
    /// The recording a run served to a browser leaves, and `watch DIR` reads.
    pub const RECORDING: &'static str = "recording.swarm";
    /// The robots' output, one file each.
    pub const LOGS: &'static str = "logs";

    /// The files a run writes itself, which `--record` may not name.
    pub const OWN: [&'static str; 7] = [
        Self::SCENARIO,
        Self::METRICS,
        Self::EVENTS,
        Self::POSES,
        Self::SUMMARY,
        Self::SUMMARY_TMP,
        Self::WRITE_TEST,
    ];

    /// The run folder at `dir`.
    pub fn new(dir: impl Into<PathBuf>) -> Self {
        Self(dir.into())
    }

    /// The folder.
    pub fn path(&self) -> &Path {
        &self.0
    }

    /// `scenario.toml`.
    pub fn scenario(&self) -> PathBuf {
        self.0.join(Self::SCENARIO)
    }

    /// `metrics.csv`.
    pub fn metrics(&self) -> PathBuf {
        self.0.join(Self::METRICS)
    }

    /// `events.csv`.
    pub fn events(&self) -> PathBuf {
        self.0.join(Self::EVENTS)
    }

    /// `poses.csv`.
    pub fn poses(&self) -> PathBuf {
        self.0.join(Self::POSES)
    }

    /// `summary.json`.
    pub fn summary(&self) -> PathBuf {
        self.0.join(Self::SUMMARY)
    }

    /// `.summary.json.tmp`.
    pub fn summary_tmp(&self) -> PathBuf {
        self.0.join(Self::SUMMARY_TMP)
    }

    /// `.write-test`.
    pub fn write_test(&self) -> PathBuf {
        self.0.join(Self::WRITE_TEST)
    }

    /// `recording.swarm`.
    pub fn recording(&self) -> PathBuf {
        self.0.join(Self::RECORDING)
    }

    /// `logs/`.
    pub fn logs(&self) -> PathBuf {
        self.0.join(Self::LOGS)
    }
}
