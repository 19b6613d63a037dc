//! Robust range estimates: one track per neighbour, of where it is relative to this robot.
//!
//! A reading is one noisy sample of a distance that changes by at most `2·d` a tick. But
//! how it changes is known to the robot: it moved `d` along its own compass heading, and
//! the neighbour moved `d` along the heading it broadcast (or, unheard, the one its BOM
//! orientation sector shows). So each tick a track is first moved by both steps and its
//! bearing clamped into the neighbour's BOM sector; then its range is corrected towards
//! the new reading by a Kalman gain: the track's variance grows each tick by the error a
//! step's quantised bearing can make ([`STEP_VARIANCE`]), and the reading's variance is
//! what the robot has learnt of its own sensor from how far its readings fall from its
//! predictions ([`Tracker::noise`]). With exact readings that variance is about zero and
//! the track follows its readings; with noisy ones it leans on the motion it knows.
//! Unlike a plain average of readings it does not lag behind a pair that separates (the
//! motion is predicted, not smoothed).
//!
//! - **Sharing** (`range_sharing = shared`): the neighbour's broadcast carries its own
//!   estimate of the pair (sent last tick); the track starts the tick from the mean of the
//!   two. The errors of the two robots' readings are independent in the thesis's model,
//!   so the mean has half the variance, and the two robots come to agree on the pair.
//! - **Vanished** (`vanished = hold`): a reading beyond `r` is not reported, so a missing
//!   neighbour is evidence of a range beyond `r`: its track is pulled towards `r + d` and
//!   still counts while its range is within `r` and it was sensed within [`HOLD_TICKS`].
//!   With `drop` a track ends the tick its neighbour is not sensed.
//! - Each track also remembers whether its pair was in the bridge annulus at its last
//!   tick, for the annulus hysteresis.
//!
//! A robot has at most [`MAX_TRACKS`] tracks (twice a frame's neighbours); the buffers are
//! allocated once, so a tick allocates nothing.

use super::avoidance::heading_of;
use crate::senses::Senses;
use shared::geometry::{bom_sector, bom_sector_centre, wrap_signed, BOM_SECTOR_WIDTH};
use shared::wire::{Broadcast, Neighbour, MAX_NEIGHBOURS};

/// The variance a track's range gains per tick of prediction, per `d²`: a step of `d`
/// whose bearing is known to within a BOM sector (±11.25°) misplaces the neighbour by up
/// to `d·sin(11.25°)`.
pub const STEP_VARIANCE: f64 = 0.038_060_233_744_356_62; // sin²(11.25°)

/// The readings a robot's estimate of its sensor's variance averages over (fewer at first).
pub const NOISE_MEMORY: f64 = 100.0;

/// Ticks a vanished neighbour is held after it was last sensed (`vanished = hold`).
pub const HOLD_TICKS: u64 = 3;

/// The most tracks a robot keeps.
pub const MAX_TRACKS: usize = 2 * MAX_NEIGHBOURS;

/// One neighbour's track.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Track {
    id: u32,
    /// The neighbour's offset from this robot, on axes of the compass (East, North).
    x: f64,
    y: f64,
    /// The neighbour's last known compass heading.
    heading: f64,
    /// The tick the offset is for.
    tick: u64,
    /// The last tick it was sensed.
    seen: u64,
    /// Whether the pair was in the bridge annulus at `tick`.
    annulus: bool,
    /// The variance of the range estimate.
    var: f64,
}

impl Track {
    fn range(&self) -> f64 {
        self.x.hypot(self.y)
    }
}

/// How a [`Tracker`] updates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackParams {
    /// Connectivity radius `r`.
    pub radius: f64,
    /// Step length `d`.
    pub step: f64,
    /// Start each tick from the mean with the neighbour's broadcast estimate.
    pub sharing: bool,
    /// Hold vanished neighbours.
    pub hold: bool,
}

/// One robot's tracks of its neighbours, and the neighbours it acts on this tick.
#[derive(Clone, Debug, Default)]
pub struct Tracker {
    tracks: Vec<Track>,
    /// Scratch for the tracks being rebuilt.
    next: Vec<Track>,
    /// This tick's neighbours, nearest first: the sensed ones at their tracked range, then
    /// (with hold) the vanished ones still counted.
    neighbours: Vec<Neighbour>,
    /// The mean of (innovation² − predicted variance) over the readings so far: what the
    /// sensor's own variance seems to be (floored at 0 where used).
    noise: f64,
    /// Readings averaged into `noise`, up to [`NOISE_MEMORY`].
    readings: f64,
}

/// The unit vector at angle `a`.
fn unit(a: f64) -> (f64, f64) {
    let (s, c) = a.sin_cos();
    (c, s)
}

impl Tracker {
    /// A tracker with no tracks, its buffers allocated.
    pub fn new() -> Self {
        Self {
            tracks: Vec::with_capacity(MAX_TRACKS),
            next: Vec::with_capacity(MAX_TRACKS),
            neighbours: Vec::with_capacity(MAX_NEIGHBOURS),
            noise: 0.0,
            readings: 0.0,
        }
    }

    /// The variance of one reading, as the robot has learnt it from its innovations.
    pub fn noise(&self) -> f64 {
        self.noise.max(0.0)
    }

    fn learn(&mut self, innovation: f64, predicted: f64) {
        self.readings = (self.readings + 1.0).min(NOISE_MEMORY);
        self.noise += (innovation * innovation - predicted - self.noise) / self.readings;
    }

    /// Corrects `t` (predicted, `k` ticks on) towards `reading`; returns the range.
    fn correct(&mut self, t: &mut Track, reading: f64, q: f64, learn: bool) -> f64 {
        let pred = t.range();
        let p_pred = t.var + q;
        let innovation = reading - pred;
        if learn {
            self.learn(innovation, p_pred);
        }
        let r = self.noise();
        let gain = if p_pred + r > 0.0 {
            p_pred / (p_pred + r)
        } else {
            1.0
        };
        t.var = (1.0 - gain) * p_pred;
        pred + gain * innovation
    }

    /// Updates every track with `frame` (sensed at its tick) and builds this tick's
    /// neighbours ([`Tracker::neighbours`]). With `estimate` false the neighbours keep
    /// their readings (the tracks still follow them, for the annulus memory).
    pub fn update<S: Senses + ?Sized>(&mut self, frame: &S, p: &TrackParams, estimate: bool) {
        let (tick, compass, me) = (frame.tick(), frame.compass(), frame.robot());
        let own = unit(compass);
        let mut next = std::mem::take(&mut self.next);
        next.clear();
        self.neighbours.clear();
        for n in frame.neighbours() {
            if next.len() == MAX_TRACKS {
                break;
            }
            let heard = heard_from(frame, n.id);
            let heading = heading_of(frame, n);
            let bearing = compass + bom_sector_centre(n.bearing_sector);
            let track = match self.tracks.iter().find(|t| t.id == n.id) {
                Some(old) => {
                    let mut t = *old;
                    if p.sharing {
                        if let Some(theirs) = heard.and_then(|b| reading_of(b, me)) {
                            // Two estimates of one distance: their mean, half the variance.
                            let mean = 0.5 * (t.range() + theirs);
                            scale_to(&mut t, mean);
                            t.var *= 0.5;
                        }
                    }
                    let q = advance(&mut t, tick, p.step, own, heading);
                    // The bearing into the sector the BOM reports, then the range towards
                    // the reading.
                    let a = t.y.atan2(t.x);
                    let half = BOM_SECTOR_WIDTH / 2.0;
                    let a = bearing + wrap_signed(a - bearing).clamp(-half, half);
                    let rho = self.correct(&mut t, n.range, q, true);
                    let (ux, uy) = unit(a);
                    (t.x, t.y) = (rho * ux, rho * uy);
                    t.seen = tick;
                    t
                }
                None => {
                    let (ux, uy) = unit(bearing);
                    Track {
                        id: n.id,
                        x: n.range * ux,
                        y: n.range * uy,
                        heading,
                        tick,
                        seen: tick,
                        annulus: false,
                        var: self.noise(),
                    }
                }
            };
            let mut sensed = *n;
            if estimate {
                // A sensed neighbour is within radio range: its estimate stays within `r`.
                sensed.range = track.range().min(p.radius);
            }
            next.push(Track { heading, ..track });
            self.neighbours.push(sensed);
        }
        if p.hold {
            for k in 0..self.tracks.len() {
                let old = self.tracks[k];
                if next.len() == MAX_TRACKS {
                    break;
                }
                if next.iter().any(|t| t.id == old.id) || tick.saturating_sub(old.seen) > HOLD_TICKS
                {
                    continue;
                }
                let mut t = old;
                let heading = t.heading;
                let q = advance(&mut t, tick, p.step, own, heading);
                // Not reported: its reading was beyond `r`, as if a step beyond it. With
                // exact readings that ends the track at once.
                let pulled = self.correct(&mut t, p.radius + p.step, q, false);
                scale_to(&mut t, pulled);
                if t.range() > p.radius {
                    continue;
                }
                next.push(t);
                if estimate && self.neighbours.len() < MAX_NEIGHBOURS {
                    self.neighbours.push(Neighbour {
                        id: t.id,
                        bearing_sector: bom_sector(t.y.atan2(t.x) - compass),
                        orientation_sector: bom_sector(t.heading - compass),
                        _pad: [0; 2],
                        range: t.range(),
                    });
                }
            }
        }
        self.next = std::mem::replace(&mut self.tracks, next);
        self.neighbours
            .sort_by(|a, b| a.range.total_cmp(&b.range).then(a.id.cmp(&b.id)));
    }

    /// This tick's neighbours, nearest first (after [`Tracker::update`]).
    pub fn neighbours(&self) -> &[Neighbour] {
        &self.neighbours
    }

    /// Writes into `inside` (cleared first) the neighbours in the bridge annulus this
    /// tick, by `annulus(neighbour, was inside at the last tick)`, and remembers it.
    pub fn mark_annulus(
        &mut self,
        annulus: impl Fn(&Neighbour, bool) -> bool,
        inside: &mut Vec<u32>,
    ) {
        inside.clear();
        for n in &self.neighbours {
            if let Some(t) = self.tracks.iter_mut().find(|t| t.id == n.id) {
                t.annulus = annulus(n, t.annulus);
                if t.annulus {
                    inside.push(n.id);
                }
            }
        }
    }

    /// The tracked range of `id`, if it has a track.
    pub fn range_of(&self, id: u32) -> Option<f64> {
        self.tracks.iter().find(|t| t.id == id).map(Track::range)
    }
}

/// Moves a track to `tick`: the neighbour's steps along `heading` less this robot's along
/// its compass (`own`), one per tick since the track's. Returns the variance the steps add.
fn advance(t: &mut Track, tick: u64, step: f64, own: (f64, f64), heading: f64) -> f64 {
    let k = tick.saturating_sub(t.tick) as f64;
    let (hx, hy) = unit(heading);
    t.x += k * step * (hx - own.0);
    t.y += k * step * (hy - own.1);
    t.tick = tick;
    k * step * step * STEP_VARIANCE
}

/// Scales a track's offset to `range` (a zero offset stays zero).
fn scale_to(t: &mut Track, range: f64) {
    let now = t.range();
    if now > 0.0 && range.is_finite() {
        let k = range.max(0.0) / now;
        t.x *= k;
        t.y *= k;
    }
}

/// The broadcast `frame` heard from `id`.
fn heard_from<S: Senses + ?Sized>(frame: &S, id: u32) -> Option<&Broadcast> {
    (0..frame.heard())
        .map(|k| frame.broadcast(k))
        .find(|b| b.sender == id)
}

/// What `b`'s sender broadcast as its range to `me`.
fn reading_of(b: &Broadcast, me: u32) -> Option<f64> {
    b.entries()
        .iter()
        .find(|e| e.id == me)
        .map(|e| e.range)
        .filter(|r| r.is_finite() && *r > 0.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controller::test_world::World;
    use std::f64::consts::FRAC_PI_2;

    const PARAMS: TrackParams = TrackParams {
        radius: 1.0,
        step: 0.1,
        sharing: false,
        hold: false,
    };

    /// Robot 0 and robot 1, 0.8 apart side by side, both heading East: their offset stays.
    fn pair() -> World {
        World::new(1.0, &[(0.0, 0.0, 0.0), (0.0, 0.8, 0.0)])
    }

    #[test]
    fn under_noise_a_single_outlier_reading_barely_moves_the_track() {
        let world = pair().with_noise(0.25, 5);
        let mut t = Tracker::new();
        for tick in 0..80 {
            t.update(&world.frame(0, tick, &[]), &PARAMS, true);
        }
        let before = t.neighbours()[0].range;
        assert!(
            (before - 0.8).abs() < 0.08,
            "the track has settled: {before}"
        );
        let mut f = world.frame(0, 80, &[]);
        f.neighbours[0].range = 0.3;
        t.update(&f, &PARAMS, true);
        let after = t.neighbours()[0].range;
        assert!(
            (after - 0.8).abs() < 0.1,
            "a reading 0.5 short moves the estimate by {}",
            before - after
        );
    }

    #[test]
    fn with_exact_readings_the_track_is_the_reading() {
        let mut t = Tracker::new();
        // Robot 0 heads East, robot 1 North from 0.5 above it: they separate by steps.
        for tick in 0..4u32 {
            let k = f64::from(tick);
            let (x, y) = (0.1 * k, 0.5 + 0.1 * k);
            let w = World::new(1.0, &[(x, 0.0, 0.0), (0.0, y, FRAC_PI_2)]);
            t.update(&w.frame(0, u64::from(tick), &[]), &PARAMS, true);
            let (r, truth) = (t.neighbours()[0].range, x.hypot(y));
            assert!(
                (r - truth).abs() < 1e-9,
                "tick {tick}: {r} for {truth}, no lag"
            );
        }
    }

    #[test]
    fn a_held_neighbour_counts_for_a_few_ticks_and_a_dropped_one_does_not() {
        let world = pair().with_noise(0.25, 3);
        let gone = World::new(1.0, &[(0.0, 0.0, 0.0)]);
        for hold in [false, true] {
            let p = TrackParams { hold, ..PARAMS };
            let mut t = Tracker::new();
            for tick in 0..40 {
                t.update(&world.frame(0, tick, &[]), &p, true);
            }
            t.update(&gone.frame(0, 40, &[]), &p, true);
            assert_eq!(t.neighbours().len(), usize::from(hold), "hold {hold}");
            for tick in 41..41 + HOLD_TICKS + 1 {
                t.update(&gone.frame(0, tick, &[]), &p, true);
            }
            assert!(t.neighbours().is_empty(), "held {HOLD_TICKS} ticks at most");
        }
    }
}
