//! A robot's own Connect count, which the alpha and improved controllers compare with α.

use crate::senses::Senses;

/// Number of sensed neighbours whose measured range is within `r` (the robot's own
/// Connect count: with noise, a neighbour in radio range can look out of range).
pub fn connections<S: Senses + ?Sized>(frame: &S, r: f64) -> usize {
    frame
        .neighbours()
        .iter()
        .filter(|n| shared::geometry::within_radius(n.range, r))
        .count()
}
