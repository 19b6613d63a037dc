//! The robot's own control loop in async runs.
//!
//! The robot wakes at its own control instants. Its nominal period is `1 / control_hz`
//! run-clock seconds; each period varies uniformly by `± jitter` of it, and the robot's
//! clock runs fast or slow by a drift drawn once, uniformly in `± drift_ppm`, from the
//! robot's own seed; the first instant falls at a seeded phase within one period of the
//! first frame. So robots are out of step with the medium and with each other.
//!
//! Between instants it keeps only the newest frame it was sent (by `sent_at_ns`, then
//! tick: a random radio delay can reorder frames). At an instant, if that frame is one it
//! has not acted on, it runs the controller on it and sends the action; otherwise it does
//! nothing. A stop frame ends the loop at once. When the robot falls more than a period
//! behind (it was paused, say), it does not catch up: the next instant is one period from
//! now. The controller decides on frames only; the clock only says when.

use super::answer::decide;
use super::exit::{parent_alive, Exit};
use super::tracer::Tracer;
use crate::brain::Controller;
use crate::port::FrameInbox;
use anyhow::Result;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use shared::clock::RobotTiming;
use shared::controller_config::ControllerConfig;
use shared::doorbell::Doorbell;
use shared::ipc;
use shared::rng::{rng_for, unit, Domain};
use shared::wire::{Action, Frame};
use std::time::{Duration, Instant};

/// How long one wait of the async loop may block before it re-checks everything.
const WAKE_BOUND: Duration = Duration::from_millis(100);

/// Salt of the robot's timing draws (its controller uses its seed directly).
const TIMING_STREAM: u64 = 0x7131_4E00;

/// The robot's control instants.
#[derive(Debug)]
pub struct Pacer {
    /// Nominal period on the wall clock, drift included, ns.
    period_ns: f64,
    jitter: f64,
    rng: ChaCha8Rng,
}

impl Pacer {
    /// The pacer of the robot with seed `seed` (its [`ControllerConfig::seed`]).
    pub fn new(seed: u64, t: &RobotTiming) -> Self {
        let run_period_ns = 1e9 / t.control_hz;
        let drift = Self::drift_ppm(seed, t.drift_ppm);
        Self {
            period_ns: run_period_ns / (1.0 + drift * 1e-6) / t.clock.time_scale,
            jitter: t.jitter,
            rng: rng_for(seed, Domain::Robot, &[TIMING_STREAM]),
        }
    }

    /// The robot's clock drift, ppm: uniform in `± max_ppm`, from its seed.
    pub fn drift_ppm(seed: u64, max_ppm: f64) -> f64 {
        (2.0 * unit(seed, Domain::Robot, &[TIMING_STREAM, 1]) - 1.0) * max_ppm
    }

    /// The nominal wall period, drift included.
    pub fn period(&self) -> Duration {
        Duration::from_nanos(self.period_ns as u64)
    }

    /// The delay of the first instant after the first frame: uniform in one period.
    pub fn phase(&mut self) -> Duration {
        Duration::from_nanos((self.period_ns * self.rng.random::<f64>()) as u64)
    }

    /// The next period: nominal × (1 + jitter × u), u uniform in [−1, 1].
    pub fn next_period(&mut self) -> Duration {
        let u = 2.0 * self.rng.random::<f64>() - 1.0;
        Duration::from_nanos((self.period_ns * (1.0 + self.jitter * u)).max(0.0) as u64)
    }
}

/// The robot's scheduled clock-steps: its clock jumps by `ms` once the world passes tick
/// `at` (its newest frame is of a later tick), if this process held a frame of `at` or
/// before (a robot started after `at`, respawned, has the clock as it is).
struct ClockSteps {
    /// (at, ms, whether a frame of `at` or before was held), pending.
    pending: Vec<(u64, f64, bool)>,
    /// Wall seconds per run-clock second.
    wall_per_run: f64,
}

impl ClockSteps {
    fn new(steps: &[(u64, f64)], t: &RobotTiming) -> Self {
        Self {
            pending: steps.iter().map(|&(at, ms)| (at, ms, false)).collect(),
            wall_per_run: 1.0 / t.clock.time_scale,
        }
    }

    /// After taking a frame of `tick`: jumps the clock of each step now due. The next
    /// control instant is a reading of the robot's clock, so a jump forward by `ms`
    /// brings it `ms` sooner and a jump back puts it off by `ms`.
    fn follow(&mut self, tick: u64, next: &mut Option<Instant>) {
        if self.pending.is_empty() {
            return;
        }
        for (at, ms, before) in &mut self.pending {
            if tick <= *at {
                *before = true;
            } else if *before {
                if let Some(n) = next.as_mut() {
                    let by = Duration::from_secs_f64(ms.abs() / 1e3 * self.wall_per_run);
                    *n = if *ms > 0.0 {
                        n.checked_sub(by).unwrap_or(*n)
                    } else {
                        *n + by
                    };
                }
                tracing::info!(at = *at, ms = *ms, "clock-step");
            }
        }
        // Applied, or passed unseen (never to apply).
        self.pending.retain(|&(at, ..)| tick <= at);
    }
}

/// The robot's ports.
pub struct Io<'a> {
    /// Frames from the medium.
    pub frames: &'a FrameInbox,
    /// Wake-ups: the medium rings our word with each frame.
    pub bell: &'a Doorbell,
    /// Stamps, sends and posts an action.
    pub send: &'a dyn Fn(Action) -> Result<()>,
    /// Whether the medium ended the robot's life (it declared it dead).
    pub life_ended: &'a dyn Fn() -> bool,
}

/// Runs the control loop until the stop frame, a termination request or the parent's death.
pub fn run(
    io: &Io,
    controller: &mut dyn Controller,
    cfg: &ControllerConfig,
    timing: &RobotTiming,
    parent: Option<u32>,
    tracer: &mut Tracer,
) -> Result<Exit> {
    let mut pacer = Pacer::new(cfg.seed, timing);
    let mut newest = Box::<Frame>::default();
    // (sent_at_ns, tick) of the newest frame held, and whether it is still to be acted on.
    let mut newest_key: Option<(u64, u64)> = None;
    let mut fresh = false;
    let mut warned = false;
    let mut invalid = 0u64;
    let mut next: Option<Instant> = None;
    tracing::debug!(robot = cfg.id, period = ?pacer.period(), "async control loop");
    let mut seen = io.bell.robot_seq(cfg.id);
    let mut clock = ClockSteps::new(&cfg.clock_steps, timing);
    loop {
        let timeout = next.map_or(WAKE_BOUND, |w| {
            w.saturating_duration_since(Instant::now()).min(WAKE_BOUND)
        });
        io.bell.wait_robot(cfg.id, seen, timeout);
        // EINTR (e.g. SIGCONT after a pause) is not a request to stop.
        if ipc::termination_requested() {
            return Ok(Exit::Signalled);
        }
        if (io.life_ended)() {
            return Ok(Exit::LifeEnded);
        }
        // Read before looking, so a ring after the look ends the next wait at once.
        seen = io.bell.robot_seq(cfg.id);
        let t0 = tracer.now();
        let mut took = false;
        let stopped = io.frames.drain(&mut invalid, |frame| {
            let key = (frame.sent_at_ns, frame.tick);
            if newest_key.is_none_or(|k| key > k) {
                newest.copy_valid_from(frame);
                newest_key = Some(key);
                fresh = true;
                took = true;
            }
            Ok(())
        })?;
        if stopped {
            return Ok(Exit::Stopped);
        }
        if took {
            tracer.sensed(&newest, t0, tracer.now());
            clock.follow(newest.tick, &mut next);
        }
        let now = Instant::now();
        if next.is_none() && newest_key.is_some() {
            next = Some(now + pacer.phase());
        }
        if let Some(at) = next.filter(|&at| now >= at) {
            if fresh {
                let t1 = tracer.now();
                let mut action = decide(&newest, &mut warned, |f| controller.try_step(f))?;
                action.frame_sent_at_ns = newest.sent_at_ns;
                fresh = false;
                let t2 = tracer.now();
                (io.send)(action)?;
                tracer.acted(newest.tick, t1, t2, tracer.now());
            }
            let mut following = at + pacer.next_period();
            if following <= now {
                following = now + pacer.next_period();
            }
            next = Some(following);
        }
        if !parent_alive(parent) {
            return Ok(Exit::Orphaned);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::clock::RunClock;
    use shared::scenario::Timing;

    fn timing(control_hz: f64, jitter: f64, drift_ppm: f64, time_scale: f64) -> RobotTiming {
        RobotTiming {
            timing: Timing::Async,
            clock: RunClock {
                epoch_ns: 0,
                time_scale,
            },
            control_hz,
            jitter,
            drift_ppm,
        }
    }

    #[test]
    fn without_jitter_or_drift_every_period_is_the_nominal_one_scaled_to_the_wall() {
        let mut p = Pacer::new(5, &timing(50.0, 0.0, 0.0, 2.0));
        for _ in 0..10 {
            assert_eq!(p.next_period(), Duration::from_millis(10));
        }
        assert!(p.phase() < Duration::from_millis(10));
    }

    #[test]
    fn jitter_spreads_periods_uniformly_around_the_nominal_one() {
        let mut p = Pacer::new(5, &timing(10.0, 0.5, 0.0, 1.0));
        let v: Vec<f64> = (0..4000).map(|_| p.next_period().as_secs_f64()).collect();
        assert!(v.iter().all(|&x| (0.05..=0.15).contains(&x)));
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        // Uniform on [0.05, 0.15]: sd 0.029, sd of the mean 0.00046.
        assert!((mean - 0.1).abs() < 0.003, "{mean}");
        assert!(v.iter().any(|&x| x < 0.06) && v.iter().any(|&x| x > 0.14));
    }

    #[test]
    fn drift_is_per_robot_seeded_and_bounded() {
        let d: Vec<f64> = (0..200).map(|s| Pacer::drift_ppm(s, 100.0)).collect();
        assert!(d.iter().all(|x| x.abs() <= 100.0));
        assert!(d.iter().any(|&x| x > 50.0) && d.iter().any(|&x| x < -50.0));
        assert_eq!(Pacer::drift_ppm(7, 100.0), Pacer::drift_ppm(7, 100.0));
        assert_eq!(Pacer::drift_ppm(7, 0.0), 0.0);
        // A fast clock (positive drift) ticks sooner.
        let seed = (0..200).find(|&s| Pacer::drift_ppm(s, 1e5) > 5e4).unwrap();
        let mut p = Pacer::new(seed, &timing(1.0, 0.0, 1e5, 1.0));
        assert!(p.next_period() < Duration::from_millis(953));
    }

    #[test]
    fn a_clock_step_moves_the_next_instant_once_the_world_passes_its_tick() {
        let t = timing(10.0, 0.0, 0.0, 2.0);
        let base = Instant::now() + Duration::from_secs(10);
        let mut next = Some(base);
        let mut c = ClockSteps::new(&[(5, -1000.0), (7, 400.0)], &t);
        for tick in [3, 5] {
            c.follow(tick, &mut next);
        }
        assert_eq!(next, Some(base), "not before the world passes tick 5");
        c.follow(6, &mut next);
        // Run-clock ms at time scale 2: half as many wall ms.
        assert_eq!(next, Some(base + Duration::from_millis(500)));
        c.follow(6, &mut next);
        assert_eq!(next, Some(base + Duration::from_millis(500)), "once");
        c.follow(9, &mut next);
        assert_eq!(
            next,
            Some(base + Duration::from_millis(300)),
            "forward: sooner"
        );
        // A process whose first frame is past the step's tick (respawned) keeps its clock.
        let mut later = Some(base);
        let mut r = ClockSteps::new(&[(5, -1000.0)], &t);
        r.follow(8, &mut later);
        r.follow(9, &mut later);
        assert_eq!(later, Some(base));
    }
}
