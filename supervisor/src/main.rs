//! `supervisor`: the command line.

use clap::Parser;
use std::process::ExitCode;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use supervisor::cli::{Cli, Command};
use supervisor::run::{describe, execute, prepare_out, resolve};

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
            match execute(&s, &dir, args.bin_dir.as_deref(), &stop) {
                Ok(o) => {
                    println!("{}", describe(&o));
                    ExitCode::from(o.exit_code)
                }
                Err(e) => {
                    eprintln!("supervisor: {e:#}");
                    ExitCode::from(1)
                }
            }
        }
    }
}
