//! The `radio-medium` process: the clock of a run over iceoryx2.
//!
//! It creates every service of the run, sized for the fleet: per robot `frame/<id>` and
//! `action/<id>` (one publisher, one subscriber, two nodes: nobody else can join), the
//! `snapshot` slice service to the supervisor, and the run's [`Doorbell`] for wake-ups
//! (futex words in shared memory instead of iceoryx2 event services, which cost four
//! system calls and two sockets per wake-up). It says `MADE <n>` on stdout as robots
//! `0..n` have their services (batches: a robot can start before the rest are made),
//! then `READY`, waits for every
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
mod frame_loan;
mod io;
pub mod life;
mod liveness;
mod lockstep;
mod monotonic;
pub mod ports;
mod report;

pub use frame_loan::loan_frame;
pub use report::MediumReport;

use crate::{Medium, MediumParams};
use anyhow::{bail, Context, Result};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use io::{Io, WAKE_BOUND};
use life::service_name;
use monotonic::monotonic_ns;
use serde::{Deserialize, Serialize};
use shared::clock::{RobotTiming, RunClock};
use shared::doorbell::Doorbell;
use shared::ipc::{self, Service};
use shared::lives::Lives;
use shared::scenario::{Scenario, Timing};
use shared::timeline::{Recorder, TraceOut};
use shared::wire::{Action, ActionKind, Frame, RobotTruth, SnapshotHeader, FRAME_STOP};
use std::cell::RefCell;
use std::io::Write;
use std::time::{Duration, Instant};

/// The largest ack window: how far ahead of the supervisor's acknowledgements the medium
/// may run.
pub const MAX_ACK_WINDOW: u64 = 256;
/// Subscriber buffer of the snapshot service (> [`MAX_ACK_WINDOW`], so nothing overflows).
pub const SNAPSHOT_BUFFER: usize = 2 * MAX_ACK_WINDOW as usize;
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
    // Lockstep workers sense their robots' frames; async frames are the channel's. With a
    // delay model the medium senses: the held broadcasts are its own.
    let sensing = (s.timing == Timing::Lockstep && params.delay.is_none()).then_some(&params);
    let plan = ports::PortsPlan {
        prefix,
        robots: s.robots,
        per: per_worker,
        timing: &timing,
        layout,
        sensing,
        root,
        made: &|n| {
            // Robots `0..n` may start: the supervisor needs no more than their services,
            // the doorbell and the lives (made above).
            println!("MADE {n}");
            let _ = std::io::stdout().flush();
        },
    };
    let ports = ports::Ports::create(&node, &config, &plan)?;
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
    // The supervisor starts its snapshot relay after READY, and its robots before: they
    // may all have said hello by then, and tick 0 must not go out to nobody.
    while snapshots.dynamic_config().number_of_subscribers() == 0 {
        if start.elapsed() > startup_limit {
            bail!("the supervisor did not subscribe to the snapshots within {startup_limit:?}");
        }
        if ipc::termination_requested() {
            return Ok(report);
        }
        std::thread::sleep(Duration::from_millis(1));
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
