//! What a receiver measures: range noise and BOM quantisation.

use shared::geometry::bom_sector;
use shared::rng::{derive, mix, unit, unit_of, Domain};
use shared::scenario::Noise;

/// The range robot `receiver` measures to `sender` at `tick`, truly `d` away.
///
/// `thesis:P` is the thesis's model (§6.5): `d · (1 ± P/100)`, the sign drawn fresh for
/// every reading. `uniform:P`: `d · (1 + e)`, `e` uniform in `[−P, +P] %`. The `-pair`
/// forms draw once per unordered pair and tick, so both robots read the same range.
/// `gaussian:σ` adds a normal error (Box–Muller), cut at 6σ and at 0.
pub fn measured_range(
    noise: Noise,
    seed: u64,
    tick: u64,
    receiver: u32,
    sender: u32,
    d: f64,
) -> f64 {
    let ids = [tick, u64::from(receiver), u64::from(sender)];
    let (low, high) = (receiver.min(sender), receiver.max(sender));
    // The pair's own stream, apart from every ordered reading's (a fourth id).
    let pair = [tick, u64::from(low), u64::from(high), 2];
    let sign = |ids: &[u64]| {
        if unit(seed, Domain::RangeNoise, ids) < 0.5 {
            -1.0
        } else {
            1.0
        }
    };
    let spread = |ids: &[u64]| 2.0 * unit(seed, Domain::RangeNoise, ids) - 1.0;
    match noise {
        Noise::None => d,
        Noise::Thesis { percent } => d * (1.0 + sign(&ids) * percent / 100.0),
        Noise::ThesisPair { percent } => d * (1.0 + sign(&pair) * percent / 100.0),
        Noise::Uniform { percent } => d * (1.0 + spread(&ids) * percent / 100.0),
        Noise::UniformPair { percent } => d * (1.0 + spread(&pair) * percent / 100.0),
        Noise::Gaussian { sigma } => {
            let u1 = unit(seed, Domain::RangeNoise, &ids).max(f64::MIN_POSITIVE);
            let u2 = unit(
                seed,
                Domain::RangeNoise,
                &[tick, u64::from(receiver), u64::from(sender), 1],
            );
            let z = ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()).clamp(-6.0, 6.0);
            (d + sigma * z).max(0.0)
        }
    }
}

/// [`measured_range`] of one receiver at one tick, for many senders: the hash of
/// (seed, tick, receiver) is derived once, leaving one SplitMix64 step per reading of the
/// per-reading models. Every reading is bit for bit [`measured_range`]'s (tested).
#[derive(Clone, Copy, Debug)]
pub struct Ranges {
    noise: Noise,
    seed: u64,
    tick: u64,
    receiver: u32,
    /// `derive(seed, RangeNoise, [tick, receiver])`.
    prefix: u64,
    /// `thesis:P`'s two factors, `1 + (−P)/100` and `1 + P/100`: `sign · P / 100` is
    /// `±(P / 100)` exactly (the sign is ±1 and division rounds symmetrically), so each
    /// reading multiplies by one of them, bit for bit the formula, without a division.
    thesis: [f64; 2],
}

impl Ranges {
    /// The readings of `receiver` at `tick`.
    pub fn new(noise: Noise, seed: u64, tick: u64, receiver: u32) -> Self {
        Self {
            noise,
            seed,
            tick,
            receiver,
            prefix: derive(seed, Domain::RangeNoise, &[tick, u64::from(receiver)]),
            thesis: match noise {
                Noise::Thesis { percent } => [1.0 - percent / 100.0, 1.0 + percent / 100.0],
                _ => [1.0; 2],
            },
        }
    }

    /// What `receiver` measures to `sender`, truly `d` away: `measured_range`.
    #[inline]
    pub fn range(&self, sender: u32, d: f64) -> f64 {
        // The per-reading draw: `unit(seed, RangeNoise, [tick, receiver, sender])`.
        let draw = || unit_of(mix(self.prefix ^ u64::from(sender)));
        match self.noise {
            Noise::None => d,
            Noise::Thesis { .. } => d * self.thesis[usize::from(draw() >= 0.5)],
            Noise::Uniform { percent } => d * (1.0 + (2.0 * draw() - 1.0) * percent / 100.0),
            _ => measured_range(self.noise, self.seed, self.tick, self.receiver, sender, d),
        }
    }
}

/// BOM readings of a neighbour at `(dx, dy)` from the receiver with heading `own`, the
/// neighbour heading `other`: (bearing sector, relative-orientation sector). The
/// definition: sensing uses [`crate::bom::BomRing`], which gives the same without an
/// `atan2` per neighbour.
pub fn bom_readings(dx: f64, dy: f64, own: f64, other: f64) -> (u8, u8) {
    (bom_sector(dy.atan2(dx) - own), bom_sector(other - own))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, PI};

    #[test]
    fn no_noise_is_exact() {
        assert_eq!(measured_range(Noise::None, 1, 2, 3, 4, 0.7), 0.7);
    }

    #[test]
    fn thesis_noise_is_exactly_plus_or_minus_p_percent_with_both_signs_seen() {
        let n = Noise::Thesis { percent: 25.0 };
        let (mut up, mut down) = (0, 0);
        for t in 0..1000 {
            let m = measured_range(n, 9, t, 1, 2, 0.8);
            if m == 0.8 * 1.25 {
                up += 1;
            } else if m == 0.8 * 0.75 {
                down += 1;
            } else {
                panic!("reading {m} is neither +25 % nor -25 %");
            }
        }
        assert!(
            up > 400 && down > 400,
            "signs should be balanced: {up} up, {down} down"
        );
        assert_eq!(
            measured_range(n, 9, 5, 1, 2, 0.8),
            measured_range(n, 9, 5, 1, 2, 0.8),
            "seeded"
        );
    }

    #[test]
    fn uniform_noise_spreads_over_the_whole_band_and_never_past_it() {
        let n = Noise::Uniform { percent: 25.0 };
        let ms: Vec<f64> = (0..4000)
            .map(|t| measured_range(n, 9, t, 1, 2, 0.8))
            .collect();
        assert!(
            ms.iter().all(|m| (0.6..=1.0).contains(m)),
            "inside 0.8 ± 25 %"
        );
        let mean = ms.iter().sum::<f64>() / ms.len() as f64;
        assert!((mean - 0.8).abs() < 0.005, "unbiased: {mean}");
        // Each fifth of the band gets about a fifth of the readings: not two spikes.
        for k in 0..5 {
            let lo = 0.6 + 0.08 * f64::from(k);
            let share = ms.iter().filter(|m| (lo..lo + 0.08).contains(*m)).count();
            assert!((650..950).contains(&share), "fifth {k}: {share} of 4000");
        }
    }

    #[test]
    fn pair_noise_gives_both_robots_of_a_pair_the_same_reading_and_other_pairs_their_own() {
        for n in [
            Noise::ThesisPair { percent: 25.0 },
            Noise::UniformPair { percent: 25.0 },
        ] {
            let mut differ = 0;
            for t in 0..200 {
                let ab = measured_range(n, 4, t, 3, 8, 0.9);
                assert_eq!(ab, measured_range(n, 4, t, 8, 3, 0.9), "{n} tick {t}");
                differ += usize::from(ab != measured_range(n, 4, t, 3, 9, 0.9));
            }
            assert!(
                differ > 50,
                "{n}: another pair draws its own error ({differ})"
            );
        }
        // The ordered models draw each robot's reading on its own.
        let t = Noise::Thesis { percent: 25.0 };
        let same = (0..200)
            .filter(|&k| measured_range(t, 4, k, 3, 8, 0.9) == measured_range(t, 4, k, 8, 3, 0.9))
            .count();
        assert!(
            (60..140).contains(&same),
            "thesis: about half agree ({same})"
        );
    }

    #[test]
    fn the_thesis_and_gaussian_models_draw_what_they_always_drew() {
        // Pinned values: committed results must redraw the same.
        let t = measured_range(Noise::Thesis { percent: 25.0 }, 7, 11, 2, 5, 0.8);
        let g = measured_range(Noise::Gaussian { sigma: 0.1 }, 7, 11, 2, 5, 0.8);
        let up = unit(7, Domain::RangeNoise, &[11, 2, 5]) >= 0.5;
        assert_eq!(t, if up { 0.8 * 1.25 } else { 0.8 * 0.75 });
        let u1 = unit(7, Domain::RangeNoise, &[11, 2, 5]);
        let u2 = unit(7, Domain::RangeNoise, &[11, 2, 5, 1]);
        let z = (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos();
        assert_eq!(g, 0.8 + 0.1 * z);
    }

    #[test]
    fn ranges_read_what_measured_range_reads_bit_for_bit() {
        for noise in [
            Noise::None,
            Noise::Thesis { percent: 10.0 },
            Noise::Thesis { percent: 33.3 },
            Noise::Thesis { percent: 0.7 },
            Noise::Thesis { percent: 99.9 },
            Noise::Uniform { percent: 25.0 },
            Noise::ThesisPair { percent: 25.0 },
            Noise::UniformPair { percent: 5.0 },
            Noise::Gaussian { sigma: 0.1 },
        ] {
            for (seed, tick, receiver) in [(7, 0, 0), (1, 11, 5), (u64::MAX, 1 << 40, u32::MAX)] {
                let r = Ranges::new(noise, seed, tick, receiver);
                for sender in [0, 1, 2, 99, 12_345, u32::MAX - 1] {
                    for d in [0.0, 0.3, 0.999_999, 1.0, 1.7] {
                        assert_eq!(
                            r.range(sender, d).to_bits(),
                            measured_range(noise, seed, tick, receiver, sender, d).to_bits(),
                            "{noise} seed {seed} tick {tick} {receiver} -> {sender} d {d}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn gaussian_noise_has_the_asked_spread() {
        let sigma = 0.05;
        let xs: Vec<f64> = (0..20_000)
            .map(|t| measured_range(Noise::Gaussian { sigma }, 3, t, 0, 1, 1.0) - 1.0)
            .collect();
        let mean = xs.iter().sum::<f64>() / xs.len() as f64;
        let sd = (xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / xs.len() as f64).sqrt();
        assert!(mean.abs() < 0.002, "mean error {mean}");
        assert!((sd - sigma).abs() < 0.002, "sd {sd}");
    }

    #[test]
    fn bom_bearing_is_relative_to_the_receivers_heading() {
        // Neighbour due North of a receiver facing North: straight ahead.
        assert_eq!(bom_readings(0.0, 1.0, FRAC_PI_2, FRAC_PI_2), (0, 0));
        // Neighbour due East of a receiver facing North: 90° clockwise = sector 12.
        assert_eq!(bom_readings(1.0, 0.0, FRAC_PI_2, PI), (12, 4));
        // Sector edges at ±11.25°: just inside stays 0, on the edge goes counter-clockwise.
        let edge = 11.25f64.to_radians();
        assert_eq!(bom_readings(edge.cos(), (edge - 1e-9).sin(), 0.0, 0.0).0, 0);
        assert_eq!(
            bom_readings((-edge).cos(), (-edge - 1e-9).sin(), 0.0, 0.0).0,
            15
        );
    }
}
