//! The collision-avoidance observer of thesis §4.1, one robot's row of it.
//!
//! A neighbour is a collision threat when it is inside the avoidance radius `r_a`
//! (`InRadius`: `a_ij − r_a < 0`) and closer than at the previous tick (`DistanceChange`:
//! `a_ij(n) − a_ij(n−1) < 0`). The robot keeps one previous reading per neighbour; a
//! neighbour it did not sense at `n − 1` has the thesis's "infinity" previous value, and
//! at the first tick there is no previous reading at all, so nothing fires.
//!
//! With `avoid_closing = heading` "closer" is read from the two robots' headings instead of
//! two noisy ranges: the neighbour's BOM bearing `β` and relative orientation `φ` (sector
//! centres) say whether the steps of the two bring them closer, `cos(β − φ) < cos β` (the
//! relative velocity `d·(u(φ) − u(0))` points towards the neighbour). A pair heading
//! within a sector of each other (a follower and its leader) is never closing.
//!
//! With `avoid_contact = yield` a pair closer than half of `r_a` that is not moving apart
//! (closing, or side by side on one heading, which no closing test ever fires for) makes
//! its lower-id robot U-turn: the thesis's priority rule ("the robot with higher ID gets
//! priority") applied to two robots about to touch, so that a Follow cannot glue them.
//!
//! With `avoid_until = clear` a robot that turned away keeps its new heading, above every
//! other layer, while a robot it turned from is still inside `r_a`; with `apart`, also
//! only while that robot is not moving on its heading (BOM orientation sector 0).

use crate::senses::{broadcasts, Senses};
use shared::geometry::{bom_sector_centre, wrap_signed, BOM_SECTORS, BOM_SECTOR_WIDTH};
use shared::rules::{AvoidAgain, AvoidClosing, AvoidContact, AvoidUntil};
use shared::wire::Neighbour;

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

/// What collision avoidance does this tick.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Threat {
    /// Nothing: the lower layers steer.
    None,
    /// A neighbour inside `r_a` is closing in: U-turn.
    Turn,
    /// Still inside `r_a` of a robot it turned from (`avoid_until = clear`): keep going.
    Hold,
}

/// The collision-avoidance layer as the rules read it.
#[derive(Clone, Debug)]
pub struct Avoider {
    observer: CollisionObserver,
    closing: AvoidClosing,
    contact: AvoidContact,
    until: AvoidUntil,
    again: AvoidAgain,
    /// The robots it turned from, while the avoidance lasts.
    avoided: Vec<u32>,
    /// Whether it U-turned at the tick before.
    turned: bool,
}

/// Pairs closer than this fraction of `r_a` are about to touch (`avoid_contact`).
pub const CONTACT_FRACTION: f64 = 0.5;

impl Avoider {
    /// A layer with no history.
    pub fn new(closing: AvoidClosing, contact: AvoidContact, until: AvoidUntil) -> Self {
        Self {
            observer: CollisionObserver::new(),
            closing,
            contact,
            until,
            again: AvoidAgain::Any,
            avoided: Vec::new(),
            turned: false,
        }
    }

    /// The same layer with `again` deciding whether it U-turns on two ticks running.
    pub fn with_again(mut self, again: AvoidAgain) -> Self {
        self.again = again;
        self
    }

    /// What to do on `frame`, with avoidance radius `r_a`.
    pub fn check<S: Senses + ?Sized>(&mut self, frame: &S, r_a: f64) -> Threat {
        let threat = self.decide(frame, r_a);
        let threat = match threat {
            Threat::Turn if self.turned && self.again == AvoidAgain::Skip => Threat::Hold,
            t => t,
        };
        self.turned = threat == Threat::Turn;
        threat
    }

    fn decide<S: Senses + ?Sized>(&mut self, frame: &S, r_a: f64) -> Threat {
        // A robot it already turned from does not turn it again: after a U-turn a pair
        // abeam is still "not moving apart" by the sector centres, and turning back
        // every tick would hold the two together in place.
        let fresh = |n: &&Neighbour| !self.avoided.contains(&n.id);
        let turn = match self.closing {
            AvoidClosing::Range => self.observer.threatened(frame, r_a),
            AvoidClosing::Heading => frame
                .neighbours()
                .iter()
                .filter(fresh)
                .any(|n| n.range - r_a < 0.0 && closing_rate(n) < -1e-12),
        };
        let me = frame.robot();
        let turn = turn
            || (self.contact == AvoidContact::Yield
                && frame.neighbours().iter().filter(fresh).any(|n| {
                    n.id > me && n.range < CONTACT_FRACTION * r_a && closing_rate(n) <= 1e-12
                }));
        if self.until == AvoidUntil::Turn {
            return if turn { Threat::Turn } else { Threat::None };
        }
        // Sectors either side of 0 that count as "on its heading" (none: `clear`).
        let along = match self.until {
            AvoidUntil::Apart => Some(0),
            AvoidUntil::Along => Some(1),
            _ => None,
        };
        let on_heading = |sector: u8| along.is_some_and(|w| sector.min(BOM_SECTORS - sector) <= w);
        let inside = |id: u32| {
            frame
                .neighbours()
                .iter()
                .any(|n| n.id == id && n.range < r_a && !on_heading(n.orientation_sector))
        };
        if turn {
            self.avoided.clear();
            let near = frame.neighbours().iter().filter(|n| n.range < r_a);
            self.avoided.extend(near.map(|n| n.id));
            return Threat::Turn;
        }
        self.avoided.retain(|&id| inside(id));
        if self.avoided.is_empty() {
            Threat::None
        } else {
            Threat::Hold
        }
    }
}

/// The compass heading `n` moves along, as far as this robot knows: the one it broadcast,
/// kept within the BOM orientation sector it is seen in; unheard, that sector's centre.
pub fn heading_of<S: Senses + ?Sized>(frame: &S, n: &Neighbour) -> f64 {
    let seen = frame.compass() + bom_sector_centre(n.orientation_sector);
    match broadcasts(frame).find(|b| b.sender == n.id) {
        Some(b) => {
            let half = BOM_SECTOR_WIDTH / 2.0;
            seen + wrap_signed(b.heading - seen).clamp(-half, half)
        }
        None => seen,
    }
}

/// How fast the two robots' steps change their distance, per `d`, from the neighbour's
/// BOM bearing `β` and relative orientation `φ` (sector centres): `cos(β − φ) − cos β`,
/// negative when closing in, zero on one heading.
pub fn closing_rate(n: &Neighbour) -> f64 {
    let beta = bom_sector_centre(n.bearing_sector);
    let phi = bom_sector_centre(n.orientation_sector);
    (beta - phi).cos() - beta.cos()
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::wire::Frame;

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

    fn beside(range: f64, bearing: u8, orientation: u8) -> Frame {
        let mut f = frame_with(&[(1, range)]);
        f.neighbours[0].bearing_sector = bearing;
        f.neighbours[0].orientation_sector = orientation;
        f
    }

    #[test]
    fn the_heading_test_ignores_noisy_ranges_of_a_neighbour_on_the_same_heading() {
        // A neighbour abeam (sector 4 of 16 = 90°) on the same heading, its noisy range
        // jumping 0.18 / 0.12 inside r_a = 0.2.
        let ranges = [0.18, 0.12, 0.18, 0.12];
        let fires = |closing: AvoidClosing| {
            let mut a = Avoider::new(closing, AvoidContact::Ignore, AvoidUntil::Turn);
            ranges
                .iter()
                .filter(|&&r| a.check(&beside(r, 4, 0), 0.2) == Threat::Turn)
                .count()
        };
        assert_eq!(
            fires(AvoidClosing::Range),
            2,
            "the thesis's test fires on noise"
        );
        assert_eq!(fires(AvoidClosing::Heading), 0);
        // Head-on (ahead, facing it): closing whatever the ranges say.
        let mut a = Avoider::new(
            AvoidClosing::Heading,
            AvoidContact::Ignore,
            AvoidUntil::Turn,
        );
        assert_eq!(a.check(&beside(0.15, 0, 8), 0.2), Threat::Turn);
        assert_eq!(
            a.check(&beside(0.5, 0, 8), 0.2),
            Threat::None,
            "outside r_a"
        );
    }

    #[test]
    fn too_close_on_one_heading_the_lower_id_yields_and_clear_holds_until_outside() {
        let mut a = Avoider::new(
            AvoidClosing::Heading,
            AvoidContact::Yield,
            AvoidUntil::Clear,
        );
        // Robot 0 beside robot 1, 0.05 apart (below r_a / 2), same heading.
        assert_eq!(a.check(&beside(0.05, 4, 0), 0.2), Threat::Turn);
        // Turned round, the neighbour now abeam on the other side and facing the other
        // way: still "not moving apart" by the sector centres, but it is not turned again.
        assert_eq!(a.check(&beside(0.06, 12, 8), 0.2), Threat::Hold);
        assert_eq!(
            a.check(&beside(0.15, 12, 8), 0.2),
            Threat::Hold,
            "still inside r_a"
        );
        assert_eq!(a.check(&beside(0.25, 12, 8), 0.2), Threat::None, "clear");
        let mut ignore = Avoider::new(
            AvoidClosing::Heading,
            AvoidContact::Ignore,
            AvoidUntil::Turn,
        );
        assert_eq!(ignore.check(&beside(0.05, 4, 0), 0.2), Threat::None);
    }

    #[test]
    fn apart_lets_go_of_a_pair_on_one_heading_that_clear_holds_together() {
        // Robot 0 turned from robot 1 (head-on), then both turned: now abeam, 0.12 apart,
        // on one heading (orientation sector 0), inside r_a = 0.2.
        let run = |until| {
            let mut a = Avoider::new(AvoidClosing::Heading, AvoidContact::Ignore, until);
            assert_eq!(a.check(&beside(0.15, 0, 8), 0.2), Threat::Turn);
            a.check(&beside(0.12, 4, 0), 0.2)
        };
        assert_eq!(
            run(AvoidUntil::Clear),
            Threat::Hold,
            "clear: glued in avoidance"
        );
        assert_eq!(run(AvoidUntil::Apart), Threat::None);
        assert_eq!(run(AvoidUntil::Along), Threat::None);
        // Still facing it (not on one heading): apart holds as clear does.
        let mut a = Avoider::new(
            AvoidClosing::Heading,
            AvoidContact::Ignore,
            AvoidUntil::Apart,
        );
        assert_eq!(a.check(&beside(0.15, 0, 8), 0.2), Threat::Turn);
        assert_eq!(a.check(&beside(0.17, 8, 8), 0.2), Threat::Hold);
    }

    #[test]
    fn skip_keeps_the_new_heading_on_the_tick_after_a_u_turn() {
        // Head-on with robot 1, then a fresh robot 2 head-on at the next tick.
        let next = || {
            let mut f = frame_with(&[(2, 0.15)]);
            f.neighbours[0].orientation_sector = 8;
            f
        };
        let run = |again| {
            let mut a = Avoider::new(
                AvoidClosing::Heading,
                AvoidContact::Ignore,
                AvoidUntil::Turn,
            )
            .with_again(again);
            let first = a.check(&beside(0.15, 0, 8), 0.2);
            (first, a.check(&next(), 0.2), a.check(&next(), 0.2))
        };
        assert_eq!(
            run(AvoidAgain::Any),
            (Threat::Turn, Threat::Turn, Threat::Turn)
        );
        assert_eq!(
            run(AvoidAgain::Skip),
            (Threat::Turn, Threat::Hold, Threat::Turn)
        );
    }

    #[test]
    fn along_also_lets_go_of_a_pair_one_sector_off_its_heading_and_apart_does_not() {
        let run = |until, sector| {
            let mut a = Avoider::new(AvoidClosing::Heading, AvoidContact::Ignore, until);
            assert_eq!(a.check(&beside(0.15, 0, 8), 0.2), Threat::Turn);
            a.check(&beside(0.12, 4, sector), 0.2)
        };
        for sector in [1, 15] {
            assert_eq!(run(AvoidUntil::Apart, sector), Threat::Hold);
            assert_eq!(run(AvoidUntil::Along, sector), Threat::None);
        }
        assert_eq!(run(AvoidUntil::Along, 2), Threat::Hold);
    }
}
