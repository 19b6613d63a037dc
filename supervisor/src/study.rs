//! `supervisor study timing` (placeholder until it lands).

use clap::Args;

/// `supervisor study` flags.
#[derive(Args, Debug)]
pub struct StudyArgs {}

/// Runs a timing study; returns the exit code.
pub fn main(_args: &StudyArgs, _stop: &std::sync::atomic::AtomicBool) -> anyhow::Result<u8> {
    anyhow::bail!("study is not built yet")
}
