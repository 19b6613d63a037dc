//! The iceoryx2 transport: one `radio-medium` and N `robot-agent` processes.
//!
//! The supervisor starts the medium (scenario and layout on its stdin) and the robots as
//! the medium says their services are made (`MADE <n>`), and after its `READY` its
//! snapshot [`relay`](crate::fleet::relay) (the one process of the supervisor's that maps
//! the run's shared memory, so damage to it cannot crash this one) and the rest of the
//! robots, then consumes the truth snapshots, acknowledging them so
//! the medium never runs too far ahead (with a fault schedule it runs in step, so faults
//! land on their tick). It injects faults, logs deaths, watches the medium, and stops on
//! SIGINT/SIGTERM. SIGCHLD wakes it, so a dead child is reaped at once (an unreaped
//! zombie's iceoryx2 node would never look dead). On the way out, however the run ends,
//! it stops and reaps every child and removes the run's iceoryx2 files.
//!
//! A robot whose controller raised exits with [`CONTROLLER_ERROR_EXIT`] after writing
//! its traceback to the run's `logs/`; when it is reaped the supervisor logs a
//! `controller-error` event with the traceback's last line, and the death the medium
//! then detects has the cause `controller-error`.

use crate::children::fork_server::ForkServer;
use crate::children::logs::RobotLogs;
use crate::children::process::{child_command, reap_all, robot_command, RunGroup, Tracked};
use crate::fleet::affinity::CpuPlan;
use crate::fleet::faults::{FaultInjector, FleetControl};
use crate::fleet::limits;
use crate::fleet::relay::{Message, Relay, DRAIN};
use crate::hosts::remote::{HostEvent, Remote};
use crate::observe::events::{Event, EventKind, EventLog};
use crate::observe::output::HostReport;
use crate::observe::sink::{Ending, TickSink};
use crate::scenario::Binaries;
use anyhow::{bail, Context, Result};
use nix::sys::signal::Signal;
use radio_medium::process::{MediumInput, MAX_ACK_WINDOW};
use robot_agent::process::{traceback_path, CONTROLLER_ERROR_EXIT};
use shared::controller_config::ControllerConfig;
use shared::ipc;
use shared::scenario::Scenario;
use std::io::{BufRead, BufReader, Write};
use std::path::PathBuf;
use std::process::Stdio;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Bound on one wait for snapshots; on each timeout the supervisor checks its children.
const WAKE_BOUND: Duration = Duration::from_millis(50);

/// What the multi-process run reports besides the ticks.
#[derive(Debug, Default)]
pub struct ProcessStats {
    /// Spawn of the medium to the first snapshot, s.
    pub startup_seconds: f64,
    /// Snapshots dropped as invalid.
    pub invalid_snapshots: u64,
    /// The CPU the medium and robots were kept on, if they were.
    pub cpu: Option<usize>,
    /// The CPUs a split run's robots were dealt round (empty unless split).
    pub cpus: Vec<usize>,
    /// The run's iceoryx2 prefix.
    pub prefix: String,
    /// Pids of the medium and the robots, in that order (respawns appended).
    pub pids: Vec<u32>,
    /// Detection latency of injected kills, ticks.
    pub detection_ticks: Vec<u64>,
    /// Detection latency of injected kills, s.
    pub detection_seconds: Vec<f64>,
    /// The remote hosts of the run.
    pub hosts: Vec<HostReport>,
    /// `CLOCK_MONOTONIC` when the run started (events' `wall_seconds` count from it), ns.
    pub started_ns: u64,
}

/// The event of robot `id`'s controller failing at `tick` (the tick before `expected`
/// when its traceback does not say).
fn controller_error(
    id: u32,
    tick: Option<u64>,
    expected: u64,
    t_start: Instant,
    last_line: String,
) -> Event {
    Event {
        tick: tick.unwrap_or(expected.saturating_sub(1)),
        wall_seconds: t_start.elapsed().as_secs_f64(),
        robot: Some(id),
        kind: EventKind::ControllerError,
        cause: last_line,
    }
}

/// The tick a traceback says its controller raised at, and its last line.
fn traceback_summary(text: &str) -> (Option<u64>, String) {
    let tick = text
        .lines()
        .rev()
        .find_map(|l| l.split_once("controller error at tick ")?.1.parse().ok());
    let last = text
        .lines()
        .rev()
        .find(|l| !l.trim().is_empty())
        .map_or_else(
            || "the controller raised (no traceback written)".into(),
            str::to_string,
        );
    (tick, last)
}

fn raise_fd_limit(s: &Scenario) {
    // A publisher keeps one fd per subscriber connection; give the fleet room (the
    // children inherit the limit).
    use nix::sys::resource::{getrlimit, setrlimit, Resource};
    if let Ok((soft, hard)) = getrlimit(Resource::RLIMIT_NOFILE) {
        // This process holds one pipe per robot (its log).
        let want = (limits::Needs::of_scenario(s).medium_fds + 1024)
            .max(u64::from(s.robots) + 1024)
            .min(hard);
        if soft < want {
            let _ = setrlimit(Resource::RLIMIT_NOFILE, want, hard);
        }
    }
}

/// The robot processes, by id.
struct Fleet<'a> {
    bins: &'a Binaries,
    prefix: &'a str,
    scenario: &'a Scenario,
    robots: Vec<Tracked>,
    /// Processes replaced by a respawn, still to be reaped.
    retired: Vec<Tracked>,
    pids: Vec<u32>,
    cpus: CpuPlan,
    /// The run's log folder, where the robots' output and tracebacks go.
    log_dir: Option<PathBuf>,
    /// The keeper of the robots' logs.
    logs: Option<RobotLogs>,
    /// What every process of the run joins.
    group: &'a RunGroup,
    /// Pids whose controller error was already logged.
    reported: std::collections::BTreeSet<u32>,
    /// Robots `0..local` run here; the rest on the remote hosts.
    local: u32,
    /// The remote hosts, in the scenario's order.
    remotes: Vec<Remote>,
    /// Where traced processes write their timelines, when the run is traced.
    trace_dir: Option<&'a std::path::Path>,
    /// The run's fork server, when robots with a Rust controller are forked from it.
    forks: Option<ForkServer>,
    /// Whether the log said that Python robots are exec'd all the same.
    said_python: bool,
}

impl Fleet<'_> {
    /// Starts the run's fork server when the scenario's `spawn` is `fork` and some local
    /// robot has a Rust controller; it loads while the relay starts.
    fn start_fork_server(&mut self) -> Result<()> {
        if !crate::children::fork_server::wanted(self.scenario, 0..self.local) {
            return Ok(());
        }
        let log = self.log_dir.as_ref().map(|d| d.join("fork-server.log"));
        let f = ForkServer::start(&self.bins.robot, self.prefix, self.group, log.as_deref())?;
        self.cpus.apply(f.process.pid());
        self.pids.push(f.process.pid());
        self.forks = Some(f);
        Ok(())
    }

    /// The fork server, if there is one that can serve: a robot binary (`--bin-dir`) not
    /// built on `robot_agent::cli` cannot, and its robots are exec'd.
    fn server(&mut self) -> Option<&ForkServer> {
        crate::children::fork_server::serving(&mut self.forks, &self.bins.robot)
    }

    /// Starts robots `ids`: those with a Rust controller forked from the fork server (all
    /// asked at once), the rest one exec each.
    fn spawn_all(&mut self, ids: std::ops::Range<u32>) -> Result<Vec<Tracked>> {
        let cfgs: Vec<ControllerConfig> = ids
            .map(|i| ControllerConfig::for_robot(self.scenario, i))
            .collect();
        let mut out: Vec<Option<Tracked>> = (0..cfgs.len()).map(|_| None).collect();
        let forked: Vec<usize> = (0..cfgs.len())
            .filter(|&k| crate::children::fork_server::forkable(&cfgs[k]))
            .collect();
        if !self.said_python && forked.len() < cfgs.len() && self.forks.is_some() {
            self.said_python = true;
            tracing::info!("Python robots are exec'd (an interpreter is not forked)");
        }
        if !forked.is_empty() && self.server().is_some() {
            let (scenario, trace_dir, logs) = (self.scenario, self.trace_dir, self.logs.as_ref());
            let asks = forked.iter().map(|&k| {
                let cfg = &cfgs[k];
                let trace = crate::observe::timeline::robot_out(scenario, trace_dir, cfg.id);
                crate::children::fork_server::ask(cfg, trace, logs)
            });
            let f = self.forks.as_ref().context("the fork server")?;
            let pids = f.spawn(asks)?;
            let exits = f.exits();
            for (&k, pid) in forked.iter().zip(pids) {
                self.cpus.apply_robot(pid, cfgs[k].id);
                self.pids.push(pid);
                out[k] = Some(Tracked::forked(pid, Arc::clone(&exits)));
            }
        }
        for (k, cfg) in cfgs.iter().enumerate() {
            if out[k].is_none() {
                out[k] = Some(self.exec(cfg)?);
            }
        }
        Ok(out.into_iter().flatten().collect())
    }

    fn spawn(&mut self, id: u32) -> Result<Tracked> {
        self.spawn_all(id..id + 1)?
            .pop()
            .context("no robot started")
    }

    fn exec(&mut self, cfg: &ControllerConfig) -> Result<Tracked> {
        let id = cfg.id;
        let bin = self.bins.robot_for(&cfg.algorithm);
        let mut c = robot_command(bin, self.prefix, cfg, self.group, self.logs.as_ref())?;
        let trace = crate::observe::timeline::robot_out(self.scenario, self.trace_dir, id);
        crate::children::process::trace_args(&mut c, trace.as_ref());
        let child = c
            .spawn()
            .with_context(|| format!("starting robot {id} ({})", bin.display()))?;
        self.cpus.apply_robot(child.id(), id);
        self.pids.push(child.id());
        Ok(Tracked::new(child))
    }

    /// Robots whose process exited after its controller raised, not yet reported: the
    /// id, the tick it raised at (if its traceback says) and the traceback's last line.
    fn controller_errors(&mut self) -> Vec<(u32, Option<u64>, String)> {
        let mut out = vec![];
        for (id, r) in self.robots.iter().enumerate() {
            let failed = r
                .status
                .is_some_and(|st| st.code() == Some(i32::from(CONTROLLER_ERROR_EXIT)));
            if failed && self.reported.insert(r.pid()) {
                let text = self.keep_traceback(id as u32).unwrap_or_default();
                let (tick, last) = traceback_summary(&text);
                out.push((id as u32, tick, last));
            }
        }
        out
    }

    /// The traceback robot `id` wrote last to its log, kept in its traceback file too.
    fn keep_traceback(&self, id: u32) -> Option<String> {
        self.logs
            .as_ref()?
            .take_traceback(id, Duration::from_secs(2))
    }

    /// The tick remote robot `id`'s controller raised at and the traceback's last line,
    /// from the file its bridge wrote in the run's logs.
    fn remote_traceback(&self, id: u32) -> (Option<u64>, String) {
        let text = self
            .log_dir
            .as_ref()
            .and_then(|d| std::fs::read_to_string(traceback_path(d, id)).ok())
            .unwrap_or_default();
        traceback_summary(&text)
    }

    fn reap(&mut self) {
        self.robots
            .iter_mut()
            .chain(self.retired.iter_mut())
            .for_each(|r| {
                r.poll();
            });
    }
}

impl Fleet<'_> {
    /// The remote host of robot `id`, if it is not local.
    fn remote(&mut self, id: u32) -> Option<&mut Remote> {
        self.remotes.iter_mut().find(|r| r.ids.contains(&id))
    }
}

impl FleetControl for Fleet<'_> {
    fn kill(&mut self, id: u32) {
        match self.remote(id) {
            Some(r) => r.order("kill", id),
            None => self.robots[id as usize].signal(Signal::SIGKILL),
        }
    }
    fn pause(&mut self, id: u32) {
        match self.remote(id) {
            Some(r) => r.order("pause", id),
            None => self.robots[id as usize].signal(Signal::SIGSTOP),
        }
    }
    fn resume(&mut self, id: u32) {
        match self.remote(id) {
            Some(r) => r.order("resume", id),
            None => self.robots[id as usize].signal(Signal::SIGCONT),
        }
    }
    fn respawn(&mut self, id: u32) -> Result<()> {
        if let Some(r) = self.remote(id) {
            r.order("respawn", id);
            return Ok(());
        }
        // The medium may have declared a frozen but running robot dead (async liveness):
        // end and reap the old process first, or the two fight over the ports.
        let old = &mut self.robots[id as usize];
        old.signal(Signal::SIGKILL);
        reap_all(std::slice::from_mut(old), Duration::from_secs(1));
        let fresh = self.spawn(id)?;
        let old = std::mem::replace(&mut self.robots[id as usize], fresh);
        self.retired.push(old);
        Ok(())
    }
    fn exited(&mut self, id: u32) -> bool {
        // A remote robot's end is seen by the medium through its stand-in.
        id < self.local && self.robots[id as usize].poll()
    }
}

/// A run's processes, torn down when this goes out of scope however the run ended (a
/// panic included): the medium first (it stops the robots), then the relay, the robots
/// and their predecessors, then whatever is left in the run's group; then the run's
/// files go.
struct Live<'a> {
    prefix: String,
    medium: Option<Tracked>,
    relay: Option<Relay>,
    fleet: Fleet<'a>,
}

impl Drop for Live<'_> {
    fn drop(&mut self) {
        let t0 = Instant::now();
        let step =
            |what: &str| tracing::debug!(ms = t0.elapsed().as_millis() as u64, "teardown: {what}");
        if let Some(m) = self.medium.as_mut() {
            // A medium stopped from outside must be resumed to act on SIGTERM.
            m.signal(Signal::SIGTERM);
            m.signal(Signal::SIGCONT);
            reap_all(std::slice::from_mut(m), Duration::from_secs(3));
        }
        step("medium reaped");
        for r in self.fleet.remotes.iter_mut() {
            r.finish(Duration::from_secs(5));
        }
        if let Some(r) = self.relay.as_mut() {
            r.close();
            r.process.signal(Signal::SIGTERM);
        }
        for r in self.fleet.robots.iter_mut() {
            // A paused robot must be resumed to act on SIGTERM.
            r.signal(Signal::SIGTERM);
            r.signal(Signal::SIGCONT);
        }
        if let Some(r) = self.relay.as_mut() {
            reap_all(std::slice::from_mut(&mut r.process), Duration::from_secs(1));
        }
        step("relay reaped");
        reap_all(&mut self.fleet.robots, Duration::from_secs(2));
        reap_all(&mut self.fleet.retired, Duration::from_secs(1));
        step("robots reaped");
        // After its robots: it kills and reaps any left.
        if let Some(f) = self.fleet.forks.as_mut() {
            f.close();
        }
        step("fork server closed");
        self.fleet.group.end();
        step("group ended");
        // Every writer is gone: what the pipes hold reaches the files.
        drop(self.fleet.logs.take());
        step("logs closed");
        radio_medium::cleanup::remove_run_files(&self.prefix);
        step("files removed");
    }
}

/// Where [`run_processes`] writes what the run did: its ticks, its events, its figures.
pub struct Outlets<'a> {
    /// Each tick's snapshot.
    pub sink: &'a mut dyn TickSink,
    /// The run's events.
    pub events: &'a mut EventLog,
    /// What it reports besides the ticks.
    pub stats: &'a mut ProcessStats,
}

/// Runs `s` as real processes.
pub fn run_processes(
    s: &Scenario,
    initial: &[(f64, f64, f64)],
    bins: &Binaries,
    trace_dir: Option<&std::path::Path>,
    stop: &AtomicBool,
    outlets: Outlets,
) -> Result<Ending> {
    let Outlets {
        sink,
        events,
        stats,
    } = outlets;
    limits::check(s, &limits::Limits::here())?;
    raise_fd_limit(s);
    radio_medium::cleanup::sweep_stale_runs();
    let prefix = ipc::run_prefix(std::process::id(), rand::random::<u32>());
    stats.prefix = prefix.clone();
    // Before any file of the run exists: the run is alive while this lock is held.
    let lock = radio_medium::cleanup::RunLock::create(&prefix)
        .with_context(|| format!("creating the run's owner lock for {prefix}"))?;
    let cpus = CpuPlan::for_scenario(s);
    stats.cpu = cpus.cpu();
    stats.cpus = cpus.split_cpus().to_vec();
    let group = RunGroup::create(&prefix);
    let log_dir = events.log_dir();
    let logs = match &log_dir {
        Some(d) => Some(
            RobotLogs::start(d)
                .with_context(|| format!("starting the robots' logs in {}", d.display()))?,
        ),
        None => None,
    };
    let mut live = Live {
        prefix: prefix.clone(),
        medium: None,
        relay: None,
        fleet: Fleet {
            bins,
            prefix: &prefix,
            scenario: s,
            robots: vec![],
            retired: vec![],
            pids: vec![],
            cpus,
            log_dir,
            logs,
            group: &group,
            reported: Default::default(),
            local: s.robots - s.host_ids().iter().map(|r| r.len() as u32).sum::<u32>(),
            remotes: vec![],
            trace_dir,
            forks: None,
            said_python: false,
        },
    };
    // A panic still ends in a summary (reason `error`) and a teardown.
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        drive(s, initial, sink, events, stop, stats, &mut live)
    }))
    .unwrap_or_else(|p| {
        let what = p
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| p.downcast_ref::<String>().cloned())
            .unwrap_or_default();
        Err(anyhow::anyhow!("internal error: panic: {what}"))
    });
    stats.pids.extend(live.fleet.pids.iter().copied());
    if let Some(m) = live.medium.as_mut() {
        m.signal(Signal::SIGTERM);
        m.signal(Signal::SIGCONT);
        reap_all(std::slice::from_mut(m), Duration::from_secs(3));
    }
    for r in live.fleet.remotes.iter_mut() {
        r.finish(Duration::from_secs(5));
        stats.hosts.push(r.report.clone());
    }
    drop(live);
    drop(lock);
    result
}

/// How a relay that closed its pipe ended, for the summary.
fn relay_death(relay: &mut Relay, after_tick: i64) -> String {
    reap_all(
        std::slice::from_mut(&mut relay.process),
        Duration::from_secs(1),
    );
    let how = match relay.process.status {
        Some(st) => match std::os::unix::process::ExitStatusExt::signal(&st) {
            Some(sig) => format!(
                "was killed by {}",
                Signal::try_from(sig).map_or(format!("signal {sig}"), |s| s.to_string())
            ),
            None => format!("exited with {st}"),
        },
        None => "closed its pipe".into(),
    };
    format!(
        "the supervisor's snapshot relay (the process that maps the run's shared memory) {how} after tick {after_tick}: a file of the run in /dev/shm was truncated or overwritten by another process"
    )
}

fn drive(
    s: &Scenario,
    initial: &[(f64, f64, f64)],
    sink: &mut dyn TickSink,
    events: &mut EventLog,
    stop: &AtomicBool,
    stats: &mut ProcessStats,
    live: &mut Live,
) -> Result<Ending> {
    let t_start = Instant::now();
    stats.started_ns = crate::observe::timeline::monotonic_ns();
    // A respawned robot that has not said hello within the liveness limit is dead.
    // The medium's radio faults, followed here as it follows them, for their events.
    let mut radio = radio_medium::MediumParams::from_scenario(s);
    let clock_steps = s.faults.clock_steps(s.seed, s.robots);
    let mut injector = FaultInjector::new(
        s.faults.expanded(),
        s.seed,
        s.robots,
        s.asynchronous.liveness_ms / 1000.0,
    );
    let ack_window = if injector.active() { 1 } else { MAX_ACK_WINDOW };
    // SIGCHLD interrupts the wait below, so deaths are reaped without delay.
    let child_exited = Arc::new(AtomicBool::new(false));
    signal_hook::flag::register(signal_hook::consts::SIGCHLD, Arc::clone(&child_exited))
        .context("SIGCHLD handler")?;

    let fleet = &mut live.fleet;
    let mut cmd = child_command(&fleet.bins.medium, fleet.prefix);
    cmd.stdin(Stdio::piped()).stdout(Stdio::piped());
    fleet.group.enrol(&mut cmd);
    let mut child = cmd
        .spawn()
        .with_context(|| format!("starting {}", fleet.bins.medium.display()))?;
    let input = serde_json::to_vec(&MediumInput {
        scenario: s.clone(),
        initial: initial.to_vec(),
        ack_window,
        trace: crate::observe::timeline::medium_out(s, fleet.trace_dir),
    })?;
    let mut stdin = child.stdin.take().context("medium stdin")?;
    let stdout = child.stdout.take().context("medium stdout")?;
    fleet.cpus.apply(child.id());
    stats.pids.push(child.id());
    live.medium = Some(Tracked::new(child));
    stdin
        .write_all(&input)
        .context("sending the scenario to the medium")?;
    drop(stdin);
    // It loads while the medium makes the run's files: it opens none of them.
    fleet.start_fork_server()?;
    // Robots start as the medium says their services are made (`MADE <n>`: robots
    // `0..n`), while it makes the rest: a robot opens only its own services, the
    // doorbell and the lives, which come first.
    let ms = |t: Instant| t.elapsed().as_millis() as u64;
    let mut out = BufReader::new(stdout);
    let mut line = String::new();
    let mut started = 0;
    loop {
        line.clear();
        out.read_line(&mut line).context("waiting for the medium")?;
        let said = line.trim();
        if said == "READY" {
            break;
        }
        let Some(made) = said
            .strip_prefix("MADE ")
            .and_then(|n| n.parse::<u32>().ok())
        else {
            bail!("the medium exited before it was ready (see its message above)");
        };
        let upto = made.min(fleet.local);
        if upto > started {
            let batch = fleet.spawn_all(started..upto)?;
            fleet.robots.extend(batch);
            started = upto;
        }
    }
    drop(out);
    tracing::info!(ms = ms(t_start), started, "medium ready");

    // Everything in shared memory goes through the relay; this process maps none of it.
    let creation = ipc::config(fleet.prefix)
        .map_err(anyhow::Error::msg)?
        .global
        .creation_timeout;
    let relay = live
        .relay
        .insert(Relay::start(fleet.prefix, s.robots, 2 * creation)?);
    stats.pids.push(relay.process.pid());

    if !s.hosts.is_empty() {
        let run = fleet.prefix.trim_end_matches('_').to_string();
        for (h, ids) in s.hosts.iter().zip(s.host_ids()) {
            let r = Remote::start(
                s,
                h,
                ids,
                fleet.prefix,
                &run,
                fleet.log_dir.as_deref(),
                fleet.trace_dir,
            )?;
            stats.pids.push(r.pid());
            fleet.remotes.push(r);
        }
    }
    let rest = fleet.spawn_all(started..fleet.local)?;
    fleet.robots.extend(rest);
    tracing::info!(robots = fleet.local, ms = ms(t_start), "robots started");

    let mut expected = 0u64;
    let mut first = true;
    loop {
        // An interrupted wait (SIGCHLD, SIGINT) is fine: the flags are checked below.
        relay.fill(WAKE_BOUND)?;
        if child_exited.swap(false, Ordering::Relaxed) {
            fleet.reap();
            for (id, tick, last_line) in fleet.controller_errors() {
                injector.note_controller_error(id);
                events.push(controller_error(id, tick, expected, t_start, last_line))?;
            }
        }
        let mut remote_errors = vec![];
        for r in fleet.remotes.iter_mut() {
            for e in r.poll() {
                match e {
                    HostEvent::Lost => {
                        tracing::warn!(host = %r.report.name, "host lost: its robots are dead");
                        r.ids.clone().for_each(|id| injector.note_host_lost(id));
                    }
                    HostEvent::ControllerError(id) => remote_errors.push(id),
                    HostEvent::Dead(_) => {}
                }
            }
        }
        for id in remote_errors {
            let (tick, last_line) = fleet.remote_traceback(id);
            injector.note_controller_error(id);
            events.push(controller_error(id, tick, expected, t_start, last_line))?;
        }
        let mut got_any = false;
        while let Some(m) = relay.next(s.robots)? {
            let Message::Snapshot(h, truth) = m else {
                continue;
            };
            if h.tick != expected
                || truth.len() != s.robots as usize
                || truth.iter().any(|t| t.validate().is_err())
            {
                stats.invalid_snapshots += 1;
                tracing::warn!(tick = h.tick, expected, "dropping invalid snapshot");
                continue;
            }
            if first {
                stats.startup_seconds = t_start.elapsed().as_secs_f64();
                first = false;
            }
            sink.tick(&h, &truth)?;
            radio.faults_at(h.tick, || &truth[..]);
            // The robot jumps its own clock; the event is logged at its tick.
            for &(id, _, ms) in clock_steps.iter().filter(|c| c.1 == h.tick) {
                events.push(crate::observe::events::Event {
                    tick: h.tick,
                    wall_seconds: t_start.elapsed().as_secs_f64(),
                    robot: Some(id),
                    kind: crate::observe::events::EventKind::ClockStep,
                    cause: format!("schedule, {ms} ms"),
                })?;
            }
            crate::observe::events::radio_fault_events(
                &radio.radio_faults,
                h.tick,
                t_start.elapsed().as_secs_f64(),
                events,
            )?;
            injector.on_tick(
                h.tick,
                &truth,
                t_start.elapsed().as_secs_f64(),
                fleet,
                events,
            )?;
            got_any = true;
            expected += 1;
            if h.last == 1 {
                relay.ack(h.tick);
                stats.detection_ticks = injector.detection_ticks.clone();
                stats.detection_seconds = injector.detection_seconds.clone();
                return Ok(Ending::Completed);
            }
            if ack_window == 1 {
                break;
            }
        }
        if got_any {
            relay.ack(expected - 1);
        }
        stats.detection_ticks = injector.detection_ticks.clone();
        stats.detection_seconds = injector.detection_seconds.clone();
        if stop.load(Ordering::Relaxed) {
            return Ok(Ending::Interrupted);
        }
        if relay.closed() {
            // Whatever it managed to pass on was taken above.
            let detail = relay_death(relay, expected as i64 - 1);
            return Ok(Ending::SharedMemoryDamaged(detail));
        }
        // Robots are reaped only after a SIGCHLD (above); polling 1,000 of them every
        // snapshot cost a waitpid each.
        if let Some(m) = live.medium.as_mut() {
            if m.poll() {
                // Take what it published before it died. A medium that ended normally
                // exits right after its last snapshot, which may still be on its way.
                let mut completed = false;
                if relay.ack(DRAIN) {
                    let t0 = Instant::now();
                    'drain: while t0.elapsed() < Duration::from_secs(1) && relay.fill(WAKE_BOUND)? {
                        while let Some(m) = relay.next(s.robots)? {
                            match m {
                                Message::Drained => break 'drain,
                                Message::Snapshot(h, truth) => {
                                    if h.tick == expected && truth.len() == s.robots as usize {
                                        sink.tick(&h, &truth)?;
                                        expected += 1;
                                        completed |= h.last == 1;
                                    }
                                }
                            }
                        }
                    }
                }
                if completed && m.status.is_some_and(|st| st.success()) {
                    return Ok(Ending::Completed);
                }
                let detail = format!(
                    "radio-medium exited with {} after tick {}",
                    m.status.map_or("?".into(), |s| s.to_string()),
                    expected as i64 - 1
                );
                events.push(Event {
                    tick: expected.saturating_sub(1),
                    wall_seconds: t_start.elapsed().as_secs_f64(),
                    robot: None,
                    kind: EventKind::MediumDeath,
                    cause: detail.clone(),
                })?;
                return Ok(Ending::MediumDied(detail));
            }
        }
    }
}
