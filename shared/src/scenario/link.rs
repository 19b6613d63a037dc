//! The radio's loss model (`--radio-loss`), a value with its syntax: a probability, a
//! Gilbert–Elliott chain or a loss growing with distance. The draws are the medium's
//! (`radio_medium::link`); here is only what a scenario says.

use crate::settings::{Parsed, Shown, Value};
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use std::fmt;
use std::str::FromStr;

/// How a radio message is lost.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RadioLoss {
    /// Each message lost with probability `p`, independently (`0.1`).
    Bernoulli {
        /// Loss probability, `0..=1`.
        p: f64,
    },
    /// Gilbert–Elliott (`ge:P_GB,P_BG,LOSS_G,LOSS_B`): each directed link is a two-state
    /// chain, Good or Bad, stepped once per tick; a message is lost with `loss_g` in Good
    /// and `loss_b` in Bad. A Bad spell lasts `1 / p_bg` ticks on average.
    GilbertElliott {
        /// Good → Bad per tick.
        p_gb: f64,
        /// Bad → Good per tick.
        p_bg: f64,
        /// Loss probability in Good.
        loss_g: f64,
        /// Loss probability in Bad.
        loss_b: f64,
    },
    /// Loss linear in the true distance `d` of the link (`distance:P0,P1`):
    /// `p0 + (p1 − p0) · d / r`.
    Distance {
        /// Loss at distance 0.
        p0: f64,
        /// Loss at the connectivity radius.
        p1: f64,
    },
}

impl Default for RadioLoss {
    fn default() -> Self {
        Self::Bernoulli { p: 0.0 }
    }
}

/// Each chain probability is at least this, and their sum at most 2 minus it: then a
/// tick's draw fixes the chain's state with probability at least this, whatever it was,
/// which bounds how far back the medium looks to know a link's state.
pub const GE_MIN_STEP: f64 = 0.001;

/// The loss models a scenario allows.
pub const LOSS_ALLOWED: &str = "P (0..=1), ge:P_GB,P_BG,LOSS_G,LOSS_B (P_GB, P_BG in 0.001..=1 with P_GB + P_BG <= 1.999; LOSS_G, LOSS_B in 0..=1) or distance:P0,P1 (each 0..=1)";

impl RadioLoss {
    /// Whether no message is ever lost: the medium then draws nothing.
    pub fn is_none(&self) -> bool {
        match *self {
            Self::Bernoulli { p } => p == 0.0,
            Self::GilbertElliott { loss_g, loss_b, .. } => loss_g == 0.0 && loss_b == 0.0,
            Self::Distance { p0, p1 } => p0 == 0.0 && p1 == 0.0,
        }
    }

    /// Whether every parameter is in its range.
    pub fn is_valid(&self) -> bool {
        let p = |v: f64| v.is_finite() && (0.0..=1.0).contains(&v);
        match *self {
            Self::Bernoulli { p: v } => p(v),
            Self::GilbertElliott {
                p_gb,
                p_bg,
                loss_g,
                loss_b,
            } => {
                p(p_gb)
                    && p(p_bg)
                    && p(loss_g)
                    && p(loss_b)
                    && p_gb >= GE_MIN_STEP
                    && p_bg >= GE_MIN_STEP
                    && p_gb + p_bg <= 2.0 - GE_MIN_STEP
            }
            Self::Distance { p0, p1 } => p(p0) && p(p1),
        }
    }

    /// The long-run loss rate of a Gilbert–Elliott chain or a probability; `None` for a
    /// distance model (it depends on the distances).
    pub fn mean(&self) -> Option<f64> {
        match *self {
            Self::Bernoulli { p } => Some(p),
            Self::GilbertElliott {
                p_gb,
                p_bg,
                loss_g,
                loss_b,
            } => {
                let bad = p_gb / (p_gb + p_bg);
                Some((1.0 - bad) * loss_g + bad * loss_b)
            }
            Self::Distance { .. } => None,
        }
    }
}

impl FromStr for RadioLoss {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || format!("{s:?} is not a loss model; allowed: {LOSS_ALLOWED}");
        let t = s.trim();
        if let Ok(p) = t.parse::<f64>() {
            // A probability's range is the validator's, which names the field.
            return Ok(Self::Bernoulli { p });
        }
        let (kind, args) = t.split_once(':').ok_or_else(bad)?;
        let v = args
            .split(',')
            .map(|a| a.trim().parse::<f64>())
            .collect::<Result<Vec<_>, _>>()
            .map_err(|_| bad())?;
        let loss = match (kind.trim(), v.as_slice()) {
            ("ge", &[p_gb, p_bg, loss_g, loss_b]) => Self::GilbertElliott {
                p_gb,
                p_bg,
                loss_g,
                loss_b,
            },
            ("distance", &[p0, p1]) => Self::Distance { p0, p1 },
            _ => return Err(bad()),
        };
        if loss.is_valid() {
            Ok(loss)
        } else {
            Err(bad())
        }
    }
}

impl fmt::Display for RadioLoss {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Bernoulli { p } => write!(f, "{p}"),
            Self::GilbertElliott {
                p_gb,
                p_bg,
                loss_g,
                loss_b,
            } => write!(f, "ge:{p_gb},{p_bg},{loss_g},{loss_b}"),
            Self::Distance { p0, p1 } => write!(f, "distance:{p0},{p1}"),
        }
    }
}

// A probability stays a TOML number (`radio_loss = 0.1`, as files have it); a model is a
// string.
impl Serialize for RadioLoss {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match *self {
            Self::Bernoulli { p } => s.serialize_f64(p),
            _ => s.serialize_str(&self.to_string()),
        }
    }
}

impl<'de> Deserialize<'de> for RadioLoss {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl serde::de::Visitor<'_> for V {
            type Value = RadioLoss;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                write!(f, "a loss model: {LOSS_ALLOWED}")
            }
            fn visit_f64<E>(self, p: f64) -> Result<RadioLoss, E> {
                Ok(RadioLoss::Bernoulli { p })
            }
            fn visit_i64<E>(self, p: i64) -> Result<RadioLoss, E> {
                Ok(RadioLoss::Bernoulli { p: p as f64 })
            }
            fn visit_u64<E>(self, p: u64) -> Result<RadioLoss, E> {
                Ok(RadioLoss::Bernoulli { p: p as f64 })
            }
            fn visit_str<E: serde::de::Error>(self, s: &str) -> Result<RadioLoss, E> {
                s.parse().map_err(E::custom)
            }
        }
        d.deserialize_any(V)
    }
}

impl Shown for RadioLoss {
    fn show(&self) -> String {
        self.to_string()
    }
    fn number(&self) -> Option<f64> {
        match *self {
            Self::Bernoulli { p } => Some(p),
            _ => None,
        }
    }
}

impl Value for RadioLoss {
    fn parse(text: &str) -> Parsed<Self> {
        text.parse().map(|v| (v, None))
    }
    const NUMBER: bool = true;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_model_reads_back_what_it_shows() {
        for text in ["0", "0.25", "ge:0.05,0.3,0,0.9", "distance:0,0.8"] {
            let l: RadioLoss = text.parse().unwrap();
            assert_eq!(l.to_string(), text);
        }
        assert_eq!(
            "ge:0.01, 0.2, 0.0, 1".parse::<RadioLoss>(),
            Ok(RadioLoss::GilbertElliott {
                p_gb: 0.01,
                p_bg: 0.2,
                loss_g: 0.0,
                loss_b: 1.0
            })
        );
    }

    #[test]
    fn out_of_range_or_misshapen_models_are_refused_with_what_is_allowed() {
        for text in [
            "ge:0.1,0.2,0.3",
            "ge:0,0.2,0,1",
            "ge:1,1,0,1",
            "ge:0.1,0.2,0,1.5",
            "distance:0,2",
            "distance:nan,0",
            "bursty:0.1",
            "",
            "ge:",
        ] {
            let e = text.parse::<RadioLoss>().unwrap_err();
            assert!(e.contains("ge:P_GB,P_BG,LOSS_G,LOSS_B"), "{text}: {e}");
        }
        // A bare probability is read; its range is the validator's.
        assert!(!"1.5".parse::<RadioLoss>().unwrap().is_valid());
    }

    #[test]
    fn the_long_run_loss_of_a_chain_weighs_each_state_by_its_share() {
        let l: RadioLoss = "ge:0.1,0.3,0.0,0.8".parse().unwrap();
        // Bad a quarter of the time.
        assert!((l.mean().unwrap() - 0.2).abs() < 1e-12);
        assert!("ge:0.1,0.3,0,0".parse::<RadioLoss>().unwrap().is_none());
    }
}
