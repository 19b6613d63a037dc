//! The run a host agent serves: its robot processes, its relay, and the deaths it reports.

use super::relay::{Relay, RelayParts};
use crate::children::fork_server::ForkServer;
use crate::children::logs::RobotLogs;
use crate::children::process::{reap_all, robot_command, RunGroup, Tracked};
use crate::hosts::batch::{BatchWriter, CONTROLLER_ERROR, DEAD, DIED, MAX_TRACEBACK};
use crate::hosts::presence::Presence;
use crate::hosts::protocol::{own_cpu_seconds, run_key, Challenge, Reply, RunKey, Start};
use crate::scenario::Binaries;
use anyhow::{anyhow, Context, Result};
use iceoryx2::prelude::*;
use robot_agent::process::CONTROLLER_ERROR_EXIT;
use shared::clock::RobotTiming;
use shared::controller_config::ControllerConfig;
use shared::doorbell::Doorbell;
use shared::ipc;
use shared::scenario::Scenario;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::Duration;
use zenoh::Wait;

/// One robot process of the run.
struct Robot {
    child: Tracked,
    reported: bool,
}

/// Ends `child` (resumed first, so a paused one can act on SIGTERM) within `grace`.
fn stop_child(child: &mut Tracked, grace: Duration) {
    use nix::sys::signal::Signal;
    child.signal(Signal::SIGTERM);
    child.signal(Signal::SIGCONT);
    reap_all(std::slice::from_mut(child), grace);
}

/// The run this host serves.
pub struct HostRun {
    /// Its id.
    pub run: String,
    /// This host's name.
    host: String,
    /// The challenge it was started with.
    pub challenge: Challenge,
    /// The number of the last order obeyed.
    pub seq: u64,
    /// The agent's CPU time when it started, s.
    pub cpu_at_start: f64,
    /// The relay (and its count of invalid messages).
    pub relay: Relay,
    /// The supervisor's side (its bridge's token).
    pub medium: Arc<Presence>,
    scenario: Scenario,
    bins: Binaries,
    logs: PathBuf,
    /// The traced run's own files here (its robots' and the relay's), sent back at its end.
    trace_dir: Option<PathBuf>,
    /// The keeper of the robots' output (`logs/robot-<id>.log`, bounded).
    robot_logs: Option<RobotLogs>,
    /// What every robot of the run joins (its cgroup, or this process as subreaper).
    group: RunGroup,
    robots: BTreeMap<u32, Robot>,
    retired: Vec<Tracked>,
    /// Where robots with a Rust controller are forked from (`spawn = "fork"`), as the
    /// supervisor forks its own: an exec'd robot ticked at 300 against 440-520 ticks/s
    /// forked (200 robots, one host).
    forks: Option<ForkServer>,
    dead_seq: u64,
    /// Link drops already said in the host's log.
    pub link_drops_said: u64,
    threads: Vec<std::thread::JoinHandle<()>>,
    _token: zenoh::liveliness::LivelinessToken,
    _medium_watch: zenoh::pubsub::Subscriber<()>,
    _lives: shared::lives::Lives,
    _lock: radio_medium::cleanup::RunLock,
    /// The run's `cpu_latency_us` on this machine too.
    _cpu_latency: Option<shared::cpu_latency::CpuLatency>,
}

impl HostRun {
    /// Starts run `run` (its challenge and key) as `start` and its checked `plan` say.
    pub fn start(
        host: &str,
        session: &zenoh::Session,
        robot_bin: &Path,
        (run, challenge, key): (&str, Challenge, RunKey),
        start: &Start,
        (scenario, timing): (Scenario, RobotTiming),
    ) -> Result<Self> {
        let python = robot_bin.with_file_name(robot_agent::PYTHON_BINARY);
        if scenario.has_python() && !python.is_file() {
            anyhow::bail!(
                "no {} next to this executable: it runs the scenario's Python controllers",
                python.display()
            );
        }
        let cpu_latency = scenario
            .cpu_latency_us
            .map(shared::cpu_latency::CpuLatency::hold)
            .transpose()
            .context("cpu_latency_us")?;
        radio_medium::cleanup::sweep_stale_runs();
        let prefix = ipc::run_prefix(std::process::id(), rand::random::<u32>());
        let lock = radio_medium::cleanup::RunLock::create(&prefix)
            .with_context(|| format!("creating the run's owner lock for {prefix}"))?;
        let bell = Arc::new(Doorbell::create(&prefix, scenario.robots)?);
        bell.expect(0);
        // Its robots stay in their first life: a respawn here first removes the dead
        // robot's node, and the medium's side binds each life (see the bridge).
        let lives = shared::lives::Lives::create(&prefix, scenario.robots)?;
        let trace_dir = scenario
            .trace
            .is_some()
            .then(|| std::env::temp_dir().join(format!("{prefix}trace")));
        if let Some(d) = &trace_dir {
            std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
        }
        let relay_out = |what| {
            crate::observe::timeline::relay_out(
                &scenario,
                trace_dir.as_deref(),
                "agent",
                host,
                what,
            )
        };
        let trace = [relay_out("frames"), relay_out("actions")];
        let relay = Relay::new(RelayParts {
            session: session.clone(),
            run,
            key,
            prefix: &prefix,
            ids: &start.ids,
            robots: scenario.robots,
            bell,
            timing: timing.timing,
            deadline: Duration::from_millis(scenario.deadline_ms),
            trace,
        });
        let (medium, medium_watch) = Presence::watch(session, run_key(run, "medium"), false)
            .map_err(|e| anyhow!("watching the supervisor's side: {e}"))?;
        let token = session
            .liveliness()
            .declare_token(run_key(run, "host"))
            .wait()
            .map_err(|e| anyhow!("declaring this host's presence: {e}"))?;
        let logs = std::env::temp_dir().join(format!("{prefix}logs"));
        let robot_logs = RobotLogs::start(&logs)
            .with_context(|| format!("starting the robots' logs in {}", logs.display()))?;
        let bins = Binaries {
            medium: robot_bin.with_file_name("radio-medium"),
            robot: robot_bin.to_path_buf(),
            python,
        };
        let group = RunGroup::create(&prefix);
        let forks = crate::children::fork_server::wanted(&scenario, start.ids.iter().copied())
            .then(|| ForkServer::start(&bins.robot, &prefix, &group, None))
            .transpose()?;
        let mut r = Self {
            run: run.into(),
            host: host.into(),
            challenge,
            seq: 0,
            cpu_at_start: own_cpu_seconds(),
            threads: relay.spawn(timing.to_attribute())?,
            relay,
            medium,
            scenario,
            bins,
            group,
            forks,
            logs,
            trace_dir,
            robot_logs: Some(robot_logs),
            robots: BTreeMap::new(),
            retired: vec![],
            dead_seq: 0,
            link_drops_said: 0,
            _token: token,
            _medium_watch: medium_watch,
            _lives: lives,
            _lock: lock,
            _cpu_latency: cpu_latency,
        };
        for &id in &start.ids {
            let child = r.spawn(id)?;
            r.robots.insert(
                id,
                Robot {
                    child,
                    reported: false,
                },
            );
        }
        Ok(r)
    }

    /// Starts robot `id` as the supervisor starts its local robots: forked from the fork
    /// server when it has a Rust controller and the server serves, else the one
    /// [`robot_command`] (its box, its log, the run's group).
    fn spawn(&mut self, id: u32) -> Result<Tracked> {
        let cfg = ControllerConfig::for_robot(&self.scenario, id);
        let trace =
            crate::observe::timeline::robot_out(&self.scenario, self.trace_dir.as_deref(), id);
        if crate::children::fork_server::forkable(&cfg) {
            if let Some(f) =
                crate::children::fork_server::serving(&mut self.forks, &self.bins.robot)
            {
                let ask = crate::children::fork_server::ask(&cfg, trace, self.robot_logs.as_ref());
                let pid = f
                    .spawn([ask])?
                    .pop()
                    .context("the fork server started no robot")?;
                return Ok(Tracked::forked(pid, f.exits()));
            }
        }
        let bin = self.bins.robot_for(&cfg.algorithm);
        let mut c = robot_command(
            bin,
            &self.relay.prefix,
            &cfg,
            &self.group,
            self.robot_logs.as_ref(),
        )?;
        crate::children::process::trace_args(&mut c, trace.as_ref());
        c.spawn()
            .map(Tracked::new)
            .with_context(|| format!("starting robot {id} ({})", bin.display()))
    }

    /// Sends `sig` to robot `id`.
    pub fn signal(&mut self, id: u32, sig: nix::sys::signal::Signal) -> Reply {
        match self.robots.get_mut(&id) {
            Some(r) => {
                r.child.signal(sig);
                Reply::Ok
            }
            None => self.not_here(id),
        }
    }

    fn not_here(&self, id: u32) -> Reply {
        self.relay.invalid.fetch_add(1, Ordering::Relaxed);
        Reply::Refused(format!("robot {id} is not on this host"))
    }

    /// Replaces robot `id` by a fresh process.
    pub fn respawn(&mut self, id: u32) -> Reply {
        let Some(old) = self.robots.remove(&id) else {
            return self.not_here(id);
        };
        let mut child = old.child;
        child.signal(nix::sys::signal::Signal::SIGKILL);
        reap_all(std::slice::from_mut(&mut child), Duration::ZERO);
        remove_dead_nodes(&self.relay.prefix);
        match self.spawn(id) {
            Ok(c) => {
                self.robots.insert(
                    id,
                    Robot {
                        child: c,
                        reported: false,
                    },
                );
                Reply::Ok
            }
            Err(e) => {
                self.retired.push(child);
                Reply::Refused(format!("{e:#}"))
            }
        }
    }

    /// Reaps exited robots and says so on `…/dead`, with the traceback of a controller
    /// that raised.
    pub fn reap_and_report(&mut self) {
        let mut dead = vec![];
        for (id, r) in self.robots.iter_mut() {
            if r.reported {
                continue;
            }
            if let Some(st) = r.child.poll().then_some(r.child.status).flatten() {
                r.reported = true;
                dead.push((*id, st.code() == Some(i32::from(CONTROLLER_ERROR_EXIT))));
            }
        }
        for (id, failed) in dead {
            self.report_death(id, failed);
        }
    }

    fn report_death(&mut self, id: u32, failed: bool) {
        let traceback = match (&self.robot_logs, failed) {
            (Some(logs), true) => {
                let t = logs
                    .take_traceback(id, Duration::from_secs(2))
                    .unwrap_or_default()
                    .into_bytes();
                // Its end: the exception's last line.
                t[t.len().saturating_sub(MAX_TRACEBACK)..].to_vec()
            }
            _ => vec![],
        };
        let mut w = BatchWriter::new(vec![], self.dead_seq, 0);
        w.push(id, |b| {
            b.push(if failed { CONTROLLER_ERROR } else { DIED });
            b.extend_from_slice(&traceback);
        });
        self.dead_seq += 1;
        let _ = self
            .relay
            .session
            .put(run_key(&self.run, DEAD), w.seal(&self.relay.key, DEAD))
            .wait();
    }

    /// Stops the relay and every robot, sends the trace back when `send_trace` (the
    /// messages sent), and removes the run's files.
    pub fn end(mut self, send_trace: bool) -> u64 {
        self.relay.stop.store(true, Ordering::Relaxed);
        for r in self.robots.values_mut() {
            stop_child(&mut r.child, Duration::from_secs(2));
        }
        for c in self.retired.iter_mut() {
            stop_child(c, Duration::from_millis(100));
        }
        // It kills what is left of its robots.
        drop(self.forks.take());
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
        // What a robot started ends with the run; its log keeper has read every pipe.
        self.group.end();
        drop(self.robot_logs.take());
        let mut sent = 0;
        if let Some(d) = self.trace_dir.take() {
            if send_trace {
                sent = self.send_trace(&d);
            }
            let _ = std::fs::remove_dir_all(&d);
        }
        radio_medium::cleanup::remove_run_files(&self.relay.prefix);
        let _ = std::fs::remove_dir_all(&self.logs);
        sent
    }

    /// Sends the files in trace folder `d` (the robots' and the relay's) to the bridge.
    fn send_trace(&self, d: &Path) -> u64 {
        use crate::hosts::trace::{AGENT_ACTIONS, AGENT_FRAMES};
        use crate::observe::timeline::relay_file;
        let s = &self.scenario;
        let mut files: Vec<(u32, PathBuf)> = self
            .relay
            .ids
            .iter()
            .filter_map(|&id| {
                Some((
                    id,
                    crate::observe::timeline::robot_out(s, Some(d), id)?.path,
                ))
            })
            .collect();
        files.push((
            AGENT_FRAMES,
            d.join(relay_file("agent", &self.host, "frames")),
        ));
        files.push((
            AGENT_ACTIONS,
            d.join(relay_file("agent", &self.host, "actions")),
        ));
        let cap = crate::observe::timeline::share(s);
        crate::hosts::trace::send(&self.relay.session, &self.relay.key, &self.run, &files, cap)
    }
}

/// Removes the resources of this host's dead robot nodes (before a respawn).
fn remove_dead_nodes(prefix: &str) {
    let Ok(config) = ipc::config(prefix) else {
        return;
    };
    let _ = Node::<ipc::Service>::list(&config, |state| {
        if let NodeState::Dead(dead) = state {
            let _ = dead.try_remove_stale_resources();
        }
        CallbackProgression::Continue
    });
}
