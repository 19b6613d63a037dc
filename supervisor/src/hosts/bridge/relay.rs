//! A bridge's two relay loops: the medium's frames for the host's robots out (one sealed
//! batch a tick), and the host's actions in (one sealed batch a tick), checked at this hop
//! too: sealed for this run and direction, numbered above the last, for this host's robots
//! only, valid, and (lockstep) for no tick the bridge has not sent yet. Anything else is
//! dropped and counted.

use super::input::BridgeInput;
use super::stand_in::StandIns;
use crate::hosts::agent::monotonic_ns;
use crate::hosts::agent::recorder;
use crate::hosts::batch::{
    decode_action, max_action_bytes, max_batch, open_batch, BroadcastTable, FrameBatch, DOWN, UP,
};
use crate::hosts::protocol::{run_key, RunKey};
use anyhow::{anyhow, Result};
use robot_agent::port::{ActionOutbox, FrameInbox};
use shared::doorbell::Doorbell;
use shared::ipc;
use shared::scenario::Timing;
use shared::timeline::{Kind, Recorder};
use shared::wire::{Action, ActionKind, Frame, FRAME_STOP};
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::time::{Duration, Instant};
use zenoh::Wait;

/// How long one wait may block before the loops look at everything again.
const WAKE_BOUND: Duration = Duration::from_millis(20);
/// How often async frames are looked for.
const ASYNC_POLL: Duration = Duration::from_millis(1);
/// Batches of actions held for the relay at most beyond one per robot of the host (oldest
/// dropped past this): every robot's hello comes alone and at once at the start, and 64
/// alone lost hellos of a 100-robot host.
const QUEUE: usize = 64;

/// What the bridge's threads share.
pub struct Link {
    /// What the supervisor said.
    pub input: BridgeInput,
    /// The medium's doorbell.
    pub bell: Doorbell,
    /// Set when the run ends.
    pub stop: AtomicBool,
    /// Messages from the host dropped.
    pub invalid: AtomicU64,
    /// The host's clock minus ours, ns (as `i64` bits).
    pub offset_ns: AtomicU64,
    /// Frames relayed.
    pub relayed: AtomicU64,
    /// The newest tick whose frames went to the host.
    pub sent_tick: AtomicU64,
    /// Messages of frames sent.
    pub sent_batches: AtomicU64,
    /// Messages of actions taken.
    pub received_batches: AtomicU64,
    /// The stand-ins.
    pub stand_ins: Mutex<StandIns>,
}

impl Link {
    fn done(&self) -> bool {
        self.stop.load(Ordering::Relaxed) || ipc::termination_requested()
    }

    fn count_invalid(&self) {
        self.invalid.fetch_add(1, Ordering::Relaxed);
    }
}

/// The medium's frames for the host's robots → Zenoh: sends the run's timing on `timing`
/// as soon as the ports are open, then waits for the session and run key.
pub fn frames_out(
    link: &Link,
    timing: &mpsc::Sender<Result<(String, Timing)>>,
    start: &mpsc::Receiver<(zenoh::Session, RunKey)>,
) -> Result<()> {
    let input = &link.input;
    let node = robot_agent::port::node(&input.prefix, &format!("bridge-{}-frames", input.host))?;
    let lives = robot_agent::port::lives(&input.prefix, input.robots)?;
    let mut inboxes = Vec::with_capacity(input.ids.len());
    for &id in &input.ids {
        inboxes.push((id, FrameInbox::open(&node, id, input.robots, &lives)?));
    }
    let first = inboxes.first().map(|(_, i)| *i.timing());
    let mode = first.map_or(Timing::Lockstep, |t| t.timing);
    let _ = timing.send(Ok((
        first.map(|t| t.to_attribute()).unwrap_or_default(),
        mode,
    )));
    let Ok((session, key)) = start.recv() else {
        return Ok(());
    };
    let publisher = session
        .declare_publisher(run_key(&input.run, DOWN))
        .congestion_control(zenoh::qos::CongestionControl::Block)
        // Sent at once, not held for Zenoh's batching: one message a tick, on its path.
        .express(true)
        .wait()
        .map_err(|e| anyhow!("declaring the frame publisher: {e}"))?;
    // The medium rings groups in id order: the last group of ours is rung last. Async
    // frames ring only each robot's own word, of which one wait can watch one: there the
    // wait is a 1 ms poll, so a frame waits at most that long here.
    let watch = input.ids.iter().copied().max().unwrap_or(0);
    let bound = if mode == Timing::Async {
        ASYNC_POLL
    } else {
        WAKE_BOUND
    };
    let mut out = Downlink {
        publisher,
        key,
        seq: 0,
        batch: None,
        buf: Vec::with_capacity(64 * 1024),
        table: BroadcastTable::default(),
        rec: recorder(&input.relay_trace("frames")),
        since: 0,
        tick: 0,
    };
    let mut stopped = vec![false; inboxes.len()];
    let mut invalid = 0u64;
    while !link.done() {
        let seen = link.bell.group_seq(watch);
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
            let ended = inbox.drain(&mut invalid, |f| {
                link.relayed.fetch_add(1, Ordering::Relaxed);
                out.add(link, f)
            })?;
            if ended && !stopped[k] {
                stopped[k] = true;
                let tick = link.sent_tick.load(Ordering::Relaxed);
                let mut f = Frame::empty(*id, tick);
                f.flags = FRAME_STOP;
                out.add(link, &f)?;
            }
        }
        if out.flush()? {
            link.sent_batches.fetch_add(1, Ordering::Relaxed);
        }
        link.bell.wait_group(watch, seen, bound);
    }
    Ok(())
}

/// The batch of frames being gathered.
struct Downlink<'a> {
    publisher: zenoh::pubsub::Publisher<'a>,
    key: RunKey,
    seq: u64,
    batch: Option<FrameBatch>,
    buf: Vec<u8>,
    table: BroadcastTable,
    /// Its trace, when the run is traced: each batch from its first frame to its send.
    rec: Option<Recorder>,
    since: u64,
    tick: u64,
}

impl Downlink<'_> {
    /// Adds `f`; a frame of another tick sends the batch so far first.
    fn add(&mut self, link: &Link, f: &Frame) -> Result<()> {
        let tick = if f.is_stop() {
            link.sent_tick.load(Ordering::Relaxed)
        } else {
            f.tick
        };
        if !f.is_stop() && self.batch.is_some() && link.sent_tick.load(Ordering::Relaxed) != tick {
            self.flush()?;
            link.sent_batches.fetch_add(1, Ordering::Relaxed);
        }
        if !f.is_stop() {
            link.sent_tick.store(tick, Ordering::Relaxed);
        }
        if self.batch.is_none() && self.rec.is_some() {
            (self.since, self.tick) = (monotonic_ns(), tick);
        }
        let (seq, buf, table) = (self.seq, &mut self.buf, &mut self.table);
        self.batch
            .get_or_insert_with(|| {
                FrameBatch::new(std::mem::take(buf), std::mem::take(table), seq, tick)
            })
            .push(f);
        Ok(())
    }

    /// Sends the batch gathered, if any, as one message; true when one went.
    fn flush(&mut self) -> Result<bool> {
        let Some(w) = self.batch.take() else {
            return Ok(false);
        };
        self.seq += 1;
        let n = u64::from(w.count());
        let (bytes, table) = w.seal(&self.key);
        self.table = table;
        self.publisher
            .put(bytes)
            .wait()
            .map_err(|e| anyhow!("sending frames: {e}"))?;
        if let Some(r) = self.rec.as_mut() {
            r.span(Kind::RelayFrames, self.tick, self.since, monotonic_ns(), n);
        }
        Ok(true)
    }
}

/// Zenoh → the medium's `action/<id>/<life>` for the host's robots, and the doorbell.
pub fn actions_in(
    link: &Link,
    session: &zenoh::Session,
    key: &RunKey,
    timing: Timing,
    ready: &mpsc::Sender<Result<()>>,
) -> Result<()> {
    let input = &link.input;
    let node = robot_agent::port::node(&input.prefix, &format!("bridge-{}-actions", input.host))?;
    let lives = robot_agent::port::lives(&input.prefix, input.robots)?;
    let mut outboxes = BTreeMap::new();
    for &id in &input.ids {
        outboxes.insert(id, ActionOutbox::open(&node, id, &lives)?);
    }
    let sub = session
        .declare_subscriber(run_key(&input.run, UP))
        .with(zenoh::handlers::RingChannel::new(QUEUE + input.ids.len()))
        .wait()
        .map_err(|e| anyhow!("subscribing to actions: {e}"))?;
    let _ = ready.send(Ok(()));
    let max = max_batch(input.ids.len(), max_action_bytes());
    let mut last_seq = None;
    let mut rec = recorder(&input.relay_trace("actions"));
    while !link.done() {
        let Ok(Some(sample)) = sub.recv_timeout(WAKE_BOUND) else {
            continue;
        };
        let t0 = rec.as_ref().map_or(0, |_| monotonic_ns());
        let bytes = sample.payload().to_bytes();
        let Ok(batch) = open_batch(key, UP, &bytes, max) else {
            link.count_invalid();
            continue;
        };
        if last_seq.is_some_and(|s| batch.seq <= s) {
            link.count_invalid();
            continue;
        }
        last_seq = Some(batch.seq);
        link.received_batches.fetch_add(1, Ordering::Relaxed);
        let mut delivered = 0;
        for entry in batch.entries() {
            if let Ok((id, _)) = entry {
                follow_life(&node, &lives, id, &mut outboxes);
            }
            let checked = entry.ok().and_then(|(id, b)| {
                let a = decode_action(b).ok()?;
                let out = outboxes.get(&id)?;
                a.validate(id, input.robots).ok()?;
                let ahead = timing == Timing::Lockstep
                    && a.kind() != Some(ActionKind::Hello)
                    && a.tick > link.sent_tick.load(Ordering::Relaxed);
                (!ahead).then_some((id, out, a))
            });
            match checked {
                Some((id, out, a)) => {
                    deliver(link, id, out, a)?;
                    delivered += 1;
                }
                None => link.count_invalid(),
            }
        }
        if let Some(r) = rec.as_mut() {
            r.span(
                Kind::RelayActions,
                batch.tick,
                t0,
                monotonic_ns(),
                delivered,
            );
        }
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

/// One checked action to the medium.
fn deliver(link: &Link, id: u32, out: &ActionOutbox, mut a: Action) -> Result<()> {
    let mut stand_ins = link.stand_ins.lock().unwrap_or_else(|e| e.into_inner());
    if a.kind() == Some(ActionKind::Hello) {
        // The medium must find the robot's node before it hears the hello.
        if let Err(e) = stand_ins.ensure(id) {
            eprintln!("bridge {}: {e:#}", link.input.host);
            return Ok(());
        }
    } else if !stand_ins.live.contains_key(&id) {
        // Killed here (its order still on the way to the host) or dead there: what it
        // sent since goes nowhere, as nothing leaves a killed local robot.
        return Ok(());
    }
    drop(stand_ins);
    // The robot stamped its host's clock: bring it to the medium's.
    let offset = link.offset_ns.load(Ordering::Relaxed) as i64;
    a.sent_at_ns = a.sent_at_ns.saturating_add_signed(offset.saturating_neg());
    out.send(&link.bell, a)
}

/// Starts `f(link)` on its own thread.
pub fn spawn(
    link: &Arc<Link>,
    f: impl FnOnce(&Link) + Send + 'static,
) -> std::thread::JoinHandle<()> {
    let link = Arc::clone(link);
    std::thread::spawn(move || f(&link))
}
