//! `supervisor replay` (placeholder until it lands).

use clap::Args;

/// `supervisor replay` flags.
#[derive(Args, Debug)]
pub struct ReplayArgs {}

/// Replays a recording; returns the exit code.
pub fn main(_args: &ReplayArgs) -> anyhow::Result<u8> {
    anyhow::bail!("replay is not built yet")
}
