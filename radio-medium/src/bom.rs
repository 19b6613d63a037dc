//! BOM readings without an `atan2` per neighbour: the same sectors as
//! [`crate::sensor::bom_readings`] (the definition), bit for bit.
//!
//! The neighbour's offset is turned into the receiver's body frame once per neighbour
//! (the receiver's `cos`/`sin` once per frame) and its sector is checked against the two
//! sector edges with cross products. Only a reading within [`MARGIN`] radians of an
//! edge — where the exact formula's own rounding (under 1e-14 rad) could tip it — or one
//! with non-finite, huge or tiny numbers takes the exact formula.

use shared::geometry::{bom_sector, BOM_SECTORS, BOM_SECTOR_WIDTH};
use std::f64::consts::TAU;

/// How close to a sector edge (radians, as a sine of the angle to it) a reading is taken
/// exactly: far above the exact formula's rounding and this one's.
const MARGIN: f64 = 1e-9;

/// Offsets shorter or longer than these take the exact formula (products would lose
/// precision to underflow or overflow).
const SMALLEST: f64 = 1e-150;
const LARGEST: f64 = 1e150;

/// `EDGES[k]` is the unit vector of sector `k`'s clockwise edge, at `(k − ½)·22.5°`
/// (`cos`/`sin` are not `const`; the test `edges_are_the_sector_edges` checks them).
const EDGES: [(f64, f64); BOM_SECTORS as usize] = [
    (0.9807852804032304, -0.19509032201612825),
    (0.9807852804032304, 0.19509032201612825),
    (0.8314696123025452, 0.5555702330196022),
    (0.5555702330196023, 0.8314696123025452),
    (0.19509032201612833, 0.9807852804032304),
    (-0.1950903220161282, 0.9807852804032304),
    (-0.555570233019602, 0.8314696123025455),
    (-0.8314696123025453, 0.5555702330196022),
    (-0.9807852804032304, 0.1950903220161286),
    (-0.9807852804032304, -0.19509032201612836),
    (-0.8314696123025455, -0.555570233019602),
    (-0.5555702330196022, -0.8314696123025452),
    (-0.19509032201612866, -0.9807852804032303),
    (0.1950903220161283, -0.9807852804032304),
    (0.5555702330196018, -0.8314696123025455),
    (0.8314696123025452, -0.5555702330196022),
];

/// A receiver's BOM ring: its heading and the rotation into its body frame.
#[derive(Clone, Copy, Debug)]
pub struct BomRing {
    own: f64,
    cos: f64,
    sin: f64,
    /// Whether `own` is a wrapped heading, `[0, 2π)`: the exact formula's subtraction
    /// loses precision for a larger one, so only such a ring reads without it.
    wrapped: bool,
}

impl BomRing {
    /// The ring of a receiver with heading `own`.
    pub fn new(own: f64) -> Self {
        Self {
            own,
            cos: own.cos(),
            sin: own.sin(),
            wrapped: (0.0..TAU).contains(&own),
        }
    }

    /// (bearing sector, relative-orientation sector) of a neighbour at `(dx, dy)` from
    /// the receiver, heading `other`.
    pub fn readings(&self, dx: f64, dy: f64, other: f64) -> (u8, u8) {
        (self.bearing(dx, dy), orientation(other - self.own))
    }

    fn bearing(&self, dx: f64, dy: f64) -> u8 {
        let u = dx * self.cos + dy * self.sin;
        let v = dy * self.cos - dx * self.sin;
        let clear = if self.wrapped {
            clear_sector(u, v)
        } else {
            None
        };
        clear.unwrap_or_else(|| bom_sector(dy.atan2(dx) - self.own))
    }
}

/// The sector of body-frame offset `(u, v)` when it is clear of both edges.
fn clear_sector(u: f64, v: f64) -> Option<u8> {
    let size = u.abs() + v.abs();
    if !(size > SMALLEST && size < LARGEST) {
        return None;
    }
    let k = guess(u, v);
    let (lo, hi) = (EDGES[k], EDGES[(k + 1) % BOM_SECTORS as usize]);
    let m = MARGIN * size;
    // Counter-clockwise of the clockwise edge and clockwise of the other: inside, as a
    // sector is narrower than a half turn.
    (lo.0 * v - lo.1 * u > m && hi.0 * v - hi.1 * u < -m).then_some(k as u8)
}

/// tan 11.25° and tan 33.75°: where the sector edges cross the first octant.
const TAN_1: f64 = 0.198_912_367_379_658;
const TAN_3: f64 = 0.668_178_637_919_298_9;

/// A sector for `(u, v)` by sign tests and comparisons against the edges' tangents (no
/// division, no polynomial): exact but within a rounding of an edge, so only a guess,
/// checked by the caller.
fn guess(u: f64, v: f64) -> usize {
    let (a, b) = (u.abs(), v.abs());
    // The sector from the quadrant's first axis, 0..=4.
    let q = usize::from(b > a * TAN_1)
        + usize::from(b > a * TAN_3)
        + usize::from(a < b * TAN_3)
        + usize::from(a < b * TAN_1);
    let n = BOM_SECTORS as usize;
    match (u >= 0.0, v >= 0.0) {
        (true, true) => q,
        (false, true) => n / 2 - q,
        (false, false) => n / 2 + q,
        (true, false) => (n - q) % n,
    }
}

/// [`bom_sector`] of `relative`, with the wrap and floor written out for
/// `|relative| < 2π` (a difference of two wrapped headings): `rem_euclid` there is the
/// identity or one exact-result addition, and `floor` of a non-negative number is a cast.
pub fn orientation(relative: f64) -> u8 {
    if relative.is_nan() || relative.abs() >= TAU {
        return bom_sector(relative);
    }
    // `rem_euclid(TAU)`: `relative % TAU` is `relative` itself here.
    let mut w = if relative < 0.0 {
        relative + TAU
    } else {
        relative
    };
    if w >= TAU {
        w = 0.0;
    }
    let x = w + BOM_SECTOR_WIDTH / 2.0;
    // The quotient by a product with the reciprocal (a division was 14 % of a reading):
    // both are within 1e-14 of the true quotient (under 16.5), so away from an integer
    // they truncate alike; near one, the division itself decides.
    let q = x * (1.0 / BOM_SECTOR_WIDTH);
    let t = q as u8;
    let f = q - f64::from(t);
    let k = if f > MARGIN && f < 1.0 - MARGIN {
        t
    } else {
        (x / BOM_SECTOR_WIDTH) as u8
    };
    k % BOM_SECTORS
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use std::f64::consts::PI;

    use crate::sensor::bom_readings as exact;

    fn check(dx: f64, dy: f64, own: f64, other: f64) {
        assert_eq!(
            BomRing::new(own).readings(dx, dy, other),
            exact(dx, dy, own, other),
            "dx {dx:e} dy {dy:e} own {own:e} other {other:e}"
        );
    }

    /// `x` moved by `n` units in the last place.
    fn ulps(x: f64, n: i64) -> f64 {
        if x == 0.0 {
            return f64::from_bits(n.unsigned_abs()) * n.signum() as f64;
        }
        let b = x.to_bits() as i64;
        f64::from_bits((b + if x > 0.0 { n } else { -n }) as u64)
    }

    #[test]
    fn the_tangents_are_the_edges_tangents() {
        assert!((TAN_1 - (BOM_SECTOR_WIDTH / 2.0).tan()).abs() < 1e-16);
        assert!((TAN_3 - (1.5 * BOM_SECTOR_WIDTH).tan()).abs() < 1e-16);
    }

    #[test]
    fn edges_are_the_sector_edges() {
        for (k, &(c, s)) in EDGES.iter().enumerate() {
            let a = (k as f64 - 0.5) * BOM_SECTOR_WIDTH;
            assert!(
                (c - a.cos()).abs() < 1e-15 && (s - a.sin()).abs() < 1e-15,
                "edge {k}"
            );
        }
    }

    #[test]
    fn random_readings_equal_the_exact_formula() {
        let mut rng = ChaCha8Rng::seed_from_u64(19);
        for _ in 0..2_000_000 {
            let own = rng.random_range(0.0..TAU);
            let other = rng.random_range(0.0..TAU);
            let (dx, dy) = (rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
            check(dx, dy, own, other);
        }
    }

    #[test]
    fn readings_on_and_beside_every_edge_equal_the_exact_formula() {
        // Receivers facing each edge and centre, and awkward headings near 0 and 2π.
        let mut owns: Vec<f64> = (0..32)
            .map(|k| f64::from(k) * BOM_SECTOR_WIDTH / 2.0)
            .collect();
        owns.extend([1e-300, 1e-17, 0.3, 1.0, 2.5, 4.0, 5.9]);
        owns.extend((1..=4).map(|n| ulps(TAU, -n)));
        let owns: Vec<f64> = owns
            .into_iter()
            .flat_map(|o| [o, ulps(o, 1), ulps(o, -1)])
            .collect();
        let steps: Vec<f64> = (-12..=-2).map(|e| 10f64.powi(e)).collect();
        for &own in owns.iter().filter(|o| (0.0..TAU).contains(*o)) {
            for k in 0..=BOM_SECTORS {
                // The edge between sectors k − 1 and k, in world angles.
                let edge = own + (f64::from(k) - 0.5) * BOM_SECTOR_WIDTH;
                let mut angles = vec![edge];
                angles.extend((1..=64).flat_map(|n| [ulps(edge, n), ulps(edge, -n)]));
                angles.extend(steps.iter().flat_map(|d| [edge + d, edge - d]));
                for a in angles {
                    for len in [1e-140, 1e-6, 0.3, 1.0, 1e6, 1e140] {
                        check(len * a.cos(), len * a.sin(), own, own);
                        // The relative orientation on and beside the same edge.
                        check(len, 0.0, own, a);
                        check(len, 0.0, own, a - TAU);
                    }
                }
            }
        }
    }

    #[test]
    fn degenerate_readings_equal_the_exact_formula() {
        let odd = [
            0.0,
            -0.0,
            f64::MIN_POSITIVE,
            -f64::MIN_POSITIVE,
            5e-324,
            1e-160,
            1e160,
            f64::MAX,
            -f64::MAX,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
            1.0,
            -1.0,
        ];
        let headings = [
            0.0,
            -0.0,
            1.0,
            PI,
            ulps(TAU, -1),
            TAU,
            -TAU,
            7.0,
            -7.0,
            1e300,
            f64::NAN,
            f64::INFINITY,
        ];
        for &dx in &odd {
            for &dy in &odd {
                for &own in &headings {
                    for &other in &headings {
                        let (got, want) = (
                            BomRing::new(own).readings(dx, dy, other),
                            exact(dx, dy, own, other),
                        );
                        assert_eq!(got, want, "dx {dx:e} dy {dy:e} own {own:e} other {other:e}");
                    }
                }
            }
        }
    }

    #[test]
    fn orientation_of_many_differences_of_headings_equals_the_exact_formula() {
        let mut x = 0x9E37_79B9_7F4A_7C15u64;
        for _ in 0..2_000_000 {
            x = shared::rng::mix(x);
            let (a, b) = (
                (x >> 11) as f64,
                (x & 0x1F_FFFF) as f64 / (1u64 << 21) as f64,
            );
            let (own, other) = (a / (1u64 << 53) as f64 * TAU, b * TAU);
            let r = other - own;
            assert_eq!(orientation(r), bom_sector(r), "{r:e}");
        }
        // Every sector edge and its neighbours, from both sides of zero.
        for k in 0..=2 * BOM_SECTORS {
            let edge = (f64::from(k) - 0.5) * BOM_SECTOR_WIDTH - TAU;
            for n in -64..=64 {
                let r = ulps(edge, n);
                if r.abs() < TAU {
                    assert_eq!(orientation(r), bom_sector(r), "{r:e}");
                }
            }
        }
    }

    #[test]
    fn orientation_just_inside_a_turn_equals_the_exact_formula() {
        for a in [
            TAU,
            -TAU,
            PI,
            -PI,
            0.0,
            -0.0,
            BOM_SECTOR_WIDTH / 2.0,
            -BOM_SECTOR_WIDTH / 2.0,
        ] {
            for n in -64..=64 {
                let r = ulps(a, n);
                assert_eq!(orientation(r), bom_sector(r), "{r:e}");
            }
        }
    }
}
