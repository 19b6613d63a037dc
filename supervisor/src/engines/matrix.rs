//! The thesis's macroscopic matrix model of grid alpha (chapters 3 and 4), as a transport.
//!
//! One [`MatrixModel`] holds the whole swarm as the thesis writes it: the proximity
//! matrix `A = [a_ij]` (§3.3.1), `B` (all `r`), `C = A − B`, the binary `D`, the column
//! `Connect`, the column `State` (§3.3.2), the `N × 2` `Direction` (§3.3.3), the
//! State-Connect augmented matrix (§3.3.5), and the observer of §4.1: `E` (`r_a` off the
//! diagonal), `F = A − E`, `InRadius`, `G = A(n) − A(n−1)`, `DistanceChange`,
//! `H = InRadius NAND DistanceChange`, the column `Observer` and Observer-Dummy, plus the
//! control input's Input-Direction (§4.2). Encodings are the thesis's: `d_ij` 0 =
//! connected, `Connect` 0 = connected to the swarm, `State` 0 = Forward, directions
//! N `00`, S `01`, E `10`, W `11` ([`GridDirection::bits`]), `h_ij` 0 = heading for a
//! collision, `Observer` 0 = threatened.
//!
//! # One tick
//!
//! [`MatrixModel::step`] takes the world at tick `n` (the positions `X(n)`, `Y(n)`) to
//! `n + 1`:
//!
//! 1. every matrix of tick `n` is computed from `X(n)`, `Y(n)` and the kept `A(n−1)`;
//! 2. `State(n+1) = (State(n) ∧ Connect(n)) ⊕ Connect(n)` (Table 1), for every robot;
//! 3. `Direction(n+1)` by the layered architecture of §4.4, one layer per robot, highest
//!    first: collision avoidance (`Observer-Dummy ⊕ Direction(n)`, Table 3) when the
//!    layer is on and `observer_i = 0`; else the control input
//!    (`(Input-Direction ⊕ Direction(n)) ⊕ Direction(n)`, Table 4) once it is active;
//!    else the coherence rules (`State-Connect ⊕ Direction(n)`, Table 2);
//! 4. `X(n+1) = X(n) + dx`, `Y(n+1) = Y(n) + dy` with
//!    `(dx, dy) = GridDirection::displacement(Direction(n+1), d)` (figure 2).
//!
//! This is exactly what the microscopic model computes robot by robot
//! (`robot_agent::controller::alpha_grid` over `radio_medium::Medium` with no noise and
//! `grid: true`), so both produce bit-identical trajectories; the tests check it.
//!
//! # Modelling choices
//!
//! - `a_ij` is [`shared::geometry::distance`]`(x_i, y_i, x_j, y_j)`, the medium's own
//!   expression, so every entry equals the micro robot's noiseless range bit for bit.
//! - `d_ij = 0` iff [`within_radius`]`(a_ij, r)`, i.e. `c_ij ≤ 0`: the thesis leaves
//!   `c_ij = 0` open and the workspace counts a distance of exactly `r` as connected.
//! - `Connect_i = 0` iff row `i` of `D` holds at least `α + 1` zeros; the diagonal is
//!   always zero (`a_ii = 0`), so that is "at least α *other* robots within `r`".
//! - `State(0)` is all Forward and `Direction(0)` is the nearest grid direction of each
//!   initial heading, as a freshly started micro robot has it.
//! - At the first computed tick there is no `A(n−1)`: `G` is then all zeros, so
//!   `DistanceChange` is all zeros and the observer cannot fire (the micro robot has no
//!   previous reading either).
//! - The diagonal of `H` is 1 by construction (`e_ii = 0` makes `f_ii = 0`, not
//!   negative; `g_ii = 0`), so a robot never threatens itself, as the micro robot never
//!   senses itself.
//! - Input-Direction is every row the nearest grid direction of the control heading; it
//!   applies from `from_tick` on and is all `00` (and inactive) without a control input.
//! - A robot whose initial truth says dead (`alive == 0`) neither senses nor is sensed
//!   (its off-diagonal `d_ij` is 1, its `InRadius` entries 0) and never moves, as in the
//!   medium.
//! - All `N × N` matrices are symmetric bit for bit (the distance expression is symmetric
//!   under swapping the two robots), so row reductions (`Connect`, `Observer`) are
//!   computed over columns, which nalgebra stores contiguously.
//! - The world at `n + 1` records, in [`RobotTruth::state`], the state reported for the
//!   step `n → n + 1`: Avoidance when that layer fired, else Coherence when
//!   `State(n+1) = 1`, else Forward; the truth at tick 0 is the initial truth verbatim.
//!
//! # Why the true `A(n−1)` is the micro robot's previous reading
//!
//! A micro robot remembers `a_ij(n−1)` only for the neighbours it sensed at `n − 1`
//! (those within `r`) and takes `+∞` for any other; the matrix model always has the true
//! `a_ij(n−1)`. The two can only matter where `InRadius_ij = 1`, i.e. `a_ij(n) < r_a`.
//! Each robot moves at most `d` per tick, so `a_ij(n−1) ≤ a_ij(n) + 2d < r_a + 2d`, and
//! when `2d < r − r_a` (the defaults: 0.2 < 0.8) that is below `r`: `j` was sensed at
//! `n − 1` and the micro's previous reading is the very same double as the macro's
//! `a_ij(n−1)`. Even without that margin the answer agrees: a `j` not sensed at `n − 1`
//! was farther than `r > r_a > a_ij(n)`, so `a_ij(n) − a_ij(n−1) < 0` exactly as
//! `a_ij(n) − ∞ < 0`, and `DistanceChange_ij = 1` either way.
//!
//! # Where the micro model can differ
//!
//! - The matrix model sees every robot; a micro frame holds the nearest
//!   [`shared::wire::MAX_NEIGHBOURS`] (32). `Connect` still agrees while `α ≤ 32`, but
//!   the observer can differ for a robot with more than 32 neighbours within `r` (a
//!   truncated neighbour reads `+∞` at `n − 1`).
//! - Pairs at exactly `r` no longer differ: `dx² + dy²` can be one ulp above `r²` while its square
//!   root rounds to `r` (with `r = 1`: `1 + 2⁻⁵²`, which a 0.1 lattice with accumulated
//!   drift reaches, e.g. at a 3-4-5 offset). The medium's uniform grid
//!   (`radio_medium::reach`) searches a few ulps wider and leaves the decision to
//!   [`within_radius`], as the matrix model does, so the `r = 1` lattice runs are
//!   bit-identical too (an earlier R*-tree test `dx² + dy² ≤ r²` dropped such pairs).
//!
//! # Cost
//!
//! Time and memory are `O(N²)` per tick: eleven `N × N` matrices, about `60 N²` bytes
//! (240 MB for 2,000 robots). Buffers are allocated once, in [`MatrixModel::try_new`],
//! and reused; `A(n−1)` is kept by swapping two buffers, never by copying.

use nalgebra::{DMatrix, DVector};
use shared::geometry::{distance, within_radius, wrap_angle, GridDirection};
use shared::scenario::Scenario;
use shared::wire::{RobotState, RobotTruth};

/// The matrices could not be allocated: `N²` entries do not fit in memory.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error(
    "the matrix model of {robots} robots needs about {} MB, which could not be allocated",
    bytes / 1_000_000
)]
pub struct MatrixTooLarge {
    /// Fleet size asked for.
    pub robots: usize,
    /// Bytes the matrices need (saturated at `u64::MAX`).
    pub bytes: u64,
}

/// The whole swarm as the thesis's matrices, stepped by the thesis's equations.
///
/// The `N × N` matrices, `Connect`, State-Connect, `Observer`, Observer-Dummy and
/// Input-Direction are those of the tick last computed — by
/// [`MatrixModel::matrices_at_current_tick`] or as the first part of
/// [`MatrixModel::step`] — so after `step(n)` they still show tick `n`, while `State`,
/// `Direction`, `X` and `Y` are already those of `n + 1`.
#[derive(Clone, Debug)]
pub struct MatrixModel {
    alpha: u32,
    radius: f64,
    avoid_radius: f64,
    step_length: f64,
    collision_avoidance: bool,
    /// First tick of the control input, when there is one.
    control_from: Option<u64>,
    /// 1 for a live robot, 0 for a dead one (fixed at construction).
    alive: Vec<u8>,
    /// The current world as the medium would report it (pads, alive flags and the
    /// initial headings carried verbatim).
    world: Vec<RobotTruth>,

    x: DVector<f64>,
    y: DVector<f64>,
    a: DMatrix<f64>,
    a_prev: DMatrix<f64>,
    b: DMatrix<f64>,
    c: DMatrix<f64>,
    d: DMatrix<u8>,
    e: DMatrix<f64>,
    f: DMatrix<f64>,
    g: DMatrix<f64>,
    in_radius: DMatrix<u8>,
    distance_change: DMatrix<u8>,
    h: DMatrix<u8>,
    connect: DMatrix<u8>,
    state: DMatrix<u8>,
    direction: DMatrix<u8>,
    state_connect: DMatrix<u8>,
    observer: DMatrix<u8>,
    observer_dummy: DMatrix<u8>,
    input_direction: DMatrix<u8>,
    /// Scratch for the candidate `Direction(n+1)` of each layer and `State(n+1)`.
    next_coherence: DMatrix<u8>,
    next_avoidance: DMatrix<u8>,
    next_input: DMatrix<u8>,
    next_state: DMatrix<u8>,

    /// `A` holds a reading (of the previous world, once the world has moved on).
    a_valid: bool,
    /// `a_prev` holds `A(n−1)` of the tick last computed.
    has_previous: bool,
    /// The `N × N` matrices are those of the current world.
    fresh: bool,
    /// The control input is active at the tick last computed.
    input_active: bool,
}

/// A zeroed `rows × cols` matrix, allocated fallibly.
fn try_zeros<T: nalgebra::Scalar + Copy>(
    rows: usize,
    cols: usize,
    zero: T,
) -> Result<DMatrix<T>, ()> {
    let len = rows.checked_mul(cols).ok_or(())?;
    let mut v = Vec::new();
    v.try_reserve_exact(len).map_err(|_| ())?;
    v.resize(len, zero);
    Ok(DMatrix::from_vec(rows, cols, v))
}

/// `State(n+1) = (State(n) ∧ Connect(n)) ⊕ Connect(n)` (Table 1), row by row into `out`.
///
/// All three are `N × 1` columns of 0/1.
pub fn next_state(state: &DMatrix<u8>, connect: &DMatrix<u8>, out: &mut DMatrix<u8>) {
    for ((o, &s), &c) in out.iter_mut().zip(state.iter()).zip(connect.iter()) {
        *o = (s & c) ^ c;
    }
}

/// The State-Connect augmented matrix `[State | Connect]` with every all-ones row turned
/// to all zeros (§3.3.5), into the `N × 2` `out`.
pub fn state_connect(state: &DMatrix<u8>, connect: &DMatrix<u8>, out: &mut DMatrix<u8>) {
    for i in 0..out.nrows() {
        let (s, c) = (state[i], connect[i]);
        // Coh + ~con acts like Fw + con (move on forward), so `1 1` becomes `0 0`.
        let keep = !(s & c) & 1;
        out[(i, 0)] = s & keep;
        out[(i, 1)] = c & keep;
    }
}

/// `out = m ⊕ Direction(n)`, the form of both Table 2 (`m` = State-Connect) and Table 3
/// (`m` = Observer-Dummy). All are `N × 2`.
pub fn xor_direction(m: &DMatrix<u8>, direction: &DMatrix<u8>, out: &mut DMatrix<u8>) {
    for ((o, &a), &b) in out.iter_mut().zip(m.iter()).zip(direction.iter()) {
        *o = a ^ b;
    }
}

/// `out = (Input-Direction ⊕ Direction(n)) ⊕ Direction(n)` (Table 4). All are `N × 2`.
pub fn input_direction_update(input: &DMatrix<u8>, direction: &DMatrix<u8>, out: &mut DMatrix<u8>) {
    for ((o, &i), &d) in out.iter_mut().zip(input.iter()).zip(direction.iter()) {
        *o = (i ^ d) ^ d;
    }
}

/// The per-tick results of one column `j` of the `N × N` matrices.
struct ColumnOut {
    /// Zeros in column `j` of `D` (= row `j`, by symmetry), diagonal included.
    zeros: u64,
    /// Every entry of column `j` of `H` is 1.
    all_h: bool,
}

/// What column `j` of the `N × N` matrices is computed from.
#[derive(Clone, Copy)]
struct ColumnReads<'a> {
    /// Positions `X`, `Y` and alive flags, one per robot.
    xs: &'a [f64],
    ys: &'a [f64],
    alive: &'a [u8],
    /// Connectivity radius `r` and avoidance radius `r_a`.
    r: f64,
    r_a: f64,
    /// Column `j` of `A(n−1)` (unread when `PREV` is false).
    a_prev: &'a [f64],
}

/// Column `j` of each `N × N` matrix a tick writes.
struct ColumnWrites<'a> {
    a: &'a mut [f64],
    c: &'a mut [f64],
    f: &'a mut [f64],
    g: &'a mut [f64],
    d: &'a mut [u8],
    in_radius: &'a mut [u8],
    distance_change: &'a mut [u8],
    h: &'a mut [u8],
}

/// Fills column `j` of every `N × N` matrix. `PREV`: whether `A(n−1)` exists.
///
/// Kept free of the struct so the borrows of the many buffers stay disjoint, and
/// generic over `PREV` so the inner loop has no tick-invariant branch.
#[inline(always)]
fn column<const PREV: bool>(j: usize, read: ColumnReads, write: ColumnWrites) -> ColumnOut {
    let ColumnReads {
        xs,
        ys,
        alive,
        r,
        r_a,
        a_prev,
    } = read;
    let ColumnWrites {
        a,
        c,
        f,
        g,
        d,
        in_radius,
        distance_change,
        h,
    } = write;
    let n = xs.len();
    // Equal lengths up front let the compiler drop the bounds checks below.
    let (ys, alive) = (&ys[..n], &alive[..n]);
    let (a, a_prev, c, f, g) = (
        &mut a[..n],
        &a_prev[..n],
        &mut c[..n],
        &mut f[..n],
        &mut g[..n],
    );
    let (d, in_radius, distance_change, h) = (
        &mut d[..n],
        &mut in_radius[..n],
        &mut distance_change[..n],
        &mut h[..n],
    );
    let (xj, yj, live_j) = (xs[j], ys[j], alive[j]);
    let mut zeros = 0u64;
    let mut all_h = 1u8;
    for i in 0..n {
        // Entry (i, j): robot i's row, robot j's column, exactly the medium's range.
        let aij = distance(xs[i], ys[i], xj, yj);
        a[i] = aij;
        c[i] = aij - r;
        let diagonal = i == j;
        // E has r_a off the diagonal only, so f_ii = a_ii = 0 and never "inside".
        let e_ij = if diagonal { 0.0 } else { r_a };
        let fij = aij - e_ij;
        f[i] = fij;
        // The true A(n−1) stands in for the micro robot's remembered range (or +∞ for a
        // robot it did not sense): both give the same sign wherever f_ij < 0, see the
        // module docs. Without A(n−1) (first tick) G is 0 and nothing can fire.
        let gij = if PREV { aij - a_prev[i] } else { 0.0 };
        g[i] = gij;
        // A pair of live robots senses each other; a dead robot is invisible.
        let pair = u8::from(!diagonal) & alive[i] & live_j;
        // `within_radius(a, r)` is `a − r ≤ 0`, the sign of c_ij (IEEE subtraction of
        // distinct doubles is never zero), so D is C with the thesis's 0/1 mapping.
        let dij = u8::from(!((diagonal || pair == 1) && within_radius(aij, r)));
        d[i] = dij;
        let ir = pair & u8::from(fij < 0.0);
        in_radius[i] = ir;
        let dc = pair & u8::from(PREV && gij < 0.0);
        distance_change[i] = dc;
        let hij = !(ir & dc) & 1;
        h[i] = hij;
        zeros += u64::from(1 - dij);
        all_h &= hij;
    }
    ColumnOut {
        zeros,
        all_h: all_h == 1,
    }
}

impl MatrixModel {
    /// The model of `scenario` over the `initial` truth (one record per robot; its
    /// length is the fleet size). Headings become the nearest grid direction, every
    /// robot starts in the Forward state.
    ///
    /// # Panics
    ///
    /// Only if the `N × N` matrices cannot be allocated; [`MatrixModel::try_new`]
    /// returns that as an error instead.
    pub fn new(scenario: &Scenario, initial: &[RobotTruth]) -> Self {
        match Self::try_new(scenario, initial) {
            Ok(m) => m,
            Err(e) => panic!("{e}"),
        }
    }

    /// Bytes the matrices of an `robots`-robot model take (`None` on overflow).
    pub fn memory_bytes(robots: usize) -> Option<u64> {
        let n = robots as u64;
        let square = n.checked_mul(n)?;
        // Seven f64 and four u8 N × N matrices, plus O(N) columns.
        square
            .checked_mul(7 * 8 + 4)?
            .checked_add(n.checked_mul(64)?)
    }

    /// Like [`MatrixModel::new`], but reports a fleet too large for memory.
    pub fn try_new(scenario: &Scenario, initial: &[RobotTruth]) -> Result<Self, MatrixTooLarge> {
        let n = initial.len();
        let too_large = || MatrixTooLarge {
            robots: n,
            bytes: Self::memory_bytes(n).unwrap_or(u64::MAX),
        };
        let square = |fill: f64| try_zeros(n, n, fill).map_err(|_| too_large());
        let square_u8 = || try_zeros(n, n, 0u8).map_err(|_| too_large());
        let narrow = |cols: usize| try_zeros(n, cols, 0u8).map_err(|_| too_large());

        let mut e = square(scenario.avoid_radius)?;
        e.fill_diagonal(0.0);
        let mut direction = narrow(2)?;
        let mut x = DVector::zeros(n);
        let mut y = DVector::zeros(n);
        for (i, t) in initial.iter().enumerate() {
            let (b1, b2) = GridDirection::nearest(t.heading).bits();
            direction[(i, 0)] = u8::from(b1);
            direction[(i, 1)] = u8::from(b2);
            x[i] = t.x;
            y[i] = t.y;
        }
        let control = scenario.control;
        let mut input_direction = narrow(2)?;
        if let Some(c) = control {
            // The same expression as the micro robot's `active_heading` + `nearest`.
            let (b1, b2) = GridDirection::nearest(wrap_angle(c.heading_deg.to_radians())).bits();
            for i in 0..n {
                input_direction[(i, 0)] = u8::from(b1);
                input_direction[(i, 1)] = u8::from(b2);
            }
        }
        let mut observer_dummy = narrow(2)?;
        observer_dummy.column_mut(1).fill(1);
        Ok(Self {
            alpha: scenario.alpha,
            radius: scenario.radius,
            avoid_radius: scenario.avoid_radius,
            step_length: scenario.step_length,
            collision_avoidance: scenario.collision_avoidance,
            control_from: control.map(|c| c.from_tick),
            alive: initial.iter().map(|t| u8::from(t.alive == 1)).collect(),
            world: initial.to_vec(),
            x,
            y,
            a: square(0.0)?,
            a_prev: square(0.0)?,
            b: square(scenario.radius)?,
            c: square(0.0)?,
            d: square_u8()?,
            e,
            f: square(0.0)?,
            g: square(0.0)?,
            in_radius: square_u8()?,
            distance_change: square_u8()?,
            h: square_u8()?,
            connect: narrow(1)?,
            state: narrow(1)?,
            direction,
            state_connect: narrow(2)?,
            observer: narrow(1)?,
            observer_dummy,
            input_direction,
            next_coherence: narrow(2)?,
            next_avoidance: narrow(2)?,
            next_input: narrow(2)?,
            next_state: narrow(1)?,
            a_valid: false,
            has_previous: false,
            fresh: false,
            input_active: false,
        })
    }

    /// Fleet size `N`.
    pub fn len(&self) -> usize {
        self.world.len()
    }

    /// Whether the fleet is empty.
    pub fn is_empty(&self) -> bool {
        self.world.is_empty()
    }

    /// The current world, as the medium reports it: positions `X`, `Y`, the grid heading
    /// of `Direction`, the state reported for the last step, the alive flag.
    pub fn truth(&self) -> Vec<RobotTruth> {
        self.world.clone()
    }

    /// The current world, into a reused buffer.
    pub fn truth_into(&self, out: &mut Vec<RobotTruth>) {
        out.clear();
        out.extend_from_slice(&self.world);
    }

    /// Computes every matrix of tick `tick` for the current world (once per world; a
    /// second call only re-evaluates whether the control input is active) and returns
    /// the model so the matrices can be read.
    pub fn matrices_at_current_tick(&mut self, tick: u64) -> &Self {
        if !self.fresh {
            self.compute_pairwise();
            self.fresh = true;
        }
        self.input_active = self.control_from.is_some_and(|from| tick >= from);
        // O(N) columns from the State of this world.
        state_connect(&self.state, &self.connect, &mut self.state_connect);
        self.observer_dummy
            .column_mut(0)
            .copy_from(&self.observer.column(0));
        self
    }

    /// The `N × N` part of tick `n`: `A` to `H`, `Connect` and `Observer`.
    fn compute_pairwise(&mut self) {
        if self.a_valid {
            // The reading of the previous world becomes A(n−1); its buffer is reused.
            std::mem::swap(&mut self.a, &mut self.a_prev);
            self.has_previous = true;
        }
        let n = self.len();
        let world = ColumnReads {
            xs: self.x.as_slice(),
            ys: self.y.as_slice(),
            alive: &self.alive[..],
            r: self.radius,
            r_a: self.avoid_radius,
            a_prev: &[],
        };
        let a_prev = self.a_prev.as_slice();
        let a = self.a.as_mut_slice();
        let c = self.c.as_mut_slice();
        let f = self.f.as_mut_slice();
        let g = self.g.as_mut_slice();
        let d = self.d.as_mut_slice();
        let in_radius = self.in_radius.as_mut_slice();
        let distance_change = self.distance_change.as_mut_slice();
        let h = self.h.as_mut_slice();
        let alpha_plus_one = u64::from(self.alpha) + 1;
        for j in 0..n {
            let s = j * n..(j + 1) * n;
            let read = ColumnReads {
                a_prev: &a_prev[s.clone()],
                ..world
            };
            let write = ColumnWrites {
                a: &mut a[s.clone()],
                c: &mut c[s.clone()],
                f: &mut f[s.clone()],
                g: &mut g[s.clone()],
                d: &mut d[s.clone()],
                in_radius: &mut in_radius[s.clone()],
                distance_change: &mut distance_change[s.clone()],
                h: &mut h[s],
            };
            let out = if self.has_previous {
                column::<true>(j, read, write)
            } else {
                column::<false>(j, read, write)
            };
            // D and H are symmetric, so column j reduces like row j (the thesis's rows).
            self.connect[j] = u8::from(out.zeros < alpha_plus_one);
            self.observer[j] = u8::from(out.all_h);
        }
        self.a_valid = true;
    }

    /// Advances the world from tick `tick` to `tick + 1`: computes the matrices of
    /// `tick` (unless [`MatrixModel::matrices_at_current_tick`] already did), then
    /// `State(n+1)`, `Direction(n+1)` layer by layer, and the new positions.
    pub fn step(&mut self, tick: u64) {
        self.matrices_at_current_tick(tick);
        next_state(&self.state, &self.connect, &mut self.next_state);
        // Each layer's equation over the whole swarm; the layer order picks per robot.
        xor_direction(
            &self.state_connect,
            &self.direction,
            &mut self.next_coherence,
        );
        xor_direction(
            &self.observer_dummy,
            &self.direction,
            &mut self.next_avoidance,
        );
        input_direction_update(&self.input_direction, &self.direction, &mut self.next_input);
        let d = self.step_length;
        for i in 0..self.len() {
            if self.alive[i] == 0 {
                continue;
            }
            // Table 3 applies only where the observer reads 0 (Observer-Dummy `0 1`).
            let avoid = self.collision_avoidance && self.observer[i] == 0;
            let chosen = if avoid {
                &self.next_avoidance
            } else if self.input_active {
                &self.next_input
            } else {
                &self.next_coherence
            };
            let (b1, b2) = (chosen[(i, 0)], chosen[(i, 1)]);
            self.direction[(i, 0)] = b1;
            self.direction[(i, 1)] = b2;
            self.state[i] = self.next_state[i];
            let dir = GridDirection::from_bits(b1 == 1, b2 == 1);
            // Same order of operations as the medium: x += dx, then y += dy.
            let (dx, dy) = dir.displacement(d);
            self.x[i] += dx;
            self.y[i] += dy;
            let reported = if avoid {
                RobotState::Avoidance
            } else if self.state[i] == 1 {
                RobotState::Coherence
            } else {
                RobotState::Forward
            };
            let t = &mut self.world[i];
            t.x = self.x[i];
            t.y = self.y[i];
            t.heading = wrap_angle(dir.heading());
            t.state = reported as u8;
        }
        self.fresh = false;
    }

    /// The grid direction of robot `i` in `Direction` (`None` out of range).
    pub fn grid_direction(&self, i: usize) -> Option<GridDirection> {
        (i < self.len()).then(|| {
            GridDirection::from_bits(self.direction[(i, 0)] == 1, self.direction[(i, 1)] == 1)
        })
    }

    /// Whether the control input is active at the tick last computed.
    pub fn input_active(&self) -> bool {
        self.input_active
    }

    /// Whether `A(n−1)` exists for the tick last computed (false at the first one).
    pub fn has_previous(&self) -> bool {
        self.has_previous
    }

    /// `X(n)`: every robot's x coordinate.
    pub fn x(&self) -> &DVector<f64> {
        &self.x
    }

    /// `Y(n)`: every robot's y coordinate.
    pub fn y(&self) -> &DVector<f64> {
        &self.y
    }

    /// `A`: the proximity matrix, `a_ij` the distance between robots `i` and `j`.
    pub fn a(&self) -> &DMatrix<f64> {
        &self.a
    }

    /// `A(n−1)`: the proximity matrix of the previous tick (zeros before there is one).
    pub fn a_previous(&self) -> &DMatrix<f64> {
        &self.a_prev
    }

    /// `B`: every entry `r`.
    pub fn b(&self) -> &DMatrix<f64> {
        &self.b
    }

    /// `C = A − B`.
    pub fn c(&self) -> &DMatrix<f64> {
        &self.c
    }

    /// `D`: `d_ij = 0` when robots `i` and `j` are connected (`c_ij ≤ 0`), else 1.
    pub fn d(&self) -> &DMatrix<u8> {
        &self.d
    }

    /// `E`: every off-diagonal entry `r_a`, the diagonal 0.
    pub fn e(&self) -> &DMatrix<f64> {
        &self.e
    }

    /// `F = A − E`.
    pub fn f(&self) -> &DMatrix<f64> {
        &self.f
    }

    /// `G = A(n) − A(n−1)` (all zeros at the first tick).
    pub fn g(&self) -> &DMatrix<f64> {
        &self.g
    }

    /// `InRadius`: 1 where `f_ij < 0`, the pair inside the avoidance radius.
    pub fn in_radius(&self) -> &DMatrix<u8> {
        &self.in_radius
    }

    /// `DistanceChange`: 1 where `g_ij < 0`, the pair getting closer.
    pub fn distance_change(&self) -> &DMatrix<u8> {
        &self.distance_change
    }

    /// `H = InRadius NAND DistanceChange`: 0 where the pair heads for a collision.
    pub fn h(&self) -> &DMatrix<u8> {
        &self.h
    }

    /// `Connect` (`N × 1`): 0 when the robot is connected to at least α others.
    pub fn connect(&self) -> &DMatrix<u8> {
        &self.connect
    }

    /// `State` (`N × 1`): 0 Forward, 1 Coherence.
    pub fn state(&self) -> &DMatrix<u8> {
        &self.state
    }

    /// `Direction` (`N × 2`): N `00`, S `01`, E `10`, W `11`.
    pub fn direction(&self) -> &DMatrix<u8> {
        &self.direction
    }

    /// The State-Connect augmented matrix (`N × 2`), all-ones rows zeroed.
    pub fn state_connect(&self) -> &DMatrix<u8> {
        &self.state_connect
    }

    /// `Observer` (`N × 1`): 1 when every off-diagonal `h_ij` of the row is 1, 0 when
    /// the robot heads for a collision.
    pub fn observer(&self) -> &DMatrix<u8> {
        &self.observer
    }

    /// The Observer-Dummy augmented matrix (`N × 2`): `[Observer | 1]`.
    pub fn observer_dummy(&self) -> &DMatrix<u8> {
        &self.observer_dummy
    }

    /// Input-Direction (`N × 2`): the control heading's bits in every row (`00` without
    /// a control input).
    pub fn input_direction(&self) -> &DMatrix<u8> {
        &self.input_direction
    }
}

#[cfg(test)]
mod tests;
