//! One picture of a tick as a display list: what the browser view, the video export and
//! any other viewer draw, so all of them show the same swarm.
//!
//! A [`Scene`] is in world coordinates (the arena's units, y up): links between live
//! robots within `r`, trails, and one marker per robot (a triangle pointing along its
//! heading) coloured by its sub-swarm, grey when dead. Sub-swarms are numbered by their
//! smallest robot id, so a group keeps its colour while it keeps that robot. A viewer
//! maps the scene to its pixels with a [`Camera`] fitted to the scene's bounds padded by
//! [`PAD`] and draws the items in order — trails (in their robot's colour, [`faded`]),
//! links, markers; it decides nothing about the swarm itself. The viewers: the browser
//! (`view/assets/view.js`), the video (`view::draw`) and the terminal
//! (`observe::watch::view`, whose camera counts Braille dots instead of pixels).

use super::metrics::component_labels;
use super::record::{LoadError, Source};
use serde::Serialize;
use shared::wire::{RobotState, RobotTruth};

/// Colours of the sub-swarms, in order (Tableau 10, which stays apart for most readers).
pub const PALETTE: [[u8; 3]; 10] = [
    [0x1f, 0x77, 0xb4],
    [0xff, 0x7f, 0x0e],
    [0x2c, 0xa0, 0x2c],
    [0xd6, 0x27, 0x28],
    [0x94, 0x67, 0xbd],
    [0x8c, 0x56, 0x4b],
    [0xe3, 0x77, 0xc2],
    [0x7f, 0x7f, 0x7f],
    [0xbc, 0xbd, 0x22],
    [0x17, 0xbe, 0xcf],
];
/// The ground the scene is drawn on.
pub const GROUND: [u8; 3] = [0xff, 0xff, 0xff];
/// Dead robots.
pub const DEAD: [u8; 3] = [0xb0, 0xb0, 0xb0];
/// Links between robots within `r`.
pub const LINK: [u8; 3] = [0xc8, 0xd0, 0xd8];
/// A marker's length, world units.
pub const MARKER: f64 = 0.22;
/// Padding around the swarm in a fitted camera, world units.
pub const PAD: f64 = 0.6;
/// Ticks of trail a viewer shows unless told otherwise.
pub const TRAIL: u64 = 20;

/// A trail's colour: its robot's, two thirds of the way to white.
pub fn faded(c: [u8; 3]) -> [u8; 3] {
    c.map(|v| ((u16::from(v) + 2 * 255) / 3) as u8)
}

/// One robot as drawn.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Marker {
    /// Robot id.
    pub id: u32,
    /// Position, world units.
    pub x: f64,
    /// Position, world units.
    pub y: f64,
    /// Heading, radians from East, counter-clockwise.
    pub heading: f64,
    /// `Forward`, `Coherence`, `Avoidance` or `Follow`.
    pub state: &'static str,
    /// Whether it is alive.
    pub alive: bool,
    /// Its sub-swarm (0 = the one with the smallest robot id), none when dead.
    pub group: Option<u32>,
    /// Fill colour, RGB.
    pub colour: [u8; 3],
    /// The marker's triangle in world units: tip along the heading, then the base.
    pub corners: [[f64; 2]; 3],
}

/// A tick to draw.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Scene {
    /// The tick.
    pub tick: u64,
    /// Connectivity radius `r`, world units.
    pub radius: f64,
    /// Number of sub-swarms among live robots.
    pub subswarms: u32,
    /// Pairs of robot ids within `r` (live robots only), drawn first.
    pub links: Vec<[u32; 2]>,
    /// Each robot's recent positions, oldest first (empty without trails).
    pub trails: Vec<Vec<[f64; 2]>>,
    /// One marker per robot, by id.
    pub robots: Vec<Marker>,
    /// The smallest box holding every robot and trail: `[x0, y0, x1, y1]`.
    pub bounds: [f64; 4],
}

/// The name of a state byte.
pub fn state_name(state: u8) -> &'static str {
    match RobotState::from_u8(state) {
        Some(RobotState::Forward) => "Forward",
        Some(RobotState::Coherence) => "Coherence",
        Some(RobotState::Avoidance) => "Avoidance",
        Some(RobotState::BridgeAvoidance) => "Follow",
        None => "?",
    }
}

impl Scene {
    /// The scene of one tick; `trails[i]` are robot `i`'s earlier positions (may be empty).
    pub fn new(tick: u64, truth: &[RobotTruth], radius: f64, trails: Vec<Vec<[f64; 2]>>) -> Self {
        let (labels, links) = component_labels(truth, radius);
        let subswarms = labels.iter().flatten().max().map_or(0, |m| m + 1);
        let robots: Vec<Marker> = truth
            .iter()
            .enumerate()
            .map(|(i, t)| Marker {
                id: i as u32,
                x: t.x,
                y: t.y,
                heading: t.heading,
                state: state_name(t.state),
                alive: t.alive == 1,
                group: labels[i],
                colour: labels[i].map_or(DEAD, |g| PALETTE[g as usize % PALETTE.len()]),
                corners: marker_corners(t.x, t.y, t.heading, MARKER),
            })
            .collect();
        let mut b = [
            f64::INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        ];
        let points = robots
            .iter()
            .map(|r| [r.x, r.y])
            .chain(trails.iter().flatten().copied());
        for [x, y] in points {
            b = [b[0].min(x), b[1].min(y), b[2].max(x), b[3].max(y)];
        }
        if !b[0].is_finite() {
            b = [0.0, 0.0, 0.0, 0.0];
        }
        Self {
            tick,
            radius,
            subswarms,
            links,
            trails,
            robots,
            bounds: b,
        }
    }
}

impl Scene {
    /// The scene of recorded tick `t` of `src`, with the live robots' positions of the
    /// `trail` ticks before it as trails: what every viewer of a recording draws.
    pub fn recorded(src: &mut Source, t: u64, trail: u64) -> Result<Self, LoadError> {
        let radius = src.scenario().map_or(1.0, |s| s.radius);
        let mut trails: Vec<Vec<[f64; 2]>> = Vec::new();
        for k in t.saturating_sub(trail)..t {
            let rec = src.load(k)?;
            trails.resize(rec.truth.len(), Vec::new());
            for (i, r) in rec.truth.iter().enumerate() {
                if r.alive == 1 {
                    trails[i].push([r.x, r.y]);
                }
            }
        }
        let rec = src.load(t)?;
        Ok(Self::new(t, &rec.truth, radius, trails))
    }
}

/// World → pixels: `px = ox + scale·x`, `py = oy − scale·y` (y down on screen).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Camera {
    /// Pixels per world unit.
    pub scale: f64,
    /// Pixel column of world x = 0.
    pub ox: f64,
    /// Pixel row of world y = 0.
    pub oy: f64,
}

impl Camera {
    /// The camera that fits `bounds` (padded by `pad` world units) into `w × h` pixels,
    /// centred. The browser view uses the same formula until the user pans or zooms.
    pub fn fit(bounds: [f64; 4], pad: f64, w: f64, h: f64) -> Self {
        let [x0, y0, x1, y1] = bounds;
        let (bw, bh) = ((x1 - x0) + 2.0 * pad, (y1 - y0) + 2.0 * pad);
        let scale = (w / bw.max(1e-9)).min(h / bh.max(1e-9));
        let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
        Self {
            scale,
            ox: w / 2.0 - scale * cx,
            oy: h / 2.0 + scale * cy,
        }
    }

    /// The pixel of a world point.
    pub fn to_px(&self, x: f64, y: f64) -> (f64, f64) {
        (self.ox + self.scale * x, self.oy - self.scale * y)
    }
}

/// The three corners of a marker at `(x, y)` along `heading`, world units: tip `0.6 size`
/// ahead, base `0.4 size` behind and `0.7 size` wide.
pub fn marker_corners(x: f64, y: f64, heading: f64, size: f64) -> [[f64; 2]; 3] {
    let (s, c) = heading.sin_cos();
    let tip = [x + c * size * 0.6, y + s * size * 0.6];
    let back = |side: f64| {
        [
            x - c * size * 0.4 - s * size * 0.35 * side,
            y - s * size * 0.4 + c * size * 0.35 * side,
        ]
    };
    [tip, back(1.0), back(-1.0)]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(p: &[(f64, f64)]) -> Vec<RobotTruth> {
        p.iter()
            .map(|&(x, y)| RobotTruth {
                x,
                y,
                heading: 0.0,
                state: 0,
                alive: 1,
                _pad: [0; 6],
            })
            .collect()
    }

    #[test]
    fn two_groups_get_two_colours_and_the_dead_are_grey() {
        let mut t = at(&[(0.0, 0.0), (0.5, 0.0), (5.0, 0.0), (5.5, 0.0), (9.0, 9.0)]);
        t[4].alive = 0;
        let s = Scene::new(3, &t, 1.0, vec![]);
        assert_eq!(s.subswarms, 2);
        assert_eq!(s.links, vec![[0, 1], [2, 3]]);
        assert_eq!(s.robots[0].colour, s.robots[1].colour);
        assert_ne!(s.robots[0].colour, s.robots[2].colour);
        assert_eq!((s.robots[4].group, s.robots[4].colour), (None, DEAD));
        assert_eq!(s.bounds, [0.0, 0.0, 9.0, 9.0]);
    }

    #[test]
    fn the_fitted_camera_puts_the_box_inside_the_picture_centred() {
        let c = Camera::fit([0.0, 0.0, 4.0, 2.0], 0.0, 400.0, 400.0);
        assert_eq!(c.to_px(0.0, 1.0), (0.0, 200.0));
        assert_eq!(c.to_px(4.0, 1.0), (400.0, 200.0));
        assert_eq!(c.to_px(2.0, 2.0), (200.0, 100.0));
    }
}
