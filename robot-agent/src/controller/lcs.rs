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
mod tests;
