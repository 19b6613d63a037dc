//! Neighbour-density turns (thesis §5.4, §5.6): a local coordinate system (LCS) built
//! from the robot's own ranges and the neighbour lists its neighbours broadcast, turned
//! into the body frame with the BOM bearings, then the densest quadrant of 1- and 2-hop
//! robots and the mean angle of the robots in it.
//!
//! The body frame has x straight ahead and y to the left (angles counter-clockwise from
//! the heading, as BOM sectors). Choices the thesis leaves open:
//! - Radio: every robot broadcasts every neighbour its frame reports (id, measured range;
//!   the medium reports those measured within `r`). Broadcasts from robots the receiver
//!   does not sense are ignored (they cannot be placed).
//! - Distances: `d_ab` is a's broadcast range to b, or b's to a, the mean when both are heard.
//! - Pair (r, s): among pairs with known `d_rs > 0` and `|sin θ_rs| ≥ min_sin` (default
//!   sin 15°), the one that localises most neighbours directly, then larger `|sin θ_rs|`,
//!   then lowest ids.
//! - Side test: n goes to s's side when `θ_sn` is within `side_tolerance` (default 1°) of
//!   `|θ_rn − θ_rs|`, or fits it better than the opposite-side angle; else the other side.
//! - Other 1-hop robots: trilaterated in rounds from m and the first two localised robots
//!   (r, s first) they have distances to; a robot with fewer than two such distances, or a
//!   range ≤ [`MIN_RANGE`], keeps its BOM position (sector centre at the measured range).
//! - Body frame: rotation and mirror fitted to the BOM bearings of *all* localised robots
//!   (r, s and the rest) by a circular mean; of the two mirror options the one with the
//!   smaller squared bearing residual wins, ties unmirrored. Each localised bearing is then
//!   clamped into the robot's own BOM sector (`clamp_to_sector`, default on: 25 % range
//!   noise otherwise makes the LCS bearings worse than the BOM's). With no usable pair,
//!   every 1-hop robot takes its BOM position.
//! - 2-hop robots (in a sensed neighbour's list, neither self nor sensed): trilaterated
//!   from the two hearers farthest apart, the candidate chosen by the other hearers'
//!   ranges or, with none, the one farther from m; heard by one robot only, placed beyond
//!   that hearer on the ray from m, so it counts in the hearer's quadrant.
//! - Quadrants: index 0 is 0°..90° from the heading, counter-clockwise; an angle on an edge
//!   goes counter-clockwise. Ties go to the quadrant whose mean is nearest straight ahead
//!   (the smallest turn), then to the lowest index. The mean angle is the unweighted
//!   circular mean.

use crate::senses::{broadcasts, Senses};
use shared::geometry::{bom_sector_centre, wrap_angle, wrap_signed, BOM_SECTOR_WIDTH};
use shared::wire::{Action, Broadcast, HeardNeighbour, Neighbour};
use std::collections::{BTreeMap, BTreeSet};
use std::f64::consts::FRAC_PI_2;

/// Ranges at or below this are too short to divide by; such robots keep a BOM position.
pub const MIN_RANGE: f64 = 1e-9;

/// Fills `action.broadcast` with every neighbour the frame reports, with its measured
/// range (the `K_m` and `D_m` of §5.4), flagging `follow` where `follow` says so (§5.3).
pub fn fill_broadcast<S: Senses + ?Sized>(
    action: &mut Action,
    frame: &S,
    follow: impl Fn(&Neighbour) -> bool,
) {
    for n in frame.neighbours() {
        // Frame and broadcast share the capacity, so this never runs out of room.
        action.broadcast.push(HeardNeighbour {
            id: n.id,
            follow: u8::from(follow(n)),
            range: n.range,
            ..HeardNeighbour::EMPTY
        });
    }
}

/// Tuning of the LCS construction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LcsParams {
    /// Smallest `|sin|` of the angle at m between two anchors; below it m and the anchors
    /// are taken as collinear and the side test as meaningless.
    pub min_sin: f64,
    /// How far, in radians, `θ_sn` may differ from `|θ_rn − θ_rs|` and still put n on s's
    /// side outright (§5.4: "some difference needs to be tolerated").
    pub side_tolerance: f64,
    /// Whether a localised robot's bearing is clamped into its own BOM sector. The true
    /// bearing lies in that sector, so with exact readings clamping only moves an estimate
    /// closer; with noisy ranges it caps the bearing error at one sector width.
    pub clamp_to_sector: bool,
}

impl Default for LcsParams {
    fn default() -> Self {
        Self {
            min_sin: 15f64.to_radians().sin(),
            side_tolerance: 1f64.to_radians(),
            clamp_to_sector: true,
        }
    }
}

/// Distances between other robots, as heard in the broadcasts of sensed neighbours.
#[derive(Clone, Debug, Default)]
pub struct Distances {
    /// (low id, high id) → (sum of readings, number of readings).
    map: BTreeMap<(u32, u32), (f64, u32)>,
}

impl Distances {
    /// Collects `d_ab` from every broadcast of a robot in `neighbours` (not `me`).
    pub fn heard<'b>(
        me: u32,
        neighbours: &[Neighbour],
        broadcasts: impl IntoIterator<Item = &'b Broadcast>,
    ) -> Self {
        let sensed: BTreeSet<u32> = neighbours.iter().map(|n| n.id).collect();
        let mut map = BTreeMap::new();
        for b in broadcasts {
            if b.sender == me || !sensed.contains(&b.sender) {
                continue;
            }
            for e in b.entries() {
                if e.id == me || e.id == b.sender || !(e.range.is_finite() && e.range > 0.0) {
                    continue;
                }
                let key = (b.sender.min(e.id), b.sender.max(e.id));
                let slot = map.entry(key).or_insert((0.0, 0));
                slot.0 += e.range;
                slot.1 += 1;
            }
        }
        Self { map }
    }

    /// The mean heard distance between `a` and `b`, if any was heard.
    pub fn get(&self, a: u32, b: u32) -> Option<f64> {
        self.map
            .get(&(a.min(b), a.max(b)))
            .map(|&(sum, count)| sum / f64::from(count))
    }

    /// Records a distance (tests and callers with other sources).
    pub fn insert(&mut self, a: u32, b: u32, d: f64) {
        let slot = self.map.entry((a.min(b), a.max(b))).or_insert((0.0, 0));
        slot.0 += d;
        slot.1 += 1;
    }

    fn usable(&self, a: u32, b: u32) -> Option<f64> {
        self.get(a, b).filter(|d| *d > MIN_RANGE)
    }
}

/// The angle at m in the triangle (a, m, b) by the cosine rule, from the two sides at m
/// and the side opposite. The argument is clamped because noisy sides need not close.
pub fn angle_at_m(d_ma: f64, d_mb: f64, d_ab: f64) -> f64 {
    let c = (d_ma * d_ma + d_mb * d_mb - d_ab * d_ab) / (2.0 * d_ma * d_mb);
    c.clamp(-1.0, 1.0).acos()
}

/// A local coordinate system: m at the origin, r on the positive x axis, s above it.
#[derive(Clone, Debug, PartialEq)]
pub struct Lcs {
    /// The robot on the positive x axis.
    pub r: u32,
    /// The robot with a positive y.
    pub s: u32,
    /// Localised 1-hop robots (r and s first) as (id, x, y), in the order they were placed.
    pub positions: Vec<(u32, f64, f64)>,
}

/// Builds the LCS of §5.4 from the robot's own readings and heard distances; `None` when
/// no pair (r, s) is usable.
pub fn build_lcs(neighbours: &[Neighbour], d: &Distances, params: &LcsParams) -> Option<Lcs> {
    let mut usable: Vec<(u32, f64)> = neighbours
        .iter()
        .filter(|n| n.range.is_finite() && n.range > MIN_RANGE)
        .map(|n| (n.id, n.range))
        .collect();
    usable.sort_by_key(|u| u.0);
    usable.dedup_by_key(|u| u.0);

    // (directly localisable count, |sin θ_rs|, r index, s index, θ_rs)
    let mut best: Option<(usize, f64, usize, usize, f64)> = None;
    for i in 0..usable.len() {
        for j in i + 1..usable.len() {
            let ((r, d_mr), (s, d_ms)) = (usable[i], usable[j]);
            let Some(d_rs) = d.usable(r, s) else { continue };
            let theta = angle_at_m(d_mr, d_ms, d_rs);
            let sin = theta.sin();
            if sin < params.min_sin {
                continue;
            }
            let count = usable
                .iter()
                .filter(|&&(n, _)| {
                    n != r && n != s && d.usable(r, n).is_some() && d.usable(s, n).is_some()
                })
                .count();
            if best.is_none_or(|(c, bs, ..)| count > c || (count == c && sin > bs)) {
                best = Some((count, sin, i, j, theta));
            }
        }
    }
    let (_, _, i, j, theta_rs) = best?;
    let ((r, d_mr), (s, d_ms)) = (usable[i], usable[j]);
    let mut positions = vec![
        (r, d_mr, 0.0),
        (s, d_ms * theta_rs.cos(), d_ms * theta_rs.sin()),
    ];
    // Rounds: a robot placed in one round can anchor the others in the next.
    loop {
        let mut progress = false;
        for &(n, d_mn) in &usable {
            if positions.iter().any(|p| p.0 == n) {
                continue;
            }
            if let Some((x, y)) = trilaterate(n, d_mn, &positions, d, params) {
                positions.push((n, x, y));
                progress = true;
            }
        }
        if !progress {
            break;
        }
    }
    Some(Lcs { r, s, positions })
}

/// Places 1-hop robot `n` (range `d_mn`) from m and the first two placed anchors it has
/// distances to and that are not collinear with m. With anchors (r, s) this is exactly the
/// thesis's `n_x = d_mn cos θ_rn`, `n_y = ±d_mn sin θ_rn` with its side test.
fn trilaterate(
    n: u32,
    d_mn: f64,
    placed: &[(u32, f64, f64)],
    d: &Distances,
    params: &LcsParams,
) -> Option<(f64, f64)> {
    let anchors: Vec<(f64, f64, f64)> = placed
        .iter()
        .filter_map(|&(a, x, y)| d.usable(a, n).map(|d_an| (x, y, d_an)))
        .collect();
    for i in 0..anchors.len() {
        for j in i + 1..anchors.len() {
            let ((ax, ay, d_an), (qx, qy, d_qn)) = (anchors[i], anchors[j]);
            let (phi_a, phi_q) = (ay.atan2(ax), qy.atan2(qx));
            if (phi_q - phi_a).sin().abs() < params.min_sin {
                continue;
            }
            let theta_an = angle_at_m(ax.hypot(ay), d_mn, d_an);
            let theta_qn = angle_at_m(qx.hypot(qy), d_mn, d_qn);
            let (plus, minus) = (phi_a + theta_an, phi_a - theta_an);
            let err_plus = (theta_qn - wrap_signed(plus - phi_q).abs()).abs();
            let err_minus = (theta_qn - wrap_signed(minus - phi_q).abs()).abs();
            let phi = if err_plus <= params.side_tolerance || err_plus <= err_minus {
                plus
            } else {
                minus
            };
            return Some((d_mn * phi.cos(), d_mn * phi.sin()));
        }
    }
    None
}

/// The rigid map from an LCS into the body frame: an optional mirror (y → −y), then a
/// rotation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BodyFit {
    /// Rotation applied after the mirror, radians.
    pub rotation: f64,
    /// Whether the LCS is mirrored first.
    pub mirrored: bool,
    /// Sum of squared bearing residuals (radians²) against the BOM sector centres.
    pub residual: f64,
}

impl BodyFit {
    /// An LCS point in the body frame.
    pub fn apply(&self, x: f64, y: f64) -> (f64, f64) {
        let y = if self.mirrored { -y } else { y };
        let (s, c) = self.rotation.sin_cos();
        (x * c - y * s, x * s + y * c)
    }
}

/// Fits the LCS to the BOM bearings of its localised robots (§5.6), trying both mirrors.
pub fn fit_body_frame(lcs: &Lcs, neighbours: &[Neighbour]) -> BodyFit {
    let sector = |id: u32| {
        neighbours
            .iter()
            .find(|n| n.id == id)
            .map(|n| n.bearing_sector)
    };
    let fit = |mirrored: bool| {
        let deltas: Vec<f64> = lcs
            .positions
            .iter()
            .filter_map(|&(id, x, y)| {
                let y = if mirrored { -y } else { y };
                sector(id).map(|k| wrap_signed(bom_sector_centre(k) - y.atan2(x)))
            })
            .collect();
        let rotation = circular_mean(deltas.iter().copied()).unwrap_or(0.0);
        let residual = deltas
            .iter()
            .map(|dl| wrap_signed(dl - rotation).powi(2))
            .sum();
        BodyFit {
            rotation,
            mirrored,
            residual,
        }
    };
    let (plain, mirror) = (fit(false), fit(true));
    if mirror.residual < plain.residual {
        mirror
    } else {
        plain
    }
}

/// How a robot's body-frame position was found.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fix {
    /// Localised in the LCS and rotated into the body frame.
    Lcs,
    /// Its BOM bearing sector centre at its measured range.
    Bom,
    /// A 2-hop robot trilaterated from two or more hearers.
    Trilaterated,
    /// A 2-hop robot heard by one usable hearer, placed beyond it.
    Hearer,
}

/// A robot placed in the body frame (x ahead, y to the left).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Placed {
    /// Its id.
    pub id: u32,
    /// Ahead.
    pub x: f64,
    /// To the left.
    pub y: f64,
    /// How it was placed.
    pub fix: Fix,
}

impl Placed {
    /// Its bearing relative to the heading, in `(-π, π]`.
    pub fn angle(&self) -> f64 {
        self.y.atan2(self.x)
    }
}

/// What a robot knows of where its 1- and 2-hop neighbours are.
#[derive(Clone, Debug, PartialEq)]
pub struct LocalMap {
    /// Sensed robots, by id.
    pub one_hop: Vec<Placed>,
    /// Robots in sensed robots' lists that are neither sensed nor self, by id.
    pub two_hop: Vec<Placed>,
    /// The LCS, when one could be built.
    pub lcs: Option<Lcs>,
    /// Its fit into the body frame.
    pub fit: Option<BodyFit>,
}

/// The point at the same distance whose bearing is the nearest one inside BOM `sector`.
fn clamp_into_sector(x: f64, y: f64, sector: u8) -> (f64, f64) {
    let c = bom_sector_centre(sector);
    let half = BOM_SECTOR_WIDTH / 2.0;
    let a = c + wrap_signed(y.atan2(x) - c).clamp(-half, half);
    let rho = x.hypot(y);
    (rho * a.cos(), rho * a.sin())
}

fn bom_position(n: &Neighbour) -> (f64, f64) {
    let (s, c) = bom_sector_centre(n.bearing_sector).sin_cos();
    (n.range * c, n.range * s)
}

/// Places every 1-hop and 2-hop robot of robot `me` in its body frame.
pub fn local_map<'b>(
    me: u32,
    neighbours: &[Neighbour],
    broadcasts: impl IntoIterator<Item = &'b Broadcast> + Clone,
    params: &LcsParams,
) -> LocalMap {
    let mut own: Vec<Neighbour> = neighbours.iter().copied().filter(|n| n.id != me).collect();
    own.sort_by_key(|n| n.id);
    own.dedup_by_key(|n| n.id);
    let d = Distances::heard(me, &own, broadcasts.clone());
    let lcs = build_lcs(&own, &d, params);
    let fit = lcs.as_ref().map(|l| fit_body_frame(l, &own));

    let one_hop: Vec<Placed> = own
        .iter()
        .map(|n| {
            let located = lcs.as_ref().zip(fit).and_then(|(l, f)| {
                l.positions
                    .iter()
                    .find(|p| p.0 == n.id)
                    .map(|p| f.apply(p.1, p.2))
                    .map(|(x, y)| {
                        if params.clamp_to_sector {
                            clamp_into_sector(x, y, n.bearing_sector)
                        } else {
                            (x, y)
                        }
                    })
            });
            match located {
                Some((x, y)) => Placed {
                    id: n.id,
                    x,
                    y,
                    fix: Fix::Lcs,
                },
                None => {
                    let (x, y) = bom_position(n);
                    Placed {
                        id: n.id,
                        x,
                        y,
                        fix: Fix::Bom,
                    }
                }
            }
        })
        .collect();

    // 2-hop id → (hearer position, hearer's range to it), hearers in id order.
    let mut heard: BTreeMap<u32, Vec<Hearing>> = BTreeMap::new();
    // Each sender read once: a frame may sit in shared memory that another process can
    // still write, so a second read could disagree with the first.
    let mut hearers: Vec<(u32, &Placed, &Broadcast)> = broadcasts
        .into_iter()
        .filter_map(|b| {
            let sender = b.sender;
            let h = one_hop.iter().find(|p| p.id == sender)?;
            (sender != me).then_some((sender, h, b))
        })
        .collect();
    hearers.sort_by_key(|&(sender, ..)| sender);
    hearers.dedup_by_key(|&mut (sender, ..)| sender);
    for (sender, h, b) in hearers {
        for e in b.entries() {
            if e.id == me || e.id == sender || !e.range.is_finite() {
                continue;
            }
            if one_hop.iter().any(|p| p.id == e.id) {
                continue;
            }
            let list = heard.entry(e.id).or_default();
            if !list.iter().any(|(p, _)| *p == (h.x, h.y)) {
                list.push(((h.x, h.y), e.range.max(0.0)));
            }
        }
    }
    let two_hop = heard
        .into_iter()
        .map(|(id, hs)| place_two_hop(id, &hs))
        .collect();
    LocalMap {
        one_hop,
        two_hop,
        lcs,
        fit,
    }
}

/// A hearer's body-frame position and the range it broadcast to a 2-hop robot.
type Hearing = ((f64, f64), f64);

fn place_two_hop(id: u32, hearers: &[Hearing]) -> Placed {
    // The two hearers farthest apart give the best-conditioned circle intersection.
    let mut pair: Option<(usize, usize, f64)> = None;
    for i in 0..hearers.len() {
        for j in i + 1..hearers.len() {
            let ((ax, ay), _) = hearers[i];
            let ((bx, by), _) = hearers[j];
            let base = (bx - ax).hypot(by - ay);
            if base > MIN_RANGE && pair.is_none_or(|p| base > p.2) {
                pair = Some((i, j, base));
            }
        }
    }
    if let Some((i, j, base)) = pair {
        let (((ax, ay), d1), ((bx, by), d2)) = (hearers[i], hearers[j]);
        let a = (d1 * d1 - d2 * d2 + base * base) / (2.0 * base);
        let h = (d1 * d1 - a * a).max(0.0).sqrt();
        let (ux, uy) = ((bx - ax) / base, (by - ay) / base);
        let (cx, cy) = (ax + a * ux, ay + a * uy);
        let cands = [(cx - h * uy, cy + h * ux), (cx + h * uy, cy - h * ux)];
        let others: Vec<_> = (0..hearers.len()).filter(|&k| k != i && k != j).collect();
        let score = |(x, y): (f64, f64)| -> (f64, f64) {
            let resid: f64 = others
                .iter()
                .map(|&k| {
                    let ((hx, hy), dk) = hearers[k];
                    ((x - hx).hypot(y - hy) - dk).powi(2)
                })
                .sum();
            // Lower residual first; without other hearers, farther from m (m does not
            // sense it, so it is likely beyond m's range).
            (resid, -x.hypot(y))
        };
        let (s0, s1) = (score(cands[0]), score(cands[1]));
        let (x, y) = if s1 < s0 { cands[1] } else { cands[0] };
        return Placed {
            id,
            x,
            y,
            fix: Fix::Trilaterated,
        };
    }
    let ((hx, hy), dh) = hearers[0];
    let norm = hx.hypot(hy);
    let (x, y) = if norm > MIN_RANGE {
        (hx + dh * hx / norm, hy + dh * hy / norm)
    } else {
        (hx, hy)
    };
    Placed {
        id,
        x,
        y,
        fix: Fix::Hearer,
    }
}

/// The quadrant `0..4` of a body-frame angle; 0 is 0°..90° counter-clockwise of the
/// heading, and an angle on an edge belongs to the quadrant counter-clockwise of it.
pub fn quadrant_of(angle: f64) -> usize {
    ((wrap_angle(angle) / FRAC_PI_2).floor() as usize).min(3)
}

/// The circular mean of some angles, `None` when they cancel out or there are none.
pub fn circular_mean(angles: impl IntoIterator<Item = f64>) -> Option<f64> {
    let (s, c) = angles
        .into_iter()
        .fold((0.0, 0.0), |(s, c), a| (s + a.sin(), c + a.cos()));
    (s.hypot(c) > 1e-12).then(|| s.atan2(c))
}

/// The densest quadrant and where to turn.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Density {
    /// The chosen quadrant `0..4`.
    pub quadrant: usize,
    /// 1- and 2-hop robots per quadrant.
    pub counts: [usize; 4],
    /// The circular mean bearing of the robots in the chosen quadrant, relative to the
    /// heading, in `(-π, π]`.
    pub mean_angle: f64,
}

/// Counts 1- and 2-hop robots per quadrant and picks the densest (§5.4's `Ndensity`).
pub fn densest_quadrant(map: &LocalMap) -> Option<Density> {
    let mut counts = [0usize; 4];
    let mut sums = [(0.0f64, 0.0f64); 4];
    for p in map.one_hop.iter().chain(&map.two_hop) {
        let a = p.angle();
        let q = quadrant_of(a);
        counts[q] += 1;
        sums[q].0 += a.sin();
        sums[q].1 += a.cos();
    }
    let max = *counts.iter().max()?;
    if max == 0 {
        return None;
    }
    let mut best: Option<(usize, f64)> = None;
    for q in (0..4).filter(|&q| counts[q] == max) {
        // All in one quadrant, so the sum cannot vanish.
        let mean = sums[q].0.atan2(sums[q].1);
        if best.is_none_or(|(_, m)| mean.abs() < m.abs()) {
            best = Some((q, mean));
        }
    }
    best.map(|(quadrant, mean_angle)| Density {
        quadrant,
        counts,
        mean_angle,
    })
}

/// Where the frame's robot should turn to reconnect: the mean bearing of its densest quadrant,
/// relative to its heading. `None` when it knows of no robot at all.
pub fn density_turn<S: Senses + ?Sized>(frame: &S, params: &LcsParams) -> Option<Density> {
    let map = local_map(frame.robot(), frame.neighbours(), broadcasts(frame), params);
    densest_quadrant(&map)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controller::test_world::World;
    use proptest::prelude::*;
    use rand::{Rng, SeedableRng};
    use std::f64::consts::{PI, TAU};

    const HALF_SECTOR: f64 = BOM_SECTOR_WIDTH / 2.0;

    /// Robot 0 at the origin with `heading`, neighbours 1.. at (range, relative angle).
    fn layout(heading: f64, polar: &[(f64, f64)], radius: f64) -> World {
        let mut robots = vec![(0.0, 0.0, heading)];
        for (k, &(rho, rel)) in polar.iter().enumerate() {
            let a = heading + rel;
            robots.push((rho * a.cos(), rho * a.sin(), 0.7 * k as f64));
        }
        World::new(radius, &robots)
    }

    /// True body-frame position of each neighbour of robot 0.
    fn truth(polar: &[(f64, f64)]) -> Vec<(u32, f64, f64)> {
        polar
            .iter()
            .enumerate()
            .map(|(k, &(rho, rel))| (k as u32 + 1, rho * rel.cos(), rho * rel.sin()))
            .collect()
    }

    fn map_of(world: &World, tick: u64) -> LocalMap {
        map_with(world, tick, &LcsParams::default())
    }

    fn map_with(world: &World, tick: u64, params: &LcsParams) -> LocalMap {
        let heard = world.neighbour_lists(tick);
        let f = world.frame(0, tick, &heard);
        local_map(0, f.neighbours(), f.broadcasts(), params)
    }

    /// (position error, |bearing error|, true distance) of every sensed neighbour; with
    /// noise a neighbour measured beyond the radius is not sensed and is left out.
    fn errors(map: &LocalMap, truth: &[(u32, f64, f64)]) -> Vec<(f64, f64, f64)> {
        truth
            .iter()
            .filter_map(|&(id, x, y)| {
                let p = map.one_hop.iter().find(|p| p.id == id)?;
                let e = (p.x - x).hypot(p.y - y);
                Some((e, wrap_signed(p.angle() - y.atan2(x)).abs(), x.hypot(y)))
            })
            .collect()
    }

    /// 3-10 neighbours of robot 0 within range 1, in distinct 30° slots jittered by ±3°
    /// (so at least 24° apart, more than a BOM sector), at ranges 0.25-1.
    fn separated_layout() -> impl Strategy<Value = (f64, Vec<(f64, f64)>)> {
        (3usize..=10)
            .prop_flat_map(|k| {
                (
                    0.0..TAU,
                    prop::sample::subsequence((0..12).collect::<Vec<u32>>(), k),
                    prop::collection::vec((0.25f64..1.0, -3f64..3.0), k),
                )
            })
            .prop_map(|(heading, slots, jit)| {
                let polar = slots
                    .iter()
                    .zip(jit)
                    .map(|(&s, (rho, j))| (rho, (f64::from(s) * 30.0 + j).to_radians()))
                    .collect();
                (heading, polar)
            })
    }

    // The bound: with exact ranges and distances the LCS is congruent to the truth, so
    // the only error is the fitted rotation, a circular mean of per-robot quantisation
    // errors each within ±11.25°, hence itself within ±11.25°. A point at distance d
    // turned by at most 11.25° moves at most 2·d·sin(11.25°/2) (the chord). A robot left
    // on its BOM position has the same angular bound and an exact range.
    fn chord_bound(d: f64) -> f64 {
        2.0 * d * (HALF_SECTOR / 2.0).sin() + 1e-6
    }

    proptest! {
        #[test]
        fn exact_readings_localise_every_neighbour_within_the_bom_error(
            (heading, polar) in separated_layout()
        ) {
            // Radius 2: every neighbour hears every other, so all distances are known. The
            // bound holds for the fitted LCS itself, not only after clamping to sectors.
            for clamp_to_sector in [false, true] {
                let params = LcsParams { clamp_to_sector, ..LcsParams::default() };
                let map = map_with(&layout(heading, &polar, 2.0), 0, &params);
                prop_assert!(map.lcs.is_some());
                prop_assert_eq!(map.one_hop.len(), polar.len());
                prop_assert!(map.one_hop.iter().all(|p| p.fix == Fix::Lcs), "{:?}", map.one_hop);
                for (e, ang, d) in errors(&map, &truth(&polar)) {
                    prop_assert!(ang <= HALF_SECTOR + 1e-6, "angle error {}°", ang.to_degrees());
                    prop_assert!(e <= chord_bound(d), "error {e} at distance {d}");
                }
            }
        }

        #[test]
        fn with_only_the_distances_in_range_every_neighbour_is_still_within_the_bom_error(
            (heading, polar) in separated_layout()
        ) {
            // Radius 1: neighbours farther than 1 apart do not hear each other; those not
            // localisable keep their BOM position, which obeys the same bound.
            let map = map_of(&layout(heading, &polar, 1.0), 0);
            prop_assert_eq!(map.one_hop.len(), polar.len());
            for (e, _, d) in errors(&map, &truth(&polar)) {
                prop_assert!(e <= chord_bound(d), "error {e} at distance {d}");
            }
        }

        #[test]
        fn five_neighbours_in_one_quadrant_beat_one_elsewhere(
            heading in 0.0..TAU,
            q in 0usize..4,
            other in 1usize..4,
            cluster in prop::collection::vec((0.3f64..1.0, 15f64..75.0), 5),
            lone in (0.3f64..1.0, 15f64..75.0),
        ) {
            // 15° margins from the quadrant edges exceed the 11.25° BOM error, so every
            // estimate stays in its true quadrant.
            let base = |quad: usize| quad as f64 * 90.0;
            let mut polar: Vec<(f64, f64)> = cluster
                .iter()
                .map(|&(rho, a)| (rho, (base(q) + a).to_radians()))
                .collect();
            polar.push((lone.0, (base((q + other) % 4) + lone.1).to_radians()));
            for radius in [1.0, 2.0] {
                let map = map_of(&layout(heading, &polar, radius), 0);
                let dens = densest_quadrant(&map).expect("robots known");
                prop_assert_eq!(dens.quadrant, q);
                prop_assert_eq!(dens.counts[q], 5);
                let want = circular_mean(polar[..5].iter().map(|p| p.1)).unwrap();
                prop_assert!(
                    wrap_signed(dens.mean_angle - want).abs() <= HALF_SECTOR + 1e-6,
                    "mean {}° want {}°", dens.mean_angle.to_degrees(), want.to_degrees()
                );
            }
        }
    }

    #[test]
    fn the_thesis_side_test_puts_robots_below_the_x_axis_when_the_angles_disagree() {
        // m at origin, r on +x at 1, s at 90°, n at −60° (below the axis).
        let pos: [(u32, f64, f64); 3] = [
            (1u32, 1.0, 0.0),
            (2, 0.0, 0.8),
            (3, 0.5 * 0.6, -0.6 * 0.866_025_403_784_438_6),
        ];
        let mut d = Distances::default();
        for i in 0..3 {
            for j in i + 1..3 {
                let (a, b) = (pos[i], pos[j]);
                d.insert(a.0, b.0, (a.1 - b.1).hypot(a.2 - b.2));
            }
        }
        let readings: Vec<Neighbour> = pos
            .iter()
            .map(|&(id, x, y)| Neighbour {
                id,
                range: x.hypot(y),
                ..Neighbour::EMPTY
            })
            .collect();
        let lcs = build_lcs(&readings, &d, &LcsParams::default()).expect("a usable pair");
        assert_eq!((lcs.r, lcs.s), (1, 2));
        for &(id, x, y) in &pos {
            let got = lcs.positions.iter().find(|p| p.0 == id).unwrap();
            assert!(
                (got.1 - x).abs() < 1e-9 && (got.2 - y).abs() < 1e-9,
                "{id}: {got:?}"
            );
        }
    }

    #[test]
    fn collinear_neighbours_give_no_lcs_and_fall_back_to_bom_positions() {
        // Two neighbours ahead and behind: sin θ_rs = 0.
        let world = layout(0.3, &[(0.5, 0.0), (0.5, PI)], 2.0);
        let map = map_of(&world, 0);
        assert!(map.lcs.is_none());
        assert!(map.one_hop.iter().all(|p| p.fix == Fix::Bom));
    }

    #[test]
    fn a_lone_neighbour_is_placed_at_its_bom_bearing() {
        let world = layout(1.0, &[(0.6, 2.0)], 1.0);
        let map = map_of(&world, 0);
        let p = map.one_hop[0];
        assert_eq!(p.fix, Fix::Bom);
        assert!(wrap_signed(p.angle() - 2.0).abs() <= HALF_SECTOR + 1e-9);
        assert!((p.x.hypot(p.y) - 0.6).abs() < 1e-12);
    }

    #[test]
    fn two_hop_robots_are_trilaterated_or_counted_with_their_hearer() {
        // 0 at origin heading East; 1 at (0.6, 0.3), 2 at (0.6, −0.3) both sense 3 at
        // (1.3, 0): 3 is out of 0's range 1 and is a 2-hop robot heard twice. 4 at
        // (−1.5, 0) is heard only by 5 at (−0.7, 0).
        let world = World::new(
            1.0,
            &[
                (0.0, 0.0, 0.0),
                (0.6, 0.3, 0.0),
                (0.6, -0.3, 0.0),
                (1.3, 0.0, 0.0),
                (-1.5, 0.0, 0.0),
                (-0.7, 0.0, 0.0),
            ],
        );
        let map = map_of(&world, 0);
        let ids: Vec<u32> = map.two_hop.iter().map(|p| p.id).collect();
        assert_eq!(ids, vec![3, 4]);
        let three = map.two_hop[0];
        assert_eq!(three.fix, Fix::Trilaterated);
        assert!(
            (three.x - 1.3).abs() < 0.25 && three.y.abs() < 0.25,
            "{three:?}"
        );
        let four = map.two_hop[1];
        assert_eq!(four.fix, Fix::Hearer);
        assert_eq!(quadrant_of(four.angle()), quadrant_of(PI));
    }

    #[test]
    fn a_quadrant_tie_goes_to_the_smaller_turn() {
        let at = |id, deg: f64| {
            let a = deg.to_radians();
            Placed {
                id,
                x: a.cos(),
                y: a.sin(),
                fix: Fix::Bom,
            }
        };
        let map = LocalMap {
            one_hop: vec![at(1, 100.0), at(2, 120.0), at(3, 300.0), at(4, 340.0)],
            two_hop: vec![],
            lcs: None,
            fit: None,
        };
        let d = densest_quadrant(&map).unwrap();
        assert_eq!(d.counts, [0, 2, 0, 2]);
        assert_eq!(d.quadrant, 3);
        assert!((d.mean_angle.to_degrees() + 40.0).abs() < 1e-9);
        let empty = LocalMap {
            one_hop: vec![],
            ..map
        };
        assert_eq!(densest_quadrant(&empty), None);
    }

    /// Figures of one noisy batch: position error (p50, p90, max), bearing error in
    /// degrees (p50, p90, max), the share of clear-cut quadrants picked right, and the
    /// same for BOM positions alone (position p50, p90; bearing p50, p90).
    struct NoiseFigures {
        pos: [f64; 3],
        bearing: [f64; 3],
        quadrant_right: f64,
        bom_pos: [f64; 2],
        bom_bearing: [f64; 2],
        positions: usize,
    }

    fn pct(v: &mut [f64], p: f64) -> f64 {
        v.sort_by(f64::total_cmp);
        v[((v.len() - 1) as f64 * p).round() as usize]
    }

    /// 2000 random separated layouts (r = 1) and 2000 clear-cut density layouts, all
    /// ranges and broadcast ranges with the thesis's `noise` (0.25 = 25 %), fixed seed.
    fn noisy_batch(params: &LcsParams, noise: f64) -> NoiseFigures {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(20_250_601);
        let (mut errs, mut angs, mut bom_errs, mut bom_angs) = (vec![], vec![], vec![], vec![]);
        let (mut quad_ok, trials) = (0u32, 2000u64);
        for trial in 0..trials {
            let k = rng.random_range(3..=10);
            let heading = rng.random::<f64>() * TAU;
            let mut slots: Vec<u32> = (0..12).collect();
            let polar: Vec<(f64, f64)> = (0..k)
                .map(|_| {
                    let s = slots.swap_remove(rng.random_range(0..slots.len()));
                    let a = (f64::from(s) * 30.0 + rng.random_range(-3.0..3.0)).to_radians();
                    (rng.random_range(0.25..1.0), a)
                })
                .collect();
            let world = layout(heading, &polar, 1.0).with_noise(noise, trial);
            let heard = world.neighbour_lists(trial);
            let f = world.frame(0, trial, &heard);
            let map = local_map(0, f.neighbours(), f.broadcasts(), params);
            for (e, a, _) in errors(&map, &truth(&polar)) {
                errs.push(e);
                angs.push(a.to_degrees());
            }
            let bom = local_map(0, f.neighbours(), &[] as &[Broadcast], params);
            for (e, a, _) in errors(&bom, &truth(&polar)) {
                bom_errs.push(e);
                bom_angs.push(a.to_degrees());
            }
            // Clear-cut density: 5 in one quadrant, 1 elsewhere, 15° margins.
            let q = rng.random_range(0..4usize);
            let mut polar: Vec<(f64, f64)> = (0..5)
                .map(|_| {
                    let a = q as f64 * 90.0 + rng.random_range(15.0..75.0);
                    (rng.random_range(0.3..1.0), a.to_radians())
                })
                .collect();
            let other = (q + rng.random_range(1..4)) % 4;
            let a = other as f64 * 90.0 + rng.random_range(15.0..75.0);
            polar.push((rng.random_range(0.3..1.0), a.to_radians()));
            let world = layout(heading, &polar, 1.0).with_noise(noise, trial + 1_000_000);
            let heard = world.neighbour_lists(trial);
            let f = world.frame(0, trial, &heard);
            let map = local_map(0, f.neighbours(), f.broadcasts(), params);
            if densest_quadrant(&map).map(|d| d.quadrant) == Some(q) {
                quad_ok += 1;
            }
        }
        NoiseFigures {
            positions: errs.len(),
            pos: [
                pct(&mut errs, 0.5),
                pct(&mut errs, 0.9),
                pct(&mut errs, 1.0),
            ],
            bearing: [
                pct(&mut angs, 0.5),
                pct(&mut angs, 0.9),
                pct(&mut angs, 1.0),
            ],
            quadrant_right: f64::from(quad_ok) / trials as f64,
            bom_pos: [pct(&mut bom_errs, 0.5), pct(&mut bom_errs, 0.9)],
            bom_bearing: [pct(&mut bom_angs, 0.5), pct(&mut bom_angs, 0.9)],
        }
    }

    /// Run with `cargo test -p robot-agent --lib range_noise -- --nocapture` for figures.
    #[test]
    fn with_25_percent_range_noise_the_localisation_error_stays_bounded() {
        let raw_params = LcsParams {
            clamp_to_sector: false,
            ..LcsParams::default()
        };
        let clamped = noisy_batch(&LcsParams::default(), 0.25);
        let raw = noisy_batch(&raw_params, 0.25);
        let exact = noisy_batch(&raw_params, 0.0);
        for (name, f) in [
            ("25% noise, clamped to BOM sector (default)", &clamped),
            ("25% noise, raw LCS", &raw),
            ("exact ranges, raw LCS", &exact),
        ] {
            println!(
                "LCS, r = 1, {} positions, {name}: position error p50 {:.3} p90 {:.3} max \
                 {:.3}; bearing error p50 {:.1}° p90 {:.1}° max {:.1}°; clear-cut quadrant \
                 right {:.1}%; BOM alone: position p50 {:.3} p90 {:.3}, bearing p50 {:.1}° \
                 p90 {:.1}°",
                f.positions,
                f.pos[0],
                f.pos[1],
                f.pos[2],
                f.bearing[0],
                f.bearing[1],
                f.bearing[2],
                100.0 * f.quadrant_right,
                f.bom_pos[0],
                f.bom_pos[1],
                f.bom_bearing[0],
                f.bom_bearing[1],
            );
        }
        // Clamped: the range error is at most 25 % of d ≤ 1 and the bearing error at most
        // one sector (22.5°), so a position error of at most 0.25 + 2·sin(11.25°) ≈ 0.64.
        assert!(clamped.pos[2] <= 0.25 + 2.0 * HALF_SECTOR.sin() + 1e-9);
        assert!(clamped.bearing[2] <= 2.0 * HALF_SECTOR.to_degrees() + 1e-6);
        assert!(
            clamped.pos[0] < 0.2,
            "median position error {}",
            clamped.pos[0]
        );
        assert!(
            clamped.quadrant_right > 0.9,
            "quadrant {}",
            clamped.quadrant_right
        );
        // Unclamped the LCS may fold a robot to the wrong side; generous bounds only.
        assert!(raw.pos[0] < 0.4 && raw.bearing[0] < 30.0);
        assert!(raw.quadrant_right > 0.8);
    }
}
