//! [`Scenario::validate`]: every field's range and the relations between fields.

use super::algorithm::Algorithm;
use super::error::{err, positive, ScenarioError};
use super::link::{RadioLoss, LOSS_ALLOWED};
use super::options::{Timing, Transport};
use super::values::{DelayShape, Noise, RobotSet, DELAY_ALLOWED, NOISE_ALLOWED};
use super::{hosts, settings};
use super::{Scenario, MAX_DISTANCE, MAX_PROCESS_ROBOTS, MAX_ROBOTS};

impl Scenario {
    /// Checks every field's range and the relations between fields.
    pub fn validate(&self) -> Result<(), ScenarioError> {
        if self.transport == Transport::Iceoryx2 && self.robots > MAX_PROCESS_ROBOTS {
            return Err(err("robots", self.robots, format!("1..={MAX_PROCESS_ROBOTS} with transport iceoryx2 (one process per robot); use inproc for more")));
        }
        if self.robots < 1 || self.robots > MAX_ROBOTS {
            return Err(err("robots", self.robots, format!("1..={MAX_ROBOTS}")));
        }
        // The plain ranges, as the settings table declares them.
        for row in settings::table() {
            if row.number_in(self).is_some_and(|v| !row.allowed.admits(v)) {
                return Err(err(row.key, row.shown(self), row.allowed.text()));
            }
        }
        // A robot senses at most MAX_NEIGHBOURS neighbours (the frame's capacity), so an
        // α or β above it could never be met; a single robot keeps the neighbourless 1.
        let cap = crate::wire::MAX_NEIGHBOURS as u32;
        let most = self.robots.saturating_sub(1).clamp(1, cap);
        for (field, v) in [("alpha", self.alpha), ("beta", self.beta)] {
            if !(1..=most).contains(&v) {
                let why = if self.robots == 1 {
                    "1 for a single robot".to_string()
                } else if self.robots - 1 > cap {
                    format!("1..={most} (at most the {cap} neighbours a frame holds)")
                } else {
                    format!("1..={most} (1 to robots - 1)")
                };
                return Err(err(field, v, why));
            }
        }
        positive("radius", self.radius)?;
        if self.radius > MAX_DISTANCE {
            return Err(err(
                "radius",
                self.radius,
                format!("0 < radius <= {MAX_DISTANCE:e}"),
            ));
        }
        positive("step_length", self.step_length)?;
        if self.step_length >= self.radius {
            return Err(err(
                "step_length",
                self.step_length,
                format!("less than radius ({})", self.radius),
            ));
        }
        positive("avoid_radius", self.avoid_radius)?;
        if self.avoid_radius >= self.radius {
            return Err(err(
                "avoid_radius",
                self.avoid_radius,
                format!("less than radius ({})", self.radius),
            ));
        }
        positive("bridge_inner_radius", self.bridge_inner_radius)?;
        if self.bridge_inner_radius >= self.radius {
            return Err(err(
                "bridge_inner_radius",
                self.bridge_inner_radius,
                format!("less than radius ({})", self.radius),
            ));
        }
        match self.noise {
            n if n
                .percent()
                .is_some_and(|p| !(p.is_finite() && (0.0..100.0).contains(&p))) =>
            {
                return Err(err("noise", self.noise, NOISE_ALLOWED));
            }
            Noise::Gaussian { sigma } if !(sigma.is_finite() && sigma >= 0.0) => {
                return Err(err("noise", self.noise, NOISE_ALLOWED));
            }
            Noise::Gaussian { sigma } if sigma > MAX_DISTANCE => {
                return Err(err(
                    "noise",
                    self.noise,
                    format!("gaussian:SIGMA with 0 <= SIGMA <= {MAX_DISTANCE:e}"),
                ));
            }
            _ => {}
        }
        if let Some(c) = self.control {
            if !(c.heading_deg.is_finite() && c.heading_deg.abs() <= 360.0) {
                return Err(err(
                    "control",
                    String::from(c),
                    "HEADING@TICK with a heading in degrees, -360..=360",
                ));
            }
            if c.from_tick > self.steps {
                return Err(err(
                    "control",
                    String::from(c),
                    format!("a tick within the run (0..={})", self.steps),
                ));
            }
            if self.algorithm.is_grid() && (c.heading_deg.rem_euclid(90.0) != 0.0) {
                return Err(err(
                    "control",
                    String::from(c),
                    "a multiple of 90 degrees (N/S/E/W) for the grid algorithm",
                ));
            }
        }
        let loss = self.asynchronous.radio_loss;
        if !loss.is_valid() {
            return Err(err("asynchronous.radio_loss", loss, LOSS_ALLOWED));
        }
        // An async broadcast is lost for all its receivers at once: no one distance.
        if self.timing == Timing::Async && matches!(loss, RadioLoss::Distance { .. }) {
            return Err(err(
                "asynchronous.radio_loss",
                loss,
                "a probability or ge:... with timing async (distance:P0,P1 only in lockstep)",
            ));
        }
        if self.radio_log.is_some()
            && (self.timing == Timing::Async || self.transport == Transport::Matrix)
        {
            return Err(err(
                "radio_log",
                "a radio log",
                "only in lockstep, with transport iceoryx2 or inproc",
            ));
        }
        // Each part of a delay must be a time by itself, not only their sum.
        let d = self.asynchronous.radio_delay;
        let parts = d.fixed_ms.is_finite()
            && d.random_ms.is_finite()
            && d.fixed_ms >= 0.0
            && d.random_ms >= 0.0;
        let fits = match d.shape {
            DelayShape::Uniform => d.fixed_ms + d.random_ms <= 60_000.0,
            DelayShape::Normal => d.fixed_ms <= 60_000.0 && d.random_ms <= 60_000.0,
            DelayShape::LogNormal => d.fixed_ms <= 60_000.0 && d.random_ms <= 5.0,
        };
        if !(parts && fits) {
            return Err(err(
                "asynchronous.radio_delay",
                String::from(d),
                DELAY_ALLOWED,
            ));
        }
        // The matrix model has no radio messages to hold.
        if self.timing == Timing::Lockstep
            && self.transport == Transport::Matrix
            && d != super::values::Delay::default()
        {
            return Err(err(
                "asynchronous.radio_delay",
                String::from(d),
                "no delay with transport matrix (lockstep delays with iceoryx2 or inproc)",
            ));
        }
        if self.timing == Timing::Async && self.transport != Transport::Iceoryx2 {
            return Err(err(
                "timing",
                "async",
                format!("only with transport iceoryx2, not {}", self.transport),
            ));
        }
        if !self.robots_per_port_worker.is_multiple_of(64)
            || self.robots_per_port_worker > MAX_PROCESS_ROBOTS
        {
            return Err(err(
                "robots_per_port_worker",
                self.robots_per_port_worker,
                format!("0 (auto) or a multiple of 64 up to {MAX_PROCESS_ROBOTS}"),
            ));
        }
        let mut seen = std::collections::BTreeSet::new();
        for o in &self.overrides {
            if o.robots.is_empty() {
                return Err(err("overrides.robots", "[]", "at least one robot id"));
            }
            for &id in &o.robots {
                if id >= self.robots {
                    return Err(err(
                        "overrides.robots",
                        id,
                        format!("robot ids 0..{}", self.robots),
                    ));
                }
                if !seen.insert(id) {
                    return Err(err(
                        "overrides.robots",
                        id,
                        "each robot in one override only",
                    ));
                }
            }
            // The medium moves the whole fleet one way: on the grid or not.
            if o.algorithm.is_grid() != self.algorithm.is_grid() {
                return Err(err(
                    "overrides.algorithm",
                    &o.algorithm,
                    format!(
                        "a controller that moves like `algorithm` ({}): {}",
                        self.algorithm,
                        if self.algorithm.is_grid() {
                            "on the grid"
                        } else {
                            "off the grid"
                        }
                    ),
                ));
            }
        }
        if self.transport == Transport::Matrix
            && (self.algorithm != Algorithm::Alpha || !self.overrides.is_empty())
        {
            return Err(err(
                "transport",
                "matrix",
                format!(
                    "only with algorithm alpha (the grid alpha), not {}",
                    self.algorithm
                ),
            ));
        }
        hosts::check(
            &self.hosts,
            self.robots,
            self.transport,
            self.keys.as_deref(),
        )?;
        if self.trace.is_some() && self.transport == Transport::Matrix {
            return Err(err(
                "trace",
                "a trace with transport matrix",
                "a trace only with transport iceoryx2 or inproc (the matrix model has no robots to trace)",
            ));
        }
        if let Some(m) = self.trace_robots.as_ref().and_then(|t| t.max()) {
            if m >= self.robots {
                return Err(err(
                    "trace_robots",
                    String::from(self.trace_robots.clone().unwrap_or(RobotSet(vec![]))),
                    format!("ids of the fleet, 0..={}", self.robots - 1),
                ));
            }
        }
        self.faults.check(self.robots, self.steps)?;
        // Faults signal robot processes; the in-process engines have none, and a run that
        // quietly ignored them would look like a swarm that survived them.
        let not_in_medium = self.timing != Timing::Lockstep || self.transport == Transport::Matrix;
        if let Some(f) = self.faults.radio(self.seed, self.robots).first() {
            if not_in_medium {
                return Err(err(
                    "faults.schedule",
                    format!("a {} fault", f.kind.name()),
                    "faults the medium carries out (mute, deaf, partition, sensor-bias, sensor-freeze) only in lockstep, with transport iceoryx2 or inproc",
                ));
            }
        }
        if !self.faults.clock_steps(self.seed, self.robots).is_empty()
            && self.timing != Timing::Async
        {
            return Err(err(
                "faults.schedule",
                "a clock-step",
                "clock-steps only with timing async (a lockstep robot has no clock of its own)",
            ));
        }
        if let Some(c) = self.faults.radio_chaos().first().filter(|_| not_in_medium) {
            return Err(err(
                "faults.chaos",
                c.spec.to_string(),
                "chaos mutes, deafs and sensor freezes only in lockstep, with transport iceoryx2 or inproc",
            ));
        }
        if self.transport != Transport::Iceoryx2 {
            let f = &self.faults;
            // A process fault among `[[faults.schedule]]` (radio faults run in process).
            let listed = f.schedule.len() > f.radio(self.seed, self.robots).len();
            let scheduled = [
                ("faults.schedule", listed),
                ("faults.kill", !f.kill.is_empty()),
                ("faults.pause", !f.pause.is_empty()),
                ("faults.respawn_after", f.respawn_after.is_some()),
                ("faults.chaos_kill_rate", f.chaos_kill_rate > 0.0),
                (
                    "faults.chaos",
                    f.chaos.iter().any(|c| c.kind.radio().is_none()),
                ),
            ];
            if let Some((field, _)) = scheduled.iter().find(|(_, on)| *on) {
                return Err(err(
                    field,
                    format!("a fault with transport {}", self.transport),
                    "faults only with transport iceoryx2 (they kill, pause and respawn robot processes)",
                ));
            }
        }
        let p = &self.placement;
        if !(p.spread.is_finite() && p.spread > 0.0 && p.spread <= 1.0) {
            return Err(err(
                "placement.spread",
                p.spread,
                "0 < spread <= 1 (a fraction of radius)",
            ));
        }
        if !(p.min_separation.is_finite()
            && p.min_separation >= 0.0
            && p.min_separation < p.spread * self.radius)
        {
            return Err(err(
                "placement.min_separation",
                p.min_separation,
                format!(
                    "0 <= min_separation < spread × radius ({})",
                    p.spread * self.radius
                ),
            ));
        }
        // `placement.index` only seeds the layout generator: every u32 is a valid layout.
        if let Some(out) = &self.out {
            // An empty path would be the current folder: results would land beside the
            // user's files.
            if out.as_os_str().is_empty() {
                return Err(err("out", "\"\"", "a folder path (not empty)"));
            }
        }
        Ok(())
    }
}
