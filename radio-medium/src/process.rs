//! The `radio-medium` process: the clock of a run over iceoryx2.
//!
//! It creates every service of the run, sized for the fleet: per robot `frame/<id>` and
//! `action/<id>` (one publisher, one subscriber, two nodes: nobody else can join), the
//! `snapshot` slice service to the supervisor, and the run's [`Doorbell`] for wake-ups
//! (futex words in shared memory instead of iceoryx2 event services, which cost four
//! system calls and two sockets per wake-up). It says `READY` on stdout, waits for every
//! robot's hello, then runs the run in one of two timing modes:
//!
//! - [`lockstep`] (default, deterministic): tick by tick — publish the truth, send each
//!   live robot its frame, collect the actions until all live robots answered or the
//!   deadline passed, step.
//! - [`asynchronous`]: physics on a fixed run-clock period, frames at their own rate,
//!   each robot's latest action applied at the next step, frames and broadcasts delayed
//!   and lost by the [`channel`] model.
//!
//! In both, a robot whose iceoryx2 node is dead is marked dead, and a dead robot that says
//! hello again (a respawn) is revived where it died. The supervisor acknowledges
//! snapshots; the medium never steps more than `ack_window` snapshots ahead of them, so no
//! snapshot is dropped. With a window of 1 the supervisor acts on snapshot `n` (faults)
//! before the world steps past it. At the end every robot gets a stop frame.
//!
//! Every message carries run-clock timestamps ([`shared::clock`]); the snapshot reports
//! the age of information and the control-loop latency. In lockstep they are figures
//! only: no decision reads a clock.

mod asynchronous;
mod channel;
pub mod life;
mod liveness;
mod lockstep;
pub mod ports;

use crate::{Medium, MediumParams};
use anyhow::{bail, Context, Result};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use ports::Mail;
use serde::{Deserialize, Serialize};
use shared::clock::{RobotTiming, RunClock};
use shared::doorbell::Doorbell;
use shared::ipc::{self, Service};
use shared::lives::Lives;
use shared::scenario::{Scenario, Timing};
use shared::timeline::{Kind, Recorder, TraceOut};
use shared::wire::{Action, ActionKind, Frame, RobotTruth, SnapshotHeader, FRAME_STOP};
use std::cell::RefCell;
use std::io::Write;
use std::time::{Duration, Instant};

/// The largest ack window: how far ahead of the supervisor's acknowledgements the medium
/// may run.
pub const MAX_ACK_WINDOW: u64 = 256;
/// Subscriber buffer of the snapshot service (> [`MAX_ACK_WINDOW`], so nothing overflows).
pub const SNAPSHOT_BUFFER: usize = 2 * MAX_ACK_WINDOW as usize;
/// Bound on one wait; every timeout drains what is pending.
const WAKE_BOUND: Duration = Duration::from_millis(20);
/// How often the nodes on lives not bound yet are looked at (a file each).
const NODES_EVERY: Duration = Duration::from_secs(1);
/// The supervisor is woken at least every this many snapshots.
const SNAPSHOT_WAKE_EVERY: u64 = 16;

/// What the supervisor hands the medium on stdin.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MediumInput {
    /// The validated scenario.
    pub scenario: Scenario,
    /// Initial `(x, y, heading)` of every robot.
    pub initial: Vec<(f64, f64, f64)>,
    /// Ticks the medium may run ahead of the supervisor's acks, `1..=MAX_ACK_WINDOW`.
    pub ack_window: u64,
    /// Where the medium records its timeline (`supervisor run --trace`), if it does.
    #[serde(default)]
    pub trace: Option<TraceOut>,
}

/// Counters the medium reports at the end.
#[derive(Debug, Default, Clone, Serialize)]
pub struct MediumReport {
    /// Ticks completed.
    pub ticks: u64,
    /// Deadline misses over the run (lockstep).
    pub deadline_misses: u64,
    /// Invalid samples dropped over the run.
    pub invalid_samples: u64,
    /// Frames published to robots.
    pub frames_sent: u64,
    /// Frames the channel model dropped (async).
    pub frames_dropped: u64,
    /// Broadcasts the robots sent (one per valid action).
    pub broadcasts_sent: u64,
    /// Broadcasts the channel model dropped (async).
    pub broadcasts_dropped: u64,
    /// Physics steps that started more than one period late (async).
    pub late_steps: u64,
    /// Robots declared dead because they stopped answering (async liveness).
    pub silent_deaths: u64,
}

/// The ports of one robot's services, medium side.
pub(crate) struct RobotPorts {
    pub(crate) frames: Publisher<Service, Frame, ()>,
    pub(crate) actions: Subscriber<Service, Action, ()>,
}

pub(crate) fn service_name(s: &str) -> Result<ServiceName> {
    s.try_into().with_context(|| format!("service name {s:?}"))
}

/// Creates robot `id`'s `frame/<id>/<life>` (one publisher, one subscriber: the robot's, so
/// no one else can listen) with the run's timing attribute, and returns its publisher.
/// The host agent creates remote robots' services with it too.
pub fn create_frame_port(
    node: &Node<Service>,
    id: u32,
    life: u32,
    timing: &str,
) -> Result<Publisher<Service, Frame, ()>> {
    Ok(life::frame_service(node, id, life, timing)?
        .publisher_builder()
        .create()?)
}

/// Creates robot `id`'s `action/<id>/<life>` (one publisher: the robot's, so no one can
/// speak as it) and returns its subscriber.
pub fn create_action_port(
    node: &Node<Service>,
    id: u32,
    life: u32,
) -> Result<Subscriber<Service, Action, ()>> {
    Ok(life::action_service(node, id, life)?
        .subscriber_builder()
        .create()?)
}

/// A frame sample to fill, without first writing all 17 KB of it: sensing writes the
/// header and the valid entries, and readers never look past the counts.
pub fn loan_frame(
    frames: &Publisher<Service, Frame, ()>,
) -> Result<iceoryx2::sample_mut::SampleMut<Service, Frame, ()>> {
    let sample = frames.loan_uninit()?;
    // SAFETY: a chunk is shared memory, zeroed by the OS when mapped and since holding
    // earlier frames; every bit pattern is a valid `Frame` (numbers and byte arrays only).
    Ok(unsafe { sample.assume_init() })
}

/// `CLOCK_MONOTONIC`, ns: the time base every process of the run shares.
pub(crate) fn monotonic_ns() -> u64 {
    use nix::time::{clock_gettime, ClockId};
    clock_gettime(ClockId::CLOCK_MONOTONIC).map_or(0, |t| {
        t.tv_sec() as u64 * 1_000_000_000 + t.tv_nsec() as u64
    })
}

/// Everything the timing loops share: the scenario, the ports, the doorbell, the clock and
/// the counters the supervisor's acks and the validators feed.
pub(crate) struct Io<'a> {
    pub(crate) s: &'a Scenario,
    pub(crate) n: usize,
    pub(crate) config: &'a iceoryx2::config::Config,
    pub(crate) ports: &'a ports::Ports,
    /// Wake-ups to and from the robots and the supervisor.
    pub(crate) bell: &'a Doorbell,
    mail: Vec<usize>,
    forwarded: Vec<(usize, Mail)>,
    /// Every robot's current life (this process writes it).
    pub(crate) lives: &'a Lives,
    /// Ports of processes that are not the run's found on robots' services since the
    /// last snapshot, and their samples dropped.
    pub(crate) foreign_ports: u32,
    pub(crate) foreign_samples: u32,
    ack_sub: &'a Subscriber<Service, u64, ()>,
    snap_pub: &'a Publisher<Service, [RobotTruth], SnapshotHeader>,
    snap_notifier: &'a Notifier<Service>,
    /// The run clock.
    pub(crate) clock: RunClock,
    /// Invalid samples since the last snapshot.
    pub(crate) invalid: u32,
    /// The newest snapshot the supervisor acknowledged.
    pub(crate) last_ack: Option<u64>,
    /// The ack window.
    pub(crate) window: u64,
    /// Which robots' processes are gone.
    liveness: liveness::Liveness,
    /// Removes dead robots' iceoryx2 resources off the tick.
    cleaner: liveness::Cleaner,
    /// When the lives not bound yet were last looked at, and their nodes.
    guarded: Instant,
    guarded_nodes: Instant,
    /// The medium's timeline, when traced.
    trace: RefCell<Option<Recorder>>,
}

impl Io<'_> {
    /// `CLOCK_MONOTONIC` when tracing, else 0 (no clock read).
    #[inline]
    pub(crate) fn trace_now(&self) -> u64 {
        if self.trace.borrow().is_some() {
            monotonic_ns()
        } else {
            0
        }
    }

    /// Records a span (or, with `start == end`, an instant or a counter) when tracing.
    #[inline]
    pub(crate) fn mark(&self, kind: Kind, tick: u64, start: u64, end: u64, value: u64) {
        if let Some(r) = self.trace.borrow_mut().as_mut() {
            r.span(kind, tick, start, end, value);
        }
    }

    /// Run-clock time now, ns.
    pub(crate) fn now_ns(&self) -> u64 {
        self.clock.run_ns(monotonic_ns())
    }

    /// Whether the flow control lets the world step from `tick` to `tick + 1`: snapshot
    /// `tick + 1 − window` must be acknowledged.
    pub(crate) fn may_step(&self, tick: u64) -> bool {
        !self
            .last_ack
            .map_or(tick + 1 > self.window, |a| a + self.window < tick + 1)
    }

    /// Unless something is already waiting, one wait of at most `wait` for the doorbell;
    /// then drains the acks and the subscribers of the robots that posted and of those in
    /// `which` (a post may have been missed). Calls `on_action(robot, action,
    /// received_at_ns)` with each valid action. Returns false on a termination request.
    pub(crate) fn pump(
        &mut self,
        wait: Duration,
        which: &mut dyn Iterator<Item = usize>,
        on_action: &mut dyn FnMut(usize, Action, u64),
    ) -> Result<bool> {
        let mut mail = std::mem::take(&mut self.mail);
        mail.clear();
        let ports = self.ports;
        // Workers forward what their robots sent: drain them all, the robots are theirs.
        let mut forwarded = std::mem::take(&mut self.forwarded);
        forwarded.clear();
        let take = |mail: &mut Vec<usize>, forwarded: &mut Vec<(usize, Mail)>| {
            if ports.direct() {
                self.bell.take_mail(|i| mail.push(i as usize));
                Ok(())
            } else {
                ports
                    .drain_forwarded(&mut |i, a| forwarded.push((i, a)))
                    .map(|_| ())
            }
        };
        // Read the word before looking, so a post after the look moves it and ends the wait.
        let seen = self.bell.medium_seq();
        take(&mut mail, &mut forwarded)?;
        if mail.is_empty() && forwarded.is_empty() && !self.drain_acks() && !wait.is_zero() {
            self.bell.wait_medium(seen, wait);
            take(&mut mail, &mut forwarded)?;
            self.drain_acks();
        }
        if ipc::termination_requested() {
            self.mail = mail;
            self.forwarded = forwarded;
            return Ok(false);
        }
        for &(i, m) in &forwarded {
            self.accept(i, m, on_action);
        }
        for &i in &mail {
            self.drain(i, on_action);
        }
        if ports.direct() {
            for i in which {
                self.drain(i, on_action);
            }
        }
        self.mail = mail;
        self.forwarded = forwarded;
        Ok(true)
    }

    /// Takes the supervisor's acks; whether there was one.
    fn drain_acks(&mut self) -> bool {
        let mut any = false;
        while let Ok(Some(a)) = self.ack_sub.receive() {
            self.last_ack = Some(self.last_ack.map_or(*a.payload(), |l| l.max(*a.payload())));
            any = true;
        }
        any
    }

    /// Drains robot `i`'s action subscriber (with workers: everything its worker
    /// forwarded).
    pub(crate) fn drain(&mut self, i: usize, on_action: &mut dyn FnMut(usize, Action, u64)) {
        let ports = self.ports;
        ports.drain(i, &mut |r, m| self.accept(r, m, on_action));
    }

    /// Hands robot `i`'s action on if it is valid for robot `i`, else drops and counts it;
    /// learns the process of a hello, counts what foreign processes sent, and moves a
    /// robot whose life they hold to its next one.
    fn accept(&mut self, i: usize, m: Mail, on_action: &mut dyn FnMut(usize, Action, u64)) {
        let a = match m {
            Mail::Action(a) => a,
            Mail::Hello(a, pid) => {
                self.liveness.bind(i, pid);
                a
            }
            Mail::Foreign(k) => {
                self.foreign_samples = self.foreign_samples.saturating_add(k);
                return;
            }
            Mail::ForeignPorts(k) => {
                self.foreign_ports = self.foreign_ports.saturating_add(k);
                return;
            }
            // Counted when the worker drops the life (`ForeignPorts`).
            Mail::Intruded(k) => {
                tracing::warn!(
                    robot = i,
                    foreign = k,
                    "a robot's life held by another process: its next life"
                );
                self.next_life(i as u32);
                return;
            }
        };
        match a.validate(i as u32, self.s.robots) {
            Ok(()) => on_action(i, a, self.clock.run_ns(monotonic_ns())),
            Err(e) => {
                self.invalid += 1;
                tracing::warn!(robot = i, error = %e, "dropping invalid action");
            }
        }
    }

    /// Moves robot `i` to its next life ([`ports::Ports::next_life`]); a failure to make
    /// the new services leaves it where it is (it said no hello there: it stays dead).
    pub(crate) fn next_life(&mut self, i: u32) {
        match self.ports.next_life(i, self.lives, self.bell) {
            Ok(k) => self.foreign_ports = self.foreign_ports.saturating_add(k),
            Err(e) => tracing::warn!(robot = i, error = %e, "cannot make the robot's next life"),
        }
    }

    /// Without port workers: gives up every life not bound yet that processes other than
    /// the run's hold (ports at most every [`WAKE_BOUND`], nodes every [`NODES_EVERY`]).
    /// Workers do it for their robots and say so.
    pub(crate) fn guard_lives(&mut self) {
        if self.guarded.elapsed() < WAKE_BOUND || !self.ports.direct() {
            return;
        }
        self.guarded = Instant::now();
        let nodes = self.guarded_nodes.elapsed() >= NODES_EVERY;
        if nodes {
            self.guarded_nodes = self.guarded;
        }
        let ports = self.ports;
        // Counted as each life goes (`next_life`).
        for (i, found) in ports.intruded(&mut (0..self.n), nodes) {
            tracing::warn!(
                robot = i,
                ?found,
                "a robot's life held by another process: its next life"
            );
            self.next_life(i);
        }
    }

    /// Publishes the truth with `header` (stamped now). Wakes the supervisor only every
    /// [`SNAPSHOT_WAKE_EVERY`] ticks, at the last and when it acts on each snapshot
    /// (window 1): it drains all it has when it wakes, and one wake-up per tick would be
    /// a third process woken per tick.
    pub(crate) fn publish_snapshot(
        &self,
        header: &mut SnapshotHeader,
        medium: &Medium,
    ) -> Result<()> {
        let t0 = self.trace_now();
        header.published_at_ns = self.now_ns();
        let mut sample = self.snap_pub.loan_slice_uninit(self.n)?;
        *sample.user_header_mut() = *header;
        let sample = sample.write_from_fn(|i| medium.world().robots[i]);
        sample.send()?;
        if t0 != 0 {
            let t1 = self.trace_now();
            self.mark(Kind::Snapshot, header.tick, t0, t1, 0);
            self.mark(Kind::Aoi, header.tick, t1, t1, header.aoi_p50_us.into());
            self.mark(
                Kind::Latency,
                header.tick,
                t1,
                t1,
                header.latency_p50_us.into(),
            );
        }
        if self.window == 1 || header.last == 1 || header.tick.is_multiple_of(SNAPSHOT_WAKE_EVERY) {
            self.wake_supervisor()?;
        }
        Ok(())
    }

    /// Wakes the supervisor (before waiting for its acks).
    pub(crate) fn wake_supervisor(&self) -> Result<()> {
        self.snap_notifier.notify()?;
        Ok(())
    }

    /// Robot `id` is dead: it stops moving, and the services of its life go (nothing it or
    /// anyone sends there is read any more); its next life's are made for a respawn.
    pub(crate) fn declare_dead(&mut self, medium: &mut Medium, id: u32) {
        medium.kill(id);
        self.next_life(id);
    }

    /// Of `candidates`, the robots the medium thinks alive whose node is dead or gone:
    /// marks them dead, frees their ports for a respawn, and returns them.
    pub(crate) fn reap_dead_nodes(
        &mut self,
        medium: &mut Medium,
        tick: u64,
        candidates: &[usize],
    ) -> Vec<u32> {
        let alive: Vec<usize> = candidates
            .iter()
            .copied()
            .filter(|&i| medium.is_alive(i as u32))
            .collect();
        let t0 = Instant::now();
        let dead: Vec<u32> = self
            .liveness
            .gone(self.config, &alive, |i| medium.revivals(i as u32))
            .into_iter()
            .map(|i| i as u32)
            .collect();
        for &id in &dead {
            tracing::info!(robot = id, tick, "robot's node is dead or gone");
            self.declare_dead(medium, id);
        }
        if !dead.is_empty() {
            tracing::info!(checked = ?t0.elapsed(), "liveness check");
            self.cleaner.request();
        }
        dead
    }
}

/// The median and the 99th percentile (nearest rank) of `ns` values, in µs; 0 when empty.
pub(crate) fn percentiles_us(values: &mut [u64]) -> (u32, u32) {
    if values.is_empty() {
        return (0, 0);
    }
    values.sort_unstable();
    let rank = |p: f64| {
        let k = ((p * values.len() as f64).ceil() as usize).clamp(1, values.len());
        (values[k - 1] / 1000).min(u64::from(u32::MAX)) as u32
    };
    (rank(0.5), rank(0.99))
}

/// Runs the medium of the run with iceoryx2 prefix `prefix`.
pub fn run(prefix: &str, input: MediumInput) -> Result<MediumReport> {
    let s = input.scenario;
    s.validate().map_err(|e| anyhow::anyhow!("scenario: {e}"))?;
    if input.initial.len() != s.robots as usize {
        bail!(
            "initial layout has {} robots, the scenario {}",
            input.initial.len(),
            s.robots
        );
    }
    if input
        .initial
        .iter()
        .any(|p| !(p.0.is_finite() && p.1.is_finite() && p.2.is_finite()))
    {
        bail!("initial layout holds a non-finite number");
    }
    if !(1..=MAX_ACK_WINDOW).contains(&input.ack_window) {
        bail!(
            "ack_window {} outside 1..={MAX_ACK_WINDOW}",
            input.ack_window
        );
    }
    let n = s.robots as usize;
    let trace = match &input.trace {
        Some(t) => Some(
            Recorder::open(t).with_context(|| format!("opening its trace {}", t.path.display()))?,
        ),
        None => None,
    };
    let clock = RunClock {
        epoch_ns: monotonic_ns(),
        time_scale: if s.timing == Timing::Async {
            s.asynchronous.time_scale
        } else {
            1.0
        },
    };
    let timing = RobotTiming::for_scenario(&s, clock).to_attribute();
    // The run counts as alive while the medium lives (see `cleanup::RunLock`).
    let _lock = crate::cleanup::RunLock::join(prefix)
        .map_err(|e| tracing::warn!("cannot join the run's owner lock: {e}"))
        .ok();
    let config = ipc::config(prefix).map_err(anyhow::Error::msg)?;
    let node = NodeBuilder::new()
        .name(&NodeName::new(ipc::MEDIUM_NODE)?)
        .config(&config)
        .create::<Service>()
        .context("creating node")?;
    // Before anyone else opens them: no other user may write a file of the run.
    crate::cleanup::make_run_files_private(prefix).context("making the run's files private")?;
    let per_worker = ports::robots_per_worker(s.robots, s.robots_per_port_worker);
    // Before the ports: port workers open them.
    let bell = Doorbell::create_with_ports(prefix, s.robots, per_worker)?;
    let lives = Lives::create(prefix, s.robots)?;
    // The robots are the supervisor's (children, or a fork server's children): only its
    // kin may hold a robot's life.
    let root = nix::unistd::getppid().as_raw() as u32;
    let layout = s.affinity.layout(s.robots, s.timing);
    let params = MediumParams::from_scenario(&s);
    // Lockstep workers sense their robots' frames; async frames are the channel's.
    let sensing = (s.timing == Timing::Lockstep).then_some(&params);
    let ports = ports::Ports::create(
        &node, &config, prefix, s.robots, per_worker, &timing, layout, sensing, root,
    )?;
    let snap_name = service_name(ipc::SNAPSHOT_SERVICE)?;
    let snapshots = node
        .service_builder(&snap_name)
        .publish_subscribe::<[RobotTruth]>()
        .user_header::<SnapshotHeader>()
        .max_publishers(1)
        .max_subscribers(2)
        .max_nodes(3)
        .subscriber_max_buffer_size(SNAPSHOT_BUFFER)
        .history_size(0)
        .create()
        .context("creating snapshot service")?;
    let snap_pub = snapshots
        .publisher_builder()
        .initial_max_slice_len(n)
        .create()?;
    let snap_evt = node
        .service_builder(&snap_name)
        .event()
        .max_notifiers(1)
        .max_listeners(2)
        .max_nodes(3)
        .create()?;
    let snap_notifier = snap_evt.notifier_builder().create()?;
    let ack_name = service_name(ipc::ACK_SERVICE)?;
    let acks = node
        .service_builder(&ack_name)
        .publish_subscribe::<u64>()
        .max_publishers(1)
        .max_subscribers(1)
        .max_nodes(2)
        .subscriber_max_buffer_size(16)
        .create()?;
    let ack_sub = acks.subscriber_builder().create()?;
    // Start-up and async: every post wakes the medium.
    bell.expect(0);
    // Installs the signal handler before anyone can signal us.
    ipc::catch_termination();

    let initial = crate::initial_truth(&input.initial);
    let mut medium = Medium::new(params, initial);

    crate::cleanup::make_run_files_private(prefix).context("making the run's files private")?;
    println!("READY");
    std::io::stdout().flush()?;

    let mut io = Io {
        s: &s,
        n,
        config: &config,
        ports: &ports,
        bell: &bell,
        mail: Vec::with_capacity(n),
        forwarded: Vec::with_capacity(n),
        lives: &lives,
        foreign_ports: 0,
        foreign_samples: 0,
        guarded: Instant::now(),
        guarded_nodes: Instant::now(),
        trace: RefCell::new(trace),
        ack_sub: &ack_sub,
        snap_pub: &snap_pub,
        snap_notifier: &snap_notifier,
        clock,
        invalid: 0,
        last_ack: None,
        window: input.ack_window,
        liveness: liveness::Liveness::new(n, root),
        cleaner: liveness::Cleaner::new(&config),
    };
    let mut report = MediumReport::default();

    // Start-up: every robot says hello.
    let start = Instant::now();
    let startup_limit = Duration::from_secs(30) + Duration::from_millis(20 * n as u64);
    let mut hello = vec![false; n];
    let mut greeted = 0usize;
    while greeted < n {
        if start.elapsed() > startup_limit {
            bail!("only {greeted} of {n} robots said hello within {startup_limit:?}");
        }
        io.guard_lives();
        let missing: Vec<usize> = (0..n).filter(|&i| !hello[i]).collect();
        let ok = io.pump(WAKE_BOUND, &mut missing.into_iter(), &mut |i, a, _| {
            if a.kind() == Some(ActionKind::Hello) && !hello[i] {
                hello[i] = true;
                greeted += 1;
            }
        })?;
        if !ok {
            return Ok(report);
        }
    }
    tracing::info!(
        robots = n,
        ms = start.elapsed().as_millis() as u64,
        "fleet registered"
    );

    match s.timing {
        Timing::Lockstep => lockstep::run(&mut io, &mut medium, &mut report)?,
        Timing::Async => asynchronous::run(&mut io, &mut medium, &mut report)?,
    }
    tracing::info!(
        frames_sent = report.frames_sent,
        frames_dropped = report.frames_dropped,
        broadcasts_sent = report.broadcasts_sent,
        broadcasts_dropped = report.broadcasts_dropped,
        late_steps = report.late_steps,
        silent_deaths = report.silent_deaths,
        "channel totals"
    );

    // Tell every robot to stop; they exit on their own and the supervisor reaps them.
    for i in 0..n {
        let now = io.now_ns();
        let sent = ports.send_frame(i, |fr| {
            *fr = Frame::empty(i as u32, 0);
            fr.flags = FRAME_STOP;
            fr.sent_at_ns = now;
        });
        if sent.is_ok() && ports.direct() {
            bell.ring_robot(i as u32);
        }
    }
    ports.shutdown(&bell);
    bell.ring_everyone();
    Ok(report)
}

/// Whether any robot node of the run is still alive.
pub fn any_robot_alive(prefix: &str) -> bool {
    let Ok(config) = ipc::config(prefix) else {
        return false;
    };
    let mut alive = false;
    let _ = Node::<Service>::list(&config, |state| {
        if let NodeState::Alive(_) = state {
            alive = true;
            return CallbackProgression::Stop;
        }
        CallbackProgression::Continue
    });
    alive
}

/// A hello from a robot the medium considers dead is a respawn: it rejoins where it died.
/// Returns whether it did.
fn revive_on_hello(medium: &mut Medium, id: usize, a: Action) -> bool {
    if a.kind() == Some(ActionKind::Hello) && !medium.is_alive(id as u32) {
        tracing::info!(robot = id, "respawned robot said hello");
        medium.revive(id as u32, None);
        return true;
    }
    false
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_are_nearest_rank_in_microseconds() {
        assert_eq!(percentiles_us(&mut []), (0, 0));
        assert_eq!(percentiles_us(&mut [5_000]), (5, 5));
        let mut v: Vec<u64> = (1..=100).rev().map(|k| k * 1000).collect();
        assert_eq!(percentiles_us(&mut v), (50, 99));
        let mut w: Vec<u64> = (1..=12).map(|k| k * 1000).collect();
        assert_eq!(
            percentiles_us(&mut w),
            (6, 12),
            "with few robots p99 is the largest"
        );
    }
}
