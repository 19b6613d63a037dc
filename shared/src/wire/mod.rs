//! Messages that cross shared memory, one file per family.
//!
//! All are `#[repr(C)]`, fixed-size, pointer-free and [`ZeroCopySend`] with an explicit
//! type name, so processes built separately agree on the layout. A reader never trusts
//! one: every family has a `validate` that checks numbers are finite, ids in range,
//! counts within capacity and ticks as expected ([`InvalidSample`]). [`invariants`] states
//! what they check a second time, as the oracle the property tests and the fuzz target
//! test them against.
//!
//! [`ZeroCopySend`]: iceoryx2::prelude::ZeroCopySend

mod action;
mod frame;
pub mod invariants;
#[cfg(test)]
mod proptests;
mod sample;
mod snapshot;

pub use action::{Action, ActionKind};
pub use frame::{Broadcast, Frame, HeardNeighbour, Neighbour, FRAME_STOP};
pub use sample::{InvalidSample, RobotState, MAX_NEIGHBOURS};
pub use snapshot::{RobotTruth, SnapshotHeader};
