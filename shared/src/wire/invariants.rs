//! The invariants a reader of a wire sample relies on, stated a second time and
//! independently of the validators, as the oracle the validators are tested against.
//!
//! A run never calls these: it calls [`Frame::validate`], [`Action::validate`] and
//! [`RobotTruth::validate`]. The property tests (`wire/proptests.rs`) and the fuzz target
//! `fuzz/fuzz_targets/sample_validators.rs` check, for arbitrary samples, that each
//! validator accepts exactly what the matching `*_ok` function here accepts, and that the
//! accessors stay in bounds whatever the counts say ([`assert_frame_accessors_in_bounds`],
//! [`assert_action_accessors_in_bounds`]). [`from_bytes`] reads a sample from arbitrary
//! bytes, as a rogue or broken writer could leave it in shared memory.
//!
//! The invariants: numbers finite, ids below the fleet size, counts within capacity
//! ([`MAX_NEIGHBOURS`]), codes known, and the sample from the robot the service is bound
//! to.

use super::{
    Action, Broadcast, Frame, HeardNeighbour, Neighbour, RobotTruth, SnapshotHeader, MAX_NEIGHBOURS,
};
use crate::geometry::BOM_SECTORS;
use std::mem::size_of;

const CAP: u32 = MAX_NEIGHBOURS as u32;

// Every field of the wire types is an integer, an f64 or a byte array, and the explicit
// padding fields leave no implicit padding: so every bit pattern of the right size is a
// valid value, which makes `read_unaligned` from arbitrary bytes sound.
const _: () = {
    assert!(size_of::<Neighbour>() == 4 + 1 + 1 + 2 + 8);
    assert!(size_of::<HeardNeighbour>() == 4 + 1 + 3 + 8);
    assert!(
        size_of::<Broadcast>() == 4 + 4 + 4 + 4 + 8 + MAX_NEIGHBOURS * size_of::<HeardNeighbour>()
    );
    assert!(
        size_of::<Frame>()
            == 8 + 8
                + 4
                + 4
                + 8
                + 4
                + 4
                + MAX_NEIGHBOURS * size_of::<Neighbour>()
                + MAX_NEIGHBOURS * size_of::<Broadcast>()
    );
    assert!(size_of::<Action>() == 8 + 8 + 8 + 4 + 1 + 1 + 2 + 8 + size_of::<Broadcast>());
    assert!(size_of::<RobotTruth>() == 8 * 3 + 1 + 1 + 6);
    assert!(size_of::<SnapshotHeader>() == 8 * 3 + 4 * 18);
};

mod sealed {
    pub trait Sealed {}
}

/// A wire type every bit pattern of whose size is a valid value (see the layout
/// assertions in this module); implemented for the wire types only.
pub trait AnyBitPattern: Copy + sealed::Sealed {}

macro_rules! any_bit_pattern {
    ($($t:ty),*) => {$(
        impl sealed::Sealed for $t {}
        impl AnyBitPattern for $t {}
    )*};
}
any_bit_pattern!(
    Neighbour,
    HeardNeighbour,
    Broadcast,
    Frame,
    Action,
    RobotTruth,
    SnapshotHeader
);

/// A value of `T` from the first `size_of::<T>()` bytes of `bytes` (zero-filled if short).
pub fn from_bytes<T: AnyBitPattern>(bytes: &[u8]) -> T {
    let mut buf = vec![0u8; size_of::<T>()];
    let n = bytes.len().min(buf.len());
    buf[..n].copy_from_slice(&bytes[..n]);
    // SAFETY: `buf` holds `size_of::<T>()` initialised bytes and every bit pattern is a
    // valid `T` (see the layout assertions); `read_unaligned` needs no alignment.
    unsafe { std::ptr::read_unaligned(buf.as_ptr().cast::<T>()) }
}

/// The bytes of `values`, as [`from_bytes`] reads them back (the wire types have no
/// implicit padding, so every byte is initialised).
pub fn as_bytes<T: AnyBitPattern>(values: &[T]) -> &[u8] {
    // SAFETY: `values` is `size_of_val(values)` initialised bytes (no implicit padding, see
    // the layout assertions), and `u8` needs no alignment.
    unsafe { std::slice::from_raw_parts(values.as_ptr().cast::<u8>(), size_of_val(values)) }
}

/// A broadcast a reader may use in a fleet of `robots`: a sender and heard ids in the
/// fleet, a count within capacity, finite ranges, a follow flag of 0 or 1, a Follow
/// chain whose root is in the fleet and which is the sender's own exactly at 0 hops
/// (fewer hops than robots), and a compass heading in `[0, 2π)`.
pub fn broadcast_ok(b: &Broadcast, robots: u32) -> bool {
    b.sender < robots
        && b.len <= CAP
        && b.root < robots
        && b.hops < robots
        && (b.hops == 0) == (b.root == b.sender)
        && b.heading.is_finite()
        && b.heading >= 0.0
        && b.heading < std::f64::consts::TAU
        && b.entries[..b.len.min(CAP) as usize]
            .iter()
            .all(|e| e.id < robots && e.range.is_finite() && e.follow <= 1)
}

/// A frame a robot bound to robot id `bound` may use in a fleet of `robots`.
pub fn frame_ok(f: &Frame, bound: u32, robots: u32) -> bool {
    f.robot == bound
        && f.compass.is_finite()
        && f.neighbour_count <= CAP
        && f.broadcast_count <= CAP
        && f.neighbours[..f.neighbour_count as usize].iter().all(|n| {
            n.id < robots
                && n.range.is_finite()
                && n.bearing_sector < BOM_SECTORS
                && n.orientation_sector < BOM_SECTORS
        })
        && f.broadcasts[..f.broadcast_count as usize]
            .iter()
            .all(|b| broadcast_ok(b, robots))
}

/// An action the medium may apply from the service bound to robot `bound`, in a fleet of
/// `robots`.
pub fn action_ok(a: &Action, bound: u32, robots: u32) -> bool {
    a.robot == bound
        && a.broadcast.sender == bound
        && bound < robots
        && a.kind <= 1
        && a.state <= 3
        && a.heading.is_finite()
        && broadcast_ok(&a.broadcast, robots)
}

/// A robot's truth the supervisor may use: finite pose, known state, alive 0 or 1.
pub fn truth_ok(t: &RobotTruth) -> bool {
    t.x.is_finite() && t.y.is_finite() && t.heading.is_finite() && t.state <= 3 && t.alive <= 1
}

/// Uses every accessor of `f`; none may panic or read past capacity, whatever the counts
/// say. Panics if one does.
pub fn assert_frame_accessors_in_bounds(f: &Frame) {
    assert_eq!(
        f.neighbours().len(),
        (f.neighbour_count as usize).min(MAX_NEIGHBOURS)
    );
    assert_eq!(
        f.broadcasts().len(),
        (f.broadcast_count as usize).min(MAX_NEIGHBOURS)
    );
    for b in f.broadcasts().iter().chain(&f.broadcasts) {
        assert_eq!(b.entries().len(), (b.len as usize).min(MAX_NEIGHBOURS));
    }
    let _ = f.is_stop();
}

/// Uses every accessor of `a`, as [`assert_frame_accessors_in_bounds`] does for a frame.
pub fn assert_action_accessors_in_bounds(a: &Action) {
    assert_eq!(
        a.broadcast.entries().len(),
        (a.broadcast.len as usize).min(MAX_NEIGHBOURS)
    );
    let _ = (a.kind(), a.robot_state());
}
