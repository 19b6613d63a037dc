//! The seeded initial layout: a connected swarm by construction.
//!
//! Robot 0 is at the origin. Each next robot is put at a uniformly random angle and at a
//! distance uniform in `[min_separation, spread × r]` from a uniformly chosen earlier
//! robot, and kept only if it is at least `min_separation` from every robot placed so
//! far (up to 1,000 tries, then the separation is waived). Every robot is thus within `r`
//! of an earlier one, so the initial radius graph is connected. For grid alpha positions
//! are snapped to the lattice of step `d` (a snapped candidate is kept only if it is still
//! within `r` of its anchor). Headings are uniform in `[0, 2π)` (grid: one of N/S/E/W).
//! The layout depends on (seed, placement index) only; `placement.seed` fixes the positions
//! across run seeds. With the defaults (`r` = 1,
//! spread 0.8, separation 0.25) 20 robots cover about 4-6 r², i.e. 3-5 robots per r².

use rand::Rng;
use rustc_hash::FxHashMap;
use shared::geometry::{distance, within_radius, GridDirection};
use shared::rng::{rng_for, Domain};
use shared::scenario::Scenario;
use std::f64::consts::TAU;

const TRIES: usize = 1000;

/// Points a cell holds in place; more go to [`Placed::spill`] (only waived separations
/// crowd a cell that far: robots at least the separation apart fit about 6 in one).
const INLINE: usize = 4;

/// One cell of [`Placed`]: its first [`INLINE`] points in place, and how many it has.
#[derive(Clone, Copy, Default)]
struct Cell {
    len: u32,
    pts: [(f64, f64); INLINE],
}

/// The robots placed so far, in square cells twice the separation wide: every robot
/// closer than the separation to a point is in the 3×3 cells around it. The cells are
/// a dense grid grown as the swarm spreads, each holding its first points in place, so a
/// query costs a few cache lines (a hash map of vectors, three cache misses a cell at a
/// million robots, took minutes; an R*-tree spent ~95 % of a start-up in these queries).
struct Placed {
    sep: f64,
    cell: f64,
    /// The key of `cells[0]`, and the grid's width and height in cells.
    origin: (i64, i64),
    w: usize,
    h: usize,
    cells: Vec<Cell>,
    /// Points past a cell's [`INLINE`], and those of cells outside a grid too big to grow.
    spill: FxHashMap<(i64, i64), Vec<(f64, f64)>>,
    /// The most cells the grid may have.
    max_cells: usize,
    /// The grid stopped growing (it would exceed `max_cells`): a cell outside it keeps
    /// its points in `spill` for good.
    capped: bool,
    any: bool,
}

impl Placed {
    fn new(sep: f64, robots: usize) -> Self {
        Self {
            sep,
            cell: 2.0 * sep,
            origin: (0, 0),
            w: 0,
            h: 0,
            cells: Vec::new(),
            spill: FxHashMap::default(),
            max_cells: 16 * robots + 4096,
            capped: false,
            any: false,
        }
    }

    fn key(&self, x: f64, y: f64) -> (i64, i64) {
        (
            (x / self.cell).floor() as i64,
            (y / self.cell).floor() as i64,
        )
    }

    /// The place in `cells` of the cell keyed `k`, if the grid covers it.
    fn slot(&self, k: (i64, i64)) -> Option<usize> {
        let (i, j) = (
            k.0.checked_sub(self.origin.0)?,
            k.1.checked_sub(self.origin.1)?,
        );
        let (i, j) = (usize::try_from(i).ok()?, usize::try_from(j).ok()?);
        (i < self.w && j < self.h).then(|| j * self.w + i)
    }

    /// Grows the grid to cover key `k` with room to spare, unless it would exceed
    /// `max_cells`.
    fn cover(&mut self, k: (i64, i64)) {
        let (lo, hi) = if self.cells.is_empty() {
            (
                (k.0.saturating_sub(32), k.1.saturating_sub(32)),
                (k.0.saturating_add(32), k.1.saturating_add(32)),
            )
        } else {
            let (w, h) = (self.w as i64, self.h as i64);
            let (x0, y0) = self.origin;
            let (x1, y1) = (x0 + w - 1, y0 + h - 1);
            // Doubled on the side that ran out, so the copies cost O(1) a point.
            let grow = |v: i64, lo: i64, hi: i64, size: i64| {
                (
                    if v < lo {
                        v.min(lo.saturating_sub(size))
                    } else {
                        lo
                    },
                    if v > hi {
                        v.max(hi.saturating_add(size))
                    } else {
                        hi
                    },
                )
            };
            let (nx0, nx1) = grow(k.0, x0, x1, w);
            let (ny0, ny1) = grow(k.1, y0, y1, h);
            ((nx0, ny0), (nx1, ny1))
        };
        let size = |a: i64, b: i64| {
            b.checked_sub(a)
                .and_then(|d| d.checked_add(1))
                .and_then(|d| usize::try_from(d).ok())
        };
        let fits = |c: usize| c <= self.max_cells;
        let (Some(nw), Some(nh)) = (size(lo.0, hi.0), size(lo.1, hi.1)) else {
            self.capped = true;
            return;
        };
        if !nw.checked_mul(nh).is_some_and(fits) {
            self.capped = true;
            return;
        }
        let mut cells = vec![Cell::default(); nw * nh];
        for j in 0..self.h {
            for i in 0..self.w {
                let (ki, kj) = (self.origin.0 + i as i64, self.origin.1 + j as i64);
                let at = (kj - lo.1) as usize * nw + (ki - lo.0) as usize;
                cells[at] = self.cells[j * self.w + i];
            }
        }
        (self.cells, self.origin, self.w, self.h) = (cells, lo, nw, nh);
    }

    fn insert(&mut self, x: f64, y: f64) {
        if self.sep > 0.0 {
            self.any = true;
            let k = self.key(x, y);
            if self.slot(k).is_none() && !self.capped {
                self.cover(k);
            }
            match self.slot(k) {
                Some(at) if (self.cells[at].len as usize) < INLINE => {
                    let c = &mut self.cells[at];
                    c.pts[c.len as usize] = (x, y);
                    c.len += 1;
                }
                Some(at) => {
                    self.cells[at].len += 1;
                    self.spill.entry(k).or_default().push((x, y));
                }
                None => self.spill.entry(k).or_default().push((x, y)),
            }
        }
    }

    /// Whether a robot is closer than the separation to `(x, y)`: squared distance at
    /// most `sep²` (the test the R*-tree's radius query made), then distance below it.
    fn crowded(&self, x: f64, y: f64) -> bool {
        // Nothing placed also when the separation is not positive: then nothing is ever
        // crowded.
        if !self.any {
            return false;
        }
        let sep = self.sep;
        let near = |&(qx, qy): &(f64, f64)| {
            let (dx, dy) = (qx - x, qy - y);
            dx * dx + dy * dy <= sep * sep && distance(qx, qy, x, y) < sep
        };
        let in_cell = |k: (i64, i64)| match self.slot(k) {
            Some(at) => {
                let c = &self.cells[at];
                let inline = (c.len as usize).min(INLINE);
                c.pts[..inline].iter().any(near)
                    || (c.len as usize > INLINE && self.spill[&k].iter().any(near))
            }
            None => self.spill.get(&k).is_some_and(|v| v.iter().any(near)),
        };
        let (cx, cy) = self.key(x, y);
        // The point's own cell first: it is the likeliest to crowd it. The answer is the
        // same in any order.
        in_cell((cx, cy))
            || (cx.saturating_sub(1)..=cx.saturating_add(1)).any(|i| {
                (cy.saturating_sub(1)..=cy.saturating_add(1))
                    .any(|j| (i, j) != (cx, cy) && in_cell((i, j)))
            })
    }
}

/// The initial `(x, y, heading)` of every robot of `s`.
pub fn place(s: &Scenario) -> Vec<(f64, f64, f64)> {
    let index = u64::from(s.placement.index);
    let mut rng = rng_for(
        s.placement.seed.unwrap_or(s.seed),
        Domain::Placement,
        &[index],
    );
    // With a fixed layout seed, headings come from the run seed so repetitions differ.
    let mut heading_rng = s
        .placement
        .seed
        .map(|_| rng_for(s.seed, Domain::Placement, &[index, 1]));
    let n = s.robots as usize;
    let (r, d) = (s.radius, s.step_length);
    let (sep, reach) = (s.placement.min_separation, s.placement.spread * s.radius);
    let grid = s.algorithm.is_grid();
    let snap = |v: f64| if grid { (v / d).round() * d } else { v };
    let mut pts: Vec<(f64, f64)> = Vec::with_capacity(n);
    let mut placed = Placed::new(sep, n);
    for i in 0..n {
        let p = if i == 0 {
            (0.0, 0.0)
        } else {
            let mut chosen = None;
            let mut fallback = None;
            for _ in 0..TRIES {
                let (ax, ay) = pts[rng.random_range(0..i)];
                let a = rng.random::<f64>() * TAU;
                let dist = sep + rng.random::<f64>() * (reach - sep);
                let (x, y) = (snap(ax + dist * a.cos()), snap(ay + dist * a.sin()));
                if !within_radius(distance(ax, ay, x, y), r) || (x, y) == (ax, ay) {
                    continue;
                }
                fallback.get_or_insert((x, y));
                if !placed.crowded(x, y) {
                    chosen = Some((x, y));
                    break;
                }
            }
            // Waive the separation rather than fail: connectivity matters more.
            chosen.or(fallback).unwrap_or(pts[i - 1])
        };
        placed.insert(p.0, p.1);
        pts.push(p);
    }
    let rng = heading_rng.as_mut().unwrap_or(&mut rng);
    pts.into_iter()
        .map(|(x, y)| {
            let h = if grid {
                GridDirection::ALL[rng.random_range(0..4)].heading()
            } else {
                rng.random::<f64>() * TAU
            };
            (x, y, h)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::observe::metrics::components;
    use proptest::prelude::*;
    use shared::scenario::Algorithm;
    use shared::wire::RobotTruth;

    fn truths(p: &[(f64, f64, f64)]) -> Vec<RobotTruth> {
        p.iter()
            .map(|&(x, y, heading)| RobotTruth {
                x,
                y,
                heading,
                state: 0,
                alive: 1,
                _pad: [0; 6],
            })
            .collect()
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        #[test]
        fn the_initial_swarm_is_always_connected(seed in any::<u64>(), robots in 1u32..60, index in 0u32..3, grid in any::<bool>()) {
            let s = Scenario { seed, robots, alpha: 1, algorithm: if grid { Algorithm::Alpha } else { Algorithm::Improved }, placement: shared::scenario::Placement { index, ..Default::default() }, ..Scenario::default() };
            let p = place(&s);
            prop_assert_eq!(p.len(), robots as usize);
            prop_assert_eq!(components(&truths(&p), s.radius), 1);
            if grid {
                for &(x, y, _) in &p {
                    prop_assert!(((x / s.step_length).round() * s.step_length - x).abs() < 1e-12);
                    prop_assert!(((y / s.step_length).round() * s.step_length - y).abs() < 1e-12);
                }
            }
        }
    }

    /// The placed robots as a hash map of each cell's vector: the index `Placed`
    /// replaced, kept as the reference its answers are compared with.
    struct Reference {
        sep: f64,
        cells: FxHashMap<(i64, i64), Vec<(f64, f64)>>,
    }

    impl Reference {
        fn key(&self, x: f64, y: f64) -> (i64, i64) {
            let cell = 2.0 * self.sep;
            ((x / cell).floor() as i64, (y / cell).floor() as i64)
        }

        fn insert(&mut self, x: f64, y: f64) {
            if self.sep > 0.0 {
                let k = self.key(x, y);
                self.cells.entry(k).or_default().push((x, y));
            }
        }

        fn crowded(&self, x: f64, y: f64) -> bool {
            let sep = self.sep;
            let (cx, cy) = self.key(x, y);
            (cx.saturating_sub(1)..=cx.saturating_add(1)).any(|i| {
                (cy.saturating_sub(1)..=cy.saturating_add(1)).any(|j| {
                    self.cells.get(&(i, j)).is_some_and(|v| {
                        v.iter().any(|&(qx, qy)| {
                            let (dx, dy) = (qx - x, qy - y);
                            dx * dx + dy * dy <= sep * sep && distance(qx, qy, x, y) < sep
                        })
                    })
                })
            })
        }
    }

    #[test]
    fn the_grid_of_placed_robots_answers_as_the_hash_map_it_replaced() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        // Spread robots, clusters past a cell's room (waived separations), a grid capped
        // small so that far robots spill, odd separations and coordinates.
        for (sep, robots, spread, capped) in [
            (0.25, 3000, 12.0, false),
            (0.25, 3000, 0.6, false),
            (0.4, 4000, 100.0, true),
            (1e-3, 500, 1.0, false),
            (0.0, 100, 5.0, false),
            (-1.0, 100, 5.0, false),
            (0.3, 300, 1e12, false),
        ] {
            let mut placed = Placed::new(sep, if capped { 10 } else { robots });
            let mut reference = Reference {
                sep,
                cells: FxHashMap::default(),
            };
            let draw = |rng: &mut rand_chacha::ChaCha8Rng| {
                (
                    (rng.random::<f64>() - 0.3) * spread,
                    (rng.random::<f64>() - 0.6) * spread,
                )
            };
            for _ in 0..robots {
                let (x, y) = draw(&mut rng);
                for _ in 0..4 {
                    let (qx, qy) = draw(&mut rng);
                    assert_eq!(placed.crowded(qx, qy), reference.crowded(qx, qy));
                    // Near a placed robot, around the separation.
                    let (nx, ny) = (x + sep * (rng.random::<f64>() * 2.0 - 1.0), y);
                    assert_eq!(placed.crowded(nx, ny), reference.crowded(nx, ny));
                }
                placed.insert(x, y);
                reference.insert(x, y);
            }
            let hits = (0..2000)
                .filter(|_| {
                    let (qx, qy) = draw(&mut rng);
                    let crowded = reference.crowded(qx, qy);
                    assert_eq!(placed.crowded(qx, qy), crowded, "sep {sep}");
                    crowded
                })
                .count();
            if sep > 0.1 && spread < 20.0 {
                assert!(hits > 100, "the queries should find crowding ({hits})");
            }
        }
    }

    #[test]
    fn a_fixed_layout_seed_keeps_positions_and_varies_headings_with_the_run_seed() {
        let mut a = Scenario::default();
        a.placement.seed = Some(77);
        let b = Scenario {
            seed: 2,
            ..a.clone()
        };
        let (pa, pb) = (place(&a), place(&b));
        assert!(pa.iter().zip(&pb).all(|(p, q)| (p.0, p.1) == (q.0, q.1)));
        assert!(pa.iter().zip(&pb).any(|(p, q)| p.2 != q.2));
    }

    #[test]
    fn the_layout_depends_on_seed_and_index_only() {
        let s = Scenario::default();
        assert_eq!(
            place(&s),
            place(&Scenario {
                alpha: 3,
                ..s.clone()
            })
        );
        assert_ne!(
            place(&s),
            place(&Scenario {
                seed: 2,
                ..s.clone()
            })
        );
        let mut t = s.clone();
        t.placement.index = 1;
        assert_ne!(place(&s), place(&t));
    }
}
