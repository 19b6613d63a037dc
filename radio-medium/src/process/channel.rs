//! The channel model of async runs: per-message delay and loss for frames and radio
//! broadcasts, and the queue that holds delayed messages until their run-clock release.
//!
//! - **Loss**: a message is lost when `shared::rng::unit(seed, Channel, [kind, tick,
//!   robot, k])` is below the loss model's probability, where `k` counts that robot's
//!   messages of that kind at that tick (0 for the first). The draw depends on who and
//!   when, never on arrival order. A Gilbert–Elliott chain is one per robot and kind
//!   (its frames, its broadcasts), stepped per tick ([`crate::link`]).
//! - **Delay**: `fixed + random × u`, `u` drawn the same way from another stream. A message
//!   with zero delay is delivered at once; the others wait in a [`DelayQueue`] ordered by
//!   release time (ties in the order queued), so a random delay can reorder messages.
//!
//! Delayed frames are kept compact ([`CompactFrame`]: only the valid entries), since a
//! full [`Frame`] is 17 KB and a queue holds `robots × sense_hz × delay` of them.

use crate::link::{delay_draw, LinkLoss};
use shared::rng::{derive, unit, Domain};
use shared::scenario::{AsyncTiming, DelayShape};
use shared::wire::{Broadcast, Frame, HeardNeighbour, Neighbour};
use std::cmp::{Ordering, Reverse};
use std::collections::BinaryHeap;

/// Which kind of message a draw is for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u64)]
pub(crate) enum Kind {
    /// A sensor frame, medium → robot.
    Frame = 1,
    /// A radio broadcast, robot → robots in range.
    Broadcast = 2,
}

/// Loss and delay of the channel, seeded.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Channel {
    seed: u64,
    loss: LinkLoss,
    fixed_ns: f64,
    random_ns: f64,
    shape: DelayShape,
}

/// The longest delay a draw gives, ns: the tail of a normal or log-normal is cut here, the
/// longest a fixed-plus-uniform delay may be.
const MAX_DELAY_NS: f64 = 60e9;

impl Channel {
    /// The channel of a run.
    pub(crate) fn new(seed: u64, a: &AsyncTiming) -> Self {
        Self {
            seed,
            loss: LinkLoss::new(a.radio_loss),
            fixed_ns: a.radio_delay.fixed_ms * 1e6,
            random_ns: a.radio_delay.random_ms * 1e6,
            shape: a.radio_delay.shape,
        }
    }

    /// Whether message `k` of `robot` of this kind at `tick` is lost.
    pub(crate) fn lost(&self, kind: Kind, tick: u64, robot: u32, k: u64) -> bool {
        if self.loss.is_none() {
            return false;
        }
        let draw = unit(
            self.seed,
            Domain::Channel,
            &[kind as u64, tick, u64::from(robot), k],
        );
        let link = derive(
            self.seed,
            Domain::Channel,
            &[0x200 | kind as u64, u64::from(robot)],
        );
        // An async message has no one distance (validation refuses that model here).
        self.loss.lost(draw, link, tick, 0.0)
    }

    /// Its delay, run-clock ns.
    pub(crate) fn delay_ns(&self, kind: Kind, tick: u64, robot: u32, k: u64) -> u64 {
        if self.random_ns <= 0.0 {
            return self.fixed_ns.round() as u64;
        }
        // The uniform delay's one draw is the stream it always was; the normal's second
        // (Box–Muller) comes from a stream of its own.
        let draw = |stream: u64| {
            unit(
                self.seed,
                Domain::Channel,
                &[stream | kind as u64, tick, u64::from(robot), k],
            )
        };
        // `random_ns` is a log-normal's sigma scaled as a time: undo the ms → ns.
        let spread = match self.shape {
            DelayShape::LogNormal => self.random_ns / 1e6,
            _ => self.random_ns,
        };
        let d = delay_draw(self.shape, self.fixed_ns, spread, draw(0x100), || {
            draw(0x300)
        });
        d.min(MAX_DELAY_NS).round() as u64
    }
}

struct Entry<T> {
    release_ns: u64,
    seq: u64,
    item: T,
}

impl<T> PartialEq for Entry<T> {
    fn eq(&self, other: &Self) -> bool {
        (self.release_ns, self.seq) == (other.release_ns, other.seq)
    }
}
impl<T> Eq for Entry<T> {}
impl<T> PartialOrd for Entry<T> {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl<T> Ord for Entry<T> {
    fn cmp(&self, other: &Self) -> Ordering {
        (self.release_ns, self.seq).cmp(&(other.release_ns, other.seq))
    }
}

/// Items waiting for their run-clock release time.
pub(crate) struct DelayQueue<T> {
    heap: BinaryHeap<Reverse<Entry<T>>>,
    seq: u64,
}

impl<T> Default for DelayQueue<T> {
    fn default() -> Self {
        Self {
            heap: BinaryHeap::new(),
            seq: 0,
        }
    }
}

impl<T> DelayQueue<T> {
    /// Queues `item` for release at `release_ns`.
    pub(crate) fn push(&mut self, release_ns: u64, item: T) {
        self.seq += 1;
        self.heap.push(Reverse(Entry {
            release_ns,
            seq: self.seq,
            item,
        }));
    }

    /// The earliest release time queued.
    pub(crate) fn next_release(&self) -> Option<u64> {
        self.heap.peek().map(|e| e.0.release_ns)
    }

    /// The next item due at `now_ns`, with its release time.
    pub(crate) fn pop_due(&mut self, now_ns: u64) -> Option<(u64, T)> {
        if self.next_release()? <= now_ns {
            self.heap.pop().map(|e| (e.0.release_ns, e.0.item))
        } else {
            None
        }
    }

    /// Number of items queued.
    pub(crate) fn len(&self) -> usize {
        self.heap.len()
    }
}

/// A frame with only its valid entries, for the delay queue.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct CompactFrame {
    tick: u64,
    sent_at_ns: u64,
    robot: u32,
    flags: u32,
    compass: f64,
    neighbours: Vec<Neighbour>,
    /// (sender, root, hops, heading, valid entries) of each broadcast.
    broadcasts: Vec<(u32, u32, u32, f64, Vec<HeardNeighbour>)>,
}

impl CompactFrame {
    /// The valid content of `f`.
    pub(crate) fn of(f: &Frame) -> Self {
        Self {
            tick: f.tick,
            sent_at_ns: f.sent_at_ns,
            robot: f.robot,
            flags: f.flags,
            compass: f.compass,
            neighbours: f.neighbours().to_vec(),
            broadcasts: f
                .broadcasts()
                .iter()
                .map(|b| (b.sender, b.root, b.hops, b.heading, b.entries().to_vec()))
                .collect(),
        }
    }

    /// The robot it is for.
    pub(crate) fn robot(&self) -> u32 {
        self.robot
    }

    /// Writes it into `f` (entries past the counts are left as they are).
    pub(crate) fn write_into(&self, f: &mut Frame) {
        f.tick = self.tick;
        f.sent_at_ns = self.sent_at_ns;
        f.robot = self.robot;
        f.flags = self.flags;
        f.compass = self.compass;
        f.neighbour_count = self.neighbours.len() as u32;
        f.neighbours[..self.neighbours.len()].copy_from_slice(&self.neighbours);
        f.broadcast_count = self.broadcasts.len() as u32;
        for (slot, (sender, root, hops, heading, entries)) in
            f.broadcasts.iter_mut().zip(&self.broadcasts)
        {
            (slot.sender, slot.root, slot.hops, slot.heading) = (*sender, *root, *hops, *heading);
            slot.len = entries.len() as u32;
            slot.entries[..entries.len()].copy_from_slice(entries);
        }
    }
}

/// A broadcast in the air: released to the robots in range at its release time.
pub(crate) struct InAir {
    pub(crate) sender: u32,
    pub(crate) broadcast: Box<Broadcast>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::scenario::Delay;

    #[test]
    fn loss_draws_depend_on_who_and_when_only_and_hit_the_asked_rate() {
        let a = AsyncTiming {
            radio_loss: shared::scenario::RadioLoss::Bernoulli { p: 0.3 },
            ..Default::default()
        };
        let c = Channel::new(9, &a);
        assert_eq!(c.lost(Kind::Frame, 5, 2, 0), c.lost(Kind::Frame, 5, 2, 0));
        let n = 20_000;
        let lost = (0..n).filter(|&t| c.lost(Kind::Frame, t, 3, 0)).count();
        let rate = lost as f64 / n as f64;
        // Binomial sd at n = 20000 is 0.0032: 0.02 is over 6 sd.
        assert!((rate - 0.3).abs() < 0.02, "{rate}");
        let both = (0..n)
            .filter(|&t| c.lost(Kind::Frame, t, 3, 0) == c.lost(Kind::Broadcast, t, 3, 0))
            .count();
        assert!(
            both < n as usize * 7 / 10,
            "frame and broadcast streams are independent"
        );
        let none = Channel::new(9, &AsyncTiming::default());
        assert!((0..1000).all(|t| !none.lost(Kind::Broadcast, t, 0, 0)));
    }

    #[test]
    fn delays_are_fixed_plus_a_bounded_uniform_part() {
        let a = AsyncTiming {
            radio_delay: Delay {
                fixed_ms: 20.0,
                random_ms: 10.0,
                ..Delay::default()
            },
            ..Default::default()
        };
        let c = Channel::new(1, &a);
        let d: Vec<u64> = (0..2000)
            .map(|t| c.delay_ns(Kind::Frame, t, 0, 0))
            .collect();
        assert!(d.iter().all(|&x| (20_000_000..=30_000_000).contains(&x)));
        let mean = d.iter().sum::<u64>() as f64 / d.len() as f64;
        assert!((mean - 25e6).abs() < 0.5e6, "{mean}");
        assert_eq!(
            Channel::new(1, &AsyncTiming::default()).delay_ns(Kind::Frame, 3, 3, 0),
            0
        );
    }

    /// Mean and standard deviation of `n` delays of `text`, ms.
    fn moments(text: &str, n: u64) -> (f64, f64, Vec<f64>) {
        let a = AsyncTiming {
            radio_delay: text.parse().unwrap(),
            ..Default::default()
        };
        let c = Channel::new(3, &a);
        let d: Vec<f64> = (0..n)
            .map(|t| c.delay_ns(Kind::Broadcast, t, 1, 0) as f64 / 1e6)
            .collect();
        let mean = d.iter().sum::<f64>() / n as f64;
        let var = d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
        (mean, var.sqrt(), d)
    }

    #[test]
    fn uniform_and_normal_delays_have_their_mean_and_spread() {
        let n = 100_000;
        // uniform:10,30: mean 20, sd 20 / √12 = 5.77; the mean's sd is 0.018 ms.
        let (mean, sd, d) = moments("uniform:10,30", n);
        assert!(d.iter().all(|&x| (10.0..=30.0).contains(&x)));
        assert!(
            (mean - 20.0).abs() < 5.0 * 5.77 / (n as f64).sqrt(),
            "{mean}"
        );
        assert!((sd - 5.77).abs() < 0.05, "{sd}");
        // normal:50,10 is cut at 0 five sigma below the mean: practically untouched.
        let (mean, sd, _) = moments("normal:50,10", n);
        assert!(
            (mean - 50.0).abs() < 5.0 * 10.0 / (n as f64).sqrt(),
            "{mean}"
        );
        // The sample sd's own sd is σ / √(2n) = 0.022.
        assert!((sd - 10.0).abs() < 5.0 * 0.022, "{sd}");
        // normal:5,10 is cut at 0: no negative delay, and about Φ(−0.5) = 31 % at 0.
        let (_, _, d) = moments("normal:5,10", n);
        let zero = d.iter().filter(|&&x| x == 0.0).count() as f64 / n as f64;
        assert!(d.iter().all(|&x| x >= 0.0));
        assert!(
            (zero - 0.3085).abs() < 5.0 * (0.3085 * 0.6915 / n as f64).sqrt(),
            "{zero}"
        );
    }

    #[test]
    fn a_lognormal_delay_has_its_median_and_the_log_its_sigma() {
        let n = 100_000;
        let (mean, _, d) = moments("lognormal:20,0.5", n);
        // ln d is normal(ln 20, 0.5): its mean's sd is 0.0016, its sd's 0.0011.
        let logs: Vec<f64> = d.iter().map(|x| x.ln()).collect();
        let m = logs.iter().sum::<f64>() / n as f64;
        let s = (logs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt();
        // Delays are whole ns: the log of a 20 ms delay is exact to 1e-7.
        assert!(
            (m - 20f64.ln()).abs() < 5.0 * 0.5 / (n as f64).sqrt(),
            "{m}"
        );
        assert!((s - 0.5).abs() < 5.0 * 0.5 / (2.0 * n as f64).sqrt(), "{s}");
        // The long right tail: the mean is the median times e^(σ²/2) = 22.66.
        assert!((mean - 22.66).abs() < 0.2, "{mean}");
        let (_, _, d) = moments("lognormal:20,5", 1000);
        assert!(d.iter().all(|&x| x <= 60_000.0), "the tail is cut at 60 s");
    }

    #[test]
    fn the_queue_releases_in_time_order_and_only_when_due() {
        let mut q = DelayQueue::default();
        q.push(30, "c");
        q.push(10, "a");
        q.push(10, "b");
        assert_eq!(q.next_release(), Some(10));
        assert_eq!(q.pop_due(9), None);
        assert_eq!(q.pop_due(10), Some((10, "a")));
        assert_eq!(q.pop_due(10), Some((10, "b")), "ties keep their order");
        assert_eq!(q.pop_due(29), None);
        assert_eq!(q.len(), 1);
        assert_eq!(q.pop_due(100), Some((30, "c")));
        assert_eq!(q.next_release(), None);
    }

    #[test]
    fn a_compact_frame_restores_every_valid_entry() {
        let mut f = Frame::empty(4, 17);
        f.sent_at_ns = 99;
        f.compass = 1.25;
        f.neighbour_count = 2;
        f.neighbours[0] = Neighbour {
            id: 1,
            bearing_sector: 3,
            orientation_sector: 5,
            _pad: [0; 2],
            range: 0.5,
        };
        f.neighbours[1] = Neighbour {
            id: 7,
            bearing_sector: 15,
            orientation_sector: 0,
            _pad: [0; 2],
            range: 0.9,
        };
        f.broadcast_count = 1;
        f.broadcasts[0] = Broadcast::empty(7);
        (f.broadcasts[0].root, f.broadcasts[0].hops) = (6, 2);
        f.broadcasts[0].heading = 0.75;
        f.broadcasts[0].push(HeardNeighbour {
            id: 4,
            follow: 1,
            _pad: [0; 3],
            range: 0.9,
        });
        let c = CompactFrame::of(&f);
        let mut g = Frame::empty(0, 0);
        g.neighbours[5].range = 3.0; // stale content past the counts stays unread
        c.write_into(&mut g);
        assert_eq!(g.neighbours(), f.neighbours());
        assert_eq!(g.broadcasts(), f.broadcasts());
        assert_eq!(
            (g.tick, g.sent_at_ns, g.robot, g.compass),
            (17, 99, 4, 1.25)
        );
        assert_eq!(g.validate(4, 8), Ok(()));
    }
}
