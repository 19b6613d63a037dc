//! The controller a robot runs: a built-in name or a Python class, and the robots of a
//! mixed fleet that run another one than the scenario's.

use serde::{Deserialize, Serialize};
use std::fmt;
use std::path::PathBuf;
use std::str::FromStr;

/// The controller every robot runs.
///
/// In files and on the command line it is a name (`alpha`, `improved`, ...) or
/// `python:PATH.py[:CLASS]`. The Python form is also written, and read, as a table
/// `{ python = "PATH", class = "CLASS", grid = BOOL }`: that is how a resolved scenario
/// carries whether the class moves on the grid (its `GRID` attribute) to the medium.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub enum Algorithm {
    /// The thesis's alpha algorithm on the grid (chapter 3): headings N/S/E/W. Also
    /// accepted as `alpha-grid`.
    Alpha,
    /// The alpha rules with continuous headings (turns of 180° and ±90°).
    AlphaContinuous,
    /// The beta algorithm (§5.1.2).
    Beta,
    /// The thesis's improved algorithm (chapter 5).
    Improved,
    /// A class in a Python file, run by each robot's embedded interpreter.
    Python(PythonController),
}

/// A Python controller: `python:PATH.py[:CLASS]`.
#[derive(Clone, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PythonController {
    /// The file (made absolute when the supervisor checks it).
    #[serde(rename = "python")]
    pub path: PathBuf,
    /// The class; `None`: the one class the file defines with a `step` method.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub class: Option<String>,
    /// Whether robots move on the grid (the class's `GRID` attribute), set by the
    /// supervisor's check. Default false.
    #[serde(default)]
    pub grid: bool,
}

impl fmt::Display for PythonController {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "python:{}", self.path.display())?;
        match &self.class {
            Some(c) => write!(f, ":{c}"),
            None => Ok(()),
        }
    }
}

impl Algorithm {
    /// The built-in names (the Python form is not among them).
    pub const NAMES: &'static str =
        "alpha (= alpha-grid), alpha-continuous, beta, improved, or python:FILE.py[:CLASS]";

    /// The name used on the command line and in files (`python:PATH[:CLASS]` for Python).
    pub fn name(&self) -> String {
        match self {
            Self::Alpha => "alpha".into(),
            Self::AlphaContinuous => "alpha-continuous".into(),
            Self::Beta => "beta".into(),
            Self::Improved => "improved".into(),
            Self::Python(p) => p.to_string(),
        }
    }

    /// Whether robots move on the grid (exact axis-aligned steps).
    pub fn is_grid(&self) -> bool {
        match self {
            Self::Alpha => true,
            Self::Python(p) => p.grid,
            _ => false,
        }
    }

    /// The Python controller, if it is one.
    pub fn python(&self) -> Option<&PythonController> {
        match self {
            Self::Python(p) => Some(p),
            _ => None,
        }
    }
}

impl FromStr for Algorithm {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        if let Some(rest) = s.strip_prefix("python:") {
            // PATH[:CLASS]: the class is what follows the last ':' after the `.py`.
            let (path, class) = match rest.rfind(':') {
                Some(i) if rest[..i].ends_with(".py") => (&rest[..i], Some(&rest[i + 1..])),
                _ => (rest, None),
            };
            if path.is_empty() {
                return Err("python:FILE.py[:CLASS] with a file".into());
            }
            if let Some(c) = class {
                if c.is_empty() || !c.chars().all(|ch| ch.is_alphanumeric() || ch == '_') {
                    return Err(format!("{c:?} is not a Python class name"));
                }
            }
            return Ok(Self::Python(PythonController {
                path: PathBuf::from(path),
                class: class.map(str::to_string),
                grid: false,
            }));
        }
        Ok(match s {
            "alpha" | "alpha-grid" => Self::Alpha,
            "alpha-continuous" => Self::AlphaContinuous,
            "beta" => Self::Beta,
            "improved" => Self::Improved,
            _ => return Err(format!("one of {}", Self::NAMES)),
        })
    }
}

impl fmt::Display for Algorithm {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.name())
    }
}

impl Serialize for Algorithm {
    fn serialize<S: serde::Serializer>(&self, ser: S) -> Result<S::Ok, S::Error> {
        match self {
            Self::Python(p) => p.serialize(ser),
            other => ser.serialize_str(&other.name()),
        }
    }
}

impl<'de> Deserialize<'de> for Algorithm {
    fn deserialize<D: serde::Deserializer<'de>>(de: D) -> Result<Self, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Form {
            Name(String),
            Python(PythonController),
        }
        match Form::deserialize(de)
            .map_err(|_| serde::de::Error::custom(format!("an algorithm: {}", Algorithm::NAMES)))?
        {
            Form::Name(n) => n.parse().map_err(serde::de::Error::custom),
            Form::Python(p) => Ok(Self::Python(p)),
        }
    }
}

/// Robots that run another controller than the scenario's `algorithm` (a mixed fleet):
/// `[[overrides]]` with `robots = [ids]` and `algorithm = "..."`.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Override {
    /// The robots, by id.
    pub robots: Vec<u32>,
    /// Their controller.
    pub algorithm: Algorithm,
}

impl crate::settings::Shown for Algorithm {
    fn show(&self) -> String {
        self.name()
    }
}

impl crate::settings::Value for Algorithm {
    fn parse(text: &str) -> crate::settings::Parsed<Self> {
        super::values::parsed(text)
    }
}

impl crate::settings::Shown for Override {
    fn show(&self) -> String {
        let ids: Vec<String> = self.robots.iter().map(u32::to_string).collect();
        format!("{}: {}", ids.join(","), self.algorithm)
    }
}
