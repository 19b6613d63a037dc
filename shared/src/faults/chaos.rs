//! `--chaos KIND:RATE[:FOR]`: seeded random faults of any kind.
//!
//! Each live robot starts a fault of KIND with probability RATE per tick, lasting FOR
//! ticks (kinds with a span). The draw is a hash of (seed, tick, robot, kind and which
//! spec of that kind), never of arrival order, so every process draws the same.
//! `--chaos-kill-rate R` is `kill:R`, the first kill spec, with the draws it always had.

use super::spec_error::SpecError;
use crate::rng::{unit, Domain};
use crate::settings::{Parsed, Shown, Value};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// What a chaos spec injects.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ChaosKind {
    /// SIGKILL (the fleet's; no span).
    Kill,
    /// SIGSTOP, SIGCONT FOR ticks later (the fleet's).
    Pause,
    /// Its broadcasts lost for FOR ticks (the medium's, lockstep).
    Mute,
    /// It hears nothing for FOR ticks (the medium's, lockstep).
    Deaf,
    /// Its frames repeat its frame of the tick drawn for FOR ticks (the medium's, lockstep).
    SensorFreeze,
}

impl ChaosKind {
    /// Its name in a spec.
    pub fn name(self) -> &'static str {
        match self {
            Self::Kill => "kill",
            Self::Pause => "pause",
            Self::Mute => "mute",
            Self::Deaf => "deaf",
            Self::SensorFreeze => "sensor-freeze",
        }
    }

    /// The draw's salt; a kill's is the one `--chaos-kill-rate` always used.
    fn salt(self) -> u64 {
        match self {
            Self::Kill => 0xC4A05,
            Self::Pause => 0xC4A06,
            Self::Mute => 0xC4A07,
            Self::Deaf => 0xC4A08,
            Self::SensorFreeze => 0xC4A09,
        }
    }
}

/// `KIND:RATE[:FOR]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub struct ChaosSpec {
    /// What.
    pub kind: ChaosKind,
    /// Probability per live robot per tick.
    pub rate: f64,
    /// How many ticks each fault lasts (0 for a kill).
    pub r#for: u64,
}

impl FromStr for ChaosSpec {
    type Err = SpecError;
    fn from_str(s: &str) -> Result<Self, SpecError> {
        let bad = || SpecError::Chaos(s.into());
        let mut parts = s.split(':');
        let kind = match parts.next() {
            Some("kill") => ChaosKind::Kill,
            Some("pause") => ChaosKind::Pause,
            Some("mute") => ChaosKind::Mute,
            Some("deaf") => ChaosKind::Deaf,
            Some("sensor-freeze") => ChaosKind::SensorFreeze,
            _ => return Err(bad()),
        };
        let rate: f64 = parts.next().ok_or_else(bad)?.parse().map_err(|_| bad())?;
        let r#for: u64 = match parts.next() {
            Some(f) => f.parse().map_err(|_| bad())?,
            None => 0,
        };
        let spans = kind != ChaosKind::Kill;
        if parts.next().is_some()
            || !(rate.is_finite() && (0.0..=1.0).contains(&rate))
            || spans != (r#for > 0)
        {
            return Err(bad());
        }
        Ok(Self { kind, rate, r#for })
    }
}

impl fmt::Display for ChaosSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}", self.kind.name(), self.rate)?;
        if self.r#for > 0 {
            write!(f, ":{}", self.r#for)?;
        }
        Ok(())
    }
}

string_serde!(ChaosSpec, |c: &ChaosSpec| c.to_string());
spec_value!(ChaosSpec);

/// A chaos spec as every process draws it: the spec and its draw's salt.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ChaosDraw {
    /// The spec.
    pub spec: ChaosSpec,
    /// Its kind's salt and its place among the specs of its kind.
    pub salt: u64,
}

impl ChaosDraw {
    /// The draws of `specs`, in order; the `i`-th spec of a kind has its own draws.
    pub fn of(specs: &[ChaosSpec]) -> Vec<ChaosDraw> {
        specs
            .iter()
            .enumerate()
            .map(|(i, spec)| {
                let before = specs[..i].iter().filter(|c| c.kind == spec.kind).count() as u64;
                ChaosDraw {
                    spec: spec.clone(),
                    salt: spec.kind.salt() ^ (before << 32),
                }
            })
            .collect()
    }

    /// Whether robot `id` starts a fault of this spec at `tick` in a run of `seed`.
    pub fn hits(&self, seed: u64, tick: u64, id: u32) -> bool {
        self.spec.rate > 0.0
            && unit(seed, Domain::Faults, &[tick, u64::from(id), self.salt]) < self.spec.rate
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn specs_parse_print_back_and_refuse_what_is_not_one() {
        for ok in [
            "kill:0.001",
            "pause:0.01:20",
            "mute:1:3",
            "deaf:0:1",
            "sensor-freeze:0.01:4",
        ] {
            let c: ChaosSpec = ok.parse().unwrap();
            assert_eq!(c.to_string(), ok);
        }
        for bad in [
            "kill",
            "kill:2",
            "kill:nan",
            "kill:0.1:5",
            "pause:0.1",
            "pause:0.1:0",
            "mute:-0.1:2",
            "boil:0.1:2",
            "deaf:0.1:2:3",
            "mute:x:2",
            "sensor-freeze:0.1",
        ] {
            assert!(bad.parse::<ChaosSpec>().is_err(), "{bad}");
        }
    }

    #[test]
    fn the_draws_hit_at_the_rate_within_a_binomial_bound_and_kinds_draw_apart() {
        let specs: Vec<ChaosSpec> = ["mute:0.01:2", "mute:0.01:2", "deaf:0.01:2"]
            .iter()
            .map(|s| s.parse().unwrap())
            .collect();
        let d = ChaosDraw::of(&specs);
        let (n, p) = (200_000u64, 0.01);
        let hits: Vec<u64> = d
            .iter()
            .map(|d| {
                (0..n)
                    .filter(|&k| d.hits(3, k / 100, (k % 100) as u32))
                    .count() as u64
            })
            .collect();
        // Binomial(n, p): mean np = 2,000, sd sqrt(np(1-p)) = 44.5; 5 sd either side.
        let (mean, sd) = (n as f64 * p, (n as f64 * p * (1.0 - p)).sqrt());
        for h in &hits {
            assert!((*h as f64 - mean).abs() < 5.0 * sd, "{hits:?}");
        }
        // Two specs of a kind, and two kinds, do not hit the same robot-ticks.
        let both = (0..n)
            .filter(|&k| d[0].hits(3, k / 100, (k % 100) as u32))
            .filter(|&k| {
                d[1].hits(3, k / 100, (k % 100) as u32) || d[2].hits(3, k / 100, (k % 100) as u32)
            })
            .count();
        // Independent draws overlap about 2,000 × 0.02 = 40 times; the same draws 2,000.
        assert!(both < 100, "{both}: the draws are not independent");
    }
}
