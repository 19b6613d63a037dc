//! The thesis's controllers and the layers they share.
//!
//! Layer order (thesis §4.4, §5.5): collision avoidance, then bridge avoidance, then the
//! control input, then the coherence rules. A layer that fires suppresses the ones below
//! it for that tick.

pub mod alpha_continuous;
pub mod alpha_grid;
pub mod avoidance;
pub mod beta;
pub mod connections;
pub mod control_input;
pub mod follow;
pub mod improved;
pub mod lcs;
#[cfg(test)]
pub(crate) mod test_world;
pub mod tracker;

pub use connections::connections;

use crate::brain::{Controller, ControllerError};
use shared::controller_config::ControllerConfig;
use shared::scenario::Algorithm;

/// The controller `cfg` names. Only a Python controller can fail: its file, its class or
/// its constructor can raise, or the build has no Python door.
pub fn build(cfg: &ControllerConfig) -> Result<Box<dyn Controller>, ControllerError> {
    match &cfg.algorithm {
        Algorithm::Python(spec) => crate::python_door::robot(cfg, spec),
        _ => build_rust(cfg),
    }
}

/// The Rust controller `cfg` names, without the Python door: what the plain
/// `robot-agent` runs. Nothing of it refers to the Python door, so that binary does not
/// load libpython. A Python controller is an error naming the binary that runs it.
pub fn build_rust(cfg: &ControllerConfig) -> Result<Box<dyn Controller>, ControllerError> {
    Ok(match &cfg.algorithm {
        Algorithm::Alpha => Box::new(alpha_grid::AlphaGrid::new(cfg)),
        Algorithm::AlphaContinuous => Box::new(alpha_continuous::AlphaContinuous::new(cfg)),
        Algorithm::Beta => Box::new(beta::Beta::new(cfg)),
        Algorithm::Improved => Box::new(improved::Improved::new(cfg)),
        Algorithm::Python(_) => {
            let line = format!(
                "robot-agent runs only Rust controllers; a Python controller runs in {PYTHON_BINARY}"
            );
            return Err(ControllerError {
                traceback: line.clone(),
                last_line: line,
            });
        }
    })
}

/// The executable that runs Python controllers (the plain `robot-agent` runs the rest).
pub const PYTHON_BINARY: &str = "robot-agent-python";

#[cfg(test)]
mod tests {
    use super::*;
    use shared::scenario::{PythonController, Scenario};

    fn config(algorithm: Algorithm) -> ControllerConfig {
        let s = Scenario {
            algorithm,
            ..Scenario::default()
        };
        ControllerConfig::for_robot(&s, 0)
    }

    #[test]
    fn build_rust_builds_every_rust_controller_and_refuses_python_naming_its_binary() {
        for a in [
            Algorithm::Alpha,
            Algorithm::AlphaContinuous,
            Algorithm::Beta,
            Algorithm::Improved,
        ] {
            assert!(build_rust(&config(a.clone())).is_ok(), "{a}");
        }
        let python = Algorithm::Python(PythonController {
            path: "/nowhere/c.py".into(),
            class: None,
            grid: false,
        });
        let e = build_rust(&config(python))
            .err()
            .expect("a Python controller");
        assert!(e.last_line.contains(PYTHON_BINARY), "{e}");
    }
}
