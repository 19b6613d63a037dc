//! The timing parameter a study varies: its name, how its values are written and
//! plotted, and the scenario setting it sets.

use clap::ValueEnum;
use shared::scenario::{Delay, Scenario};

/// The timing parameter a study sweeps.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Parameter {
    /// Control-period jitter, a fraction of the period (or N%).
    Jitter,
    /// Fixed radio delay of frames and broadcasts, ms.
    Delay,
    /// Loss probability of frames and broadcasts (or N%).
    Loss,
    /// The robots' control rate, Hz.
    ControlHz,
}

impl Parameter {
    /// Its name on the command line and in files.
    pub fn name(self) -> &'static str {
        match self {
            Self::Jitter => "jitter",
            Self::Delay => "delay",
            Self::Loss => "loss",
            Self::ControlHz => "control-hz",
        }
    }

    /// Axis label, with the unit plotted.
    pub(crate) fn axis(self) -> &'static str {
        match self {
            Self::Jitter => "control-period jitter (% of the period)",
            Self::Delay => "radio delay of frames and broadcasts (ms)",
            Self::Loss => "radio loss of frames and broadcasts (%)",
            Self::ControlHz => "control rate (Hz)",
        }
    }

    /// The value as plotted (fractions as percentages).
    pub(crate) fn shown(self, v: f64) -> f64 {
        match self {
            Self::Jitter | Self::Loss => v * 100.0,
            _ => v,
        }
    }

    /// Parses one value of `--values`.
    pub fn parse_value(self, text: &str) -> Result<f64, String> {
        let t = text.trim();
        let (num, percent) = match t.strip_suffix('%') {
            Some(n) => (n.trim(), true),
            None => (t, false),
        };
        let v: f64 = if self == Self::Delay && !percent {
            shared::scenario::parse_ms(num).map_err(|e| e.to_string())?
        } else {
            num.parse().map_err(|_| format!("{t:?} is not a number"))?
        };
        if !v.is_finite() {
            return Err(format!("{t:?} is not a finite number"));
        }
        let v = match (self, percent) {
            (Self::Jitter | Self::Loss, true) => v / 100.0,
            (_, true) => return Err(format!("{t:?}: a percentage only for jitter and loss")),
            _ => v,
        };
        Ok(v)
    }

    /// Sets the parameter in `s`.
    pub fn apply(self, s: &mut Scenario, v: f64) {
        let a = &mut s.asynchronous;
        match self {
            Self::Jitter => a.jitter = v,
            Self::Delay => {
                a.radio_delay = Delay {
                    fixed_ms: v,
                    ..a.radio_delay
                }
            }
            Self::Loss => a.radio_loss = shared::scenario::RadioLoss::Bernoulli { p: v },
            Self::ControlHz => a.control_hz = v,
        }
    }

    /// The scenario field it sets (the settings table's row whose study flag names it).
    pub(crate) fn field(self) -> &'static str {
        let flag = format!("--parameter {}", self.name());
        shared::scenario::settings::table()
            .iter()
            .find(|s| s.study == Some(flag.as_str()))
            .map_or("", |s| s.key)
    }
}
