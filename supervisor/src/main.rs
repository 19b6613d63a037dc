//! `supervisor`: the command line.

use clap::Parser;
use std::io::Write;
use std::process::ExitCode;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use supervisor::cli::{Cli, Command};
use supervisor::run::{describe, execute_with, prepare_out, resolve};

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "warn".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        if let Err(e) = signal_hook::flag::register(sig, Arc::clone(&stop)) {
            eprintln!("supervisor: cannot install signal handler: {e}");
            return ExitCode::from(1);
        }
    }
    match cli.command {
        Command::Run(args) => {
            let scenario = match resolve(&args).and_then(|s| prepare_out(&s).map(|d| (s, d))) {
                Ok(v) => v,
                Err(e) => {
                    eprintln!("supervisor: {e}");
                    return ExitCode::from(2);
                }
            };
            let (s, dir) = scenario;
            match execute_with(
                &s,
                &dir,
                args.bin_dir.as_deref(),
                &stop,
                args.record.as_deref(),
                args.watch,
            ) {
                Ok(o) => {
                    let _ = writeln!(std::io::stdout(), "{}", describe(&o));
                    ExitCode::from(o.exit_code)
                }
                Err(e) => {
                    eprintln!("supervisor: {e:#}");
                    ExitCode::from(1)
                }
            }
        }
        Command::Sweep(a) => exit(supervisor::sweep::main(&a, &stop)),
        Command::Plot(a) => exit(supervisor::plot::main(&a)),
        Command::Replay(a) => exit(supervisor::replay::main(&a)),
        Command::Watch(a) => exit(supervisor::watch::main(&a)),
        Command::Study(a) => exit(supervisor::study::main(&a, &stop)),
    }
}

fn exit(r: anyhow::Result<u8>) -> ExitCode {
    match r {
        Ok(code) => ExitCode::from(code),
        Err(e) => {
            eprintln!("supervisor: {e:#}");
            ExitCode::from(
                if e.downcast_ref::<supervisor::run::UsageError>().is_some() {
                    2
                } else {
                    1
                },
            )
        }
    }
}
