//! The floor: one tick's sensing and step written as plainly as the machine allows, in
//! f64 as the engine computes. Structure of arrays; a stable counting sort of the robots
//! into cells of side `search` (the radius widened by the noise) every tick, so that a
//! query is three contiguous runs; the squared distance first, a square root and one
//! SplitMix64 hash of (seed, tick, i, j) only for a candidate within reach (the prefix of
//! seed, tick and i hashed once per robot); the ≤ 32 nearest (range, then id) kept in
//! order by insertion into a fixed array; the bearing sector by sign tests and
//! comparisons against the tangents of the sector edges (no trigonometry per
//! neighbour); the orientation sector by one division; a step by `cos`/`sin` per robot.

use rayon::prelude::*;
use shared::rng::mix;

const SLOTS: usize = 32;
const SECTOR: f64 = std::f64::consts::TAU / 16.0;

/// One kept neighbour.
#[derive(Clone, Copy, Default)]
struct Kept {
    range: f64,
    id: u32,
    bearing: u8,
    orientation: u8,
}

pub struct Kernel {
    x: Vec<f64>,
    y: Vec<f64>,
    h: Vec<f64>,
    radius: f64,
    search: f64,
    step: f64,
    seed: u64,
    percent: f64,
    /// By cell: positions, headings, ids, and where each cell starts.
    sx: Vec<f64>,
    sy: Vec<f64>,
    sh: Vec<f64>,
    sid: Vec<u32>,
    start: Vec<u32>,
    cell: Vec<u32>,
    x0: f64,
    y0: f64,
    inv: f64,
    nx: usize,
    ny: usize,
}

impl Kernel {
    pub fn new(
        poses: impl Iterator<Item = (f64, f64, f64)>,
        radius: f64,
        search: f64,
        step: f64,
        seed: u64,
        percent: f64,
    ) -> Self {
        let (mut x, mut y, mut h) = (vec![], vec![], vec![]);
        for (a, b, c) in poses {
            x.push(a);
            y.push(b);
            h.push(c);
        }
        Self {
            x,
            y,
            h,
            radius,
            search,
            step,
            seed,
            percent,
            sx: vec![],
            sy: vec![],
            sh: vec![],
            sid: vec![],
            start: vec![],
            cell: vec![],
            x0: 0.0,
            y0: 0.0,
            inv: 1.0,
            nx: 1,
            ny: 1,
        }
    }

    /// The stable counting sort into cells.
    pub fn sort(&mut self) {
        let n = self.x.len();
        let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        for i in 0..n {
            x0 = x0.min(self.x[i]);
            x1 = x1.max(self.x[i]);
            y0 = y0.min(self.y[i]);
            y1 = y1.max(self.y[i]);
        }
        let cell = self.search * (1.0 + 1e-9);
        self.inv = 1.0 / cell;
        (self.x0, self.y0) = (x0, y0);
        self.nx = ((x1 - x0) * self.inv) as usize + 1;
        self.ny = ((y1 - y0) * self.inv) as usize + 1;
        self.start.clear();
        self.start.resize(self.nx * self.ny + 1, 0);
        self.cell.resize(n, 0);
        for i in 0..n {
            let c = self.cell_of(self.x[i], self.y[i]);
            self.cell[i] = c as u32;
            self.start[c + 1] += 1;
        }
        for c in 0..self.nx * self.ny {
            self.start[c + 1] += self.start[c];
        }
        for v in [&mut self.sx, &mut self.sy, &mut self.sh] {
            v.resize(n, 0.0);
        }
        self.sid.resize(n, 0);
        let mut next = self.start.clone();
        for i in 0..n {
            let c = self.cell[i] as usize;
            let k = next[c] as usize;
            next[c] += 1;
            self.sx[k] = self.x[i];
            self.sy[k] = self.y[i];
            self.sh[k] = self.h[i];
            self.sid[k] = i as u32;
        }
    }

    fn col(&self, x: f64) -> usize {
        (((x - self.x0) * self.inv) as usize).min(self.nx - 1)
    }

    fn row(&self, y: f64) -> usize {
        (((y - self.y0) * self.inv) as usize).min(self.ny - 1)
    }

    fn cell_of(&self, x: f64, y: f64) -> usize {
        self.row(y) * self.nx + self.col(x)
    }

    /// Every robot's sensing at `tick`, robots in cell order on the thread pool;
    /// (neighbours kept, candidates looked at), summed.
    pub fn sense(&self, tick: u64) -> (u64, u64) {
        let base = mix(mix(self.seed ^ mix(2)) ^ tick);
        (0..self.sid.len())
            .into_par_iter()
            .with_min_len(256)
            .map_init(
                || [Kept::default(); SLOTS],
                |out, k| {
                    let r = self.one(base, k, out);
                    std::hint::black_box(&out);
                    r
                },
            )
            .reduce(|| (0, 0), |a, b| (a.0 + b.0, a.1 + b.1))
    }

    /// Robot `k` (in cell order) senses into `out`; (kept, candidates).
    fn one(&self, base: u64, k: usize, out: &mut [Kept; SLOTS]) -> (u64, u64) {
        let (x, y, h, id) = (self.sx[k], self.sy[k], self.sh[k], self.sid[k]);
        let pre = mix(base ^ u64::from(id));
        let (reach2, r) = (self.search * self.search, self.radius);
        let (up, down) = (1.0 + self.percent / 100.0, 1.0 - self.percent / 100.0);
        let (c0, c1) = (self.col(x - self.search), self.col(x + self.search));
        let (r0, r1) = (self.row(y - self.search), self.row(y + self.search));
        let (mut kept, mut candidates) = (0usize, 0u64);
        for row in r0..=r1 {
            let b = row * self.nx;
            let run = self.start[b + c0] as usize..self.start[b + c1 + 1] as usize;
            candidates += run.len() as u64;
            for j in run {
                let (dx, dy) = (self.sx[j] - x, self.sy[j] - y);
                let d2 = dx * dx + dy * dy;
                if d2 > reach2 || j == k {
                    continue;
                }
                let other = self.sid[j];
                let m = d2.sqrt()
                    * if (mix(pre ^ u64::from(other)) >> 63) == 0 {
                        down
                    } else {
                        up
                    };
                if m > r {
                    continue;
                }
                // Insertion into the ordered slots; past 32 only a nearer one gets in.
                let key = Kept {
                    range: m,
                    id: j as u32,
                    bearing: 0,
                    orientation: 0,
                };
                let mut at = kept.min(SLOTS - 1);
                if kept == SLOTS && !nearer(&key, &out[at]) {
                    continue;
                }
                while at > 0 && nearer(&key, &out[at - 1]) {
                    out[at] = out[at - 1];
                    at -= 1;
                }
                out[at] = key;
                kept = (kept + 1).min(SLOTS);
            }
        }
        let (c, s) = (h.cos(), h.sin());
        for o in &mut out[..kept] {
            let j = o.id as usize;
            let (dx, dy) = (self.sx[j] - x, self.sy[j] - y);
            o.bearing = bearing(dx * c + dy * s, dy * c - dx * s);
            let mut rel = self.sh[j] - h;
            if rel < 0.0 {
                rel += std::f64::consts::TAU;
            }
            o.orientation = (((rel + SECTOR / 2.0) / SECTOR) as u8) % 16;
            o.id = self.sid[j];
        }
        (kept as u64, candidates)
    }

    /// Every robot one step along its heading.
    pub fn step(&mut self) {
        for i in 0..self.x.len() {
            let h = self.h[i];
            self.x[i] += self.step * h.cos();
            self.y[i] += self.step * h.sin();
        }
    }
}

fn nearer(a: &Kept, b: &Kept) -> bool {
    a.range < b.range || (a.range == b.range && a.id < b.id)
}

/// tan 11.25° and tan 33.75°: the edges of the 16 sectors 22.5° wide, centred on 0°.
const T1: f64 = 0.198_912_367_379_658;
const T3: f64 = 0.668_178_637_919_298_9;

/// The sector `0..16` of body-frame offset `(u, v)`, counter-clockwise from ahead.
fn bearing(u: f64, v: f64) -> u8 {
    let (a, b) = (u.abs(), v.abs());
    // Sector within the quadrant, 0..=4, by comparisons against the edge tangents.
    let q =
        u8::from(b > a * T1) + u8::from(b > a * T3) + u8::from(a < b * T3) + u8::from(a < b * T1);
    match (u >= 0.0, v >= 0.0) {
        (true, true) => q,
        (false, true) => 8 - q,
        (false, false) => 8 + q,
        (true, false) => (16 - q) % 16,
    }
}
