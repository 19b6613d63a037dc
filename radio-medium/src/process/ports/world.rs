//! The world of a lockstep tick, as the medium hands it to its port workers.
//!
//! With port workers the medium does not sense: once per tick it publishes every robot's
//! truth and the broadcast it sent with its last action on `port/world` (one sample that
//! every worker reads in place), and each worker senses its own robots' frames straight
//! into their services ([`crate::Sensing`], the code the medium runs for a small fleet).
//! A frame is then written once instead of twice, and the sensing of a tick is spread
//! over the workers instead of done by the medium alone. The service has one publisher
//! (the medium) and one subscriber per worker, so no robot can read it (rule 1).

use crate::WorldView;
use iceoryx2::prelude::*;
use shared::wire::{Broadcast, RobotTruth};

/// Name of the service.
pub const SERVICE: &str = "port/world";

/// One robot's part of the world of a tick.
#[derive(Clone, Copy, Debug, ZeroCopySend)]
#[type_name("swarm::WorldEntry")]
#[repr(C)]
pub struct Entry {
    /// Its truth at the tick.
    pub truth: RobotTruth,
    /// 1 when `broadcast` holds what it sent with its last action (heard at this tick).
    pub heard: u32,
    /// Explicit padding.
    pub _pad: u32,
    /// Header and valid entries only; nothing past its count is written.
    pub broadcast: Broadcast,
}

/// User header of a world sample.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("swarm::WorldHeader")]
#[repr(C)]
pub struct Header {
    /// The tick whose frames the workers sense from it.
    pub tick: u64,
}

/// A world sample read in place, robot `i` the `i`-th entry.
pub struct View<'a>(pub &'a [Entry]);

impl WorldView for View<'_> {
    fn truth(&self, id: u32) -> &RobotTruth {
        &self.0[id as usize].truth
    }

    fn in_flight(&self, id: u32) -> Option<&Broadcast> {
        let e = self.0.get(id as usize)?;
        (e.heard == 1).then_some(&e.broadcast)
    }
}

/// Writes robot `i`'s entry from `truth` and `in_flight` (only the broadcast's valid
/// entries: most of its 536 bytes are unused).
pub fn write_entry(e: &mut Entry, truth: &RobotTruth, in_flight: Option<&Broadcast>) {
    e.truth = *truth;
    match in_flight {
        Some(b) => {
            e.heard = 1;
            e.broadcast.copy_valid_from(b);
        }
        None => e.heard = 0,
    }
}

const _: () = assert!(std::mem::size_of::<Entry>() == 32 + 8 + std::mem::size_of::<Broadcast>());
