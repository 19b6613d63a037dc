//! Lockstep: tick `n` — publish the truth of `n`, send every live robot its frame of `n`,
//! wait for each live robot's action for `n` up to the deadline, step. A robot that misses
//! the deadline keeps its heading and broadcasts nothing that tick. With no misses the run
//! is reproducible bit for bit (the in-process engine gives the same trajectory).
//!
//! Timestamps are stamped and summarised (age of information, loop latency) but never
//! read by a decision: which action counts is decided by its tick alone.

use super::io::{percentiles_us, revive_on_hello, Io, WAKE_BOUND};
use super::monotonic::monotonic_ns;
use super::ports::count_unserved;
use super::report::MediumReport;
use crate::radio_log::RadioLog;
use crate::Medium;
use anyhow::{Context, Result};
use shared::doorbell::GROUP;
use shared::timeline::Kind;
use shared::wire::{Action, ActionKind, SnapshotHeader};
use std::time::{Duration, Instant};

/// The first tick's deadline is longer by this per robot: every robot's first frame and
/// action touch their shared memory for the first time (its pages are allocated and
/// mapped then), which took 2-5 times a steady tick at 10,000-15,000 robots (3.7 s at
/// 15,000, against 0.8-1.0 s after) and missed the 2 s default deadline. A small fleet
/// barely notices: 20 ms at 20 robots.
const FIRST_TICK_SLACK_PER_ROBOT: Duration = Duration::from_millis(1);

/// One wait between ticks (for acks or pacing): a hello revives a respawned robot, any
/// other action is stale. False on a termination request.
fn between_ticks(io: &mut Io, wait: Duration, medium: &mut Medium) -> Result<bool> {
    io.pump(wait, &mut std::iter::empty(), &mut |i, a, _| {
        revive_on_hello(medium, i, a);
    })
}

/// Runs ticks `0..=steps`.
pub(crate) fn run(io: &mut Io, medium: &mut Medium, report: &mut MediumReport) -> Result<()> {
    let s = io.s;
    let n = io.n;
    let deadline = Duration::from_millis(s.deadline_ms);
    let first_tick_slack = FIRST_TICK_SLACK_PER_ROBOT * n as u32;
    let mut header = SnapshotHeader {
        robots: s.robots,
        ..Default::default()
    };
    let mut actions: Vec<Option<Action>> = vec![None; n];
    // `frame_sent_at_ns` of the frame each robot's current heading was decided on.
    let mut basis: Vec<u64> = vec![0; n];
    let mut latencies: Vec<u64> = Vec::with_capacity(n);
    let mut ages: Vec<u64> = Vec::with_capacity(n);
    let mut step_wall = Duration::ZERO;
    let period = Duration::from_millis(s.tick_period_ms);
    let mut tick_started: Option<Instant> = None;
    let mut signalled = false;
    // Ticks in a row each live robot's frame reached nobody.
    let mut unserved: Vec<u32> = vec![0; n];
    let order = frame_order(n as u32, &s.host_ids());
    let mut radio_log = match &s.radio_log {
        Some(p) => Some(
            RadioLog::create(p)
                .with_context(|| format!("creating the radio log {}", p.display()))?,
        ),
        None => None,
    };
    for tick in 0..=s.steps {
        header.tick = tick;
        header.live = medium.live();
        header.invalid_samples = std::mem::take(&mut io.invalid);
        header.foreign_ports = std::mem::take(&mut io.foreign_ports);
        header.foreign_samples = std::mem::take(&mut io.foreign_samples);
        report.invalid_samples += u64::from(header.invalid_samples);
        header.step_wall_ns = step_wall.as_nanos() as u64;
        header.last = u32::from(tick == s.steps);
        (header.latency_p50_us, header.latency_p99_us) = percentiles_us(&mut latencies);
        latencies.clear();
        let now = io.now_ns();
        ages.clear();
        ages.extend(
            (0..n)
                .filter(|&i| medium.is_alive(i as u32) && basis[i] != 0)
                .map(|i| now.saturating_sub(basis[i])),
        );
        (header.aoi_p50_us, header.aoi_p99_us) = percentiles_us(&mut ages);
        io.publish_snapshot(&mut header, medium)?;
        report.ticks = tick;
        if tick == s.steps {
            break;
        }
        // Flow control: start tick n only once snapshot n + 1 - window is acknowledged.
        if !io.may_step(tick) {
            io.wake_supervisor()?;
        }
        while !io.may_step(tick) {
            if !between_ticks(io, WAKE_BOUND, medium)? {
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
                if !between_ticks(io, slice, medium)? {
                    signalled = true;
                    break;
                }
            }
        }
        if signalled {
            break;
        }
        tick_started = Some(Instant::now());
        // The lives not bound yet: nobody but their robot may hold them.
        io.guard_lives();
        // Look at the dead robots every tick too, so a respawned robot rejoins even if the
        // mail bit of its hello was not set (a robot can write the doorbell wrong).
        let dead: Vec<usize> = (0..n).filter(|&i| !medium.is_alive(i as u32)).collect();
        if !dead.is_empty()
            && !io.pump(Duration::ZERO, &mut dead.into_iter(), &mut |i, a, _| {
                if revive_on_hello(medium, i, a) {
                    basis[i] = 0;
                }
            })?
        {
            break;
        }

        medium.faults_at(tick);
        // The tick's held broadcasts, decided before its frames (a delay model only).
        medium.offer(tick);
        if let Some(log) = radio_log.as_mut() {
            log.tick(medium, tick).context("writing the radio log")?;
        }
        let t0 = Instant::now();
        let frames_at = io.trace_now();
        header = SnapshotHeader {
            robots: s.robots,
            ..Default::default()
        };
        actions.iter_mut().for_each(|a| *a = None);
        let mut pending: Vec<bool> = (0..n as u32).map(|i| medium.is_alive(i)).collect();
        let mut waiting = pending.iter().filter(|&&p| p).count();
        // Set before any frame goes out: only the last answer wakes the medium.
        io.bell.expect(waiting as u32);
        if io.ports.senses() {
            // The workers sense the frames; each checks its frames reach its robots.
            io.ports.send_world(tick, medium, io.bell)?;
            header.frames_sent = waiting as u32;
        } else {
            send_frames(
                io,
                medium,
                tick,
                &order,
                &pending,
                &mut unserved,
                &mut header,
            )?;
        }
        report.frames_sent += u64::from(header.frames_sent);
        let wait_at = io.trace_now();
        io.mark(Kind::Frames, tick, frames_at, wait_at, 0);
        let tick_deadline = t0
            + deadline
            + if tick == 0 {
                first_tick_slack
            } else {
                Duration::ZERO
            };
        // Stragglers are looked for (their subscribers drained, the nodes listed) only
        // after WAKE_BOUND without progress, and not before the round has taken twice as
        // long as the last one (a quarter of the deadline at most): a big fleet's tick is
        // longer than WAKE_BOUND, its answers come in bursts (a port worker forwards its
        // robots' once they are all in), and a look costs a few syscalls per robot asked
        // about (at 10,000 robots looking after WAKE_BOUND took most of the medium's
        // time, and looking after one round's time still made one tick in three ~100 ms longer).
        let look_after = (2 * step_wall).min(deadline / 4);
        let mut last_liveness = Instant::now();
        let mut waiting_at_last_look = waiting;
        while waiting > 0 {
            let now = Instant::now();
            if now >= tick_deadline {
                break;
            }
            let slice = (tick_deadline - now).min(WAKE_BOUND);
            let mut stalled = false;
            if last_liveness.elapsed() >= WAKE_BOUND && t0.elapsed() >= look_after {
                stalled = waiting >= waiting_at_last_look;
                if !stalled {
                    last_liveness = Instant::now();
                    waiting_at_last_look = waiting;
                }
            }
            let stragglers: Vec<usize> = if stalled {
                (0..n).filter(|&i| pending[i]).collect()
            } else {
                Vec::new()
            };
            let ok = io.pump(
                slice,
                &mut stragglers.into_iter(),
                &mut |i, a, received_at| {
                    if a.kind() == Some(ActionKind::Act) && a.tick == tick && pending[i] {
                        actions[i] = Some(a);
                        pending[i] = false;
                        waiting -= 1;
                        if a.frame_sent_at_ns != 0 {
                            latencies.push(received_at.saturating_sub(a.frame_sent_at_ns));
                        }
                    } else if revive_on_hello(medium, i, a) {
                        basis[i] = 0;
                    }
                },
            )?;
            if !ok {
                signalled = true;
                break;
            }
            if waiting > 0 && stalled {
                last_liveness = Instant::now();
                waiting_at_last_look = waiting;
                let asked: Vec<usize> = (0..n).filter(|&i| pending[i]).collect();
                for id in io.reap_dead_nodes(medium, tick, &asked) {
                    if pending[id as usize] {
                        pending[id as usize] = false;
                        waiting -= 1;
                    }
                }
            }
        }
        if signalled {
            break;
        }
        let step_at = io.trace_now();
        io.mark(Kind::Wait, tick, wait_at, step_at, 0);
        if step_at != 0 && waiting > 0 {
            for i in (0..n).filter(|&i| pending[i]) {
                io.mark(Kind::Miss, tick, step_at, step_at, i as u64);
            }
        }
        header.truncated_neighbours += io.ports.take_truncated();
        header.dropped_broadcasts += io.ports.take_lost();
        header.dropped_broadcasts += medium.held_lost_to_dead();
        header.delayed_broadcasts = medium.held_heard();
        header.held_broadcasts = medium.held() as u32;
        header.deadline_misses = waiting as u32;
        report.deadline_misses += waiting as u64;
        header.actions_received = actions.iter().filter(|a| a.is_some()).count() as u32;
        report.broadcasts_sent += u64::from(header.actions_received);
        for (i, a) in actions.iter().enumerate() {
            if let Some(a) = a {
                basis[i] = a.frame_sent_at_ns;
            }
        }
        medium.step(&actions);
        io.mark(Kind::Step, tick, step_at, io.trace_now(), 0);
        step_wall = t0.elapsed();
    }
    if let Some(log) = radio_log {
        log.finish().context("writing the radio log")?;
    }
    Ok(())
}

/// One step of sending a tick's frames.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum FrameStep {
    /// Robot `i`'s frame, if it is owed one.
    Send(u32),
    /// Ring the group of robot `i`.
    Ring(u32),
}

/// The order a tick's frames go out in, for `n` robots of which `remote` run on other
/// hosts: each host's robots first, at once, then a ring of the group its bridge waits on
/// (its last robot's), so that the bridge carries them while the medium makes the local
/// ones (in id order the hosts' robots, the last ids, went last); then the local robots
/// in id order, each group with local robots rung as soon as its frames are out. Local
/// robots woken with a bridge's group look, find no frame yet, and wait again.
fn frame_order(n: u32, remote: &[std::ops::Range<u32>]) -> Vec<FrameStep> {
    let mut steps = Vec::with_capacity(n as usize + n.div_ceil(GROUP) as usize);
    for r in remote.iter().filter(|r| !r.is_empty()) {
        steps.extend(r.clone().map(FrameStep::Send));
        steps.push(FrameStep::Ring(r.end - 1));
    }
    let mut local_in_group = false;
    for i in 0..n {
        if !remote.iter().any(|r| r.contains(&i)) {
            steps.push(FrameStep::Send(i));
            local_in_group = true;
        }
        // One system call per group, as soon as its frames are out.
        if (i + 1).is_multiple_of(GROUP) || i + 1 == n {
            if local_in_group {
                steps.push(FrameStep::Ring(i));
            }
            local_in_group = false;
        }
    }
    steps
}

/// Senses every pending robot's frame and sends it, in `order` ([`frame_order`]): the
/// medium senses itself when it holds the ports (with workers, they sense).
fn send_frames(
    io: &mut Io,
    medium: &mut Medium,
    tick: u64,
    order: &[FrameStep],
    pending: &[bool],
    unserved: &mut [u32],
    header: &mut SnapshotHeader,
) -> Result<()> {
    for &step in order {
        let i = match step {
            FrameStep::Ring(i) => {
                io.ports.ring_group_of(io.bell, i);
                continue;
            }
            FrameStep::Send(i) if pending[i as usize] => i as usize,
            FrameStep::Send(_) => continue,
        };
        let mut stats = crate::SenseStats::default();
        let clock = io.clock;
        let served = io.ports.send_frame(i, |f| {
            stats = medium.sense_into(tick, i as u32, f);
            f.sent_at_ns = clock.run_ns(monotonic_ns());
        })?;
        header.truncated_neighbours += stats.truncated;
        header.dropped_broadcasts += stats.lost;
        count_unserved(&mut unserved[i], served, i as u32)?;
        header.frames_sent += 1;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use FrameStep::{Ring, Send};

    #[test]
    fn without_hosts_frames_go_in_id_order_and_each_group_is_rung_once_its_frames_are_out() {
        let steps = frame_order(70, &[]);
        let mut want: Vec<FrameStep> = (0..32).map(Send).collect();
        want.push(Ring(31));
        want.extend((32..64).map(Send));
        want.push(Ring(63));
        want.extend((64..70).map(Send));
        want.push(Ring(69));
        assert_eq!(steps, want);
    }

    #[test]
    fn hosts_robots_go_first_each_host_rung_at_its_last_then_the_local_groups() {
        // Robots 0..20 here, 20..30 on one host, 30..70 on another.
        let steps = frame_order(70, &[20..30, 30..70]);
        let mut want: Vec<FrameStep> = (20..30).map(Send).collect();
        want.push(Ring(29));
        want.extend((30..70).map(Send));
        want.push(Ring(69));
        want.extend((0..20).map(Send));
        // Group 0..32 holds the local robots; 32..64 and 64..70 hold none.
        want.push(Ring(31));
        assert_eq!(steps, want);
        let mut sent: Vec<u32> = steps
            .iter()
            .filter_map(|s| match s {
                Send(i) => Some(*i),
                Ring(_) => None,
            })
            .collect();
        sent.sort_unstable();
        assert_eq!(sent, (0..70).collect::<Vec<_>>(), "each robot once");
    }
}
