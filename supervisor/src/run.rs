//! **run** — one run, start to end: `supervisor run` resolves the scenario, picks the
//! output folder, places the robots, runs the transport the scenario names (an
//! [`engines`](crate::engines) one or the [`fleet`](crate::fleet)), writes the results and
//! prints the summary.
//!
//! May use: `engines`, `fleet`, `hosts`, `observe`, `scenario`, `usage`, `view`.

use crate::engines::inproc::run_inproc;
use crate::fleet::multiprocess::{run_processes, Outlets, ProcessStats};
use crate::observe::events::EventLog;
use crate::observe::files::RunFolderLock;
use crate::observe::output::prepare_out;
use crate::observe::output::{Reason, Summary};
use crate::observe::sink::{Ending, Outcome, Recorder};
use crate::scenario::placement::place;
use crate::scenario::Binaries;
use crate::scenario::{resolve, RunArgs};
use crate::usage::UsageError;
use crate::view::runs::Runs;
use crate::view::server::Bound;
use anyhow::{Context, Result};
use shared::scenario::{Scenario, Transport};
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

/// Checks a `--radio-log FILE` before anything starts: a file name in a folder that
/// exists (the medium or the engine creates it, or truncates what is there).
fn check_radio_log_path(log: &std::path::Path) -> std::result::Result<(), UsageError> {
    let parent = match log.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => std::path::Path::new("."),
    };
    let why = if log.file_name().is_none() || log.is_dir() {
        "not a file name".to_string()
    } else if !parent.is_dir() {
        format!(
            "folder {} does not exist (create it first)",
            parent.display()
        )
    } else {
        return Ok(());
    };
    Err(UsageError(format!(
        "--radio-log {}: {why}; nothing was written",
        log.display()
    )))
}

/// `supervisor run`: the exit code (0 completed, 1 error or medium died, 130
/// interrupted); bad input is a [`UsageError`].
pub fn main(args: &RunArgs, stop: &AtomicBool) -> Result<u8> {
    let s = resolve(args)?;
    if !s.hosts.is_empty() {
        // Credentials that would fail at a host fail here first, naming the file.
        if let Some(k) = &s.keys {
            crate::hosts::keys::Credentials::load(k, crate::hosts::keys::SUPERVISOR, "--keys")?;
        }
        if let Some(f) = &s.secret_file {
            crate::hosts::protocol::Secret::read(f, "--secret-file")?;
        }
    }
    if let Some(r) = &args.record {
        crate::observe::record::check_record_path(r, s.out.as_deref())?;
    }
    if let Some(log) = &s.radio_log {
        check_radio_log_path(log)?;
    }
    // Before anything is written: a fleet the machine cannot hold is bad input, and so
    // is a busy `--serve` port.
    crate::fleet::limits::check(&s, &crate::fleet::limits::Limits::here())?;
    let bound = match args.serve {
        Some(addr) => Some(crate::view::server::bind(addr, "--serve")?),
        None => None,
    };
    // Tried before anything is written; held again for the run by `execute_with`.
    drop(hold_cpu_latency(&s)?);
    let dir = prepare_out(&s)?;
    // The browser view reads the run's recording, so serving implies one.
    let own_recording = crate::observe::run_dir::RunDir::new(&dir).recording();
    let record = match (&args.record, args.serve) {
        (Some(r), _) => Some(r.as_path()),
        (None, Some(_)) => Some(own_recording.as_path()),
        (None, None) => None,
    };
    let o = execute_with(
        &s,
        &dir,
        args.bin_dir.as_deref(),
        stop,
        record,
        args.watch,
        bound,
    )?;
    say!("{}", describe(&o));
    Ok(o.exit_code)
}

/// The scenario's `cpu_latency_us`, held (bad input when this process cannot).
fn hold_cpu_latency(s: &Scenario) -> Result<Option<shared::cpu_latency::CpuLatency>> {
    s.cpu_latency_us
        .map(shared::cpu_latency::CpuLatency::hold)
        .transpose()
        .map_err(|e| crate::usage::UsageError(format!("--cpu-latency-us: {e}")).into())
}

/// Serves exactly the run folder `dir`, and says where to look.
fn start_server(dir: &Path, bound: Bound) -> Result<crate::view::server::Server> {
    let runs = Runs::single(dir).with_context(|| format!("--out {}", dir.display()))?;
    let addr = bound.addr;
    let server = crate::view::server::Server::start(runs, bound, &[])?;
    if let Some(w) = crate::view::server::exposure_warning(addr, "this run") {
        eprintln!("{w}");
    }
    let id = dir
        .file_name()
        .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
    say!(
        "live view: http://{}/runs/{id} (served until the run ends)",
        server.addr
    );
    Ok(server)
}

/// What a finished run tells the caller.
#[derive(Debug)]
pub struct RunOutcome {
    /// The output folder.
    pub dir: PathBuf,
    /// The summary written.
    pub summary: Summary,
    /// The process exit code.
    pub exit_code: u8,
}

/// Runs a validated scenario into a prepared folder.
pub fn execute(
    s: &Scenario,
    dir: &Path,
    bin_dir: Option<&Path>,
    stop: &AtomicBool,
) -> Result<RunOutcome> {
    execute_with(s, dir, bin_dir, stop, None, false, None)
}

/// [`execute`], also recording the run to `record` (or, for `watch`, to
/// `DIR/recording.swarm`), showing the live view while it runs, and serving the run to a
/// browser on `serve` (which needs `record`).
///
/// The run folder is locked ([`RunFolderLock`]) from before its first file to the end:
/// readers (`serve`) see the run as running exactly while the lock is held.
pub fn execute_with(
    s: &Scenario,
    dir: &Path,
    bin_dir: Option<&Path>,
    stop: &AtomicBool,
    record: Option<&Path>,
    watch: bool,
    serve: Option<Bound>,
) -> Result<RunOutcome> {
    // Held until the run's end, its children's included (dropped last but one).
    let _cpu_latency = hold_cpu_latency(s)?;
    let _lock = RunFolderLock::take(dir)
        .with_context(|| format!("locking the run folder {}", dir.display()))?;
    std::fs::write(
        crate::observe::run_dir::RunDir::new(dir).scenario(),
        toml::to_string(s).context("serialising scenario")?,
    )
    .context("writing scenario.toml")?;
    let initial = place(s);
    let mut rec = Recorder::new(dir, s)?;
    let mut stats = ProcessStats::default();
    let mut events = EventLog::create(dir)?;
    events.name_hosts(s);
    let recording = if record.is_some() || watch {
        Some(crate::observe::record::Recording::create_for_run(
            dir, record, s,
        )?)
    } else {
        None
    };
    let _server = match serve {
        Some(b) => Some(start_server(dir, b)?),
        None => None,
    };
    let view = match (&recording, watch) {
        (Some(r), true) => Some(crate::observe::watch::LiveView::start(
            r.path(),
            format!("run {}", dir.display()),
        )?),
        _ => None,
    };
    let trace_dir = match (&s.trace, s.transport) {
        (Some(_), Transport::Iceoryx2 | Transport::Inproc) => {
            let d = crate::observe::timeline::dir_of(dir);
            std::fs::create_dir_all(&d).with_context(|| format!("creating {}", d.display()))?;
            Some(d)
        }
        _ => None,
    };
    let mut sink = crate::observe::record::Tee::new(&mut rec, recording);
    let ending = match s.transport {
        Transport::Inproc => {
            // The in-process engine's events count from within a few µs of this.
            stats.started_ns = crate::observe::timeline::monotonic_ns();
            run_inproc(
                s,
                &initial,
                &mut sink,
                stop,
                &mut events,
                trace_dir.as_deref(),
            )
        }
        Transport::Iceoryx2 => Binaries::locate(bin_dir, s).and_then(|b| {
            let outlets = Outlets {
                sink: &mut sink,
                events: &mut events,
                stats: &mut stats,
            };
            run_processes(s, &initial, &b, trace_dir.as_deref(), stop, outlets)
        }),
        Transport::Matrix => crate::engines::matrix_run::run_matrix(s, &initial, &mut sink, stop),
    };
    let recording = sink.into_recording();
    if let (Some(d), Some(file)) = (&trace_dir, &s.trace) {
        write_trace(s, d, file, &events, stats.started_ns);
    }
    let (reason, detail, code) = match &ending {
        Ok(Ending::Completed) => (Reason::Completed, None, 0),
        Ok(Ending::Interrupted) => (Reason::Interrupted, None, 130),
        Ok(Ending::MediumDied(d)) => (Reason::MediumDied, Some(d.clone()), 1),
        Ok(Ending::SharedMemoryDamaged(d)) => (Reason::SharedMemoryDamaged, Some(d.clone()), 1),
        Err(e) => (Reason::Error, Some(format!("{e:#}")), 1),
    };
    let outcome = Outcome {
        reason,
        detail,
        r#final: rec.last(),
        ticks_recorded: rec.rows(),
        wall_seconds: rec.wall_seconds(),
        ticks_per_second: None,
        startup_seconds: stats.startup_seconds,
        cpu: stats.cpu,
        cpus: std::mem::take(&mut stats.cpus),
        events: events
            .counts()
            .iter()
            .map(|(k, v)| (k.to_string(), *v))
            .collect(),
        detection: crate::observe::output::Detection::from(
            &stats.detection_ticks,
            &stats.detection_seconds,
        ),
        invalid_snapshots: stats.invalid_snapshots,
        recovery: rec.recovery(events.events()),
        hosts: std::mem::take(&mut stats.hosts),
    };
    let summary = rec.summary(s, outcome);
    if let Err(w) = summary.write(dir) {
        // Say what ended the run too, not only that the summary could not follow it.
        return Err(match &summary.detail {
            Some(d) if summary.reason == Reason::Error => anyhow::anyhow!("{d}; then {w:#}"),
            _ => w,
        });
    }
    if let Some(mut r) = recording {
        for e in events.events() {
            if let Err(err) = r.event(e) {
                tracing::error!("recording: {err:#}");
                break;
            }
        }
        if let Err(err) = r.finish(&summary) {
            tracing::error!("recording: {err:#}");
        }
    }
    if let Some(v) = view {
        // The user closes the view (q); the summary prints after. A run stopped by a
        // signal closes it: nobody may be there to press q.
        if stop.load(std::sync::atomic::Ordering::Relaxed) {
            v.close();
        }
        v.wait()?;
    }
    Ok(RunOutcome {
        dir: dir.to_path_buf(),
        summary,
        exit_code: code,
    })
}

/// Merges the run's timeline into `file` and removes the processes' own files; a trace
/// that cannot be written is said, and the run's other files stand.
fn write_trace(s: &Scenario, d: &Path, file: &Path, events: &EventLog, started_ns: u64) {
    use crate::observe::timeline;
    match timeline::merge(s, d, events.events(), started_ns, file) {
        Ok(m) => {
            for w in timeline::warnings(&m, s) {
                eprintln!("{w}");
            }
            tracing::info!(events = m.events, robots = m.robots, "trace written");
            let _ = std::fs::remove_dir_all(d);
        }
        Err(e) => eprintln!(
            "trace: cannot write {}: {e:#} (the processes' own files stay in {})",
            file.display(),
            d.display()
        ),
    }
}

/// One line per fact, for the terminal.
pub fn describe(o: &RunOutcome) -> String {
    let s = &o.summary;
    // A run that never ticked has no swarm to describe: what stopped it, and where.
    if s.ticks_recorded == 0 && s.reason == Reason::Error {
        return format!(
            "{} robots, {} steps: did not start: {}\n  details in {}",
            s.robots,
            s.steps,
            s.detail.as_deref().unwrap_or("an error"),
            o.dir.display()
        );
    }
    let f = s.r#final.unwrap_or_default();
    let mut out = format!(
        "{} robots, {} steps, {} over {}{}, seed {}: {}\n  final tick {}: alive {}, connected {}, sub-swarms {}, distance {:.3}\n  {:.0} ticks/s over {:.2} s wall; {} deadline misses; {} invalid samples\n  results in {}",
        s.robots, s.steps, s.algorithm, s.transport, if s.scenario.timing == shared::scenario::Timing::Async { " (async)" } else { "" }, s.seed, s.reason, f.tick, f.alive, f.connected, f.subswarms, f.distance, s.ticks_per_second, s.wall_seconds, s.deadline_misses, s.invalid_samples.action + s.invalid_samples.snapshot + s.invalid_samples.network.unwrap_or(0), o.dir.display()
    );
    if let Some(d) = &s.detail {
        out.push_str(&format!("\n  {d}"));
    }
    // The definitions go before the last line: the summary ends with the results folder.
    let defs = format!(
        "\n  connected: robots with at least α = {} neighbours within r = {}\n  sub-swarms: groups of robots linked by chains within r; an isolated robot counts as one\n  distance: how far the swarm's centroid moved from tick 0, in the units of r",
        s.scenario.alpha, s.scenario.radius
    );
    let at = out.find("\n  results in ").unwrap_or(out.len());
    out.insert_str(at, &defs);
    out
}
