//! What a receiver measures: range noise and BOM quantisation.

use shared::geometry::bom_sector;
use shared::rng::{unit, Domain};
use shared::scenario::Noise;

/// The range robot `receiver` measures to `sender` at `tick`, truly `d` away.
///
/// `thesis:P` is the thesis's model (§6.5): `d · (1 ± P/100)`, the sign drawn fresh for
/// every reading. `gaussian:σ` adds a normal error (Box–Muller), cut at 6σ and at 0.
pub fn measured_range(
    noise: Noise,
    seed: u64,
    tick: u64,
    receiver: u32,
    sender: u32,
    d: f64,
) -> f64 {
    let ids = [tick, u64::from(receiver), u64::from(sender)];
    match noise {
        Noise::None => d,
        Noise::Thesis { percent } => {
            let sign = if unit(seed, Domain::RangeNoise, &ids) < 0.5 {
                -1.0
            } else {
                1.0
            };
            d * (1.0 + sign * percent / 100.0)
        }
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
