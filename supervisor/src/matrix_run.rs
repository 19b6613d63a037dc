//! The matrix transport: the macroscopic model stepping the whole grid-alpha swarm.

use crate::engine::{Ending, TickSink};
use anyhow::{bail, Result};
use shared::scenario::Scenario;
use std::sync::atomic::AtomicBool;

/// Runs `s` with the matrix model.
pub fn run_matrix(
    _s: &Scenario,
    _initial: &[(f64, f64, f64)],
    _sink: &mut dyn TickSink,
    _stop: &AtomicBool,
) -> Result<Ending> {
    bail!("the matrix transport is not built yet")
}
