//! `supervisor host`: the agent on each extra machine.
//!
//! It starts nothing until a run asks. A start order must be sealed with the shared secret
//! over the agent's latest challenge; its scenario is validated as `run` validates one,
//! and its robot ids must be the run's. For the run it plays the medium's part on this
//! machine: it creates the robots' `frame/<id>/0` and `action/<id>/0` services, a doorbell
//! and the lives segment
//! under its own iceoryx2 prefix, starts the `robot-agent` (`robot-agent-python` for a
//! Python controller) next to its own executable for each of its robots (each dies with it), relays frames from Zenoh into the robots'
//! services and their actions back out, reports each robot's death as it reaps it, and
//! obeys kill, pause, resume and respawn orders. The run ends on an end order, when the
//! supervisor's side disappears, or when the agent is stopped; then every process and
//! file of the run goes. It serves one run at a time.

use crate::hosts::protocol::{
    decode_frame, encode_action, encode_reply, host_key, id_of_key, own_cpu_seconds, run_key,
    unseal, valid_name, Order, Reply, Secret, Start,
};
use anyhow::{anyhow, Context, Result};
use iceoryx2::prelude::*;
use radio_medium::process::{create_action_port, create_frame_port, loan_frame};
use shared::clock::RobotTiming;
use shared::controller_config::ControllerConfig;
use shared::doorbell::Doorbell;
use shared::ipc;
use shared::scenario::{Scenario, Timing};
use shared::wire::Frame;
use std::collections::{BTreeMap, BTreeSet};
use std::os::unix::process::CommandExt;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use zenoh::Wait;

/// How long one wait may block before the loops look at everything again.
const WAKE_BOUND: Duration = Duration::from_millis(20);

/// `CLOCK_MONOTONIC` now, ns.
pub fn monotonic_ns() -> u64 {
    use nix::time::{clock_gettime, ClockId};
    clock_gettime(ClockId::CLOCK_MONOTONIC).map_or(0, |t| {
        t.tv_sec() as u64 * 1_000_000_000 + t.tv_nsec() as u64
    })
}

/// What `supervisor host` was given.
#[derive(Debug)]
pub struct HostConfig {
    /// The Zenoh endpoint to listen on.
    pub listen: String,
    /// This host's name, as the supervisor's `--host NAME=…` calls it.
    pub name: String,
    /// The shared secret.
    pub secret: Secret,
}

/// Runs the agent until SIGTERM or SIGINT.
pub fn serve(cfg: &HostConfig) -> Result<()> {
    ipc::catch_termination();
    let robot_bin = std::env::current_exe()
        .context("locating this executable")?
        .with_file_name("robot-agent");
    if !robot_bin.is_file() {
        anyhow::bail!(
            "no robot-agent next to this executable ({})",
            robot_bin.display()
        );
    }
    let session = crate::hosts::net::listen(&cfg.listen)?;
    let _clock = session
        .declare_queryable(host_key(&cfg.name, "clock"))
        .callback(move |q| {
            let now = monotonic_ns();
            let _ = q
                .reply(q.key_expr().clone(), now.to_le_bytes().to_vec())
                .wait();
        })
        .wait()
        .map_err(|e| anyhow!("declaring the clock queryable: {e}"))?;
    let challenge = Arc::new(Mutex::new(None::<u64>));
    let issued = Arc::clone(&challenge);
    let _challenge = session
        .declare_queryable(host_key(&cfg.name, "challenge"))
        .callback(move |q| {
            let c: u64 = rand::random();
            *issued.lock().unwrap_or_else(|e| e.into_inner()) = Some(c);
            let _ = q
                .reply(q.key_expr().clone(), c.to_le_bytes().to_vec())
                .wait();
        })
        .wait()
        .map_err(|e| anyhow!("declaring the challenge queryable: {e}"))?;
    let orders = session
        .declare_queryable(host_key(&cfg.name, "order"))
        .wait()
        .map_err(|e| anyhow!("declaring the order queryable: {e}"))?;
    eprintln!(
        "host {}: listening on {}, waiting for a run",
        cfg.name, cfg.listen
    );
    let mut run: Option<HostRun> = None;
    let mut refused = 0u64;
    while !ipc::termination_requested() {
        if let Ok(Some(q)) = orders.recv_timeout(WAKE_BOUND) {
            let bytes = q
                .payload()
                .map(|p| p.to_bytes().to_vec())
                .unwrap_or_default();
            let reply = match unseal(&cfg.secret, &cfg.name, &bytes) {
                Err(why) => {
                    refused += 1;
                    eprintln!(
                        "host {}: order refused: {why} ({refused} refused so far); nothing started",
                        cfg.name
                    );
                    Reply::Refused(why.to_string())
                }
                Ok((counter, order)) => {
                    let fresh = challenge.lock().unwrap_or_else(|e| e.into_inner()).take();
                    obey(cfg, &session, &robot_bin, &mut run, counter, fresh, order)
                }
            };
            let _ = q.reply(q.key_expr().clone(), encode_reply(&reply)).wait();
        }
        if let Some(r) = run.as_mut() {
            r.reap_and_report(&session);
            if r.medium_lost.load(Ordering::Relaxed) {
                eprintln!(
                    "host {}: run {}: the supervisor's side is gone; ending the run",
                    cfg.name, r.run
                );
                if let Some(r) = run.take() {
                    r.end();
                }
            }
        }
    }
    if let Some(r) = run.take() {
        eprintln!("host {}: stopped; ending run {}", cfg.name, r.run);
        r.end();
    }
    Ok(())
}

/// Carries out one authenticated order.
fn obey(
    cfg: &HostConfig,
    session: &zenoh::Session,
    robot_bin: &std::path::Path,
    run: &mut Option<HostRun>,
    counter: u64,
    challenge: Option<u64>,
    order: Order,
) -> Reply {
    let refuse = |why: String| {
        eprintln!("host {}: order refused: {why}; nothing started", cfg.name);
        Reply::Refused(why)
    };
    match order {
        Order::Start(start) => {
            if challenge != Some(counter) {
                return refuse("a start must answer this host's latest challenge".into());
            }
            if let Some(r) = run.as_ref() {
                return refuse(format!("busy with run {}", r.run));
            }
            let plan = match check_start(&start) {
                Ok(p) => p,
                Err(why) => return refuse(why),
            };
            match HostRun::start(session, robot_bin, &start, plan, counter) {
                Ok(r) => {
                    eprintln!(
                        "host {}: run {}: started robots {:?}",
                        cfg.name, start.run, start.ids
                    );
                    *run = Some(r);
                    Reply::Ok
                }
                Err(e) => refuse(format!("cannot start: {e:#}")),
            }
        }
        other => {
            let Some(r) = run.as_mut() else {
                return refuse("no run".into());
            };
            if counter <= r.counter {
                return refuse("a replayed order".into());
            }
            r.counter = counter;
            match other {
                Order::End => {
                    let invalid = r.invalid.load(Ordering::Relaxed);
                    let cpu_seconds = own_cpu_seconds() - r.cpu_at_start;
                    eprintln!(
                        "host {}: run {} ended; {invalid} invalid messages dropped",
                        cfg.name, r.run
                    );
                    if let Some(r) = run.take() {
                        r.end();
                    }
                    Reply::Ended {
                        invalid,
                        cpu_seconds,
                    }
                }
                Order::Kill(id) => r.signal(id, nix::sys::signal::Signal::SIGKILL),
                Order::Pause(id) => r.signal(id, nix::sys::signal::Signal::SIGSTOP),
                Order::Resume(id) => r.signal(id, nix::sys::signal::Signal::SIGCONT),
                Order::Respawn(id) => r.respawn(id),
                Order::Start(_) => unreachable!("handled above"),
            }
        }
    }
}

/// The scenario and timing of a start order, checked as `run` checks them.
fn check_start(start: &Start) -> Result<(Scenario, RobotTiming), String> {
    if !valid_name(&start.run) {
        return Err("run id: not a plain name".into());
    }
    let s: Scenario =
        serde_json::from_str(&start.scenario).map_err(|e| format!("scenario: {e}"))?;
    s.validate().map_err(|e| format!("scenario: {e}"))?;
    let mut timing = RobotTiming::from_attribute(&start.timing)?;
    timing.clock.epoch_ns = timing
        .clock
        .epoch_ns
        .saturating_add_signed(start.clock_offset_ns);
    if start.ids.is_empty() {
        return Err("ids: empty".into());
    }
    let unique: BTreeSet<u32> = start.ids.iter().copied().collect();
    if unique.len() != start.ids.len() {
        return Err("ids: a robot named twice".into());
    }
    if let Some(bad) = start.ids.iter().find(|&&i| i >= s.robots) {
        return Err(format!(
            "ids: robot {bad} is outside the run's 0..{}",
            s.robots
        ));
    }
    Ok((s, timing))
}

/// One robot process of the run.
struct Robot {
    child: Child,
    reported: bool,
}

/// Ends `child` (resumed first, so a paused one can act on SIGTERM) within `grace`.
fn stop_child(child: &mut Child, grace: Duration) {
    use nix::sys::signal::{kill, Signal};
    let pid = nix::unistd::Pid::from_raw(child.id() as i32);
    if matches!(child.try_wait(), Ok(None)) {
        let _ = kill(pid, Signal::SIGTERM);
        let _ = kill(pid, Signal::SIGCONT);
    }
    let t0 = Instant::now();
    while matches!(child.try_wait(), Ok(None)) && t0.elapsed() < grace {
        std::thread::sleep(Duration::from_millis(5));
    }
    if matches!(child.try_wait(), Ok(None)) {
        let _ = child.kill();
    }
    let _ = child.wait();
}

/// The run this host serves.
struct HostRun {
    run: String,
    scenario: Scenario,
    prefix: String,
    robot_bin: PathBuf,
    robots: BTreeMap<u32, Robot>,
    retired: Vec<Child>,
    counter: u64,
    cpu_at_start: f64,
    invalid: Arc<AtomicU64>,
    stop: Arc<AtomicBool>,
    medium_lost: Arc<AtomicBool>,
    threads: Vec<JoinHandle<()>>,
    _token: zenoh::liveliness::LivelinessToken,
    _medium_watch: zenoh::pubsub::Subscriber<()>,
    _lives: shared::lives::Lives,
    _lock: radio_medium::cleanup::RunLock,
}

impl HostRun {
    fn start(
        session: &zenoh::Session,
        robot_bin: &std::path::Path,
        start: &Start,
        (scenario, timing): (Scenario, RobotTiming),
        counter: u64,
    ) -> Result<Self> {
        let python = robot_bin.with_file_name(robot_agent::PYTHON_BINARY);
        if scenario.has_python() && !python.is_file() {
            anyhow::bail!(
                "no {} next to this executable: it runs the scenario's Python controllers",
                python.display()
            );
        }
        radio_medium::cleanup::sweep_stale_runs();
        let prefix = ipc::run_prefix(std::process::id(), rand::random::<u32>());
        let lock = radio_medium::cleanup::RunLock::create(&prefix)
            .with_context(|| format!("creating the run's owner lock for {prefix}"))?;
        let bell = Arc::new(Doorbell::create(&prefix, scenario.robots)?);
        bell.expect(0);
        // Its robots stay in their first life: a respawn here first removes the dead
        // robot's node, and the medium's side binds each life (see the bridge).
        let lives = shared::lives::Lives::create(&prefix, scenario.robots)?;
        let invalid = Arc::new(AtomicU64::new(0));
        let stop = Arc::new(AtomicBool::new(false));
        let (ready_tx, ready_rx) = mpsc::channel::<Result<()>>();
        let relay = Relay {
            session: session.clone(),
            run: start.run.clone(),
            prefix: prefix.clone(),
            ids: start.ids.clone(),
            robots: scenario.robots,
            bell,
            stop: Arc::clone(&stop),
            invalid: Arc::clone(&invalid),
        };
        let medium_lost = Arc::new(AtomicBool::new(false));
        let lost = Arc::clone(&medium_lost);
        let medium_watch = session
            .liveliness()
            .declare_subscriber(run_key(&start.run, "medium"))
            .callback(move |s| {
                if s.kind() == zenoh::sample::SampleKind::Delete {
                    lost.store(true, Ordering::Relaxed);
                }
            })
            .wait()
            .map_err(|e| anyhow!("watching the supervisor's side: {e}"))?;
        let token = session
            .liveliness()
            .declare_token(run_key(&start.run, "host"))
            .wait()
            .map_err(|e| anyhow!("declaring this host's presence: {e}"))?;
        let mut run = Self {
            run: start.run.clone(),
            scenario,
            prefix,
            robot_bin: robot_bin.to_path_buf(),
            robots: BTreeMap::new(),
            retired: vec![],
            counter,
            cpu_at_start: own_cpu_seconds(),
            invalid,
            stop,
            medium_lost,
            threads: vec![],
            _token: token,
            _medium_watch: medium_watch,
            _lives: lives,
            _lock: lock,
        };
        let attribute = timing.to_attribute();
        let r = relay.clone();
        let tx = ready_tx.clone();
        run.threads.push(std::thread::spawn(move || {
            if let Err(e) = r.frames_in(&attribute, timing.timing, &tx) {
                let _ = tx.send(Err(e));
            }
        }));
        let tx = ready_tx;
        run.threads.push(std::thread::spawn(move || {
            if let Err(e) = relay.actions_out(&tx) {
                let _ = tx.send(Err(e));
            }
        }));
        for _ in 0..2 {
            ready_rx
                .recv_timeout(Duration::from_secs(30))
                .map_err(|_| anyhow!("the relay did not come up"))??;
        }
        for &id in &start.ids {
            let child = run.spawn(id)?;
            run.robots.insert(
                id,
                Robot {
                    child,
                    reported: false,
                },
            );
        }
        Ok(run)
    }

    fn spawn(&self, id: u32) -> Result<Child> {
        let cfg = ControllerConfig::for_robot(&self.scenario, id);
        // As the supervisor does: only a Python robot pays for libpython.
        let bin = match cfg.algorithm {
            shared::scenario::Algorithm::Python(_) => {
                self.robot_bin.with_file_name(robot_agent::PYTHON_BINARY)
            }
            _ => self.robot_bin.clone(),
        };
        let cfg = serde_json::to_string(&cfg)?;
        let mut c = Command::new(&bin);
        c.arg("--prefix")
            .arg(&self.prefix)
            .arg("--parent-pid")
            .arg(std::process::id().to_string())
            .arg("--config")
            .arg(cfg)
            .stdin(Stdio::null())
            .process_group(0);
        c.spawn().with_context(|| format!("starting robot {id}"))
    }

    fn signal(&mut self, id: u32, sig: nix::sys::signal::Signal) -> Reply {
        match self.robots.get_mut(&id) {
            Some(r) => {
                if matches!(r.child.try_wait(), Ok(None)) {
                    let _ = nix::sys::signal::kill(
                        nix::unistd::Pid::from_raw(r.child.id() as i32),
                        sig,
                    );
                }
                Reply::Ok
            }
            None => {
                self.invalid.fetch_add(1, Ordering::Relaxed);
                Reply::Refused(format!("robot {id} is not on this host"))
            }
        }
    }

    fn respawn(&mut self, id: u32) -> Reply {
        let Some(old) = self.robots.remove(&id) else {
            self.invalid.fetch_add(1, Ordering::Relaxed);
            return Reply::Refused(format!("robot {id} is not on this host"));
        };
        let mut child = old.child;
        let _ = child.kill();
        let _ = child.wait();
        remove_dead_nodes(&self.prefix);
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

    /// Reaps exited robots and says so on `…/dead/<id>`.
    fn reap_and_report(&mut self, session: &zenoh::Session) {
        for (id, r) in self.robots.iter_mut() {
            if !r.reported && !matches!(r.child.try_wait(), Ok(None)) {
                r.reported = true;
                let _ = session
                    .put(run_key(&self.run, &format!("dead/{id}")), vec![1u8])
                    .wait();
            }
        }
    }

    /// Stops the relay and every robot, and removes the run's files.
    fn end(mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for r in self.robots.values_mut() {
            stop_child(&mut r.child, Duration::from_secs(2));
        }
        for c in self.retired.iter_mut() {
            stop_child(c, Duration::from_millis(100));
        }
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
        radio_medium::cleanup::remove_run_files(&self.prefix);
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

/// The two relay loops' shared settings.
#[derive(Clone)]
struct Relay {
    session: zenoh::Session,
    run: String,
    prefix: String,
    ids: Vec<u32>,
    robots: u32,
    bell: Arc<Doorbell>,
    stop: Arc<AtomicBool>,
    invalid: Arc<AtomicU64>,
}

impl Relay {
    fn done(&self) -> bool {
        self.stop.load(Ordering::Relaxed) || ipc::termination_requested()
    }

    /// Zenoh → each robot's `frame/<id>`, then the robot's doorbell word.
    fn frames_in(
        &self,
        attribute: &str,
        timing: Timing,
        ready: &mpsc::Sender<Result<()>>,
    ) -> Result<()> {
        let node = robot_agent::port::node(&self.prefix, "host-frames")?;
        let mut publishers = BTreeMap::new();
        for &id in &self.ids {
            publishers.insert(id, create_frame_port(&node, id, 0, attribute)?);
        }
        let sub = self
            .session
            .declare_subscriber(run_key(&self.run, "f/*"))
            .wait()
            .map_err(|e| anyhow!("subscribing to frames: {e}"))?;
        let _ = ready.send(Ok(()));
        let mut scratch = Frame::boxed_zeroed();
        let mut groups = BTreeSet::new();
        while !self.done() {
            let Ok(Some(first)) = sub.recv_timeout(WAKE_BOUND) else {
                continue;
            };
            let mut next = Some(first);
            while let Some(sample) = next.take() {
                let id = id_of_key(sample.key_expr().as_str());
                let ok = id
                    .and_then(|id| publishers.get(&id).map(|p| (id, p)))
                    .and_then(|(id, p)| {
                        decode_frame(&sample.payload().to_bytes(), &mut scratch).ok()?;
                        scratch.validate(id, self.robots).ok()?;
                        let mut out = loan_frame(p).ok()?;
                        out.payload_mut().copy_valid_from(&scratch);
                        out.send().ok()?;
                        Some(id)
                    });
                match ok {
                    Some(id) if timing == Timing::Async || scratch.is_stop() => {
                        self.bell.ring_robot(id);
                        groups.insert(id / shared::doorbell::GROUP);
                    }
                    Some(id) => {
                        groups.insert(id / shared::doorbell::GROUP);
                    }
                    None => {
                        self.invalid.fetch_add(1, Ordering::Relaxed);
                    }
                }
                next = sub.try_recv().ok().flatten();
            }
            for g in std::mem::take(&mut groups) {
                self.bell.ring_group_of(g * shared::doorbell::GROUP);
            }
        }
        Ok(())
    }

    /// Each robot's `action/<id>` → Zenoh, on the robots' posts to the doorbell.
    fn actions_out(&self, ready: &mpsc::Sender<Result<()>>) -> Result<()> {
        let node = robot_agent::port::node(&self.prefix, "host-actions")?;
        let mut ports = BTreeMap::new();
        for &id in &self.ids {
            let publisher = self
                .session
                .declare_publisher(run_key(&self.run, &format!("a/{id}")))
                .congestion_control(zenoh::qos::CongestionControl::Block)
                .wait()
                .map_err(|e| anyhow!("declaring the action publisher: {e}"))?;
            ports.insert(id, (create_action_port(&node, id, 0)?, publisher));
        }
        let _ = ready.send(Ok(()));
        let mut mail = Vec::new();
        let mut buf = Vec::with_capacity(1024);
        while !self.done() {
            let seen = self.bell.medium_seq();
            mail.clear();
            self.bell.take_mail(|i| mail.push(i));
            if mail.is_empty() {
                self.bell.wait_medium(seen, WAKE_BOUND);
                self.bell.take_mail(|i| mail.push(i));
            }
            // After a quiet wait, look at everyone: a post may have been written wrong.
            let which: Vec<u32> = if mail.is_empty() {
                self.ids.clone()
            } else {
                std::mem::take(&mut mail)
            };
            for id in which {
                let Some((sub, publisher)) = ports.get(&id) else {
                    continue;
                };
                while let Ok(Some(sample)) = sub.receive() {
                    let a = *sample.payload();
                    if a.validate(id, self.robots).is_err() {
                        self.invalid.fetch_add(1, Ordering::Relaxed);
                        continue;
                    }
                    buf.clear();
                    encode_action(&a, &mut buf);
                    let _ = publisher.put(buf.clone()).wait();
                }
            }
        }
        Ok(())
    }
}

/// `supervisor host`: serve runs on this machine.
#[derive(clap::Args, Debug)]
pub struct HostArgs {
    /// The Zenoh endpoint to listen on (open its TCP port to the supervisor's machine).
    #[arg(long, default_value = crate::hosts::protocol::DEFAULT_LISTEN)]
    pub listen: String,
    /// This host's name, as the supervisor's `--host NAME=…` calls it (default: the
    /// machine's hostname).
    #[arg(long)]
    pub name: Option<String>,
    /// The shared secret, the same file as the supervisor's (mode 0600). Required.
    #[arg(long)]
    pub secret_file: Option<PathBuf>,
}

/// Runs `supervisor host`: exit 0 when stopped, 2 on bad arguments.
pub fn main(a: &HostArgs) -> Result<u8> {
    use crate::usage::UsageError;
    let Some(file) = &a.secret_file else {
        return Err(UsageError(
            "--secret-file: required (a file of 16 or more bytes, mode 0600, the same as the supervisor's)"
                .into(),
        )
        .into());
    };
    let secret = Secret::read(file, "--secret-file")?;
    let name = match &a.name {
        Some(n) => n.clone(),
        None => std::fs::read_to_string("/proc/sys/kernel/hostname")
            .unwrap_or_default()
            .trim()
            .to_string(),
    };
    if !valid_name(&name) {
        return Err(UsageError(format!(
            "--name {name:?}: letters, digits, '-', '_' and '.' only, 1 to 64 of them"
        ))
        .into());
    }
    if !a.listen.starts_with("tcp/") {
        return Err(UsageError(format!(
            "--listen {:?}: a TCP endpoint, e.g. tcp/0.0.0.0:7447",
            a.listen
        ))
        .into());
    }
    serve(&HostConfig {
        listen: a.listen.clone(),
        name,
        secret,
    })?;
    Ok(0)
}
