//! The thesis's controllers and the layers they share.
//!
//! Layer order (thesis §4.4, §5.5): collision avoidance, then bridge avoidance, then the
//! control input, then the coherence rules. A layer that fires suppresses the ones below
//! it for that tick.

pub mod alpha_continuous;
pub mod alpha_grid;
pub mod avoidance;
pub mod beta;
pub mod control_input;
pub mod follow;
pub mod improved;
pub mod lcs;
#[cfg(test)]
pub(crate) mod test_world;

use crate::{Controller, ControllerError};
use shared::controller_config::ControllerConfig;
use shared::scenario::Algorithm;

/// The controller `cfg` names. Only a Python controller can fail: its file, its class or
/// its constructor can raise.
pub fn build(cfg: &ControllerConfig) -> Result<Box<dyn Controller>, ControllerError> {
    Ok(match &cfg.algorithm {
        Algorithm::Alpha => Box::new(alpha_grid::AlphaGrid::new(cfg)),
        Algorithm::AlphaContinuous => Box::new(alpha_continuous::AlphaContinuous::new(cfg)),
        Algorithm::Beta => Box::new(beta::Beta::new(cfg)),
        Algorithm::Improved => Box::new(improved::Improved::new(cfg)),
        Algorithm::Python(spec) => Box::new(crate::python::PythonRobot::new(cfg, spec)?),
    })
}

/// Number of sensed neighbours whose measured range is within `r` (the robot's own
/// Connect count: with noise, a neighbour in radio range can look out of range).
pub fn connections(frame: &shared::wire::Frame, r: f64) -> usize {
    frame
        .neighbours()
        .iter()
        .filter(|n| shared::geometry::within_radius(n.range, r))
        .count()
}
