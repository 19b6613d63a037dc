//! Faults that last, as spans: each pause, mute, deaf, partition, sensor bias or freeze from the
//! event that started it to the event that ended it, for the pictures of a run (the
//! browser view's chart and timeline). Computed from the event log alone, so a live run
//! and its recording give the same spans.

use super::events::{Event, EventKind};
use serde::Serialize;
use std::collections::{HashMap, VecDeque};

/// One fault over a span of ticks.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct FaultSpan {
    /// The starting event's kind (`pause`, `mute`, `partition`, ...).
    pub kind: &'static str,
    /// The robot it hit; `None` for a partition.
    pub robot: Option<u32>,
    /// The tick it was applied after.
    pub from: u64,
    /// The tick it ended at; `None` while it has not (or the run ended first).
    pub to: Option<u64>,
}

/// The event that ends a fault of `kind`, if a fault of that kind lasts.
fn ended_by(kind: EventKind) -> Option<EventKind> {
    match kind {
        EventKind::Pause => Some(EventKind::Resume),
        EventKind::Mute
        | EventKind::Deaf
        | EventKind::Partition
        | EventKind::SensorBias
        | EventKind::SensorFreeze => Some(EventKind::FaultEnd),
        EventKind::Kill
        | EventKind::Resume
        | EventKind::Respawn
        | EventKind::Death
        | EventKind::RestartLimit
        | EventKind::MediumDeath
        | EventKind::ControllerError
        | EventKind::FaultEnd
        | EventKind::ClockStep => None,
    }
}

/// What an open span waits for: its robot, the kind of event that ends it and its own
/// kind's name (a `fault-end` names the kind it ends in its cause; a resume ends a pause).
type Awaited = (Option<u32>, EventKind, String);

/// The key an end event `e` closes, if it closes any.
fn closes(e: &Event) -> Option<Awaited> {
    let name = match e.kind {
        EventKind::Resume => EventKind::Pause.name().to_string(),
        EventKind::FaultEnd => e.cause.clone(),
        _ => return None,
    };
    Some((e.robot, e.kind, name))
}

/// The spans of `events`, in the order they started. An end event closes the earliest
/// open span it can end; one that ends none is ignored (the log may start mid-run). Open
/// spans are found by key, so a long log (a chaos run's) costs one pass.
pub fn spans(events: &[Event]) -> Vec<FaultSpan> {
    let mut out: Vec<FaultSpan> = Vec::new();
    let mut open: HashMap<Awaited, VecDeque<usize>> = HashMap::new();
    for e in events {
        if let Some(by) = ended_by(e.kind) {
            let key = (e.robot, by, e.kind.name().to_string());
            open.entry(key).or_default().push_back(out.len());
            out.push(FaultSpan {
                kind: e.kind.name(),
                robot: e.robot,
                from: e.tick,
                to: None,
            });
        } else if let Some(i) = closes(e).and_then(|k| open.get_mut(&k)?.pop_front()) {
            out[i].to = Some(e.tick);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ev(tick: u64, robot: Option<u32>, kind: EventKind, cause: &str) -> Event {
        Event {
            tick,
            wall_seconds: 0.0,
            robot,
            kind,
            cause: cause.into(),
        }
    }

    #[test]
    fn each_lasting_fault_runs_from_its_start_to_its_own_end() {
        let events = [
            ev(10, None, EventKind::Partition, "schedule, x = 0, 20 ticks"),
            ev(12, Some(3), EventKind::Mute, "schedule, 5 ticks"),
            ev(12, Some(4), EventKind::Mute, "schedule, 8 ticks"),
            ev(14, Some(7), EventKind::Pause, "schedule, 2 ticks"),
            ev(15, Some(9), EventKind::Kill, "schedule"),
            ev(16, Some(7), EventKind::Resume, "schedule"),
            ev(17, Some(3), EventKind::FaultEnd, "mute"),
            ev(20, Some(4), EventKind::FaultEnd, "mute"),
            ev(30, None, EventKind::FaultEnd, "partition"),
            ev(31, Some(5), EventKind::Deaf, "schedule, 50 ticks"),
        ];
        let got: Vec<_> = spans(&events)
            .into_iter()
            .map(|s| (s.kind, s.robot, s.from, s.to))
            .collect();
        assert_eq!(
            got,
            [
                ("partition", None, 10, Some(30)),
                ("mute", Some(3), 12, Some(17)),
                ("mute", Some(4), 12, Some(20)),
                ("pause", Some(7), 14, Some(16)),
                ("deaf", Some(5), 31, None),
            ]
        );
    }

    #[test]
    fn an_end_of_another_kind_or_robot_closes_nothing() {
        let events = [
            ev(1, Some(2), EventKind::Deaf, "schedule, 9 ticks"),
            ev(3, Some(2), EventKind::FaultEnd, "mute"),
            ev(4, Some(1), EventKind::FaultEnd, "deaf"),
            ev(5, Some(2), EventKind::Resume, "schedule"),
        ];
        assert_eq!(spans(&events)[0].to, None);
        assert_eq!(spans(&events).len(), 1);
    }
}
