//! Part 4's payload floor above [`super::plan::AUTO_SHARDING`]'s direct limit:
//! the parent's side split as the medium splits its ports among port workers.
//!
//! Shard `k` (this executable in the `payload-shard` role) holds the frame publishers and
//! action subscribers of children `k·per..(k+1)·per`, created as a port worker creates
//! them, in the doorbell the parent made with port words
//! ([`Doorbell::create_with_ports`]): a child's post counts at its shard's word and wakes
//! the shard, not the parent. One round:
//!
//! - the parent publishes the round's tick on each shard's `payload/shard/<k>` (one `u64`:
//!   a ring alone cannot say which round, and a late post of the last round moves the
//!   same word) and rings the shard's port word;
//! - the shard sends each of its children one header-only frame for that tick, rings
//!   their groups, takes one valid `Act` for the tick from each (validating, as the direct
//!   parent does) and counts what it took in the parent's `arrived`
//!   ([`Doorbell::post_forwarded`]); no action goes to the parent;
//! - the parent's `wait_medium` ends when all N arrived.
//!
//! Every wait is bounded: a child that does not answer ends its shard with an error
//! after [`SHARD_ROUND_LIMIT`], and the parent, which checks its shards on every timed-out
//! wait, fails as soon as one has ended.

use super::common::{
    child_env, child_node, hello_limit, service_name, signal, warm_then_timed, Children,
    PARENT_WAKE, PER_ENV, PREFIX_ENV, SIZE_ENV,
};
use super::payload_port::{Port, ROUND_LIMIT};
use super::report::Stats;
use anyhow::{bail, Context, Result};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use nix::sys::signal::Signal;
use shared::doorbell::{Doorbell, GROUP};
use shared::ipc::{self, Service};
use shared::wire::FRAME_STOP;
use std::time::{Duration, Instant};
use supervisor::fleet::affinity::CpuPlan;

/// The order that ends a shard (after it stopped its children).
const STOP_ORDER: u64 = u64::MAX;

/// A shard's bound on one round, shorter than the parent's [`ROUND_LIMIT`] so that a
/// child that does not answer is named by its shard before the parent gives up.
const SHARD_ROUND_LIMIT: Duration = Duration::from_secs(20);

fn order_service(k: u32) -> String {
    format!("payload/shard/{k}")
}

/// Shard `k`'s children of `n`, `per` each: `first..first + count`.
pub fn shard_range(n: u32, per: u32, k: u32) -> Option<std::ops::Range<u32>> {
    let first = k.checked_mul(per).filter(|&f| f < n)?;
    Some(first..first + per.min(n - first))
}

/// The sharded parent: creates the doorbell and the shards' order services, measures, then
/// stops every shard (each stops its children). Returns (rounds/s, round times, parent
/// waits that timed out while measuring).
pub fn rounds_with_shards(
    n: u32,
    per: u32,
    secs: f64,
    plan: &CpuPlan,
    kids: &mut Children,
) -> Result<(f64, Stats, u64)> {
    let node = super::common::node(&kids.prefix)?;
    let bell = Doorbell::create_with_ports(&kids.prefix, n, per)?;
    // Every child in its first life, as `RobotPort::open` reads it.
    let _lives = shared::lives::Lives::create(&kids.prefix, n)?;
    let orders = (0..n.div_ceil(per))
        .map(|k| -> Result<Publisher<Service, u64, ()>> {
            Ok(node
                .service_builder(&service_name(&order_service(k))?)
                .publish_subscribe::<u64>()
                .max_publishers(1)
                .max_subscribers(1)
                .max_nodes(2)
                .subscriber_max_buffer_size(4)
                .history_size(0)
                .create()?
                .publisher_builder()
                .create()?)
        })
        .collect::<Result<Vec<_>>>()?;
    let mut started = Started {
        shards: Vec::with_capacity(orders.len()),
        children: Vec::with_capacity(n as usize),
    };
    let parent = Parent {
        n,
        per,
        bell: &bell,
        orders: &orders,
        plan,
    };
    let r = measure(&parent, secs, kids, &mut started);
    let Started { shards, children } = started;
    for (k, o) in (0..).zip(&orders) {
        let _ = o.send_copy(STOP_ORDER);
        bell.ring_port(k);
    }
    // A shard that has ended cannot stop its children: they end on SIGTERM too.
    for (k, pid) in (0..).zip(&shards) {
        if let (Some(_), Some(r)) = (kids.exited(&[*pid]), shard_range(n, per, k)) {
            let end = (r.end as usize).min(children.len());
            for &c in children.get(r.start as usize..end).unwrap_or_default() {
                signal(c, Signal::SIGTERM);
            }
        }
    }
    bell.ring_everyone();
    r
}

/// The sharded parent's fleet and what it made for it, named: `n` and `per` are both
/// counts of children.
struct Parent<'a> {
    n: u32,
    per: u32,
    bell: &'a Doorbell,
    orders: &'a [Publisher<Service, u64, ()>],
    plan: &'a CpuPlan,
}

/// The pids the parent started: its shards and, through them, their children.
struct Started {
    shards: Vec<u32>,
    children: Vec<u32>,
}

fn measure(
    parent: &Parent,
    secs: f64,
    kids: &mut Children,
    started: &mut Started,
) -> Result<(f64, Stats, u64)> {
    let Parent {
        n,
        per,
        bell,
        orders,
        plan,
    } = *parent;
    // Each shard's hello: one forwarded post once its children's ports exist.
    let seen = bell.medium_seq();
    bell.expect(orders.len() as u32);
    for k in 0..orders.len() as u32 {
        let extra = [(SIZE_ENV, n.to_string()), (PER_ENV, per.to_string())];
        let pid = kids.spawn("payload-shard", k, &extra)?;
        plan.apply_port_worker(pid, k);
        started.shards.push(pid);
    }
    let shards = &started.shards;
    // Bounded by N: the shards share the machine's cores creating every child's ports.
    wait_all(bell, seen, hello_limit(n), kids, shards, &mut 0).context("shards' hellos")?;
    // The children's hellos, forwarded by their shards.
    let seen = bell.medium_seq();
    bell.expect(n);
    kids.spawn_robots("payload", n, plan, &mut started.children)?;
    wait_all(bell, seen, hello_limit(n), kids, shards, &mut 0).context("children's hellos")?;
    let mut tick = 0u64;
    warm_then_timed(secs, |timeouts| {
        let seen = bell.medium_seq();
        bell.expect(n);
        for (k, o) in (0..).zip(orders) {
            if o.send_copy(tick)? == 0 {
                bail!("shard {k} no longer subscribes to its orders");
            }
            bell.ring_port(k);
        }
        wait_all(bell, seen, ROUND_LIMIT, kids, shards, timeouts)?;
        tick += 1;
        Ok(())
    })
}

/// Waits until the medium's word moves from `seen` (the forward that brought `arrived`
/// to `expected`), 20 ms at a time, at most `limit`; after every timed-out wait (counted
/// in `timeouts`) a shard that has ended is an error.
fn wait_all(
    bell: &Doorbell,
    seen: u32,
    limit: Duration,
    kids: &mut Children,
    shards: &[u32],
    timeouts: &mut u64,
) -> Result<()> {
    let start = Instant::now();
    while bell.medium_seq() == seen {
        bell.wait_medium(seen, PARENT_WAKE);
        if bell.medium_seq() != seen {
            break;
        }
        *timeouts += 1;
        if let Some((pid, status)) = kids.exited(shards) {
            let k = shards.iter().position(|&p| p == pid).unwrap_or(usize::MAX);
            bail!("shard {k} (pid {pid}) ended: {status}");
        }
        if start.elapsed() > limit {
            bail!("the shards did not forward every child's answer within {limit:?}");
        }
    }
    Ok(())
}

/// A payload floor shard: creates its children's ports, says hello, collects their
/// hellos, then serves rounds until the stop order; its children get their stop frame
/// whatever ended it.
pub fn shard() -> Result<()> {
    let k: u32 = child_env(super::common::ID_ENV)?.parse()?;
    let n: u32 = child_env(SIZE_ENV)?.parse()?;
    let per: u32 = child_env(PER_ENV)?.parse()?;
    let range = shard_range(n, per, k).with_context(|| format!("shard {k} of {n} by {per}"))?;
    let node = child_node()?;
    let ports = range
        .clone()
        .map(|i| Port::create(&node, i))
        .collect::<Result<Vec<_>>>()?;
    let orders: Subscriber<Service, u64, ()> = node
        .service_builder(&service_name(&order_service(k))?)
        .publish_subscribe::<u64>()
        .open()
        .context("opening the shard's orders")?
        .subscriber_builder()
        .create()?;
    let bell = Doorbell::open(&child_env(PREFIX_ENV)?, n)?;
    if bell.port_of(range.start) != Some(k) {
        bail!(
            "shard {k}: the doorbell puts child {} elsewhere",
            range.start
        );
    }
    ipc::catch_termination();
    let shard = Shard {
        k,
        n,
        range,
        ports,
        bell,
        orders,
    };
    let r = shard.serve();
    for (i, p) in shard.range.clone().zip(&shard.ports) {
        let _ = p.send(i, 0, FRAME_STOP);
    }
    for g in shard.range.clone().step_by(GROUP as usize) {
        shard.bell.ring_group_of(g);
    }
    r
}

struct Shard {
    k: u32,
    n: u32,
    range: std::ops::Range<u32>,
    ports: Vec<Port>,
    bell: Doorbell,
    orders: Subscriber<Service, u64, ()>,
}

impl Shard {
    fn serve(&self) -> Result<()> {
        let mut answered = vec![false; self.ports.len()];
        // Counted at this shard's word from before its hello: the children start after.
        self.start_round();
        self.bell.post_forwarded(1);
        self.collect(None, &mut answered, hello_limit(self.n))?;
        loop {
            let seen = self.bell.port_seq(self.k);
            let Some(tick) = self.orders.receive()?.map(|s| *s.payload()) else {
                if ipc::termination_requested() {
                    return Ok(());
                }
                self.bell.wait_port(self.k, seen, PARENT_WAKE);
                continue;
            };
            if tick == STOP_ORDER {
                return Ok(());
            }
            answered.fill(false);
            self.start_round();
            for (i, p) in self.range.clone().zip(&self.ports) {
                p.send(i, tick, 0)?;
                if (i + 1).is_multiple_of(GROUP) || i + 1 == self.range.end {
                    self.bell.ring_group_of(i);
                }
            }
            self.collect(Some(tick), &mut answered, SHARD_ROUND_LIMIT)?;
        }
    }

    /// As a port worker: the post completing this round's count wakes the shard.
    fn start_round(&self) {
        self.bell.restart_port_round(self.k);
        self.bell.expect_at_port(self.k, self.ports.len() as u32);
    }

    /// As a port worker: drain the children that posted, take their valid answers and
    /// count them for the parent, until each child not yet `answered` gave one for `tick`
    /// (its hello when `None`); a wait on the shard's word (20 ms bound) between drains.
    fn collect(&self, tick: Option<u64>, answered: &mut [bool], limit: Duration) -> Result<()> {
        let start = Instant::now();
        let mut pending = answered.iter().filter(|a| !**a).count();
        let mut mail = Vec::with_capacity(self.ports.len());
        loop {
            let seen = self.bell.port_seq(self.k);
            mail.clear();
            self.bell.take_mail_of(self.range.clone(), |i| mail.push(i));
            let mut newly = 0;
            for &i in &mail {
                let j = (i - self.range.start) as usize;
                if self.ports[j].take_answer(i, self.n, tick, &mut answered[j])? {
                    newly += 1;
                }
            }
            self.bell.post_forwarded(newly);
            pending -= newly as usize;
            if pending == 0 {
                return Ok(());
            }
            if start.elapsed() > limit {
                let late = self.range.clone().zip(answered.iter()).find(|(_, a)| !**a);
                bail!(
                    "shard {}: {pending} of its {} children did not answer within {limit:?} (child {} among them)",
                    self.k,
                    self.ports.len(),
                    late.map_or(0, |(i, _)| i)
                );
            }
            self.bell.wait_port(self.k, seen, PARENT_WAKE);
            if self.bell.port_seq(self.k) == seen && ipc::termination_requested() {
                bail!("shard {}: terminated mid-round", self.k);
            }
        }
    }
}
