//! Ground truth and the pure per-tick functions over it.

use crate::bom::BomRing;
use crate::delay::{Delays, Dropped, Held, TickDelay};
use crate::link::LinkLoss;
use crate::reach::{Near, Reach};
use crate::sensor::Ranges;
use shared::faults::{ChaosDraw, Line, RadioFault, RadioFaultKind};
use shared::geometry::{within_radius, wrap_angle, GridDirection};
use shared::rng::{derive, mix, unit_of, Domain};
use shared::scenario::{Noise, RadioLoss, Scenario, Timing};
use shared::wire::{Action, Broadcast, Frame, Neighbour, RobotTruth, MAX_NEIGHBOURS};
use std::sync::Arc;

/// What the medium needs of a scenario.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MediumParams {
    /// Fleet size.
    pub robots: u32,
    /// Connectivity radius `r`.
    pub radius: f64,
    /// Step length `d`.
    pub step_length: f64,
    /// Range noise.
    pub noise: Noise,
    /// Run seed.
    pub seed: u64,
    /// Exact axis-aligned moves (grid alpha).
    pub grid: bool,
    /// Loss of each broadcast on each link (lockstep; an async run's channel has its own).
    #[serde(default)]
    pub loss: RadioLoss,
    /// Radio faults (mute, deaf, partition, sensor faults), lockstep; none by default.
    #[serde(default)]
    pub radio_faults: Vec<RadioFault>,
    /// Whole ticks each kept broadcast is held on its link (lockstep); none by default.
    #[serde(default)]
    pub delay: Option<TickDelay>,
    /// The chaos specs whose faults the medium carries out (mute, deaf), lockstep.
    #[serde(default)]
    pub radio_chaos: Vec<ChaosDraw>,
}

/// What becomes of a broadcast offered on a link at a tick.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fate {
    /// Heard in the receiver's frame of the tick.
    Heard,
    /// Lost by the link or cut by a radio fault.
    Lost,
    /// Kept, and held this many ticks ([`crate::delay`]).
    Held(u64),
}

impl MediumParams {
    /// How far sensing looks: the radius widened by the most the noise can shrink a range.
    pub fn search_radius(&self) -> f64 {
        let (factor, extra) = self.noise.max_excess();
        self.radius * factor + extra
    }

    /// The spatial index sensing queries: the live robots of `truths` (robot `i` the
    /// `i`-th).
    pub fn reach_of<'a>(&self, truths: impl Iterator<Item = &'a RobotTruth>) -> Reach {
        let pts = truths
            .enumerate()
            .filter(|(_, r)| r.alive == 1)
            .map(|(i, r)| (i as u32, r.x, r.y, r.heading));
        Reach::build_headed(pts, self.search_radius())
    }

    /// The medium's part of a scenario.
    pub fn from_scenario(s: &Scenario) -> Self {
        Self {
            robots: s.robots,
            radius: s.radius,
            step_length: s.step_length,
            noise: s.noise,
            seed: s.seed,
            grid: s.algorithm.is_grid(),
            loss: match s.timing {
                Timing::Lockstep => s.asynchronous.radio_loss,
                Timing::Async => RadioLoss::default(),
            },
            radio_faults: match s.timing {
                Timing::Lockstep => s.faults.radio(s.seed, s.robots),
                Timing::Async => Vec::new(),
            },
            delay: match s.timing {
                Timing::Lockstep => {
                    TickDelay::new(s.asynchronous.radio_delay, s.asynchronous.physics_hz)
                }
                Timing::Async => None,
            },
            radio_chaos: match s.timing {
                Timing::Lockstep => s.faults.radio_chaos(),
                Timing::Async => Vec::new(),
            },
        }
    }

    /// The fate of the broadcast `from` (truth `b`) sent, offered to `id` (truth `a`) at
    /// `tick`: lost ([`MediumParams::delivers`]), else heard now or held.
    pub fn fate(&self, tick: u64, id: u32, from: u32, a: &RobotTruth, b: &RobotTruth) -> Fate {
        if !self.delivers(tick, id, from, a, b) {
            return Fate::Lost;
        }
        match self.delay.map_or(0, |d| d.ticks(self.seed, tick, from, id)) {
            0 => Fate::Heard,
            k => Fate::Held(k),
        }
    }

    /// The radio faults of `tick` in the world `truths` gives
    /// ([`shared::faults::radio_faults_at`]). Call at every tick before sensing it.
    pub fn faults_at<'a, I: IntoIterator<Item = &'a RobotTruth>>(
        &mut self,
        tick: u64,
        truths: impl FnOnce() -> I,
    ) {
        let (chaos, seed) = (&self.radio_chaos, self.seed);
        shared::faults::radio_faults_at(&mut self.radio_faults, chaos, seed, tick, truths);
    }

    /// Whether the broadcast `from` sent with its action of `tick − 1` reaches `id` at
    /// `tick`, the two `d` apart (truth). The draw is a hash of (seed, tick, sender,
    /// receiver) and a Gilbert–Elliott link's state a function of the same
    /// ([`crate::link`]): nothing depends on which engine or thread asks, or in what order.
    pub fn link_keeps(&self, tick: u64, id: u32, from: u32, d: f64) -> bool {
        let l = LinkLoss::new(self.loss);
        if l.is_none() {
            return true;
        }
        let link = self.link_seed(id, from);
        !l.lost(link_draw(link, tick), link, tick, d / self.radius)
    }

    /// Whether the broadcast `from` (truth `b`) sent reaches `id` (truth `a`) at `tick`:
    /// no radio fault cuts it ([`cut`]) and the link keeps it
    /// ([`MediumParams::link_keeps`]).
    pub fn delivers(&self, tick: u64, id: u32, from: u32, a: &RobotTruth, b: &RobotTruth) -> bool {
        if self
            .radio_faults
            .iter()
            .any(|f| cut(f, tick, id, from, a, b))
        {
            return false;
        }
        self.loss.is_none() || self.link_keeps(tick, id, from, apart(a, b))
    }

    /// The probability [`MediumParams::link_keeps`] loses that broadcast, for the log.
    pub fn link_loss(&self, tick: u64, id: u32, from: u32, d: f64) -> f64 {
        LinkLoss::new(self.loss).probability(self.link_seed(id, from), tick, d / self.radius)
    }

    /// The derived seed of the directed link `from` → `id`.
    pub fn link_seed(&self, id: u32, from: u32) -> u64 {
        derive(self.seed, Domain::Link, &[u64::from(from), u64::from(id)])
    }
}

/// Whether radio fault `f` loses the broadcast `from` (at `b`) sent to `id` (at `a`)
/// at `tick`. A robot exactly on a partition's line is on its far side (`x >= X`).
pub fn cut(f: &RadioFault, tick: u64, id: u32, from: u32, a: &RobotTruth, b: &RobotTruth) -> bool {
    if !f.active(tick) {
        return false;
    }
    match f.kind {
        RadioFaultKind::Mute => f.robots.contains(&from),
        RadioFaultKind::Deaf => f.robots.contains(&id),
        RadioFaultKind::Partition => match f.line {
            Some(Line::X(x)) => (a.x >= x) != (b.x >= x),
            Some(Line::Y(y)) => (a.y >= y) != (b.y >= y),
            None => false,
        },
        RadioFaultKind::SensorBias | RadioFaultKind::SensorFreeze => false,
    }
}

/// Range `m` as robot `id` measures it at `tick` under the sensor biases of `faults`.
fn biased(faults: &[RadioFault], tick: u64, id: u32, m: f64) -> f64 {
    faults
        .iter()
        .filter(|f| f.kind == RadioFaultKind::SensorBias && f.active(tick))
        .filter(|f| f.robots.contains(&id))
        .filter_map(|f| f.bias)
        .fold(m, |m, b| m * b.scale + b.offset)
}

/// The loss draw of a message on `link` at `tick` (apart from the chain's own draws).
fn link_draw(link: u64, tick: u64) -> f64 {
    unit_of(mix(mix(link ^ tick) ^ 3))
}

/// The true distance of two robots.
fn apart(a: &RobotTruth, b: &RobotTruth) -> f64 {
    (a.x - b.x).hypot(a.y - b.y)
}

/// The initial truth of robots at `(x, y, heading)`: alive, Forward, headings wrapped.
pub fn initial_truth(initial: &[(f64, f64, f64)]) -> Vec<RobotTruth> {
    initial
        .iter()
        .map(|&(x, y, h)| RobotTruth {
            x,
            y,
            heading: wrap_angle(h),
            state: 0,
            alive: 1,
            _pad: [0; 6],
        })
        .collect()
}

/// Every robot's truth, indexed by id.
#[derive(Clone, Debug, PartialEq)]
pub struct World {
    /// Poses, states and alive flags.
    pub robots: Vec<RobotTruth>,
}

/// Counters of one frame's sensing.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SenseStats {
    /// Neighbours left out for lack of frame capacity.
    pub truncated: u32,
    /// Broadcasts in flight from a sensed neighbour that the link lost (lockstep).
    pub lost: u32,
}

/// The medium's state across ticks: the world, the broadcasts in flight, and scratch.
#[derive(Debug)]
pub struct Medium {
    params: MediumParams,
    world: World,
    /// Broadcast of each robot sent with its last action, heard at the next tick; robot
    /// `id`'s is `in_flight[flight_at[id]]`.
    in_flight: Vec<Option<Broadcast>>,
    /// Where each robot's broadcast is in `in_flight`: the live robots in the index's
    /// place order, then the rest. Sensing reads a robot's neighbours' broadcasts, which
    /// are so mostly next to each other in memory (by id they are anywhere, ~0.5 KB
    /// apiece: a cache miss per neighbour).
    flight_at: Vec<u32>,
    /// What `in_flight` (and `flight_at`) were before the last step: the broadcasts
    /// heard at the tick before, from which [`Medium::recall_into`] rebuilds a robot's
    /// previous frame.
    heard_before: Vec<Option<Broadcast>>,
    heard_at: Vec<u32>,
    /// The ids in `in_flight`'s order, which the next step also moves the robots in.
    flight_order: Vec<u32>,
    /// The truth before the last step, kept only when a link's loss depends on distance
    /// or a partition on position (a recalled frame's links are the tick before's).
    truth_before: Vec<RobotTruth>,
    /// How often each robot was revived: a revived robot is another process.
    revivals: Vec<u32>,
    /// Whether each robot's last action stood: a step with no new action from it (a
    /// missed deadline, or an async robot slower than the physics) does what it last did.
    standing: Vec<bool>,
    reach: Reach,
    scratch: SenseScratch,
    /// Broadcasts held on their links (lockstep delays).
    delays: Delays,
    /// The frames kept for sensor-freezes of the robots it senses itself.
    freezer: crate::freeze::Freezer,
}

/// Working memory of one sensing: the candidates of a frame as [`nearness`] keys, each
/// shifted up by 32 bits over its place in `found` (ids are unique in a frame, so the
/// place never decides an order), and what the index gave of each. One per thread that
/// senses.
#[derive(Debug, Default)]
pub struct SenseScratch {
    keys: Vec<u128>,
    found: Vec<Near>,
}

/// A key whose unsigned order is nearest measured range first (`f64::total_cmp`), then
/// lowest id: one integer comparison where a closure compared a float and an id.
fn nearness(range: f64, id: u32) -> u128 {
    // `total_cmp`'s own mapping of a float to an ordered signed integer, then the sign
    // bit flipped so that unsigned order agrees.
    let mut b = range.to_bits() as i64;
    b ^= (((b >> 63) as u64) >> 1) as i64;
    (u128::from(b as u64 ^ (1 << 63)) << 32) | u128::from(id)
}

/// The (range, id) of a [`nearness`] key.
fn range_and_id(key: u128) -> (f64, u32) {
    let mut b = ((key >> 32) as u64 ^ (1 << 63)) as i64;
    // The mapping leaves the sign bit alone, so it is its own inverse.
    b ^= (((b >> 63) as u64) >> 1) as i64;
    (f64::from_bits(b as u64), key as u32)
}

/// What sensing reads of the world at one tick: every robot's truth and the broadcast
/// each sent with its last action. The medium reads its own vectors; a port worker reads
/// the world the medium handed it for the tick (`process::ports::sky`).
pub trait WorldView {
    /// Robot `id`'s truth; `id` is below the fleet size.
    fn truth(&self, id: u32) -> &RobotTruth;
    /// The broadcast robot `id` sent with its last action, heard at this tick.
    fn in_flight(&self, id: u32) -> Option<&Broadcast>;
    /// The held broadcasts robot `id` hears at this tick, after the others, and how many
    /// its frame had no slot for ([`crate::delay`]).
    fn arrivals(&self, _id: u32) -> (&[Held], u32) {
        (&[], 0)
    }
}

impl WorldView for Medium {
    fn truth(&self, id: u32) -> &RobotTruth {
        &self.world.robots[id as usize]
    }

    fn in_flight(&self, id: u32) -> Option<&Broadcast> {
        Medium::in_flight(self, id)
    }

    fn arrivals(&self, id: u32) -> (&[Held], u32) {
        Medium::arrivals(self, id)
    }
}

/// One tick's sensing: a world, its index ([`MediumParams::reach_of`]) and the run's
/// parameters. The same code senses in the medium, in its port workers and in process.
pub struct Sensing<'a, W: ?Sized> {
    /// The run's parameters.
    pub params: &'a MediumParams,
    /// The live robots of `world`, indexed.
    pub reach: &'a Reach,
    /// The world of the tick.
    pub world: &'a W,
}

impl<'a, W: WorldView + ?Sized> Sensing<'a, W> {
    /// Fills `frame` with what live robot `id` senses and hears at `tick`: neighbours
    /// whose measured range is within `r` (nearest first, at most [`MAX_NEIGHBOURS`]),
    /// and the broadcasts in flight from exactly those neighbours. Only the valid
    /// entries of `frame` are written (a frame is ~17 KB, mostly unused).
    pub fn frame(
        &self,
        tick: u64,
        id: u32,
        frame: &mut Frame,
        scratch: &mut SenseScratch,
    ) -> SenseStats {
        let (kept, stats) = self.neighbours(tick, id, &mut frame.neighbours, scratch);
        frame.tick = tick;
        frame.robot = id;
        frame.flags = 0;
        frame.compass = self.world.truth(id).heading;
        frame.neighbour_count = kept as u32;
        let mut heard = 0usize;
        let mut lost = 0u32;
        for n in &frame.neighbours[..kept] {
            if let Some(b) = self.world.in_flight(n.id) {
                match self.fate(tick, id, n.id) {
                    Fate::Heard => {
                        frame.broadcasts[heard].copy_valid_from(b);
                        heard += 1;
                    }
                    Fate::Lost => lost += 1,
                    Fate::Held(_) => {}
                }
            }
        }
        let (arrived, overflowed) = self.world.arrivals(id);
        for h in arrived {
            frame.broadcasts[heard].copy_valid_from(&h.broadcast);
            heard += 1;
        }
        frame.broadcast_count = heard as u32;
        SenseStats {
            lost: lost + overflowed,
            ..stats
        }
    }

    /// The broadcast live robot `id` hears at `tick` from its sensed neighbour `from`:
    /// the one in flight, unless the link loses or holds it ([`Sensing::fate`]).
    pub fn heard(&self, tick: u64, id: u32, from: u32) -> Option<&'a Broadcast> {
        let b = self.world.in_flight(from)?;
        (self.fate(tick, id, from) == Fate::Heard).then_some(b)
    }

    /// What becomes of `from`'s broadcast offered to `id` ([`MediumParams::fate`]).
    pub fn fate(&self, tick: u64, id: u32, from: u32) -> Fate {
        let p = self.params;
        if p.loss.is_none() && p.radio_faults.is_empty() && p.delay.is_none() {
            return Fate::Heard;
        }
        p.fate(tick, id, from, self.world.truth(id), self.world.truth(from))
    }

    /// The neighbours live robot `id` senses at `tick`, nearest first, into
    /// `neighbours[..kept]`; (kept, counters). Its frame is these, its compass (its
    /// heading) and [`Sensing::heard`] of each of them that has a broadcast, in
    /// their order: [`Sensing::frame`] writes exactly that, and the in-process engine
    /// reads the broadcasts in place instead.
    pub fn neighbours(
        &self,
        tick: u64,
        id: u32,
        neighbours: &mut [Neighbour; MAX_NEIGHBOURS],
        scratch: &mut SenseScratch,
    ) -> (usize, SenseStats) {
        let p = self.params;
        let me = *self.world.truth(id);
        let SenseScratch { keys, found } = scratch;
        keys.clear();
        found.clear();
        let ranges = Ranges::new(p.noise, p.seed, tick, id);
        // Whether a sensor bias may apply (else `biased` is the identity): asked once a
        // frame, not once a reading.
        let bias = (p.radio_faults.iter()).any(|f| f.kind == RadioFaultKind::SensorBias);
        // The index holds the truth's own poses: its offsets are the ones `distance`
        // and the BOM readings would compute from the truth.
        self.reach.within_near(me.x, me.y, p.search_radius(), |n| {
            if n.id == id {
                return;
            }
            let mut m = ranges.range(n.id, n.d2.sqrt());
            if bias {
                m = biased(&p.radio_faults, tick, id, m);
            }
            if within_radius(m, p.radius) {
                keys.push((nearness(m, n.id) << 32) | found.len() as u128);
                found.push(n);
            }
        });
        // Deterministic order whatever the index returns: nearest measured first, then id.
        // The order is total, so selecting the nearest before sorting them changes nothing.
        let kept = keys.len().min(MAX_NEIGHBOURS);
        if keys.len() > kept {
            keys.select_nth_unstable(kept);
        }
        keys[..kept].sort_unstable();
        let ring = BomRing::new(me.heading);
        for (slot, &key) in neighbours.iter_mut().zip(&keys[..kept]) {
            let (m, j) = range_and_id(key >> 32);
            let o = found[key as u32 as usize];
            let (bearing_sector, orientation_sector) = ring.readings(o.dx, o.dy, o.heading);
            *slot = Neighbour {
                id: j,
                bearing_sector,
                orientation_sector,
                _pad: [0; 2],
                range: m,
            };
        }
        let stats = SenseStats {
            truncated: (keys.len() - kept) as u32,
            lost: 0,
        };
        (kept, stats)
    }
}

impl Medium {
    /// A medium over the initial truth.
    pub fn new(params: MediumParams, initial: Vec<RobotTruth>) -> Self {
        let n = initial.len();
        let mut m = Self {
            params,
            world: World { robots: initial },
            in_flight: vec![None; n],
            flight_at: (0..n as u32).collect(),
            heard_before: vec![None; n],
            heard_at: (0..n as u32).collect(),
            flight_order: (0..n as u32).collect(),
            truth_before: Vec::new(),
            revivals: vec![0; n],
            standing: vec![false; n],
            reach: Reach::default(),
            scratch: SenseScratch::default(),
            delays: Delays::new(n),
            freezer: Default::default(),
        };
        m.reindex();
        m
    }

    /// The current truth.
    pub fn world(&self) -> &World {
        &self.world
    }

    /// The parameters.
    pub fn params(&self) -> &MediumParams {
        &self.params
    }

    /// The radio faults of `tick` in the world now ([`MediumParams::faults_at`]). Call at
    /// every tick before sensing it.
    pub fn faults_at(&mut self, tick: u64) {
        let robots = &self.world.robots;
        self.params.faults_at(tick, || robots);
    }

    /// Number of live robots.
    pub fn live(&self) -> u32 {
        self.world.robots.iter().filter(|r| r.alive == 1).count() as u32
    }

    /// Whether robot `id` is alive.
    pub fn is_alive(&self, id: u32) -> bool {
        self.world
            .robots
            .get(id as usize)
            .is_some_and(|r| r.alive == 1)
    }

    /// The live robots' ids, neighbours mostly close together (see [`Reach::ids`]).
    pub fn live_by_place(&self) -> impl Iterator<Item = u32> + '_ {
        self.reach.ids()
    }

    /// How often robot `id` was revived (0 for an unknown id).
    pub fn revivals(&self, id: u32) -> u32 {
        self.revivals.get(id as usize).copied().unwrap_or(0)
    }

    /// Marks a robot dead: it stops moving and radiating from now on. Its broadcast in
    /// flight stays (no one hears it: only sensed robots are heard, and it is no longer
    /// indexed; the next step drops it), so a frame sensed before the kill can be recalled.
    pub fn kill(&mut self, id: u32) {
        if let Some(r) = self.world.robots.get_mut(id as usize) {
            r.alive = 0;
            self.reindex();
        }
    }

    /// Brings a robot back at `pose` (or where it died).
    pub fn revive(&mut self, id: u32, pose: Option<(f64, f64, f64)>) {
        if let Some(r) = self.world.robots.get_mut(id as usize) {
            if let Some((x, y, h)) = pose {
                (r.x, r.y, r.heading) = (x, y, wrap_angle(h));
            }
            if r.alive != 1 {
                // Killed since the last step: its old broadcast is not the new robot's.
                self.in_flight[self.flight_at[id as usize] as usize] = None;
            }
            r.alive = 1;
            self.revivals[id as usize] += 1;
            self.standing[id as usize] = false;
            self.reindex();
        }
    }

    fn reindex(&mut self) {
        self.reach = self.params.reach_of(self.world.robots.iter());
    }

    /// Fills `frame` with what live robot `id` senses and hears at `tick` ([`Sensing::frame`]),
    /// or its kept frame while a sensor-freeze holds it ([`crate::freeze`]).
    pub fn sense_into(&mut self, tick: u64, id: u32, frame: &mut Frame) -> SenseStats {
        let mut scratch = std::mem::take(&mut self.scratch);
        let mut freezer = std::mem::take(&mut self.freezer);
        let stats = freezer.sense(&self.params.radio_faults, tick, id, frame, |f| {
            self.sensing().frame(tick, id, f, &mut scratch)
        });
        self.scratch = scratch;
        self.freezer = freezer;
        stats
    }

    /// [`Medium::sense_into`] with the caller's scratch, so that threads can sense at once.
    pub fn sense_with(
        &self,
        tick: u64,
        id: u32,
        frame: &mut Frame,
        scratch: &mut SenseScratch,
    ) -> SenseStats {
        self.sensing().frame(tick, id, frame, scratch)
    }

    /// [`Sensing::neighbours`] of this world.
    pub fn sense_neighbours(
        &self,
        tick: u64,
        id: u32,
        neighbours: &mut [Neighbour; MAX_NEIGHBOURS],
        scratch: &mut SenseScratch,
    ) -> (usize, SenseStats) {
        self.sensing().neighbours(tick, id, neighbours, scratch)
    }

    fn sensing(&self) -> Sensing<'_, Self> {
        Sensing {
            params: &self.params,
            reach: &self.reach,
            world: self,
        }
    }

    /// The broadcast robot `sender` sent with its last action, heard at this tick by the
    /// robots that sense it; `None` for none or an unknown id.
    pub fn in_flight(&self, sender: u32) -> Option<&Broadcast> {
        let at = *self.flight_at.get(sender as usize)?;
        self.in_flight[at as usize].as_ref()
    }

    /// Where the broadcast in flight from `sender` is kept (or `None` for an unknown
    /// id), without reading it: for a caller that fetches it into cache ahead of use.
    pub fn in_flight_slot(&self, sender: u32) -> Option<&Option<Broadcast>> {
        let at = *self.flight_at.get(sender as usize)?;
        self.in_flight.get(at as usize)
    }

    /// [`Sensing::heard`] of this world: what live robot `id` hears at `tick` from its
    /// sensed neighbour `from`.
    pub fn heard(&self, tick: u64, id: u32, from: u32) -> Option<&Broadcast> {
        self.sensing().heard(tick, id, from)
    }

    /// [`Sensing::fate`] of this world.
    pub fn fate(&self, tick: u64, id: u32, from: u32) -> Fate {
        self.sensing().fate(tick, id, from)
    }

    /// The held broadcasts live robot `id` hears at this tick after the others, and how
    /// many its frame had no slot for ([`Medium::offer`]).
    pub fn arrivals(&self, id: u32) -> (&[Held], u32) {
        if self.params.delay.is_none() {
            // Nothing is ever held: no need to read the robot's (empty) lists.
            return (&[], 0);
        }
        let d = &self.delays;
        match d.arrived.get(id as usize) {
            Some(a) => (a, d.overflowed[id as usize]),
            None => (&[], 0),
        }
    }

    /// The held broadcasts due at this tick that were not heard, and why.
    pub fn dropped_held(&self) -> &[(Held, Dropped)] {
        &self.delays.dropped
    }

    /// The held broadcasts due at this tick whose receiver was dead or frozen: lost like
    /// those a frame had no slot for, but counted here (neither has a frame sensed now).
    pub fn held_lost_to_dead(&self) -> u32 {
        let gone = (self.delays.dropped.iter()).filter(|d| d.1 != Dropped::Overflow);
        gone.count() as u32
    }

    /// The held broadcasts heard at this tick.
    pub fn held_heard(&self) -> u32 {
        self.delays.arrived.iter().map(Vec::len).sum::<usize>() as u32
    }

    /// The broadcasts held on their links now.
    pub fn held(&self) -> usize {
        self.delays.held()
    }

    /// Decides the links of `tick` with a delay model (every engine calls it once per
    /// tick, before the tick's frames, and nothing else then changes the world): holds
    /// each broadcast offered now that the link keeps for later ticks, and takes the ones
    /// due now, which the frames of `tick` hear after the undelayed ones ([`crate::delay`]).
    /// Without a delay model it does nothing.
    pub fn offer(&mut self, tick: u64) {
        if self.params.delay.is_none() {
            return;
        }
        let due = self.delays.start(tick);
        let n = self.world.robots.len();
        let mut undelayed = vec![0usize; n];
        let mut sent: Vec<Option<Arc<Broadcast>>> = vec![None; n];
        let mut neighbours = Box::new([Neighbour::EMPTY; MAX_NEIGHBOURS]);
        let mut scratch = std::mem::take(&mut self.scratch);
        let mut held = Vec::new();
        for id in 0..n as u32 {
            // A frozen robot senses nothing: nothing is offered to it.
            if !self.is_alive(id) || crate::freeze::frozen_at(&self.params.radio_faults, tick, id) {
                continue;
            }
            let (kept, _) = self.sense_neighbours(tick, id, &mut neighbours, &mut scratch);
            for nb in &neighbours[..kept] {
                let Some(b) = self.in_flight(nb.id) else {
                    continue;
                };
                match self.fate(tick, id, nb.id) {
                    Fate::Heard => undelayed[id as usize] += 1,
                    Fate::Lost => {}
                    Fate::Held(k) => {
                        let broadcast = sent[nb.id as usize]
                            .get_or_insert_with(|| Arc::new(*b))
                            .clone();
                        let (a, o) = (self.truth(id), self.truth(nb.id));
                        held.push((
                            tick + k,
                            Held {
                                receiver: id,
                                sender: nb.id,
                                offered: tick,
                                distance: apart(a, o),
                                broadcast,
                            },
                        ));
                    }
                }
            }
        }
        self.scratch = scratch;
        for (due, h) in held {
            self.delays.hold(due, h);
        }
        for h in due {
            let r = h.receiver as usize;
            if !self.is_alive(h.receiver) {
                self.delays.dropped.push((h, Dropped::Dead));
            } else if crate::freeze::frozen_at(&self.params.radio_faults, tick, h.receiver) {
                self.delays.dropped.push((h, Dropped::Frozen));
            } else if undelayed[r] + self.delays.arrived[r].len() >= MAX_NEIGHBOURS {
                self.delays.overflowed[r] += 1;
                self.delays.dropped.push((h, Dropped::Overflow));
            } else {
                self.delays.arrived[r].push(h);
            }
        }
    }

    /// Rebuilds the frame robot `id` was sensed at `tick`, the tick before the last step,
    /// from what it sensed then (`compass`, `neighbours` as that frame held them) and the
    /// broadcasts in flight then: equal to that frame but for `sent_at_ns` (0). With a
    /// delay model, after [`Medium::offer`] of the tick after (the held ones of `tick`
    /// are kept one tick, as the broadcasts in flight).
    pub fn recall_into(
        &self,
        tick: u64,
        id: u32,
        compass: f64,
        neighbours: &[Neighbour],
        frame: &mut Frame,
    ) {
        let kept = neighbours.len().min(MAX_NEIGHBOURS);
        frame.tick = tick;
        frame.sent_at_ns = 0;
        frame.robot = id;
        frame.flags = 0;
        frame.compass = compass;
        frame.neighbour_count = kept as u32;
        frame.neighbours[..kept].copy_from_slice(&neighbours[..kept]);
        let mut heard = 0usize;
        let truth = |i: u32| {
            self.truth_before
                .get(i as usize)
                .copied()
                .unwrap_or_default()
        };
        for n in &neighbours[..kept] {
            if let Some(b) = (self.heard_at.get(n.id as usize))
                .and_then(|&at| self.heard_before[at as usize].as_ref())
                .filter(|_| {
                    self.params.fate(tick, id, n.id, &truth(id), &truth(n.id)) == Fate::Heard
                })
            {
                frame.broadcasts[heard].copy_valid_from(b);
                heard += 1;
            }
        }
        for h in self
            .delays
            .arrived_before
            .get(id as usize)
            .into_iter()
            .flatten()
        {
            frame.broadcasts[heard].copy_valid_from(&h.broadcast);
            heard += 1;
        }
        frame.broadcast_count = heard as u32;
    }

    /// Steps the world from `tick` to `tick + 1`. `actions[i]` is robot `i`'s valid
    /// action for `tick`, or `None` when it missed the deadline or is dead.
    pub fn step(&mut self, actions: &[Option<Action>]) {
        self.step_with(|i| actions.get(i).and_then(Option::as_ref));
    }

    /// [`Medium::step`] with robot `i`'s action given by `action_of(i)`, for callers that
    /// keep actions in another order.
    pub fn step_with<'a>(&mut self, action_of: impl Fn(usize) -> Option<&'a Action>) {
        let p = &self.params;
        // Every entry of `in_flight` is written below.
        std::mem::swap(&mut self.in_flight, &mut self.heard_before);
        std::mem::swap(&mut self.flight_at, &mut self.heard_at);
        let partition = p
            .radio_faults
            .iter()
            .any(|f| f.kind == RadioFaultKind::Partition);
        if matches!(p.loss, RadioLoss::Distance { .. }) || partition {
            self.truth_before.clone_from(&self.world.robots);
        }
        // In the last step's order, the one the tick was decided in, so that the actions
        // (kept by the caller in that order) are read in turn; each robot moves alone,
        // so the order changes nothing else.
        for &id in &self.flight_order {
            let i = id as usize;
            let r = &mut self.world.robots[i];
            if r.alive != 1 {
                continue;
            }
            if let Some(a) = action_of(i) {
                self.standing[i] = a.stand == 1;
                r.heading = wrap_angle(a.heading);
                r.state = a.state;
            }
            let (dx, dy) = if self.standing[i] {
                (0.0, 0.0)
            } else if p.grid {
                GridDirection::nearest(r.heading).displacement(p.step_length)
            } else {
                (
                    p.step_length * r.heading.cos(),
                    p.step_length * r.heading.sin(),
                )
            };
            r.x += dx;
            r.y += dy;
        }
        self.reindex();
        // The broadcasts sent now, in the new place order (the order the next tick is
        // sensed in), the robots the index leaves out after.
        let (order, at) = (&mut self.flight_order, &mut self.flight_at);
        order.clear();
        order.extend(self.reach.ids());
        at.fill(u32::MAX);
        for (k, &id) in order.iter().enumerate() {
            at[id as usize] = k as u32;
        }
        for (id, place) in at.iter_mut().enumerate() {
            if *place == u32::MAX {
                *place = order.len() as u32;
                order.push(id as u32);
            }
        }
        for (slot, &id) in self.in_flight.iter_mut().zip(order.iter()) {
            let i = id as usize;
            let sent = (self.world.robots[i].alive == 1)
                .then(|| action_of(i))
                .flatten();
            match (sent, slot) {
                // Only the valid entries: a broadcast is ~0.5 KB, mostly unused.
                (Some(a), Some(b)) => b.copy_valid_from(&a.broadcast),
                (Some(a), slot) => *slot = Some(a.broadcast),
                (None, slot) => *slot = None,
            }
        }
    }
}

#[cfg(test)]
mod tests;
