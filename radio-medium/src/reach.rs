//! Who can reach whom: a uniform grid over live robots, rebuilt once per tick.
//!
//! Every query of a tick has about the same radius, so a grid whose cells are that
//! radius wide answers one with three contiguous runs of points (the 3×3 cells around
//! it), and builds in O(n) with a counting sort; an R*-tree pays a tree walk per query.

/// One indexed robot.
#[derive(Clone, Copy, Debug)]
struct Entry {
    x: f64,
    y: f64,
    /// The robot's heading when indexed with one ([`Reach::build_headed`]), else 0.
    heading: f64,
    id: u32,
}

/// A robot [`Reach::within_near`] found: its id and heading, and its offset from the
/// query point as the index computed it.
#[derive(Clone, Copy, Debug)]
pub struct Near {
    /// The robot's id.
    pub id: u32,
    /// `x − x₀`: the very difference [`shared::geometry::distance`] takes.
    pub dx: f64,
    /// `y − y₀`, likewise.
    pub dy: f64,
    /// `dx² + dy²`, whose square root is that distance.
    pub d2: f64,
    /// Its heading as indexed (0 unless built with [`Reach::build_headed`]).
    pub heading: f64,
}

/// A spatial index over the live robots of one tick.
#[derive(Clone, Debug, Default)]
pub struct Reach {
    /// Lower-left corner of cell (0, 0).
    x0: f64,
    y0: f64,
    /// 1 / cell side.
    inv: f64,
    /// Largest coordinate magnitude indexed: bounds the rounding of cell lookups.
    scale: f64,
    nx: usize,
    ny: usize,
    /// The points, sorted by cell, cells row by row.
    entries: Vec<Entry>,
    /// Cell `c`'s points are `entries[start[c]..start[c + 1]]`.
    start: Vec<usize>,
}

/// Cells allowed per point: bounds the memory of a sparse swarm.
const CELLS_PER_POINT: usize = 4;

impl Reach {
    /// Indexes `(id, x, y)` points for queries of about `radius` (any radius works; one
    /// near it is fastest). Points with a non-finite coordinate are never found.
    pub fn build(points: impl Iterator<Item = (u32, f64, f64)>, radius: f64) -> Self {
        Self::build_headed(points.map(|(id, x, y)| (id, x, y, 0.0)), radius)
    }

    /// [`Reach::build`] of `(id, x, y, heading)` points: [`Reach::within_near`] gives
    /// each found robot's heading with it, so that a caller need not look it up.
    pub fn build_headed(points: impl Iterator<Item = (u32, f64, f64, f64)>, radius: f64) -> Self {
        let mut entries: Vec<Entry> = points
            .filter(|&(_, x, y, _)| x.is_finite() && y.is_finite())
            .map(|(id, x, y, heading)| Entry { x, y, heading, id })
            .collect();
        if entries.is_empty() {
            return Self::default();
        }
        let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        for e in &entries {
            (x0, y0, x1, y1) = (x0.min(e.x), y0.min(e.y), x1.max(e.x), y1.max(e.y));
        }
        let scale = [x0, y0, x1, y1].iter().fold(0.0f64, |m, v| m.max(v.abs()));
        // A hair wider than the radius, so that two points within it, their cells
        // looked up with rounding, are never more than one cell apart.
        let mut cell = radius.abs() * (1.0 + 1e-9) + 16.0 * f64::EPSILON * scale;
        let (w, h) = (x1 - x0, y1 - y0);
        let max_cells = CELLS_PER_POINT * entries.len() + 16;
        let fits = |cell: f64| (w / cell + 1.0) * (h / cell + 1.0) <= max_cells as f64;
        if !(cell.is_finite() && cell > 0.0) {
            cell = f64::MAX;
        }
        while !fits(cell) && cell < f64::MAX / 2.0 {
            cell *= 2.0;
        }
        let (nx, ny) = if w.is_finite() && h.is_finite() && fits(cell) {
            ((w / cell) as usize + 1, (h / cell) as usize + 1)
        } else {
            (1, 1)
        };
        let mut grid = Self {
            x0,
            y0,
            inv: 1.0 / cell,
            scale,
            nx,
            ny,
            entries: Vec::new(),
            start: vec![0; nx * ny + 1],
        };
        // Counting sort by cell; stable, so each cell keeps the input order.
        let cells: Vec<usize> = entries.iter().map(|e| grid.cell_of(e.x, e.y)).collect();
        for &c in &cells {
            grid.start[c + 1] += 1;
        }
        for c in 0..nx * ny {
            grid.start[c + 1] += grid.start[c];
        }
        let mut next = grid.start.clone();
        let mut sorted = vec![entries[0]; entries.len()];
        for (e, &c) in entries.drain(..).zip(&cells) {
            sorted[next[c]] = e;
            next[c] += 1;
        }
        grid.entries = sorted;
        grid
    }

    /// The indexed ids, cell by cell: robots near each other are mostly near in this
    /// order, so visiting robots in it keeps their neighbours' data in cache.
    pub fn ids(&self) -> impl Iterator<Item = u32> + '_ {
        self.entries.iter().map(|e| e.id)
    }

    /// Column of `x`, clamped to the grid (saturating casts: NaN and -inf give 0).
    fn col(&self, x: f64) -> usize {
        (((x - self.x0) * self.inv).floor() as usize).min(self.nx - 1)
    }

    /// Row of `y`, clamped to the grid.
    fn row(&self, y: f64) -> usize {
        (((y - self.y0) * self.inv).floor() as usize).min(self.ny - 1)
    }

    fn cell_of(&self, x: f64, y: f64) -> usize {
        self.row(y) * self.nx + self.col(x)
    }

    /// Calls `f(id)` for every indexed robot within `radius` of `(x, y)`, and possibly a
    /// few a rounding error beyond it (the point's own robot included; the caller skips
    /// it and filters by exact distance). The order is unspecified. A non-finite
    /// `(x, y)` finds nothing.
    pub fn within(&self, x: f64, y: f64, radius: f64, mut f: impl FnMut(u32)) {
        self.within_near(x, y, radius, |n| f(n.id));
    }

    /// [`Reach::within`], giving what the index knows of each robot found ([`Near`]), so
    /// that a caller need not look its position or heading up again.
    #[inline]
    pub fn within_near(&self, x: f64, y: f64, radius: f64, mut f: impl FnMut(Near)) {
        if self.entries.is_empty() || !(x.is_finite() && y.is_finite()) {
            return;
        }
        // A hair wider than asked: `dx² + dy²` can round just above `r²` while the
        // square root (what callers compare) is exactly `r`. Callers filter exactly.
        let r = radius.abs() * (1.0 + 4.0 * f64::EPSILON);
        let r2 = r * r;
        // The box of cells is wider still by the rounding of `x ± r` and of the lookup.
        let slack = 8.0 * f64::EPSILON * (r + self.scale);
        let (rx, ry) = (
            r + slack + 8.0 * f64::EPSILON * x.abs(),
            r + slack + 8.0 * f64::EPSILON * y.abs(),
        );
        let (c0, c1) = (self.col(x - rx), self.col(x + rx));
        for row in self.row(y - ry)..=self.row(y + ry) {
            let base = row * self.nx;
            for e in &self.entries[self.start[base + c0]..self.start[base + c1 + 1]] {
                let (dx, dy) = (e.x - x, e.y - y);
                let d2 = dx * dx + dy * dy;
                if d2 <= r2 {
                    f(Near {
                        id: e.id,
                        dx,
                        dy,
                        d2,
                        heading: e.heading,
                    });
                }
            }
        }
    }

    /// Calls `f(a, b)` once for every unordered pair of indexed robots within `radius`
    /// of each other, and possibly a few a rounding error beyond it (the caller filters
    /// by exact distance). The order, of the pairs and within one, is unspecified.
    pub fn pairs(&self, radius: f64, mut f: impl FnMut(u32, u32)) {
        self.pairs_near(radius, |a, b, _| f(a, b));
    }

    /// [`Reach::pairs`], giving each pair's squared distance as `dx² + dy²` of the
    /// indexed coordinates, so that a caller need not look the two up again: either
    /// order of the two gives the same bits (`b − a` is exactly `−(a − b)`).
    pub fn pairs_near(&self, radius: f64, mut f: impl FnMut(u32, u32, f64)) {
        if self.entries.is_empty() {
            return;
        }
        let r = radius.abs() * (1.0 + 4.0 * f64::EPSILON);
        let r2 = r * r;
        // Cells two points within `r` can be apart, lookup rounding included.
        let reach = ((r + 16.0 * f64::EPSILON * self.scale) * self.inv).ceil();
        let k = if reach.is_nan() {
            return;
        } else {
            (reach as usize).clamp(1, self.nx.max(self.ny))
        };
        for row in 0..self.ny {
            for col in 0..self.nx {
                let c = row * self.nx + col;
                // This cell and the next k to the right are contiguous; then the 2k + 1
                // cells of each of the k rows above: every pair is seen from one side.
                let right = self.start[row * self.nx + (col + k).min(self.nx - 1) + 1];
                let (lo, hi) = (col.saturating_sub(k), (col + k).min(self.nx - 1));
                for i in self.start[c]..self.start[c + 1] {
                    let a = self.entries[i];
                    let mut visit = |e: &Entry| {
                        let (dx, dy) = (e.x - a.x, e.y - a.y);
                        let d2 = dx * dx + dy * dy;
                        if d2 <= r2 {
                            f(a.id, e.id, d2);
                        }
                    };
                    self.entries[i + 1..right].iter().for_each(&mut visit);
                    for up in row + 1..=(row + k).min(self.ny - 1) {
                        let base = up * self.nx;
                        self.entries[self.start[base + lo]..self.start[base + hi + 1]]
                            .iter()
                            .for_each(&mut visit);
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use shared::geometry::{distance, within_radius};

    #[test]
    fn finds_exactly_the_points_within_the_radius() {
        let pts = [
            (0, 0.0, 0.0),
            (1, 1.0, 0.0),
            (2, 0.0, 1.0000001),
            (3, 5.0, 5.0),
        ];
        let r = Reach::build(pts.iter().copied(), 1.0);
        let mut got = vec![];
        r.within(0.0, 0.0, 1.0, |id| got.push(id));
        got.sort();
        assert_eq!(got, vec![0, 1]);
    }

    #[test]
    fn odd_inputs_find_nothing_and_do_not_panic() {
        let pts = [(0, f64::NAN, 0.0), (1, f64::INFINITY, 1.0), (2, 1.0, 1.0)];
        for radius in [0.0, -1.0, f64::NAN, f64::INFINITY, 1e-300, 1e300] {
            let r = Reach::build(pts.iter().copied(), radius);
            let mut got = vec![];
            r.within(f64::NAN, 0.0, 1.0, |id| got.push(id));
            r.within(1.0, 1.0, f64::NAN, |id| got.push(id));
            assert!(got.is_empty());
            r.within(1.0, 1.0, radius, |id| got.push(id));
            r.within(1.0, 1.0, f64::INFINITY, |id| got.push(id));
            assert!(got.iter().all(|&id| id == 2));
            r.pairs(radius, |_, _| {});
        }
        Reach::default().within(0.0, 0.0, 1.0, |_| panic!("empty"));
        Reach::default().pairs(1.0, |_, _| panic!("empty"));
    }

    /// The ids within `radius` of each point as callers see them: exact filter applied.
    fn brute(pts: &[(u32, f64, f64)], x: f64, y: f64, radius: f64) -> Vec<u32> {
        pts.iter()
            .filter(|p| within_radius(distance(x, y, p.1, p.2), radius))
            .map(|p| p.0)
            .collect()
    }

    fn points() -> impl Strategy<Value = Vec<(u32, f64, f64)>> {
        // Coarse coordinates make exact-radius ties frequent; a far offset tests rounding.
        (
            prop::collection::vec((0i32..40, 0i32..40), 0..120),
            prop_oneof![Just(0.0), Just(1e6), Just(-3.7e4)],
        )
            .prop_map(|(v, off)| {
                v.into_iter()
                    .enumerate()
                    .map(|(i, (x, y))| (i as u32, off + x as f64 * 0.25, off + y as f64 * 0.1))
                    .collect()
            })
    }

    proptest! {
        #[test]
        fn within_agrees_with_brute_force(
            pts in points(),
            built in prop_oneof![Just(1.0), Just(0.3), Just(2.5), Just(1e-6)],
            radius in prop_oneof![Just(1.0), Just(0.5), Just(0.3), Just(3.0)],
        ) {
            let reach = Reach::build(pts.iter().copied(), built);
            for &(_, x, y) in &pts {
                let mut got = vec![];
                reach.within(x, y, radius, |id| got.push(id));
                got.retain(|&j| within_radius(distance(x, y, pts[j as usize].1, pts[j as usize].2), radius));
                got.sort();
                prop_assert_eq!(got, brute(&pts, x, y, radius));
            }
        }

        #[test]
        fn pairs_agree_with_brute_force(
            pts in points(),
            built in prop_oneof![Just(1.0), Just(0.3), Just(2.5)],
            radius in prop_oneof![Just(1.0), Just(0.5), Just(0.3), Just(3.0)],
        ) {
            let reach = Reach::build(pts.iter().copied(), built);
            let mut got = vec![];
            reach.pairs_near(radius, |a, b, d2| {
                let (p, q) = (pts[a.min(b) as usize], pts[a.max(b) as usize]);
                // The squared distance is the very sum `distance` takes, in either order.
                assert_eq!(d2.sqrt().to_bits(), distance(p.1, p.2, q.1, q.2).to_bits());
                if within_radius(distance(p.1, p.2, q.1, q.2), radius) {
                    got.push((a.min(b), a.max(b)));
                }
            });
            got.sort();
            let mut want = vec![];
            for &(i, x, y) in &pts {
                want.extend(brute(&pts, x, y, radius).into_iter().filter(|&j| j > i).map(|j| (i, j)));
            }
            want.sort();
            prop_assert_eq!(got, want);
        }
    }
}
