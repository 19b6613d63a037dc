//! The swarm metrics of thesis §6.2, computed from ground truth.
//!
//! Edges join live robots whose true distance is within `r` ([`within_radius`]).
//! Connected robots have at least α such neighbours; sub-swarms are the connected
//! components ("1-connected swarms"); distance travelled is the displacement of the live
//! robots' centroid from the tick-0 centroid. Beyond the thesis, for collision avoidance:
//! near contacts (pairs of live robots closer than `r_a / 4`) and the smallest distance
//! between two live robots.

use petgraph::unionfind::UnionFind;
use radio_medium::reach::Reach;
use serde::Serialize;
use shared::geometry::{distance, within_radius};
use shared::wire::RobotTruth;

/// One row of `metrics.csv`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct TickMetrics {
    /// Tick.
    pub tick: u64,
    /// Live robots.
    pub alive: u32,
    /// Live robots with at least α live neighbours within `r`.
    pub connected: u32,
    /// Connected components of the live robots' radius graph.
    pub subswarms: u32,
    /// Centroid displacement from tick 0.
    pub distance: f64,
    /// Pairs of live robots truly closer than a quarter of the avoidance radius
    /// ([`NEAR_CONTACT_FRACTION`] of `r_a`): what collision avoidance is meant to prevent.
    pub near_contacts: u32,
    /// The smallest true distance between two live robots; `None` when no two are
    /// within `r` of each other.
    pub min_distance: Option<f64>,
    /// Robots that missed the lockstep deadline in the step into this tick.
    pub deadline_misses: u32,
    /// Samples dropped as invalid in the step into this tick.
    pub invalid_samples: u32,
    /// Neighbours left out of frames for lack of capacity.
    pub truncated: u32,
    /// Wall time of the step into this tick, µs.
    pub step_wall_us: u64,
    /// Age of information, median over live robots, µs.
    pub aoi_p50_us: u32,
    /// Age of information, 99th percentile, µs.
    pub aoi_p99_us: u32,
    /// Control-loop latency (frame sent → action received), median, µs.
    pub latency_p50_us: u32,
    /// Control-loop latency, 99th percentile, µs.
    pub latency_p99_us: u32,
    /// Frames the channel dropped.
    pub dropped_frames: u32,
    /// Broadcasts the channel dropped.
    pub dropped_broadcasts: u32,
    /// Broadcasts heard after a lockstep delay held them.
    pub delayed_broadcasts: u32,
    /// Broadcasts held on their links, still to arrive.
    pub held_broadcasts: u32,
    /// Robots in the largest sub-swarm (for recovery; not a `metrics.csv` column).
    #[serde(skip)]
    pub largest: u32,
}

/// A near contact is a pair closer than this fraction of the avoidance radius `r_a`.
pub const NEAR_CONTACT_FRACTION: f64 = 0.25;

/// The live robots' centroid, if any is alive.
pub fn centroid(truth: &[RobotTruth]) -> Option<(f64, f64)> {
    let live = truth.iter().filter(|r| r.alive == 1);
    let (mut n, mut sx, mut sy) = (0usize, 0.0, 0.0);
    for r in live {
        n += 1;
        sx += r.x;
        sy += r.y;
    }
    (n > 0).then(|| (sx / n as f64, sy / n as f64))
}

/// Calls `f(i, j, distance)` once for every edge `i < j` of the live robots' radius graph.
fn edges(truth: &[RobotTruth], r: f64, mut f: impl FnMut(usize, usize, f64)) {
    let reach = Reach::build(
        truth
            .iter()
            .enumerate()
            .filter(|(_, t)| t.alive == 1)
            .map(|(i, t)| (i as u32, t.x, t.y)),
        r,
    );
    // The index's squared distance is `distance`'s own sum (the index holds the truth's
    // coordinates), so the two truths need not be read again.
    reach.pairs_near(r, |a, b, d2| {
        let (i, j) = (a.min(b) as usize, a.max(b) as usize);
        let d = d2.sqrt();
        if within_radius(d, r) {
            f(i, j, d);
        }
    });
}

/// Number of connected components among live robots.
pub fn components(truth: &[RobotTruth], r: f64) -> u32 {
    let mut uf = UnionFind::<usize>::new(truth.len());
    edges(truth, r, |i, j, _| {
        uf.union(i, j);
    });
    let mut roots: Vec<usize> = truth
        .iter()
        .enumerate()
        .filter(|(_, t)| t.alive == 1)
        .map(|(i, _)| uf.find(i))
        .collect();
    roots.sort_unstable();
    roots.dedup();
    roots.len() as u32
}

/// Each robot's sub-swarm (components numbered in the order of their smallest robot id;
/// `None` for the dead) and the edges `[i, j]`, `i < j`, sorted.
pub fn component_labels(truth: &[RobotTruth], r: f64) -> (Vec<Option<u32>>, Vec<[u32; 2]>) {
    let mut uf = UnionFind::<usize>::new(truth.len());
    let mut links = Vec::new();
    edges(truth, r, |i, j, _| {
        uf.union(i, j);
        links.push([i as u32, j as u32]);
    });
    links.sort_unstable();
    let mut label_of_root = std::collections::HashMap::new();
    let labels = truth
        .iter()
        .enumerate()
        .map(|(i, t)| {
            (t.alive == 1).then(|| {
                let next = label_of_root.len() as u32;
                *label_of_root.entry(uf.find(i)).or_insert(next)
            })
        })
        .collect();
    (labels, links)
}

/// What the metrics of a run depend on, from its scenario.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MetricParams {
    /// Connectivity radius `r`.
    pub radius: f64,
    /// α.
    pub alpha: u32,
    /// Avoidance radius `r_a`.
    pub avoid_radius: f64,
}

impl MetricParams {
    /// The scenario's.
    pub fn of(s: &shared::scenario::Scenario) -> Self {
        Self {
            radius: s.radius,
            alpha: s.alpha,
            avoid_radius: s.avoid_radius,
        }
    }
}

/// Computes the truth-derived columns of one tick.
pub fn compute(
    tick: u64,
    truth: &[RobotTruth],
    p: MetricParams,
    start: Option<(f64, f64)>,
) -> TickMetrics {
    let (r, alpha) = (p.radius, p.alpha);
    let mut degree = vec![0u32; truth.len()];
    let mut uf = UnionFind::<usize>::new(truth.len());
    let near = p.avoid_radius * NEAR_CONTACT_FRACTION;
    let (mut near_contacts, mut min_distance) = (0u32, None::<f64>);
    edges(truth, r, |i, j, d| {
        degree[i] += 1;
        degree[j] += 1;
        uf.union(i, j);
        near_contacts += u32::from(d < near);
        min_distance = Some(min_distance.map_or(d, |m| m.min(d)));
    });
    let live: Vec<usize> = truth
        .iter()
        .enumerate()
        .filter(|(_, t)| t.alive == 1)
        .map(|(i, _)| i)
        .collect();
    let mut roots: Vec<usize> = live.iter().map(|&i| uf.find(i)).collect();
    roots.sort_unstable();
    let largest = roots
        .chunk_by(|a, b| a == b)
        .map(|c| c.len())
        .max()
        .unwrap_or(0);
    roots.dedup();
    let distance = match (start, centroid(truth)) {
        (Some((x0, y0)), Some((x, y))) => distance(x0, y0, x, y),
        _ => 0.0,
    };
    TickMetrics {
        tick,
        alive: live.len() as u32,
        connected: live.iter().filter(|&&i| degree[i] >= alpha).count() as u32,
        subswarms: roots.len() as u32,
        largest: largest as u32,
        distance,
        near_contacts,
        min_distance,
        ..Default::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p(alpha: u32) -> MetricParams {
        MetricParams {
            radius: 1.0,
            alpha,
            avoid_radius: 0.2,
        }
    }

    fn at(pts: &[(f64, f64)]) -> Vec<RobotTruth> {
        pts.iter()
            .map(|&(x, y)| RobotTruth {
                x,
                y,
                alive: 1,
                ..Default::default()
            })
            .collect()
    }

    #[test]
    fn components_of_hand_made_graphs() {
        // A chain 0-1-2 and a pair 3-4, and an isolated 5.
        let t = at(&[
            (0.0, 0.0),
            (1.0, 0.0),
            (2.0, 0.0),
            (10.0, 0.0),
            (10.5, 0.0),
            (20.0, 0.0),
        ]);
        assert_eq!(components(&t, 1.0), 3);
        let m = compute(0, &t, p(1), centroid(&t));
        assert_eq!((m.alive, m.connected, m.subswarms), (6, 5, 3));
        assert_eq!(m.largest, 3, "the chain");
        let m2 = compute(0, &t, p(2), None);
        assert_eq!(
            m2.connected, 1,
            "only the middle of the chain has two neighbours"
        );
        // Killing the middle of the chain splits it.
        let mut k = t.clone();
        k[1].alive = 0;
        assert_eq!(components(&k, 1.0), 4);
        assert_eq!(components(&at(&[]), 1.0), 0);
        assert_eq!(components(&at(&[(0.0, 0.0)]), 1.0), 1);
    }

    /// The metrics by their definition: every pair of live robots compared, robots by id.
    fn by_definition(truth: &[RobotTruth], p: MetricParams) -> TickMetrics {
        let live: Vec<usize> = (0..truth.len()).filter(|&i| truth[i].alive == 1).collect();
        let mut uf = UnionFind::<usize>::new(truth.len());
        let mut degree = vec![0u32; truth.len()];
        let (mut near_contacts, mut min_distance) = (0, None::<f64>);
        for (k, &i) in live.iter().enumerate() {
            for &j in &live[k + 1..] {
                let (a, b) = (&truth[i], &truth[j]);
                let d = distance(a.x, a.y, b.x, b.y);
                if within_radius(d, p.radius) {
                    degree[i] += 1;
                    degree[j] += 1;
                    uf.union(i, j);
                    near_contacts += u32::from(d < p.avoid_radius * NEAR_CONTACT_FRACTION);
                    min_distance = Some(min_distance.map_or(d, |m: f64| m.min(d)));
                }
            }
        }
        let mut size = std::collections::HashMap::new();
        for &i in &live {
            *size.entry(uf.find(i)).or_insert(0u32) += 1;
        }
        TickMetrics {
            alive: live.len() as u32,
            connected: live.iter().filter(|&&i| degree[i] >= p.alpha).count() as u32,
            subswarms: size.len() as u32,
            largest: size.values().copied().max().unwrap_or(0),
            near_contacts,
            min_distance,
            ..Default::default()
        }
    }

    #[test]
    fn metrics_by_place_equal_the_definition_with_dead_and_lost_robots() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(33);
        for round in 0..60 {
            let n = rng.random_range(0..120);
            let side = rng.random_range(1.0..12.0);
            let mut t: Vec<RobotTruth> = (0..n)
                .map(|_| RobotTruth {
                    x: rng.random_range(0.0..side),
                    y: rng.random_range(0.0..side),
                    alive: u8::from(rng.random_bool(0.9)),
                    ..Default::default()
                })
                .collect();
            // A live robot with a position that is not a number is nobody's neighbour.
            if n > 0 && round % 3 == 0 {
                t[0] = RobotTruth {
                    x: f64::NAN,
                    alive: 1,
                    ..t[0]
                };
            }
            for alpha in [0, 1, 3] {
                let params = MetricParams {
                    radius: 1.0,
                    alpha,
                    avoid_radius: 0.3,
                };
                let (got, want) = (compute(0, &t, params, None), by_definition(&t, params));
                assert_eq!(got, want, "round {round}, {n} robots, alpha {alpha}");
            }
        }
    }

    #[test]
    fn distance_is_the_centroid_displacement() {
        let t0 = at(&[(0.0, 0.0), (2.0, 0.0)]);
        let t1 = at(&[(3.0, 4.0), (5.0, 4.0)]);
        assert_eq!(compute(1, &t1, p(1), centroid(&t0)).distance, 5.0);
    }

    #[test]
    fn near_contacts_count_pairs_closer_than_a_quarter_of_the_avoidance_radius() {
        // r_a = 0.2: a near contact is closer than 0.05. Pairs (0,1) at 0.04 and (2,3)
        // at 0.049 are; (3,4) at 0.051 is not; the dead robot 5 beside 0 counts for nothing.
        let mut t = at(&[
            (0.0, 0.0),
            (0.04, 0.0),
            (5.0, 0.0),
            (5.049, 0.0),
            (5.1, 0.0),
            (0.01, 0.0),
        ]);
        t[5].alive = 0;
        let m = compute(0, &t, p(1), None);
        assert_eq!(m.near_contacts, 2);
        assert!((m.min_distance.unwrap() - 0.04).abs() < 1e-12);
        let apart = at(&[(0.0, 0.0), (3.0, 0.0)]);
        let m = compute(0, &apart, p(1), None);
        assert_eq!((m.near_contacts, m.min_distance), (0, None));
    }
}
