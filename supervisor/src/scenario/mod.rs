//! **scenario** — what the user asked for: the `run` command line ([`RunArgs`]) and a TOML
//! file resolved into one validated [`Scenario`], where the binaries are ([`Binaries`]),
//! and the seeded initial layout ([`placement`]).
//!
//! May use: `usage` only. Every other room may use it.

mod args;
mod binaries;
pub mod placement;

pub use args::{Given, RunArgs, SERVE_ADDR};
pub use binaries::Binaries;

use crate::usage::UsageError;
use shared::controller_config::ControllerConfig;
use shared::scenario::{Algorithm, Scenario, Transport};

/// The scenario a `run` command line describes, validated.
pub fn resolve(args: &RunArgs) -> Result<Scenario, UsageError> {
    let mut s = match &args.config {
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .map_err(|e| UsageError(format!("--config {}: {e}", p.display())))?;
            Scenario::from_toml(&text)
                .map_err(|e| UsageError(format!("--config {}: {e}", p.display())))?
        }
        None => Scenario::default(),
    };
    let out_of_type = args.settings.apply(&mut s).map_err(UsageError)?;
    check_python(&mut s)?;
    let hint = |field: &str| match flag_for(field) {
        Some(flag) => format!("flag {flag}, or `{field}` in the scenario file"),
        None => format!("`{field}` in the scenario file"),
    };
    if let Some(o) = out_of_type {
        // The field holds its type's maximum now: the validator's range for it, if the
        // maximum is out of range too, else the type's.
        let allowed = match s.validate() {
            Err(e) if e.field == o.field => e.allowed,
            _ => o.range,
        };
        let e = shared::scenario::ScenarioError {
            field: o.field.into(),
            value: o.value.to_string(),
            allowed,
        };
        return Err(UsageError(format!("{e} [{}]", hint(o.field))));
    }
    s.validate()
        .map_err(|e| UsageError(format!("{e} [{}]", hint(&e.field))))?;
    if s.timing == shared::scenario::Timing::Lockstep {
        // A lockstep delay's ticks are 1 / physics_hz long: the rate is not ignored then.
        let delayed = s.asynchronous.radio_delay != shared::scenario::Delay::default();
        let ignored = args.settings.async_only_flags();
        if let Some(flag) = ignored.iter().find(|&&f| !(delayed && f == "--physics-hz")) {
            return Err(UsageError(format!(
                "{flag}: only with --timing async; this run is lockstep, where it would be stored and ignored (add --timing async, or drop {flag})"
            )));
        }
    }
    if s.transport == Transport::Iceoryx2 {
        Binaries::locate(args.bin_dir.as_deref(), &s).map_err(|e| UsageError(format!("{e:#}")))?;
    }
    if let Some(r) = &args.record {
        if r.exists() {
            return Err(UsageError(format!(
                "--record {}: file exists; nothing is overwritten (choose another name)",
                r.display()
            )));
        }
    }
    if args.watch && !std::io::IsTerminal::is_terminal(&std::io::stdout()) {
        return Err(UsageError("--watch: stdout is not a terminal".into()));
    }
    Ok(s)
}

/// Loads every Python controller `s` names and constructs its class once, for the first
/// robot that runs it, so that a missing file, a syntax error, a missing class or a
/// constructor that raises is exit 2 with nothing started; then makes each path absolute
/// (the robots load the same file wherever they run) and records the class's `GRID`.
pub fn check_python(s: &mut Scenario) -> Result<(), UsageError> {
    let overridden: Vec<u32> = s.overrides.iter().flat_map(|o| o.robots.clone()).collect();
    let first = (0..s.robots).find(|i| !overridden.contains(i)).unwrap_or(0);
    let firsts: Vec<u32> = std::iter::once(first)
        .chain(
            s.overrides
                .iter()
                .map(|o| o.robots.first().copied().unwrap_or(0)),
        )
        .collect();
    let mut resolved = Vec::new();
    let everyone: Vec<Algorithm> = std::iter::once(s.algorithm.clone())
        .chain(s.overrides.iter().map(|o| o.algorithm.clone()))
        .collect();
    for (a, &id) in everyone.iter().zip(&firsts) {
        resolved.push(match a.python() {
            Some(spec) => {
                let cfg = ControllerConfig::for_robot(s, id.min(s.robots.saturating_sub(1)));
                let checked = robot_agent::python_door::check(spec, &cfg)
                    .map_err(|e| UsageError(format!("python controller {spec}: {e}")))?;
                Some(checked)
            }
            None => None,
        });
    }
    for (slot, r) in s.algorithms_mut().zip(resolved) {
        if let Some(p) = r {
            *slot = Algorithm::Python(p);
        }
    }
    Ok(())
}

/// The command-line flag that sets a scenario field, if one does (a field of a list of
/// tables, `hosts.name`, is set by the list's flag).
pub fn flag_for(field: &str) -> Option<String> {
    shared::scenario::settings::setting(field)?.flag.clone()
}
