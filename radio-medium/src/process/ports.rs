//! Where the medium's side of the robots' services lives.
//!
//! Each robot has its own `frame/<id>` and `action/<id>` services (one publisher, one
//! subscriber: a robot reads only its frame and speaks only as itself). iceoryx2 keeps a
//! file descriptor open for every segment a port maps — ten per robot on the medium's
//! side — so the medium alone cannot hold more than about 1,900 robots under a hard
//! `RLIMIT_NOFILE` of 20,000. So:
//!
//! - [`Ports::Direct`]: small fleets (up to [`DIRECT_UP_TO`] robots, unless the scenario
//!   asks for workers): the medium holds every robot's publisher and subscriber;
//! - [`Ports::Workers`]: bigger fleets: port worker processes ([`worker`]) of
//!   `robots_per_port_worker` robots each hold them, and the medium talks to each worker
//!   over two iceoryx2 services, `port/<k>/frame` and `port/<k>/action` (ten descriptors
//!   per worker, not per robot). Robots see exactly the same services either way.
//!
//! A frame for a worker (async, and the stop frames) carries a [`PortFrame`] header; the
//! worker forwards it and wakes its robot. A forwarded action carries the robot it came
//! from ([`Forwarded`]: the worker took it from that robot's own service, so a robot
//! still cannot speak as another). In lockstep the medium hands the workers the
//! [`world`] of each tick instead of frames, and each worker senses its own robots' frames.
//!
//! Whoever holds a robot's services binds each of its lives to the robot process that
//! said hello on it ([`super::life`]); the medium alone moves a robot to its next life
//! (in the run's [`Lives`]): when it declares the robot dead, and when a process that is
//! not the run's holds a port of a life not bound yet. A worker follows the lives
//! segment, binds, and tells the medium what it bound ([`Forwarded::HELLO`], with the
//! robot's pid), what foreign samples it dropped and which life was intruded on.

pub mod worker;
pub mod world;

use super::frame_loan::loan_frame;
use super::life::{Intruders, LifePorts, Received};
use crate::{Medium, MediumParams};
use anyhow::{bail, Context, Result};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use serde::{Deserialize, Serialize};
use shared::doorbell::{Doorbell, GROUP};
use shared::ipc::Service;
use shared::lives::Lives;
use shared::scenario::CpuLayout;
use shared::wire::{Action, Frame};
use std::cell::RefCell;
use std::io::{BufRead, BufReader, Write};
use std::process::{Child, Command, Stdio};

/// How long a port worker may take to open its robots' services and say READY (a bound
/// against a hung worker, far above the seconds a loaded machine takes).
const READY_TIMEOUT_MS: i32 = 180_000;
use std::time::{Duration, Instant};

/// Robots per port worker when the scenario leaves it to the medium: a worker then
/// holds about 10,300 descriptors, half the hard limit seen here.
pub const AUTO_ROBOTS_PER_WORKER: u32 = 1024;
/// Largest fleet whose ports the medium holds itself when the scenario leaves it to the
/// medium (10 descriptors per robot: 10,250 at 1,024 robots). Below it a worker would
/// only add two hops per tick.
pub const DIRECT_UP_TO: u32 = 1024;

/// Header of a frame the medium hands a port worker.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("swarm::PortFrame")]
#[repr(C)]
pub struct PortFrame {
    /// [`PortFrame::FRAME`]: forward it and wake its robot; [`PortFrame::QUIT`]: no
    /// frame, the worker ends.
    pub kind: u32,
}

impl PortFrame {
    /// A frame for one of the worker's robots.
    pub const FRAME: u32 = 2;
    /// The last sample a worker gets: forward what came before, then end.
    pub const QUIT: u32 = 0xdead;
}

/// Header of a sample a port worker hands the medium: what one of its robots sent, or
/// what the worker has to say.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("swarm::Forwarded")]
#[repr(C)]
pub struct Forwarded {
    /// The robot it is about (the worker took the sample from that robot's own service).
    pub robot: u32,
    /// What it is: [`Forwarded::ACTION`], [`Forwarded::HELLO`], [`Forwarded::FOREIGN`],
    /// [`Forwarded::INTRUDED`], [`Forwarded::FOREIGN_PORTS`] or [`Forwarded::ROUND`].
    pub kind: u32,
    /// With `HELLO` the robot's pid, with `FOREIGN`, `INTRUDED` and `FOREIGN_PORTS` how
    /// many, with
    /// `ROUND` the neighbours left out of its frames for lack of capacity, with `LOST`
    /// the broadcasts its robots' links lost.
    pub value: u32,
}

impl Forwarded {
    /// The payload is an action of the robot bound to its life.
    pub const ACTION: u32 = 0;
    /// The payload is the hello that bound the robot's life, `value` its pid.
    pub const HELLO: u32 = 1;
    /// `value` samples of processes other than the robot were dropped.
    pub const FOREIGN: u32 = 2;
    /// `value` ports of processes that are not the run's (or gone) hold the robot's life
    /// before its hello: the medium moves it to its next life.
    pub const INTRUDED: u32 = 3;
    /// No action: the worker sensed and sent the round's frames.
    pub const ROUND: u32 = 4;
    /// `value` ports of processes that are not the run's were on the life the worker
    /// just dropped (counted once per life, as it goes).
    pub const FOREIGN_PORTS: u32 = 5;
    /// No action: `value` broadcasts the round's links lost (sent before its `ROUND`).
    pub const LOST: u32 = 6;
}

/// What the medium learns about robot `i` from its ports, in either layout.
#[derive(Clone, Copy, Debug)]
pub(crate) enum Mail {
    /// An action of the robot bound to its life.
    Action(Action),
    /// The hello that bound its life, from process `pid`.
    Hello(Action, u32),
    /// Samples of other processes, dropped.
    Foreign(u32),
    /// Its life is held by processes that are not the run's: `foreign` of them (and
    /// ports of processes gone). Moves it to its next life; counted as the life goes.
    Intruded(u32),
    /// Ports of processes that are not the run's on a life just dropped.
    ForeignPorts(u32),
}

impl From<Received> for Mail {
    fn from(r: Received) -> Self {
        match r {
            Received::Action(a) => Self::Action(a),
            Received::Hello(a, pid) => Self::Hello(a, pid),
            Received::Foreign => Self::Foreign(1),
        }
    }
}

/// A live robot whose lockstep frames reach no subscriber this many ticks in a row was
/// never connected (a dead robot is declared dead sooner): the run fails rather than
/// "completes" without it.
const UNSERVED_LIMIT: u32 = 5;

/// Counts robot `robot`'s lockstep frame that reached no subscriber (`served` false) in
/// `unserved`, its misses in a row; fails at [`UNSERVED_LIMIT`]. The medium checks the
/// frames it sends itself, a port worker those it sends.
pub(crate) fn count_unserved(unserved: &mut u32, served: bool, robot: u32) -> Result<()> {
    *unserved = if served { 0 } else { *unserved + 1 };
    if *unserved >= UNSERVED_LIMIT {
        bail!(
            "robot {robot} said hello but its frames reached no subscriber for {UNSERVED_LIMIT} ticks: iceoryx2 could not connect to it (out of file descriptors?)"
        );
    }
    Ok(())
}

/// Node name of the medium's side of the robots' services when it holds them itself.
pub const MEDIUM_PORTS_NODE: &str = "radio-medium-robots";

/// Service names of port worker `k`.
pub fn port_frame_service(k: u32) -> String {
    format!("port/{k}/frame")
}

/// See [`port_frame_service`].
pub fn port_action_service(k: u32) -> String {
    format!("port/{k}/action")
}

/// Node name of port worker `k`.
pub fn port_node_name(k: u32) -> String {
    format!("medium-port-{k}")
}

/// Robots per port worker for a fleet of `robots` with the scenario's setting
/// (`0`: decide from the fleet size); 0 means no workers.
pub fn robots_per_worker(robots: u32, setting: u32) -> u32 {
    match setting {
        0 if robots > DIRECT_UP_TO => AUTO_ROBOTS_PER_WORKER,
        0 => 0,
        k => k,
    }
}

/// What the medium hands a port worker on stdin.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorkerInput {
    /// The worker's index.
    pub index: u32,
    /// Its robots: `first..first + count`.
    pub first: u32,
    /// See `first`.
    pub count: u32,
    /// Fleet size.
    pub robots: u32,
    /// The timing attribute of the frame services.
    pub timing: String,
    /// Lockstep: the parameters to sense the robots' frames with, from the [`world`]
    /// the medium hands over each tick. `None`: the medium sends frames.
    pub sensing: Option<MediumParams>,
    /// The process the run's robots descend from (the supervisor): only its kin may
    /// hold a robot's life ([`super::life::kin`]).
    pub root: u32,
}

/// The medium's side of one port worker.
pub(crate) struct Worker {
    child: RefCell<Option<Child>>,
    /// Truncated neighbours the worker reported since [`Ports::take_truncated`].
    truncated: std::cell::Cell<u32>,
    /// Broadcasts lost on links the worker reported since [`Ports::take_lost`].
    lost: std::cell::Cell<u32>,
    frames: Publisher<Service, Frame, PortFrame>,
    actions: Subscriber<Service, Action, Forwarded>,
    index: u32,
}

/// The medium's publisher of the [`world`] of each lockstep tick.
type WorldPublisher = Publisher<Service, [world::Entry], world::Header>;

/// The medium's own side of every robot's services (a fleet without port workers).
pub(crate) struct Direct {
    /// The node the robots' services are made on, also for the lives after the first.
    node: Node<Service>,
    timing: String,
    robots: Vec<RefCell<LifePorts>>,
    root: u32,
}

/// Every robot's ports, held by the medium or by port workers.
pub(crate) enum Ports {
    /// The medium holds them.
    Direct(Direct),
    /// Workers of `per` robots each hold them; with `world`, they sense in lockstep.
    Workers {
        per: u32,
        workers: Vec<Worker>,
        world: Option<WorldPublisher>,
    },
}

fn service_name(s: &str) -> Result<ServiceName> {
    s.try_into().with_context(|| format!("service name {s:?}"))
}

/// What [`Ports::create`] makes, named: robots, per and root are all `u32`, prefix and
/// timing both strings.
pub(crate) struct PortsPlan<'a> {
    /// The run's iceoryx2 prefix (the workers' `--prefix`).
    pub prefix: &'a str,
    /// Fleet size.
    pub robots: u32,
    /// Robots per port worker; 0: no workers.
    pub per: u32,
    /// The timing attribute of the frame services.
    pub timing: &'a str,
    pub layout: CpuLayout,
    pub sensing: Option<&'a MediumParams>,
    /// See [`WorkerInput::root`].
    pub root: u32,
    /// Told `n` when robots `0..n` have their services (the supervisor starts them
    /// then, while the rest are made).
    pub made: &'a dyn Fn(u32),
}

/// Robots whose services the medium makes before it says so ([`PortsPlan::made`]): a
/// robot can start that much sooner, for one line on the pipe per batch.
const MADE_BATCH: u32 = 64;

impl Ports {
    /// Creates the ports of `robots`: directly, or by starting workers of `per` robots,
    /// each on its block's CPU when `layout` is split ([`crate::cpus`]). Workers sense
    /// their robots' frames with `sensing` (lockstep) from the [`world`] of each tick.
    pub(crate) fn create(
        node: &Node<Service>,
        config: &iceoryx2::config::Config,
        plan: &PortsPlan,
    ) -> Result<Self> {
        let PortsPlan {
            prefix,
            robots,
            per,
            timing,
            layout,
            sensing,
            root,
            made,
        } = *plan;
        if per == 0 {
            let node = NodeBuilder::new()
                .name(&NodeName::new(MEDIUM_PORTS_NODE)?)
                .config(config)
                .create::<Service>()
                .context("creating the node of the robots' services")?;
            let robots = (0..robots)
                .map(|i| {
                    let p = LifePorts::create(&node, i, 0, timing).map(RefCell::new);
                    if (i + 1) % MADE_BATCH == 0 {
                        made(i + 1);
                    }
                    p
                })
                .collect::<Result<_>>()?;
            return Ok(Self::Direct(Direct {
                node,
                timing: timing.to_string(),
                robots,
                root,
            }));
        }
        let exe = std::env::current_exe().context("locating the radio-medium binary")?;
        let count = robots.div_ceil(per);
        // Before the workers: they open it.
        let world = sensing
            .map(|_| -> Result<WorldPublisher> {
                let service = node
                    .service_builder(&service_name(world::SERVICE)?)
                    .publish_subscribe::<[world::Entry]>()
                    .user_header::<world::Header>()
                    .max_publishers(1)
                    .max_subscribers(count as usize)
                    .max_nodes(count as usize + 1)
                    // One tick's world each: a worker still on an older one has no use
                    // for it (safe overflow replaces it).
                    .subscriber_max_buffer_size(1)
                    .subscriber_max_borrowed_samples(1)
                    .history_size(0)
                    .create()
                    .context("creating port/world")?;
                Ok(service
                    .publisher_builder()
                    .initial_max_slice_len(robots as usize)
                    .max_loaned_samples(1)
                    .create()?)
            })
            .transpose()?;
        let cpus = match layout {
            CpuLayout::Split => crate::cpus::allowed(),
            CpuLayout::One | CpuLayout::Any => vec![],
        };
        let mut children: Vec<Child> = Vec::new();
        let started = (|| -> Result<()> {
            for k in 0..count {
                let first = k * per;
                let input = WorkerInput {
                    index: k,
                    first,
                    count: per.min(robots - first),
                    robots,
                    timing: timing.to_string(),
                    sensing: sensing.cloned(),
                    root,
                };
                let mut child = Command::new(&exe)
                    .arg("--prefix")
                    .arg(prefix)
                    .arg("--parent-pid")
                    .arg(std::process::id().to_string())
                    .arg("--port-worker")
                    .stdin(Stdio::piped())
                    .stdout(Stdio::piped())
                    .stderr(Stdio::inherit())
                    .spawn()
                    .with_context(|| format!("starting port worker {k}"))?;
                if let Some(cpu) = crate::cpus::of_block(&cpus, k) {
                    crate::cpus::pin(child.id(), cpu);
                }
                let mut stdin = child.stdin.take().context("port worker stdin")?;
                children.push(child);
                stdin.write_all(serde_json::to_string(&input)?.as_bytes())?;
            }
            for (k, child) in children.iter_mut().enumerate() {
                let out = child.stdout.take().context("port worker stdout")?;
                // Bounded: a worker that hangs before READY must not hang the medium.
                let mut fds = [nix::poll::PollFd::new(
                    std::os::fd::AsFd::as_fd(&out),
                    nix::poll::PollFlags::POLLIN,
                )];
                let timeout = nix::poll::PollTimeout::try_from(READY_TIMEOUT_MS)?;
                let ready = nix::poll::poll(&mut fds, timeout)
                    .with_context(|| format!("waiting for port worker {k}"))?;
                if ready == 0 {
                    bail!("port worker {k} did not start within {READY_TIMEOUT_MS} ms");
                }
                let mut line = String::new();
                BufReader::new(out).read_line(&mut line)?;
                if line.trim() != "READY" {
                    bail!("port worker {k} did not start (said {line:?})");
                }
            }
            Ok(())
        })();
        if let Err(e) = started {
            stop_children(children.into_iter().map(Some).collect());
            return Err(e);
        }
        let mut workers = Vec::with_capacity(count as usize);
        let mut children = children.into_iter();
        for k in 0..count {
            let child = children.next();
            let open = || -> Result<Worker> {
                let frames = node
                    .service_builder(&service_name(&port_frame_service(k))?)
                    .publish_subscribe::<Frame>()
                    .user_header::<PortFrame>()
                    .open()
                    .with_context(|| format!("opening port/{k}/frame"))?
                    .publisher_builder()
                    .create()?;
                let actions = node
                    .service_builder(&service_name(&port_action_service(k))?)
                    .publish_subscribe::<Action>()
                    .user_header::<Forwarded>()
                    .open()
                    .with_context(|| format!("opening port/{k}/action"))?
                    .subscriber_builder()
                    .create()?;
                Ok(Worker {
                    child: RefCell::new(None),
                    truncated: std::cell::Cell::new(0),
                    lost: std::cell::Cell::new(0),
                    frames,
                    actions,
                    index: k,
                })
            };
            match open() {
                Ok(w) => {
                    *w.child.borrow_mut() = child;
                    workers.push(w);
                    // Only now: a worker forwards its robots' hellos to this subscriber.
                    made((k + 1).saturating_mul(per).min(robots));
                }
                Err(e) => {
                    let mut rest: Vec<Option<Child>> = vec![child];
                    rest.extend(children.map(Some));
                    rest.extend(workers.iter().map(|w: &Worker| w.child.borrow_mut().take()));
                    stop_children(rest);
                    return Err(e);
                }
            }
        }
        tracing::info!(workers = count, per, "robots' ports in port workers");
        Ok(Self::Workers {
            per,
            workers,
            world,
        })
    }

    /// Whether the medium takes the robots' mail itself (no workers).
    pub(crate) fn direct(&self) -> bool {
        matches!(self, Self::Direct(_))
    }

    /// Sends robot `i` the frame `fill` writes (into a loaned sample: no 17 KB zeroing).
    /// Whether it reached a subscriber: a worker checks that itself (`check_served`).
    pub(crate) fn send_frame(&self, i: usize, fill: impl FnOnce(&mut Frame)) -> Result<bool> {
        match self {
            Self::Direct(d) => {
                let p = d.robots[i].borrow();
                // Nothing to a life not bound, nor to one whose subscriber is another's.
                if !p.may_send() {
                    return Ok(false);
                }
                let mut f = loan_frame(&p.ports.frames)?;
                fill(f.payload_mut());
                Ok(f.send()? > 0)
            }
            Self::Workers { per, workers, .. } => {
                let w = &workers[i / *per as usize];
                let sample = w.frames.loan_uninit()?;
                // SAFETY: as in `loan_frame`: every bit pattern is a valid `Frame`.
                let mut f = unsafe { sample.assume_init() };
                *f.user_header_mut() = PortFrame {
                    kind: PortFrame::FRAME,
                };
                fill(f.payload_mut());
                if f.send()? == 0 {
                    bail!("port worker {} is gone", w.index);
                }
                Ok(true)
            }
        }
    }

    /// After the frames of robot `i`'s group are out (lockstep): wake the group, or its
    /// worker, which wakes the group once the frames are forwarded.
    pub(crate) fn ring_group_of(&self, bell: &Doorbell, i: u32) {
        match self {
            Self::Direct(_) => bell.ring_group_of(i),
            Self::Workers { per, .. } => bell.ring_port(i / per),
        }
    }

    /// After robot `i`'s frame is out (async, stop): wake it, or its worker.
    pub(crate) fn ring_robot(&self, bell: &Doorbell, i: u32) {
        match self {
            Self::Direct(_) => bell.ring_robot(i),
            Self::Workers { per, .. } => bell.ring_port(i / per),
        }
    }

    /// Calls `on(robot, mail)` with what robot `i` sent (direct), or with everything
    /// robot `i`'s worker forwarded (workers).
    pub(crate) fn drain(&self, i: usize, on: &mut dyn FnMut(usize, Mail)) {
        match self {
            Self::Direct(d) => d.robots[i]
                .borrow_mut()
                .drain(d.root, &mut |r| on(i, r.into())),
            Self::Workers { per, workers, .. } => {
                drain_worker(&workers[i / *per as usize], *per, on);
            }
        }
    }

    /// Workers: calls `on(robot, mail)` with everything every worker forwarded, and
    /// fails if a worker has ended. Returns how many there were.
    pub(crate) fn drain_forwarded(&self, on: &mut dyn FnMut(usize, Mail)) -> Result<usize> {
        let Self::Workers { per, workers, .. } = self else {
            return Ok(0);
        };
        let mut got = 0;
        for w in workers {
            if let Some(c) = w.child.borrow_mut().as_mut() {
                if let Ok(Some(status)) = c.try_wait() {
                    bail!("port worker {} ended ({status})", w.index);
                }
            }
            got += drain_worker(w, *per, on);
        }
        Ok(got)
    }

    /// Moves robot `i` to its next life in `lives`: the services of the one it was in
    /// go (nothing sent on them is read any more), the next one's are made (by its
    /// worker, which follows `lives`), and whoever waits for them is woken. Returns the
    /// ports of processes that are not the run's found on the old life (direct only:
    /// a worker reports its own).
    pub(crate) fn next_life(&self, i: u32, lives: &Lives, bell: &Doorbell) -> Result<u32> {
        let next = lives.life(i).wrapping_add(1);
        match self {
            Self::Direct(d) => {
                let fresh = LifePorts::create(&d.node, i, next, &d.timing)?;
                let old = d.robots[i as usize].replace(fresh);
                let foreign = old.intruders(d.root, false, true).foreign;
                drop(old);
                lives.set(i, next);
                bell.ring_robot(i);
                bell.ring_group_of(i);
                Ok(foreign)
            }
            Self::Workers { per, .. } => {
                lives.set(i, next);
                bell.ring_port(i / per);
                Ok(0)
            }
        }
    }

    /// Direct: of the robots `which`, those whose life (not bound yet) is held by
    /// processes that are not the run's or that are gone, with what was found; with
    /// `nodes`, the services' nodes are looked at too (a file each: not every time).
    /// Workers look at their own robots and tell ([`Mail::Intruded`]).
    pub(crate) fn intruded(
        &self,
        which: &mut dyn Iterator<Item = usize>,
        nodes: bool,
    ) -> Vec<(u32, Intruders)> {
        let Self::Direct(d) = self else {
            return vec![];
        };
        which
            .filter_map(|i| {
                let p = d.robots[i].borrow();
                let found = p.intruders(d.root, nodes && p.life > 0, false);
                found.any().then_some((i as u32, found))
            })
            .collect()
    }

    /// Whether the workers sense the lockstep frames ([`Ports::send_world`]).
    pub(crate) fn senses(&self) -> bool {
        matches!(self, Self::Workers { world: Some(_), .. })
    }

    /// Lockstep with sensing workers: hands every worker the world of `tick` and wakes
    /// it; each senses and sends its live robots' frames and wakes their groups.
    pub(crate) fn send_world(&self, tick: u64, medium: &Medium, bell: &Doorbell) -> Result<()> {
        let Self::Workers {
            workers,
            world: Some(world),
            ..
        } = self
        else {
            bail!("the port workers do not sense");
        };
        let robots = &medium.world().robots;
        let sample = world.loan_slice_uninit(robots.len())?;
        // SAFETY: as in `loan_frame`: every bit pattern is a valid `Entry` (numbers only),
        // and `write_entry` writes all that a reader looks at.
        let mut sample = unsafe { sample.assume_init() };
        *sample.user_header_mut() = world::Header { tick };
        for (i, (e, truth)) in sample.payload_mut().iter_mut().zip(robots).enumerate() {
            world::write_entry(e, truth, medium.in_flight(i as u32));
        }
        sample.send()?;
        for w in workers {
            bell.ring_port(w.index);
        }
        Ok(())
    }

    /// The truncated neighbours the sensing workers reported since the last call.
    pub(crate) fn take_truncated(&self) -> u32 {
        match self {
            Self::Direct(_) => 0,
            Self::Workers { workers, .. } => workers.iter().map(|w| w.truncated.take()).sum(),
        }
    }

    /// The broadcasts the sensing workers' links lost since the last call.
    pub(crate) fn take_lost(&self) -> u32 {
        match self {
            Self::Direct(_) => 0,
            Self::Workers { workers, .. } => workers.iter().map(|w| w.lost.take()).sum(),
        }
    }

    /// Workers: forward what is pending, then end and reap every worker (bounded).
    pub(crate) fn shutdown(&self, bell: &Doorbell) {
        let Self::Workers { workers, .. } = self else {
            return;
        };
        for w in workers {
            if let Ok(mut s) = w.frames.loan_uninit() {
                *s.user_header_mut() = PortFrame {
                    kind: PortFrame::QUIT,
                };
                let s = s.write_payload(Frame::empty(0, 0));
                let _ = s.send();
            }
            bell.ring_port(w.index);
        }
        stop_children(
            workers
                .iter()
                .map(|w| w.child.borrow_mut().take())
                .collect(),
        );
    }
}

impl Drop for Ports {
    /// A medium that fails still ends and reaps its workers.
    fn drop(&mut self) {
        if let Self::Workers { workers, .. } = self {
            let rest: Vec<Option<Child>> = workers
                .iter()
                .map(|w| w.child.borrow_mut().take())
                .collect();
            for c in rest.iter().flatten() {
                let _ = nix::sys::signal::kill(
                    nix::unistd::Pid::from_raw(c.id() as i32),
                    nix::sys::signal::Signal::SIGTERM,
                );
            }
            stop_children(rest);
        }
    }
}

fn drain_worker(w: &Worker, per: u32, on: &mut dyn FnMut(usize, Mail)) -> usize {
    let first = w.index * per;
    let mut got = 0;
    loop {
        match w.actions.receive() {
            Ok(Some(s)) => {
                let Forwarded { robot, kind, value } = *s.user_header();
                if kind == Forwarded::ROUND {
                    w.truncated.set(w.truncated.get().saturating_add(value));
                    continue;
                }
                if kind == Forwarded::LOST {
                    w.lost.set(w.lost.get().saturating_add(value));
                    continue;
                }
                // Only the worker writes the header; a robot outside its range is a bug.
                if !(first..first + per).contains(&robot) {
                    tracing::warn!(worker = w.index, robot, "forwarded for a robot not its own");
                    continue;
                }
                let mail = match kind {
                    Forwarded::ACTION => Mail::Action(*s.payload()),
                    Forwarded::HELLO => Mail::Hello(*s.payload(), value),
                    Forwarded::FOREIGN => Mail::Foreign(value),
                    Forwarded::INTRUDED => Mail::Intruded(value),
                    Forwarded::FOREIGN_PORTS => Mail::ForeignPorts(value),
                    _ => {
                        tracing::warn!(worker = w.index, kind, "unknown forwarded kind");
                        continue;
                    }
                };
                on(robot as usize, mail);
                got += 1;
            }
            Ok(None) => break,
            Err(e) => {
                tracing::warn!(worker = w.index, error = ?e, "receive failed");
                break;
            }
        }
    }
    got
}

/// Waits up to 5 s for each child to end (a worker ends after the QUIT sample or on
/// SIGTERM), then kills and reaps the rest.
fn stop_children(children: Vec<Option<Child>>) {
    let deadline = Instant::now() + Duration::from_secs(5);
    for mut c in children.into_iter().flatten() {
        loop {
            match c.try_wait() {
                Ok(Some(_)) | Err(_) => break,
                Ok(None) if Instant::now() >= deadline => {
                    let _ = c.kill();
                    let _ = c.wait();
                    break;
                }
                Ok(None) => std::thread::sleep(Duration::from_millis(2)),
            }
        }
    }
}

/// The ports' groups are whole doorbell groups: a group ring never spans two workers.
const _: () = assert!(shared::doorbell::PORT_ALIGN.is_multiple_of(GROUP));
