//! Async timing: the world moves on its own clock and robots run their own loops.
//!
//! All times are run-clock ns ([`shared::clock`]); one run-clock second lasts
//! `1 / time_scale` wall seconds.
//!
//! - **Physics**: step `k → k + 1` is due at `t0 + (k + 1) / physics_hz`. It applies each
//!   live robot's latest valid action received since the previous step (heading and
//!   state); a robot with no new action keeps its heading. A snapshot is published after
//!   every step (tick 0 at `t0`), under the same ack window as lockstep: while the
//!   supervisor lags, the step waits (frames and actions go on). A step more than one
//!   period late restarts the grid from now (no burst of catch-up steps); it is counted.
//! - **Frames**: every live robot is sensed at `t0 + j / sense_hz`, from the world of the
//!   current tick. Each frame may be lost, and is delayed, by the [`Channel`] model; it is
//!   stamped with its sensing time, so a delay shows in the age of information.
//! - **Broadcasts**: the broadcast of each valid action is a radio message: lost or
//!   delayed by the channel, then released. A released broadcast is heard, in the frames
//!   of the robots that sense its sender, for one nominal control period
//!   (`1 / control_hz`) or until the sender's next broadcast is released; a dead sender is
//!   silent. (Lockstep's "heard at the next tick only" is the special case where the
//!   control period is the tick.)
//! - **Liveness**: a live robot that was delivered a frame and has not answered for
//!   `liveness_ms` of run-clock time since is declared dead ([`Medium::kill`]); a robot
//!   that is sent nothing owes nothing (lost frames do not kill it). The limit is at least
//!   two of the longest control periods, `2 (1 + jitter) / control_hz`, so a slow robot is
//!   not mistaken for a dead one. A dead or vanished iceoryx2 node is declared dead as in
//!   lockstep; a dead robot's hello revives it.
//!
//! Per snapshot: age of information over live robots (snapshot time − `sent_at_ns` of
//! the frame the robot's current action was decided on) and control-loop latency over the
//! actions received since the previous snapshot (received − `frame_sent_at_ns`), median
//! and 99th percentile in run-clock µs; frames sent, actions received, frames and
//! broadcasts dropped since the previous snapshot.

use super::channel::{Channel, CompactFrame, DelayQueue, InAir, Kind};
use super::io::{percentiles_us, revive_on_hello, Io, WAKE_BOUND};
use super::report::MediumReport;
use crate::Medium;
use anyhow::Result;
use shared::clock::RunClock;
use shared::timeline::Kind as Mark;
use shared::wire::{Action, ActionKind, Broadcast, Frame, SnapshotHeader};
use std::time::{Duration, Instant};

/// Events at `origin + count × period`; a late event more than one period behind moves
/// the grid instead of bursting.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Schedule {
    origin: f64,
    period: f64,
    count: u64,
}

impl Schedule {
    pub(crate) fn new(origin_ns: u64, period_ns: f64, first: u64) -> Self {
        Self {
            origin: origin_ns as f64,
            period: period_ns,
            count: first,
        }
    }

    /// When the next event is due, ns.
    pub(crate) fn next(&self) -> u64 {
        (self.origin + self.count as f64 * self.period) as u64
    }

    /// The due event happened at `now`: schedules the next. Returns true when it was more
    /// than a period late (the grid then restarts one period after `now`).
    pub(crate) fn advance(&mut self, now: u64) -> bool {
        self.count += 1;
        if self.next() <= now {
            self.origin = now as f64 + self.period - self.count as f64 * self.period;
            return true;
        }
        false
    }
}

/// Per-robot message counters at a tick, for the channel draws (`k` of [`Channel`]).
#[derive(Clone, Copy, Default)]
struct Counter {
    tick: u64,
    k: u64,
}

impl Counter {
    fn next(&mut self, tick: u64) -> u64 {
        if self.tick != tick {
            *self = Counter { tick, k: 0 };
        }
        self.k += 1;
        self.k - 1
    }
}

/// Counters of the current snapshot period.
#[derive(Default)]
struct Period {
    frames_sent: u32,
    actions_received: u32,
    truncated: u32,
    dropped_frames: u32,
    dropped_broadcasts: u32,
    latencies: Vec<u64>,
}

struct State {
    channel: Channel,
    clock: RunClock,
    hold_ns: u64,
    /// Latest valid action of each robot since the last step.
    pending: Vec<Option<Action>>,
    /// `frame_sent_at_ns` behind each robot's current heading.
    basis: Vec<u64>,
    /// Delivery time of the first frame a robot got after its last action.
    owed_since: Vec<Option<u64>>,
    /// Each robot's audible broadcast and its release time.
    current: Vec<Option<(u64, Box<Broadcast>)>>,
    frame_counts: Vec<Counter>,
    broadcast_counts: Vec<Counter>,
    frames: DelayQueue<CompactFrame>,
    air: DelayQueue<InAir>,
    period: Period,
}

impl State {
    fn forget(&mut self, i: usize) {
        self.pending[i] = None;
        self.basis[i] = 0;
        self.owed_since[i] = None;
        self.current[i] = None;
    }

    fn on_action(
        &mut self,
        medium: &mut Medium,
        report: &mut MediumReport,
        i: usize,
        a: Action,
        received_at: u64,
    ) {
        match a.kind() {
            // A hello from a dead robot is a respawn.
            Some(ActionKind::Hello) if revive_on_hello(medium, i, a) => self.forget(i),
            Some(ActionKind::Act) if medium.is_alive(i as u32) => {
                self.period.actions_received += 1;
                report.broadcasts_sent += 1;
                if a.frame_sent_at_ns != 0 {
                    self.period
                        .latencies
                        .push(received_at.saturating_sub(a.frame_sent_at_ns));
                }
                self.pending[i] = Some(a);
                self.owed_since[i] = None;
                let k = self.broadcast_counts[i].next(a.tick);
                if self.channel.lost(Kind::Broadcast, a.tick, i as u32, k) {
                    self.period.dropped_broadcasts += 1;
                    report.broadcasts_dropped += 1;
                    return;
                }
                let delay = self.channel.delay_ns(Kind::Broadcast, a.tick, i as u32, k);
                if delay == 0 {
                    self.current[i] = Some((received_at, Box::new(a.broadcast)));
                } else {
                    self.air.push(
                        received_at + delay,
                        InAir {
                            sender: i as u32,
                            broadcast: Box::new(a.broadcast),
                        },
                    );
                }
            }
            // A dead robot's actions are ignored until it says hello again.
            _ => {}
        }
    }

    /// Replaces the broadcasts `Medium::sense_into` put in `f` by the ones audible at `now`
    /// from the neighbours it senses.
    fn fill_broadcasts(&self, f: &mut Frame, now: u64) {
        let mut heard = 0;
        for k in 0..f.neighbours().len() {
            let j = f.neighbours[k].id as usize;
            if let Some((released, b)) = &self.current[j] {
                if now < released + self.hold_ns {
                    f.broadcasts[heard] = **b;
                    heard += 1;
                }
            }
        }
        f.broadcast_count = heard as u32;
    }

    fn delivered(&mut self, i: usize, now: u64) {
        self.owed_since[i].get_or_insert(now);
    }
}

/// Runs `steps` physics steps in real time.
pub(crate) fn run(io: &mut Io, medium: &mut Medium, report: &mut MediumReport) -> Result<()> {
    let s = io.s;
    let n = io.n;
    let a = &s.asynchronous;
    let longest_control = 1e9 * (1.0 + a.jitter) / a.control_hz;
    let liveness_ns = (a.liveness_ms * 1e6).max(2.0 * longest_control);
    if liveness_ns > a.liveness_ms * 1e6 {
        tracing::warn!(
            liveness_ms = a.liveness_ms,
            used_ms = liveness_ns / 1e6,
            "liveness limit raised to two of the longest control periods"
        );
    }
    let liveness_ns = liveness_ns as u64;
    let mut st = State {
        channel: Channel::new(s.seed, a),
        clock: io.clock,
        hold_ns: (1e9 / a.control_hz) as u64,
        pending: vec![None; n],
        basis: vec![0; n],
        owed_since: vec![None; n],
        current: (0..n).map(|_| None).collect(),
        frame_counts: vec![Counter::default(); n],
        broadcast_counts: vec![Counter::default(); n],
        frames: DelayQueue::default(),
        air: DelayQueue::default(),
        period: Period::default(),
    };
    let mut scratch = Box::<Frame>::default();
    let mut ages: Vec<u64> = Vec::with_capacity(n);
    let mut actions: Vec<Option<Action>> = vec![None; n];
    // Node liveness costs a look at every node's files: not more often than this.
    let node_interval = Duration::from_millis(100) + Duration::from_micros(100 * n as u64);
    let mut last_node_check = Instant::now();
    let mut last_full_drain = Instant::now();
    // Whether the last pass waited for acks (the supervisor is woken once per stall).
    let mut blocked_before = false;

    let t0 = io.now_ns();
    let mut physics = Schedule::new(t0, 1e9 / a.physics_hz, 1);
    let mut sense = Schedule::new(t0, 1e9 / a.sense_hz, 0);
    let mut tick = 0u64;
    let mut header = SnapshotHeader {
        robots: s.robots,
        live: medium.live(),
        last: u32::from(s.steps == 0),
        ..Default::default()
    };
    io.publish_snapshot(&mut header, medium)?;
    report.ticks = 0;
    if s.steps == 0 {
        return Ok(());
    }
    loop {
        let now = io.now_ns();
        while let Some((released, b)) = st.air.pop_due(now) {
            if medium.is_alive(b.sender) {
                st.current[b.sender as usize] = Some((released, b.broadcast));
            }
        }
        let mut blocked = false;
        if now >= physics.next() {
            if io.may_step(tick) {
                let wall0 = Instant::now();
                let step_at = io.trace_now();
                for (i, slot) in actions.iter_mut().enumerate() {
                    *slot = if medium.is_alive(i as u32) {
                        st.pending[i].take()
                    } else {
                        None
                    };
                    if let Some(a) = slot {
                        st.basis[i] = a.frame_sent_at_ns;
                    }
                }
                medium.step(&actions);
                io.mark(Mark::Step, tick, step_at, io.trace_now(), 0);
                tick += 1;
                let p = std::mem::take(&mut st.period);
                header = SnapshotHeader {
                    tick,
                    robots: s.robots,
                    live: medium.live(),
                    invalid_samples: std::mem::take(&mut io.invalid),
                    foreign_ports: std::mem::take(&mut io.foreign_ports),
                    foreign_samples: std::mem::take(&mut io.foreign_samples),
                    frames_sent: p.frames_sent,
                    actions_received: p.actions_received,
                    truncated_neighbours: p.truncated,
                    dropped_frames: p.dropped_frames,
                    dropped_broadcasts: p.dropped_broadcasts,
                    last: u32::from(tick == s.steps),
                    ..Default::default()
                };
                report.invalid_samples += u64::from(header.invalid_samples);
                let mut latencies = p.latencies;
                (header.latency_p50_us, header.latency_p99_us) = percentiles_us(&mut latencies);
                let at = io.now_ns();
                ages.clear();
                ages.extend(
                    (0..n)
                        .filter(|&i| medium.is_alive(i as u32) && st.basis[i] != 0)
                        .map(|i| at.saturating_sub(st.basis[i])),
                );
                (header.aoi_p50_us, header.aoi_p99_us) = percentiles_us(&mut ages);
                header.step_wall_ns = wall0.elapsed().as_nanos() as u64;
                io.publish_snapshot(&mut header, medium)?;
                report.ticks = tick;
                if tick == s.steps {
                    break;
                }
                if physics.advance(now) {
                    report.late_steps += 1;
                }
            } else {
                if !blocked_before {
                    io.wake_supervisor()?;
                }
                blocked = true;
            }
        }
        if now >= sense.next() {
            let frames_at = io.trace_now();
            for i in 0..n {
                if !medium.is_alive(i as u32) {
                    continue;
                }
                let id = i as u32;
                let k = st.frame_counts[i].next(tick);
                if st.channel.lost(Kind::Frame, tick, id, k) {
                    st.period.dropped_frames += 1;
                    report.frames_dropped += 1;
                    continue;
                }
                let delay = st.channel.delay_ns(Kind::Frame, tick, id, k);
                if delay == 0 {
                    let mut truncated = 0;
                    io.ports.send_frame(i, |f| {
                        truncated = medium.sense_into(tick, id, f).truncated;
                        st.fill_broadcasts(f, now);
                        f.sent_at_ns = now;
                    })?;
                    st.period.truncated += truncated;
                    io.ports.ring_robot(io.bell, i as u32);
                    st.period.frames_sent += 1;
                    report.frames_sent += 1;
                    st.delivered(i, io.now_ns());
                } else {
                    let stats = medium.sense_into(tick, id, &mut scratch);
                    st.fill_broadcasts(&mut scratch, now);
                    scratch.sent_at_ns = now;
                    st.period.truncated += stats.truncated;
                    st.frames.push(now + delay, CompactFrame::of(&scratch));
                }
            }
            // Its value is the instant the round's frames are stamped with (`now`, read
            // before the step above), so the merge finds the round of a frame.
            let stamp = if frames_at != 0 {
                st.clock.monotonic_ns(now)
            } else {
                0
            };
            io.mark(Mark::Frames, tick, frames_at, io.trace_now(), stamp);
            sense.advance(now);
        }
        while let Some((_, cf)) = st.frames.pop_due(now) {
            let i = cf.robot() as usize;
            if !medium.is_alive(i as u32) {
                continue;
            }
            io.ports.send_frame(i, |f| cf.write_into(f))?;
            io.ports.ring_robot(io.bell, i as u32);
            st.period.frames_sent += 1;
            report.frames_sent += 1;
            st.delivered(i, io.now_ns());
        }
        // Liveness: silence after a delivered frame.
        for i in 0..n {
            if let Some(since) = st.owed_since[i] {
                if medium.is_alive(i as u32) && now.saturating_sub(since) > liveness_ns {
                    tracing::info!(
                        robot = i,
                        tick,
                        silent_ms = (now - since) / 1_000_000,
                        "robot stopped answering: declared dead"
                    );
                    io.declare_dead(medium, i as u32);
                    st.forget(i);
                    report.silent_deaths += 1;
                }
            }
        }
        io.guard_lives();
        if last_node_check.elapsed() >= node_interval {
            last_node_check = Instant::now();
            let all: Vec<usize> = (0..n).collect();
            for id in io.reap_dead_nodes(medium, tick, &all) {
                st.forget(id as usize);
            }
        }

        blocked_before = blocked;
        let mut next = sense.next();
        if !blocked {
            next = next.min(physics.next());
        }
        for t in [st.frames.next_release(), st.air.next_release()]
            .into_iter()
            .flatten()
        {
            next = next.min(t);
        }
        let now = io.now_ns();
        let wait = if next > now {
            st.clock.wall((next - now) as f64).min(WAKE_BOUND)
        } else {
            Duration::ZERO
        };
        let full = last_full_drain.elapsed() >= WAKE_BOUND;
        if full {
            last_full_drain = Instant::now();
        }
        let mut which = 0..if full { n } else { 0 };
        let ok = io.pump(wait, &mut which, &mut |i, a, at| {
            st.on_action(medium, report, i, a, at)
        })?;
        if !ok {
            break;
        }
    }
    tracing::info!(queued_frames = st.frames.len(), "async run over");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_schedule_keeps_its_grid_when_slightly_late_and_moves_it_when_far_behind() {
        let mut s = Schedule::new(1000, 100.0, 1);
        assert_eq!(s.next(), 1100);
        assert!(!s.advance(1130), "30 late: stay on the grid");
        assert_eq!(s.next(), 1200);
        assert!(s.advance(1450), "250 late: restart from now");
        assert_eq!(s.next(), 1550);
        assert!(!s.advance(1550));
        assert_eq!(s.next(), 1650);
    }

    #[test]
    fn message_counters_restart_at_each_tick() {
        let mut c = Counter::default();
        assert_eq!(
            (c.next(0), c.next(0), c.next(3), c.next(3), c.next(4)),
            (0, 1, 0, 1, 0)
        );
    }
}
