//! The settings of async runs (`[asynchronous]`): the rates of the physics, the frames
//! and the robots' loops, their jitter and drift, and the radio's delay and loss.

use super::link::{RadioLoss, LOSS_ALLOWED};
use super::values::{Delay, DELAY_ALLOWED};
use crate::settings::{Allowed, Flag, Syntax};
use serde::{Deserialize, Serialize};

crate::settings::settings! {
    /// Settings of `timing = "async"`. All rates are in run-clock Hz; the run clock runs
    /// `time_scale` times faster than the wall clock.
    #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
    #[serde(deny_unknown_fields, default)]
    pub struct AsyncTiming {
        physics_hz: f64 = 50.0,
            "Physics steps per run-clock second; one step moves a robot step_length (in lockstep with --radio-delay: ticks per second, the delay's unit)"
            => Flag::new("HZ").allowed(Allowed::Range(0.1, 100_000.0)).async_only();
        time_scale: f64 = 1.0, "Run clock / wall clock, > 1 runs faster than real time"
            => Flag::new("X").allowed(Allowed::Range(0.001, 1000.0)).async_only();
        sense_hz: f64 = 50.0, "Frames per robot per run-clock second"
            => Flag::new("HZ").allowed(Allowed::Range(0.1, 100_000.0)).async_only();
        control_hz: f64 = 50.0, "Each robot's control-loop rate"
            => Flag::new("HZ")
                .allowed(Allowed::Range(0.1, 100_000.0))
                .async_only()
                .study("--parameter control-hz");
        // A jitter of ±100 % allows a control period of zero, and a drift of 10^6 ppm a
        // stopped clock.
        jitter: f64 = 0.0, "Control-period jitter as a fraction of the period"
            => Flag::new("FRACTION")
                .allowed(Allowed::Below(0.0, 1.0))
                .async_only()
                .study("--parameter jitter");
        drift_ppm: f64 = 0.0,
            "Largest per-robot clock drift, ppm (each robot draws its own, seeded)"
            => Flag::new("PPM").named("drift").allowed(Allowed::Below(0.0, 1e6)).async_only();
        // Not async-only (see radio_loss).
        radio_delay: Delay = Delay::default(),
            "Delay of radio messages, ms: FIXED[+RANDOM] (or with units: 20ms+5ms, 0.02s), uniform:A,B, normal:MU,SIGMA or lognormal:MEDIAN,SIGMA (lockstep: broadcasts, in whole ticks of 1 / physics_hz; async: frames and broadcasts, docs/timing.md)"
            => Flag::new("DELAY")
                .syntax(Syntax::Millis)
                .allowed(Allowed::Text(DELAY_ALLOWED.into()))
                .study("--parameter delay");
        // Neither is async-only: lockstep draws a loss and a delay per (tick, sender,
        // receiver) link.
        radio_loss: RadioLoss = RadioLoss::default(),
            "Loss of radio messages: a probability P, ge:P_GB,P_BG,LOSS_G,LOSS_B (Gilbert-Elliott bursts) or distance:P0,P1 (lockstep: per link and tick; async: frames and broadcasts, docs/timing.md)"
            => Flag::new("MODEL")
                .allowed(Allowed::Text(LOSS_ALLOWED.into()))
                .study("--parameter loss");
        liveness_ms: f64 = 2000.0,
            "A robot silent this long (run-clock ms, or 2s) is declared dead"
            => Flag::new("MS")
                .syntax(Syntax::Millis)
                .allowed(Allowed::Range(1.0, 3_600_000.0))
                .async_only();
    }
}
