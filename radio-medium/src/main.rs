//! `radio-medium`: the physics and the radio of one run. Started by the supervisor, which
//! writes the scenario and initial layout as JSON to its stdin.

use anyhow::Context;
use clap::Parser;
use radio_medium::process::ports::WorkerInput;
use radio_medium::process::{any_robot_alive, run, MediumInput};
use std::io::Read;
use std::process::ExitCode;
use std::time::{Duration, Instant};

/// The radio medium of a swarm run.
#[derive(Parser, Debug)]
#[command(version, about)]
struct Args {
    /// The run's iceoryx2 prefix.
    #[arg(long)]
    prefix: String,
    /// The supervisor's pid: when it dies the medium cleans up the run and exits.
    #[arg(long)]
    parent_pid: Option<u32>,
    /// Run as a port worker of the medium with pid `--parent-pid` (started by it; reads
    /// its robots as JSON on stdin).
    #[arg(long)]
    port_worker: bool,
}

fn orphaned(parent: Option<u32>) -> bool {
    parent.is_some_and(|p| nix::unistd::getppid().as_raw() as u32 != p)
}

/// A port worker: the medium's side of a group of robots' services.
fn port_worker(args: &Args) -> ExitCode {
    let mut text = String::new();
    let input: WorkerInput = match std::io::stdin()
        .read_to_string(&mut text)
        .context("reading stdin")
        .and_then(|_| serde_json::from_str(&text).context("parsing stdin"))
    {
        Ok(i) => i,
        Err(e) => {
            eprintln!("radio-medium port worker: invalid input: {e:#}");
            return ExitCode::from(2);
        }
    };
    let parent = args.parent_pid;
    match radio_medium::process::ports::worker::run(&args.prefix, &input, || !orphaned(parent)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("radio-medium port worker {}: {e:#}", input.index);
            ExitCode::from(1)
        }
    }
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
    // A file of the run truncated or overwritten by another process: say so, then die.
    radio_medium::fatal::announce_fatal_faults("radio-medium");
    // SIGTERM, not SIGKILL, on the supervisor's death: the medium cleans up after the run,
    // also when the signal comes while it creates the services.
    shared::ipc::catch_termination();
    if let Err(e) = nix::sys::prctl::set_pdeathsig(nix::sys::signal::Signal::SIGTERM) {
        eprintln!("radio-medium: cannot set parent-death signal: {e}");
        return ExitCode::from(1);
    }
    if args.port_worker {
        return port_worker(&args);
    }
    let mut text = String::new();
    let input: MediumInput = match std::io::stdin()
        .read_to_string(&mut text)
        .context("reading stdin")
        .and_then(|_| serde_json::from_str(&text).context("parsing stdin"))
    {
        Ok(i) => i,
        Err(e) => {
            eprintln!("radio-medium: invalid input: {e:#}");
            return ExitCode::from(2);
        }
    };
    let result = if orphaned(args.parent_pid) {
        Ok(Default::default())
    } else {
        run(&args.prefix, input)
    };
    if orphaned(args.parent_pid) {
        // The supervisor is gone and cannot clean up: end the run's cgroup (robots and
        // whatever they started; we step out of it first), wait for the robots (they die
        // with it anyway) and remove the run's files ourselves.
        if let Some(group) = radio_medium::run_group::RunCgroup::from_env() {
            match group.leave() {
                Ok(()) => {
                    group.kill(Duration::from_secs(5));
                    group.remove();
                }
                Err(e) => {
                    eprintln!("radio-medium: cannot leave the run's cgroup ({e}): killing its processes one by one");
                    group.kill_others(Duration::from_secs(5));
                }
            }
        }
        radio_medium::run_group::kill_by_prefix(&args.prefix);
        let start = Instant::now();
        while any_robot_alive(&args.prefix) && start.elapsed() < Duration::from_secs(5) {
            std::thread::sleep(Duration::from_millis(10));
        }
        radio_medium::cleanup::remove_run_files(&args.prefix);
        return ExitCode::from(3);
    }
    match result {
        Ok(report) => {
            tracing::info!(?report, "medium done");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("radio-medium: {e:#}");
            ExitCode::from(1)
        }
    }
}
