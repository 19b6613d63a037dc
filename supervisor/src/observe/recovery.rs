//! How the swarm recovered from each fault of a run: `summary.json`'s `recovery` array.
//!
//! A fault is the kills, pauses, respawns, mutes, deafs or partitions of one tick and
//! one cause in the event log.
//! The swarm is *whole* at a tick when it is one sub-swarm and every live robot is
//! connected. For a fault at tick `at` (the last tick recorded before it was applied, so
//! its effect shows from `at + 1`):
//! - `heal_ticks`: 0 when the swarm stays whole from `at + 1` until the next fault (the
//!   first tick after counts in any case); otherwise ticks from `at` to the first whole
//!   tick after it first was not whole; `None` when it never is again, or no tick
//!   followed the fault;
//! - `min_connected`: the fewest connected robots from `at + 1` to that tick (or to the
//!   end, or the next fault when the swarm stayed whole);
//! - `lost`: how many fewer robots the largest sub-swarm holds at the end than at `at`.
//!
//! Computed from per-tick rows only, so the live run and its replay agree.

use super::events::{Event, EventKind};
use serde::Serialize;

/// What recovery needs of one `metrics.csv` row (plus the largest sub-swarm's size).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SwarmRow {
    /// Tick.
    pub tick: u64,
    /// Live robots.
    pub alive: u32,
    /// Connected robots.
    pub connected: u32,
    /// Sub-swarms.
    pub subswarms: u32,
    /// Robots in the largest sub-swarm.
    pub largest: u32,
}

impl SwarmRow {
    /// One sub-swarm, every live robot connected.
    pub fn whole(&self) -> bool {
        self.subswarms == 1 && self.connected == self.alive
    }
}

/// One fault and how the swarm came back from it.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, serde::Deserialize)]
pub struct Recovery {
    /// `kill`, `pause`, `respawn`, `mute`, `deaf` or `partition`.
    pub kind: String,
    /// Who injected it (`schedule`, `chaos`, `restart-policy`, ...).
    pub cause: String,
    /// The robots it hit, ascending.
    pub robots: Vec<u32>,
    /// The tick it was applied after.
    pub at: u64,
    /// Self-heal time, ticks (see the module header); `None`: never healed.
    pub heal_ticks: Option<u64>,
    /// The fewest connected robots until healed; `None` when no tick followed.
    pub min_connected: Option<u32>,
    /// Robots the largest sub-swarm lost for good by the end.
    pub lost: u32,
}

/// The faults among `events`: one per (tick, kind, cause) of kills, pauses and respawns,
/// in event order.
fn faults(events: &[Event]) -> Vec<Recovery> {
    let mut out: Vec<Recovery> = Vec::new();
    for e in events {
        if !matches!(
            e.kind,
            EventKind::Kill
                | EventKind::Pause
                | EventKind::Respawn
                | EventKind::Mute
                | EventKind::Deaf
                | EventKind::Partition
                | EventKind::SensorBias
                | EventKind::SensorFreeze
                | EventKind::ClockStep
        ) {
            continue;
        }
        let kind = e.kind.name();
        // A pause's cause says its length ("schedule, 3 ticks"): group by its source.
        let cause = e.cause.split(',').next().unwrap_or_default();
        // Events come in tick order: only the faults of this tick can be the same one
        // (a schedule may hold 100,000 of them).
        let same = out
            .iter_mut()
            .rev()
            .take_while(|f| f.at == e.tick)
            .find(|f| f.kind == kind && f.cause == cause);
        let f = match same {
            Some(f) => f,
            None => {
                out.push(Recovery {
                    kind: kind.into(),
                    cause: cause.into(),
                    robots: vec![],
                    at: e.tick,
                    heal_ticks: None,
                    min_connected: None,
                    lost: 0,
                });
                out.last_mut().expect("just pushed")
            }
        };
        if let Some(r) = e.robot {
            f.robots.push(r);
        }
    }
    for f in &mut out {
        f.robots.sort_unstable();
        f.robots.dedup();
    }
    out
}

/// Recovery from each fault of `events`, measured on `rows` (ticks ascending).
pub fn recovery(rows: &[SwarmRow], events: &[Event]) -> Vec<Recovery> {
    let mut fs = faults(events);
    let mut ats: Vec<u64> = fs.iter().map(|f| f.at).collect();
    ats.sort_unstable();
    ats.dedup();
    let last = rows.last().copied().unwrap_or_default();
    // Lookups in O(1) per fault: a run may hold 100,000 faults over 100,000 ticks.
    let n = rows.len();
    let (mut next_whole, mut next_broken) = (vec![n; n + 1], vec![n; n + 1]);
    for i in (0..n).rev() {
        let w = rows[i].whole();
        next_whole[i] = if w { i } else { next_whole[i + 1] };
        next_broken[i] = if w { next_broken[i + 1] } else { i };
    }
    let least = RangeMin::new(rows.iter().map(|r| r.connected).collect());
    for f in &mut fs {
        let next = ats
            .get(ats.partition_point(|&a| a <= f.at))
            .copied()
            .unwrap_or(u64::MAX);
        let base = rows.partition_point(|r| r.tick <= f.at);
        let before = base.checked_sub(1).map_or(last, |i| rows[i]);
        f.lost = before.largest.saturating_sub(last.largest);
        if base == n {
            continue;
        }
        // At least the first tick after counts, even when the next fault comes at once.
        let window = rows.partition_point(|r| r.tick < next).max(base + 1);
        let d = next_broken[base];
        let (heal, upto) = if d >= window {
            (Some(f.at), window)
        } else if next_whole[d] < n {
            (Some(rows[next_whole[d]].tick), next_whole[d] + 1)
        } else {
            (None, n)
        };
        f.heal_ticks = heal.map(|t| t - f.at);
        f.min_connected = least.min(base, upto);
    }
    fs
}

/// Minimum of any range of a fixed list in O(1) (a sparse table).
struct RangeMin {
    levels: Vec<Vec<u32>>,
}

impl RangeMin {
    fn new(v: Vec<u32>) -> Self {
        let n = v.len();
        let mut levels = vec![v];
        let mut w = 1;
        // Level k holds the minima of the windows of 2^k from each start.
        while 2 * w <= n {
            let prev = levels.last().expect("level 0");
            let next = (0..=n - 2 * w).map(|i| prev[i].min(prev[i + w])).collect();
            levels.push(next);
            w *= 2;
        }
        Self { levels }
    }

    /// The least of `lo..hi`; `None` when empty.
    fn min(&self, lo: usize, hi: usize) -> Option<u32> {
        if lo >= hi {
            return None;
        }
        let k = (usize::BITS - 1 - (hi - lo).leading_zeros()) as usize;
        let l = &self.levels[k];
        Some(l[lo].min(l[hi - (1 << k)]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Rows from (alive, connected, subswarms, largest), ticks from 0.
    fn rows(v: &[(u32, u32, u32, u32)]) -> Vec<SwarmRow> {
        v.iter()
            .enumerate()
            .map(|(t, &(alive, connected, subswarms, largest))| SwarmRow {
                tick: t as u64,
                alive,
                connected,
                subswarms,
                largest,
            })
            .collect()
    }

    fn ev(tick: u64, robot: u32, kind: EventKind, cause: &str) -> Event {
        Event {
            tick,
            wall_seconds: 0.0,
            robot: Some(robot),
            kind,
            cause: cause.into(),
        }
    }

    #[test]
    fn the_range_minimum_is_the_scan_s() {
        let v: Vec<u32> = (0..37u32).map(|i| (i * 7919) % 23).collect();
        let m = RangeMin::new(v.clone());
        for lo in 0..v.len() {
            for hi in lo..=v.len() {
                assert_eq!(m.min(lo, hi), v[lo..hi].iter().copied().min(), "{lo}..{hi}");
            }
        }
        assert_eq!(RangeMin::new(vec![]).min(0, 0), None);
    }

    #[test]
    fn a_fault_per_tick_of_a_long_broken_run_is_measured_for_each() {
        // 100,000 kills over 100,000 ticks of a swarm that never heals: linear work.
        let n = 100_000u64;
        let r: Vec<SwarmRow> = (0..n)
            .map(|t| SwarmRow {
                tick: t,
                alive: 10,
                connected: (t % 7) as u32,
                subswarms: 2,
                largest: 5,
            })
            .collect();
        let e: Vec<Event> = (0..n)
            .map(|t| ev(t, (t % 10) as u32, EventKind::Kill, "chaos"))
            .collect();
        let got = recovery(&r, &e);
        assert_eq!(got.len(), n as usize);
        assert!(got[..n as usize - 7]
            .iter()
            .all(|f| f.heal_ticks.is_none() && f.min_connected == Some(0)));
    }

    #[test]
    fn a_kill_that_splits_the_swarm_heals_when_it_is_whole_again() {
        // Kill robots 2 and 5 after tick 1: the swarm splits at 2-3, is whole at 4.
        let r = rows(&[
            (6, 6, 1, 6),
            (6, 6, 1, 6),
            (4, 2, 2, 2),
            (4, 3, 2, 3),
            (4, 4, 1, 4),
            (4, 4, 1, 4),
        ]);
        let e = [
            ev(1, 5, EventKind::Kill, "schedule"),
            ev(1, 2, EventKind::Kill, "schedule"),
            ev(2, 2, EventKind::Death, "schedule"),
        ];
        let got = recovery(&r, &e);
        assert_eq!(
            got,
            [Recovery {
                kind: "kill".into(),
                cause: "schedule".into(),
                robots: vec![2, 5],
                at: 1,
                heal_ticks: Some(3),
                min_connected: Some(2),
                lost: 2,
            }]
        );
    }

    #[test]
    fn a_swarm_that_never_heals_has_no_heal_time_and_counts_the_robots_left_out() {
        let r = rows(&[(5, 5, 1, 5), (5, 5, 1, 5), (5, 3, 2, 3), (5, 2, 3, 2)]);
        let e = [ev(1, 0, EventKind::Pause, "schedule, 10 ticks")];
        let got = recovery(&r, &e);
        assert_eq!(got.len(), 1);
        assert_eq!(
            (got[0].kind.as_str(), got[0].cause.as_str()),
            ("pause", "schedule")
        );
        assert_eq!(got[0].heal_ticks, None);
        assert_eq!(got[0].min_connected, Some(2));
        assert_eq!(got[0].lost, 3);
    }

    #[test]
    fn a_fault_during_a_split_heals_when_the_split_closes() {
        // Two sub-swarms before the fault; they merge at tick 4.
        let r = rows(&[
            (6, 6, 2, 3),
            (6, 6, 2, 3),
            (5, 4, 2, 3),
            (5, 5, 2, 3),
            (5, 5, 1, 5),
        ]);
        let e = [ev(1, 4, EventKind::Kill, "chaos")];
        let got = recovery(&r, &e);
        assert_eq!(got[0].heal_ticks, Some(3));
        assert_eq!(got[0].min_connected, Some(4));
        assert_eq!(got[0].lost, 0, "the largest sub-swarm grew");
    }

    #[test]
    fn a_fault_the_swarm_absorbs_heals_at_once_and_faults_apart_are_apart() {
        // A leaf dies after tick 0 (whole throughout); a second kill after tick 2
        // splits the swarm for good.
        let r = rows(&[(4, 4, 1, 4), (3, 3, 1, 3), (3, 3, 1, 3), (2, 0, 2, 1)]);
        let e = [
            ev(0, 3, EventKind::Kill, "schedule"),
            ev(2, 1, EventKind::Kill, "schedule"),
            ev(2, 1, EventKind::Respawn, "restart-policy"),
        ];
        let got = recovery(&r, &e);
        assert_eq!(got.len(), 3);
        assert_eq!(
            (got[0].heal_ticks, got[0].min_connected, got[0].lost),
            (Some(0), Some(3), 3)
        );
        assert_eq!((got[1].heal_ticks, got[1].min_connected), (None, Some(0)));
        assert_eq!(got[2].kind, "respawn");
        // Nothing followed a fault at the last tick.
        let tail = recovery(&r, &[ev(3, 0, EventKind::Kill, "schedule")]);
        assert_eq!((tail[0].heal_ticks, tail[0].min_connected), (None, None));
        assert!(recovery(&r, &[]).is_empty());
    }
}
