//! Fault injection and death bookkeeping for a multi-process run.
//!
//! After each snapshot the [`FaultInjector`] compares the alive flags with the previous
//! tick's to log every death the medium detected (whoever caused it), then applies what
//! the schedule says for this tick: kills (SIGKILL), pauses (SIGSTOP, then SIGCONT),
//! respawns after a delay under an Erlang/OTP-style restart limit, and seeded chaos kills
//! and pauses (`--chaos`; its mutes, deafs and freezes are the medium's).

use crate::observe::events::{Event, EventKind, EventLog};
use anyhow::Result;
use rand::seq::SliceRandom;
use shared::faults::{ChaosDraw, ChaosKind, FaultSchedule, Target};
use shared::rng::{rng_for, Domain};
use shared::wire::RobotTruth;
use std::collections::BTreeMap;

/// What the injector asks the fleet to do to robot processes.
pub trait FleetControl {
    /// SIGKILL robot `id`.
    fn kill(&mut self, id: u32);
    /// SIGSTOP robot `id`.
    fn pause(&mut self, id: u32);
    /// SIGCONT robot `id`.
    fn resume(&mut self, id: u32);
    /// Start robot `id` again.
    fn respawn(&mut self, id: u32) -> Result<()>;
    /// Whether robot `id`'s process has exited (checked only for respawned robots that
    /// have not said hello yet).
    fn exited(&mut self, id: u32) -> bool;
}

/// The cause of the death of a respawned robot that never said hello.
pub const RESPAWN_FAILED: &str = "respawn-failed";

/// Schedule state across ticks.
pub struct FaultInjector {
    schedule: FaultSchedule,
    /// Tick → indices into the schedule's kills and pauses, so a tick costs what it holds
    /// (scanning a 3-million-entry schedule every tick cost most of the run).
    kills_at: BTreeMap<u64, Vec<usize>>,
    pauses_at: BTreeMap<u64, Vec<usize>>,
    seed: u64,
    alive: Vec<bool>,
    /// Robots we killed and the tick, to tell our kills from external ones.
    killed_by_us: BTreeMap<u32, (u64, &'static str)>,
    /// Pending resumes: robot → tick.
    resumes: BTreeMap<u32, u64>,
    /// What paused each robot of `resumes` (`schedule`, `chaos`).
    resume_cause: BTreeMap<u32, &'static str>,
    /// The chaos draws (`--chaos-kill-rate` and `--chaos`).
    chaos: Vec<ChaosDraw>,
    /// Pending respawns: robot → tick.
    respawns: BTreeMap<u32, u64>,
    /// Respawn ticks per robot, for the restart limit.
    restarts: BTreeMap<u32, Vec<u64>>,
    /// Respawned robots that have not said hello yet: robot → wall seconds of the respawn.
    awaiting_hello: BTreeMap<u32, f64>,
    /// How long a respawned robot has to say hello, s.
    hello_limit: f64,
    /// Detection latency of our kills, ticks.
    pub detection_ticks: Vec<u64>,
    /// Detection latency of our kills, wall seconds.
    pub detection_seconds: Vec<f64>,
    kill_wall: BTreeMap<u32, f64>,
    /// Robots whose controller raised, until their death is detected.
    failed: std::collections::BTreeSet<u32>,
    /// Robots whose host was lost, their deaths not yet logged.
    host_lost: std::collections::BTreeSet<u32>,
}

/// Tick → the indices of the entries scheduled at it.
fn by_tick(ticks: impl Iterator<Item = u64>) -> BTreeMap<u64, Vec<usize>> {
    let mut at: BTreeMap<u64, Vec<usize>> = BTreeMap::new();
    for (j, t) in ticks.enumerate() {
        at.entry(t).or_default().push(j);
    }
    at
}

impl FaultInjector {
    /// An injector for `schedule` in a fleet of `robots`; a respawned robot that has
    /// not said hello `hello_limit` seconds after its respawn is dead.
    pub fn new(schedule: FaultSchedule, seed: u64, robots: u32, hello_limit: f64) -> Self {
        Self {
            kills_at: by_tick(schedule.kill.iter().map(|k| k.tick)),
            pauses_at: by_tick(schedule.pause.iter().map(|p| p.tick)),
            awaiting_hello: BTreeMap::new(),
            hello_limit,
            chaos: schedule.chaos_draws(),
            schedule,
            seed,
            alive: vec![true; robots as usize],
            killed_by_us: BTreeMap::new(),
            resumes: BTreeMap::new(),
            resume_cause: BTreeMap::new(),
            respawns: BTreeMap::new(),
            restarts: BTreeMap::new(),
            detection_ticks: vec![],
            detection_seconds: vec![],
            kill_wall: BTreeMap::new(),
            failed: Default::default(),
            host_lost: Default::default(),
        }
    }

    /// Robot `id`'s controller raised: its coming death has that cause.
    pub fn note_controller_error(&mut self, id: u32) {
        self.failed.insert(id);
    }

    /// Robot `id`'s host was lost: its coming death has that cause.
    pub fn note_host_lost(&mut self, id: u32) {
        self.host_lost.insert(id);
    }

    /// The robots `target` names at `tick`, whose world is `truth`.
    fn pick(&self, target: &Target, tick: u64, salt: u64, truth: &[RobotTruth]) -> Vec<u32> {
        let live: Vec<u32> = (0..self.alive.len() as u32)
            .filter(|&i| self.alive[i as usize])
            .collect();
        let mut rng = rng_for(self.seed, Domain::Faults, &[tick, salt]);
        let n = match target {
            Target::Ids(ids) => {
                return ids
                    .iter()
                    .copied()
                    .filter(|&i| self.alive.get(i as usize) == Some(&true))
                    .collect()
            }
            Target::Region(r) => return r.robots_in(truth),
            Target::Count(n) => (*n as usize).min(live.len()),
            Target::Percent(p) => ((live.len() as f64 * p / 100.0).floor() as usize)
                .max(1)
                .min(live.len()),
        };
        let mut chosen = live;
        chosen.shuffle(&mut rng);
        chosen.truncate(n);
        chosen.sort_unstable();
        chosen
    }

    /// Handles the snapshot of `tick`; `wall` is seconds since the run started.
    pub fn on_tick(
        &mut self,
        tick: u64,
        truth: &[RobotTruth],
        wall: f64,
        fleet: &mut dyn FleetControl,
        log: &mut EventLog,
    ) -> Result<()> {
        // Deaths and returns the medium detected.
        for (i, t) in truth.iter().enumerate() {
            let now = t.alive == 1;
            if self.alive[i] && !now {
                let id = i as u32;
                let cause = match self.killed_by_us.remove(&id) {
                    Some((at, why)) => {
                        self.detection_ticks.push(tick - at);
                        if let Some(w) = self.kill_wall.remove(&id) {
                            self.detection_seconds.push(wall - w);
                        }
                        why
                    }
                    None if self.failed.remove(&id) => "controller-error",
                    None if self.host_lost.remove(&id) => "host-lost",
                    None => "external",
                };
                self.death(id, cause, tick, wall, log)?;
            }
            if now {
                self.awaiting_hello.remove(&(i as u32));
            }
            self.alive[i] = now;
        }
        // Respawns that failed: the process ended, or said nothing in time.
        let limit = self.hello_limit;
        let failed: Vec<u32> = self
            .awaiting_hello
            .iter()
            .filter(|(&id, &at)| wall - at > limit || fleet.exited(id))
            .map(|(&id, _)| id)
            .collect();
        for id in failed {
            self.awaiting_hello.remove(&id);
            // A late hello must not bring it back behind the restart policy's back.
            fleet.kill(id);
            self.death(id, RESPAWN_FAILED, tick, wall, log)?;
        }
        let kill = |me: &mut Self,
                    id: u32,
                    why: &'static str,
                    log: &mut EventLog,
                    fleet: &mut dyn FleetControl|
         -> Result<()> {
            if me.alive[id as usize] && !me.killed_by_us.contains_key(&id) {
                fleet.kill(id);
                me.killed_by_us.insert(id, (tick, why));
                me.kill_wall.insert(id, wall);
                log.push(Event {
                    tick,
                    wall_seconds: wall,
                    robot: Some(id),
                    kind: EventKind::Kill,
                    cause: why.into(),
                })?;
            }
            Ok(())
        };
        let kills: Vec<Vec<u32>> = self
            .kills_at
            .get(&tick)
            .into_iter()
            .flatten()
            .map(|&j| self.pick(&self.schedule.kill[j].target, tick, j as u64, truth))
            .collect();
        for id in kills.into_iter().flatten() {
            kill(self, id, "schedule", log, fleet)?;
        }
        // Chaos: one draw per (spec, tick, robot), the medium's kinds left to it.
        let drawn: Vec<(u32, ChaosKind, u64)> = self
            .chaos
            .iter()
            .filter(|c| c.spec.kind.radio().is_none())
            .flat_map(|c| {
                (0..self.alive.len() as u32)
                    .filter(|&id| c.hits(self.seed, tick, id))
                    .map(|id| (id, c.spec.kind, c.spec.r#for))
            })
            .collect();
        let mut chaos_pauses: Vec<(u32, u64)> = Vec::new();
        for (id, kind, r#for) in drawn {
            match kind {
                ChaosKind::Kill => kill(self, id, "chaos", log, fleet)?,
                _ => chaos_pauses.push((id, r#for)),
            }
        }
        let pauses: Vec<(Vec<u32>, u64)> = self
            .pauses_at
            .get(&tick)
            .into_iter()
            .flatten()
            .map(|&j| {
                let p = &self.schedule.pause[j];
                (
                    self.pick(&p.target, tick, 1000 + j as u64, truth),
                    p.duration,
                )
            })
            .collect();
        let pauses = pauses
            .into_iter()
            .flat_map(|(ids, d)| ids.into_iter().map(move |id| (id, d, "schedule")))
            .chain(chaos_pauses.into_iter().map(|(id, d)| (id, d, "chaos")));
        for (id, duration, why) in pauses {
            let live = self.alive[id as usize];
            if live && !self.resumes.contains_key(&id) && !self.killed_by_us.contains_key(&id) {
                fleet.pause(id);
                self.resumes.insert(id, tick + duration);
                self.resume_cause.insert(id, why);
                log.push(Event {
                    tick,
                    wall_seconds: wall,
                    robot: Some(id),
                    kind: EventKind::Pause,
                    cause: format!("{why}, {duration} ticks"),
                })?;
            }
        }
        for id in take_due(&mut self.resumes, tick) {
            fleet.resume(id);
            let why = self.resume_cause.remove(&id).unwrap_or("schedule");
            log.push(Event {
                tick,
                wall_seconds: wall,
                robot: Some(id),
                kind: EventKind::Resume,
                cause: why.into(),
            })?;
        }
        for id in take_due(&mut self.respawns, tick) {
            self.restarts.entry(id).or_default().push(tick);
            log.push(Event {
                tick,
                wall_seconds: wall,
                robot: Some(id),
                kind: EventKind::Respawn,
                cause: "restart-policy".into(),
            })?;
            match fleet.respawn(id) {
                Ok(()) => {
                    self.awaiting_hello.insert(id, wall);
                }
                Err(e) => {
                    tracing::warn!(robot = id, "respawn failed: {e:#}");
                    self.death(id, RESPAWN_FAILED, tick, wall, log)?;
                }
            }
        }
        Ok(())
    }

    /// Logs robot `id`'s death and applies the restart policy to it.
    fn death(
        &mut self,
        id: u32,
        cause: &str,
        tick: u64,
        wall: f64,
        log: &mut EventLog,
    ) -> Result<()> {
        log.push(Event {
            tick,
            wall_seconds: wall,
            robot: Some(id),
            kind: EventKind::Death,
            cause: cause.into(),
        })?;
        self.resumes.remove(&id);
        if let Some(after) = self.schedule.respawn_after {
            let window_start = tick.saturating_sub(self.schedule.restart_window);
            let recent = self.restarts.entry(id).or_default();
            recent.retain(|&t| t > window_start);
            if recent.len() as u32 >= self.schedule.max_restarts {
                log.push(Event {
                    tick,
                    wall_seconds: wall,
                    robot: Some(id),
                    kind: EventKind::RestartLimit,
                    cause: format!(
                        "{} restarts within {} ticks",
                        recent.len(),
                        self.schedule.restart_window
                    ),
                })?;
            } else {
                self.respawns.insert(id, tick + after);
            }
        }
        Ok(())
    }

    /// Whether the schedule asks for any action at all (then the medium runs in step
    /// with the supervisor so faults land on the tick they are scheduled for).
    pub fn active(&self) -> bool {
        !self.schedule.is_empty()
    }
}

/// Takes out of `pending` (robot → tick) every robot whose tick has come.
fn take_due(pending: &mut BTreeMap<u32, u64>, tick: u64) -> Vec<u32> {
    let due: Vec<u32> = pending
        .iter()
        .filter(|(_, &t)| t <= tick)
        .map(|(&id, _)| id)
        .collect();
    for id in &due {
        pending.remove(id);
    }
    due
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Default)]
    struct Fake {
        log: Vec<String>,
        exited: Vec<u32>,
    }
    impl FleetControl for Fake {
        fn kill(&mut self, id: u32) {
            self.log.push(format!("kill {id}"));
        }
        fn pause(&mut self, id: u32) {
            self.log.push(format!("pause {id}"));
        }
        fn resume(&mut self, id: u32) {
            self.log.push(format!("resume {id}"));
        }
        fn respawn(&mut self, id: u32) -> Result<()> {
            self.log.push(format!("respawn {id}"));
            Ok(())
        }
        fn exited(&mut self, id: u32) -> bool {
            self.exited.contains(&id)
        }
    }

    fn truth(alive: &[bool]) -> Vec<RobotTruth> {
        alive
            .iter()
            .map(|&a| RobotTruth {
                alive: u8::from(a),
                ..Default::default()
            })
            .collect()
    }

    #[test]
    fn kills_pauses_and_respawns_happen_on_their_ticks_until_the_restart_limit() {
        let sched = FaultSchedule {
            kill: vec!["1@2".parse().unwrap()],
            pause: vec!["0@1+3".parse().unwrap()],
            respawn_after: Some(2),
            max_restarts: 1,
            restart_window: 100,
            ..Default::default()
        };
        let mut f = FaultInjector::new(sched, 1, 3, 1000.0);
        let mut fleet = Fake::default();
        let mut log = EventLog::in_memory();
        let mut alive = [true, true, true];
        for tick in 0..12u64 {
            if tick == 3 || tick == 8 {
                alive[1] = false; // the medium detects the death one tick later
            }
            if tick == 6 {
                alive[1] = true;
            }
            f.on_tick(tick, &truth(&alive), tick as f64, &mut fleet, &mut log)
                .unwrap();
        }
        assert_eq!(fleet.log, ["pause 0", "kill 1", "resume 0", "respawn 1"]);
        let kinds: Vec<_> = log
            .events()
            .iter()
            .map(|e| (e.tick, e.kind, e.cause.as_str()))
            .collect();
        assert_eq!(
            kinds,
            [
                (1, EventKind::Pause, "schedule, 3 ticks"),
                (2, EventKind::Kill, "schedule"),
                (3, EventKind::Death, "schedule"),
                (4, EventKind::Resume, "schedule"),
                (5, EventKind::Respawn, "restart-policy"),
                (8, EventKind::Death, "external"),
                (8, EventKind::RestartLimit, "1 restarts within 100 ticks"),
            ]
        );
        assert_eq!(f.detection_ticks, [1]);
    }

    #[test]
    fn a_respawn_that_never_says_hello_is_a_death_counted_against_the_restart_limit() {
        let sched = FaultSchedule {
            kill: vec!["0@1".parse().unwrap()],
            respawn_after: Some(2),
            max_restarts: 2,
            restart_window: 100,
            ..Default::default()
        };
        // Robot 0's respawns exit at once; robot 1 never dies. One tick per second, a
        // limit of 2.5 s: the process exit is noticed first.
        let mut f = FaultInjector::new(sched, 1, 2, 2.5);
        let mut fleet = Fake {
            exited: vec![0],
            ..Default::default()
        };
        let mut log = EventLog::in_memory();
        for tick in 0..12u64 {
            let alive = [tick < 2, true];
            f.on_tick(tick, &truth(&alive), tick as f64, &mut fleet, &mut log)
                .unwrap();
        }
        let kinds: Vec<_> = log
            .events()
            .iter()
            .map(|e| (e.tick, e.kind, e.cause.as_str()))
            .collect();
        assert_eq!(
            kinds,
            [
                (1, EventKind::Kill, "schedule"),
                (2, EventKind::Death, "schedule"),
                (4, EventKind::Respawn, "restart-policy"),
                (5, EventKind::Death, RESPAWN_FAILED),
                (7, EventKind::Respawn, "restart-policy"),
                (8, EventKind::Death, RESPAWN_FAILED),
                (8, EventKind::RestartLimit, "2 restarts within 100 ticks"),
            ]
        );

        // A respawned process that runs but stays silent dies at the limit.
        let sched = FaultSchedule {
            kill: vec!["0@1".parse().unwrap()],
            respawn_after: Some(1),
            max_restarts: 1,
            ..Default::default()
        };
        let mut f = FaultInjector::new(sched, 1, 1, 2.5);
        let mut fleet = Fake::default();
        let mut log = EventLog::in_memory();
        for tick in 0..10u64 {
            f.on_tick(tick, &truth(&[tick < 2]), tick as f64, &mut fleet, &mut log)
                .unwrap();
        }
        let deaths: Vec<_> = log
            .events()
            .iter()
            .filter(|e| e.kind == EventKind::Death)
            .map(|e| (e.tick, e.cause.as_str()))
            .collect();
        assert_eq!(deaths, [(2, "schedule"), (6, RESPAWN_FAILED)]);
        assert_eq!(fleet.log, ["kill 0", "respawn 0", "kill 0"]);
    }

    #[test]
    fn a_fraction_kills_that_share_of_the_live_robots_reproducibly() {
        let sched = FaultSchedule {
            kill: vec!["50%@0".parse().unwrap()],
            ..Default::default()
        };
        let run = || {
            let mut f = FaultInjector::new(sched.clone(), 9, 10, 1000.0);
            let mut fleet = Fake::default();
            f.on_tick(
                0,
                &truth(&[true; 10]),
                0.0,
                &mut fleet,
                &mut EventLog::in_memory(),
            )
            .unwrap();
            fleet.log
        };
        let a = run();
        assert_eq!(a.len(), 5);
        assert_eq!(a, run());
    }
}
