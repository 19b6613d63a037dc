//! The in-process transport: the medium and every controller in one process.
//!
//! Each transport has its own loop (this one, `fleet::multiprocess` for iceoryx2, and
//! `matrix_run`); what they share is the [`TickSink`] that consumes each tick's truth
//! snapshot (metrics, files) and the [`Ending`] they return. This transport runs the
//! very same `radio_medium::Medium` and `robot_agent` controllers as the processes do,
//! so with the same seed both give bit-identical trajectories.
//!
//! A controller that raises (a Python one) stops its robot as a dead process would: the
//! robot is marked dead in the world at that tick, its traceback is written to the run's
//! `logs/robot-<id>.traceback` and a `controller-error` event (and a `death`) logged. An
//! answer that is not an action is dropped and counted as an invalid sample; the robot
//! keeps its heading. There is no deadline in one process: a controller that never
//! returns holds the run (use transport iceoryx2 for controllers you do not trust), but
//! Ctrl-C or SIGTERM still end it: a watcher raises `KeyboardInterrupt` in every thread
//! running Python until the run loop sees the request and ends it `interrupted`.

use super::prefetch::prefetch;
use crate::observe::events::{radio_fault_events, Event, EventKind, EventLog};
use crate::observe::sink::{Ending, TickSink};
use anyhow::{Context, Result};
use radio_medium::freeze::{starts_after, Freezer};
use radio_medium::radio_log::RadioLog;
use radio_medium::{Fate, Medium, MediumParams, SenseScratch, SenseStats};
use rayon::prelude::*;
use robot_agent::process::{write_traceback, ControllerFailed};
use robot_agent::{Controller, Recall, Senses, StepError};
use shared::controller_config::ControllerConfig;
use shared::scenario::Scenario;
use shared::timeline::{Kind, Mark};
use shared::wire::{Action, Broadcast, Frame, Neighbour, SnapshotHeader, MAX_NEIGHBOURS};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

pub use radio_medium::initial_truth;

/// What deciding one tick counted.
#[derive(Clone, Copy, Debug, Default)]
struct Decided {
    frames: u32,
    truncated: u32,
    /// Answers that were not actions.
    invalid: u32,
    /// Broadcasts the links lost.
    lost: u32,
    wall: Duration,
}

/// One robot's controller.
struct Slot {
    id: u32,
    controller: Box<dyn Controller>,
    /// What the controller raised this tick (boxed, as the marks: the slots are moved
    /// every tick, and the rare fields would make each half as large again).
    failed: Option<Box<ControllerFailed>>,
    /// What its last frame held, for [`Recalled`].
    sensed: Sensed,
    /// Its frame kept for a sensor-freeze.
    freezer: Freezer,
    /// Its timeline (`--trace`), when traced: its own buffer, so the pool's threads
    /// share nothing to record.
    #[allow(clippy::box_collection, reason = "8 bytes in every slot, not 24")]
    marks: Option<Box<Vec<Mark>>>,
}

impl Slot {
    /// A slot holding nothing (no allocation): the other side of [`gather`].
    fn hole() -> Self {
        Self {
            id: u32::MAX,
            controller: Box::new(Stopped),
            failed: None,
            sensed: Sensed::default(),
            freezer: Freezer::default(),
            marks: None,
        }
    }
}

/// The part of a robot's last frame the medium cannot rebuild: the rest are the
/// broadcasts then in flight, which the medium keeps for one step.
#[derive(Default)]
struct Sensed {
    /// The tick, `None` before the first frame.
    tick: Option<u64>,
    compass: f64,
    neighbours: Vec<Neighbour>,
    /// Whether it was a sensor-freeze's kept frame.
    frozen: bool,
}

/// A robot's previous frame, rebuilt by the medium only when its controller asks (an
/// improved robot that senses no one): a controller need not copy every frame.
struct Recalled<'a> {
    medium: &'a Medium,
    id: u32,
    /// The tick being decided.
    tick: u64,
    sensed: &'a Sensed,
    freezer: &'a Freezer,
    frame: &'a mut Frame,
}

impl Recall for Recalled<'_> {
    fn previous(&mut self) -> Option<&Frame> {
        let then = self.sensed.tick?;
        // In one process a live robot was decided at every tick since its first (none
        // is revived), so its last frame is the previous tick's, whose broadcasts the
        // medium still holds.
        if then + 1 != self.tick {
            return None;
        }
        let s = self.sensed;
        if s.frozen {
            // As a robot process keeps it: the kept frame, as sent at `then`.
            self.frame.copy_valid_from(self.freezer.kept(self.id)?);
            self.frame.tick = then;
            self.frame.sent_at_ns = 0;
            return Some(self.frame);
        }
        self.medium
            .recall_into(then, self.id, s.compass, &s.neighbours, self.frame);
        Some(self.frame)
    }
}

/// The controllers in the order robots are decided: by place, so that a robot's
/// neighbours' poses and broadcasts were mostly just read for the robots before it.
/// The order changes nothing but speed.
struct Fleet {
    slots: Vec<Slot>,
    /// `actions[k]` is the action of `slots[k]`.
    actions: Vec<Option<Action>>,
    /// Robot id → its slot.
    slot_of: Vec<u32>,
    /// Scratch of [`Self::order_by_place`]: whether a robot is in the index, and the
    /// slot each new place takes its robot from.
    placed: Vec<bool>,
    from: Vec<u32>,
    /// As many empty slots as robots, for [`gather`].
    holes: Vec<Slot>,
    /// The frames and sensing scratch of the single-threaded path.
    scratch: Scratch,
}

impl Fleet {
    /// The fleet, and the robots whose controller raised at construction.
    fn new(s: &Scenario) -> (Self, Vec<(u32, ControllerFailed)>) {
        let n = s.robots as usize;
        let mut unbuilt = Vec::new();
        let slots = (0..s.robots)
            .map(|id| Slot {
                id,
                controller: robot_agent::build(&ControllerConfig::for_robot(s, id)).unwrap_or_else(
                    |error| {
                        unbuilt.push((id, ControllerFailed { tick: None, error }));
                        Box::new(Stopped)
                    },
                ),
                failed: None,
                sensed: Sensed::default(),
                freezer: Freezer::default(),
                marks: crate::observe::timeline::traced(s, id).then(Box::default),
            })
            .collect();
        let fleet = Self {
            slots,
            actions: vec![None; n],
            slot_of: (0..s.robots).collect(),
            placed: vec![false; n],
            from: Vec::with_capacity(n),
            holes: (0..n).map(|_| Slot::hole()).collect(),
            scratch: Scratch::default(),
        };
        (fleet, unbuilt)
    }

    /// Follows the robots' moves: the medium's place order, dead robots last by id. Each
    /// slot's place is known, so the slots are moved there, not sorted: a sort moved every
    /// slot several times a tick, on one thread.
    fn order_by_place(&mut self, medium: &Medium) {
        let n = self.slots.len();
        self.from.clear();
        self.placed.fill(false);
        // Each robot's slot is read once, then set to its new place.
        let mut take = |id: usize, from: &mut Vec<u32>| {
            from.push(std::mem::replace(&mut self.slot_of[id], from.len() as u32));
        };
        for id in medium.live_by_place() {
            self.placed[id as usize] = true;
            take(id as usize, &mut self.from);
        }
        for id in 0..n {
            if !self.placed[id] {
                take(id, &mut self.from);
            }
        }
        assert_eq!(self.from.len(), n, "the index names each live robot once");
        gather(&mut self.slots, &mut self.holes, &self.from);
        debug_assert!(self
            .slots
            .iter()
            .enumerate()
            .all(|(k, s)| self.slot_of[s.id as usize] == k as u32));
    }

    /// Whether ticks are decided on the thread pool (see [`PARALLEL_FROM`]).
    fn parallel(&self) -> bool {
        self.slots.len() >= PARALLEL_FROM
    }

    /// Robot `id`'s action.
    fn action(&self, id: usize) -> Option<&Action> {
        self.actions[self.slot_of[id] as usize].as_ref()
    }

    /// Senses every live robot's frame and runs its controller, robots in parallel: each
    /// robot reads only the world and writes only its own controller and action, and
    /// the counters are sums, so the result does not depend on the number of threads.
    fn decide(&mut self, medium: &Medium, tick: u64) -> Decided {
        let t0 = Instant::now();
        let (frames, truncated, invalid, lost) = if !self.parallel() {
            let scratch = &mut self.scratch;
            self.slots
                .iter_mut()
                .zip(self.actions.iter_mut())
                .map(|(slot, action)| decide_one(medium, tick, slot, action, scratch))
                .fold((0, 0, 0, 0), add)
        } else {
            self.slots
                .par_chunks_mut(CHUNK)
                .zip(self.actions.par_chunks_mut(CHUNK))
                .map_init(Scratch::default, |scratch, (slots, actions)| {
                    let mut counts = (0, 0, 0, 0);
                    for k in 0..slots.len() {
                        if let Some(next) = slots.get(k + AHEAD) {
                            prefetch_controller(next);
                        }
                        let got = decide_one(medium, tick, &mut slots[k], &mut actions[k], scratch);
                        counts = add(counts, got);
                    }
                    counts
                })
                .reduce(|| (0, 0, 0, 0), add)
        };
        Decided {
            frames,
            truncated,
            invalid,
            lost,
            wall: t0.elapsed(),
        }
    }

    /// The robots whose controller raised this tick, with what it raised.
    fn failures(&mut self) -> Vec<(u32, ControllerFailed)> {
        self.slots
            .iter_mut()
            .filter_map(|s| Some((s.id, *s.failed.take()?)))
            .collect()
    }
}

/// The controller of a robot whose own could not be built: the robot is dead from the
/// start, so this is never asked.
struct Stopped;

impl Controller for Stopped {
    fn step(&mut self, frame: &Frame) -> Action {
        Action::new(
            frame.robot,
            frame.tick,
            f64::NAN,
            shared::wire::RobotState::Forward,
        )
    }
}

/// Stops robot `id` whose controller raised: dead in the world, traceback in the run's
/// log folder, `controller-error` and `death` events.
fn stop_robot(
    medium: &mut Medium,
    events: &mut EventLog,
    tick: u64,
    wall: f64,
    id: u32,
    failed: &ControllerFailed,
) -> Result<()> {
    medium.kill(id);
    if let Some(dir) = events.log_dir() {
        write_traceback(&dir, id, failed).context("writing a controller's traceback")?;
    }
    for (kind, cause) in [
        (EventKind::ControllerError, failed.error.last_line.clone()),
        (EventKind::Death, "controller-error".to_string()),
    ] {
        events.push(Event {
            tick,
            wall_seconds: wall,
            robot: Some(id),
            kind,
            cause,
        })?;
    }
    Ok(())
}

/// One robot's readings read in place: the neighbours just sensed and the medium's own
/// broadcasts in flight from them, so that a controller reading [`Senses`] gets no
/// frame filled (~14 KB of heard entries per robot in a dense swarm).
struct View<'a> {
    robot: u32,
    tick: u64,
    compass: f64,
    neighbours: &'a [Neighbour],
    heard: &'a [&'a Broadcast],
}

impl Senses for View<'_> {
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
        self.neighbours
    }
    fn heard(&self) -> usize {
        self.heard.len()
    }
    fn broadcast(&self, k: usize) -> &Broadcast {
        self.heard[k]
    }
}

/// A placeholder for the unused slots of a [`View`]'s broadcast list.
static NO_BROADCAST: Broadcast = Broadcast::empty(0);

/// Below this many robots a tick is too short for the thread pool: handing work to the
/// other CPU cost more than it saved (measured here: 8 robots 4x, 20 3x, 300 2.3x slower
/// in parallel; 1,000 1.3x faster).
const PARALLEL_FROM: usize = 700;

/// One thread's working memory: the neighbours sensed, a frame for controllers that
/// read one, a previous frame rebuilt, sensing.
struct Scratch {
    neighbours: [Neighbour; MAX_NEIGHBOURS],
    frame: Box<Frame>,
    previous: Box<Frame>,
    sense: SenseScratch,
}

impl Default for Scratch {
    fn default() -> Self {
        Self {
            neighbours: [Neighbour::EMPTY; MAX_NEIGHBOURS],
            frame: Box::default(),
            previous: Box::default(),
            sense: SenseScratch::default(),
        }
    }
}

/// Robots a pool's task decides in turn. Small, so that at the end of the decisions
/// neither thread waits long for the other's last batch (256 robots take ~0.5 ms of
/// a 13 ms tick at 10,000); the frames are a thread's, not a batch's.
const CHUNK: usize = 64;

/// How many robots ahead a controller's memory is fetched (measured: 4 gained no more).
const AHEAD: usize = 2;

/// Asks the CPU to fetch `slot`'s controller into cache (see [`prefetch`]).
fn prefetch_controller(slot: &Slot) {
    prefetch(&*slot.controller, 1024);
    prefetch(slot.sensed.neighbours.as_slice(), 512);
}

/// What deciding robots counted: (frames sent, neighbours cut, answers dropped,
/// broadcasts lost).
type Counts = (u32, u32, u32, u32);

fn add(a: Counts, b: Counts) -> Counts {
    (a.0 + b.0, a.1 + b.1, a.2 + b.2, a.3 + b.3)
}

/// Puts `items[from[k]]` at `k` for every `k` (`from` a permutation), each item swapped
/// with the hole at its new place in `holes` (as many as `items`), then the two lists
/// swapped: `holes` is left the holes. New places are written in turn and read near
/// where they are (a robot that changes cell shifts the rest of the order by one), where
/// following the permutation's cycles took three to four times as long (100,000 robots:
/// 7.3-7.7 ms a tick against 1.7-2.9), for one more slot's memory per robot.
fn gather<T>(items: &mut Vec<T>, holes: &mut Vec<T>, from: &[u32]) {
    assert_eq!(holes.len(), items.len(), "a hole for every item");
    for (hole, &f) in holes.iter_mut().zip(from) {
        std::mem::swap(hole, &mut items[f as usize]);
    }
    std::mem::swap(items, holes);
}

/// Senses robot `slot`'s frame and runs its controller: its [`Counts`].
fn decide_one(
    medium: &Medium,
    tick: u64,
    slot: &mut Slot,
    action: &mut Option<Action>,
    scratch: &mut Scratch,
) -> Counts {
    *action = None;
    if !medium.is_alive(slot.id) {
        return (0, 0, 0, 0);
    }
    let traced = slot.marks.is_some();
    let now = || stamp(traced);
    let t0 = now();
    let p = medium.params();
    let frozen = slot.freezer.frozen(&p.radio_faults, tick, slot.id);
    let (neighbours, compass, stats) = match frozen {
        Some(f) => (f.neighbours(), f.compass, SenseStats::default()),
        None => {
            let (kept, stats) =
                medium.sense_neighbours(tick, slot.id, &mut scratch.neighbours, &mut scratch.sense);
            let compass = medium.world().robots[slot.id as usize].heading;
            (&scratch.neighbours[..kept], compass, stats)
        }
    };
    let mut heard = [&NO_BROADCAST; MAX_NEIGHBOURS];
    let mut count = 0;
    let mut lost = 0;
    if let Some(f) = frozen {
        for b in f.broadcasts() {
            heard[count] = b;
            count += 1;
        }
    }
    if frozen.is_none() {
        // Its header and first entries, which the controller reads next.
        for n in neighbours {
            if let Some(b) = medium.in_flight_slot(n.id) {
                prefetch(b, 256);
            }
        }
    }
    for n in neighbours.iter().filter(|_| frozen.is_none()) {
        let Some(b) = medium.in_flight(n.id) else {
            continue;
        };
        match medium.fate(tick, slot.id, n.id) {
            Fate::Heard => {
                heard[count] = b;
                count += 1;
            }
            Fate::Lost => lost += 1,
            Fate::Held(_) => {}
        }
    }
    if frozen.is_none() {
        let (arrived, overflowed) = medium.arrivals(slot.id);
        for h in arrived {
            heard[count] = &h.broadcast;
            count += 1;
        }
        lost += overflowed;
    }
    let view = View {
        robot: slot.id,
        tick,
        compass,
        neighbours,
        heard: &heard[..count],
    };
    let mut recall = Recalled {
        medium,
        id: slot.id,
        tick,
        sensed: &slot.sensed,
        freezer: &slot.freezer,
        frame: &mut scratch.previous,
    };
    let t1 = now();
    let stepped = slot
        .controller
        .try_step_senses(&view, &mut recall, &mut scratch.frame);
    let t2 = now();
    let truncated = stats.truncated;
    let sensed = &mut slot.sensed;
    sensed.tick = Some(tick);
    sensed.compass = compass;
    sensed.neighbours.clear();
    sensed.neighbours.extend_from_slice(neighbours);
    sensed.frozen = frozen.is_some();
    if !sensed.frozen && starts_after(&p.radio_faults, tick, slot.id) {
        // The medium keeps the frame it sent; here it is sensed once more to be kept.
        medium.sense_with(tick, slot.id, &mut scratch.frame, &mut scratch.sense);
        slot.freezer
            .after(&p.radio_faults, tick, slot.id, &scratch.frame);
    } else if !sensed.frozen {
        slot.freezer.forget_thawed(&p.radio_faults, tick, slot.id);
    }
    let answered = match stepped {
        Ok(a) => {
            *action = Some(a);
            (1, truncated, 0, lost)
        }
        Err(StepError::Garbage(why)) => {
            tracing::warn!(robot = slot.id, tick, %why, "dropping an answer that is not an action");
            (1, truncated, 1, lost)
        }
        Err(StepError::Raised(error)) => {
            slot.failed = Some(Box::new(ControllerFailed {
                tick: Some(tick),
                error,
            }));
            (1, truncated, 0, lost)
        }
    };
    if let Some(marks) = slot.marks.as_mut() {
        let t3 = crate::observe::timeline::monotonic_ns();
        for (kind, start, end) in [
            (Kind::Sense, t0, t1),
            (Kind::Decide, t1, t2),
            (Kind::Act, t2, t3),
        ] {
            marks.push(Mark {
                kind,
                tick,
                start,
                end,
                value: 0,
            });
        }
    }
    answered
}

/// Writes the engine's and the traced robots' marks where the merge reads them.
fn write_marks(
    s: &Scenario,
    dir: &std::path::Path,
    engine: Vec<Mark>,
    fleet: &mut Fleet,
) -> std::io::Result<()> {
    use crate::observe::timeline::{medium_out, robot_out};
    use shared::timeline::Recorder;
    if let Some(out) = medium_out(s, Some(dir)) {
        let mut r = Recorder::open(&out)?;
        engine.into_iter().for_each(|m| r.push(m));
    }
    for slot in &mut fleet.slots {
        if let (Some(marks), Some(out)) = (slot.marks.take(), robot_out(s, Some(dir), slot.id)) {
            let mut r = Recorder::open(&out)?;
            marks.into_iter().for_each(|m| r.push(m));
        }
    }
    Ok(())
}

/// Runs `s` in this process; with `trace_dir`, the traced robots' and the engine's
/// timelines are written there at the end (see [`crate::observe::timeline`]).
pub fn run_inproc(
    s: &Scenario,
    initial: &[(f64, f64, f64)],
    sink: &mut dyn TickSink,
    stop: &AtomicBool,
    events: &mut EventLog,
    trace_dir: Option<&std::path::Path>,
) -> Result<Ending> {
    let started = Instant::now();
    let done = AtomicBool::new(false);
    std::thread::scope(|scope| {
        if s.has_python() {
            scope.spawn(|| interrupt_python_on_stop(stop, &done));
        }
        let run = Run {
            s,
            sink,
            stop,
            events,
            started,
        };
        let ended = run_loop(run, initial, trace_dir);
        done.store(true, Ordering::Relaxed);
        ended
    })
}

/// Until `done`: once `stop` is set, interrupts the Python controllers every 100 ms (a
/// controller may catch one), so that a step that never returns ends.
fn interrupt_python_on_stop(stop: &AtomicBool, done: &AtomicBool) {
    while !done.load(Ordering::Relaxed) {
        if stop.load(Ordering::Relaxed) {
            robot_agent::python_door::interrupt();
        }
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
}

/// What a run's ticks read and report to, besides the medium and the robots.
struct Run<'a> {
    s: &'a Scenario,
    sink: &'a mut dyn TickSink,
    stop: &'a AtomicBool,
    events: &'a mut EventLog,
    /// When the run started (its events' wall seconds count from it).
    started: Instant,
}

fn run_loop(
    run: Run,
    initial: &[(f64, f64, f64)],
    trace_dir: Option<&std::path::Path>,
) -> Result<Ending> {
    let s = run.s;
    let mut medium = Medium::new(MediumParams::from_scenario(s), initial_truth(initial));
    let (mut fleet, unbuilt) = Fleet::new(s);
    let mut engine: Vec<Mark> = Vec::new();
    let ended = ticks(
        run,
        &mut medium,
        &mut fleet,
        &unbuilt,
        trace_dir.map(|_| &mut engine),
    );
    if let Some(d) = trace_dir {
        if let Err(e) = write_marks(s, d, engine, &mut fleet) {
            eprintln!(
                "trace: cannot write the in-process marks to {}: {e}",
                d.display()
            );
        }
    }
    ended
}

/// The ticks of [`run_loop`]; the engine's phases go to `engine` when traced.
fn ticks(
    run: Run,
    medium: &mut Medium,
    fleet: &mut Fleet,
    unbuilt: &[(u32, ControllerFailed)],
    mut engine: Option<&mut Vec<Mark>>,
) -> Result<Ending> {
    let Run {
        s,
        sink,
        stop,
        events,
        started,
    } = run;
    let mut mark = |kind: Kind, tick: u64, start: u64, end: Option<u64>, value: u64| {
        if let Some(e) = engine.as_deref_mut() {
            let end = end.unwrap_or_else(crate::observe::timeline::monotonic_ns);
            e.push(Mark {
                kind,
                tick,
                start,
                end,
                value,
            });
        }
    };
    let traced = s.trace.is_some();
    let now = || stamp(traced);
    for (id, failed) in unbuilt {
        stop_robot(medium, events, 0, 0.0, *id, failed)?;
    }
    let mut header = SnapshotHeader {
        robots: s.robots,
        ..Default::default()
    };
    let mut truth = Vec::new();
    let mut radio_log = match &s.radio_log {
        Some(p) => Some(
            RadioLog::create(p)
                .with_context(|| format!("creating the radio log {}", p.display()))?,
        ),
        None => None,
    };
    for tick in 0..=s.steps {
        if stop.load(Ordering::Relaxed) {
            return Ok(Ending::Interrupted);
        }
        header.tick = tick;
        header.live = medium.live();
        header.last = u32::from(tick == s.steps);
        // A region's robots, and chaos, come from the world the robots sense at `tick`.
        medium.faults_at(tick);
        let fault_events = |m: &Medium, events: &mut EventLog| {
            let wall = started.elapsed().as_secs_f64();
            radio_fault_events(&m.params().radio_faults, tick, wall, events)
        };
        if tick == s.steps {
            sink.tick(&header, &medium.world().robots)?;
            fault_events(medium, events)?;
            break;
        }
        // The tick's held broadcasts, decided before its frames (a delay model only).
        medium.offer(tick);
        if let Some(log) = radio_log.as_mut() {
            log.tick(medium, tick).context("writing the radio log")?;
        }
        let t0 = Instant::now();
        fleet.order_by_place(medium);
        let ordering = t0.elapsed();
        let robots_at = now();
        let decided = fleet.decide(medium, tick);
        mark(Kind::Robots, tick, robots_at, None, 0);
        let after = Tail {
            s,
            tick,
            started,
            ordering,
        };
        // The sink (metrics, files) reads the world the robots sensed: on a pool, it runs
        // on this thread over a copy while the pool steps the world, which is one thread's
        // work too, so the two share the cores the robots had.
        let (next, step) = if fleet.parallel() {
            truth.clone_from(&medium.world().robots);
            let mut stepped = None;
            let sunk = rayon::in_place_scope(|scope| {
                let (m, f, e, d, out) = (
                    &mut *medium,
                    &mut *fleet,
                    &mut *events,
                    &decided,
                    &mut stepped,
                );
                scope.spawn(move |_| *out = Some(after.run(m, f, e, d)));
                sink.tick(&header, &truth)
            });
            sunk?;
            stepped.context("the step did not run")??
        } else {
            sink.tick(&header, &medium.world().robots)?;
            after.run(medium, fleet, events, &decided)?
        };
        header = next;
        mark(Kind::Step, tick, step.0, Some(step.1), 0);
        mark(Kind::Dropped, tick, now(), None, decided.lost.into());
    }
    if let Some(log) = radio_log {
        log.finish().context("writing the radio log")?;
    }
    Ok(Ending::Completed)
}

/// The clock of a traced run's marks (monotonic ns), or 0 when nothing is traced.
fn stamp(traced: bool) -> u64 {
    if traced {
        crate::observe::timeline::monotonic_ns()
    } else {
        0
    }
}

/// What follows the robots' decisions in a tick.
#[derive(Clone, Copy)]
struct Tail<'a> {
    s: &'a Scenario,
    tick: u64,
    started: Instant,
    /// How long the slots took to be put in place order, for the tick's wall time.
    ordering: Duration,
}

impl Tail<'_> {
    /// The tick's fault events, the raised controllers stopped and the world stepped: the
    /// next tick's header, and when the step ran.
    fn run(
        self,
        medium: &mut Medium,
        fleet: &mut Fleet,
        events: &mut EventLog,
        decided: &Decided,
    ) -> Result<(SnapshotHeader, (u64, u64))> {
        let Self {
            s,
            tick,
            started,
            ordering,
        } = self;
        let now = || stamp(s.trace.is_some());
        let wall = started.elapsed().as_secs_f64();
        radio_fault_events(&medium.params().radio_faults, tick, wall, events)?;
        let t0 = Instant::now();
        let failures = fleet.failures();
        for (id, failed) in &failures {
            stop_robot(medium, events, tick, wall, *id, failed)?;
        }
        let step_at = now();
        medium.step_with(|i| fleet.action(i));
        let step_end = now();
        let header = SnapshotHeader {
            robots: s.robots,
            frames_sent: decided.frames,
            actions_received: decided.frames - decided.invalid - failures.len() as u32,
            invalid_samples: decided.invalid,
            truncated_neighbours: decided.truncated,
            dropped_broadcasts: decided.lost + medium.held_lost_to_dead(),
            delayed_broadcasts: medium.held_heard(),
            held_broadcasts: medium.held() as u32,
            step_wall_ns: (ordering + decided.wall + t0.elapsed()).as_nanos() as u64,
            ..Default::default()
        };
        Ok((header, (step_at, step_end)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::scenario::{Algorithm, FollowTiming, Noise};
    use shared::wire::RobotState;

    #[test]
    fn gather_puts_each_item_where_from_says_and_leaves_the_holes() {
        use rand::{seq::SliceRandom, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        for n in [0usize, 1, 2, 3, 10, 257] {
            for _ in 0..20 {
                let mut from: Vec<u32> = (0..n as u32).collect();
                from.shuffle(&mut rng);
                let items: Vec<String> = (0..n).map(|i| format!("item {i}")).collect();
                let want: Vec<String> = from.iter().map(|&k| items[k as usize].clone()).collect();
                let (mut got, mut holes) = (items.clone(), vec![String::new(); n]);
                gather(&mut got, &mut holes, &from);
                assert_eq!(got, want, "n = {n}");
                assert!(holes.iter().all(String::is_empty), "n = {n}");
            }
        }
    }

    /// `n` robots on a jittered lattice 0.3 apart, headings all different: dense enough
    /// that frames hold many neighbours and broadcasts.
    fn crowd(n: u32) -> Vec<(f64, f64, f64)> {
        (0..n)
            .map(|i| {
                let (row, col) = (f64::from(i / 8), f64::from(i % 8));
                let j = f64::from(i);
                (
                    col * 0.3 + 0.01 * (j * 1.7).sin(),
                    row * 0.3 + 0.01 * (j * 2.3).cos(),
                    j * 0.77,
                )
            })
            .collect()
    }

    #[test]
    fn controllers_reading_the_medium_in_place_decide_as_on_the_sensed_frame() {
        let variants: [(Algorithm, u32, FollowTiming); 6] = [
            (Algorithm::Improved, 2, FollowTiming::Sensed),
            (Algorithm::Improved, 2, FollowTiming::Signal),
            // More than anyone senses: every robot runs the LCS on the heard broadcasts.
            (Algorithm::Improved, 40, FollowTiming::Sensed),
            (Algorithm::Beta, 2, FollowTiming::Sensed),
            (Algorithm::AlphaContinuous, 2, FollowTiming::Sensed),
            (Algorithm::Alpha, 2, FollowTiming::Sensed),
        ];
        for (algorithm, alpha, follow_timing) in variants {
            let s = Scenario {
                robots: 48,
                algorithm: algorithm.clone(),
                alpha,
                follow_timing,
                noise: Noise::Thesis { percent: 10.0 },
                ..Scenario::default()
            };
            let mut medium =
                Medium::new(MediumParams::from_scenario(&s), initial_truth(&crowd(48)));
            let build = |id| robot_agent::build(&ControllerConfig::for_robot(&s, id)).unwrap();
            // On frames, each controller keeping its own previous frame: the robot process.
            let mut on_frames: Vec<Box<dyn Controller>> = (0..s.robots).map(build).collect();
            let (mut fleet, unbuilt) = Fleet::new(&s);
            assert!(unbuilt.is_empty());
            let (mut frame, mut scratch) = (Frame::boxed_zeroed(), SenseScratch::default());
            let (mut engine_scratch, mut heard, mut states) = (Scratch::default(), 0, Vec::new());
            for tick in 0..6 {
                let mut actions = vec![None; s.robots as usize];
                for (id, slot) in fleet.slots.iter_mut().enumerate() {
                    medium.sense_with(tick, id as u32, &mut frame, &mut scratch);
                    heard += frame.broadcast_count;
                    let want = on_frames[id].step(&frame);
                    let mut got = None;
                    decide_one(&medium, tick, slot, &mut got, &mut engine_scratch);
                    assert_eq!(got, Some(want), "{algorithm:?} robot {id} tick {tick}");
                    states.push(want.state);
                    actions[id] = got;
                }
                medium.step(&actions);
            }
            assert!(
                heard > 1000,
                "{algorithm:?}: frames should hold broadcasts ({heard})"
            );
            if algorithm == Algorithm::Improved && alpha == 40 {
                assert!(states.contains(&(RobotState::Coherence as u8)));
            }
        }
    }
}
