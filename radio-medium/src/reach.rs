//! Who can reach whom: an R*-tree over live robots, rebuilt once per tick.

use rstar::primitives::GeomWithData;
use rstar::RTree;

type Point = GeomWithData<[f64; 2], u32>;

/// A spatial index over the live robots of one tick.
#[derive(Debug, Default)]
pub struct Reach {
    tree: RTree<Point>,
}

impl Reach {
    /// Indexes `(id, x, y)` points.
    pub fn build(points: impl Iterator<Item = (u32, f64, f64)>) -> Self {
        let items: Vec<Point> = points
            .map(|(id, x, y)| GeomWithData::new([x, y], id))
            .collect();
        Self {
            tree: RTree::bulk_load(items),
        }
    }

    /// Calls `f(id)` for every indexed robot within `radius` of `(x, y)`, and possibly a
    /// few a rounding error beyond it (the point's own robot included; the caller skips
    /// it and filters by exact distance). The order is unspecified.
    pub fn within(&self, x: f64, y: f64, radius: f64, mut f: impl FnMut(u32)) {
        // A hair wider than asked: `dx² + dy²` can round just above `r²` while the
        // square root (what callers compare) is exactly `r`. Callers filter exactly.
        let r = radius * (1.0 + 4.0 * f64::EPSILON);
        for p in self.tree.locate_within_distance([x, y], r * r) {
            f(p.data);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_exactly_the_points_within_the_radius() {
        let pts = [
            (0, 0.0, 0.0),
            (1, 1.0, 0.0),
            (2, 0.0, 1.0000001),
            (3, 5.0, 5.0),
        ];
        let r = Reach::build(pts.iter().copied());
        let mut got = vec![];
        r.within(0.0, 0.0, 1.0, |id| got.push(id));
        got.sort();
        assert_eq!(got, vec![0, 1]);
    }
}
