//! `supervisor watch` (placeholder until it lands).

use clap::Args;

/// `supervisor watch` flags.
#[derive(Args, Debug)]
pub struct WatchArgs {}

/// Opens the live view; returns the exit code.
pub fn main(_args: &WatchArgs) -> anyhow::Result<u8> {
    anyhow::bail!("watch is not built yet")
}
