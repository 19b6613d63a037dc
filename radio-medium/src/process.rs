//! The `radio-medium` process: the lockstep clock over iceoryx2.
//!
//! It creates every service of the run, sized for the fleet: per robot `frame/<id>` and
//! `action/<id>` (one publisher, one subscriber, two nodes: nobody else can join) with
//! paired event services, and the `snapshot` slice service to the supervisor. It says
//! `READY` on stdout, waits for every robot's hello, then runs the ticks: publish the
//! truth, send each live robot its frame, collect the actions until all live robots
//! answered or the deadline passed, step. A robot whose iceoryx2 node is dead is marked
//! dead at once, and a dead robot that says hello again (a respawn) is revived where it
//! died. The supervisor acknowledges snapshots; the medium never starts a tick more than
//! `ack_window` ticks ahead of them, so no snapshot is dropped. With a window of 1 the
//! supervisor acts on snapshot `n` (faults) before any robot sees frame `n`.

use crate::{Medium, MediumParams};
use anyhow::{bail, Context, Result};
use iceoryx2::node::NodeView;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use serde::{Deserialize, Serialize};
use shared::ipc::{self, Service};
use shared::scenario::Scenario;
use shared::wire::{Action, ActionKind, Frame, RobotTruth, SnapshotHeader, FRAME_STOP};
use std::collections::BTreeMap;
use std::io::Write;
use std::time::{Duration, Instant};

/// The largest ack window: how far ahead of the supervisor's acknowledgements the medium
/// may run.
pub const MAX_ACK_WINDOW: u64 = 256;
/// Subscriber buffer of the snapshot service (> [`MAX_ACK_WINDOW`], so nothing overflows).
pub const SNAPSHOT_BUFFER: usize = 2 * MAX_ACK_WINDOW as usize;
/// Bound on one WaitSet wait; every timeout drains everything (lost wake-ups).
const WAKE_BOUND: Duration = Duration::from_millis(20);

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
}

/// Counters the medium reports at the end.
#[derive(Debug, Default, Clone, Serialize)]
pub struct MediumReport {
    /// Ticks completed.
    pub ticks: u64,
    /// Deadline misses over the run.
    pub deadline_misses: u64,
    /// Invalid samples dropped over the run.
    pub invalid_samples: u64,
}

struct RobotPorts {
    frames: iceoryx2::port::publisher::Publisher<Service, Frame, ()>,
    frame_notifier: iceoryx2::port::notifier::Notifier<Service>,
    actions: Subscriber<Service, Action, ()>,
    action_listener: Listener<Service>,
}

fn service_name(s: &str) -> Result<ServiceName> {
    s.try_into().with_context(|| format!("service name {s:?}"))
}

fn create_robot_ports(node: &Node<Service>, id: u32) -> Result<RobotPorts> {
    let f = service_name(&ipc::frame_service(id))?;
    let a = service_name(&ipc::action_service(id))?;
    let frame_svc = node
        .service_builder(&f)
        .publish_subscribe::<Frame>()
        .max_publishers(1)
        .max_subscribers(1)
        .max_nodes(2)
        .subscriber_max_buffer_size(2)
        .history_size(0)
        .create()
        .with_context(|| format!("creating {f}"))?;
    let frame_evt = node
        .service_builder(&f)
        .event()
        .max_notifiers(1)
        .max_listeners(1)
        .max_nodes(2)
        .create()?;
    let action_svc = node
        .service_builder(&a)
        .publish_subscribe::<Action>()
        .max_publishers(1)
        .max_subscribers(1)
        .max_nodes(2)
        .subscriber_max_buffer_size(4)
        .history_size(0)
        .create()
        .with_context(|| format!("creating {a}"))?;
    let action_evt = node
        .service_builder(&a)
        .event()
        .max_notifiers(1)
        .max_listeners(1)
        .max_nodes(2)
        .create()?;
    Ok(RobotPorts {
        frames: frame_svc.publisher_builder().create()?,
        frame_notifier: frame_evt.notifier_builder().create()?,
        actions: action_svc.subscriber_builder().create()?,
        action_listener: action_evt.listener_builder().create()?,
    })
}

/// Robot ids whose iceoryx2 node is present and not dead. A robot missing from it has
/// died (a dead node) or exited (its node is gone).
fn present_robot_nodes(config: &iceoryx2::config::Config, robots: usize) -> Vec<bool> {
    let mut present = vec![false; robots];
    let _ = Node::<Service>::list(config, |state| {
        let name = match &state {
            NodeState::Alive(v) => v.details().as_ref().map(|d| d.name().as_str().to_string()),
            NodeState::Dead(_) => None,
            // Not readable right now: do not declare anything dead on its account.
            NodeState::Inaccessible(_) | NodeState::Undefined(_) => {
                present.iter_mut().for_each(|p| *p = true);
                return CallbackProgression::Stop;
            }
        };
        if let Some(id) = name.and_then(|n| n.strip_prefix("robot-").and_then(|s| s.parse::<usize>().ok())) {
            if id < robots {
                present[id] = true;
            }
        }
        CallbackProgression::Continue
    });
    present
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
        bail!("ack_window {} outside 1..={MAX_ACK_WINDOW}", input.ack_window);
    }
    let window = input.ack_window;
    let n = s.robots as usize;
    let config = ipc::config(prefix).map_err(anyhow::Error::msg)?;
    let node = NodeBuilder::new()
        .name(&NodeName::new(ipc::MEDIUM_NODE)?)
        .config(&config)
        .create::<Service>()
        .context("creating node")?;
    let ports: Vec<RobotPorts> = (0..n as u32)
        .map(|i| create_robot_ports(&node, i))
        .collect::<Result<_>>()?;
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
    let ack_evt = node
        .service_builder(&ack_name)
        .event()
        .max_notifiers(1)
        .max_listeners(1)
        .max_nodes(2)
        .create()?;
    let ack_listener = ack_evt.listener_builder().create()?;

    let waitset = WaitSetBuilder::new().create::<Service>()?;
    let mut guard_ids = BTreeMap::new();
    let mut guards = Vec::with_capacity(n);
    for (i, p) in ports.iter().enumerate() {
        let g = waitset.attach_notification(&p.action_listener)?;
        guard_ids.insert(WaitSetAttachmentId::from_guard(&g), i);
        guards.push(g);
    }
    let ack_guard = waitset.attach_notification(&ack_listener)?;
    let ack_id = WaitSetAttachmentId::from_guard(&ack_guard);

    let initial: Vec<RobotTruth> = input
        .initial
        .iter()
        .map(|&(x, y, h)| RobotTruth {
            x,
            y,
            heading: shared::geometry::wrap_angle(h),
            state: 0,
            alive: 1,
            _pad: [0; 6],
        })
        .collect();
    let mut medium = Medium::new(MediumParams::from_scenario(&s), initial);

    println!("READY");
    std::io::stdout().flush()?;

    let mut report = MediumReport::default();
    let mut invalid = 0u32;
    let mut last_ack: Option<u64> = None;
    let mut signalled = false;
    // One wait, then drain the given robots' listeners and subscribers; calls `on_action`
    // with each valid action. Returns false on a termination request.
    let pump = |wait: Duration,
                which: &mut dyn Iterator<Item = usize>,
                on_action: &mut dyn FnMut(usize, Action),
                invalid: &mut u32,
                last_ack: &mut Option<u64>|
     -> Result<bool> {
        let mut fired: Vec<usize> = Vec::new();
        let r = waitset.wait_and_process_once_with_timeout(
            |id| {
                if id == ack_id {
                    // Acks are drained below on every wake-up anyway.
                } else if let Some(&i) = guard_ids.get(&id) {
                    fired.push(i);
                }
                CallbackProgression::Continue
            },
            wait,
        );
        match r {
            Ok(WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt) => {
                return Ok(false)
            }
            Ok(_) => {}
            Err(e) => bail!("waitset: {e:?}"),
        }
        let _ = ack_listener.try_wait(|_| {});
        while let Ok(Some(a)) = ack_sub.receive() {
            *last_ack = Some(last_ack.map_or(*a.payload(), |l| l.max(*a.payload())));
        }
        // Drain the robots that fired and, since a wake-up can be lost, the ones asked for.
        for i in fired.into_iter().chain(which) {
            let p = &ports[i];
            let _ = p.action_listener.try_wait(|_| {});
            loop {
                match p.actions.receive() {
                    Ok(Some(sample)) => {
                        let a = *sample.payload();
                        match a.validate(i as u32, s.robots) {
                            Ok(()) => on_action(i, a),
                            Err(e) => {
                                *invalid += 1;
                                tracing::warn!(robot = i, error = %e, "dropping invalid action");
                            }
                        }
                    }
                    Ok(None) => break,
                    Err(e) => {
                        tracing::warn!(robot = i, error = ?e, "receive failed");
                        break;
                    }
                }
            }
        }
        Ok(true)
    };

    // Start-up: every robot says hello.
    let start = Instant::now();
    let startup_limit = Duration::from_secs(30) + Duration::from_millis(20 * n as u64);
    let mut hello = vec![false; n];
    let mut greeted = 0usize;
    while greeted < n {
        if start.elapsed() > startup_limit {
            bail!("only {greeted} of {n} robots said hello within {startup_limit:?}");
        }
        let missing: Vec<usize> = (0..n).filter(|&i| !hello[i]).collect();
        let ok = pump(
            WAKE_BOUND,
            &mut missing.into_iter(),
            &mut |i, a| {
                if a.kind() == Some(ActionKind::Hello) && !hello[i] {
                    hello[i] = true;
                    greeted += 1;
                }
            },
            &mut invalid,
            &mut last_ack,
        )?;
        if !ok {
            return Ok(report);
        }
    }
    tracing::info!(
        robots = n,
        ms = start.elapsed().as_millis() as u64,
        "fleet registered"
    );

    let deadline = Duration::from_millis(s.deadline_ms);
    let mut header = SnapshotHeader {
        robots: s.robots,
        ..Default::default()
    };
    let mut actions: Vec<Option<Action>> = vec![None; n];
    let mut step_wall = Duration::ZERO;
    let period = Duration::from_millis(s.tick_period_ms);
    let mut tick_started: Option<Instant> = None;
    for tick in 0..=s.steps {
        header.tick = tick;
        header.live = medium.live();
        header.invalid_samples = std::mem::take(&mut invalid);
        header.step_wall_ns = step_wall.as_nanos() as u64;
        header.last = u32::from(tick == s.steps);
        let mut sample = snap_pub.loan_slice_uninit(n)?;
        *sample.user_header_mut() = header;
        let sample = sample.write_from_fn(|i| medium.world().robots[i]);
        sample.send()?;
        snap_notifier.notify()?;
        report.ticks = tick;
        if tick == s.steps {
            break;
        }
        // Flow control: start tick n only once snapshot n + 1 - window is acknowledged.
        while last_ack.map_or(tick + 1 > window, |a| a + window < tick + 1) {
            if !pump(WAKE_BOUND, &mut std::iter::empty(), &mut |i, a| revive_on_hello(&mut medium, i, a), &mut invalid, &mut last_ack)? {
                signalled = true;
                break;
            }
        }
        if signalled {
            break;
        }
        // Pacing: a tick takes at least tick_period_ms of wall time.
        if let Some(prev) = tick_started {
            let until = prev + period;
            while Instant::now() < until {
                let slice = (until - Instant::now()).min(WAKE_BOUND);
                if !pump(slice, &mut std::iter::empty(), &mut |i, a| revive_on_hello(&mut medium, i, a), &mut invalid, &mut last_ack)? {
                    signalled = true;
                    break;
                }
            }
        }
        if signalled {
            break;
        }
        tick_started = Some(Instant::now());
        // A respawned robot's hello can miss its wake-up (iceoryx2 0.10 loses wake-ups
        // when a listener has had several notifiers): look at the dead robots every tick.
        let dead: Vec<usize> = (0..n).filter(|&i| !medium.is_alive(i as u32)).collect();
        if !dead.is_empty() && !pump(Duration::ZERO, &mut dead.into_iter(), &mut |i, a| revive_on_hello(&mut medium, i, a), &mut invalid, &mut last_ack)? {
            break;
        }

        let t0 = Instant::now();
        header = SnapshotHeader {
            robots: s.robots,
            ..Default::default()
        };
        actions.iter_mut().for_each(|a| *a = None);
        let mut pending: Vec<bool> = (0..n as u32).map(|i| medium.is_alive(i)).collect();
        let mut waiting = pending.iter().filter(|&&p| p).count();
        for i in 0..n {
            if !pending[i] {
                continue;
            }
            let mut f = ports[i].frames.loan()?;
            let st = medium.sense_into(tick, i as u32, f.payload_mut());
            header.truncated_neighbours += st.truncated;
            f.send()?;
            ports[i].frame_notifier.notify()?;
            header.frames_sent += 1;
        }
        let tick_deadline = t0 + deadline;
        let mut last_liveness = Instant::now();
        while waiting > 0 {
            let now = Instant::now();
            if now >= tick_deadline {
                break;
            }
            let slice = (tick_deadline - now).min(WAKE_BOUND);
            let stragglers: Vec<usize> = if last_liveness.elapsed() >= WAKE_BOUND {
                (0..n).filter(|&i| pending[i]).collect()
            } else {
                Vec::new()
            };
            let ok = pump(
                slice,
                &mut stragglers.into_iter(),
                &mut |i, a| {
                    if a.kind() == Some(ActionKind::Act) && a.tick == tick && pending[i] {
                        actions[i] = Some(a);
                        pending[i] = false;
                        waiting -= 1;
                    } else {
                        revive_on_hello(&mut medium, i, a);
                    }
                },
                &mut invalid,
                &mut last_ack,
            )?;
            if !ok {
                signalled = true;
                break;
            }
            if waiting > 0 && last_liveness.elapsed() >= WAKE_BOUND {
                last_liveness = Instant::now();
                let present = present_robot_nodes(&config, n);
                let dead: Vec<u32> = (0..n as u32).filter(|&i| medium.is_alive(i) && !present[i as usize]).collect();
                for &id in &dead {
                    tracing::info!(robot = id, tick, "robot's node is dead or gone");
                    medium.kill(id);
                    if pending[id as usize] {
                        pending[id as usize] = false;
                        waiting -= 1;
                    }
                }
                if !dead.is_empty() {
                    // Free the dead robot's ports so that a respawned one can take them.
                    let c = node.try_cleanup_dead_nodes();
                    tracing::info!(?c, "dead-node cleanup");
                }
            }
        }
        if signalled {
            break;
        }
        header.deadline_misses = waiting as u32;
        report.deadline_misses += waiting as u64;
        header.actions_received = actions.iter().filter(|a| a.is_some()).count() as u32;
        medium.step(&actions);
        step_wall = t0.elapsed();
    }
    report.invalid_samples += u64::from(header.invalid_samples);

    // Tell every robot to stop; they exit on their own and the supervisor reaps them.
    for (i, p) in ports.iter().enumerate() {
        if let Ok(mut f) = p.frames.loan() {
            let fr = f.payload_mut();
            fr.robot = i as u32;
            fr.flags = FRAME_STOP;
            let _ = f.send();
            let _ = p.frame_notifier.notify();
        }
    }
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
fn revive_on_hello(medium: &mut Medium, id: usize, a: Action) {
    if a.kind() == Some(ActionKind::Hello) && !medium.is_alive(id as u32) {
        tracing::info!(robot = id, "respawned robot said hello");
        medium.revive(id as u32, None);
    }
}
