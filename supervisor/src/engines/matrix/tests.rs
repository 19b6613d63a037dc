use super::*;
use radio_medium::{Medium, MediumParams};
use robot_agent::controller::alpha_grid::AlphaGrid;
use robot_agent::Controller;
use shared::controller_config::ControllerConfig;
use shared::geometry::GridDirection::{East as E, North as N, South as S, West as W};
use shared::rng::mix;
use shared::scenario::{Algorithm, ControlInput, Noise};
use shared::wire::{Action, Frame};

fn truth(x: f64, y: f64, dir: GridDirection) -> RobotTruth {
    RobotTruth {
        x,
        y,
        heading: dir.heading(),
        state: 0,
        alive: 1,
        _pad: [0; 6],
    }
}

fn scenario(robots: u32, alpha: u32) -> Scenario {
    let s = Scenario {
        robots,
        alpha,
        algorithm: Algorithm::Alpha,
        radius: 1.0,
        step_length: 0.1,
        avoid_radius: 0.2,
        collision_avoidance: true,
        control: None,
        ..Scenario::default()
    };
    s.validate().unwrap();
    s
}

fn col(m: &DMatrix<u8>) -> Vec<u8> {
    m.iter().copied().collect()
}

fn rows2(m: &DMatrix<u8>) -> Vec<(u8, u8)> {
    (0..m.nrows()).map(|i| (m[(i, 0)], m[(i, 1)])).collect()
}

fn dirs(m: &MatrixModel) -> Vec<GridDirection> {
    (0..m.len()).map(|i| m.grid_direction(i).unwrap()).collect()
}

fn dir_matrix(ds: &[GridDirection]) -> DMatrix<u8> {
    DMatrix::from_fn(ds.len(), 2, |i, k| {
        let (b1, b2) = ds[i].bits();
        u8::from(if k == 0 { b1 } else { b2 })
    })
}

/// R1 (0, 0), R2 (0.5, 0), R3 (0, 0.9) heading North; R4 (1.55, 0) heading East.
/// With r = 1: a12 = 0.5, a13 = 0.9, a14 = 1.55, a23 ≈ 1.03, a24 = 1.05, a34 ≈ 1.79,
/// so R1 is connected to R2 and R3, R2 and R3 only to R1, and R4 to nobody.
fn four_robots() -> Vec<RobotTruth> {
    vec![
        truth(0.0, 0.0, N),
        truth(0.5, 0.0, N),
        truth(0.0, 0.9, N),
        truth(1.55, 0.0, E),
    ]
}

#[test]
fn the_hand_worked_four_robot_swarm_has_the_expected_a_d_and_connect_for_alpha_1() {
    let mut m = MatrixModel::new(&scenario(4, 1), &four_robots());
    let m = m.matrices_at_current_tick(0);
    let a = m.a();
    assert_eq!(a[(0, 1)], 0.5);
    assert_eq!(a[(0, 2)], 0.9);
    assert_eq!(a[(0, 3)], 1.55);
    assert_eq!(a[(1, 3)], 1.55 - 0.5);
    assert!((a[(1, 2)] - 1.06f64.sqrt()).abs() < 1e-15);
    assert!((a[(2, 3)] - (1.55f64 * 1.55 + 0.81).sqrt()).abs() < 1e-15);
    for i in 0..4 {
        assert_eq!(a[(i, i)], 0.0);
        for j in 0..4 {
            assert_eq!(m.b()[(i, j)], 1.0);
            assert_eq!(m.c()[(i, j)], a[(i, j)] - 1.0, "C = A − B");
        }
    }
    #[rustfmt::skip]
    let d = DMatrix::from_row_slice(4, 4, &[
        0, 0, 0, 1,
        0, 0, 1, 1,
        0, 1, 0, 1,
        1, 1, 1, 0u8,
    ]);
    assert_eq!(m.d(), &d);
    assert_eq!(col(m.connect()), vec![0, 0, 0, 1]);
    assert_eq!(col(m.state()), vec![0, 0, 0, 0], "everyone starts Forward");
    assert_eq!(rows2(m.direction()), vec![(0, 0), (0, 0), (0, 0), (1, 0)]);
}

#[test]
fn with_alpha_2_only_the_robot_with_two_neighbours_is_connected() {
    let mut m = MatrixModel::new(&scenario(4, 2), &four_robots());
    assert_eq!(
        col(m.matrices_at_current_tick(0).connect()),
        vec![0, 1, 1, 1]
    );
}

#[test]
fn over_two_ticks_the_lost_robot_turns_back_then_turns_left_on_reconnecting() {
    let mut m = MatrixModel::new(&scenario(4, 1), &four_robots());
    // Tick 0: R4 is Fw + ~con → 180° turn (E → W) and Coherence.
    m.step(0);
    assert_eq!(col(m.connect()), vec![0, 0, 0, 1], "Connect(0)");
    assert_eq!(
        rows2(m.state_connect()),
        vec![(0, 0), (0, 0), (0, 0), (0, 1)]
    );
    assert_eq!(col(m.state()), vec![0, 0, 0, 1], "State(1)");
    assert_eq!(dirs(&m), vec![N, N, N, W], "Direction(1)");
    assert_eq!(m.truth()[3].state, RobotState::Coherence as u8);
    assert_eq!((m.x()[3], m.y()[3]), (1.55 - 0.1, 0.0));
    assert_eq!((m.x()[1], m.y()[1]), (0.5, 0.1));
    // Tick 1: R4 is 0.955 from R2, so Coh + con → left turn (W → S) and Forward.
    m.step(1);
    assert_eq!(col(m.connect()), vec![0, 0, 0, 0], "Connect(1)");
    assert_eq!(
        rows2(m.state_connect()),
        vec![(0, 0), (0, 0), (0, 0), (1, 0)]
    );
    assert_eq!(col(m.state()), vec![0, 0, 0, 0], "State(2)");
    assert_eq!(dirs(&m), vec![N, N, N, S], "Direction(2)");
    assert!(m
        .truth()
        .iter()
        .all(|t| t.state == RobotState::Forward as u8));
    assert_eq!(m.g(), &(m.a() - m.a_previous()), "G = A(1) − A(0)");
}

#[test]
fn a_robot_that_stays_lost_goes_from_coherence_back_to_forward_without_turning() {
    // Coh + ~con → Fw: the all-ones State-Connect row is zeroed.
    let mut m = MatrixModel::new(&scenario(2, 1), &[truth(0.0, 0.0, W), truth(1.5, 0.0, E)]);
    m.step(0);
    assert_eq!(col(m.state()), vec![1, 1]);
    assert_eq!(dirs(&m), vec![E, W]);
    m.step(1);
    assert_eq!(col(m.connect()), vec![1, 1], "1.3 apart, still lost");
    assert_eq!(rows2(m.state_connect()), vec![(0, 0), (0, 0)]);
    assert_eq!(col(m.state()), vec![0, 0]);
    assert_eq!(dirs(&m), vec![E, W], "no turn");
}

#[test]
fn two_robots_closing_inside_the_avoidance_radius_make_the_observer_fire_and_u_turn() {
    // 0.3 apart, heading for each other: outside r_a = 0.2 at tick 0, 0.1 at tick 1.
    let mut m = MatrixModel::new(&scenario(2, 1), &[truth(0.0, 0.0, E), truth(0.3, 0.0, W)]);
    m.step(0);
    assert_eq!(col(m.in_radius()), vec![0, 0, 0, 0]);
    assert_eq!(col(m.observer()), vec![1, 1]);
    let m1 = m.matrices_at_current_tick(1);
    assert!(m1.has_previous());
    assert!(m1.a()[(0, 1)] < 0.2);
    assert_eq!(m1.f()[(0, 1)], m1.a()[(0, 1)] - 0.2, "F = A − E");
    assert_eq!(m1.e()[(0, 0)], 0.0);
    assert_eq!(m1.e()[(0, 1)], 0.2);
    assert!(m1.g()[(0, 1)] < 0.0);
    #[rustfmt::skip]
    let ones_off_diagonal = DMatrix::from_row_slice(2, 2, &[0, 1, 1, 0u8]);
    assert_eq!(m1.in_radius(), &ones_off_diagonal);
    assert_eq!(m1.distance_change(), &ones_off_diagonal);
    assert_eq!(m1.h(), &DMatrix::from_row_slice(2, 2, &[1, 0, 0, 1u8]));
    assert_eq!(col(m1.observer()), vec![0, 0]);
    assert_eq!(rows2(m1.observer_dummy()), vec![(0, 1), (0, 1)]);
    m.step(1);
    assert_eq!(dirs(&m), vec![W, E], "Table 3: a U-turn each");
    assert!(m
        .truth()
        .iter()
        .all(|t| t.state == RobotState::Avoidance as u8));
    // Now moving apart inside r_a: G > 0, nothing fires.
    let m2 = m.matrices_at_current_tick(2);
    assert_eq!(col(m2.distance_change()), vec![0, 0, 0, 0]);
    assert_eq!(col(m2.observer()), vec![1, 1]);
}

#[test]
fn nothing_fires_at_the_first_tick_even_inside_the_avoidance_radius() {
    let mut m = MatrixModel::new(&scenario(2, 1), &[truth(0.0, 0.0, E), truth(0.15, 0.0, W)]);
    let m0 = m.matrices_at_current_tick(0);
    assert!(!m0.has_previous());
    assert_eq!(col(m0.in_radius()), vec![0, 1, 1, 0]);
    assert_eq!(col(m0.distance_change()), vec![0; 4]);
    assert_eq!(m0.g(), &DMatrix::zeros(2, 2));
    assert_eq!(col(m0.observer()), vec![1, 1]);
    m.step(0);
    assert_eq!(dirs(&m), vec![E, W]);
    // They pass within 0.05 of each other; now the observer fires.
    assert_eq!(col(m.matrices_at_current_tick(1).observer()), vec![0, 0]);
}

#[test]
fn with_collision_avoidance_off_the_observer_still_reads_but_the_coherence_rules_steer() {
    let s = Scenario {
        collision_avoidance: false,
        ..scenario(2, 1)
    };
    let mut m = MatrixModel::new(&s, &[truth(0.0, 0.0, E), truth(0.3, 0.0, W)]);
    m.step(0);
    m.step(1);
    assert_eq!(col(m.observer()), vec![0, 0]);
    assert_eq!(dirs(&m), vec![E, W], "connected Forward robots keep going");
    assert!(m
        .truth()
        .iter()
        .all(|t| t.state == RobotState::Forward as u8));
}

#[test]
fn the_control_input_steers_everyone_from_its_tick_but_avoidance_still_wins() {
    let s = Scenario {
        control: Some(ControlInput {
            heading_deg: 90.0,
            from_tick: 1,
        }),
        steps: 10,
        ..scenario(3, 1)
    };
    let mut m = MatrixModel::new(
        &s,
        &[truth(0.0, 0.0, E), truth(0.3, 0.0, W), truth(0.0, 0.8, S)],
    );
    assert_eq!(rows2(m.input_direction()), vec![(0, 0); 3]);
    m.step(0);
    assert!(!m.input_active());
    assert_eq!(dirs(&m), vec![E, W, S]);
    m.step(1);
    assert!(m.input_active());
    assert_eq!(col(m.observer()), vec![0, 0, 1]);
    assert_eq!(
        dirs(&m),
        vec![W, E, N],
        "R1, R2 avoid; R3 follows the input"
    );
}

#[test]
fn table_1_rows_follow_the_state_equation() {
    let state = DMatrix::from_column_slice(4, 1, &[0, 0, 1, 1u8]);
    let connect = DMatrix::from_column_slice(4, 1, &[0, 1, 1, 0u8]);
    let mut out = DMatrix::zeros(4, 1);
    next_state(&state, &connect, &mut out);
    assert_eq!(col(&out), vec![0, 1, 0, 0]);
}

#[test]
fn table_2_rows_follow_the_state_connect_equation() {
    // (State, Connect) and, per Direction(n) N, S, E, W, the Direction(n+1).
    let table = [
        ((0, 0), [N, S, E, W]),
        ((0, 1), [S, N, W, E]),
        ((1, 1), [N, S, E, W]),
        ((1, 0), [E, W, N, S]),
    ];
    let mut state = DMatrix::zeros(16, 1);
    let mut connect = DMatrix::zeros(16, 1);
    let mut from = Vec::new();
    let mut want = Vec::new();
    for (k, ((s, c), to)) in table.iter().enumerate() {
        for (l, d) in [N, S, E, W].into_iter().enumerate() {
            state[4 * k + l] = *s;
            connect[4 * k + l] = *c;
            from.push(d);
            want.push(to[l]);
        }
    }
    let mut sc = DMatrix::zeros(16, 2);
    state_connect(&state, &connect, &mut sc);
    assert_eq!(rows2(&sc)[8..12], [(0, 0); 4], "all-ones rows zeroed");
    let mut out = DMatrix::zeros(16, 2);
    xor_direction(&sc, &dir_matrix(&from), &mut out);
    assert_eq!(out, dir_matrix(&want));
}

#[test]
fn table_3_rows_follow_the_observer_dummy_equation() {
    let od = DMatrix::from_row_slice(4, 2, &[0, 1, 0, 1, 0, 1, 0, 1u8]);
    let mut out = DMatrix::zeros(4, 2);
    xor_direction(&od, &dir_matrix(&[N, S, E, W]), &mut out);
    assert_eq!(out, dir_matrix(&[S, N, W, E]));
}

#[test]
fn table_4_rows_follow_the_input_direction_equation() {
    for input in GridDirection::ALL {
        let inputs = dir_matrix(&[input; 4]);
        let mut out = DMatrix::zeros(4, 2);
        input_direction_update(&inputs, &dir_matrix(&[N, S, E, W]), &mut out);
        assert_eq!(out, dir_matrix(&[input; 4]), "input {input:?}");
    }
}

#[test]
fn every_pairwise_matrix_is_symmetric_and_c_f_g_are_the_thesis_differences() {
    let (s, init) = random_case(25, 3, 2);
    let mut m = MatrixModel::new(&s, &init);
    for tick in 0..40 {
        m.step(tick);
    }
    let m = m.matrices_at_current_tick(40);
    assert_eq!(m.a(), &m.a().transpose());
    assert_eq!(m.d(), &m.d().transpose());
    assert_eq!(m.h(), &m.h().transpose());
    assert_eq!(m.in_radius(), &m.in_radius().transpose());
    assert_eq!(m.distance_change(), &m.distance_change().transpose());
    assert_eq!(m.c(), &(m.a() - m.b()));
    assert_eq!(m.f(), &(m.a() - m.e()));
    assert_eq!(m.g(), &(m.a() - m.a_previous()));
    for i in 0..m.len() {
        let zeros = m.d().row(i).iter().filter(|&&v| v == 0).count();
        assert_eq!(m.connect()[i], u8::from(zeros < 3), "row {i}");
        let all_ones = m.h().row(i).iter().all(|&v| v == 1);
        assert_eq!(m.observer()[i], u8::from(all_ones), "row {i}");
    }
}

#[test]
fn the_buffers_are_reused_from_tick_to_tick() {
    let (s, init) = random_case(10, 5, 1);
    let mut m = MatrixModel::new(&s, &init);
    let ptrs = [m.a().as_ptr(), m.a_previous().as_ptr()];
    let d = m.d().as_ptr();
    for tick in 0..5 {
        m.step(tick);
        assert!(ptrs.contains(&m.a().as_ptr()) && ptrs.contains(&m.a_previous().as_ptr()));
        assert_ne!(m.a().as_ptr(), m.a_previous().as_ptr());
        assert_eq!(m.d().as_ptr(), d);
    }
}

#[test]
fn a_single_robot_and_alpha_of_robots_minus_one_step_without_panicking() {
    let mut one = MatrixModel::new(&scenario(1, 1), &[truth(0.0, 0.0, N)]);
    one.step(0);
    one.step(1);
    assert_eq!(col(one.connect()), vec![1], "no one to connect to");
    let (s, init) = random_case(6, 9, 5);
    let mut m = MatrixModel::new(&s, &init);
    for tick in 0..20 {
        m.step(tick);
    }
    let mut empty = MatrixModel::new(&scenario(1, 1), &[]);
    empty.step(0);
    assert!(empty.truth().is_empty());
}

#[test]
fn the_memory_estimate_is_sixty_bytes_per_pair_and_overflow_is_reported() {
    assert_eq!(MatrixModel::memory_bytes(2000), Some(240_128_000));
    assert_eq!(MatrixModel::memory_bytes(usize::MAX), None);
    let (s, init) = random_case(5, 1, 1);
    assert!(MatrixModel::try_new(&s, &init).is_ok());
}

/// The radius of the random cases: no 0.1-lattice distance (√k / 10) comes near it.
const RADIUS: f64 = 1.05;

/// A connected layout on the 0.1 lattice: each robot within 0.8 of an earlier one,
/// no two on the same point, random grid headings.
fn random_case(robots: u32, seed: u64, alpha: u32) -> (Scenario, Vec<RobotTruth>) {
    random_case_with_radius(robots, seed, alpha, RADIUS)
}

fn random_case_with_radius(
    robots: u32,
    seed: u64,
    alpha: u32,
    radius: f64,
) -> (Scenario, Vec<RobotTruth>) {
    let mut k = 0u64;
    let mut next = move || {
        k += 1;
        mix(seed.wrapping_mul(0x1000_0001) ^ k)
    };
    let mut cells: Vec<(i64, i64)> = vec![(0, 0)];
    while cells.len() < robots as usize {
        let base = cells[(next() % cells.len() as u64) as usize];
        let (dx, dy) = ((next() % 17) as i64 - 8, (next() % 17) as i64 - 8);
        let cell = (base.0 + dx, base.1 + dy);
        if dx * dx + dy * dy <= 64 && !cells.contains(&cell) {
            cells.push(cell);
        }
    }
    let init = cells
        .iter()
        .map(|&(cx, cy)| {
            let dir = GridDirection::ALL[(next() % 4) as usize];
            truth(cx as f64 * 0.1, cy as f64 * 0.1, dir)
        })
        .collect();
    let s = Scenario {
        seed,
        steps: 300,
        radius,
        ..scenario(robots, alpha)
    };
    (s, init)
}

/// The microscopic model: one `AlphaGrid` per robot over the noiseless grid medium.
fn micro_run(s: &Scenario, init: &[RobotTruth], ticks: u64) -> Vec<Vec<RobotTruth>> {
    let params = MediumParams {
        robots: s.robots,
        radius: s.radius,
        step_length: s.step_length,
        noise: Noise::None,
        seed: s.seed,
        grid: true,
        loss: Default::default(),
        radio_faults: vec![],
        delay: None,
        radio_chaos: vec![],
    };
    let mut medium = Medium::new(params, init.to_vec());
    let mut ctrls: Vec<AlphaGrid> = (0..s.robots)
        .map(|id| AlphaGrid::new(&ControllerConfig::for_robot(s, id)))
        .collect();
    let mut frame = Frame::empty(0, 0);
    let mut out = vec![medium.world().robots.clone()];
    for tick in 0..ticks {
        let actions: Vec<Option<Action>> = (0..s.robots)
            .map(|id| {
                medium.is_alive(id).then(|| {
                    let stats = medium.sense_into(tick, id, &mut frame);
                    assert_eq!(stats.truncated, 0);
                    ctrls[id as usize].step(&frame)
                })
            })
            .collect();
        medium.step(&actions);
        out.push(medium.world().robots.clone());
    }
    out
}

/// Runs both models; asserts equal truth every tick; returns how many robot-ticks
/// reported Forward, Coherence and Avoidance.
fn assert_macro_equals_micro(s: &Scenario, init: &[RobotTruth], ticks: u64) -> [usize; 3] {
    let micro = micro_run(s, init, ticks);
    let mut m = MatrixModel::new(s, init);
    let mut states = [0usize; 3];
    for (tick, want) in micro.iter().enumerate() {
        let got = m.truth();
        for (id, (g, w)) in got.iter().zip(want).enumerate() {
            assert_eq!(
                (g.x.to_bits(), g.y.to_bits(), g.heading.to_bits(), g.state),
                (w.x.to_bits(), w.y.to_bits(), w.heading.to_bits(), w.state),
                "tick {tick}, robot {id}: macro {g:?} micro {w:?}"
            );
            states[usize::from(g.state.min(2))] += 1;
        }
        assert_eq!(&got, want);
        m.step(tick as u64);
    }
    states
}

/// Sums the state counts of several runs and checks the rules were exercised.
fn exercised(runs: impl IntoIterator<Item = [usize; 3]>, avoidance: bool) {
    let total = runs.into_iter().fold([0; 3], |acc, r| {
        [acc[0] + r[0], acc[1] + r[1], acc[2] + r[2]]
    });
    assert!(total[1] > 0, "no Coherence in {total:?}");
    assert_eq!(total[2] > 0, avoidance, "Avoidance in {total:?}");
}

#[test]
fn macro_equals_micro_bit_for_bit_with_collision_avoidance_on() {
    let runs = [(1, 1), (2, 1), (3, 1), (11, 2)].map(|(seed, alpha)| {
        let (s, init) = random_case(20, seed, alpha);
        assert_macro_equals_micro(&s, &init, 300)
    });
    exercised(runs, true);
}

#[test]
fn macro_equals_micro_bit_for_bit_with_collision_avoidance_off() {
    let runs = [4, 5, 6, 13].map(|seed| {
        let (mut s, init) = random_case(20, seed, 1);
        s.collision_avoidance = false;
        assert_macro_equals_micro(&s, &init, 300)
    });
    exercised(runs, false);
}

#[test]
fn macro_equals_micro_bit_for_bit_with_a_control_input_from_tick_100() {
    let runs = [(7, 90.0), (8, 180.0), (9, 270.0), (10, 0.0)].map(|(seed, heading_deg)| {
        let (mut s, init) = random_case(20, seed, 1);
        s.control = Some(ControlInput {
            heading_deg,
            from_tick: 100,
        });
        s.validate().unwrap();
        assert_macro_equals_micro(&s, &init, 300)
    });
    exercised(runs, true);
}

#[test]
fn macro_equals_micro_with_a_dead_robot_that_neither_moves_nor_counts() {
    let (s, mut init) = random_case(20, 12, 1);
    init[3].alive = 0;
    init[3].state = RobotState::Coherence as u8;
    assert_macro_equals_micro(&s, &init, 300);
}

/// With `r = 1` the 0.1 lattice puts pairs at exactly `r` (3-4-5 triangles), where
/// drift makes `dx² + dy²` one ulp above 1 while its square root rounds to 1: the
/// matrix model (and `within_radius`) counts the pair as connected. The medium's old
/// R*-tree pre-selection (`dx² + dy² ≤ r²`) dropped it (seed 1, tick 28, robots 19
/// and 9); its uniform grid searches wider and leaves the decision to
/// `within_radius`, so both agree.
#[test]
fn macro_equals_micro_on_a_lattice_where_distances_hit_the_radius_exactly() {
    let runs = [1, 2, 3].map(|seed| {
        let (s, init) = random_case_with_radius(20, seed, 1, 1.0);
        assert_macro_equals_micro(&s, &init, 300)
    });
    exercised(runs, true);
}
