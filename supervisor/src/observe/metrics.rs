//! The swarm metrics of thesis §6.2, computed from ground truth.
//!
//! Edges join live robots whose true distance is within `r` ([`within_radius`]).
//! Connected robots have at least α such neighbours; sub-swarms are the connected
//! components ("1-connected swarms"); distance travelled is the displacement of the live
//! robots' centroid from the tick-0 centroid.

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
}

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

/// Calls `f(i, j)` once for every edge `i < j` of the live robots' radius graph.
fn edges(truth: &[RobotTruth], r: f64, mut f: impl FnMut(usize, usize)) {
    let reach = Reach::build(
        truth
            .iter()
            .enumerate()
            .filter(|(_, t)| t.alive == 1)
            .map(|(i, t)| (i as u32, t.x, t.y)),
        r,
    );
    reach.pairs(r, |a, b| {
        let (i, j) = (a.min(b) as usize, a.max(b) as usize);
        let (p, q) = (&truth[i], &truth[j]);
        if within_radius(distance(p.x, p.y, q.x, q.y), r) {
            f(i, j);
        }
    });
}

/// Number of connected components among live robots.
pub fn components(truth: &[RobotTruth], r: f64) -> u32 {
    let mut uf = UnionFind::<usize>::new(truth.len());
    edges(truth, r, |i, j| {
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
    edges(truth, r, |i, j| {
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

/// Computes the truth-derived columns of one tick.
pub fn compute(
    tick: u64,
    truth: &[RobotTruth],
    r: f64,
    alpha: u32,
    start: Option<(f64, f64)>,
) -> TickMetrics {
    let mut degree = vec![0u32; truth.len()];
    let mut uf = UnionFind::<usize>::new(truth.len());
    edges(truth, r, |i, j| {
        degree[i] += 1;
        degree[j] += 1;
        uf.union(i, j);
    });
    let live: Vec<usize> = truth
        .iter()
        .enumerate()
        .filter(|(_, t)| t.alive == 1)
        .map(|(i, _)| i)
        .collect();
    let mut roots: Vec<usize> = live.iter().map(|&i| uf.find(i)).collect();
    roots.sort_unstable();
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
        distance,
        ..Default::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
        let m = compute(0, &t, 1.0, 1, centroid(&t));
        assert_eq!((m.alive, m.connected, m.subswarms), (6, 5, 3));
        let m2 = compute(0, &t, 1.0, 2, None);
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

    #[test]
    fn distance_is_the_centroid_displacement() {
        let t0 = at(&[(0.0, 0.0), (2.0, 0.0)]);
        let t1 = at(&[(3.0, 4.0), (5.0, 4.0)]);
        assert_eq!(compute(1, &t1, 1.0, 1, centroid(&t0)).distance, 5.0);
    }
}
