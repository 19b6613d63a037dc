//! `supervisor`: the command line. Each subcommand's room does the work; this maps its
//! result to an exit code (0 done, 2 bad input, 1 error, or the run's own code).

use clap::Parser;
use std::process::ExitCode;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use supervisor::cli::{Cli, Command};
use supervisor::{fleet, hosts, lab, observe, run, view};

/// Log lines as `supervisor: LEVEL target: message`: no colour codes unless stderr is a
/// terminal, and no source paths (Zenoh puts its own in every error's text).
struct Plain;

impl<S, N> tracing_subscriber::fmt::FormatEvent<S, N> for Plain
where
    S: tracing::Subscriber + for<'a> tracing_subscriber::registry::LookupSpan<'a>,
    N: for<'a> tracing_subscriber::fmt::FormatFields<'a> + 'static,
{
    fn format_event(
        &self,
        ctx: &tracing_subscriber::fmt::FmtContext<'_, S, N>,
        mut w: tracing_subscriber::fmt::format::Writer<'_>,
        event: &tracing::Event<'_>,
    ) -> std::fmt::Result {
        let mut text = String::new();
        use tracing_subscriber::fmt::FormatFields;
        ctx.format_fields(
            tracing_subscriber::fmt::format::Writer::new(&mut text),
            event,
        )?;
        let m = event.metadata();
        let room = m.target().split("::").next().unwrap_or("");
        let text = supervisor::hosts::net::clean(text);
        // Chosen on purpose: a host is checked by its certificate's name, not its address.
        if text == "Skipping name verification of TLS server" {
            return Ok(());
        }
        // Zenoh says this of every failed QUIC handshake; here it means a peer was refused.
        if let Some(why) = text
            .strip_suffix(" Hint: increase the system open file limit.")
            .map(|w| w.trim_end_matches('.'))
        {
            return writeln!(
                w,
                "supervisor: {} {room}: connection refused: {why}",
                m.level()
            );
        }
        writeln!(w, "supervisor: {} {room}: {text}", m.level())
    }
}

fn main() -> ExitCode {
    use std::io::IsTerminal;
    // First, while this is the only thread.
    supervisor::hosts::net::use_one_runtime();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "warn".into()),
        )
        .with_ansi(std::io::stderr().is_terminal())
        .event_format(Plain)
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
        Command::Watch(a) => observe::watch::main(&a, &stop),
        Command::Study(a) => lab::study::main(&a, &stop),
        Command::Serve(a) => view::server::main(&a, &stop),
        Command::Render(a) => view::render::main(&a, &stop),
        Command::Verify(a) => lab::verify::main(&a, &stop),
        Command::FleetRelay(a) => fleet::relay::main(&a, &stop),
        Command::Host(a) => hosts::agent::main(&a),
        Command::Keys(a) => hosts::keys::main(&a),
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
