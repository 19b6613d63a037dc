//! Property tests of the wire validators: whatever a sample in shared memory holds —
//! arbitrary bytes, arbitrary counts, NaNs, foreign ids, junk past the valid entries —
//! the validators and accessors never panic or read out of bounds, and a sample they
//! accept satisfies every invariant a reader relies on. Each validator is compared with
//! an independent statement of those invariants ([`super::invariants`], which the fuzz
//! target uses too), so it neither accepts a bad sample nor rejects a good one.

use super::invariants::{
    action_ok, assert_action_accessors_in_bounds, assert_frame_accessors_in_bounds, frame_ok,
    from_bytes, truth_ok,
};
use super::*;
use crate::geometry::BOM_SECTORS;
use proptest::prelude::*;
use std::mem::size_of;

const CAP: u32 = MAX_NEIGHBOURS as u32;

// --- Strategies: field-wise construction biased toward the edges ---

fn robots() -> BoxedStrategy<u32> {
    prop_oneof![8 => 1u32..12, 1 => Just(0u32), 1 => any::<u32>()].boxed()
}

fn id(robots: u32) -> BoxedStrategy<u32> {
    prop_oneof![
        30 => 0..robots.max(1),
        1 => Just(robots),
        1 => any::<u32>(),
    ]
    .boxed()
}

fn count() -> BoxedStrategy<u32> {
    prop_oneof![
        6 => 0u32..=4,
        2 => 0u32..=CAP,
        1 => CAP + 1..=CAP + 8,
        1 => any::<u32>(),
    ]
    .boxed()
}

fn real() -> BoxedStrategy<f64> {
    prop_oneof![
        30 => -10.0f64..10.0,
        1 => any::<f64>(),
        1 => prop::sample::select(vec![
            f64::NAN,
            -f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::MAX,
            f64::MIN_POSITIVE,
            -0.0,
        ]),
    ]
    .boxed()
}

fn code(valid: u8) -> BoxedStrategy<u8> {
    prop_oneof![30 => 0..valid, 1 => Just(valid), 1 => any::<u8>()].boxed()
}

/// Junk past the valid entries: a reader that looks there rejects the sample.
const JUNK_NEIGHBOUR: Neighbour = Neighbour {
    id: u32::MAX,
    bearing_sector: 255,
    orientation_sector: 255,
    _pad: [0xAA; 2],
    range: f64::NAN,
};
const JUNK_HEARD: HeardNeighbour = HeardNeighbour {
    id: u32::MAX,
    follow: 255,
    _pad: [0xAA; 3],
    range: f64::NAN,
};

fn neighbour(robots: u32) -> BoxedStrategy<Neighbour> {
    (id(robots), code(BOM_SECTORS), code(BOM_SECTORS), real())
        .prop_map(|(id, b, o, range)| Neighbour {
            id,
            bearing_sector: b,
            orientation_sector: o,
            _pad: [0; 2],
            range,
        })
        .boxed()
}

/// The count a sample states: mostly its number of live entries, now and then a lie.
fn told() -> BoxedStrategy<Option<u32>> {
    prop::option::weighted(0.15, count()).boxed()
}

/// A compass heading: mostly in `[0, 2π)`, with its edges and any real now and then.
fn heading() -> BoxedStrategy<f64> {
    use std::f64::consts::TAU;
    prop_oneof![
        20 => 0.0f64..TAU,
        1 => prop::sample::select(vec![0.0, -0.0, TAU, TAU - 1e-12, -1e-12]),
        2 => real(),
    ]
    .boxed()
}

/// (root, hops) of a Follow chain: `None` for the sender's own chain (hops 0), mostly
/// a plausible chain, sometimes anything.
fn chain(robots: u32) -> BoxedStrategy<(Option<u32>, u32)> {
    prop_oneof![
        4 => Just((None, 0)),
        4 => (id(robots), 1..robots.max(2)).prop_map(|(r, h)| (Some(r), h)),
        1 => (any::<u32>(), any::<u32>()).prop_map(|(r, h)| (Some(r), h)),
        1 => (Just(None), any::<u32>()),
    ]
    .boxed()
}

fn broadcast(robots: u32, sender: BoxedStrategy<u32>) -> BoxedStrategy<Broadcast> {
    (
        (sender, chain(robots), heading()),
        told(),
        prop::collection::vec(
            (id(robots), code(2), real()).prop_map(|(id, follow, range)| HeardNeighbour {
                id,
                follow,
                _pad: [0; 3],
                range,
            }),
            0..6,
        ),
    )
        .prop_map(|((sender, (root, hops), heading), len, live)| {
            let mut b = Broadcast {
                sender,
                len: len.unwrap_or(live.len() as u32),
                root: root.unwrap_or(sender),
                hops,
                heading,
                entries: [JUNK_HEARD; MAX_NEIGHBOURS],
            };
            b.entries[..live.len()].copy_from_slice(&live);
            b
        })
        .boxed()
}

/// (frame, bound robot, fleet size).
fn frame() -> BoxedStrategy<(Frame, u32, u32)> {
    robots()
        .prop_flat_map(|robots| {
            (
                (
                    id(robots),
                    prop::bool::weighted(0.9),
                    any::<u64>(),
                    any::<u32>(),
                    real(),
                ),
                (told(), told()),
                prop::collection::vec(neighbour(robots), 0..6),
                prop::collection::vec(broadcast(robots, id(robots)), 0..4),
                Just(robots),
                any::<u32>(),
            )
        })
        .prop_map(
            |((robot, honest, tick, flags, compass), (nc, bc), ns, bs, robots, other)| {
                let mut f = Frame::empty(robot, tick);
                f.flags = flags;
                f.compass = compass;
                f.neighbour_count = nc.unwrap_or(ns.len() as u32);
                f.broadcast_count = bc.unwrap_or(bs.len() as u32);
                f.neighbours = [JUNK_NEIGHBOUR; MAX_NEIGHBOURS];
                f.neighbours[..ns.len()].copy_from_slice(&ns);
                let junk = Broadcast {
                    sender: u32::MAX,
                    len: u32::MAX,
                    root: u32::MAX,
                    hops: u32::MAX,
                    heading: f64::NAN,
                    entries: [JUNK_HEARD; MAX_NEIGHBOURS],
                };
                f.broadcasts = [junk; MAX_NEIGHBOURS];
                f.broadcasts[..bs.len()].copy_from_slice(&bs);
                (f, if honest { robot } else { other }, robots)
            },
        )
        .boxed()
}

/// (action, bound robot, fleet size).
fn action() -> BoxedStrategy<(Action, u32, u32)> {
    robots()
        .prop_flat_map(|robots| {
            id(robots).prop_flat_map(move |robot| {
                (
                    Just(robot),
                    (any::<u64>(), code(2), code(4), real()),
                    broadcast(
                        robots,
                        prop_oneof![4 => Just(robot), 1 => id(robots)].boxed(),
                    ),
                    Just(robots),
                    prop_oneof![4 => Just(robot), 1 => id(robots)],
                )
            })
        })
        .prop_map(
            |(robot, (tick, kind, state, heading), broadcast, robots, bound)| {
                let mut a = Action::new(robot, tick, heading, RobotState::Forward);
                a.kind = kind;
                a.state = state;
                a.broadcast = broadcast;
                (a, bound, robots)
            },
        )
        .boxed()
}

fn truth() -> BoxedStrategy<RobotTruth> {
    (real(), real(), real(), code(4), code(2), any::<[u8; 6]>())
        .prop_map(|(x, y, heading, state, alive, _pad)| RobotTruth {
            x,
            y,
            heading,
            state,
            alive,
            _pad,
        })
        .boxed()
}

/// Raw bytes of `size_of::<T>()`, some of them with small counts patched in at `offsets`
/// so that raw samples also get past the count checks.
fn raw(len: usize, offsets: &'static [usize]) -> BoxedStrategy<Vec<u8>> {
    (
        prop::collection::vec(any::<u8>(), len),
        prop::option::of(prop::collection::vec(0u32..=CAP + 1, offsets.len())),
    )
        .prop_map(move |(mut bytes, counts)| {
            for (&at, c) in offsets.iter().zip(counts.unwrap_or_default()) {
                bytes[at..at + 4].copy_from_slice(&c.to_ne_bytes());
            }
            bytes
        })
        .boxed()
}

const FRAME_COUNTS: &[usize] = &[32, 36];
const ACTION_COUNTS: &[usize] = &[44];

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn frame_validation_matches_the_invariants((f, bound, robots) in frame()) {
        assert_frame_accessors_in_bounds(&f);
        prop_assert_eq!(f.validate(bound, robots).is_ok(), frame_ok(&f, bound, robots), "{:?}", f.validate(bound, robots));
    }

    #[test]
    fn a_valid_copy_reads_the_same_as_the_frame_over_any_stale_content(
        (f, _, _) in frame(),
        stale in raw(size_of::<Frame>(), FRAME_COUNTS),
    ) {
        let mut g: Frame = from_bytes(&stale);
        g.copy_valid_from(&f);
        let mut z = Frame::boxed_zeroed();
        prop_assert_eq!(z.validate(0, 1), Ok(()));
        prop_assert!(z.neighbours().is_empty() && z.broadcasts().is_empty());
        z.copy_valid_from(&f);
        prop_assert_eq!(format!("{:?}", z.neighbours()), format!("{:?}", f.neighbours()));
        prop_assert_eq!(
            (g.tick, g.sent_at_ns, g.robot, g.flags, g.compass.to_bits()),
            (f.tick, f.sent_at_ns, f.robot, f.flags, f.compass.to_bits())
        );
        // Debug text compares NaNs equal.
        prop_assert_eq!(format!("{:?}", g.neighbours()), format!("{:?}", f.neighbours()));
        prop_assert_eq!(g.broadcasts().len(), f.broadcasts().len());
        for (x, y) in g.broadcasts().iter().zip(f.broadcasts()) {
            prop_assert_eq!(format!("{:?}", (x.sender, x.entries())), format!("{:?}", (y.sender, y.entries())));
        }
        let robots = f.robot.saturating_add(1);
        if f.validate(f.robot, robots).is_ok() {
            prop_assert!(g.validate(f.robot, robots).is_ok());
        }
    }

    #[test]
    fn action_validation_matches_the_invariants((a, bound, robots) in action()) {
        assert_action_accessors_in_bounds(&a);
        prop_assert_eq!(a.validate(bound, robots).is_ok(), action_ok(&a, bound, robots), "{:?}", a.validate(bound, robots));
        if a.validate(bound, robots).is_ok() {
            prop_assert_eq!(a.robot_state() as u8, a.state);
        }
    }

    #[test]
    fn truth_validation_matches_the_invariants(t in truth()) {
        prop_assert_eq!(t.validate().is_ok(), truth_ok(&t));
        if t.validate().is_ok() {
            prop_assert_eq!(RobotState::from_u8(t.state).map(|s| s as u8), Some(t.state));
        }
    }

    #[test]
    fn arbitrary_bytes_read_as_a_frame_never_panic_and_are_judged_right(
        bytes in raw(size_of::<Frame>(), FRAME_COUNTS),
        robots in robots(),
        bound in prop::option::of(any::<u32>()),
    ) {
        let f: Frame = from_bytes(&bytes);
        assert_frame_accessors_in_bounds(&f);
        let bound = bound.unwrap_or(f.robot);
        prop_assert_eq!(f.validate(bound, robots).is_ok(), frame_ok(&f, bound, robots));
    }

    #[test]
    fn arbitrary_bytes_read_as_an_action_never_panic_and_are_judged_right(
        bytes in raw(size_of::<Action>(), ACTION_COUNTS),
        robots in robots(),
        bound in prop::option::of(any::<u32>()),
    ) {
        let a: Action = from_bytes(&bytes);
        assert_action_accessors_in_bounds(&a);
        let bound = bound.unwrap_or(a.robot);
        prop_assert_eq!(a.validate(bound, robots).is_ok(), action_ok(&a, bound, robots));
    }

    #[test]
    fn arbitrary_bytes_read_as_a_truth_never_panic_and_are_judged_right(
        bytes in prop::collection::vec(any::<u8>(), size_of::<RobotTruth>()),
    ) {
        let t: RobotTruth = from_bytes(&bytes);
        prop_assert_eq!(t.validate().is_ok(), truth_ok(&t));
    }
}

#[test]
fn the_count_offsets_used_above_are_the_real_ones() {
    let f = Frame::default();
    let base = std::ptr::addr_of!(f) as usize;
    assert_eq!(
        std::ptr::addr_of!(f.neighbour_count) as usize - base,
        FRAME_COUNTS[0]
    );
    assert_eq!(
        std::ptr::addr_of!(f.broadcast_count) as usize - base,
        FRAME_COUNTS[1]
    );
    let a = Action::hello(0);
    let base = std::ptr::addr_of!(a) as usize;
    assert_eq!(
        std::ptr::addr_of!(a.broadcast.len) as usize - base,
        ACTION_COUNTS[0]
    );
}

#[test]
fn a_sample_every_count_of_which_lies_is_rejected_and_still_readable() {
    let mut f = Frame::empty(1, 0);
    for c in [CAP + 1, u32::MAX] {
        f.neighbour_count = c;
        f.broadcast_count = c;
        f.broadcasts[0].len = c;
        assert_frame_accessors_in_bounds(&f);
        assert!(matches!(
            f.validate(1, 4),
            Err(InvalidSample::OverCapacity { .. })
        ));
    }
    let mut a = Action::new(1, 0, 0.0, RobotState::Forward);
    a.broadcast.len = u32::MAX;
    assert_action_accessors_in_bounds(&a);
    assert!(matches!(
        a.validate(1, 4),
        Err(InvalidSample::OverCapacity { .. })
    ));
}
