//! Part 4's payload floor: the doorbell floor plus, per child per round, the transport a
//! lockstep tick cannot do without — one `Frame` sample on the child's own `frame/<id>`
//! and one `Action` back on its own `action/<id>`, through the medium's port functions
//! and the robot's own port ([`RobotPort`]), each side validating what it reads. No
//! sensing, no controller, no world step, no snapshot: what is left of a tick when those
//! cost nothing. A frame carries its header only (no neighbours), so it measures the
//! sample's path, not the copy of sensed entries.
//!
//! Above [`radio_medium::process::ports::DIRECT_UP_TO`] children one process cannot hold every child's ports (ten
//! descriptors each, under the hard `RLIMIT_NOFILE`), so, as the medium hands them to
//! port workers, the parent hands them to shard processes ([`super::payload_shard`]).

use super::common::{
    child_env, collect_until_all, hello_limit, BellRow, Children, ID_ENV, PREFIX_ENV, SIZE_ENV,
};
use super::payload_port::{Port, ROUND_LIMIT};
use super::report::{Report, Stats};
use anyhow::{Context, Result};
use robot_agent::port::RobotPort;
use shared::doorbell::{Doorbell, GROUP};
use shared::ipc;
use shared::scenario::Scenario;
use shared::wire::{Action, RobotState, FRAME_STOP};
use std::time::Duration;
use supervisor::fleet::affinity::CpuPlan;

/// The payload floor at one N.
pub struct PayloadRow {
    pub floor: BellRow,
    /// Shard processes that held the children's ports (0: the parent held them).
    pub shards: u32,
}

/// Children per shard for `n` children: 0 (the parent holds every port) up to
/// `direct_up_to`, `per_shard` above it, as the medium splits robots among port workers.
pub fn robots_per_shard(n: u32, (direct_up_to, per_shard): (u32, u32)) -> u32 {
    if n > direct_up_to {
        per_shard
    } else {
        0
    }
}

/// The payload floor at N = `n`, its ports split as `sharding` says. Children and shards
/// are stopped, reaped, the bench's affinity restored and every file of the prefix removed
/// whatever happened.
pub fn payload_floor(
    n: u32,
    sharding: (u32, u32),
    secs: f64,
    report: &mut Report,
) -> Result<PayloadRow> {
    let mut kids = Children::new(report);
    let per = robots_per_shard(n, sharding);
    // The system's CPU rule, the shards in the place of port workers.
    let plan = CpuPlan::for_scenario(&Scenario {
        robots: n,
        robots_per_port_worker: per,
        ..Scenario::default()
    });
    let restore =
        super::common::SavedAffinity::save().context("reading the bench's CPU affinity")?;
    plan.apply(std::process::id());
    let r = if per == 0 {
        rounds_with_children(n, secs, &plan, &mut kids)
    } else {
        super::payload_shard::rounds_with_shards(n, per, secs, &plan, &mut kids)
    };
    kids.finish(report);
    drop(restore);
    let (rounds_per_s, st, timeouts) = r?;
    Ok(PayloadRow {
        floor: BellRow {
            n,
            rounds_per_s,
            p50_us: st.p50_us,
            p99_us: st.p99_us,
            timeouts,
            cpu: plan.cpu(),
        },
        shards: if per == 0 { 0 } else { n.div_ceil(per) },
    })
}

fn rounds_with_children(
    n: u32,
    secs: f64,
    plan: &CpuPlan,
    kids: &mut Children,
) -> Result<(f64, Stats, u64)> {
    let node = super::common::node(&kids.prefix)?;
    let ports = (0..n)
        .map(|i| Port::create(&node, i))
        .collect::<Result<Vec<_>>>()?;
    let bell = Doorbell::create(&kids.prefix, n)?;
    // Every child in its first life, as `RobotPort::open` reads it.
    let _lives = shared::lives::Lives::create(&kids.prefix, n)?;
    let r = measure(n, secs, &ports, &bell, plan, kids);
    // Stop: a stop frame to every child, then one ring makes every waiter look.
    for (i, p) in (0..).zip(&ports) {
        let _ = p.send(i, 0, FRAME_STOP);
    }
    bell.ring_everyone();
    r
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
    kids.spawn_robots("payload", n, plan, &mut Vec::new())?;
    collect(bell, ports, None, &mut answered, hello_limit(n), &mut 0)?;
    let mut tick = 0u64;
    let mut round = |answered: &mut [bool], timeouts: &mut u64| -> Result<()> {
        answered.fill(false);
        bell.expect(n);
        for (i, p) in (0..).zip(ports) {
            p.send(i, tick, 0)?;
            if (i + 1).is_multiple_of(GROUP) || i + 1 == n {
                bell.ring_group_of(i);
            }
        }
        collect(bell, ports, Some(tick), answered, ROUND_LIMIT, timeouts)?;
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
            if p.take_answer(i as u32, robots, tick, &mut answered[i])? {
                newly += 1;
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
        // As a lockstep robot: at 10,000 a 100 ms bound is 100,000 idle wake-ups a second.
        port.bell
            .wait_group(id, seen, robot_agent::process::LOCKSTEP_WAKE_BOUND);
        seen = port.bell.group_seq(id);
    }
}
