//! `robot-agent`: one robot process. Started by the supervisor, not by hand.

use anyhow::Context;
use clap::Parser;
use robot_agent::process::{run, Exit};
use robot_agent::ControllerConfig;
use std::process::ExitCode;

/// One robot of a swarm run.
#[derive(Parser, Debug)]
#[command(version, about)]
struct Args {
    /// The run's iceoryx2 prefix.
    #[arg(long)]
    prefix: String,
    /// The robot's configuration as JSON (id, seed, controller parameters).
    #[arg(long)]
    config: String,
    /// The supervisor's pid: the robot exits when its parent is no longer this process.
    #[arg(long)]
    parent_pid: Option<u32>,
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
        .with_writer(std::io::stderr)
        .init();
    let args = match Args::try_parse() {
        Ok(a) => a,
        Err(e) => {
            let _ = e.print();
            return ExitCode::from(if e.use_stderr() { 2 } else { 0 });
        }
    };
    // Die with the supervisor even if it is SIGKILLed.
    if let Err(e) = nix::sys::prctl::set_pdeathsig(nix::sys::signal::Signal::SIGKILL) {
        eprintln!("robot-agent: cannot set parent-death signal: {e}");
        return ExitCode::from(1);
    }
    let cfg: ControllerConfig = match serde_json::from_str(&args.config).context("--config") {
        Ok(c) => c,
        Err(e) => {
            eprintln!("robot-agent: invalid --config: {e:#}");
            return ExitCode::from(2);
        }
    };
    match run(&args.prefix, &cfg, args.parent_pid) {
        Ok(Exit::Stopped | Exit::Signalled) => ExitCode::SUCCESS,
        Ok(Exit::Orphaned) => ExitCode::from(3),
        Err(e) => {
            eprintln!("robot-agent {}: {e:#}", cfg.id);
            ExitCode::from(1)
        }
    }
}
