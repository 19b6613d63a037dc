//! Bytes → `Frame` / `Action` / `RobotTruth` → `validate` and every accessor: nothing may
//! panic or read out of bounds, and the validators accept exactly the samples that hold
//! the invariants a reader relies on (finite numbers, ids < robots, counts <= capacity,
//! known codes, the right sender), as `shared::wire::invariants` states them (the
//! property tests use the same statement).
//!
//! The first byte picks the type and how the rest is read: raw (`read_unaligned` of the
//! whole struct, zero-filled when short) or field by field from a compact encoding that
//! reaches valid samples easily (small counts and ids), with floats taken raw so NaNs and
//! infinities come up.
#![no_main]

use libfuzzer_sys::fuzz_target;
use shared::wire::invariants::{
    action_ok, assert_action_accessors_in_bounds, assert_frame_accessors_in_bounds, frame_ok,
    from_bytes, truth_ok,
};
use shared::wire::{Action, Broadcast, Frame, HeardNeighbour, Neighbour, RobotState, RobotTruth};

/// Reads fields from the input, then zeros when it runs out.
struct Bytes<'a>(&'a [u8]);

impl Bytes<'_> {
    fn take<const N: usize>(&mut self) -> [u8; N] {
        let mut out = [0u8; N];
        let n = self.0.len().min(N);
        out[..n].copy_from_slice(&self.0[..n]);
        self.0 = &self.0[n..];
        out
    }
    fn u8(&mut self) -> u8 {
        self.take::<1>()[0]
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.take())
    }
    fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.take())
    }
    fn f64(&mut self) -> f64 {
        f64::from_le_bytes(self.take())
    }
    /// A small number most of the time (below 40, around the capacity), any u32 else.
    fn small(&mut self) -> u32 {
        match self.u8() {
            b @ 0..=239 => u32::from(b) % 40,
            _ => self.u32(),
        }
    }
    /// A float: a small finite one most of the time, the raw bits else.
    fn real(&mut self) -> f64 {
        match self.u8() {
            b @ 0..=223 => f64::from(b) / 16.0 - 7.0,
            _ => self.f64(),
        }
    }
}

fn broadcast(b: &mut Bytes, sender: Option<u32>) -> Broadcast {
    let mut out = Broadcast::empty(sender.unwrap_or_else(|| b.small()));
    // The Follow chain and heading: mostly the sender's own, sometimes anything.
    if b.u8() % 4 == 0 {
        out.root = b.small();
        out.hops = b.small();
    }
    if b.u8() % 4 == 0 {
        out.heading = b.real();
    }
    let live = (b.u8() % 6) as usize;
    for e in out.entries.iter_mut().take(live) {
        *e = HeardNeighbour {
            id: b.small(),
            follow: b.u8() % 3,
            _pad: [0; 3],
            range: b.real(),
        };
    }
    // Past the live entries: junk a careless reader would trip on.
    for e in out.entries.iter_mut().skip(live) {
        *e = HeardNeighbour {
            id: u32::MAX,
            follow: 255,
            _pad: [0xAA; 3],
            range: f64::NAN,
        };
    }
    out.len = if b.u8() < 200 { live as u32 } else { b.small() };
    out
}

fn structured_frame(b: &mut Bytes) -> Frame {
    let mut f = Frame::empty(b.small(), b.u64());
    f.flags = b.u32();
    f.compass = b.real();
    let live = (b.u8() % 6) as usize;
    for n in f.neighbours.iter_mut().take(live) {
        *n = Neighbour {
            id: b.small(),
            bearing_sector: b.u8() % 18,
            orientation_sector: b.u8() % 18,
            _pad: [0; 2],
            range: b.real(),
        };
    }
    for n in f.neighbours.iter_mut().skip(live) {
        *n = Neighbour {
            id: u32::MAX,
            bearing_sector: 255,
            orientation_sector: 255,
            _pad: [0xAA; 2],
            range: f64::NAN,
        };
    }
    f.neighbour_count = if b.u8() < 200 { live as u32 } else { b.small() };
    let heard = (b.u8() % 4) as usize;
    for x in f.broadcasts.iter_mut().take(heard) {
        *x = broadcast(b, None);
    }
    f.broadcast_count = if b.u8() < 200 {
        heard as u32
    } else {
        b.small()
    };
    f
}

fn structured_action(b: &mut Bytes) -> Action {
    let robot = b.small();
    let mut a = Action::new(robot, b.u64(), b.real(), RobotState::Forward);
    a.kind = b.u8() % 3;
    a.state = b.u8() % 5;
    let sender = if b.u8() < 200 { Some(robot) } else { None };
    a.broadcast = broadcast(b, sender);
    a
}

fn check_frame(f: &Frame, bound: u32, robots: u32) {
    assert_frame_accessors_in_bounds(f);
    let verdict = f.validate(bound, robots);
    assert_eq!(
        verdict.is_ok(),
        frame_ok(f, bound, robots),
        "{verdict:?} for {f:?}"
    );
    if let Err(e) = verdict {
        let _ = e.to_string();
    }
}

fn check_action(a: &Action, bound: u32, robots: u32) {
    assert_action_accessors_in_bounds(a);
    let verdict = a.validate(bound, robots);
    assert_eq!(
        verdict.is_ok(),
        action_ok(a, bound, robots),
        "{verdict:?} for {a:?}"
    );
    if verdict.is_ok() {
        assert_eq!(a.robot_state() as u8, a.state);
        assert!(a.kind().is_some());
    }
}

fn check_truth(t: &RobotTruth) {
    let verdict = t.validate();
    assert_eq!(verdict.is_ok(), truth_ok(t), "{verdict:?} for {t:?}");
}

fuzz_target!(|data: &[u8]| {
    let mut b = Bytes(data);
    let mode = b.u8();
    // The fleet size and the robot the service is bound to; usually the sample's own.
    let robots = b.small();
    let bound = if b.u8() < 200 { None } else { Some(b.small()) };
    let rest = b.0;
    match mode % 5 {
        0 => {
            let f: Frame = from_bytes(rest);
            check_frame(&f, bound.unwrap_or(f.robot), robots);
        }
        1 => {
            let a: Action = from_bytes(rest);
            check_action(&a, bound.unwrap_or(a.robot), robots);
        }
        2 => check_truth(&from_bytes(rest)),
        3 => {
            let f = structured_frame(&mut b);
            check_frame(&f, bound.unwrap_or(f.robot), robots);
        }
        _ => {
            let a = structured_action(&mut b);
            check_action(&a, bound.unwrap_or(a.robot), robots);
        }
    }
});
