//! Deterministic seed derivation (SplitMix64 mixing).
//!
//! Each robot's generator comes from (seed, robot); the medium's noise from
//! (seed, tick, receiver, sender), so no result depends on the order messages arrive in.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// One SplitMix64 finalisation step: a bijective, well-mixed hash of a `u64`.
#[inline]
pub fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Domains keep streams of the same (seed, ids) apart.
#[derive(Clone, Copy, Debug)]
#[repr(u64)]
pub enum Domain {
    /// A robot controller's own randomness.
    Robot = 1,
    /// Range noise of one reading.
    RangeNoise = 2,
    /// Initial placement of the fleet.
    Placement = 3,
    /// Radio loss and delay draws.
    Channel = 4,
    /// Fault injection draws.
    Faults = 5,
    /// Lockstep radio-link draws (loss per tick, sender and receiver).
    Link = 6,
}

/// Derives a sub-seed from the run seed, a domain and any number of ids.
pub fn derive(seed: u64, domain: Domain, ids: &[u64]) -> u64 {
    let mut h = mix(seed ^ mix(domain as u64));
    for &id in ids {
        h = mix(h ^ id);
    }
    h
}

/// A fast seeded generator for a derived seed.
pub fn rng_for(seed: u64, domain: Domain, ids: &[u64]) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(derive(seed, domain, ids))
}

/// A uniform draw in `[0, 1)` from a derived seed, without building a generator.
#[inline]
pub fn unit(seed: u64, domain: Domain, ids: &[u64]) -> f64 {
    unit_of(derive(seed, domain, ids))
}

/// [`unit`] of an already derived seed: `derive(seed, d, &[a, b, c])` is
/// `mix(derive(seed, d, &[a, b]) ^ c)`, so a caller drawing for many `c` derives the
/// prefix once.
#[inline]
pub fn unit_of(derived: u64) -> f64 {
    (derived >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn derived_seeds_differ_by_every_input() {
        let base = derive(7, Domain::Robot, &[1]);
        assert_ne!(base, derive(8, Domain::Robot, &[1]));
        assert_ne!(base, derive(7, Domain::RangeNoise, &[1]));
        assert_ne!(base, derive(7, Domain::Robot, &[2]));
        assert_eq!(base, derive(7, Domain::Robot, &[1]));
        let u = unit(1, Domain::Channel, &[3, 4]);
        assert!((0.0..1.0).contains(&u));
        let prefix = derive(1, Domain::Channel, &[3]);
        assert_eq!(unit_of(mix(prefix ^ 4)).to_bits(), u.to_bits());
    }
}
