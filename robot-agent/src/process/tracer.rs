//! The robot's timeline for `--trace`, and the clock it reads.

use shared::clock::RunClock;
use shared::timeline::{Kind, Recorder};
use shared::wire::Frame;

/// `CLOCK_MONOTONIC`, ns: the time base every process of the run shares.
pub(crate) fn monotonic_ns() -> u64 {
    use nix::time::{clock_gettime, ClockId};
    clock_gettime(ClockId::CLOCK_MONOTONIC).map_or(0, |t| {
        t.tv_sec() as u64 * 1_000_000_000 + t.tv_nsec() as u64
    })
}

/// The robot's timeline for `--trace`: its own file, mapped. Off, it reads no clock.
pub struct Tracer {
    pub(super) rec: Option<Recorder>,
    pub(super) clock: RunClock,
}

impl Tracer {
    /// `CLOCK_MONOTONIC` when tracing, else 0.
    #[inline]
    pub(crate) fn now(&self) -> u64 {
        if self.rec.is_some() {
            monotonic_ns()
        } else {
            0
        }
    }

    /// One answered frame: taken off the subscriber `t0..t1`, decided `t1..t2`, its action
    /// published `t2..t3`.
    pub(crate) fn answered(&mut self, frame: &Frame, [t0, t1, t2, t3]: [u64; 4]) {
        if let Some(r) = self.rec.as_mut() {
            let sent = self.clock.monotonic_ns(frame.sent_at_ns);
            r.span(Kind::Sense, frame.tick, t0, t1, sent);
            r.span(Kind::Decide, frame.tick, t1, t2, 0);
            r.span(Kind::Act, frame.tick, t2, t3, 0);
        }
    }

    /// Frames taken off the subscriber `t0..t1`, the newest `frame` (async).
    pub(crate) fn sensed(&mut self, frame: &Frame, t0: u64, t1: u64) {
        if let Some(r) = self.rec.as_mut() {
            let sent = self.clock.monotonic_ns(frame.sent_at_ns);
            r.span(Kind::Sense, frame.tick, t0, t1, sent);
        }
    }

    /// The frame of `tick` decided `t0..t1` and its action published `t1..t2` (async).
    pub(crate) fn acted(&mut self, tick: u64, t0: u64, t1: u64, t2: u64) {
        if let Some(r) = self.rec.as_mut() {
            r.span(Kind::Decide, tick, t0, t1, 0);
            r.span(Kind::Act, tick, t1, t2, 0);
        }
    }
}
