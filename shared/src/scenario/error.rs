//! The error that names a field, its value and what is allowed, and how a long value is
//! shown in it.

use std::fmt;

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

pub(super) fn err(
    field: &str,
    value: impl fmt::Display,
    allowed: impl Into<String>,
) -> ScenarioError {
    ScenarioError {
        field: field.into(),
        value: shown(&value.to_string()),
        allowed: allowed.into(),
    }
}

/// A value as an error shows it: a long number in exponent form (`1e308`, not 309
/// digits), anything else longer than 80 characters cut, with its length.
pub fn shown(value: &str) -> String {
    const MOST: usize = 80;
    if value.len() <= MOST {
        return value.to_string();
    }
    if let Ok(v) = value.parse::<f64>() {
        return format!("{v:e}");
    }
    clip(value, MOST)
}

/// `text` cut to its first `most` characters, saying how long it was.
pub(super) fn clip(text: &str, most: usize) -> String {
    let n = text.chars().count();
    if n <= most {
        return text.to_string();
    }
    let cut: String = text.chars().take(most).collect();
    format!("{cut}… ({n} characters)")
}

pub(super) fn positive(field: &str, v: f64) -> Result<(), ScenarioError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(err(field, v, "a finite number > 0"))
    }
}
