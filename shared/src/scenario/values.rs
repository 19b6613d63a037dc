//! Values written as text: the noise model, the control input and a radio delay, each
//! with its syntax, and how a flag reads every type a setting has ([`Value`]).

use crate::settings::{Parsed, Shown, Value};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::path::PathBuf;
use std::str::FromStr;

/// Range-sensor noise model.
///
/// The thesis (§6.5) adds noise "by randomly adding or subtracting 25% distance, from the
/// normal Euclidian distance computed for that time step". Its readings are named models:
/// `thesis:P` (exactly ±P %, a fresh sign per reading), `uniform:P` (an error uniform in
/// [−P, +P] %), and the pair readings `thesis-pair:P` and `uniform-pair:P` (the same, but
/// both robots of a pair measure the same noisy distance in a tick: "the distance" of a
/// pair is perturbed, not each robot's reading of it).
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
    /// True distance times `1 + e`, `e` uniform in `[−percent, +percent] %`.
    Uniform {
        /// Percentage, `0..100`.
        percent: f64,
    },
    /// [`Noise::Thesis`] drawn once per pair and tick: both robots read the same range.
    ThesisPair {
        /// Percentage, `0..100`.
        percent: f64,
    },
    /// [`Noise::Uniform`] drawn once per pair and tick: both robots read the same range.
    UniformPair {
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
            Self::Thesis { percent }
            | Self::Uniform { percent }
            | Self::ThesisPair { percent }
            | Self::UniformPair { percent } => (1.0 + percent / 100.0, 0.0),
            Self::Gaussian { sigma } => (1.0, 6.0 * sigma),
        }
    }

    /// The percentage of a percentage model.
    pub fn percent(&self) -> Option<f64> {
        match *self {
            Self::Thesis { percent }
            | Self::Uniform { percent }
            | Self::ThesisPair { percent }
            | Self::UniformPair { percent } => Some(percent),
            Self::None | Self::Gaussian { .. } => None,
        }
    }
}

/// The noise models a scenario allows.
pub const NOISE_ALLOWED: &str = "none, thesis:P, uniform:P, thesis-pair:P or uniform-pair:P with 0 <= P < 100, or gaussian:SIGMA with SIGMA >= 0";

impl FromStr for Noise {
    type Err = ValueError;
    fn from_str(s: &str) -> Result<Self, ValueError> {
        let bad = || ValueError::Noise(s.into());
        if s == "none" {
            return Ok(Self::None);
        }
        let (kind, value) = s.split_once(':').ok_or_else(bad)?;
        let v: f64 = value.parse().map_err(|_| bad())?;
        let percent = v.is_finite() && (0.0..100.0).contains(&v);
        match kind {
            "thesis" if percent => Ok(Self::Thesis { percent: v }),
            "uniform" if percent => Ok(Self::Uniform { percent: v }),
            "thesis-pair" if percent => Ok(Self::ThesisPair { percent: v }),
            "uniform-pair" if percent => Ok(Self::UniformPair { percent: v }),
            "gaussian" if v.is_finite() && v >= 0.0 => Ok(Self::Gaussian { sigma: v }),
            _ => Err(bad()),
        }
    }
}

impl fmt::Display for Noise {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::None => f.write_str("none"),
            Self::Thesis { percent } => write!(f, "thesis:{percent}"),
            Self::Uniform { percent } => write!(f, "uniform:{percent}"),
            Self::ThesisPair { percent } => write!(f, "thesis-pair:{percent}"),
            Self::UniformPair { percent } => write!(f, "uniform-pair:{percent}"),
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
    type Err = ValueError;
    fn from_str(s: &str) -> Result<Self, ValueError> {
        let bad = || ValueError::Control(s.into());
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

impl From<ControlInput> for String {
    fn from(c: ControlInput) -> String {
        format!("{}@{}", c.heading_deg, c.from_tick)
    }
}

/// A per-message delay, milliseconds: `FIXED[+RANDOM]` (the random part uniform in
/// `[0, RANDOM]`, e.g. `20+10`; `uniform:A,B` is `A+(B−A)`), `normal:MU,SIGMA` (cut at
/// 0) or `lognormal:MEDIAN,SIGMA` (`MEDIAN · e^(SIGMA·z)`, a long right tail).
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub struct Delay {
    /// Fixed part, mean or median, ms.
    pub fixed_ms: f64,
    /// Upper bound of the uniform part, or the normal's standard deviation, ms; or the
    /// log-normal's `SIGMA` (of the logarithm, no unit).
    pub random_ms: f64,
    /// How the random part is drawn.
    pub shape: DelayShape,
}

/// How a [`Delay`]'s random part is drawn.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum DelayShape {
    /// `fixed + random · u`, `u` uniform in `[0, 1)`.
    #[default]
    Uniform,
    /// `max(0, fixed + random · z)`, `z` standard normal.
    Normal,
    /// `fixed · e^(random · z)`: log-normal with median `fixed`.
    LogNormal,
}

/// The delays a scenario allows.
pub const DELAY_ALLOWED: &str = "FIXED[+RANDOM], uniform:A,B (A <= B), normal:MU,SIGMA or lognormal:MEDIAN,SIGMA (SIGMA of the log, 0..=5), milliseconds >= 0 up to 60000";

impl Delay {
    /// The model's text of a shape with two parameters `a`, `b`.
    fn model(text: &str, ms: impl Fn(&str) -> Option<f64>) -> Result<Self, ValueError> {
        let bad = || ValueError::DelayModel(text.into());
        let (kind, args) = text.split_once(':').ok_or_else(bad)?;
        let (a, b) = args.split_once(',').ok_or_else(bad)?;
        let a = ms(a.trim()).ok_or_else(bad)?;
        let d = match kind.trim() {
            "uniform" => {
                let b = ms(b.trim()).ok_or_else(bad)?;
                Self {
                    fixed_ms: a,
                    random_ms: b - a,
                    shape: DelayShape::Uniform,
                }
            }
            "normal" => Self {
                fixed_ms: a,
                random_ms: ms(b.trim()).ok_or_else(bad)?,
                shape: DelayShape::Normal,
            },
            "lognormal" => Self {
                fixed_ms: a,
                random_ms: b.trim().parse().map_err(|_| bad())?,
                shape: DelayShape::LogNormal,
            },
            _ => return Err(bad()),
        };
        if d.fixed_ms.is_finite()
            && d.random_ms.is_finite()
            && d.fixed_ms >= 0.0
            && d.random_ms >= 0.0
        {
            Ok(d)
        } else {
            Err(bad())
        }
    }
}

impl FromStr for Delay {
    type Err = ValueError;
    fn from_str(s: &str) -> Result<Self, ValueError> {
        if s.contains(':') {
            return Self::model(s, |t| t.parse().ok());
        }
        let bad = || ValueError::Delay(s.into());
        let (f, r) = s.split_once('+').unwrap_or((s, "0"));
        let fixed_ms: f64 = f.parse().map_err(|_| bad())?;
        let random_ms: f64 = r.parse().map_err(|_| bad())?;
        if !(fixed_ms.is_finite() && random_ms.is_finite() && fixed_ms >= 0.0 && random_ms >= 0.0) {
            return Err(bad());
        }
        Ok(Self {
            fixed_ms,
            random_ms,
            shape: DelayShape::Uniform,
        })
    }
}

impl From<Delay> for String {
    fn from(d: Delay) -> String {
        match d.shape {
            DelayShape::Uniform => format!("{}+{}", d.fixed_ms, d.random_ms),
            DelayShape::Normal => format!("normal:{},{}", d.fixed_ms, d.random_ms),
            DelayShape::LogNormal => format!("lognormal:{},{}", d.fixed_ms, d.random_ms),
        }
    }
}

/// A set of robot ids as ranges, `0-9,20,30-39` (each range inclusive).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub struct RobotSet(pub Vec<std::ops::RangeInclusive<u32>>);

impl RobotSet {
    /// Whether it holds robot `id`.
    pub fn contains(&self, id: u32) -> bool {
        self.0.iter().any(|r| r.contains(&id))
    }

    /// The highest id it names.
    pub fn max(&self) -> Option<u32> {
        self.0.iter().map(|r| *r.end()).max()
    }
}

impl FromStr for RobotSet {
    type Err = ValueError;
    fn from_str(s: &str) -> Result<Self, ValueError> {
        let bad = || ValueError::Robots(s.into());
        let mut out = Vec::new();
        for part in s.split(',') {
            let part = part.trim();
            let (a, b) = part.split_once('-').unwrap_or((part, part));
            let a: u32 = a.trim().parse().map_err(|_| bad())?;
            let b: u32 = b.trim().parse().map_err(|_| bad())?;
            if a > b {
                return Err(bad());
            }
            out.push(a..=b);
        }
        Ok(Self(out))
    }
}

impl From<RobotSet> for String {
    fn from(r: RobotSet) -> String {
        r.0.iter()
            .map(|r| {
                if r.start() == r.end() {
                    r.start().to_string()
                } else {
                    format!("{}-{}", r.start(), r.end())
                }
            })
            .collect::<Vec<_>>()
            .join(",")
    }
}

/// `TryFrom<String>` through `FromStr`, for the types serde reads as strings.
macro_rules! from_string {
    ($($t:ty),*) => {$(
        impl TryFrom<String> for $t {
            type Error = ValueError;
            fn try_from(s: String) -> Result<Self, ValueError> {
                s.parse()
            }
        }
    )*};
}
from_string!(Noise, ControlInput, Delay, RobotSet);

impl From<Noise> for String {
    fn from(n: Noise) -> String {
        n.to_string()
    }
}

/// Why a value's text is refused: the text, and what it should have been.
#[derive(Debug, thiserror::Error)]
pub enum ValueError {
    /// Not a [`Noise`].
    #[error("{0:?} is not a noise model; allowed: {NOISE_ALLOWED}")]
    Noise(String),
    /// Not a [`ControlInput`].
    #[error("{0:?} is not HEADING@TICK (HEADING in degrees or N/S/E/W, e.g. 90@100 or N@100)")]
    Control(String),
    /// A [`Delay`] model (`KIND:A,B`) that is not one.
    #[error("{0:?} is not a delay; allowed: {DELAY_ALLOWED}")]
    DelayModel(String),
    /// A [`Delay`] that is not `FIXED[+RANDOM]`.
    #[error(
        "{0:?} is not FIXED[+RANDOM] milliseconds (e.g. 20 or 20+10); allowed: {DELAY_ALLOWED}"
    )]
    Delay(String),
    /// Not a [`RobotSet`].
    #[error("{0:?} is not robot ids and ranges (e.g. 0-9,20)")]
    Robots(String),
    /// Not a time as [`parse_ms`] reads one.
    #[error("{0:?} is not a time: milliseconds (20), or a number with ms or s (20ms, 1.5s)")]
    Time(String),
}

/// A time in milliseconds: a number (milliseconds), or a number with `ms` or `s`.
pub fn parse_ms(s: &str) -> Result<f64, ValueError> {
    let t = s.trim();
    let (num, scale) = if let Some(n) = t.strip_suffix("ms") {
        (n, 1.0)
    } else if let Some(n) = t.strip_suffix('s') {
        (n, 1000.0)
    } else {
        (t, 1.0)
    };
    num.trim()
        .parse::<f64>()
        .map(|v| v * scale)
        .map_err(|_| ValueError::Time(s.into()))
}

/// A value of a type with a `FromStr` that says what it allows.
pub(crate) fn parsed<T: FromStr<Err: fmt::Display>>(text: &str) -> Parsed<T> {
    text.parse::<T>()
        .map(|v| (v, None))
        .map_err(|e| e.to_string())
}

/// A whole number of type `T`: any whole number is read, and one past the type is its
/// maximum, with what was given (the validator then names the field's range).
fn whole<T: TryFrom<i128> + fmt::Display>(v: i128, max: T) -> (T, Option<(i128, String)>) {
    match T::try_from(v) {
        Ok(t) => (t, None),
        Err(_) => {
            let range = format!("0..={max}");
            (max, Some((v, range)))
        }
    }
}

macro_rules! unsigned {
    ($($t:ty),*) => {$(
        impl Shown for $t {
            fn show(&self) -> String {
                self.to_string()
            }
            fn number(&self) -> Option<f64> {
                Some(*self as f64)
            }
        }
        impl Value for $t {
            fn parse(text: &str) -> Parsed<Self> {
                let v = text
                    .trim()
                    .parse::<i128>()
                    .map_err(|_| format!("{text:?} is not a whole number"))?;
                Ok(whole(v, <$t>::MAX))
            }
            fn parse_millis(text: &str) -> Parsed<Self> {
                let ms = parse_ms(text).map_err(|e| e.to_string())?;
                if !(ms.is_finite() && ms.fract() == 0.0 && ms.abs() < 1e30) {
                    return Err(format!("{text:?} is not a whole number of milliseconds"));
                }
                Ok(whole(ms as i128, <$t>::MAX))
            }
            const NUMBER: bool = true;
        }
    )*};
}
unsigned!(u32, u64);

impl Shown for f64 {
    fn show(&self) -> String {
        self.to_string()
    }
    fn number(&self) -> Option<f64> {
        Some(*self)
    }
}

impl Value for f64 {
    fn parse(text: &str) -> Parsed<Self> {
        text.parse()
            .map(|v| (v, None))
            .map_err(|e: std::num::ParseFloatError| e.to_string())
    }
    fn parse_millis(text: &str) -> Parsed<Self> {
        parse_ms(text).map(|v| (v, None)).map_err(|e| e.to_string())
    }
    const NUMBER: bool = true;
}

/// A switch: `on` or `off` on the command line.
impl Shown for bool {
    fn show(&self) -> String {
        if *self { "on" } else { "off" }.into()
    }
    fn names() -> Option<&'static [&'static str]> {
        Some(&["on", "off"])
    }
}

impl Value for bool {
    fn parse(text: &str) -> Parsed<Self> {
        match text {
            "on" => Ok((true, None)),
            "off" => Ok((false, None)),
            _ => Err("one of on, off".into()),
        }
    }
}

impl Shown for PathBuf {
    fn show(&self) -> String {
        self.display().to_string()
    }
}

impl Value for PathBuf {
    fn parse(text: &str) -> Parsed<Self> {
        Ok((PathBuf::from(text), None))
    }
}

impl<T: Shown> Shown for Option<T> {
    fn show(&self) -> String {
        self.as_ref().map_or_else(|| "none".into(), Shown::show)
    }
    fn number(&self) -> Option<f64> {
        self.as_ref().and_then(Shown::number)
    }
}

impl<T: Value> Value for Option<T> {
    fn parse(text: &str) -> Parsed<Self> {
        T::parse(text).map(|(v, bad)| (Some(v), bad))
    }
    fn parse_millis(text: &str) -> Parsed<Self> {
        T::parse_millis(text).map(|(v, bad)| (Some(v), bad))
    }
    const NUMBER: bool = T::NUMBER;
}

impl<T: Shown> Shown for Vec<T> {
    fn show(&self) -> String {
        if self.is_empty() {
            return "none".into();
        }
        self.iter().map(Shown::show).collect::<Vec<_>>().join(" ")
    }
}

impl<T: Value> Value for Vec<T> {
    fn parse(text: &str) -> Parsed<Self> {
        T::parse(text).map(|(v, bad)| (vec![v], bad))
    }
    fn append(&mut self, more: Self) {
        self.extend(more);
    }
}

/// `Shown` and `Value` through `Display`-like text and `FromStr`.
macro_rules! text_value {
    ($($t:ty => $show:expr),* $(,)?) => {$(
        impl Shown for $t {
            fn show(&self) -> String {
                #[allow(clippy::redundant_closure_call)]
                ($show)(self)
            }
        }
        impl Value for $t {
            fn parse(text: &str) -> Parsed<Self> {
                parsed(text)
            }
        }
    )*};
}
text_value!(
    Noise => |n: &Noise| n.to_string(),
    ControlInput => |c: &ControlInput| String::from(*c),
    RobotSet => |r: &RobotSet| String::from(r.clone()),
);

impl Shown for Delay {
    fn show(&self) -> String {
        if self.random_ms == 0.0 && self.shape == DelayShape::Uniform {
            self.fixed_ms.to_string()
        } else {
            String::from(*self)
        }
    }
}

impl Value for Delay {
    fn parse(text: &str) -> Parsed<Self> {
        parsed(text)
    }
    /// `FIXED[+RANDOM]`, each part a time as [`parse_ms`] reads it.
    fn parse_millis(text: &str) -> Parsed<Self> {
        let delay = if text.contains(':') {
            Delay::model(text, |t| parse_ms(t).ok())
        } else {
            let (f, r) = text.split_once('+').unwrap_or((text, "0"));
            parse_ms(f).and_then(|fixed_ms| {
                Ok(Delay {
                    fixed_ms,
                    random_ms: parse_ms(r)?,
                    shape: DelayShape::Uniform,
                })
            })
        };
        delay.map(|d| (d, None)).map_err(|e| e.to_string())
    }
}
