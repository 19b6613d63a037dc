//! Lockstep radio delays (`--radio-delay` without `--timing async`): a broadcast held for
//! whole ticks on its link.
//!
//! Without a delay, the broadcast sender `s` sent with its action of tick `t − 1` is
//! offered at tick `t` to each robot `j` that senses `s` then, and heard in `j`'s frame of
//! `t` unless the link loses it. With a delay model, a kept broadcast is held `k` more
//! ticks and heard in `j`'s frame of `t + k`: `k` is the model's draw, ms, over the
//! tick's run time `1 / physics_hz` (the step of the physics a lockstep tick is, 20 ms by
//! default), rounded up — a delay of a whole number of ticks (within 1e-9) is that
//! number. The draw is a hash of (seed, `t`, `s`, `j`), so every engine holds the same.
//!
//! Where the link is decided: at the tick it is offered. Its loss, the radio faults and
//! whether `j` senses `s` are those of tick `t`; what happens after is only the
//! receiver's: a held broadcast is heard at `t + k` even if `s` died since or the two
//! moved apart (it was sent while in range), and lost if `j` is dead then or its frame
//! has no slot left (a frame holds at most `MAX_NEIGHBOURS` broadcasts: the undelayed
//! ones first, then the held ones in the order they were offered). One sent past the
//! run's last tick is never heard.

use crate::link::delay_draw;
use shared::rng::{derive, mix, unit_of, Domain};
use shared::scenario::{Delay, DelayShape};
use shared::wire::Broadcast;
use std::collections::BTreeMap;
use std::sync::Arc;

/// The longest delay a draw gives, ms (as in async).
const MAX_DELAY_MS: f64 = 60_000.0;

/// A lockstep run's delay model and the run time of its tick.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TickDelay {
    /// The model, ms.
    pub delay: Delay,
    /// Ticks per run-clock second (`physics_hz`).
    pub ticks_per_second: f64,
}

impl TickDelay {
    /// The model of `delay` at `ticks_per_second`, or `None` when every draw is 0.
    pub fn new(delay: Delay, ticks_per_second: f64) -> Option<Self> {
        let zero = delay.fixed_ms == 0.0
            && (delay.random_ms == 0.0 || delay.shape == DelayShape::LogNormal);
        (!zero).then_some(Self {
            delay,
            ticks_per_second,
        })
    }

    /// The whole ticks the broadcast `from` sent, offered to `id` at `tick`, is held.
    pub fn ticks(&self, seed: u64, tick: u64, from: u32, id: u32) -> u64 {
        self.ticks_of(self.ms(seed, tick, from, id))
    }

    /// The model's draw for that broadcast, ms.
    pub fn ms(&self, seed: u64, tick: u64, from: u32, id: u32) -> f64 {
        let link = derive(seed, Domain::Link, &[u64::from(from), u64::from(id)]);
        // Streams 4 and 5 of the link's tick (the loss draws 1-3).
        let draw = |stream: u64| unit_of(mix(mix(link ^ tick) ^ stream));
        let d = self.delay;
        delay_draw(d.shape, d.fixed_ms, d.random_ms, draw(4), || draw(5)).min(MAX_DELAY_MS)
    }

    /// A delay of `ms` in whole ticks, rounded up.
    pub fn ticks_of(&self, ms: f64) -> u64 {
        (ms * self.ticks_per_second / 1000.0 - 1e-9).ceil().max(0.0) as u64
    }
}

/// A broadcast held on a link.
#[derive(Clone, Debug)]
pub struct Held {
    /// Who hears it.
    pub receiver: u32,
    /// Who sent it.
    pub sender: u32,
    /// The tick it was offered at (sent with the action of the tick before).
    pub offered: u64,
    /// The true distance of the two then.
    pub distance: f64,
    /// What was sent (one copy for all its receivers).
    pub broadcast: Arc<Broadcast>,
}

/// Why a held broadcast was not heard.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Dropped {
    /// Its receiver was dead at delivery.
    Dead,
    /// Its receiver's frame had no slot left.
    Overflow,
    /// Its receiver was under a sensor-freeze at delivery (its frame repeats an old one).
    Frozen,
}

/// The broadcasts held, and those arriving at the tick.
#[derive(Debug, Default)]
pub struct Delays {
    /// Held broadcasts by the tick they arrive at.
    pending: BTreeMap<u64, Vec<Held>>,
    /// Per receiver, what arrives at the current tick, in frame order.
    pub(crate) arrived: Vec<Vec<Held>>,
    /// `arrived` of the tick before, for a recalled frame.
    pub(crate) arrived_before: Vec<Vec<Held>>,
    /// What was due at the current tick and not heard.
    pub(crate) dropped: Vec<(Held, Dropped)>,
    /// Per receiver, its held broadcasts of the current tick its frame had no slot for.
    pub(crate) overflowed: Vec<u32>,
}

impl Delays {
    /// Empty, for `robots` receivers.
    pub fn new(robots: usize) -> Self {
        Self {
            pending: BTreeMap::new(),
            arrived: vec![Vec::new(); robots],
            arrived_before: vec![Vec::new(); robots],
            dropped: Vec::new(),
            overflowed: vec![0; robots],
        }
    }

    /// Starts tick `tick`: the arrivals of the tick before become `arrived_before`, and
    /// what is due now is taken out of the queue.
    pub(crate) fn start(&mut self, tick: u64) -> Vec<Held> {
        std::mem::swap(&mut self.arrived, &mut self.arrived_before);
        self.arrived.iter_mut().for_each(Vec::clear);
        self.overflowed.iter_mut().for_each(|o| *o = 0);
        self.dropped.clear();
        self.pending.remove(&tick).unwrap_or_default()
    }

    /// Holds `h` until tick `due`.
    pub(crate) fn hold(&mut self, due: u64, h: Held) {
        self.pending.entry(due).or_default().push(h);
    }

    /// The broadcasts held now, all ticks.
    pub fn held(&self) -> usize {
        self.pending.values().map(Vec::len).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model(text: &str, hz: f64) -> TickDelay {
        TickDelay::new(text.parse().unwrap(), hz).unwrap()
    }

    #[test]
    fn a_fixed_delay_is_its_ticks_rounded_up() {
        // 50 Hz: a tick is 20 ms.
        assert_eq!(model("20", 50.0).ticks(1, 5, 0, 1), 1);
        assert_eq!(model("21", 50.0).ticks(1, 5, 0, 1), 2);
        assert_eq!(model("0.5", 50.0).ticks(1, 5, 0, 1), 1);
        // 100 ms at 30 Hz is 3 ticks though 100 / (1000 / 30) is not exactly 3.
        assert_eq!(model("100", 30.0).ticks(1, 5, 0, 1), 3);
        assert!(TickDelay::new("0".parse().unwrap(), 50.0).is_none());
        assert!(TickDelay::new("lognormal:0,1".parse().unwrap(), 50.0).is_none());
    }

    #[test]
    fn a_draw_is_the_links_and_ticks_alone() {
        let m = model("uniform:0,100", 50.0);
        assert_eq!(m.ms(3, 10, 1, 2), m.ms(3, 10, 1, 2));
        let differ = (0..100)
            .filter(|&t| m.ms(3, t, 1, 2) != m.ms(3, t, 2, 1))
            .count();
        assert_eq!(differ, 100);
    }

    /// The draws of `text` over many links: (mean, share at most `at`).
    fn draws(text: &str, at: f64) -> (f64, f64, f64) {
        let m = model(text, 50.0);
        let d: Vec<f64> = (0..N).map(|t| m.ms(1, t, 3, 4)).collect();
        let mean = d.iter().sum::<f64>() / N as f64;
        let below = d.iter().filter(|&&x| x <= at).count() as f64 / N as f64;
        (mean, below, N as f64)
    }

    const N: u64 = 40_000;

    #[test]
    fn normal_and_log_normal_draws_have_their_mean_and_median() {
        // normal:50,10: mean 50 (the cut at 0 is 5 sigma away), standard error 10 / √n.
        let (mean, _, n) = draws("normal:50,10", 0.0);
        assert!((mean - 50.0).abs() < 4.0 * 10.0 / n.sqrt(), "{mean}");
        // lognormal:20,0.5: half the draws at most the median 20 (binomial sd √(¼ / n)).
        let (_, below, n) = draws("lognormal:20,0.5", 20.0);
        assert!((below - 0.5).abs() < 4.0 * (0.25 / n).sqrt(), "{below}");
    }
}
