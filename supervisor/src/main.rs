//! `supervisor`: the command line. Each subcommand's room does the work; this maps its
//! result to an exit code (0 done, 2 bad input, 1 error, or the run's own code).

use clap::Parser;
use std::process::ExitCode;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use supervisor::cli::{Cli, Command};
use supervisor::{fleet, hosts, lab, observe, run, view};

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "warn".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    let stop = Arc::new(AtomicBool::new(false));
    // A closed terminal or a dropped ssh session (SIGHUP) ends a run as SIGTERM does:
    // summary written, reason `interrupted`, exit 130.
    for sig in [
        signal_hook::consts::SIGINT,
        signal_hook::consts::SIGTERM,
        signal_hook::consts::SIGHUP,
    ] {
        if let Err(e) = signal_hook::flag::register(sig, Arc::clone(&stop)) {
            eprintln!("supervisor: cannot install signal handler: {e}");
            return ExitCode::from(1);
        }
    }
    exit(match cli.command {
        Command::Run(a) => run::main(&a, &stop),
        Command::Sweep(a) => lab::sweep::main(&a, &stop),
        Command::Plot(a) => lab::plot::main(&a),
        Command::Replay(a) => observe::replay::main(&a),
        Command::Watch(a) => observe::watch::main(&a),
        Command::Study(a) => lab::study::main(&a, &stop),
        Command::Serve(a) => view::server::main(&a, &stop),
        Command::Render(a) => view::render::main(&a, &stop),
        Command::Verify(a) => lab::verify::main(&a, &stop),
        Command::FleetRelay(a) => fleet::relay::main(&a, &stop),
        Command::Host(a) => hosts::agent::main(&a),
        Command::Bridge => hosts::bridge::main(),
        Command::StandIn(a) => hosts::bridge::stand_in_main(&a),
    })
}

fn exit(r: anyhow::Result<u8>) -> ExitCode {
    match r {
        Ok(code) => ExitCode::from(code),
        Err(e) => {
            eprintln!("supervisor: {e:#}");
            ExitCode::from(
                if e.downcast_ref::<supervisor::usage::UsageError>().is_some() {
                    2
                } else {
                    1
                },
            )
        }
    }
}
