//! Bridge avoidance (thesis §5.3): who asks whom to Follow, whom a robot follows, and
//! which heading it adopts.
//!
//! The thesis, in full: "Whenever the robot in the center finds any robot(s) in shaded
//! zone, it sends 'Follow' signal to this robot, meaning that robot(s) in this zone should
//! change its angle to the same as the bridged robot in the center." and "If deadlock
//! occurs between two robots acting as bridge, than the robot with higher ID gets
//! priority." Transition 5: "Bridge Avoidance + con → Adopt bridge robot direction → Fw".
//!
//! What the thesis leaves open, and the options that choose (scenario fields
//! `follow_heading`, `follow_timing`, `follow_priority`; today's first reading is
//! `bom`, `signal`, `pair`):
//! - **Who asks** (both timings): m asks n when n is in m's annulus
//!   (`bridge_inner_radius < range ≤ r`) and m has another connection besides n, i.e. m
//!   is acting as a bridge for n. Without that condition every annulus pair would ask
//!   each other, and the robot whose only link is m could never follow m.
//! - **Timing** ([`FollowTiming`]). `signal`: n follows when m's broadcast flags it; m
//!   set the flag from its frame of the tick before, so n acts a tick late, by which time
//!   the pair may have separated by 2·d, the whole annulus width at the defaults.
//!   `sensed` (default): n decides from its own range of this tick (ranges are symmetric:
//!   n is in m's zone when m is in n's), and from m's broadcast only whether m has another
//!   connection. Both read m's heading from m's broadcast, so n learns it only from a robot
//!   it hears (rule 1).
//! - **Heading** ([`FollowHeading`]). `exact` (default): the heading m broadcasts, "the
//!   same as the bridged robot". `bom`: n's compass plus the centre of m's BOM orientation
//!   sector, m's heading to within ±11.25°; a follower already inside m's sector reads
//!   sector 0 and never corrects.
//! - **Priority** ([`FollowPriority`]). A *mutual* Follow (n asks m and m asks n: both
//!   are bridges, the thesis's deadlock) is won by the side with priority; a one-sided ask
//!   is always obeyed (n's only link is m). `pair`: priority is the id; asked by several,
//!   n follows the highest id. `chain` (default): each broadcast carries the root of the
//!   Follow chain its sender is in (itself when it follows nobody) and the hops to it; n
//!   follows the asker with the highest root (then fewest hops, then highest id). Who
//!   wins a mutual Follow is the rule [`MutualFollow`]: `root`, a mutual asker only if its
//!   root is higher than n's own id; `rank`, only if its chain ranks above n's own chain
//!   as n broadcast it (both robots compare the same two broadcasts). Never an asker whose root
//!   is n (a loop), nor one whose chain is as long as the fleet (a stale loop counting
//!   up). This is an interpretation: the thesis speaks of two robots only. With `pair`
//!   a robot can keep its heading while its neighbours leave to follow a third.
//! - **Transition 5's "+ con"**: a robot follows whenever it senses an asker, also below
//!   α neighbours (sensing one means it is connected to someone); Fig 18's α = 15 runs,
//!   with no robot connected yet moving "at a common direction", need that.

use crate::senses::{broadcasts, Senses};
use shared::controller_config::ControllerConfig;
use shared::geometry::{bom_sector_centre, within_radius};
use shared::rules::MutualFollow;
use shared::scenario::{FollowHeading, FollowPriority, FollowTiming};
use shared::wire::{Broadcast, Neighbour};
use std::cmp::Reverse;

/// Ids this robot asks to Follow: neighbours in its bridge-avoidance annulus (`annulus`
/// says who is; the thesis's is `(inner, radius]`, [`in_annulus`]), provided it has
/// another connection within `radius` besides each. Written into `targets` (cleared
/// first), so a controller reuses one buffer.
pub fn follow_targets_into<S: Senses + ?Sized>(
    frame: &S,
    radius: f64,
    annulus: impl Fn(&Neighbour) -> bool,
    targets: &mut Vec<u32>,
) {
    let ns = frame.neighbours();
    targets.clear();
    targets.extend(
        ns.iter()
            .filter(|n| annulus(n))
            .filter(|n| {
                ns.iter()
                    .any(|o| o.id != n.id && within_radius(o.range, radius))
            })
            .map(|n| n.id),
    );
}

/// Whether a range is in the thesis's annulus `(inner, radius]`.
pub fn in_annulus(range: f64, radius: f64, inner: f64) -> bool {
    range > inner && within_radius(range, radius)
}

/// A sensed neighbour that asks this robot to Follow, with the broadcast it was heard by.
#[derive(Clone, Copy, Debug)]
pub struct Asker<'a> {
    /// The neighbour as sensed this tick.
    pub neighbour: &'a Neighbour,
    /// Its broadcast (sent at the tick before).
    pub broadcast: &'a Broadcast,
    /// Whether this robot asks it too (a deadlock between two bridges).
    pub mutual: bool,
}

/// The sensed neighbours asking this robot to Follow, by `timing`, in broadcast order;
/// `flagging` is whom this robot asks itself ([`follow_targets_into`]) and `annulus` who
/// is in its annulus.
pub fn askers<'a, 'b, S: Senses + ?Sized>(
    frame: &'a S,
    cfg: &'b ControllerConfig,
    flagging: &'b [u32],
    annulus: impl Fn(&Neighbour) -> bool + 'b,
) -> impl Iterator<Item = Asker<'a>> + 'b
where
    'a: 'b,
{
    let me = frame.robot();
    let ns = frame.neighbours();
    // Broadcasts come in their senders' order among the neighbours, so each search starts
    // after the last one found: one pass over the neighbours, not one per broadcast.
    let mut next = 0;
    broadcasts(frame)
        .filter(move |b| b.sender != me)
        .filter_map(move |b| {
            let sent = |n: &Neighbour| n.id == b.sender;
            let at = match ns[next..].iter().position(sent) {
                Some(k) => next + k,
                None => ns[..next].iter().position(sent)?,
            };
            next = at + 1;
            let n = &ns[at];
            let asks = match cfg.follow_timing {
                FollowTiming::Signal => b.entries().iter().any(|e| e.id == me && e.follow == 1),
                FollowTiming::Sensed => annulus(n) && b.entries().iter().any(|e| e.id != me),
            };
            asks.then_some(Asker {
                neighbour: n,
                broadcast: b,
                mutual: flagging.contains(&b.sender),
            })
        })
}

/// How this robot picks whom it follows: `priority`, and with `chain` the `mutual` rule;
/// `own` is the (root, hops) this robot broadcast at the tick before.
#[derive(Clone, Copy, Debug)]
pub struct Priority {
    /// See [`FollowPriority`].
    pub priority: FollowPriority,
    /// See [`MutualFollow`].
    pub mutual: MutualFollow,
    /// This robot's own chain, as it broadcast it last.
    pub own: (u32, u32),
}

/// The rank of a chain: higher root, then fewer hops, then higher id.
fn rank(root: u32, hops: u32, id: u32) -> (u32, Reverse<u32>, u32) {
    (root, Reverse(hops), id)
}

/// The asker this robot follows, by `how`, or none (of equal askers, the last).
pub fn leader<'a>(
    me: u32,
    robots: u32,
    askers: impl Iterator<Item = Asker<'a>>,
    how: Priority,
) -> Option<Asker<'a>> {
    match how.priority {
        FollowPriority::Pair => askers
            .filter(|a| !(a.mutual && a.broadcast.sender < me))
            .max_by_key(|a| a.broadcast.sender),
        FollowPriority::Chain => askers
            .filter(|a| {
                let b = a.broadcast;
                let wins = match how.mutual {
                    MutualFollow::Root => b.root > me,
                    MutualFollow::Rank => {
                        rank(b.root, b.hops, b.sender) > rank(how.own.0, how.own.1, me)
                    }
                };
                b.root != me && b.hops.saturating_add(1) < robots && (!a.mutual || wins)
            })
            .max_by_key(|a| {
                let b = a.broadcast;
                rank(b.root, b.hops, b.sender)
            }),
    }
}

/// The heading a follower of `lead` turns to.
pub fn adopted_heading<S: Senses + ?Sized>(
    frame: &S,
    lead: &Asker<'_>,
    heading: FollowHeading,
) -> f64 {
    match heading {
        FollowHeading::Exact => lead.broadcast.heading,
        FollowHeading::Bom => {
            frame.compass() + bom_sector_centre(lead.neighbour.orientation_sector)
        }
    }
}

/// The (root, hops) this robot broadcasts: its leader's chain one hop longer, or its own
/// (root itself, 0 hops) when it follows nobody or the chain would be impossible.
pub fn chain_after(me: u32, robots: u32, lead: Option<&Asker<'_>>) -> (u32, u32) {
    match lead {
        Some(a) if a.broadcast.root != me && a.broadcast.hops.saturating_add(1) < robots => {
            (a.broadcast.root, a.broadcast.hops + 1)
        }
        _ => (me, 0),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Bridges 1 and 2 ask each other; 1 is in a chain rooted at 5, 2 in one rooted at 4,
    /// each root above the other bridge's id.
    fn crossed(me: u32, mutual: MutualFollow) -> Option<u32> {
        let mut b = [Broadcast::empty(1), Broadcast::empty(2)];
        (b[0].root, b[0].hops, b[0].heading) = (5, 1, 1.0);
        (b[1].root, b[1].hops, b[1].heading) = (4, 1, 2.0);
        let n = Neighbour {
            range: 0.9,
            ..Neighbour::EMPTY
        };
        let (own, other) = if me == 1 {
            (&b[0], &b[1])
        } else {
            (&b[1], &b[0])
        };
        let asker = Asker {
            neighbour: &n,
            broadcast: other,
            mutual: true,
        };
        let how = Priority {
            priority: FollowPriority::Chain,
            mutual,
            own: (own.root, own.hops),
        };
        leader(me, 6, std::iter::once(asker), how).map(|a| a.broadcast.sender)
    }

    #[test]
    fn in_a_mutual_follow_of_crossed_chains_root_follows_both_ways_and_rank_one_way() {
        assert_eq!(
            (
                crossed(1, MutualFollow::Root),
                crossed(2, MutualFollow::Root)
            ),
            (Some(2), Some(1)),
            "root: each root is above the other's id, so both follow and swap headings"
        );
        assert_eq!(
            (
                crossed(1, MutualFollow::Rank),
                crossed(2, MutualFollow::Rank)
            ),
            (None, Some(1)),
            "rank: the chain rooted at 5 ranks above the one rooted at 4"
        );
    }

    #[test]
    fn with_no_chains_both_rules_give_the_mutual_follow_to_the_higher_id() {
        for mutual in [MutualFollow::Root, MutualFollow::Rank] {
            let b = Broadcast::empty(7);
            let n = Neighbour::EMPTY;
            let asker = |mutual_ask| Asker {
                neighbour: &n,
                broadcast: &b,
                mutual: mutual_ask,
            };
            let how = |me| Priority {
                priority: FollowPriority::Chain,
                mutual,
                own: (me, 0),
            };
            assert!(leader(3, 10, std::iter::once(asker(true)), how(3)).is_some());
            assert!(leader(9, 10, std::iter::once(asker(true)), how(9)).is_none());
            assert!(leader(9, 10, std::iter::once(asker(false)), how(9)).is_some());
        }
    }
}
