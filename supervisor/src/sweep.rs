//! `supervisor sweep` (placeholder until it lands).

use clap::Args;

/// `supervisor sweep` flags.
#[derive(Args, Debug)]
pub struct SweepArgs {}

/// Runs a sweep; returns the exit code.
pub fn main(_args: &SweepArgs, _stop: &std::sync::atomic::AtomicBool) -> anyhow::Result<u8> {
    anyhow::bail!("sweep is not built yet")
}
