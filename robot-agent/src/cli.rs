//! The command line of the robot binaries: `robot-agent` runs the Rust controllers,
//! `robot-agent-python` the Python door as well. They differ only in their [`Builder`],
//! so that the plain one refers to nothing of libpython and the loader never maps it.

use crate::brain::{Builder, Readable};
use crate::process::{exit_code, run};
use anyhow::Context;
use clap::{CommandFactory, FromArgMatches, Parser};
use shared::controller_config::ControllerConfig;
use std::process::ExitCode;

/// One robot of a swarm run. Started by the supervisor, not by hand.
#[derive(Parser, Debug)]
#[command(version, about)]
struct Args {
    /// The run's iceoryx2 prefix.
    #[arg(long)]
    prefix: String,
    /// The robot's configuration as JSON (id, seed, controller parameters).
    #[arg(long, required_unless_present = "fork_server")]
    config: Option<String>,
    /// The supervisor's pid: the robot exits when its parent is no longer this process.
    #[arg(long)]
    parent_pid: Option<u32>,
    /// The run's log folder. Unused by the robot itself: its box lets it open no file, so
    /// a traceback goes to stderr (its log), and the supervisor keeps it in
    /// `robot-<id>.traceback` there. Accepted for the callers that still pass it.
    #[arg(long)]
    log_dir: Option<std::path::PathBuf>,
    /// Record this robot's timeline (`supervisor run --trace`) and append it to this file
    /// (opened before the robot enters its box).
    #[arg(long)]
    trace: Option<std::path::PathBuf>,
    /// Bytes the trace file may hold.
    #[arg(long, default_value_t = 64 << 20)]
    trace_cap: u64,
    /// Serve the run as its fork server: start robots by forking this process, as the
    /// supervisor asks on stdin (see `robot_agent::fork_server`).
    #[arg(long, hide = true, conflicts_with = "config")]
    fork_server: bool,
}

/// The robot binary `name`, with controllers made by `build` that may read what
/// `readable` says in their box: parses the arguments, runs the robot (or, with
/// `--fork-server`, the run's fork server), and says how it ended as an exit code
/// ([`exit_code`](crate::process::exit_code)).
pub fn main(name: &'static str, build: Builder, readable: Readable) -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
        .with_writer(std::io::stderr)
        .init();
    let args = match Args::command()
        .name(name)
        .try_get_matches()
        .and_then(|m| Args::from_arg_matches(&m))
    {
        Ok(a) => a,
        Err(e) => {
            let _ = e.print();
            return ExitCode::from(if e.use_stderr() { 2 } else { 0 });
        }
    };
    // Die with the supervisor even if it is SIGKILLed.
    if let Err(e) = nix::sys::prctl::set_pdeathsig(nix::sys::signal::Signal::SIGKILL) {
        eprintln!("{name}: cannot set parent-death signal: {e}");
        return ExitCode::from(1);
    }
    if args.fork_server {
        let robot = crate::fork_server::Robot {
            name,
            prefix: args.prefix,
            build,
            readable,
        };
        return ExitCode::from(crate::fork_server::serve(&robot, args.parent_pid));
    }
    let config = args.config.as_deref().unwrap_or_default();
    let cfg: ControllerConfig = match serde_json::from_str(config).context("--config") {
        Ok(c) => c,
        Err(e) => {
            eprintln!("{name}: invalid --config: {e:#}");
            return ExitCode::from(2);
        }
    };
    let trace = args.trace.map(|path| shared::timeline::TraceOut {
        path,
        cap: args.trace_cap,
    });
    let r = run(
        name,
        &args.prefix,
        &cfg,
        args.parent_pid,
        trace.as_ref(),
        build,
        readable,
    );
    ExitCode::from(exit_code(name, &cfg, r))
}
