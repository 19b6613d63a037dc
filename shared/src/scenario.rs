//! The run's configuration: every field has a default, a unit and a validated range.
//!
//! A scenario comes from a TOML file and/or command-line flags (flags win). Unknown keys
//! are rejected, and [`Scenario::validate`] names the field, the value and what is allowed.

use serde::{Deserialize, Serialize};
use std::fmt;
use std::path::PathBuf;
use std::str::FromStr;

/// The controller every robot runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Algorithm {
    /// The thesis's alpha algorithm on the grid (chapter 3): headings N/S/E/W. Also
    /// accepted as `alpha-grid`.
    #[serde(alias = "alpha-grid")]
    Alpha,
    /// The alpha rules with continuous headings (turns of 180° and ±90°).
    AlphaContinuous,
    /// The beta algorithm (§5.1.2).
    Beta,
    /// The thesis's improved algorithm (chapter 5).
    Improved,
}

impl Algorithm {
    /// The name used on the command line and in files.
    pub fn name(self) -> &'static str {
        match self {
            Self::Alpha => "alpha",
            Self::AlphaContinuous => "alpha-continuous",
            Self::Beta => "beta",
            Self::Improved => "improved",
        }
    }

    /// Whether robots move on the grid (exact axis-aligned steps).
    pub fn is_grid(self) -> bool {
        matches!(self, Self::Alpha)
    }
}

impl FromStr for Algorithm {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Ok(match s {
            "alpha" | "alpha-grid" => Self::Alpha,
            "alpha-continuous" => Self::AlphaContinuous,
            "beta" => Self::Beta,
            "improved" => Self::Improved,
            _ => {
                return Err("one of alpha (= alpha-grid), alpha-continuous, beta, improved".into())
            }
        })
    }
}

impl fmt::Display for Algorithm {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// How the processes of a run talk.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Transport {
    /// One OS process per robot and one medium, over iceoryx2 shared memory.
    Iceoryx2,
    /// The same controller and medium code in one process.
    Inproc,
    /// The thesis's macroscopic matrix model (grid alpha only).
    Matrix,
}

impl FromStr for Transport {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Ok(match s {
            "iceoryx2" => Self::Iceoryx2,
            "inproc" => Self::Inproc,
            "matrix" => Self::Matrix,
            _ => return Err("one of iceoryx2, inproc, matrix".into()),
        })
    }
}

impl fmt::Display for Transport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Iceoryx2 => "iceoryx2",
            Self::Inproc => "inproc",
            Self::Matrix => "matrix",
        })
    }
}

/// Range-sensor noise model.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub enum Noise {
    /// Exact ranges.
    None,
    /// The thesis's model (§6.5): true distance plus or minus `percent` %, random sign.
    Thesis {
        /// Percentage, `0..100`.
        percent: f64,
    },
    /// True distance plus a normal error with standard deviation `sigma` (distance units).
    Gaussian {
        /// Standard deviation, ≥ 0.
        sigma: f64,
    },
}

impl Noise {
    /// The largest factor by which a measured range can exceed the truth, used to size
    /// the medium's candidate search. Gaussian tails are cut at 6σ.
    pub fn max_excess(&self) -> (f64, f64) {
        match *self {
            Self::None => (1.0, 0.0),
            Self::Thesis { percent } => (1.0 + percent / 100.0, 0.0),
            Self::Gaussian { sigma } => (1.0, 6.0 * sigma),
        }
    }
}

const NOISE_ALLOWED: &str = "none, thesis:P with 0 <= P < 100, or gaussian:SIGMA with SIGMA >= 0";

impl FromStr for Noise {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || format!("{s:?} is not a noise model; allowed: {NOISE_ALLOWED}");
        if s == "none" {
            return Ok(Self::None);
        }
        let (kind, value) = s.split_once(':').ok_or_else(bad)?;
        let v: f64 = value.parse().map_err(|_| bad())?;
        match kind {
            "thesis" if v.is_finite() && (0.0..100.0).contains(&v) => {
                Ok(Self::Thesis { percent: v })
            }
            "gaussian" if v.is_finite() && v >= 0.0 => Ok(Self::Gaussian { sigma: v }),
            _ => Err(bad()),
        }
    }
}

impl TryFrom<String> for Noise {
    type Error = String;
    fn try_from(s: String) -> Result<Self, String> {
        s.parse()
    }
}

impl From<Noise> for String {
    fn from(n: Noise) -> String {
        n.to_string()
    }
}

impl fmt::Display for Noise {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::None => f.write_str("none"),
            Self::Thesis { percent } => write!(f, "thesis:{percent}"),
            Self::Gaussian { sigma } => write!(f, "gaussian:{sigma}"),
        }
    }
}

/// The control input of thesis §4.2: from `from_tick` on, every robot is steered to
/// `heading_deg` (as the layer order allows).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub struct ControlInput {
    /// Desired compass heading, degrees (East 0, North 90).
    pub heading_deg: f64,
    /// First tick at which the input is active.
    pub from_tick: u64,
}

impl FromStr for ControlInput {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || {
            format!(
                "{s:?} is not HEADING@TICK (HEADING in degrees or N/S/E/W, e.g. 90@100 or N@100)"
            )
        };
        let (h, t) = s.split_once('@').ok_or_else(bad)?;
        let heading_deg = match h {
            "N" | "n" => 90.0,
            "S" | "s" => 270.0,
            "E" | "e" => 0.0,
            "W" | "w" => 180.0,
            _ => h.parse::<f64>().map_err(|_| bad())?,
        };
        if !heading_deg.is_finite() {
            return Err(bad());
        }
        let from_tick = t.parse().map_err(|_| bad())?;
        Ok(Self {
            heading_deg,
            from_tick,
        })
    }
}

impl TryFrom<String> for ControlInput {
    type Error = String;
    fn try_from(s: String) -> Result<Self, String> {
        s.parse()
    }
}

impl From<ControlInput> for String {
    fn from(c: ControlInput) -> String {
        format!("{}@{}", c.heading_deg, c.from_tick)
    }
}

/// Timing mode.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Timing {
    /// Tick by tick, every live robot answers each frame before the world steps.
    Lockstep,
}

/// The seeded initial layout (see the supervisor's placement generator).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Placement {
    /// Which of the scenario's initial layouts (the thesis uses 3 per parameter set).
    /// Default 0.
    pub index: u32,
    /// Each new robot is put within `spread × radius` of an earlier one. Default 0.8.
    pub spread: f64,
    /// Smallest allowed distance between two robots at start, distance units.
    /// Default 0.25 (above the default avoidance radius).
    pub min_separation: f64,
}

impl Default for Placement {
    fn default() -> Self {
        Self {
            index: 0,
            spread: 0.8,
            min_separation: 0.25,
        }
    }
}

/// A whole run's configuration. Distances are in the thesis's unitless distance units.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Scenario {
    /// Number of robots. Default 20; at least 1.
    pub robots: u32,
    /// Number of steps; the run records ticks `0..=steps`. Default 500.
    pub steps: u64,
    /// Run seed. Default 1.
    pub seed: u64,
    /// The controller. Default `improved`.
    pub algorithm: Algorithm,
    /// α: minimum number of neighbours to count as connected. Default 1; `1..robots`.
    pub alpha: u32,
    /// β: shared connections to keep (beta only). Default 1; at least 1.
    pub beta: u32,
    /// Connectivity radius `r`. Default 1.0; > 0.
    pub radius: f64,
    /// Step length `d` per tick. Default 0.1; > 0.
    pub step_length: f64,
    /// Range-sensor noise. Default `none`.
    pub noise: Noise,
    /// Avoidance radius `r_a` (§4.1). Default 0.2; `0 < r_a < r`.
    pub avoid_radius: f64,
    /// Inner radius of the bridge-avoidance annulus (§5.3). Default 0.8; `0 < · < r`.
    pub bridge_inner_radius: f64,
    /// Collision-avoidance layer on. Default true.
    pub collision_avoidance: bool,
    /// Bridge-avoidance layer on (improved only). Default true.
    pub bridge_avoidance: bool,
    /// Control input, off by default.
    pub control: Option<ControlInput>,
    /// Transport. Default `iceoryx2`.
    pub transport: Transport,
    /// Timing mode. Default `lockstep`.
    pub timing: Timing,
    /// Lockstep: how long the medium waits for a robot's action, ms. Default 2000; > 0.
    pub deadline_ms: u64,
    /// Initial layout.
    pub placement: Placement,
    /// Output folder. Default a fresh folder under `runs/`.
    pub out: Option<PathBuf>,
    /// Write `poses.csv`. Default false.
    pub poses: bool,
    /// Faults to inject. Default none.
    pub faults: crate::faults::FaultSchedule,
}

impl Default for Scenario {
    fn default() -> Self {
        Self {
            robots: 20,
            steps: 500,
            seed: 1,
            algorithm: Algorithm::Improved,
            alpha: 1,
            beta: 1,
            radius: 1.0,
            step_length: 0.1,
            noise: Noise::None,
            avoid_radius: 0.2,
            bridge_inner_radius: 0.8,
            collision_avoidance: true,
            bridge_avoidance: true,
            control: None,
            transport: Transport::Iceoryx2,
            timing: Timing::Lockstep,
            deadline_ms: 2000,
            placement: Placement::default(),
            out: None,
            poses: false,
            faults: crate::faults::FaultSchedule::default(),
        }
    }
}

/// The largest fleet a scenario may ask for.
pub const MAX_ROBOTS: u32 = 1_000_000;

/// A scenario value outside what is allowed.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("invalid value for `{field}`: {value} (allowed: {allowed})")]
pub struct ScenarioError {
    /// The field (TOML key; the flag has the same name with dashes).
    pub field: String,
    /// The value given.
    pub value: String,
    /// What is allowed.
    pub allowed: String,
}

fn err(field: &str, value: impl fmt::Display, allowed: impl Into<String>) -> ScenarioError {
    ScenarioError {
        field: field.into(),
        value: value.to_string(),
        allowed: allowed.into(),
    }
}

fn positive(field: &str, v: f64) -> Result<(), ScenarioError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(err(field, v, "a finite number > 0"))
    }
}

impl Scenario {
    /// Parses TOML text, rejecting unknown keys.
    pub fn from_toml(text: &str) -> Result<Self, String> {
        toml::from_str(text).map_err(|e| e.to_string())
    }

    /// Checks every field's range and the relations between fields.
    pub fn validate(&self) -> Result<(), ScenarioError> {
        if self.robots < 1 || self.robots > MAX_ROBOTS {
            return Err(err("robots", self.robots, format!("1..={MAX_ROBOTS}")));
        }
        if self.steps > 100_000_000 {
            return Err(err("steps", self.steps, "0..=100000000"));
        }
        if self.robots > 1 && (self.alpha < 1 || self.alpha > self.robots - 1) {
            return Err(err(
                "alpha",
                self.alpha,
                format!("1..={} (1 to robots - 1)", self.robots - 1),
            ));
        }
        if self.robots == 1 && self.alpha != 1 {
            return Err(err("alpha", self.alpha, "1 for a single robot"));
        }
        if self.beta < 1 || (self.robots > 1 && self.beta > self.robots - 1) {
            return Err(err(
                "beta",
                self.beta,
                format!(
                    "1..={} (1 to robots - 1)",
                    self.robots.saturating_sub(1).max(1)
                ),
            ));
        }
        positive("radius", self.radius)?;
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
            Noise::Thesis { percent }
                if !(percent.is_finite() && (0.0..100.0).contains(&percent)) =>
            {
                return Err(err("noise", self.noise, NOISE_ALLOWED));
            }
            Noise::Gaussian { sigma } if !(sigma.is_finite() && sigma >= 0.0) => {
                return Err(err("noise", self.noise, NOISE_ALLOWED));
            }
            _ => {}
        }
        if let Some(c) = self.control {
            if !c.heading_deg.is_finite() {
                return Err(err(
                    "control",
                    String::from(c),
                    "HEADING@TICK with a finite heading",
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
        if self.deadline_ms == 0 || self.deadline_ms > 3_600_000 {
            return Err(err("deadline_ms", self.deadline_ms, "1..=3600000"));
        }
        if self.transport == Transport::Matrix && self.algorithm != Algorithm::Alpha {
            return Err(err(
                "transport",
                "matrix",
                format!(
                    "only with algorithm alpha (the grid alpha), not {}",
                    self.algorithm
                ),
            ));
        }
        if let Err((field, value, allowed)) = self.faults.check(self.robots, self.steps) {
            return Err(ScenarioError {
                field,
                value,
                allowed,
            });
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
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_round_trip_through_toml() {
        let s = Scenario::default();
        s.validate().unwrap();
        let text = toml::to_string(&s).unwrap();
        assert_eq!(Scenario::from_toml(&text).unwrap(), s);
    }

    #[test]
    fn unknown_keys_and_bad_values_are_named() {
        assert!(Scenario::from_toml("robotz = 3")
            .unwrap_err()
            .contains("robotz"));
        let s = Scenario {
            alpha: 20,
            ..Scenario::default()
        };
        assert_eq!(s.validate().unwrap_err().field, "alpha");
        let s = Scenario {
            avoid_radius: 2.0,
            ..Scenario::default()
        };
        assert_eq!(s.validate().unwrap_err().field, "avoid_radius");
        let s = Scenario {
            radius: f64::NAN,
            ..Scenario::default()
        };
        assert_eq!(s.validate().unwrap_err().field, "radius");
        assert!(Scenario::from_toml("noise = \"thesis:150\"")
            .unwrap_err()
            .contains("noise"));
    }

    #[test]
    fn noise_and_control_parse_from_their_flag_syntax() {
        assert_eq!("none".parse::<Noise>().unwrap(), Noise::None);
        assert_eq!(
            "thesis:25".parse::<Noise>().unwrap(),
            Noise::Thesis { percent: 25.0 }
        );
        assert_eq!(
            "gaussian:0.05".parse::<Noise>().unwrap(),
            Noise::Gaussian { sigma: 0.05 }
        );
        assert!("gaussian:-1".parse::<Noise>().is_err());
        assert!("thesis".parse::<Noise>().is_err());
        assert_eq!(
            "N@100".parse::<ControlInput>().unwrap(),
            ControlInput {
                heading_deg: 90.0,
                from_tick: 100
            }
        );
        assert_eq!(
            "45.5@3".parse::<ControlInput>().unwrap(),
            ControlInput {
                heading_deg: 45.5,
                from_tick: 3
            }
        );
        assert!("45".parse::<ControlInput>().is_err());
    }
}
