//! What the two timing loops ([`super::lockstep`], [`super::asynchronous`]) share: the
//! run's ports, doorbell, clock and counters ([`Io`]), the bound on a wait, and the
//! handling of a dead robot's hello and of latency figures, so neither loop names the
//! process that starts it.

use super::liveness;
use super::monotonic::monotonic_ns;
use super::ports::{self, Mail};
use crate::Medium;
use anyhow::Result;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use shared::clock::RunClock;
use shared::doorbell::Doorbell;
use shared::ipc::{self, Service};
use shared::lives::Lives;
use shared::scenario::Scenario;
use shared::timeline::{Kind, Recorder};
use shared::wire::{Action, ActionKind, RobotTruth, SnapshotHeader};
use std::cell::RefCell;
use std::time::{Duration, Instant};

/// Bound on one wait; every timeout drains what is pending.
pub(super) const WAKE_BOUND: Duration = Duration::from_millis(20);
/// How often the nodes on lives not bound yet are looked at (a file each).
const NODES_EVERY: Duration = Duration::from_secs(1);
/// The supervisor is woken at least every this many snapshots.
const SNAPSHOT_WAKE_EVERY: u64 = 16;

/// Everything the timing loops share: the scenario, the ports, the doorbell, the clock and
/// the counters the supervisor's acks and the validators feed.
pub(crate) struct Io<'a> {
    pub(crate) s: &'a Scenario,
    pub(crate) n: usize,
    pub(crate) config: &'a iceoryx2::config::Config,
    pub(crate) ports: &'a ports::Ports,
    /// Wake-ups to and from the robots and the supervisor.
    pub(crate) bell: &'a Doorbell,
    pub(super) mail: Vec<usize>,
    pub(super) forwarded: Vec<(usize, Mail)>,
    /// Every robot's current life (this process writes it).
    pub(crate) lives: &'a Lives,
    /// Ports of processes that are not the run's found on robots' services since the
    /// last snapshot, and their samples dropped.
    pub(crate) foreign_ports: u32,
    pub(crate) foreign_samples: u32,
    pub(super) ack_sub: &'a Subscriber<Service, u64, ()>,
    pub(super) snap_pub: &'a Publisher<Service, [RobotTruth], SnapshotHeader>,
    pub(super) snap_notifier: &'a Notifier<Service>,
    /// The run clock.
    pub(crate) clock: RunClock,
    /// Invalid samples since the last snapshot.
    pub(crate) invalid: u32,
    /// The newest snapshot the supervisor acknowledged.
    pub(crate) last_ack: Option<u64>,
    /// The ack window.
    pub(crate) window: u64,
    /// Which robots' processes are gone.
    pub(super) liveness: liveness::Liveness,
    /// Removes dead robots' iceoryx2 resources off the tick.
    pub(super) cleaner: liveness::Cleaner,
    /// When the lives not bound yet were last looked at, and their nodes.
    pub(super) guarded: Instant,
    pub(super) guarded_nodes: Instant,
    /// The medium's timeline, when traced.
    pub(super) trace: RefCell<Option<Recorder>>,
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
            let dropped = header.dropped_frames + header.dropped_broadcasts;
            self.mark(Kind::Dropped, header.tick, t1, t1, dropped.into());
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

/// A hello from a robot the medium considers dead is a respawn: it rejoins where it died.
/// Returns whether it did.
pub(super) fn revive_on_hello(medium: &mut Medium, id: usize, a: Action) -> bool {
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
