//! Between the run's types and a recording's records: an event kind's code, the snapshot
//! counters a tick keeps (with their stable tags) and a tick's world hash. The writer
//! ([`super::Recording`]) and both readers ([`super::reader`], [`super::source`]) use it.

use super::format::{EventRecord, FrameError, TickMeta};
use crate::observe::events::{Event, EventKind};
use shared::wire::{RobotTruth, SnapshotHeader};

/// The code an event kind has in a recording.
pub fn event_code(k: EventKind) -> u8 {
    match k {
        EventKind::Kill => 1,
        EventKind::Pause => 2,
        EventKind::Resume => 3,
        EventKind::Respawn => 4,
        EventKind::Death => 5,
        EventKind::RestartLimit => 6,
        EventKind::MediumDeath => 7,
        EventKind::ControllerError => 8,
        EventKind::Mute => 9,
        EventKind::Deaf => 10,
        EventKind::Partition => 11,
        EventKind::FaultEnd => 12,
        EventKind::SensorBias => 13,
        EventKind::SensorFreeze => 14,
        EventKind::ClockStep => 15,
    }
}

fn event_kind(code: u8) -> Option<EventKind> {
    Some(match code {
        1 => EventKind::Kill,
        2 => EventKind::Pause,
        3 => EventKind::Resume,
        4 => EventKind::Respawn,
        5 => EventKind::Death,
        6 => EventKind::RestartLimit,
        7 => EventKind::MediumDeath,
        8 => EventKind::ControllerError,
        9 => EventKind::Mute,
        10 => EventKind::Deaf,
        11 => EventKind::Partition,
        12 => EventKind::FaultEnd,
        13 => EventKind::SensorBias,
        14 => EventKind::SensorFreeze,
        15 => EventKind::ClockStep,
        _ => return None,
    })
}

pub(crate) fn event_from_record(tick: u64, r: &EventRecord) -> Result<Event, FrameError> {
    Ok(Event {
        tick,
        wall_seconds: r.wall_seconds,
        robot: r.robot,
        kind: event_kind(r.kind)
            .ok_or_else(|| FrameError::Corrupt(format!("unknown event kind {}", r.kind)))?,
        cause: r.cause.clone(),
    })
}

/// Declares the snapshot counters a recording keeps, with their stable tags (never reuse
/// or renumber a tag; add new counters with new tags).
macro_rules! counters {
    ($($tag:literal => $field:ident: $t:ty),* $(,)?) => {
        /// (tag, field) of every `SnapshotHeader` counter a recording keeps.
        pub const COUNTERS: &[(u8, &str)] = &[$(($tag, stringify!($field))),*];

        pub(super) fn meta_from_header(h: &SnapshotHeader, wall_ns: u64, n: usize) -> TickMeta {
            let mut counters = vec![];
            $(
                if h.$field != 0 {
                    counters.push(($tag, u64::from(h.$field)));
                }
            )*
            TickMeta { wall_ns, n: n as u32, counters }
        }

        pub(crate) fn header_from_meta(tick: u64, m: &TickMeta) -> Result<SnapshotHeader, FrameError> {
            let mut h = SnapshotHeader { tick, ..Default::default() };
            for &(tag, v) in &m.counters {
                match tag {
                    $(
                        $tag => {
                            h.$field = <$t>::try_from(v).map_err(|_| {
                                FrameError::Corrupt(format!("counter {} = {v} out of range", stringify!($field)))
                            })?
                        }
                    )*
                    _ => {} // written by a newer program: not ours to show
                }
            }
            Ok(h)
        }
    };
}

counters! {
    1 => step_wall_ns: u64,
    2 => published_at_ns: u64,
    3 => robots: u32,
    4 => live: u32,
    5 => deadline_misses: u32,
    6 => invalid_samples: u32,
    7 => frames_sent: u32,
    8 => actions_received: u32,
    9 => truncated_neighbours: u32,
    10 => last: u32,
    11 => aoi_p50_us: u32,
    12 => aoi_p99_us: u32,
    13 => latency_p50_us: u32,
    14 => latency_p99_us: u32,
    15 => dropped_frames: u32,
    16 => dropped_broadcasts: u32,
    17 => foreign_ports: u32,
    18 => foreign_samples: u32,
    19 => delayed_broadcasts: u32,
    20 => held_broadcasts: u32,
}

/// The tag of a tick's world hash ([`world_hash`]) among its counters (outside
/// [`COUNTERS`]: it is no `SnapshotHeader` field; older readers ignore it).
pub const WORLD_HASH_TAG: u8 = 200;

/// A hash of one tick's world: FNV-1a over every robot's x, y, heading bits, state and
/// alive flag, in id order. Equal worlds hash equal on every machine; `supervisor verify`
/// compares a rerun's with a recording's.
pub fn world_hash(truth: &[RobotTruth]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |bytes: &[u8]| {
        for &b in bytes {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    };
    for t in truth {
        eat(&t.x.to_bits().to_le_bytes());
        eat(&t.y.to_bits().to_le_bytes());
        eat(&t.heading.to_bits().to_le_bytes());
        eat(&[t.state, t.alive]);
    }
    h
}

/// The world hash a tick's counters carry, if they do.
pub(crate) fn hash_from_meta(m: &TickMeta) -> Option<u64> {
    m.counters
        .iter()
        .find(|&&(tag, _)| tag == WORLD_HASH_TAG)
        .map(|&(_, v)| v)
}
