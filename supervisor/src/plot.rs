//! `supervisor plot` (placeholder until it lands).

use clap::Args;

/// `supervisor plot` flags.
#[derive(Args, Debug)]
pub struct PlotArgs {}

/// Redraws plots; returns the exit code.
pub fn main(_args: &PlotArgs) -> anyhow::Result<u8> {
    anyhow::bail!("plot is not built yet")
}
