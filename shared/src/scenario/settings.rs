//! The scenario's settings table: every setting of [`Scenario`], nested tables and all,
//! declared by [`crate::settings::settings!`] beside the fields. From it `supervisor run`
//! builds its flags and their help, the validator checks the plain ranges, sweeps and
//! studies name the flag that varies a field, and [`markdown`] writes the defaults table
//! of `docs/run.md` (a test compares the two).
//!
//! Only the outside and the validator use this module: the scenario's own modules
//! declare their settings with [`crate::settings`], which knows no `Scenario`.

use super::Scenario;
use crate::settings::Grouped;
use std::sync::LazyLock;

pub use crate::settings::{Allowed, File, Flag, Group, OutOfType, Parsed, Shown, Syntax, Value};

/// One row of the scenario's settings table.
pub type Setting = crate::settings::Setting<Scenario>;

static TABLE: LazyLock<Vec<Setting>> = LazyLock::new(Scenario::rows);

/// Every setting of a scenario, in the order of its fields (nested tables where they
/// stand).
pub fn table() -> &'static [Setting] {
    &TABLE
}

/// The setting of TOML key `key`; a key inside a list of tables (`hosts.name`) is the
/// list's.
pub fn setting(key: &str) -> Option<&'static Setting> {
    let t = table();
    t.iter().find(|s| s.key == key).or_else(|| {
        let (head, _) = key.rsplit_once('.')?;
        t.iter().find(|s| s.key == head)
    })
}

/// The defaults table of `docs/run.md`: every setting, its flag, default, what it allows.
pub fn markdown() -> String {
    crate::settings::markdown(table())
}
