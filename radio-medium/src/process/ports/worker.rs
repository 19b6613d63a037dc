//! A port worker: the medium's side of the services of robots `first..first + count`.
//!
//! It creates each robot's `frame/<id>` and `action/<id>` exactly as the medium does for
//! a small fleet, and `port/<k>/frame` and `port/<k>/action` to talk to the medium; says
//! `READY` on stdout; then, on every wake-up of its doorbell word (and at least every
//! [`WAKE_BOUND`]):
//!
//! - lockstep: senses each live robot's frame from the [`world`] of the tick the medium
//!   handed it, straight into the robot's service, waking each group as soon as its
//!   frames are out; then tells the medium the round's frames are out ([`Forwarded::ROUND`]);
//! - forwards each frame the medium handed it (async, and the stop frames) into its
//!   robot's service and wakes that robot;
//! - drains the robots that posted (all of them after a timeout, at most every
//!   [`FULL_DRAIN_EVERY`]: a faulty process may have written the mail wrong) and
//!   forwards their actions, each with the robot it came from, then counts them in the
//!   medium's `arrived` ([`Doorbell::post_forwarded`]).
//!
//! It binds each robot's life as the medium would ([`crate::process::life`]): only the
//! robot that said hello on it is forwarded, with its pid on the hello; it follows the
//! run's [`Lives`] (the medium moves a robot to its next life), and tells the medium of
//! foreign samples it dropped and of lives not bound yet that foreign processes hold.
//! It decides nothing else: validation, deadlines and liveness stay in the medium. It
//! ends on the medium's QUIT sample, on SIGTERM, or when the medium is gone.

use super::{
    count_unserved, port_action_service, port_frame_service, port_node_name, world, Forwarded,
    PortFrame, WorkerInput,
};
use crate::process::frame_loan::loan_frame;
use crate::process::life::{LifePorts, Received};
use crate::process::monotonic::monotonic_ns;
use crate::{MediumParams, SenseScratch, Sensing};
use anyhow::{bail, Context, Result};
use iceoryx2::prelude::*;
use shared::clock::{RobotTiming, RunClock};
use shared::doorbell::{Doorbell, GROUP, PORT_ALIGN};
use shared::ipc::{self, Service};
use shared::lives::Lives;
use shared::wire::{Action, Frame, RobotState};
use std::io::Write;
use std::time::{Duration, Instant};

/// Bound on one wait; a timeout forwards what the robots that posted sent, so a robot
/// that died mid-round holds the others' actions back this long at most.
const WAKE_BOUND: Duration = Duration::from_millis(20);
/// How often a timeout also drains every robot. Not every timeout: in a fleet of
/// 10,000 a round is longer than [`WAKE_BOUND`], and ten workers draining 1,024
/// subscribers 50 times a second is half a million receives a second.
const FULL_DRAIN_EVERY: Duration = Duration::from_secs(1);
/// How often the lives not bound yet are looked at for foreign ports, and their nodes.
const INTRUDERS_EVERY: Duration = Duration::from_millis(20);
const NODES_EVERY: Duration = Duration::from_secs(1);

fn service_name(s: &str) -> Result<ServiceName> {
    s.try_into().with_context(|| format!("service name {s:?}"))
}

/// Runs the port worker `input` describes in the run with iceoryx2 prefix `prefix`;
/// `parent_alive` says whether the medium still runs.
pub fn run(prefix: &str, input: &WorkerInput, parent_alive: impl Fn() -> bool) -> Result<()> {
    let WorkerInput {
        index: k,
        first,
        count,
        robots,
        ..
    } = *input;
    if count == 0
        || first.checked_add(count).is_none_or(|end| end > robots)
        || !first.is_multiple_of(PORT_ALIGN)
    {
        bail!("port worker {k}: robots {first}..+{count} of {robots} are not a worker's range");
    }
    let config = ipc::config(prefix).map_err(anyhow::Error::msg)?;
    let node = NodeBuilder::new()
        .name(&NodeName::new(&port_node_name(k))?)
        .config(&config)
        .create::<Service>()
        .context("creating node")?;
    let lives = Lives::open(prefix, robots)?;
    let mut ports: Vec<LifePorts> = (first..first + count)
        .map(|i| LifePorts::create(&node, i, lives.life(i), &input.timing))
        .collect::<Result<_>>()?;
    let frames_in = node
        .service_builder(&service_name(&port_frame_service(k))?)
        .publish_subscribe::<Frame>()
        .user_header::<PortFrame>()
        .max_publishers(1)
        .max_subscribers(1)
        .max_nodes(2)
        // A whole round and the stop frames fit: nothing is ever overwritten.
        .subscriber_max_buffer_size(2 * count as usize + 8)
        .history_size(0)
        .create()
        .context("creating the worker's frame service")?
        .subscriber_builder()
        .create()?;
    let actions_out = node
        .service_builder(&service_name(&port_action_service(k))?)
        .publish_subscribe::<Action>()
        .user_header::<Forwarded>()
        .max_publishers(1)
        .max_subscribers(1)
        .max_nodes(2)
        .subscriber_max_buffer_size(4 * count as usize + 8)
        .history_size(0)
        .create()
        .context("creating the worker's action service")?
        .publisher_builder()
        .create()?;
    let world_in = match &input.sensing {
        Some(_) => Some(
            node.service_builder(&service_name(world::SERVICE)?)
                .publish_subscribe::<[world::Entry]>()
                .user_header::<world::Header>()
                .open()
                .context("opening port/world")?
                .subscriber_builder()
                .create()?,
        ),
        None => None,
    };
    let clock = RobotTiming::from_attribute(&input.timing)
        .map_err(anyhow::Error::msg)
        .context("the timing attribute")?
        .clock;
    let bell = Doorbell::open(prefix, robots)?;
    if bell.port_of(first) != Some(k) {
        bail!("port worker {k}: the doorbell puts robot {first} elsewhere");
    }
    ipc::catch_termination();
    // Not `make_run_files_private` here: it opens every file of the run, and closing one
    // drops this process's fcntl locks on it — iceoryx2's node monitor among them, and
    // the medium's cleaner then takes the worker for dead. The medium makes the files
    // private before it says READY, once the workers have said it.
    println!("READY");
    std::io::stdout().flush()?;

    let range = first..first + count;
    let mut unserved = vec![0u32; count as usize];
    let mut mail: Vec<u32> = Vec::with_capacity(count as usize);
    let mut woken: Vec<u32> = Vec::new();
    let mut timed_out = false;
    let mut last_full_drain = Instant::now();
    let mut sensing = input.sensing.as_ref().map(|params| Senser {
        params: params.clone(),
        clock,
        scratch: SenseScratch::default(),
        bell: &bell,
        worker: k,
        first,
        freezer: Default::default(),
    });
    let root = input.root;
    let tell = |robot: u32, kind: u32, value: u32, payload: Action| -> Result<()> {
        let mut out = actions_out.loan_uninit()?;
        *out.user_header_mut() = Forwarded { robot, kind, value };
        out.write_payload(payload).send()?;
        Ok(())
    };
    let mut last_intruders = Instant::now();
    let mut last_nodes = Instant::now();
    // The life each robot's intrusion was told for (once per life).
    let mut told: Vec<Option<u32>> = vec![None; count as usize];
    loop {
        // Read the word before looking, so a ring after the look ends the wait.
        let seen = bell.port_seq(k);
        let mut quit = false;
        let mut moved = false;
        let mut forwarded = 0u32;
        // The medium moved robots to their next life: the old one's services go.
        for (j, p) in ports.iter_mut().enumerate() {
            let i = first + j as u32;
            let life = lives.life(i);
            if life == p.life {
                continue;
            }
            let fresh = LifePorts::create(&node, i, life, &input.timing)?;
            let old = std::mem::replace(p, fresh);
            let foreign = old.intruders(root, false, true).foreign;
            drop(old);
            if foreign > 0 {
                tell(i, Forwarded::FOREIGN_PORTS, foreign, no_action())?;
                forwarded += 1;
            }
            bell.ring_robot(i);
            bell.ring_group_of(i);
            moved = true;
        }
        if last_intruders.elapsed() >= INTRUDERS_EVERY {
            last_intruders = Instant::now();
            let nodes = last_nodes.elapsed() >= NODES_EVERY;
            if nodes {
                last_nodes = Instant::now();
            }
            for (j, p) in ports.iter_mut().enumerate() {
                if p.bound().is_some() || told[j] == Some(p.life) {
                    continue;
                }
                let found = p.intruders(root, nodes && p.life > 0, false);
                if found.any() {
                    told[j] = Some(p.life);
                    // The medium moves it on; until then no hello binds it.
                    p.condemn();
                    tell(
                        first + j as u32,
                        Forwarded::INTRUDED,
                        found.foreign,
                        no_action(),
                    )?;
                    forwarded += 1;
                }
            }
        }
        if let (Some(sub), Some(senser)) = (&world_in, &mut sensing) {
            while let Some(sample) = sub.receive().context("receiving the world")? {
                moved = true;
                let tick = sample.user_header().tick;
                let entries = sample.payload();
                if entries.len() != robots as usize {
                    bail!(
                        "port worker {k}: a world of {} robots, not {robots}",
                        entries.len()
                    );
                }
                let (truncated, lost) = senser.round(tick, entries, &ports, &mut unserved)?;
                // Only a lossy run says so: a lossless one sends what it always did.
                if lost > 0 {
                    tell(
                        0,
                        Forwarded::LOST,
                        lost,
                        Action::new(0, tick, 0.0, RobotState::Forward),
                    )?;
                }
                tell(
                    0,
                    Forwarded::ROUND,
                    truncated,
                    Action::new(0, tick, 0.0, RobotState::Forward),
                )?;
            }
        }
        while let Some(sample) = frames_in.receive().context("receiving from the medium")? {
            moved = true;
            let h = *sample.user_header();
            if h.kind == PortFrame::QUIT {
                quit = true;
                break;
            }
            let f: &Frame = sample.payload();
            if !range.contains(&f.robot) {
                tracing::warn!(worker = k, robot = f.robot, "frame for a robot not ours");
                continue;
            }
            let j = (f.robot - first) as usize;
            // Nothing to a life not bound, nor to one whose subscriber is another's.
            if !ports[j].may_send() {
                continue;
            }
            let mut out = loan_frame(&ports[j].ports.frames)?;
            out.payload_mut().copy_valid_from(f);
            out.send()?;
            // Async and stop: every post wakes the worker.
            bell.expect_at_port(k, 0);
            woken.push(f.robot);
        }
        for r in woken.drain(..) {
            bell.ring_robot(r);
        }
        mail.clear();
        bell.take_mail_of(range.clone(), |i| mail.push(i));
        if timed_out && last_full_drain.elapsed() >= FULL_DRAIN_EVERY {
            last_full_drain = Instant::now();
            mail.clear();
            mail.extend(range.clone());
        }
        for &i in &mail {
            let mut sent: Result<()> = Ok(());
            ports[(i - first) as usize].drain(root, &mut |r| {
                let told = match r {
                    Received::Action(a) => tell(i, Forwarded::ACTION, 0, a),
                    Received::Hello(a, pid) => tell(i, Forwarded::HELLO, pid, a),
                    Received::Foreign => tell(i, Forwarded::FOREIGN, 1, no_action()),
                };
                if sent.is_ok() {
                    sent = told;
                }
                forwarded += 1;
            });
            sent?;
        }
        bell.post_forwarded(forwarded);
        if quit {
            return Ok(());
        }
        if ipc::termination_requested() {
            return Ok(());
        }
        timed_out = false;
        if !moved && forwarded == 0 {
            bell.wait_port(k, seen, WAKE_BOUND);
            if bell.port_seq(k) == seen {
                timed_out = true;
                if !parent_alive() {
                    return Ok(());
                }
            }
        }
    }
}

/// A worker's sensing of its robots' lockstep frames.
struct Senser<'a> {
    /// Its own copy: a region's fault gets its robots here as in the medium.
    params: MediumParams,
    clock: RunClock,
    scratch: SenseScratch,
    bell: &'a Doorbell,
    /// This worker's index (its doorbell port word).
    worker: u32,
    /// Its first robot.
    first: u32,
    /// Its robots' sensor-freezes.
    freezer: crate::freeze::Freezer,
}

impl Senser<'_> {
    /// Senses and sends the frame of tick `tick` of every live robot of `first..` (one
    /// per port) from `entries`, waking each doorbell group once its frames are out; the
    /// round is counted before the first ring, so only the post completing it wakes
    /// the worker. Returns the neighbours truncated and the broadcasts lost.
    fn round(
        &mut self,
        tick: u64,
        entries: &[world::Entry],
        ports: &[LifePorts],
        unserved: &mut [u32],
    ) -> Result<(u32, u32)> {
        let (bell, k, first) = (self.bell, self.worker, self.first);
        self.params
            .faults_at(tick, || entries.iter().map(|e| &e.truth));
        let reach = self.params.reach_of(entries.iter().map(|e| &e.truth));
        let view = world::View(entries);
        let sensing = Sensing {
            params: &self.params,
            reach: &reach,
            world: &view,
        };
        let mine = &entries[first as usize..first as usize + ports.len()];
        let live = mine.iter().filter(|e| e.truth.alive == 1).count() as u32;
        bell.restart_port_round(k);
        bell.expect_at_port(k, live);
        let (mut truncated, mut lost) = (0u32, 0u32);
        for (g, group) in ports.chunks(GROUP as usize).enumerate() {
            let mut any = false;
            for (j, port) in group.iter().enumerate() {
                let i = first + (g * GROUP as usize + j) as u32;
                if entries[i as usize].truth.alive != 1 {
                    continue;
                }
                if !port.may_send() {
                    count_unserved(&mut unserved[i as usize - first as usize], false, i)?;
                    continue;
                }
                let mut out = loan_frame(&port.ports.frames)?;
                let f = out.payload_mut();
                let scratch = &mut self.scratch;
                let stats = self
                    .freezer
                    .sense(&sensing.params.radio_faults, tick, i, f, |f| {
                        sensing.frame(tick, i, f, scratch)
                    });
                (truncated, lost) = (truncated + stats.truncated, lost + stats.lost);
                f.sent_at_ns = self.clock.run_ns(monotonic_ns());
                let delivered = out.send()?;
                count_unserved(&mut unserved[i as usize - first as usize], delivered > 0, i)?;
                any = true;
            }
            if any {
                bell.ring_group_of(first + (g as u32) * GROUP);
            }
        }
        Ok((truncated, lost))
    }
}

/// The payload of a sample that only its header speaks for.
fn no_action() -> Action {
    Action::new(0, 0, 0.0, RobotState::Forward)
}
