//! Part 4's payload floor: the doorbell floor plus, per child per round, the transport a
//! lockstep tick cannot do without — one `Frame` sample on the child's own `frame/<id>`
//! and one `Action` back on its own `action/<id>`, through the medium's port functions
//! and the robot's own port ([`RobotPort`]), each side validating what it reads. No
//! sensing, no controller, no world step, no snapshot: what is left of a tick when those
//! cost nothing. A frame carries its header only (no neighbours), so it measures the
//! sample's path, not the copy of sensed entries.

use super::common::{child_env, hello_limit, Children, CHILD_WAKE, ID_ENV, PREFIX_ENV, SIZE_ENV};
use super::floor::{collect_until_all, BellRow};
use super::report::{Report, Stats};
use anyhow::{Context, Result};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use radio_medium::process::{create_action_port, create_frame_port, loan_frame};
use robot_agent::port::RobotPort;
use shared::clock::RobotTiming;
use shared::doorbell::{Doorbell, GROUP};
use shared::ipc::{self, Service};
use shared::scenario::Scenario;
use shared::wire::{Action, ActionKind, Frame, RobotState, FRAME_STOP};
use std::time::Duration;
use supervisor::fleet::affinity::CpuPlan;

/// The parent's side of one child: its frame publisher and action subscriber.
struct Port {
    frames: Publisher<Service, Frame, ()>,
    actions: Subscriber<Service, Action, ()>,
}

/// The payload floor at N = `n`. Children are stopped, reaped, the bench's affinity
/// restored and every file of the prefix removed whatever happened.
pub fn payload_floor(n: u32, secs: f64, report: &mut Report) -> Result<BellRow> {
    let mut kids = Children::new(report);
    let plan = CpuPlan::for_scenario(&Scenario {
        robots: n,
        ..Scenario::default()
    });
    let restore =
        super::common::SavedAffinity::save().context("reading the bench's CPU affinity")?;
    plan.apply(std::process::id());
    let r = rounds_with_children(n, secs, &plan, &mut kids);
    kids.finish(report);
    drop(restore);
    let (rounds_per_s, st, timeouts) = r?;
    Ok(BellRow {
        n,
        rounds_per_s,
        p50_us: st.p50_us,
        p99_us: st.p99_us,
        timeouts,
        cpu: plan.cpu(),
    })
}

fn rounds_with_children(
    n: u32,
    secs: f64,
    plan: &CpuPlan,
    kids: &mut Children,
) -> Result<(f64, Stats, u64)> {
    let node = super::common::node(&kids.prefix)?;
    let timing = RobotTiming::plain_lockstep().to_attribute();
    let ports = (0..n)
        .map(|i| {
            Ok(Port {
                frames: create_frame_port(&node, i, &timing)?,
                actions: create_action_port(&node, i)?,
            })
        })
        .collect::<Result<Vec<_>>>()?;
    let bell = Doorbell::create(&kids.prefix, n)?;
    let r = measure(n, secs, &ports, &bell, plan, kids);
    // Stop: a stop frame to every child, then one ring makes every waiter look.
    for (i, p) in ports.iter().enumerate() {
        if let Ok(mut f) = loan_frame(&p.frames) {
            write_header(f.payload_mut(), i as u32, 0);
            f.payload_mut().flags = FRAME_STOP;
            let _ = f.send();
        }
    }
    bell.ring_everyone();
    r
}

/// A frame's header for `robot` at `tick`, no neighbours: the loaned sample's entries
/// past the counts are never read.
fn write_header(f: &mut Frame, robot: u32, tick: u64) {
    (f.tick, f.sent_at_ns, f.robot, f.flags, f.compass) = (tick, 0, robot, 0, 0.0);
    (f.neighbour_count, f.broadcast_count) = (0, 0);
}

fn measure(
    n: u32,
    secs: f64,
    ports: &[Port],
    bell: &Doorbell,
    plan: &CpuPlan,
    kids: &mut Children,
) -> Result<(f64, Stats, u64)> {
    let mut answered = vec![false; n as usize];
    bell.expect(n);
    for i in 0..n {
        plan.apply_robot(kids.spawn("payload", i, &[(SIZE_ENV, n.to_string())])?, i);
    }
    collect(bell, ports, None, &mut answered, hello_limit(n), &mut 0)?;
    let mut tick = 0u64;
    let mut round = |answered: &mut [bool], timeouts: &mut u64| -> Result<()> {
        answered.fill(false);
        bell.expect(n);
        for (i, p) in ports.iter().enumerate() {
            let mut f = loan_frame(&p.frames)?;
            write_header(f.payload_mut(), i as u32, tick);
            f.send()?;
            if (i as u32 + 1).is_multiple_of(GROUP) || i + 1 == ports.len() {
                bell.ring_group_of(i as u32);
            }
        }
        collect(
            bell,
            ports,
            Some(tick),
            answered,
            Duration::from_secs(30),
            timeouts,
        )?;
        tick += 1;
        Ok(())
    };
    super::common::warm_then_timed(secs, |timeouts| round(&mut answered, timeouts))
}

/// As the lockstep medium: drain the mail, then the action subscriber of every child that
/// posted, until every child not yet `answered` sent a valid action for `tick` (its hello
/// when `tick` is `None`); a wait (20 ms bound) between drains.
fn collect(
    bell: &Doorbell,
    ports: &[Port],
    tick: Option<u64>,
    answered: &mut [bool],
    limit: Duration,
    timeouts: &mut u64,
) -> Result<()> {
    let robots = ports.len() as u32;
    let mut mail = Vec::with_capacity(ports.len());
    collect_until_all(bell, answered, limit, timeouts, |answered| {
        let mut newly = 0;
        mail.clear();
        bell.take_mail(|id| mail.push(id as usize));
        for &i in &mail {
            let Some(p) = ports.get(i) else { continue };
            while let Some(s) = p.actions.receive()? {
                let a: &Action = s.payload();
                let wanted = match tick {
                    None => a.kind() == Some(ActionKind::Hello),
                    Some(t) => a.kind() == Some(ActionKind::Act) && a.tick == t,
                };
                if a.validate(i as u32, robots).is_ok() && wanted && !answered[i] {
                    answered[i] = true;
                    newly += 1;
                }
            }
        }
        Ok(newly)
    })
}

/// A payload floor child: the robot process's loop without a controller or clock — its
/// own port, one action (heading 0) per valid frame, a wait on its group's word between.
pub fn child() -> Result<()> {
    let id: u32 = child_env(ID_ENV)?.parse()?;
    let n: u32 = child_env(SIZE_ENV)?.parse()?;
    let port = RobotPort::open(&child_env(PREFIX_ENV)?, id, n)?;
    ipc::catch_termination();
    // Read before the hello: the parent rings only after every hello.
    let mut seen = port.bell.group_seq(id);
    port.actions.send(&port.bell, Action::hello(id))?;
    let mut invalid = 0u64;
    loop {
        let stopped = port.frames.drain(&mut invalid, |f| {
            let mut a = Action::new(id, f.tick, 0.0, RobotState::Forward);
            a.frame_sent_at_ns = f.sent_at_ns;
            port.actions.send(&port.bell, a)
        })?;
        if stopped || ipc::termination_requested() {
            return Ok(());
        }
        port.bell.wait_group(id, seen, CHILD_WAKE);
        seen = port.bell.group_seq(id);
    }
}
