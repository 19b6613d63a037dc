//! What a controller reads of one tick: a [`Frame`], or anything that holds the same
//! readings — in one process, the medium's own buffers read in place, so that no 17 KB
//! frame is filled per robot-tick (rule 1 holds: only what the robot senses and hears).

use shared::wire::{Broadcast, Frame, Neighbour, MAX_NEIGHBOURS};

/// One tick's readings of one robot, as a [`Frame`] holds them.
pub trait Senses {
    /// The robot they are for.
    fn robot(&self) -> u32;
    /// The tick they were sensed at.
    fn tick(&self) -> u64;
    /// The robot's compass heading.
    fn compass(&self) -> f64;
    /// Sensed neighbours, nearest first.
    fn neighbours(&self) -> &[Neighbour];
    /// Number of broadcasts heard.
    fn heard(&self) -> usize;
    /// The `k`-th broadcast heard (`k < heard()`), in a frame's order.
    fn broadcast(&self, k: usize) -> &Broadcast;
}

impl Senses for Frame {
    fn robot(&self) -> u32 {
        self.robot
    }
    fn tick(&self) -> u64 {
        self.tick
    }
    fn compass(&self) -> f64 {
        self.compass
    }
    fn neighbours(&self) -> &[Neighbour] {
        Frame::neighbours(self)
    }
    fn heard(&self) -> usize {
        self.broadcasts().len()
    }
    fn broadcast(&self, k: usize) -> &Broadcast {
        &self.broadcasts()[k]
    }
}

/// The broadcasts `senses` heard, in order.
pub fn broadcasts<S: Senses + ?Sized>(senses: &S) -> impl Iterator<Item = &Broadcast> + Clone {
    (0..senses.heard()).map(move |k| senses.broadcast(k))
}

/// Writes `senses` into `frame` as the medium would have sensed it: header, neighbours
/// and broadcasts (only the valid entries), no send time, no flags.
pub fn fill_frame<S: Senses + ?Sized>(senses: &S, frame: &mut Frame) {
    let ns = senses.neighbours();
    let kept = ns.len().min(MAX_NEIGHBOURS);
    frame.tick = senses.tick();
    frame.sent_at_ns = 0;
    frame.robot = senses.robot();
    frame.flags = 0;
    frame.compass = senses.compass();
    frame.neighbour_count = kept as u32;
    frame.neighbours[..kept].copy_from_slice(&ns[..kept]);
    let heard = senses.heard().min(MAX_NEIGHBOURS);
    for (k, slot) in frame.broadcasts[..heard].iter_mut().enumerate() {
        slot.copy_valid_from(senses.broadcast(k));
    }
    frame.broadcast_count = heard as u32;
}
