//! The run clock: one monotonic time base for every process of a run.
//!
//! Every timestamp on the wire (`Frame::sent_at_ns`, `Action::sent_at_ns`,
//! `Action::frame_sent_at_ns`, `SnapshotHeader::published_at_ns`) is run-clock time in ns.
//! The run clock is derived from the machine's `CLOCK_MONOTONIC`, which all processes on
//! one machine share: `run = epoch + (monotonic − epoch) × time_scale`, where `epoch` is a
//! monotonic reading the medium takes when it starts. With `time_scale = 1` (lockstep, and
//! async by default) the run clock *is* `CLOCK_MONOTONIC`. Durations of the scenario's
//! async settings (rates, delays, liveness) are run-clock durations; one run-clock second
//! lasts `1 / time_scale` wall seconds.
//!
//! The medium hands the clock and the robot's timing to each robot as an attribute of the
//! robot's `frame/<id>` service ([`TIMING_ATTRIBUTE`], JSON of [`RobotTiming`]), so a
//! respawned robot finds it too. This module only does the arithmetic; reading
//! `CLOCK_MONOTONIC` is left to the processes, so the conversion can be tested with
//! made-up readings.

use crate::scenario::{Scenario, Timing};
use serde::{Deserialize, Serialize};
use std::time::Duration;

/// Key of the `frame/<id>` service attribute holding the robot's [`RobotTiming`] as JSON.
pub const TIMING_ATTRIBUTE: &str = "swarm.timing";

/// The run clock: a monotonic epoch and a rate.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunClock {
    /// A `CLOCK_MONOTONIC` reading (ns) at which run clock and monotonic clock agree.
    pub epoch_ns: u64,
    /// Run clock / wall clock, > 0.
    pub time_scale: f64,
}

impl RunClock {
    /// The run-clock time (ns) at monotonic time `monotonic_ns`.
    pub fn run_ns(&self, monotonic_ns: u64) -> u64 {
        let since = monotonic_ns.saturating_sub(self.epoch_ns);
        if self.time_scale == 1.0 {
            return self.epoch_ns.saturating_add(since);
        }
        self.epoch_ns
            .saturating_add((since as f64 * self.time_scale) as u64)
    }

    /// The monotonic time (ns) at run-clock time `run_ns` (the inverse of [`Self::run_ns`]).
    /// A time before the epoch is not clamped to it: a host whose clock is ahead reads the
    /// medium's stamps as before its own epoch, and the trace needs them as they were.
    pub fn monotonic_ns(&self, run_ns: u64) -> u64 {
        if self.time_scale == 1.0 {
            return run_ns;
        }
        match run_ns.checked_sub(self.epoch_ns) {
            Some(since) => self
                .epoch_ns
                .saturating_add((since as f64 / self.time_scale) as u64),
            None => self
                .epoch_ns
                .saturating_sub(((self.epoch_ns - run_ns) as f64 / self.time_scale) as u64),
        }
    }

    /// The wall duration of a run-clock span of `run_ns` ns (negative spans give zero).
    pub fn wall(&self, run_ns: f64) -> Duration {
        if run_ns.is_nan() || run_ns <= 0.0 {
            return Duration::ZERO;
        }
        Duration::from_nanos((run_ns / self.time_scale).min(u64::MAX as f64 / 2.0) as u64)
    }
}

/// What a robot process needs to know about time: the mode, the run clock and its own
/// control loop's nominal settings (its drift is drawn from its own seed).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotTiming {
    /// Lockstep (answer every frame) or async (own control loop).
    pub timing: Timing,
    /// The run clock.
    pub clock: RunClock,
    /// Nominal control-loop rate, run-clock Hz.
    pub control_hz: f64,
    /// Each control period varies uniformly by ± this fraction of it.
    pub jitter: f64,
    /// The robot's clock drift is drawn uniformly in ± this many ppm.
    pub drift_ppm: f64,
}

impl RobotTiming {
    /// The timing the robots of `s` run with, on `clock`.
    pub fn for_scenario(s: &Scenario, clock: RunClock) -> Self {
        let a = &s.asynchronous;
        Self {
            timing: s.timing,
            clock,
            control_hz: a.control_hz,
            jitter: a.jitter,
            drift_ppm: a.drift_ppm,
        }
    }

    /// Lockstep on the plain monotonic clock (epoch 0, scale 1): what a robot assumes
    /// when the frame service carries no timing.
    pub fn plain_lockstep() -> Self {
        Self {
            timing: Timing::Lockstep,
            clock: RunClock {
                epoch_ns: 0,
                time_scale: 1.0,
            },
            control_hz: 1.0,
            jitter: 0.0,
            drift_ppm: 0.0,
        }
    }

    /// The attribute value (JSON).
    pub fn to_attribute(&self) -> String {
        serde_json::to_string(self).unwrap_or_default()
    }

    /// Parses an attribute value, checking the numbers.
    pub fn from_attribute(text: &str) -> Result<Self, String> {
        let t: Self = serde_json::from_str(text).map_err(|e| format!("{TIMING_ATTRIBUTE}: {e}"))?;
        let ok = t.clock.time_scale.is_finite()
            && t.clock.time_scale > 0.0
            && t.control_hz.is_finite()
            && t.control_hz > 0.0
            && (0.0..=1.0).contains(&t.jitter)
            && t.drift_ppm.is_finite()
            && (0.0..1e6).contains(&t.drift_ppm);
        if ok {
            Ok(t)
        } else {
            Err(format!(
                "{TIMING_ATTRIBUTE}: numbers out of range in {text}"
            ))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_run_clock_is_monotonic_time_at_scale_one_and_runs_faster_when_scaled() {
        let c = RunClock {
            epoch_ns: 1_000,
            time_scale: 1.0,
        };
        assert_eq!(c.run_ns(5_000), 5_000);
        assert_eq!(c.run_ns(10), 1_000, "before the epoch: the epoch");
        let f = RunClock {
            epoch_ns: 1_000,
            time_scale: 4.0,
        };
        assert_eq!(f.run_ns(2_000), 5_000);
        assert_eq!(f.monotonic_ns(5_000), 2_000);
        // A stamp from before the epoch (a host ahead reads the medium's) keeps its place.
        assert_eq!(f.monotonic_ns(600), 900);
        assert_eq!(c.monotonic_ns(10), 10);
        assert_eq!(f.wall(4_000.0), Duration::from_nanos(1_000));
        assert_eq!(f.wall(-3.0), Duration::ZERO);
    }

    #[test]
    fn robot_timing_round_trips_through_its_attribute_and_fits_in_one() {
        let mut s = Scenario {
            timing: Timing::Async,
            ..Scenario::default()
        };
        s.asynchronous.jitter = 0.25;
        let t = RobotTiming::for_scenario(
            &s,
            RunClock {
                epoch_ns: u64::MAX / 3,
                time_scale: 1000.0,
            },
        );
        let text = t.to_attribute();
        assert!(
            text.len() <= 256,
            "an iceoryx2 attribute value holds 256 bytes: {text}"
        );
        assert_eq!(RobotTiming::from_attribute(&text).unwrap(), t);
        assert!(RobotTiming::from_attribute("{}").is_err());
        let bad = text.replace("0.25", "2.5");
        assert!(RobotTiming::from_attribute(&bad).is_err());
    }
}
