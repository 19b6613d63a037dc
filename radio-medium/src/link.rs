//! Radio links as models: whether one message on one link is lost ([`RadioLoss`]), and
//! how long a delay model holds it ([`delay_draw`]).
//!
//! Every draw is a hash of the run seed and who and when (never of arrival order), so a
//! lossy lockstep run is the same over every transport:
//!
//! - the loss draw of a message is the caller's (lockstep: `(seed, tick sent, sender,
//!   receiver)`; async: the channel's `(seed, kind, tick, robot, k)`);
//! - a Gilbert–Elliott link's state at tick `t` is a pure function of the seed, the link
//!   and `t`. Its step at tick `s` draws `u_s` and goes Bad iff `u_s < P(Bad | before)`
//!   (`p_gb` from Good, `1 − p_bg` from Bad); a `u_s` below both thresholds or above
//!   both fixes the state whatever it was. So the state at `t` is found by looking back
//!   to the last such tick and stepping forward from it: the chain a simulator would
//!   step every tick from the infinite past, without keeping any state (about
//!   `2 / (1 − |1 − p_gb − p_bg|)` hashes a message; the scenario bounds it).

use shared::rng::{mix, unit_of};
use shared::scenario::{DelayShape, RadioLoss};

/// How far back a chain's state is looked for: with each tick fixing it with
/// probability at least `shared::scenario::GE_MIN_STEP`, missing it this far back has odds below 1e-28.
const LOOKBACK: u64 = 1 << 16;

/// A link's loss model over a run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinkLoss {
    loss: RadioLoss,
}

impl LinkLoss {
    /// The model `loss`.
    pub fn new(loss: RadioLoss) -> Self {
        Self { loss }
    }

    /// Whether nothing is ever lost (no draw need be made).
    pub fn is_none(&self) -> bool {
        self.loss.is_none()
    }

    /// Whether a message is lost: `draw` is its own uniform in `[0, 1)`, `link` the
    /// link's derived seed, `tick` when it is sent and `frac` its true distance over the
    /// connectivity radius.
    pub fn lost(&self, draw: f64, link: u64, tick: u64, frac: f64) -> bool {
        draw < self.probability(link, tick, frac)
    }

    /// The probability a message on `link` at `tick` at distance `frac` × r is lost.
    pub fn probability(&self, link: u64, tick: u64, frac: f64) -> f64 {
        match self.loss {
            RadioLoss::Bernoulli { p } => p,
            RadioLoss::GilbertElliott {
                p_gb,
                p_bg,
                loss_g,
                loss_b,
            } => {
                if bad_at(link, tick, p_gb, p_bg) {
                    loss_b
                } else {
                    loss_g
                }
            }
            RadioLoss::Distance { p0, p1 } => p0 + (p1 - p0) * frac.clamp(0.0, 1.0),
        }
    }
}

/// A delay of model `shape` in the unit of `fixed` (its fixed part, mean or median) and
/// `spread` (the uniform part's width or the normal's sigma, in that unit; the log-normal's
/// sigma of the log, no unit), from a uniform `u` in `[0, 1)` and, for the normal ones, a
/// second uniform `u2()`. A normal draw below 0 is 0.
pub fn delay_draw(
    shape: DelayShape,
    fixed: f64,
    spread: f64,
    u: f64,
    u2: impl FnOnce() -> f64,
) -> f64 {
    match shape {
        DelayShape::Uniform => fixed + spread * u,
        DelayShape::Normal => (fixed + spread * normal(u, u2())).max(0.0),
        DelayShape::LogNormal => fixed * (spread * normal(u, u2())).exp(),
    }
}

/// A standard normal from two uniforms in `[0, 1)` (Box–Muller).
fn normal(u1: f64, u2: f64) -> f64 {
    (-2.0 * (1.0 - u1).ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// The chain's step draw at tick `t`.
fn step_draw(link: u64, t: u64) -> f64 {
    unit_of(mix(mix(link ^ t) ^ 1))
}

/// Whether the Gilbert–Elliott chain of `link` is Bad at tick `t` (module doc).
pub fn bad_at(link: u64, t: u64, p_gb: f64, p_bg: f64) -> bool {
    let (lo, hi) = (p_gb.min(1.0 - p_bg), p_gb.max(1.0 - p_bg));
    let mut s = t;
    let mut bad = loop {
        let u = step_draw(link, s);
        if u < lo {
            break true;
        }
        if u >= hi {
            break false;
        }
        if s == 0 || t - s >= LOOKBACK {
            // The chain's start: its stationary share of Bad.
            break unit_of(mix(mix(link ^ s) ^ 2)) < p_gb / (p_gb + p_bg);
        }
        s -= 1;
    };
    for k in s + 1..=t {
        bad = step_draw(link, k) < if bad { 1.0 - p_bg } else { p_gb };
    }
    bad
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::rng::{derive, unit, Domain};

    const N: u64 = 100_000;

    fn model(text: &str) -> LinkLoss {
        LinkLoss::new(text.parse().unwrap())
    }

    /// The loss rate over `N` ticks of one link, each tick's message drawn afresh.
    fn rate(l: &LinkLoss, frac: f64) -> f64 {
        let link = derive(5, Domain::Link, &[1, 2]);
        let lost = (0..N)
            .filter(|&t| l.lost(unit(5, Domain::Link, &[t, 1, 2]), link, t, frac))
            .count();
        lost as f64 / N as f64
    }

    /// 5 binomial standard deviations of a rate `p` over `n` draws.
    fn five_sd(p: f64, n: f64) -> f64 {
        5.0 * (p * (1.0 - p) / n).sqrt()
    }

    #[test]
    fn bernoulli_loss_hits_its_probability() {
        let r = rate(&model("0.3"), 0.5);
        // 5 sd at 100k draws is 0.0072.
        assert!((r - 0.3).abs() < five_sd(0.3, N as f64), "{r}");
        assert_eq!(rate(&model("0"), 0.5), 0.0);
    }

    #[test]
    fn a_gilbert_elliott_chain_is_bad_for_its_share_in_bursts_of_its_length() {
        let (p_gb, p_bg) = (0.05, 0.2);
        let link = derive(11, Domain::Link, &[3, 4]);
        let states: Vec<bool> = (0..N).map(|t| bad_at(link, t, p_gb, p_bg)).collect();
        let share = states.iter().filter(|&&b| b).count() as f64 / N as f64;
        // Bad a fifth of the time. Bursts make the draws correlated: the variance of
        // the share is the binomial one times (1 + λ) / (1 − λ) with λ = 1 − p_gb −
        // p_bg = 0.75, i.e. 7×; 5 such sd is 0.0089.
        let want = p_gb / (p_gb + p_bg);
        let sd = (want * (1.0 - want) / N as f64 * 7.0).sqrt();
        assert!((share - want).abs() < 5.0 * sd, "{share}");
        // Bad spells last 1 / p_bg = 5 ticks on average (geometric: sd 4.5 per spell,
        // ~4000 spells give a mean's sd of 0.07).
        let mut spells = Vec::new();
        let mut run = 0u32;
        for &b in &states {
            if b {
                run += 1;
            } else if run > 0 {
                spells.push(run);
                run = 0;
            }
        }
        let mean = spells.iter().map(|&r| f64::from(r)).sum::<f64>() / spells.len() as f64;
        let sd = ((1.0 - p_bg) / (p_bg * p_bg) / spells.len() as f64).sqrt();
        assert!(
            (mean - 1.0 / p_bg).abs() < 5.0 * sd,
            "{mean} over {}",
            spells.len()
        );
        // The same tick asked twice, or in another order, is the same state.
        assert_eq!(bad_at(link, 777, p_gb, p_bg), states[777]);
    }

    #[test]
    fn a_gilbert_elliott_link_loses_at_its_long_run_rate() {
        let l: RadioLoss = "ge:0.05,0.2,0.02,0.9".parse().unwrap();
        let want = l.mean().unwrap(); // 0.8 × 0.02 + 0.2 × 0.9 = 0.196
        let r = rate(&LinkLoss::new(l), 0.0);
        // Correlated draws: the state's variance part (0.88² × 7 × 0.16 / N) dominates;
        // its sd is 0.0029 and the draw's own 0.0013, so 5 × their sum is 0.021.
        assert!((r - want).abs() < 0.021, "{r} against {want}");
    }

    #[test]
    fn distance_loss_cuts_long_links_more() {
        let l = model("distance:0.0,0.8");
        let near = rate(&l, 0.1);
        let far = rate(&l, 0.9);
        assert!((near - 0.08).abs() < five_sd(0.08, N as f64), "{near}");
        assert!((far - 0.72).abs() < five_sd(0.72, N as f64), "{far}");
        // Past r it is the loss at r.
        assert!((l.probability(0, 0, 3.0) - 0.8).abs() < 1e-12);
    }

    #[test]
    fn a_chain_no_draw_can_fix_still_ends_its_look_back() {
        // Refused by validation (P_GB = P_BG = 0 never leaves its state): bounded anyway.
        // With P_GB = 0 a Good chain stays Good: from the start drawn LOOKBACK back on.
        let first = bad_at(9, 1 << 20, 0.0, 0.0);
        assert_eq!(first, bad_at(9, 1 << 20, 0.0, 0.0));
    }

    #[test]
    fn links_are_independent_of_each_other() {
        let (a, b) = (
            derive(1, Domain::Link, &[0, 1]),
            derive(1, Domain::Link, &[1, 0]),
        );
        let same = (0..10_000)
            .filter(|&t| bad_at(a, t, 0.1, 0.1) == bad_at(b, t, 0.1, 0.1))
            .count();
        // Independent chains each Bad half the time agree half the time.
        assert!((4_500..5_500).contains(&same), "{same}");
    }
}
