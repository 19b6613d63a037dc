//! The supervisor's handle on one remote host: its bridge process and what it reports.

use crate::hosts::bridge::BridgeInput;
use crate::observe::output::HostReport;
use anyhow::{anyhow, bail, Context, Result};
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use shared::scenario::{RemoteHost, Scenario};
use std::io::{BufRead, BufReader, Write};
use std::os::unix::process::CommandExt;
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// How long a host may take to accept a run (connect, clock pings, start its robots).
const START_TIMEOUT: Duration = Duration::from_secs(60);

/// What a bridge reported.
#[derive(Debug, PartialEq, Eq)]
pub enum HostEvent {
    /// The host reaped robot `id`.
    Dead(u32),
    /// Robot `id`'s controller raised (its traceback is in the run's logs).
    ControllerError(u32),
    /// The host is gone (its agent died, or the link is down): all its robots are dead.
    Lost,
}

/// One remote host of a run.
pub struct Remote {
    child: Child,
    stdin: Option<ChildStdin>,
    lines: mpsc::Receiver<String>,
    /// What the summary says about it.
    pub report: HostReport,
    /// Its robots.
    pub ids: std::ops::Range<u32>,
    /// Whether the run is traced (its end then waits for the host's trace too).
    traced: bool,
}

impl Remote {
    /// Starts the bridge to host `h` (robots `ids`) of the run whose medium has prefix
    /// `prefix`, and waits until the host runs them or refuses.
    pub fn start(
        s: &Scenario,
        h: &RemoteHost,
        ids: std::ops::Range<u32>,
        prefix: &str,
        run: &str,
        log_dir: Option<&std::path::Path>,
        trace_dir: Option<&std::path::Path>,
    ) -> Result<Self> {
        let exe = std::env::current_exe().context("locating this executable")?;
        let mut c = Command::new(exe);
        c.arg("bridge")
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .process_group(0);
        let mut child = c.spawn().context("starting a bridge")?;
        let mut stdin = child.stdin.take().context("bridge stdin")?;
        let stdout = child.stdout.take().context("bridge stdout")?;
        let (tx, lines) = mpsc::channel();
        std::thread::spawn(move || {
            for l in BufReader::new(stdout).lines() {
                let Ok(l) = l else { break };
                if tx.send(l).is_err() {
                    break;
                }
            }
        });
        let mut shared = s.clone();
        shared.out = None;
        let input = BridgeInput {
            prefix: prefix.into(),
            run: run.into(),
            host: h.name.clone(),
            endpoint: h.endpoint.clone(),
            keys: s.keys.clone().context("keys")?,
            secret_file: s.secret_file.clone(),
            log_dir: log_dir.map(Into::into),
            scenario: serde_json::to_string(&shared)?,
            robots: s.robots,
            ids: ids.clone().collect(),
            trace_dir: trace_dir.map(Into::into),
            trace_cap: crate::observe::timeline::share(s),
            traced: ids
                .clone()
                .filter(|&i| crate::observe::timeline::traced(s, i))
                .collect(),
        };
        writeln!(stdin, "{}", serde_json::to_string(&input)?)?;
        stdin.flush()?;
        let mut r = Self {
            child,
            stdin: Some(stdin),
            lines,
            report: HostReport {
                name: h.name.clone(),
                endpoint: h.endpoint.clone(),
                robots: ids.clone().collect(),
                ..Default::default()
            },
            ids,
            traced: trace_dir.is_some(),
        };
        let t0 = Instant::now();
        loop {
            let left = START_TIMEOUT.saturating_sub(t0.elapsed());
            let line = match r.lines.recv_timeout(left) {
                Ok(l) => l,
                Err(mpsc::RecvTimeoutError::Disconnected) => {
                    let _ = r.child.wait();
                    bail!(
                        "host {}: the bridge ended before the run started (see its message above)",
                        h.name
                    );
                }
                Err(mpsc::RecvTimeoutError::Timeout) => {
                    let _ = r.child.kill();
                    bail!(
                        "host {} at {}: no answer within {START_TIMEOUT:?} (is `supervisor host` running there, and its port open?)",
                        h.name, h.endpoint
                    );
                }
            };
            if let Some(rest) = line.strip_prefix("READY") {
                let v: Vec<i64> = rest
                    .split_whitespace()
                    .filter_map(|x| x.parse().ok())
                    .collect();
                if let [o, u, n] = v[..] {
                    r.report.clock_offset_ns = o;
                    r.report.clock_uncertainty_ns = u as u64;
                    r.report.clock_samples = n as u32;
                }
                return Ok(r);
            }
            if let Some(why) = line.strip_prefix("REFUSED ") {
                let _ = r.child.wait();
                return Err(anyhow!(
                    "host {} at {} refused the run: {why}",
                    h.name,
                    h.endpoint
                ));
            }
            if let Some(why) = line.strip_prefix("UNREACHABLE ") {
                let _ = r.child.wait();
                return Err(anyhow!("host {} is unreachable: {why}", h.name));
            }
        }
    }

    /// Passes an order (`kill`, `pause`, `resume`, `respawn`) for robot `id` on.
    pub fn order(&mut self, what: &str, id: u32) {
        if let Some(s) = self.stdin.as_mut() {
            if writeln!(s, "{what} {id}").and_then(|_| s.flush()).is_err() {
                tracing::warn!(host = %self.report.name, what, id, "bridge gone; order lost");
            }
        }
    }

    /// What the bridge reported since the last call.
    pub fn poll(&mut self) -> Vec<HostEvent> {
        let mut out = vec![];
        while let Ok(l) = self.lines.try_recv() {
            if let Some(id) = l.strip_prefix("dead ").and_then(|v| v.parse().ok()) {
                out.push(HostEvent::Dead(id));
            } else if let Some(id) = l.strip_prefix("failed ").and_then(|v| v.parse().ok()) {
                out.push(HostEvent::ControllerError(id));
            } else if l == "lost" {
                self.report.lost = true;
                out.push(HostEvent::Lost);
            } else {
                self.note(&l);
            }
        }
        out
    }

    fn note(&mut self, line: &str) {
        if let Some(rest) = line.strip_prefix("ended ") {
            let v: Vec<f64> = rest
                .split_whitespace()
                .filter_map(|x| x.parse().ok())
                .collect();
            if let [h, b, host_cpu, bridge_cpu, frames, sent, received, drops] = v[..] {
                self.report.link_drops = drops as u64;
                self.report.invalid_messages_host = h as u64;
                self.report.invalid_messages_bridge = b as u64;
                self.report.host_cpu_seconds = host_cpu;
                self.report.bridge_cpu_seconds = bridge_cpu;
                self.report.frames_relayed = frames as u64;
                self.report.messages_to_host = sent as u64;
                self.report.messages_from_host = received as u64;
            }
        }
    }

    /// Ends the host's part of the run (stdin closed: the bridge sends the end order and
    /// reports its counts), within `grace` (and the time the host's trace may take); then
    /// the bridge is killed and reaped.
    pub fn finish(&mut self, grace: Duration) {
        let grace = grace + 2 * u32::from(self.traced) * crate::hosts::trace::WAIT;
        drop(self.stdin.take());
        let t0 = Instant::now();
        while t0.elapsed() < grace {
            if let Ok(l) = self.lines.recv_timeout(Duration::from_millis(20)) {
                self.note(&l);
            }
            if !matches!(self.child.try_wait(), Ok(None)) {
                break;
            }
        }
        while let Ok(l) = self.lines.try_recv() {
            self.note(&l);
        }
        if matches!(self.child.try_wait(), Ok(None)) {
            let _ = kill(Pid::from_raw(self.child.id() as i32), Signal::SIGTERM);
            let t1 = Instant::now();
            while matches!(self.child.try_wait(), Ok(None)) && t1.elapsed() < Duration::from_secs(1)
            {
                std::thread::sleep(Duration::from_millis(5));
            }
            let _ = self.child.kill();
        }
        let _ = self.child.wait();
    }

    /// The bridge's pid.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }
}

impl Drop for Remote {
    fn drop(&mut self) {
        if self.stdin.is_some() {
            self.finish(Duration::from_secs(3));
        }
    }
}
