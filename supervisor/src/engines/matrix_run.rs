//! The matrix transport: the macroscopic model of thesis chapters 3-4 stepping the whole
//! grid-alpha swarm, feeding the same sink (and so writing the same files) as the others.

use crate::engines::matrix::MatrixModel;
use crate::observe::sink::{Ending, TickSink};
use anyhow::{Context, Result};
use radio_medium::initial_truth;
use shared::scenario::Scenario;
use shared::wire::{RobotTruth, SnapshotHeader};
use std::sync::atomic::{AtomicBool, Ordering};

/// Runs `s` with the matrix model.
pub fn run_matrix(
    s: &Scenario,
    initial: &[(f64, f64, f64)],
    sink: &mut dyn TickSink,
    stop: &AtomicBool,
) -> Result<Ending> {
    let mut model = MatrixModel::try_new(s, &initial_truth(initial))
        .map_err(|e| anyhow::anyhow!("{e}"))
        .context("--transport matrix")?;
    let mut truth: Vec<RobotTruth> = Vec::with_capacity(s.robots as usize);
    let mut step_wall_ns = 0;
    for tick in 0..=s.steps {
        if stop.load(Ordering::Relaxed) {
            return Ok(Ending::Interrupted);
        }
        model.truth_into(&mut truth);
        let live = truth.iter().filter(|t| t.alive == 1).count() as u32;
        let header = SnapshotHeader {
            tick,
            robots: s.robots,
            live,
            step_wall_ns,
            last: u32::from(tick == s.steps),
            ..Default::default()
        };
        sink.tick(&header, &truth)?;
        if tick == s.steps {
            break;
        }
        let t0 = std::time::Instant::now();
        model.step(tick);
        step_wall_ns = t0.elapsed().as_nanos() as u64;
    }
    Ok(Ending::Completed)
}
