//! The improved algorithm's variants: the thesis's reading of each rule, or a reading that
//! holds in an imperfect world (range noise, lost broadcasts, jitter).
//!
//! Each rule is a named option whose first value is the thesis's reading. A
//! [`Variant`] sets all of them at once; a rule given on its own overrides its variant's
//! value. Every rule uses only what a robot senses or hears (architecture rule 1): its
//! own ranges, BOM sectors and compass, its step length, the fleet size it was started
//! with, and its neighbours' broadcasts. Why each robust reading exists, and what it measured, is in `docs/algorithms.md`.

use super::options::named_option;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

named_option! {
    /// Which reading of the improved algorithm's rules a run uses by default.
    Variant {
        /// The thesis's reading of every rule (the default: this is a reproduction).
        Thesis = "thesis",
        /// The readings that keep the swarm whole under noise, loss and jitter.
        Robust = "robust",
    }
}

named_option! {
    /// What range a robot acts on for each neighbour.
    RangeEstimate {
        /// This tick's reading, as measured (the thesis).
        Raw = "raw",
        /// A track of the neighbour's relative position: last tick's estimate moved by
        /// both robots' known steps (own compass and step length, the neighbour's heading),
        /// then pulled a quarter of the way towards this tick's reading.
        Tracked = "tracked",
    }
}

named_option! {
    /// Whether a robot's track of a neighbour also uses that neighbour's reading of it.
    RangeSharing {
        /// Only its own readings.
        Own = "own",
        /// The mean of its own estimate and the one the neighbour broadcast of it (the
        /// two robots measure the same distance; with independent errors the mean halves
        /// their variance, and both robots come to agree on it). Needs `tracked`.
        Shared = "shared",
    }
}

named_option! {
    /// A tracked neighbour that is not sensed this tick (its reading came out beyond `r`).
    Vanished {
        /// It is gone (the thesis: a robot knows only what it senses now).
        Drop = "drop",
        /// It still counts, at its track's range, while that is within `r` and it was
        /// sensed within the last few ticks; its missing reading pulls the track out.
        Hold = "hold",
    }
}

named_option! {
    /// How collision avoidance decides that a neighbour inside `r_a` is closing in.
    AvoidClosing {
        /// Its range is shorter than at the previous tick (the thesis's `DistanceChange`,
        /// §4.1): two noisy readings compared.
        Range = "range",
        /// From the two headings: the neighbour's BOM bearing and relative orientation
        /// say that the two robots' steps bring them closer.
        Heading = "heading",
    }
}

named_option! {
    /// Two robots about to touch (closer than half of `r_a`) that are not moving apart.
    AvoidContact {
        /// Nothing beyond the closing test (the thesis): a pair side by side on one
        /// heading is never closing, however close.
        Ignore = "ignore",
        /// The robot with the lower id U-turns (the thesis's priority rule, §5.3).
        Yield = "yield",
    }
}

named_option! {
    /// How long collision avoidance steers a robot that turned away.
    AvoidUntil {
        /// The tick of the U-turn only (the thesis); the other layers steer after it.
        Turn = "turn",
        /// Until the robots it turned from are outside `r_a`: it keeps its new heading.
        Clear = "clear",
        /// As `clear`, but a robot it turned from that now moves on its heading (seen in
        /// BOM orientation sector 0) no longer holds it: two robots side by side on one
        /// heading are not on a collision course, and holding both in avoidance carries
        /// them away from the swarm together.
        Apart = "apart",
        /// As `apart`, with "on its heading" read one BOM sector wider (orientation sector
        /// 15, 0 or 1, within about 34°): robots that turned from each other and move 12°
        /// apart are still released.
        Along = "along",
    }
}

named_option! {
    /// The ±90° turn of a robot that regains its connection in the Coherence state
    /// (improved, "Coh + con").
    RegainTurn {
        /// Left or right at random (the thesis).
        Random = "random",
        /// The side towards the density of the neighbours it senses (the same density
        /// the Forward robot turns towards when it loses them): at the edge of range a
        /// noisy reading makes a robot lose and regain a neighbour within a few ticks, and
        /// a random turn then sends it away from the swarm half the time.
        Inward = "inward",
        /// No turn: the density turn at the loss, a tick before, already points it back
        /// towards the neighbours it lost.
        Keep = "keep",
    }
}

named_option! {
    /// How a robot begins a run.
    Start {
        /// It steps from the first tick (the thesis).
        Move = "move",
        /// It stands for its first N ticks, N the fleet size: it senses, broadcasts and
        /// turns but takes no step. A Follow chain spreads its root's heading one hop a
        /// tick and is at most N − 1 hops long, so by then every chain has its root's
        /// heading, and the range tracks have learnt the sensor, before anyone moves.
        Settle = "settle",
    }
}

named_option! {
    /// Whether collision avoidance may U-turn a robot on two ticks running.
    AvoidAgain {
        /// Whenever its test fires (the thesis): in a dense cluster a robot can turn back
        /// every tick and stand still, each tick's U-turn bringing it inside `r_a` of
        /// another neighbour.
        Any = "any",
        /// Not on the tick after a U-turn: that tick it keeps its new heading (it moves a
        /// step `d` away from what it turned from before it can turn again).
        Skip = "skip",
    }
}

named_option! {
    /// The heading a robot broadcasts on a tick collision avoidance turns it.
    AvoidBroadcast {
        /// Its new heading, the U-turn: followers copy it (the thesis's reading).
        Turned = "turned",
        /// The heading it had before the U-turn (its leader's, when it follows one), so
        /// that a Follow chain does not copy an avoidance turn.
        Kept = "kept",
    }
}

named_option! {
    /// The edges of the bridge-avoidance annulus (§5.3).
    Annulus {
        /// A neighbour is in the annulus when `bridge_inner_radius < range ≤ r`.
        Fixed = "fixed",
        /// A pair enters at `bridge_inner_radius` and leaves only once its range is a
        /// step length `d` below it: a noisy tick does not break a Follow.
        Hysteresis = "hysteresis",
    }
}

named_option! {
    /// A sensed neighbour whose broadcast did not arrive this tick.
    BroadcastGap {
        /// Nothing is known of it beyond what is sensed (the thesis).
        Drop = "drop",
        /// Its last broadcast, heard within the last few ticks, stands in for the lost one
        /// (its heading and Follow chain).
        Hold = "hold",
    }
}

named_option! {
    /// Which side of a mutual Follow (two bridges asking each other, the thesis's
    /// deadlock) follows the other, with `follow_priority = "chain"`.
    MutualFollow {
        /// n follows m when m's root is above n's id: with no chains, the higher id wins
        /// (the thesis). Two bridges whose roots are each above the other's id follow each
        /// other and swap headings every tick.
        Root = "root",
        /// n follows m when m's chain, as m broadcast it, ranks above n's own, as n
        /// broadcast it (higher root, then fewer hops, then higher id): both robots compare
        /// the same two broadcasts, so exactly one of them follows. With no chains, the
        /// higher id wins (the thesis).
        Rank = "rank",
    }
}

/// The rules a run's improved robots use, resolved from a variant and the rules given on
/// their own.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rules {
    /// See [`RangeEstimate`].
    pub range_estimate: RangeEstimate,
    /// See [`RangeSharing`].
    pub range_sharing: RangeSharing,
    /// See [`Vanished`].
    pub vanished: Vanished,
    /// See [`AvoidClosing`].
    pub avoid_closing: AvoidClosing,
    /// See [`AvoidContact`].
    pub avoid_contact: AvoidContact,
    /// See [`AvoidUntil`].
    pub avoid_until: AvoidUntil,
    /// See [`AvoidAgain`].
    pub avoid_again: AvoidAgain,
    /// See [`RegainTurn`].
    pub regain_turn: RegainTurn,
    /// See [`AvoidBroadcast`].
    pub avoid_broadcast: AvoidBroadcast,
    /// See [`Annulus`].
    pub annulus: Annulus,
    /// See [`BroadcastGap`].
    pub broadcast_gap: BroadcastGap,
    /// See [`MutualFollow`].
    pub mutual_follow: MutualFollow,
    /// See [`Start`].
    pub start: Start,
}

impl Rules {
    /// Every rule as `variant` reads it.
    pub const fn of(variant: Variant) -> Self {
        match variant {
            Variant::Thesis => Self {
                range_estimate: RangeEstimate::Raw,
                range_sharing: RangeSharing::Own,
                vanished: Vanished::Drop,
                avoid_closing: AvoidClosing::Range,
                avoid_contact: AvoidContact::Ignore,
                avoid_until: AvoidUntil::Turn,
                avoid_again: AvoidAgain::Any,
                regain_turn: RegainTurn::Random,
                avoid_broadcast: AvoidBroadcast::Turned,
                annulus: Annulus::Fixed,
                broadcast_gap: BroadcastGap::Drop,
                mutual_follow: MutualFollow::Root,
                start: Start::Move,
            },
            Variant::Robust => Self {
                range_estimate: RangeEstimate::Tracked,
                range_sharing: RangeSharing::Shared,
                vanished: Vanished::Hold,
                avoid_closing: AvoidClosing::Heading,
                avoid_contact: AvoidContact::Yield,
                avoid_until: AvoidUntil::Along,
                avoid_again: AvoidAgain::Skip,
                regain_turn: RegainTurn::Keep,
                avoid_broadcast: AvoidBroadcast::Kept,
                annulus: Annulus::Hysteresis,
                broadcast_gap: BroadcastGap::Hold,
                mutual_follow: MutualFollow::Root,
                start: Start::Settle,
            },
        }
    }
}

impl Default for Rules {
    fn default() -> Self {
        Self::of(Variant::Thesis)
    }
}

/// The rules a scenario gives on their own, over its variant's (`None`: the variant's).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct RuleChoices {
    /// See [`RangeEstimate`].
    pub range_estimate: Option<RangeEstimate>,
    /// See [`RangeSharing`].
    pub range_sharing: Option<RangeSharing>,
    /// See [`Vanished`].
    pub vanished: Option<Vanished>,
    /// See [`AvoidClosing`].
    pub avoid_closing: Option<AvoidClosing>,
    /// See [`AvoidContact`].
    pub avoid_contact: Option<AvoidContact>,
    /// See [`AvoidUntil`].
    pub avoid_until: Option<AvoidUntil>,
    /// See [`AvoidAgain`].
    pub avoid_again: Option<AvoidAgain>,
    /// See [`RegainTurn`].
    pub regain_turn: Option<RegainTurn>,
    /// See [`AvoidBroadcast`].
    pub avoid_broadcast: Option<AvoidBroadcast>,
    /// See [`Annulus`].
    pub annulus: Option<Annulus>,
    /// See [`BroadcastGap`].
    pub broadcast_gap: Option<BroadcastGap>,
    /// See [`MutualFollow`].
    pub mutual_follow: Option<MutualFollow>,
    /// See [`Start`].
    pub start: Option<Start>,
}

impl RuleChoices {
    /// `variant`'s rules with these choices laid over them.
    pub fn resolve(&self, variant: Variant) -> Rules {
        let v = Rules::of(variant);
        Rules {
            range_estimate: self.range_estimate.unwrap_or(v.range_estimate),
            range_sharing: self.range_sharing.unwrap_or(v.range_sharing),
            vanished: self.vanished.unwrap_or(v.vanished),
            avoid_closing: self.avoid_closing.unwrap_or(v.avoid_closing),
            avoid_contact: self.avoid_contact.unwrap_or(v.avoid_contact),
            avoid_until: self.avoid_until.unwrap_or(v.avoid_until),
            avoid_again: self.avoid_again.unwrap_or(v.avoid_again),
            regain_turn: self.regain_turn.unwrap_or(v.regain_turn),
            avoid_broadcast: self.avoid_broadcast.unwrap_or(v.avoid_broadcast),
            annulus: self.annulus.unwrap_or(v.annulus),
            broadcast_gap: self.broadcast_gap.unwrap_or(v.broadcast_gap),
            mutual_follow: self.mutual_follow.unwrap_or(v.mutual_follow),
            start: self.start.unwrap_or(v.start),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_rules_first_value_is_the_thesis_reading_and_a_choice_overrides_its_variant() {
        assert_eq!(Rules::default(), Rules::of(Variant::Thesis));
        let robust = Rules::of(Variant::Robust);
        assert_ne!(robust, Rules::default());
        let c = RuleChoices {
            avoid_closing: Some(AvoidClosing::Range),
            ..RuleChoices::default()
        };
        let r = c.resolve(Variant::Robust);
        assert_eq!(r.avoid_closing, AvoidClosing::Range);
        assert_eq!(r.range_estimate, robust.range_estimate);
        assert_eq!(
            RuleChoices::default().resolve(Variant::Thesis),
            Rules::default()
        );
        assert_eq!("robust".parse::<Variant>(), Ok(Variant::Robust));
        assert!("strong"
            .parse::<Variant>()
            .unwrap_err()
            .contains("thesis, robust"));
    }
}
