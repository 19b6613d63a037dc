//! The parameter a study varies: any scenario setting by its key in the settings table
//! (`faults.chaos_kill_rate`, `asynchronous.radio_loss`), or one of the timing names of
//! `study timing` (`jitter`, `delay`, `loss`, `control-hz`), each the short name of a
//! setting. How its values are read, applied, labelled and plotted.

use clap::ValueEnum;
use shared::scenario::settings::{setting, Setting, Syntax};
use shared::scenario::{Delay, Scenario};

/// The timing names of `study timing --parameter`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum TimingName {
    /// Control-period jitter, a fraction of the period (or N%).
    Jitter,
    /// Fixed radio delay of frames and broadcasts, ms.
    Delay,
    /// Loss probability of frames and broadcasts (or N%).
    Loss,
    /// The robots' control rate, Hz.
    ControlHz,
}

impl TimingName {
    /// Its name on the command line and in files.
    pub fn name(self) -> &'static str {
        match self {
            Self::Jitter => "jitter",
            Self::Delay => "delay",
            Self::Loss => "loss",
            Self::ControlHz => "control-hz",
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

    fn axis(self) -> &'static str {
        match self {
            Self::Jitter => "control-period jitter (% of the period)",
            Self::Delay => "radio delay of frames and broadcasts (ms)",
            Self::Loss => "radio loss of frames and broadcasts (%)",
            Self::ControlHz => "control rate (Hz)",
        }
    }

    /// Parses one value: a number, fractions also as `N%`, a delay also as `40ms`.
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
        match (self, percent) {
            (Self::Jitter | Self::Loss, true) => Ok(v / 100.0),
            (_, true) => Err(format!("{t:?}: a percentage only for jitter and loss")),
            _ => Ok(v),
        }
    }

    /// Sets the value in `s` (a delay keeps the scenario's random part and shape).
    fn apply(self, s: &mut Scenario, v: f64) {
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
}

/// The swept parameter.
#[derive(Clone, Debug)]
pub struct Parameter {
    /// As asked for and written in `study.csv`: a timing name or a setting's key.
    pub name: String,
    /// The settings table's row it sets.
    pub setting: &'static Setting,
    timing: Option<TimingName>,
}

impl PartialEq for Parameter {
    fn eq(&self, o: &Self) -> bool {
        self.name == o.name
    }
}

/// One value of the parameter: the text applied and the label it goes by.
#[derive(Clone, Debug, PartialEq)]
pub struct Value {
    /// Laid over the setting as its flag's text would be.
    text: String,
    /// In `study.csv`, folder names and plots: the value as the setting shows it.
    pub label: String,
}

impl Parameter {
    /// The parameter called `name`: a timing name, else a setting's TOML key that a flag
    /// can set. The error says why not (for `--parameter NAME: ...`).
    pub fn named(name: &str) -> Result<Self, String> {
        if let Ok(t) = TimingName::from_str(name, false) {
            return Ok(Self::timing(t));
        }
        let s = setting(name).filter(|s| s.key == name).ok_or_else(|| {
            "no such setting (a TOML key of docs/run.md's settings table, or jitter, delay, loss, control-hz)".to_string()
        })?;
        if s.flag.is_none() {
            return Err(format!("setting {name} is set in the file only"));
        }
        if s.syntax == Syntax::Present {
            return Err(format!("setting {name} is a switch with no value to sweep"));
        }
        Ok(Self {
            name: name.into(),
            setting: s,
            timing: None,
        })
    }

    /// The parameter of `study timing --parameter t`.
    pub fn timing(t: TimingName) -> Self {
        Self {
            name: t.name().into(),
            setting: setting(t.field()).expect("a timing name's setting is declared"),
            timing: Some(t),
        }
    }

    /// The setting's key.
    pub fn key(&self) -> &'static str {
        self.setting.key
    }

    /// Reads one value given for the parameter, checking its syntax on `base` (ranges are
    /// the validator's, on the job's scenario).
    pub fn parse_value(&self, base: &Scenario, text: &str) -> Result<Value, String> {
        if let Some(t) = self.timing {
            let v = t.parse_value(text)?;
            return Ok(Value {
                text: v.to_string(),
                label: v.to_string(),
            });
        }
        let text = text.trim().to_string();
        let mut s = base.clone();
        let past = self
            .setting
            .apply(&mut s, std::slice::from_ref(&text))
            .map_err(|e| format!("{text:?}: {e}"))?;
        if let Some(o) = past {
            return Err(format!("{} is out of range: {}", o.value, o.range));
        }
        // A value that replaces the setting goes by the setting's own spelling (`2s` is
        // 2000); one added to a list by what was given.
        let label = match self.setting.syntax {
            Syntax::Plain | Syntax::Millis => self.setting.shown(&s),
            _ => text.clone(),
        };
        Ok(Value { text, label })
    }

    /// Sets `v` in `s`.
    pub fn apply(&self, s: &mut Scenario, v: &Value) {
        match self.timing {
            Some(t) => t.apply(s, v.text.parse().unwrap_or_default()),
            None => {
                // Parsed once already, on the same kind of scenario; a whole number past
                // its type is left for the validator, which names it.
                let _ = self.setting.apply(s, std::slice::from_ref(&v.text));
            }
        }
    }

    /// Axis label, with the unit plotted: a timing name's own, else the setting's key
    /// and doc line (its unit).
    pub(crate) fn axis(&self) -> String {
        match self.timing {
            Some(t) => t.axis().into(),
            None => {
                let doc = self.setting.doc;
                let doc = doc.split_once(". ").map_or(doc, |(a, _)| a);
                let mut a = format!("{} — {}", self.key(), doc);
                if a.chars().count() > 110 {
                    a = a.chars().take(109).collect::<String>() + "…";
                }
                a
            }
        }
    }

    /// A label as plotted on a numeric axis (timing fractions as percentages); `None`
    /// when it is not a number.
    pub(crate) fn number(&self, label: &str) -> Option<f64> {
        let v: f64 = label.trim().parse().ok().filter(|v: &f64| v.is_finite())?;
        Some(match self.timing {
            Some(TimingName::Jitter | TimingName::Loss) => v * 100.0,
            _ => v,
        })
    }

    /// The name as a file-name tag: `faults.chaos_kill_rate` → `faults_chaos_kill_rate`.
    pub(crate) fn file_tag(&self) -> String {
        tag(&self.name).replace(['-', '.'], "_")
    }
}

/// `text` fit for a file name: letters, digits, `.`, `-` and `_` kept, others `_`.
pub(crate) fn tag(text: &str) -> String {
    text.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || matches!(c, '.' | '-' | '_') {
                c
            } else {
                '_'
            }
        })
        .collect()
}
