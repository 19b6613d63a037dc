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

/// The robots placed so far, in square cells twice the separation wide: every robot
/// closer than the separation to a point is in the 3×3 cells around it. (An R*-tree
/// spent ~95 % of a 1,000,000-robot start-up in these queries.)
struct Placed {
    sep: f64,
    cell: f64,
    cells: FxHashMap<(i64, i64), Vec<(f64, f64)>>,
}

impl Placed {
    fn new(sep: f64) -> Self {
        Self {
            sep,
            cell: 2.0 * sep,
            cells: FxHashMap::default(),
        }
    }

    fn key(&self, x: f64, y: f64) -> (i64, i64) {
        (
            (x / self.cell).floor() as i64,
            (y / self.cell).floor() as i64,
        )
    }

    fn insert(&mut self, x: f64, y: f64) {
        if self.sep > 0.0 {
            let k = self.key(x, y);
            self.cells.entry(k).or_default().push((x, y));
        }
    }

    /// Whether a robot is closer than the separation to `(x, y)`: squared distance at
    /// most `sep²` (the test the R*-tree's radius query made), then distance below it.
    fn crowded(&self, x: f64, y: f64) -> bool {
        // Empty also when the separation is not positive: then nothing is ever crowded.
        if self.cells.is_empty() {
            return false;
        }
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
    let mut placed = Placed::new(sep);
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
