//! The bridge: on the medium's machine, one process per remote host that stands in for
//! that host's robots.
//!
//! For each of them it is the one subscriber of `frame/<id>/<life>` and the one publisher
//! of `action/<id>/<life>`, following each robot's life as the medium moves it on (a
//! respawned robot's hello goes out on the new life's services), and it posts to the
//! run's doorbell as a `robot-agent` would, so the medium and the lockstep protocol do not
//! know the robot is elsewhere. The medium tells a
//! robot's death from its node `robot-<id>`'s process; the bridge keeps one tiny
//! stand-in process per remote robot holding that node ([`stand_in`]), started when the
//! robot's hello arrives and killed when the host reports the robot dead or the host is
//! lost. So the medium stays the single owner of truth.
//!
//! The supervisor talks to it over pipes: one JSON [`BridgeInput`] line on stdin, then
//! order lines (`kill 3`, `pause 3`, `resume 3`, `respawn 3`); on stdout it answers
//! `READY …`, `REFUSED <why>`, `dead <id>`, `lost`, and at the end `ended <host> <own>`
//! (invalid messages each side dropped). Closing stdin or SIGTERM ends the run on the
//! host too.

use crate::hosts::clock::{estimate, Offset};
use crate::hosts::protocol::{
    decode_action, decode_reply, encode_frame, host_key, id_of_key, own_cpu_seconds, run_key, seal,
    Order, Reply, Secret, Start,
};
use anyhow::{anyhow, bail, Context, Result};
use robot_agent::port::{ActionOutbox, FrameInbox};
use serde::{Deserialize, Serialize};
use shared::doorbell::Doorbell;
use shared::ipc;
use shared::wire::{ActionKind, Frame, FRAME_STOP};
use std::collections::BTreeMap;
use std::io::{BufRead, Write};
use std::os::unix::process::CommandExt;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::time::{Duration, Instant};
use zenoh::Wait;

/// How long one wait may block before the loops look at everything again.
const WAKE_BOUND: Duration = Duration::from_millis(20);
/// How often async frames are looked for.
const ASYNC_POLL: Duration = Duration::from_millis(1);
/// Clock pings per estimate.
const PINGS: usize = 16;
/// How long a query to the host may take.
const QUERY_TIMEOUT: Duration = Duration::from_secs(5);

/// What the supervisor tells its bridge to one host.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct BridgeInput {
    /// The medium's iceoryx2 prefix.
    pub prefix: String,
    /// The run id (a Zenoh key segment).
    pub run: String,
    /// The host's name.
    pub host: String,
    /// Its Zenoh endpoint.
    pub endpoint: String,
    /// The shared secret file.
    pub secret_file: std::path::PathBuf,
    /// The resolved scenario, JSON.
    pub scenario: String,
    /// Fleet size.
    pub robots: u32,
    /// The robots on that host.
    pub ids: Vec<u32>,
}

/// `supervisor stand-in`: holds robot `id`'s node for the medium until killed or until
/// stdin closes.
pub fn stand_in(prefix: &str, id: u32) -> Result<()> {
    let _node = robot_agent::port::node(prefix, &ipc::robot_node_name(id))?;
    println!("up");
    std::io::stdout().flush()?;
    let mut sink = Vec::new();
    let _ = std::io::Read::read_to_end(&mut std::io::stdin(), &mut sink);
    Ok(())
}

/// The stand-in processes, by robot id.
struct StandIns {
    prefix: String,
    exe: std::path::PathBuf,
    live: BTreeMap<u32, Child>,
}

impl StandIns {
    /// Robot `id`'s stand-in, started if it has none, once its node exists.
    fn ensure(&mut self, id: u32) -> Result<()> {
        if let Some(c) = self.live.get_mut(&id) {
            if matches!(c.try_wait(), Ok(None)) {
                return Ok(());
            }
        }
        let mut c = Command::new(&self.exe);
        c.args([
            "stand-in",
            "--prefix",
            &self.prefix,
            "--id",
            &id.to_string(),
        ])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .process_group(0);
        // SAFETY: only an async-signal-safe prctl between fork and exec.
        unsafe {
            c.pre_exec(|| {
                nix::sys::prctl::set_pdeathsig(nix::sys::signal::Signal::SIGKILL)
                    .map_err(std::io::Error::from)
            });
        }
        let mut child = c.spawn().context("starting a stand-in")?;
        let mut line = String::new();
        let out = child.stdout.take().context("stand-in stdout")?;
        std::io::BufReader::new(out).read_line(&mut line)?;
        if line.trim() != "up" {
            let _ = child.kill();
            let _ = child.wait();
            bail!("robot {id}'s stand-in did not come up");
        }
        self.live.insert(id, child);
        Ok(())
    }

    /// Kills robot `id`'s stand-in: the medium then finds the robot's node gone.
    fn kill(&mut self, id: u32) -> bool {
        match self.live.remove(&id) {
            Some(mut c) => {
                let _ = c.kill();
                let _ = c.wait();
                true
            }
            None => false,
        }
    }

    /// Ends every stand-in in order (stdin closed: each removes its node).
    fn close(&mut self) {
        for (_, mut c) in std::mem::take(&mut self.live) {
            drop(c.stdin.take());
            let t0 = Instant::now();
            while matches!(c.try_wait(), Ok(None)) && t0.elapsed() < Duration::from_secs(1) {
                std::thread::sleep(Duration::from_millis(2));
            }
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn say(line: &str) {
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "{line}");
    let _ = out.flush();
}

/// One query to a host agent: the first reply's payload.
pub fn ask(session: &zenoh::Session, key: &str, payload: Vec<u8>) -> Result<Vec<u8>> {
    let replies = session
        .get(key)
        .payload(payload)
        .timeout(QUERY_TIMEOUT)
        .wait()
        .map_err(|e| anyhow!("query {key}: {e}"))?;
    match replies.recv() {
        Ok(r) => match r.result() {
            Ok(sample) => Ok(sample.payload().to_bytes().to_vec()),
            Err(e) => bail!("query {key}: {:?}", e.payload().to_bytes()),
        },
        Err(_) => bail!("no answer from the host agent to {key} within {QUERY_TIMEOUT:?}"),
    }
}

fn u64_of(b: &[u8]) -> Option<u64> {
    Some(u64::from_le_bytes(b.try_into().ok()?))
}

fn clock_offset(session: &zenoh::Session, host: &str) -> Option<Offset> {
    let mut pairs = Vec::with_capacity(PINGS);
    for _ in 0..PINGS {
        let t0 = crate::hosts::agent::monotonic_ns();
        let th = ask(session, &host_key(host, "clock"), vec![])
            .ok()
            .and_then(|b| u64_of(&b));
        let t1 = crate::hosts::agent::monotonic_ns();
        if let Some(th) = th {
            pairs.push((t0, th, t1));
        }
    }
    estimate(&pairs)
}

/// Sends sealed orders to the host, each with a counter above the last.
struct Orders {
    session: zenoh::Session,
    secret: Secret,
    host: String,
    counter: u64,
}

impl Orders {
    fn send(&mut self, order: &Order) -> Result<Reply> {
        self.counter += 1;
        let bytes = seal(&self.secret, &self.host, self.counter, order);
        let b = ask(&self.session, &host_key(&self.host, "order"), bytes)?;
        decode_reply(&b).ok_or_else(|| anyhow!("the host's reply is garbage"))
    }
}

/// Runs the bridge (the hidden `supervisor bridge`); its own errors go to stderr.
pub fn run() -> Result<()> {
    ipc::catch_termination();
    let mut line = String::new();
    std::io::stdin()
        .lock()
        .read_line(&mut line)
        .context("reading the bridge's input")?;
    let input: BridgeInput = serde_json::from_str(&line).context("the bridge's input")?;
    let secret = Secret::read(&input.secret_file, "--secret-file")?;
    let bell = Arc::new(robot_agent::port::doorbell(&input.prefix, input.robots)?);
    let stop = Arc::new(AtomicBool::new(false));
    let invalid = Arc::new(AtomicU64::new(0));
    let offset_ns = Arc::new(AtomicU64::new(0));
    let relayed = Arc::new(AtomicU64::new(0));

    // The frames side first: it learns the run's timing from the medium's services.
    let (timing_tx, timing_rx) = mpsc::channel::<Result<String>>();
    let (publish_tx, publish_rx) = mpsc::channel::<zenoh::Session>();
    let frames = {
        let (input, bell, stop) = (input.clone(), Arc::clone(&bell), Arc::clone(&stop));
        let relayed = Arc::clone(&relayed);
        std::thread::spawn(move || {
            if let Err(e) = frames_out(&input, &bell, &stop, &relayed, &timing_tx, &publish_rx) {
                let _ = timing_tx.send(Err(e));
            }
        })
    };
    let timing = timing_rx
        .recv()
        .map_err(|_| anyhow!("the frame relay ended"))??;

    let session = match crate::hosts::net::connect(&input.endpoint) {
        Ok(s) => s,
        Err(e) => {
            say(&format!("REFUSED {e:#}"));
            stop.store(true, Ordering::Relaxed);
            return Ok(());
        }
    };
    let offset = clock_offset(&session, &input.host);
    if let Some(o) = offset {
        offset_ns.store(o.offset_ns as u64, Ordering::Relaxed);
    }
    let mut orders = Orders {
        session: session.clone(),
        secret,
        host: input.host.clone(),
        counter: 0,
    };
    // Listening before the start order: the robots' hellos follow it at once.
    let stand_ins = Arc::new(Mutex::new(StandIns {
        prefix: input.prefix.clone(),
        exe: std::env::current_exe()?,
        live: BTreeMap::new(),
    }));
    let (ready_tx, ready_rx) = mpsc::channel::<Result<()>>();
    let actions = {
        let (input, bell, stop) = (input.clone(), Arc::clone(&bell), Arc::clone(&stop));
        let (session, invalid, offset) = (
            session.clone(),
            Arc::clone(&invalid),
            Arc::clone(&offset_ns),
        );
        let stand_ins = Arc::clone(&stand_ins);
        std::thread::spawn(move || {
            let r = actions_in(
                &input, &session, &bell, &stop, &invalid, &offset, &stand_ins, &ready_tx,
            );
            if let Err(e) = r {
                eprintln!("bridge {}: action relay: {e:#}", input.host);
                let _ = ready_tx.send(Err(e));
            }
        })
    };
    ready_rx
        .recv()
        .map_err(|_| anyhow!("the action relay ended"))??;
    let deaths = session
        .declare_subscriber(run_key(&input.run, "dead/*"))
        .wait()
        .map_err(|e| anyhow!("subscribing to deaths: {e}"))?;
    let challenge = ask(&session, &host_key(&input.host, "challenge"), vec![])
        .ok()
        .and_then(|b| u64_of(&b));
    let Some(challenge) = challenge else {
        say(&format!(
            "REFUSED the host agent {} at {} does not answer",
            input.host, input.endpoint
        ));
        stop.store(true, Ordering::Relaxed);
        return Ok(());
    };
    orders.counter = challenge.wrapping_sub(1);
    let start = Order::Start(Start {
        run: input.run.clone(),
        scenario: input.scenario.clone(),
        ids: input.ids.clone(),
        timing,
        clock_offset_ns: offset.map_or(0, |o| o.offset_ns),
    });
    let _medium_token = session
        .liveliness()
        .declare_token(run_key(&input.run, "medium"))
        .wait()
        .map_err(|e| anyhow!("declaring the run's presence: {e}"))?;
    match orders.send(&start) {
        Ok(Reply::Ok) => {}
        Ok(Reply::Refused(why)) => {
            say(&format!("REFUSED {why}"));
            stop.store(true, Ordering::Relaxed);
            return Ok(());
        }
        Ok(other) => bail!("unexpected reply {other:?}"),
        Err(e) => {
            say(&format!("REFUSED {e:#}"));
            stop.store(true, Ordering::Relaxed);
            return Ok(());
        }
    }
    let _ = publish_tx.send(session.clone());
    let lost = Arc::new(AtomicBool::new(false));
    let seen_host = Arc::new(AtomicBool::new(false));
    let host_watch = {
        let (lost, seen) = (Arc::clone(&lost), Arc::clone(&seen_host));
        session
            .liveliness()
            .declare_subscriber(run_key(&input.run, "host"))
            .history(true)
            .callback(move |s| match s.kind() {
                zenoh::sample::SampleKind::Put => seen.store(true, Ordering::Relaxed),
                zenoh::sample::SampleKind::Delete => lost.store(true, Ordering::Relaxed),
            })
            .wait()
            .map_err(|e| anyhow!("watching the host: {e}"))?
    };
    let (o_ns, o_unc) = offset.map_or((0, 0), |o| (o.offset_ns, o.uncertainty_ns));
    say(&format!(
        "READY {o_ns} {o_unc} {}",
        offset.map_or(0, |o| o.samples)
    ));

    // Orders from the supervisor, a line each, on their own thread.
    let (order_tx, order_rx) = mpsc::channel::<Option<String>>();
    std::thread::spawn(move || {
        for l in std::io::stdin().lock().lines() {
            match l {
                Ok(l) => {
                    if order_tx.send(Some(l)).is_err() {
                        return;
                    }
                }
                Err(_) => break,
            }
        }
        let _ = order_tx.send(None);
    });
    let mut host_gone = false;
    loop {
        if ipc::termination_requested() {
            break;
        }
        match order_rx.recv_timeout(WAKE_BOUND) {
            Ok(Some(l)) => {
                let mut w = l.split_whitespace();
                let order = match (w.next(), w.next().and_then(|v| v.parse::<u32>().ok())) {
                    (Some("kill"), Some(id)) => Some(Order::Kill(id)),
                    (Some("pause"), Some(id)) => Some(Order::Pause(id)),
                    (Some("resume"), Some(id)) => Some(Order::Resume(id)),
                    (Some("respawn"), Some(id)) => Some(Order::Respawn(id)),
                    _ => None,
                };
                if let (Some(o), false) = (order, host_gone) {
                    match orders.send(&o) {
                        Ok(Reply::Ok) => {}
                        r => eprintln!("bridge {}: order {l:?}: {r:?}", input.host),
                    }
                }
            }
            Ok(None) | Err(mpsc::RecvTimeoutError::Disconnected) => break,
            Err(mpsc::RecvTimeoutError::Timeout) => {}
        }
        while let Ok(Some(s)) = deaths.try_recv() {
            match id_of_key(s.key_expr().as_str()).filter(|id| input.ids.contains(id)) {
                Some(id) => {
                    if stand_ins.lock().unwrap_or_else(|e| e.into_inner()).kill(id) {
                        say(&format!("dead {id}"));
                    }
                }
                None => {
                    invalid.fetch_add(1, Ordering::Relaxed);
                }
            }
        }
        if !host_gone && lost.load(Ordering::Relaxed) {
            host_gone = true;
            // Said first, so the supervisor knows the cause before the medium sees deaths.
            say("lost");
            let mut s = stand_ins.lock().unwrap_or_else(|e| e.into_inner());
            let ids: Vec<u32> = s.live.keys().copied().collect();
            for id in ids {
                s.kill(id);
            }
        }
    }
    let (host_invalid, host_cpu) = if host_gone {
        (0, 0.0)
    } else {
        match orders.send(&Order::End) {
            Ok(Reply::Ended {
                invalid,
                cpu_seconds,
            }) => (invalid, cpu_seconds),
            _ => (0, 0.0),
        }
    };
    stop.store(true, Ordering::Relaxed);
    let _ = frames.join();
    let _ = actions.join();
    drop(host_watch);
    stand_ins.lock().unwrap_or_else(|e| e.into_inner()).close();
    say(&format!(
        "ended {host_invalid} {} {host_cpu} {} {}",
        invalid.load(Ordering::Relaxed),
        own_cpu_seconds(),
        relayed.load(Ordering::Relaxed)
    ));
    let _ = session.close().wait();
    Ok(())
}

/// The medium's frames for the host's robots → Zenoh.
fn frames_out(
    input: &BridgeInput,
    bell: &Doorbell,
    stop: &AtomicBool,
    relayed: &AtomicU64,
    timing: &mpsc::Sender<Result<String>>,
    session: &mpsc::Receiver<zenoh::Session>,
) -> Result<()> {
    let node = robot_agent::port::node(&input.prefix, &format!("bridge-{}-frames", input.host))?;
    let lives = robot_agent::port::lives(&input.prefix, input.robots)?;
    let mut inboxes = Vec::with_capacity(input.ids.len());
    for &id in &input.ids {
        inboxes.push((id, FrameInbox::open(&node, id, input.robots, &lives)?));
    }
    let first = inboxes.first().map(|(_, i)| *i.timing());
    let _ = timing.send(Ok(first.map(|t| t.to_attribute()).unwrap_or_default()));
    let Ok(session) = session.recv() else {
        return Ok(());
    };
    let mut publishers = Vec::with_capacity(inboxes.len());
    for (id, _) in &inboxes {
        publishers.push(
            session
                .declare_publisher(run_key(&input.run, &format!("f/{id}")))
                .congestion_control(zenoh::qos::CongestionControl::Block)
                .wait()
                .map_err(|e| anyhow!("declaring a frame publisher: {e}"))?,
        );
    }
    // The medium rings groups in id order: the last group of ours is rung last. Async
    // frames ring only each robot's own word, of which one wait can watch one: there the
    // wait is a 1 ms poll, so a frame waits at most that long here.
    let watch = input.ids.iter().copied().max().unwrap_or(0);
    let bound = match first.map(|t| t.timing) {
        Some(shared::scenario::Timing::Async) => ASYNC_POLL,
        _ => WAKE_BOUND,
    };
    let mut invalid = 0u64;
    let mut buf = Vec::with_capacity(4096);
    let mut stopped = vec![false; inboxes.len()];
    while !stop.load(Ordering::Relaxed) && !ipc::termination_requested() {
        let seen = bell.group_seq(watch);
        for (id, inbox) in inboxes.iter_mut() {
            let life = lives.life(*id);
            if life != inbox.life() {
                // The medium moved the robot on (it died here or there): the new life's
                // services exist once its word says so.
                match FrameInbox::try_open(&node, *id, input.robots, life) {
                    Ok(fresh) => *inbox = fresh,
                    Err(e) => {
                        tracing::debug!(robot = id, life, error = %e, "next life not open yet")
                    }
                }
            }
        }
        for (k, (id, inbox)) in inboxes.iter().enumerate() {
            let publisher = &publishers[k];
            let ended = inbox.drain(&mut invalid, |f| {
                relayed.fetch_add(1, Ordering::Relaxed);
                buf.clear();
                encode_frame(f, &mut buf);
                publisher
                    .put(buf.clone())
                    .wait()
                    .map_err(|e| anyhow!("sending frame: {e}"))
            })?;
            if ended && !stopped[k] {
                stopped[k] = true;
                let mut f = Frame::empty(*id, 0);
                f.flags = FRAME_STOP;
                buf.clear();
                encode_frame(&f, &mut buf);
                let _ = publisher.put(buf.clone()).wait();
            }
        }
        bell.wait_group(watch, seen, bound);
    }
    Ok(())
}

/// Zenoh → the medium's `action/<id>` for the host's robots, and the doorbell.
#[allow(clippy::too_many_arguments)]
fn actions_in(
    input: &BridgeInput,
    session: &zenoh::Session,
    bell: &Doorbell,
    stop: &AtomicBool,
    invalid: &AtomicU64,
    offset_ns: &AtomicU64,
    stand_ins: &Mutex<StandIns>,
    ready: &mpsc::Sender<Result<()>>,
) -> Result<()> {
    let node = robot_agent::port::node(&input.prefix, &format!("bridge-{}-actions", input.host))?;
    let lives = robot_agent::port::lives(&input.prefix, input.robots)?;
    let mut outboxes = BTreeMap::new();
    for &id in &input.ids {
        outboxes.insert(id, ActionOutbox::open(&node, id, &lives)?);
    }
    let sub = session
        .declare_subscriber(run_key(&input.run, "a/*"))
        .wait()
        .map_err(|e| anyhow!("subscribing to actions: {e}"))?;
    let _ = ready.send(Ok(()));
    while !stop.load(Ordering::Relaxed) && !ipc::termination_requested() {
        let Ok(Some(sample)) = sub.recv_timeout(WAKE_BOUND) else {
            continue;
        };
        let id = id_of_key(sample.key_expr().as_str());
        if let Some(id) = id {
            follow_life(&node, &lives, id, &mut outboxes);
        }
        let checked = id.and_then(|id| {
            let out = outboxes.get(&id)?;
            let a = decode_action(&sample.payload().to_bytes()).ok()?;
            a.validate(id, input.robots).ok()?;
            Some((id, out, a))
        });
        let Some((id, out, mut a)) = checked else {
            invalid.fetch_add(1, Ordering::Relaxed);
            continue;
        };
        if a.kind() == Some(ActionKind::Hello) {
            // The medium must find the robot's node before it hears the hello.
            if let Err(e) = stand_ins
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .ensure(id)
            {
                eprintln!("bridge {}: {e:#}", input.host);
                continue;
            }
        }
        // The robot stamped its host's clock: bring it to the medium's.
        let offset = offset_ns.load(Ordering::Relaxed) as i64;
        a.sent_at_ns = a.sent_at_ns.saturating_add_signed(offset.saturating_neg());
        out.send(bell, a)?;
    }
    Ok(())
}

/// Moves robot `id`'s outbox to the robot's current life, if the medium moved it on
/// (tried for a moment: the new life's services exist once its word says so, unless
/// another process holds them, when the medium moves it on again).
fn follow_life(
    node: &iceoryx2::prelude::Node<ipc::Service>,
    lives: &shared::lives::Lives,
    id: u32,
    outboxes: &mut BTreeMap<u32, ActionOutbox>,
) {
    let Some(mine) = outboxes.get(&id).map(ActionOutbox::life) else {
        return;
    };
    let t0 = Instant::now();
    while lives.life(id) != mine && t0.elapsed() < Duration::from_secs(1) {
        let life = lives.life(id);
        match ActionOutbox::try_open(node, id, life) {
            Ok(fresh) => {
                outboxes.insert(id, fresh);
                return;
            }
            Err(_) => lives.wait_change(id, life, Duration::from_millis(5)),
        }
    }
}

/// `supervisor stand-in` (internal): its arguments.
#[derive(clap::Args, Debug)]
pub struct StandInArgs {
    /// The medium's iceoryx2 prefix.
    #[arg(long)]
    pub prefix: String,
    /// The robot it stands for.
    #[arg(long)]
    pub id: u32,
}

/// `supervisor bridge` (internal): exit 0 when the run ended, 1 on an error.
pub fn main() -> Result<u8> {
    nix::sys::prctl::set_pdeathsig(nix::sys::signal::Signal::SIGKILL)
        .context("parent-death signal")?;
    run()?;
    Ok(0)
}

/// `supervisor stand-in` (internal).
pub fn stand_in_main(a: &StandInArgs) -> Result<u8> {
    stand_in(&a.prefix, a.id)?;
    Ok(0)
}
