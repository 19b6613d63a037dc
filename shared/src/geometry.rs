//! Angles, BOM sectors, grid directions and the one connectivity predicate.
//!
//! Headings are radians in the mathematical convention: 0 is East, counter-clockwise
//! positive, so North is π/2. Every crate uses [`within_radius`] so that robots, medium
//! and metrics agree on who is connected.

use std::f64::consts::{FRAC_PI_2, PI, TAU};

/// Number of BOM emitter/detector pairs (thesis §5.6).
pub const BOM_SECTORS: u8 = 16;
/// Width of one BOM sector: 22.5°.
pub const BOM_SECTOR_WIDTH: f64 = TAU / BOM_SECTORS as f64;

/// Whether two robots at distance `d` are connected with connectivity radius `r`.
///
/// The thesis subtracts `r` and maps negatives to "connected" without saying what zero
/// is; we count a distance of exactly `r` as connected, since grid layouts hit it often.
#[inline]
pub fn within_radius(d: f64, r: f64) -> bool {
    d <= r
}

/// Wraps an angle into `[0, 2π)`.
#[inline]
pub fn wrap_angle(a: f64) -> f64 {
    let w = a.rem_euclid(TAU);
    // rem_euclid can return TAU itself for tiny negative inputs.
    if w >= TAU {
        0.0
    } else {
        w
    }
}

/// Wraps an angle into `(-π, π]`.
#[inline]
pub fn wrap_signed(a: f64) -> f64 {
    let w = wrap_angle(a);
    if w > PI {
        w - TAU
    } else {
        w
    }
}

/// Quantises a relative angle to a BOM sector `0..16`; sector `k` covers
/// `k·22.5° ± 11.25°`, so sector 0 is straight ahead. An angle exactly on an edge goes
/// to the sector counter-clockwise of it.
#[inline]
pub fn bom_sector(relative: f64) -> u8 {
    let k = ((wrap_angle(relative) + BOM_SECTOR_WIDTH / 2.0) / BOM_SECTOR_WIDTH).floor() as i64;
    (k.rem_euclid(BOM_SECTORS as i64)) as u8
}

/// The centre angle of a BOM sector, in `[0, 2π)`.
#[inline]
pub fn bom_sector_centre(sector: u8) -> f64 {
    f64::from(sector % BOM_SECTORS) * BOM_SECTOR_WIDTH
}

/// A heading on the thesis's grid (chapter 3), with the two-bit code of §3.3.3.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum GridDirection {
    /// `0 0`
    North,
    /// `0 1`
    South,
    /// `1 0`
    East,
    /// `1 1`
    West,
}

impl GridDirection {
    /// All four, in code order.
    pub const ALL: [GridDirection; 4] = [Self::North, Self::South, Self::East, Self::West];

    /// The two bits of the Direction matrix row: (`direction_i1`, `direction_i2`).
    pub fn bits(self) -> (bool, bool) {
        match self {
            Self::North => (false, false),
            Self::South => (false, true),
            Self::East => (true, false),
            Self::West => (true, true),
        }
    }

    /// The direction with the given Direction-matrix bits.
    pub fn from_bits(b1: bool, b2: bool) -> Self {
        match (b1, b2) {
            (false, false) => Self::North,
            (false, true) => Self::South,
            (true, false) => Self::East,
            (true, true) => Self::West,
        }
    }

    /// The exact heading in radians (East 0, North π/2, West π, South 3π/2).
    pub fn heading(self) -> f64 {
        match self {
            Self::East => 0.0,
            Self::North => FRAC_PI_2,
            Self::West => PI,
            Self::South => 3.0 * FRAC_PI_2,
        }
    }

    /// The nearest grid direction to a heading.
    pub fn nearest(heading: f64) -> Self {
        match ((wrap_angle(heading) + PI / 4.0) / FRAC_PI_2).floor() as i64 % 4 {
            0 => Self::East,
            1 => Self::North,
            2 => Self::West,
            _ => Self::South,
        }
    }

    /// The exact one-step displacement of length `d` (no trigonometry, so grid runs stay
    /// on the lattice bit for bit).
    pub fn displacement(self, d: f64) -> (f64, f64) {
        match self {
            Self::North => (0.0, d),
            Self::South => (0.0, -d),
            Self::East => (d, 0.0),
            Self::West => (-d, 0.0),
        }
    }

    /// The direction after a 180° turn.
    pub fn reversed(self) -> Self {
        match self {
            Self::North => Self::South,
            Self::South => Self::North,
            Self::East => Self::West,
            Self::West => Self::East,
        }
    }
}

/// Euclidean distance between two points. Every crate computes distances with this one
/// expression, so the matrix model, the medium and the metrics agree bit for bit.
#[inline]
pub fn distance(ax: f64, ay: f64, bx: f64, by: f64) -> f64 {
    let dx = bx - ax;
    let dy = by - ay;
    (dx * dx + dy * dy).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bom_sector_edges_go_counter_clockwise() {
        let half = BOM_SECTOR_WIDTH / 2.0;
        assert_eq!(bom_sector(0.0), 0);
        assert_eq!(bom_sector(half - 1e-9), 0);
        assert_eq!(bom_sector(half), 1);
        assert_eq!(bom_sector(-half), 0);
        assert_eq!(bom_sector(-half - 1e-9), 15);
        assert_eq!(bom_sector(PI), 8);
        assert_eq!(bom_sector(TAU - 1e-12), 0);
        for k in 0..16u8 {
            assert_eq!(bom_sector(bom_sector_centre(k)), k);
        }
    }

    #[test]
    fn grid_bits_round_trip_and_headings_are_exact() {
        for d in GridDirection::ALL {
            let (a, b) = d.bits();
            assert_eq!(GridDirection::from_bits(a, b), d);
            assert_eq!(GridDirection::nearest(d.heading()), d);
            assert_eq!(d.reversed().reversed(), d);
        }
        assert_eq!(GridDirection::North.displacement(0.5), (0.0, 0.5));
    }

    #[test]
    fn radius_includes_its_edge() {
        assert!(within_radius(1.0, 1.0));
        assert!(!within_radius(1.0 + 1e-12, 1.0));
    }
}
