//! The collision-avoidance observer of thesis §4.1, one robot's row of it.
//!
//! A neighbour is a collision threat when it is inside the avoidance radius `r_a`
//! (`InRadius`: `a_ij − r_a < 0`) and closer than at the previous tick (`DistanceChange`:
//! `a_ij(n) − a_ij(n−1) < 0`). The robot keeps one previous reading per neighbour; a
//! neighbour it did not sense at `n − 1` has the thesis's "infinity" previous value, and
//! at the first tick there is no previous reading at all, so nothing fires.

use crate::Senses;

/// Remembers the previous tick's ranges and says when to U-turn.
#[derive(Clone, Debug, Default)]
pub struct CollisionObserver {
    previous: Option<Vec<(u32, f64)>>,
}

impl CollisionObserver {
    /// A fresh observer with no previous reading.
    pub fn new() -> Self {
        Self::default()
    }

    /// Whether a neighbour is inside `r_a` and getting closer; then remembers this frame.
    pub fn threatened<S: Senses + ?Sized>(&mut self, frame: &S, r_a: f64) -> bool {
        let fires = match &self.previous {
            None => false,
            // The previous reading is looked up only for a neighbour inside `r_a`: most
            // are not, and the lookup is a scan.
            Some(prev) => frame.neighbours().iter().any(|n| {
                n.range - r_a < 0.0 && {
                    let before = prev
                        .iter()
                        .find(|(id, _)| *id == n.id)
                        .map_or(f64::INFINITY, |p| p.1);
                    n.range - before < 0.0
                }
            }),
        };
        let mut now = self.previous.take().unwrap_or_default();
        now.clear();
        now.extend(frame.neighbours().iter().map(|n| (n.id, n.range)));
        self.previous = Some(now);
        fires
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::wire::{Frame, Neighbour};

    fn frame_with(ranges: &[(u32, f64)]) -> Frame {
        let mut f = Frame::empty(0, 0);
        for (i, (id, r)) in ranges.iter().enumerate() {
            f.neighbours[i] = Neighbour {
                id: *id,
                range: *r,
                ..Neighbour::EMPTY
            };
        }
        f.neighbour_count = ranges.len() as u32;
        f
    }

    #[test]
    fn fires_only_inside_the_radius_and_when_closing_in() {
        let mut o = CollisionObserver::new();
        assert!(
            !o.threatened(&frame_with(&[(1, 0.1)]), 0.2),
            "no previous reading at the first tick"
        );
        assert!(
            o.threatened(&frame_with(&[(1, 0.05)]), 0.2),
            "inside and closer"
        );
        assert!(
            !o.threatened(&frame_with(&[(1, 0.15)]), 0.2),
            "inside but moving away"
        );
        assert!(
            !o.threatened(&frame_with(&[(1, 0.15)]), 0.2),
            "inside, same distance"
        );
        assert!(!o.threatened(&frame_with(&[(1, 0.5)]), 0.2), "outside");
        assert!(
            !o.threatened(&frame_with(&[(1, 0.3)]), 0.2),
            "closer but outside"
        );
        assert!(
            o.threatened(&frame_with(&[(1, 0.3), (2, 0.1)]), 0.2),
            "new neighbour inside: previous is infinity"
        );
    }
}
