//! A host agent's two relay loops for its run: the bridge's frames (one sealed batch a
//! tick) into the robots' `frame/<id>` services, and the robots' actions back out (one
//! sealed batch a tick). Every batch is checked: sealed for this run and direction, a
//! number above the last, entries for this host's robots only, each frame for the
//! batch's tick and past the robot's last one; anything else is dropped and counted,
//! never delivered.

use crate::hosts::batch::{
    decode_frame, encode_action, max_frame_batch, open_batch, read_broadcasts, BatchWriter,
    BROADCASTS, DOWN, UP,
};
use crate::hosts::protocol::{run_key, RunKey};
use crate::observe::timeline::monotonic_ns;
use anyhow::{anyhow, Result};
use radio_medium::process::{create_action_port, create_frame_port, loan_frame};
use shared::doorbell::{Doorbell, GROUP};
use shared::scenario::Timing;
use shared::timeline::{Kind, Recorder, TraceOut};
use shared::wire::{ActionKind, Frame};
use std::collections::{BTreeMap, BTreeSet};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::time::{Duration, Instant};
use zenoh::Wait;

/// How long one wait may block before the loops look at everything again.
const WAKE_BOUND: Duration = Duration::from_millis(20);
/// Batches of frames held for the relay at most (oldest dropped past this).
const QUEUE: usize = 64;

/// Which robots still owe the tick's action, and since when.
#[derive(Default)]
struct Owed {
    tick: u64,
    robots: BTreeSet<u32>,
    since: Option<Instant>,
}

/// What both loops share.
#[derive(Clone)]
pub struct Relay {
    /// The session.
    pub session: zenoh::Session,
    /// The run id.
    pub run: String,
    /// The run's key.
    pub key: RunKey,
    /// The robots' iceoryx2 prefix on this host.
    pub prefix: String,
    /// This host's robots.
    pub ids: Vec<u32>,
    /// Fleet size.
    pub robots: u32,
    /// The run's doorbell here.
    pub bell: Arc<Doorbell>,
    /// Set when the run ends.
    pub stop: Arc<AtomicBool>,
    /// Messages dropped.
    pub invalid: Arc<AtomicU64>,
    /// Lockstep or async.
    pub timing: Timing,
    /// After this, a tick's actions go out without the robots that have not answered.
    pub partial_after: Duration,
    /// The frame and the action loops' trace files, when the run is traced.
    pub trace: [Option<TraceOut>; 2],
    owed: Arc<Mutex<Owed>>,
}

/// What [`Relay::new`] makes a relay of, named: the run id and the prefix are both
/// strings.
pub struct RelayParts<'a> {
    pub session: zenoh::Session,
    pub run: &'a str,
    pub key: RunKey,
    pub prefix: &'a str,
    pub ids: &'a [u32],
    pub robots: u32,
    pub bell: Arc<Doorbell>,
    pub timing: Timing,
    /// The medium's deadline for a tick's actions.
    pub deadline: Duration,
    /// The frame and the action loops' trace files, when the run is traced.
    pub trace: [Option<TraceOut>; 2],
}

impl Relay {
    /// The relay of a run (its loops are started by [`Relay::spawn`]).
    pub fn new(parts: RelayParts) -> Self {
        let RelayParts {
            session,
            run,
            key,
            prefix,
            ids,
            robots,
            bell,
            timing,
            deadline,
            trace,
        } = parts;
        Self {
            session,
            run: run.into(),
            key,
            prefix: prefix.into(),
            ids: ids.to_vec(),
            robots,
            bell,
            stop: Arc::new(AtomicBool::new(false)),
            invalid: Arc::new(AtomicU64::new(0)),
            timing,
            // A quarter of the medium's deadline: the rest of it is for the way back.
            partial_after: (deadline / 4)
                .clamp(Duration::from_millis(2), Duration::from_millis(250)),
            trace,
            owed: Arc::default(),
        }
    }

    fn done(&self) -> bool {
        self.stop.load(Ordering::Relaxed) || shared::ipc::termination_requested()
    }

    fn count_invalid(&self, n: u64) {
        self.invalid.fetch_add(n, Ordering::Relaxed);
    }

    /// Starts both loops; returns once both are ready (or one failed).
    pub fn spawn(&self, attribute: String) -> Result<Vec<std::thread::JoinHandle<()>>> {
        let (tx, rx) = mpsc::channel::<Result<()>>();
        let (a, b) = (self.clone(), self.clone());
        let (ta, tb) = (tx.clone(), tx);
        let threads = vec![
            std::thread::spawn(move || {
                if let Err(e) = a.frames_in(&attribute, &ta) {
                    let _ = ta.send(Err(e));
                }
            }),
            std::thread::spawn(move || {
                if let Err(e) = b.actions_out(&tb) {
                    let _ = tb.send(Err(e));
                }
            }),
        ];
        for _ in 0..2 {
            let up = rx
                .recv_timeout(Duration::from_secs(30))
                .map_err(|_| anyhow!("the relay did not come up"))
                .and_then(|r| r);
            if let Err(e) = up {
                // The other loop ends too, and both are reaped.
                self.stop.store(true, Ordering::Relaxed);
                threads.into_iter().for_each(|t| drop(t.join()));
                return Err(e);
            }
        }
        Ok(threads)
    }

    /// Zenoh → each robot's `frame/<id>/0`, then the robots' doorbell words.
    fn frames_in(&self, attribute: &str, ready: &mpsc::Sender<Result<()>>) -> Result<()> {
        let node = robot_agent::port::node(&self.prefix, "host-frames")?;
        let mut ports = BTreeMap::new();
        for &id in &self.ids {
            ports.insert(id, create_frame_port(&node, id, 0, attribute)?);
        }
        let sub = self
            .session
            .declare_subscriber(run_key(&self.run, DOWN))
            .with(zenoh::handlers::RingChannel::new(QUEUE))
            .wait()
            .map_err(|e| anyhow!("subscribing to frames: {e}"))?;
        let _ = ready.send(Ok(()));
        let mut inbox = Inbox {
            scratch: Frame::boxed_zeroed(),
            broadcasts: Vec::new(),
            last_seq: None,
            last_tick: BTreeMap::new(),
            max: max_frame_batch(self.ids.len()),
        };
        let mut rec = recorder(&self.trace[0]);
        while !self.done() {
            let Ok(Some(sample)) = sub.recv_timeout(WAKE_BOUND) else {
                continue;
            };
            let t0 = rec.as_ref().map_or(0, |_| monotonic_ns());
            let bytes = sample.payload().to_bytes();
            let (tick, n) = self.deliver(&bytes, &ports, &mut inbox);
            if let Some(r) = rec.as_mut() {
                r.span(Kind::RelayFrames, tick, t0, monotonic_ns(), n);
            }
        }
        Ok(())
    }

    /// One batch of frames into the robots' services: its tick and the frames delivered.
    fn deliver(
        &self,
        bytes: &[u8],
        ports: &BTreeMap<u32, FramePort>,
        inbox: &mut Inbox,
    ) -> (u64, u64) {
        let Ok(batch) = open_batch(&self.key, DOWN, bytes, inbox.max) else {
            self.count_invalid(1);
            return (0, 0);
        };
        if inbox.last_seq.is_some_and(|s| batch.seq <= s) {
            self.count_invalid(1);
            return (batch.tick, 0);
        }
        // The table is the last entry; a batch without a readable one is refused whole.
        let table = batch.entries().last().and_then(Result::ok);
        if !table.is_some_and(|(id, b)| {
            id == BROADCASTS && read_broadcasts(b, &mut inbox.broadcasts).is_ok()
        }) {
            self.count_invalid(1);
            return (batch.tick, 0);
        }
        inbox.last_seq = Some(batch.seq);
        // Owed before the robots see their frames: an answer may come at once.
        if self.timing == Timing::Lockstep {
            let mut owed = self.owed.lock().unwrap_or_else(|e| e.into_inner());
            owed.tick = batch.tick;
            owed.robots = batch
                .entries()
                .flatten()
                .filter(|(id, b)| ports.contains_key(id) && !crate::hosts::batch::is_stop_frame(b))
                .map(|(id, _)| id)
                .collect();
            owed.since = Some(Instant::now());
            // Only the post that completes the tick wakes the action loop, not each one.
            self.bell.expect(owed.robots.len() as u32);
        }
        // Each group is rung once its frames are in (the batch holds them in id order),
        // so its robots run while the next group's are copied.
        let mut group: Option<u32> = None;
        let mut delivered = 0;
        for entry in batch.entries() {
            if entry.as_ref().is_ok_and(|&(id, _)| id == BROADCASTS) {
                continue;
            }
            let Some((id, p)) = entry
                .ok()
                .and_then(|(id, b)| {
                    inbox
                        .check(id, b, batch.tick, self.robots, ports)
                        .then_some(id)
                })
                .and_then(|id| Some((id, ports.get(&id)?)))
            else {
                self.count_invalid(1);
                continue;
            };
            let sent = loan_frame(p).ok().and_then(|mut out| {
                out.payload_mut().copy_valid_from(&inbox.scratch);
                out.send().ok()
            });
            if sent.is_none() {
                continue;
            }
            delivered += 1;
            if self.timing == Timing::Async || inbox.scratch.is_stop() {
                self.bell.ring_robot(id);
            }
            if let Some(done) = group.filter(|&g| g != id / GROUP) {
                self.bell.ring_group_of(done * GROUP);
            }
            group = Some(id / GROUP);
        }
        if let Some(g) = group {
            self.bell.ring_group_of(g * GROUP);
        }
        (batch.tick, delivered)
    }

    /// The robots' `action/<id>/0` → one sealed batch a tick, on their posts to the doorbell.
    fn actions_out(&self, ready: &mpsc::Sender<Result<()>>) -> Result<()> {
        let node = robot_agent::port::node(&self.prefix, "host-actions")?;
        let mut ports = BTreeMap::new();
        for &id in &self.ids {
            ports.insert(id, create_action_port(&node, id, 0)?);
        }
        let publisher = self
            .session
            .declare_publisher(run_key(&self.run, UP))
            .congestion_control(zenoh::qos::CongestionControl::Block)
            // Sent at once, not held for Zenoh's batching: one message a tick, on its path.
            .express(true)
            .wait()
            .map_err(|e| anyhow!("declaring the action publisher: {e}"))?;
        let _ = ready.send(Ok(()));
        let mut out = Outbox {
            pending: Vec::new(),
            seq: 0,
            buf: Vec::with_capacity(4096),
        };
        let mut mail = Vec::new();
        let bound = WAKE_BOUND.min(self.partial_after);
        let mut rec = recorder(&self.trace[1]);
        // When the batch's first action was taken.
        let mut since = 0;
        while !self.done() {
            let seen = self.bell.medium_seq();
            mail.clear();
            self.bell.take_mail(|i| mail.push(i));
            if mail.is_empty() {
                self.bell.wait_medium(seen, bound);
                self.bell.take_mail(|i| mail.push(i));
            }
            // After a quiet wait, look at everyone: a post may have been written wrong.
            let which: Vec<u32> = if mail.is_empty() {
                self.ids.clone()
            } else {
                std::mem::take(&mut mail)
            };
            for id in which {
                let Some(sub) = ports.get(&id) else { continue };
                while let Ok(Some(sample)) = sub.receive() {
                    let a = *sample.payload();
                    if a.validate(id, self.robots).is_err() {
                        self.count_invalid(1);
                        continue;
                    }
                    if out.pending.is_empty() && rec.is_some() {
                        since = monotonic_ns();
                    }
                    out.pending.push(a);
                }
            }
            if self.flush_now(&out.pending) {
                let (tick, n) = out.send(&publisher, &self.key)?;
                if let Some(r) = rec.as_mut() {
                    r.span(Kind::RelayActions, tick, since, monotonic_ns(), n);
                }
            }
        }
        Ok(())
    }

    /// Whether the actions held go out now: every robot owing the tick answered, or the
    /// partial bound passed, or the run is async, or a hello is among them.
    fn flush_now(&self, pending: &[shared::wire::Action]) -> bool {
        if pending.is_empty() {
            return false;
        }
        if self.timing == Timing::Async
            || pending.iter().any(|a| a.kind() == Some(ActionKind::Hello))
        {
            return true;
        }
        let mut owed = self.owed.lock().unwrap_or_else(|e| e.into_inner());
        for a in pending {
            if a.tick == owed.tick {
                owed.robots.remove(&a.robot);
            }
        }
        owed.robots.is_empty()
            || owed
                .since
                .is_some_and(|t| t.elapsed() >= self.partial_after)
    }
}

type FramePort = iceoryx2::port::publisher::Publisher<shared::ipc::Service, Frame, ()>;

/// What the frame loop remembers between batches.
struct Inbox {
    scratch: Box<Frame>,
    /// The broadcasts of the batch being delivered.
    broadcasts: Vec<shared::wire::Broadcast>,
    last_seq: Option<u64>,
    last_tick: BTreeMap<u32, u64>,
    max: usize,
}

impl Inbox {
    /// Whether `bytes` is robot `id`'s frame, one of ours for `tick` past its last (then
    /// it is in `scratch`).
    fn check(
        &mut self,
        id: u32,
        bytes: &[u8],
        tick: u64,
        robots: u32,
        ports: &BTreeMap<u32, FramePort>,
    ) -> bool {
        let ok = ports.contains_key(&id)
            && decode_frame(bytes, &self.broadcasts, &mut self.scratch).is_ok()
            && self.scratch.validate(id, robots).is_ok();
        if !ok {
            return false;
        }
        if !self.scratch.is_stop() {
            let fresh =
                self.scratch.tick == tick && self.last_tick.get(&id).is_none_or(|&t| tick > t);
            if !fresh {
                return false;
            }
            self.last_tick.insert(id, tick);
        }
        true
    }
}

/// The actions held for the next batch.
struct Outbox {
    pending: Vec<shared::wire::Action>,
    seq: u64,
    buf: Vec<u8>,
}

impl Outbox {
    /// Sends the actions held: their (newest) tick and number.
    fn send(
        &mut self,
        publisher: &zenoh::pubsub::Publisher<'_>,
        key: &RunKey,
    ) -> Result<(u64, u64)> {
        let tick = self.pending.iter().map(|a| a.tick).max().unwrap_or(0);
        let n = self.pending.len() as u64;
        let mut w = BatchWriter::new(std::mem::take(&mut self.buf), self.seq, tick);
        for a in self.pending.drain(..) {
            w.push(a.robot, |b| encode_action(&a, b));
        }
        self.seq += 1;
        let bytes = w.seal(key, UP);
        publisher
            .put(bytes)
            .wait()
            .map_err(|e| anyhow!("sending actions: {e}"))?;
        Ok((tick, n))
    }
}

/// A relay loop's recorder, when the run is traced (one that cannot open is given up:
/// the trace only observes).
pub fn recorder(out: &Option<TraceOut>) -> Option<Recorder> {
    out.as_ref().and_then(|t| Recorder::open(t).ok())
}
