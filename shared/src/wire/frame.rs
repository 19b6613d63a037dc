//! Medium → robot: one sensor frame per tick, holding only what the robot can sense and hear.

use super::sample::{check_count, check_finite, check_id, InvalidSample, MAX_NEIGHBOURS};
use crate::geometry::BOM_SECTORS;
use crate::ids::RobotId;
use iceoryx2::prelude::ZeroCopySend;
use std::f64::consts::TAU;

/// Set in [`Frame::flags`] when the run is over and the robot should exit.
pub const FRAME_STOP: u32 = 1;

/// One neighbour as the robot's sensors report it: no coordinates, only what an IR range
/// sensor and a BOM ring measure, relative to the robot's own body.
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("swarm::Neighbour")]
#[repr(C)]
pub struct Neighbour {
    /// The neighbour's id (from its IR/radio signature).
    pub id: u32,
    /// BOM sector `0..16` of the neighbour's bearing, relative to this robot's heading.
    pub bearing_sector: u8,
    /// BOM sector `0..16` of the neighbour's heading, relative to this robot's heading.
    pub orientation_sector: u8,
    /// Explicit padding.
    pub _pad: [u8; 2],
    /// Measured range, with the run's noise model applied.
    pub range: f64,
}

impl Neighbour {
    /// A zeroed entry.
    pub const EMPTY: Self = Self {
        id: 0,
        bearing_sector: 0,
        orientation_sector: 0,
        _pad: [0; 2],
        range: 0.0,
    };
}

/// One entry of a neighbour's radio broadcast: a robot it senses and the range it measured.
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("swarm::HeardNeighbour")]
#[repr(C)]
pub struct HeardNeighbour {
    /// Id of the robot the sender senses.
    pub id: u32,
    /// 1 when the sender asks this robot to follow it (bridge avoidance, thesis §5.3).
    pub follow: u8,
    /// Explicit padding.
    pub _pad: [u8; 3],
    /// The sender's measured range to it.
    pub range: f64,
}

impl HeardNeighbour {
    /// A zeroed entry.
    pub const EMPTY: Self = Self {
        id: 0,
        follow: 0,
        _pad: [0; 3],
        range: 0.0,
    };
}

/// A robot's radio broadcast: its 1-hop neighbour list with ranges (thesis §5.4), any
/// Follow signals (§5.3), and what a follower needs to adopt the sender's direction: the
/// sender's own compass heading and the chain of Follows it belongs to.
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("swarm::Broadcast")]
#[repr(C)]
pub struct Broadcast {
    /// Who sent it.
    pub sender: u32,
    /// Number of valid entries.
    pub len: u32,
    /// The robot at the head of the Follow chain the sender is in: the sender itself when
    /// it follows nobody. A robot id, `< robots`.
    pub root: u32,
    /// Follows between the sender and `root`: 0 exactly when `root == sender`, and fewer
    /// than the fleet size (a longer chain would have to visit a robot twice).
    pub hops: u32,
    /// The sender's heading for the step this broadcast was sent with: its compass
    /// heading when the broadcast is heard (§5.3: a follower changes "its angle to the
    /// same as the bridged robot"). Radians in `[0, 2π)`, East 0, counter-clockwise.
    pub heading: f64,
    /// The entries; only the first `len` count.
    pub entries: [HeardNeighbour; MAX_NEIGHBOURS],
}

impl Broadcast {
    /// An empty broadcast from `sender`: heading 0, the head of its own chain.
    pub const fn empty(sender: RobotId) -> Self {
        Self {
            sender,
            len: 0,
            root: sender,
            hops: 0,
            heading: 0.0,
            entries: [HeardNeighbour::EMPTY; MAX_NEIGHBOURS],
        }
    }

    /// Copies the header (sender, count, chain, heading) and the valid entries of `src`,
    /// nothing past its count.
    pub fn copy_valid_from(&mut self, src: &Broadcast) {
        let e = src.entries();
        self.sender = src.sender;
        self.len = e.len() as u32;
        self.root = src.root;
        self.hops = src.hops;
        self.heading = src.heading;
        self.entries[..e.len()].copy_from_slice(e);
    }

    /// The valid entries (clamped to capacity, so a bad `len` never reads out of bounds).
    pub fn entries(&self) -> &[HeardNeighbour] {
        &self.entries[..(self.len as usize).min(MAX_NEIGHBOURS)]
    }

    /// Appends an entry; returns false when full.
    pub fn push(&mut self, entry: HeardNeighbour) -> bool {
        let n = self.len as usize;
        if n >= MAX_NEIGHBOURS {
            return false;
        }
        self.entries[n] = entry;
        self.len += 1;
        true
    }

    /// Checks ids, count, chain and numbers.
    pub fn validate(&self, robots: u32) -> Result<(), InvalidSample> {
        check_id(self.sender, robots, "broadcast.sender")?;
        check_count(self.len, "broadcast.len")?;
        check_id(self.root, robots, "broadcast.root")?;
        if self.hops >= robots || (self.hops == 0) != (self.root == self.sender) {
            return Err(InvalidSample::BadChain {
                root: self.root,
                hops: self.hops,
            });
        }
        check_finite(self.heading, "broadcast.heading")?;
        if !(0.0..TAU).contains(&self.heading) {
            return Err(InvalidSample::OutOfRange("broadcast.heading"));
        }
        for e in self.entries() {
            check_id(e.id, robots, "broadcast.entries.id")?;
            check_finite(e.range, "broadcast.entries.range")?;
            if e.follow > 1 {
                return Err(InvalidSample::UnknownCode {
                    field: "broadcast.entries.follow",
                    code: e.follow,
                });
            }
        }
        Ok(())
    }
}

/// Everything one robot senses and hears at one tick.
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("swarm::Frame")]
#[repr(C)]
pub struct Frame {
    /// The tick this frame was sensed at.
    pub tick: u64,
    /// Run-clock time (ns) the medium sent it.
    pub sent_at_ns: u64,
    /// The robot it is for.
    pub robot: u32,
    /// [`FRAME_STOP`] and future flags.
    pub flags: u32,
    /// The robot's own heading from its compass, radians (East 0, counter-clockwise). The
    /// grid rules (Table 2) and the control input need it; it is not a position.
    pub compass: f64,
    /// Number of valid [`Frame::neighbours`].
    pub neighbour_count: u32,
    /// Number of valid [`Frame::broadcasts`].
    pub broadcast_count: u32,
    /// Sensed neighbours, nearest first.
    pub neighbours: [Neighbour; MAX_NEIGHBOURS],
    /// Broadcasts heard from in-range neighbours (sent at the previous tick).
    pub broadcasts: [Broadcast; MAX_NEIGHBOURS],
}

impl Default for Frame {
    fn default() -> Self {
        Self::empty(0, 0)
    }
}

impl Frame {
    /// An empty frame for `robot` at `tick`.
    pub fn empty(robot: RobotId, tick: u64) -> Self {
        Self {
            tick,
            sent_at_ns: 0,
            robot,
            flags: 0,
            compass: 0.0,
            neighbour_count: 0,
            broadcast_count: 0,
            neighbours: [Neighbour::EMPTY; MAX_NEIGHBOURS],
            broadcasts: [Broadcast::empty(0); MAX_NEIGHBOURS],
        }
    }

    /// The valid neighbours (clamped to capacity).
    pub fn neighbours(&self) -> &[Neighbour] {
        &self.neighbours[..(self.neighbour_count as usize).min(MAX_NEIGHBOURS)]
    }

    /// The valid broadcasts (clamped to capacity).
    pub fn broadcasts(&self) -> &[Broadcast] {
        &self.broadcasts[..(self.broadcast_count as usize).min(MAX_NEIGHBOURS)]
    }

    /// An empty frame on the heap whose pages the allocator may leave untouched (all
    /// zeros, as fresh memory is): with [`Frame::copy_valid_from`] a copy touches only
    /// the valid part. 100,000 full copies on a first tick were 1.7 GB of page faults.
    pub fn boxed_zeroed() -> Box<Frame> {
        // SAFETY: every field is an integer, an f64 or a byte array (layout asserted in
        // the wire proptests), so all-zero bytes are a valid `Frame`.
        unsafe { Box::<Frame>::new_zeroed().assume_init() }
    }

    /// Copies `src`'s header and valid entries, and nothing past its counts (a whole
    /// frame is 17 KB, its valid part usually a few hundred bytes). Counts are clamped.
    pub fn copy_valid_from(&mut self, src: &Frame) {
        self.tick = src.tick;
        self.sent_at_ns = src.sent_at_ns;
        self.robot = src.robot;
        self.flags = src.flags;
        self.compass = src.compass;
        let n = src.neighbours();
        self.neighbour_count = n.len() as u32;
        self.neighbours[..n.len()].copy_from_slice(n);
        let b = src.broadcasts();
        self.broadcast_count = b.len() as u32;
        for (d, b) in self.broadcasts.iter_mut().zip(b) {
            d.copy_valid_from(b);
        }
    }

    /// Whether the medium asks the robot to stop.
    pub fn is_stop(&self) -> bool {
        self.flags & FRAME_STOP != 0
    }

    /// Checks a received frame before a controller sees it.
    pub fn validate(&self, bound: RobotId, robots: u32) -> Result<(), InvalidSample> {
        if self.robot != bound {
            return Err(InvalidSample::WrongSender {
                claimed: self.robot,
                bound,
            });
        }
        check_finite(self.compass, "frame.compass")?;
        check_count(self.neighbour_count, "frame.neighbour_count")?;
        check_count(self.broadcast_count, "frame.broadcast_count")?;
        for n in self.neighbours() {
            check_id(n.id, robots, "frame.neighbours.id")?;
            check_finite(n.range, "frame.neighbours.range")?;
            for (field, code) in [
                ("frame.neighbours.bearing_sector", n.bearing_sector),
                ("frame.neighbours.orientation_sector", n.orientation_sector),
            ] {
                if code >= BOM_SECTORS {
                    return Err(InvalidSample::UnknownCode { field, code });
                }
            }
        }
        for b in self.broadcasts() {
            b.validate(robots)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_frame_claiming_too_many_neighbours_is_rejected_and_never_read_past_capacity() {
        let mut f = Frame::empty(3, 1);
        f.neighbour_count = 1000;
        assert_eq!(f.neighbours().len(), MAX_NEIGHBOURS);
        assert!(matches!(
            f.validate(3, 8),
            Err(InvalidSample::OverCapacity { .. })
        ));
    }

    #[test]
    fn a_broadcast_heading_outside_its_range_or_an_impossible_chain_is_rejected() {
        let mut b = Broadcast::empty(2);
        assert_eq!(b.validate(4), Ok(()));
        b.heading = 6.0;
        assert_eq!(b.validate(4), Ok(()));
        for bad in [f64::NAN, f64::INFINITY] {
            b.heading = bad;
            assert_eq!(
                b.validate(4),
                Err(InvalidSample::NotFinite("broadcast.heading"))
            );
        }
        for bad in [-0.1, std::f64::consts::TAU, 7.0] {
            b.heading = bad;
            assert_eq!(
                b.validate(4),
                Err(InvalidSample::OutOfRange("broadcast.heading"))
            );
        }
        b.heading = 1.0;
        // A follower names another root and at least one hop, fewer hops than robots.
        for (root, hops, ok) in [
            (3, 1, true),
            (3, 3, true),
            (3, 4, false),
            (3, 0, false),
            (2, 1, false),
            (2, 0, true),
        ] {
            (b.root, b.hops) = (root, hops);
            assert_eq!(b.validate(4).is_ok(), ok, "root {root} hops {hops}");
        }
        b.root = 4;
        assert!(matches!(
            b.validate(4),
            Err(InvalidSample::IdOutOfRange {
                field: "broadcast.root",
                ..
            })
        ));
    }

    #[test]
    fn copying_a_broadcast_keeps_its_heading_and_chain() {
        let mut b = Broadcast::empty(1);
        (b.root, b.hops, b.heading) = (3, 2, 0.5);
        b.push(HeardNeighbour {
            id: 0,
            range: 0.9,
            ..HeardNeighbour::EMPTY
        });
        let mut c = Broadcast::empty(0);
        c.copy_valid_from(&b);
        assert_eq!(c, b);
    }

    #[test]
    fn a_frame_with_nan_range_or_foreign_id_is_rejected() {
        let mut f = Frame::empty(3, 1);
        f.neighbour_count = 1;
        f.neighbours[0] = Neighbour {
            id: 2,
            range: f64::NAN,
            ..Neighbour::EMPTY
        };
        assert_eq!(
            f.validate(3, 8),
            Err(InvalidSample::NotFinite("frame.neighbours.range"))
        );
        f.neighbours[0].range = 0.5;
        assert_eq!(f.validate(3, 8), Ok(()));
        f.neighbours[0].id = 99;
        assert!(matches!(
            f.validate(3, 8),
            Err(InvalidSample::IdOutOfRange { .. })
        ));
        assert!(matches!(
            Frame::empty(4, 1).validate(3, 8),
            Err(InvalidSample::WrongSender { .. })
        ));
    }
}
