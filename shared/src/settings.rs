//! One declaration per setting.
//!
//! [`settings!`] declares a configuration struct: each field with its type, its default,
//! its doc line and how it is set — by a flag ([`Flag`]), in the file only ([`File`]), or
//! as a table of its own ([`Group`]). From that one declaration come the struct (serde
//! reads and writes it as TOML), its `Default`, and its [`Setting`] rows ([`Grouped`]),
//! one per field, a nested table's where it stands. The rows of the scenario are
//! [`crate::scenario::settings::table`], from which `supervisor run` builds its flags and
//! their help, lays them over a scenario, refuses async-only flags in lockstep, names the
//! flag in a validation message, the validator checks the plain ranges ([`Allowed`]),
//! sweeps and studies name the flag that varies a field, and [`markdown`] writes the
//! defaults table of `docs/run.md` (a test compares the two).
//!
//! Nothing here knows the struct that holds the settings: a row reads and writes its
//! field through accessors `fn(&S) -> &T`, so the modules that declare settings
//! (the scenario's, the faults') need not name the scenario.

use std::borrow::Cow;
use std::fmt::Write as _;

/// How a flag's text lays over its field.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Syntax {
    /// One value in the type's own syntax (`on|off` for a switch); it replaces the file's.
    Plain,
    /// One time: milliseconds, or a number with `ms` or `s` (`2s`, `20ms+5ms`).
    Millis,
    /// A bare flag, which sets it.
    Present,
    /// Repeatable: each value is added to the file's.
    Append,
    /// Repeatable: the values given replace the file's.
    Replace,
}

/// What values a setting allows.
#[derive(Clone, Debug, PartialEq)]
pub enum Allowed {
    /// Whatever its type and syntax can say.
    Any,
    /// `lo..=hi`, checked by the validator from this row.
    Range(f64, f64),
    /// `lo..hi`, `hi` excluded, checked from this row.
    Below(f64, f64),
    /// Checked by the validator (with other fields); the text says what.
    Text(Cow<'static, str>),
}

impl Allowed {
    /// How a message and the docs say it.
    pub fn text(&self) -> String {
        match self {
            Self::Any => String::new(),
            Self::Range(lo, hi) => format!("{lo}..={hi}"),
            Self::Below(lo, hi) => format!("{lo}..{hi} ({hi} excluded)"),
            Self::Text(t) => t.to_string(),
        }
    }

    /// Whether `v` is allowed by a range (everything is, by the others).
    pub fn admits(&self, v: f64) -> bool {
        match *self {
            Self::Range(lo, hi) => v.is_finite() && v >= lo && v <= hi,
            Self::Below(lo, hi) => v.is_finite() && v >= lo && v < hi,
            Self::Any | Self::Text(_) => true,
        }
    }
}

/// A setting with a flag of `supervisor run` (and a key in the file).
#[derive(Clone, Debug)]
pub struct Flag {
    /// The flag's name without dashes, when it is not the field's name with dashes.
    pub name: Option<&'static str>,
    /// The value's name in `--help`.
    pub value: &'static str,
    /// How its text lays over the field.
    pub syntax: Syntax,
    /// What it allows.
    pub allowed: Allowed,
    /// Only meaningful with `timing = "async"` (a lockstep run refuses the flag).
    pub async_only: bool,
    /// The `supervisor sweep` flag that sets it, if one does.
    pub sweep: Option<&'static str>,
    /// The `supervisor study` flag that sets it, if one does.
    pub study: Option<&'static str>,
    /// What the default means when it is no value (`never`, `a fresh folder`).
    pub unset: Option<&'static str>,
}

impl Flag {
    /// A flag `--<field>` taking one `value`.
    pub fn new(value: &'static str) -> Self {
        Self {
            name: None,
            value,
            syntax: Syntax::Plain,
            allowed: Allowed::Any,
            async_only: false,
            sweep: None,
            study: None,
            unset: None,
        }
    }
    /// A bare flag.
    pub fn present() -> Self {
        Self {
            syntax: Syntax::Present,
            ..Self::new("")
        }
    }
    /// Named `--name` instead.
    pub fn named(self, name: &'static str) -> Self {
        Self {
            name: Some(name),
            ..self
        }
    }
    /// Laid over its field by `syntax`.
    pub fn syntax(self, syntax: Syntax) -> Self {
        Self { syntax, ..self }
    }
    /// Allowing `allowed`.
    pub fn allowed(self, allowed: Allowed) -> Self {
        Self { allowed, ..self }
    }
    /// Only with async timing.
    pub fn async_only(self) -> Self {
        Self {
            async_only: true,
            ..self
        }
    }
    /// Set in a sweep by `flag`.
    pub fn sweep(self, flag: &'static str) -> Self {
        Self {
            sweep: Some(flag),
            ..self
        }
    }
    /// Set in a study by `flag`.
    pub fn study(self, flag: &'static str) -> Self {
        Self {
            study: Some(flag),
            ..self
        }
    }
    /// An empty default means `text`.
    pub fn unset(self, text: &'static str) -> Self {
        Self {
            unset: Some(text),
            ..self
        }
    }
}

/// A setting of the file only (no flag).
#[derive(Clone, Debug)]
pub struct File {
    /// What it allows.
    pub allowed: Allowed,
    /// What the default means when it is no value.
    pub unset: Option<&'static str>,
}

impl File {
    /// Allowing `allowed`.
    pub fn new(allowed: Allowed) -> Self {
        Self {
            allowed,
            unset: None,
        }
    }
    /// An empty default means `text`.
    pub fn unset(self, text: &'static str) -> Self {
        Self {
            unset: Some(text),
            ..self
        }
    }
}

/// A field that is a table of settings of its own (`[asynchronous]`, `[placement]`).
#[derive(Clone, Copy, Debug)]
pub struct Group;

/// A whole-number flag's value that its field's type cannot hold (a negative count): the
/// field is set to the type's maximum, and this says what was given.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct OutOfType {
    /// The field (its TOML key).
    pub field: &'static str,
    /// The value given.
    pub value: i128,
    /// The type's range, `0..=MAX`.
    pub range: String,
}

/// A flag's text read as a value, or why it cannot be.
pub type Parsed<T> = Result<(T, Option<(i128, String)>), String>;

/// How a setting's value is shown (in `--help`, messages and the docs).
pub trait Shown {
    /// The value as a flag or the docs write it.
    fn show(&self) -> String;
    /// The value as a number, for a range check.
    fn number(&self) -> Option<f64> {
        None
    }
    /// Every value, for a type of a few names.
    fn names() -> Option<&'static [&'static str]> {
        None
    }
}

/// A type a flag can set.
pub trait Value: Shown + Sized {
    /// Reads a flag's text; a whole number past the type comes back as the type's maximum
    /// and the number given with the type's range.
    fn parse(text: &str) -> Parsed<Self>;
    /// Reads a time in milliseconds (`20`, `20ms`, `1.5s`), for types that are one.
    fn parse_millis(text: &str) -> Parsed<Self> {
        let _ = text;
        Err("not a time".into())
    }
    /// Lays a repeated flag's next value over the field: replaces it, or adds to a list.
    fn append(&mut self, more: Self) {
        *self = more;
    }
    /// A number: the flag takes `-1` as its value, so the validator can name the range.
    const NUMBER: bool = false;
}

/// One row of the settings table of a struct `S` that holds the settings.
pub struct Setting<S> {
    /// The TOML key (`robots`, `asynchronous.jitter`); validation messages name it.
    pub key: &'static str,
    /// What it is, one line.
    pub doc: &'static str,
    /// The flag (`--robots`), if it has one.
    pub flag: Option<String>,
    /// The flag's value name in `--help`.
    pub value: &'static str,
    /// How the flag's text lays over the field.
    pub syntax: Syntax,
    /// What it allows.
    pub allowed: Allowed,
    /// Only meaningful with async timing.
    pub async_only: bool,
    /// The sweep flag that sets it.
    pub sweep: Option<&'static str>,
    /// The study flag that sets it.
    pub study: Option<&'static str>,
    /// Its flag takes a leading minus as part of its value.
    pub number: bool,
    /// The names it takes, for a type of a few.
    pub names: Option<&'static [&'static str]>,
    /// The default, as shown.
    pub default: String,
    /// What an empty default means (`never`), if it is said.
    pub unset: Option<&'static str>,
    field: Box<dyn Access<S>>,
}

impl<S> std::fmt::Debug for Setting<S> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Setting")
            .field("key", &self.key)
            .field("flag", &self.flag)
            .finish_non_exhaustive()
    }
}

impl<S> Setting<S> {
    /// The flag's help line: the doc, `Async: ` first for an async-only one, and the
    /// default once.
    pub fn help(&self) -> String {
        let mut h = if self.async_only {
            format!("Async: {}", lower_first(self.doc))
        } else {
            self.doc.to_string()
        };
        if self.syntax != Syntax::Present {
            let _ = write!(h, " [default: {}]", self.default);
        }
        h
    }

    /// Checks a flag's text (the syntax; ranges are the validator's).
    pub fn check(&self, text: &str) -> Result<(), String> {
        self.field.check(text)
    }

    /// Lays the texts given for its flag over `s`. A whole number its field's type cannot
    /// hold sets the type's maximum and comes back, for the validator's range.
    pub fn apply(&self, s: &mut S, texts: &[String]) -> Result<Option<OutOfType>, String> {
        Ok(self.field.apply(s, texts)?.map(|(value, range)| OutOfType {
            field: self.key,
            value,
            range,
        }))
    }

    /// Its value in `s`, as shown.
    pub fn shown(&self, s: &S) -> String {
        self.field.shown(s)
    }

    /// Its value in `s` as a number, if it is one.
    pub fn number_in(&self, s: &S) -> Option<f64> {
        self.field.number(s)
    }

    /// What it allows, as the docs say it.
    pub fn allowed_text(&self) -> String {
        match (&self.allowed, self.names) {
            (Allowed::Any, Some(names)) => names.join(", "),
            (a, _) => a.text(),
        }
    }
}

/// How a field of a struct `S` is declared: its rows of `S`'s table.
pub trait Declared<T, S> {
    /// Pushes the rows of field `key` (reached by `get`/`get_mut`) with doc line `doc`.
    fn declare(
        self,
        key: &'static str,
        doc: &'static str,
        get: fn(&S) -> &T,
        get_mut: fn(&mut S) -> &mut T,
        rows: &mut Vec<Setting<S>>,
    );
}

/// A struct of settings (declared by [`settings!`]): its rows, one per setting.
pub trait Grouped: Sized {
    /// The rows of its fields, a nested struct's keys as `field.key`.
    fn rows() -> Vec<Setting<Self>>;
}

/// A nested struct's rows, each reached through the field that holds it and keyed
/// `key.<its key>`.
impl<T: Grouped + 'static, S: 'static> Declared<T, S> for Group {
    fn declare(
        self,
        key: &'static str,
        _: &'static str,
        get: fn(&S) -> &T,
        get_mut: fn(&mut S) -> &mut T,
        rows: &mut Vec<Setting<S>>,
    ) {
        rows.extend(T::rows().into_iter().map(|r| r.within(key, get, get_mut)));
    }
}

impl<T: 'static> Setting<T> {
    /// This row of a struct `T` as a row of the struct `S` that holds it in field `group`.
    fn within<S: 'static>(
        self,
        group: &'static str,
        get: fn(&S) -> &T,
        get_mut: fn(&mut S) -> &mut T,
    ) -> Setting<S> {
        Setting {
            key: nested_key(group, self.key),
            doc: self.doc,
            flag: self.flag,
            value: self.value,
            syntax: self.syntax,
            allowed: self.allowed,
            async_only: self.async_only,
            sweep: self.sweep,
            study: self.study,
            number: self.number,
            names: self.names,
            default: self.default,
            unset: self.unset,
            field: Box::new(Within {
                get,
                get_mut,
                field: self.field,
            }),
        }
    }
}

fn shown<T: Shown>(v: &T, unset: Option<&'static str>) -> String {
    let s = v.show();
    match unset {
        Some(text) if s == "none" => text.to_string(),
        _ => s,
    }
}

impl<T: Shown + 'static, S: Default + 'static> Declared<T, S> for File {
    fn declare(
        self,
        key: &'static str,
        doc: &'static str,
        get: fn(&S) -> &T,
        _: fn(&mut S) -> &mut T,
        rows: &mut Vec<Setting<S>>,
    ) {
        let unset = self.unset;
        rows.push(Setting {
            key,
            doc,
            flag: None,
            value: "",
            syntax: Syntax::Plain,
            allowed: self.allowed,
            async_only: false,
            sweep: None,
            study: None,
            number: false,
            names: T::names(),
            default: shown(get(&S::default()), unset),
            unset,
            field: Box::new(FileField { get, unset }),
        });
    }
}

impl<T: Value + 'static, S: Default + 'static> Declared<T, S> for Flag {
    fn declare(
        self,
        key: &'static str,
        doc: &'static str,
        get: fn(&S) -> &T,
        get_mut: fn(&mut S) -> &mut T,
        rows: &mut Vec<Setting<S>>,
    ) {
        let name = self.name.unwrap_or(key).replace('_', "-");
        let syntax = self.syntax;
        let unset = self.unset;
        rows.push(Setting {
            key,
            doc,
            flag: Some(format!("--{name}")),
            value: self.value,
            syntax,
            allowed: self.allowed,
            async_only: self.async_only,
            sweep: self.sweep,
            study: self.study,
            number: T::NUMBER,
            names: if syntax == Syntax::Present {
                None
            } else {
                T::names()
            },
            default: shown(get(&S::default()), unset),
            unset,
            field: Box::new(Field {
                get,
                get_mut,
                syntax,
                unset,
            }),
        });
    }
}

/// What the table of a struct `S` knows of one field, its type erased.
trait Access<S>: Send + Sync {
    fn check(&self, text: &str) -> Result<(), String>;
    fn apply(&self, s: &mut S, texts: &[String]) -> Result<Option<(i128, String)>, String>;
    fn number(&self, s: &S) -> Option<f64>;
    fn shown(&self, s: &S) -> String;
}

/// A field of type `T` a flag sets.
struct Field<S, T> {
    get: fn(&S) -> &T,
    get_mut: fn(&mut S) -> &mut T,
    syntax: Syntax,
    unset: Option<&'static str>,
}

impl<S, T: Value> Field<S, T> {
    fn read(&self, text: &str) -> Parsed<T> {
        match self.syntax {
            Syntax::Millis => T::parse_millis(text),
            Syntax::Present => T::parse("on"),
            _ => T::parse(text),
        }
    }
}

/// Fields a flag sets.
impl<S, T: Value> Access<S> for Field<S, T> {
    fn check(&self, text: &str) -> Result<(), String> {
        self.read(text).map(|_| ())
    }

    fn apply(&self, s: &mut S, texts: &[String]) -> Result<Option<(i128, String)>, String> {
        let get_mut = self.get_mut;
        let mut out_of_type = None;
        for (i, text) in texts.iter().enumerate() {
            let (v, bad) = self.read(text)?;
            out_of_type = out_of_type.or(bad);
            let field = get_mut(s);
            match self.syntax {
                Syntax::Append => field.append(v),
                Syntax::Replace if i > 0 => field.append(v),
                _ => *field = v,
            }
        }
        if self.syntax == Syntax::Present {
            *get_mut(s) = self.read("")?.0;
        }
        Ok(out_of_type)
    }

    fn number(&self, s: &S) -> Option<f64> {
        (self.get)(s).number()
    }

    fn shown(&self, s: &S) -> String {
        shown((self.get)(s), self.unset)
    }
}

/// A field of type `T` only the file sets.
struct FileField<S, T> {
    get: fn(&S) -> &T,
    unset: Option<&'static str>,
}

impl<S, T: Shown> Access<S> for FileField<S, T> {
    fn check(&self, _: &str) -> Result<(), String> {
        Err("set in the file only".into())
    }

    fn apply(&self, _: &mut S, _: &[String]) -> Result<Option<(i128, String)>, String> {
        Err("set in the file only".into())
    }

    fn number(&self, s: &S) -> Option<f64> {
        (self.get)(s).number()
    }

    fn shown(&self, s: &S) -> String {
        shown((self.get)(s), self.unset)
    }
}

/// A field of a nested struct `T`, held by `S`: the nested row's field, reached through
/// the one that holds `T`.
struct Within<S, T> {
    get: fn(&S) -> &T,
    get_mut: fn(&mut S) -> &mut T,
    field: Box<dyn Access<T>>,
}

impl<S, T> Access<S> for Within<S, T> {
    fn check(&self, text: &str) -> Result<(), String> {
        self.field.check(text)
    }

    fn apply(&self, s: &mut S, texts: &[String]) -> Result<Option<(i128, String)>, String> {
        self.field.apply((self.get_mut)(s), texts)
    }

    fn number(&self, s: &S) -> Option<f64> {
        self.field.number((self.get)(s))
    }

    fn shown(&self, s: &S) -> String {
        self.field.shown((self.get)(s))
    }
}

/// Declares a struct of settings: `settings! { /// doc  pub struct Name {
/// field: Type = default, "doc line" => Flag::new("N") ... ; } }`. A field declared
/// `=> Group` holds a nested struct of settings (`asynchronous`), whose keys then read
/// `asynchronous.<field>`.
macro_rules! settings {
    (
        $(#[$meta:meta])*
        pub struct $name:ident {
            $(
                $(#[$fmeta:meta])*
                $field:ident : $ty:ty = $default:expr, $doc:literal => $how:expr;
            )*
        }
    ) => {
        $(#[$meta])*
        pub struct $name {
            $(
                #[doc = $doc]
                $(#[$fmeta])*
                pub $field: $ty,
            )*
        }

        impl Default for $name {
            fn default() -> Self {
                Self { $($field: $default),* }
            }
        }

        impl $crate::settings::Grouped for $name {
            fn rows() -> Vec<$crate::settings::Setting<Self>> {
                let mut rows = Vec::new();
                $(
                    $crate::settings::Declared::<$ty, Self>::declare(
                        $how,
                        stringify!($field),
                        $doc,
                        |s| &s.$field,
                        |s| &mut s.$field,
                        &mut rows,
                    );
                )*
                rows
            }
        }
    };
}
pub(crate) use settings;

/// A nested struct's TOML key: `group.key`. A table is built once, so its nested keys'
/// few bytes are kept for the process's life.
fn nested_key(group: &'static str, key: &'static str) -> &'static str {
    Box::leak(format!("{group}.{key}").into_boxed_str())
}

/// The defaults table of rows `rows` (`docs/run.md`'s for the scenario): every setting, its
/// flag, default, what it allows.
pub fn markdown<S>(rows: &[Setting<S>]) -> String {
    let mut out = String::from(
        "| setting (TOML key) | flag | default | allowed | what it is |\n|---|---|---|---|---|\n",
    );
    for s in rows {
        let flag = match (&s.flag, s.syntax) {
            (None, _) => "(file only)".to_string(),
            (Some(f), Syntax::Present) => format!("`{f}`"),
            (Some(f), Syntax::Append | Syntax::Replace) => format!("`{f} {}`…", s.value),
            (Some(f), _) => format!("`{f} {}`", s.value),
        };
        let mut what = if s.async_only {
            format!("async only: {}", lower_first(s.doc))
        } else {
            s.doc.to_string()
        };
        let mut vary = Vec::new();
        if let Some(f) = s.sweep {
            vary.push(format!("sweep `{f}`"));
        }
        if let Some(f) = s.study {
            vary.push(format!("study `{f}`"));
        }
        if !vary.is_empty() {
            let _ = write!(what, " (varied by {})", vary.join(", "));
        }
        let _ = writeln!(
            out,
            "| `{}` | {} | {} | {} | {} |",
            s.key,
            cell(&flag),
            cell(&s.default),
            cell(&s.allowed_text()),
            cell(&what)
        );
    }
    out
}

/// `text` with its first letter small, unless it starts a name in capitals (`RB`).
fn lower_first(text: &str) -> String {
    let mut c = text.chars();
    match (c.next(), c.next()) {
        (Some(a), Some(b)) if !b.is_uppercase() => a
            .to_lowercase()
            .chain(text[a.len_utf8()..].chars())
            .collect(),
        _ => text.to_string(),
    }
}

/// Text fit for a Markdown table cell.
fn cell(text: &str) -> String {
    text.replace('|', "\\|")
}
