use super::*;
use crate::controller::test_world::World;
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use std::f64::consts::{PI, TAU};

const HALF_SECTOR: f64 = BOM_SECTOR_WIDTH / 2.0;

/// Robot 0 at the origin with `heading`, neighbours 1.. at (range, relative angle).
fn layout(heading: f64, polar: &[(f64, f64)], radius: f64) -> World {
    let mut robots = vec![(0.0, 0.0, heading)];
    for (k, &(rho, rel)) in polar.iter().enumerate() {
        let a = heading + rel;
        robots.push((rho * a.cos(), rho * a.sin(), 0.7 * k as f64));
    }
    World::new(radius, &robots)
}

/// True body-frame position of each neighbour of robot 0.
fn truth(polar: &[(f64, f64)]) -> Vec<(u32, f64, f64)> {
    polar
        .iter()
        .enumerate()
        .map(|(k, &(rho, rel))| (k as u32 + 1, rho * rel.cos(), rho * rel.sin()))
        .collect()
}

fn map_of(world: &World, tick: u64) -> LocalMap {
    map_with(world, tick, &LcsParams::default())
}

fn map_with(world: &World, tick: u64, params: &LcsParams) -> LocalMap {
    let heard = world.neighbour_lists(tick);
    let f = world.frame(0, tick, &heard);
    local_map(0, f.neighbours(), f.broadcasts(), params)
}

/// (position error, |bearing error|, true distance) of every sensed neighbour; with
/// noise a neighbour measured beyond the radius is not sensed and is left out.
fn errors(map: &LocalMap, truth: &[(u32, f64, f64)]) -> Vec<(f64, f64, f64)> {
    truth
        .iter()
        .filter_map(|&(id, x, y)| {
            let p = map.one_hop.iter().find(|p| p.id == id)?;
            let e = (p.x - x).hypot(p.y - y);
            Some((e, wrap_signed(p.angle() - y.atan2(x)).abs(), x.hypot(y)))
        })
        .collect()
}

/// 3-10 neighbours of robot 0 within range 1, in distinct 30° slots jittered by ±3°
/// (so at least 24° apart, more than a BOM sector), at ranges 0.25-1.
fn separated_layout() -> impl Strategy<Value = (f64, Vec<(f64, f64)>)> {
    (3usize..=10)
        .prop_flat_map(|k| {
            (
                0.0..TAU,
                prop::sample::subsequence((0..12).collect::<Vec<u32>>(), k),
                prop::collection::vec((0.25f64..1.0, -3f64..3.0), k),
            )
        })
        .prop_map(|(heading, slots, jit)| {
            let polar = slots
                .iter()
                .zip(jit)
                .map(|(&s, (rho, j))| (rho, (f64::from(s) * 30.0 + j).to_radians()))
                .collect();
            (heading, polar)
        })
}

// The bound: with exact ranges and distances the LCS is congruent to the truth, so
// the only error is the fitted rotation, a circular mean of per-robot quantisation
// errors each within ±11.25°, hence itself within ±11.25°. A point at distance d
// turned by at most 11.25° moves at most 2·d·sin(11.25°/2) (the chord). A robot left
// on its BOM position has the same angular bound and an exact range.
fn chord_bound(d: f64) -> f64 {
    2.0 * d * (HALF_SECTOR / 2.0).sin() + 1e-6
}

proptest! {
    #[test]
    fn exact_readings_localise_every_neighbour_within_the_bom_error(
        (heading, polar) in separated_layout()
    ) {
        // Radius 2: every neighbour hears every other, so all distances are known. The
        // bound holds for the fitted LCS itself, not only after clamping to sectors.
        for clamp_to_sector in [false, true] {
            let params = LcsParams { clamp_to_sector, ..LcsParams::default() };
            let map = map_with(&layout(heading, &polar, 2.0), 0, &params);
            prop_assert!(map.lcs.is_some());
            prop_assert_eq!(map.one_hop.len(), polar.len());
            prop_assert!(map.one_hop.iter().all(|p| p.fix == Fix::Lcs), "{:?}", map.one_hop);
            for (e, ang, d) in errors(&map, &truth(&polar)) {
                prop_assert!(ang <= HALF_SECTOR + 1e-6, "angle error {}°", ang.to_degrees());
                prop_assert!(e <= chord_bound(d), "error {e} at distance {d}");
            }
        }
    }

    #[test]
    fn with_only_the_distances_in_range_every_neighbour_is_still_within_the_bom_error(
        (heading, polar) in separated_layout()
    ) {
        // Radius 1: neighbours farther than 1 apart do not hear each other; those not
        // localisable keep their BOM position, which obeys the same bound.
        let map = map_of(&layout(heading, &polar, 1.0), 0);
        prop_assert_eq!(map.one_hop.len(), polar.len());
        for (e, _, d) in errors(&map, &truth(&polar)) {
            prop_assert!(e <= chord_bound(d), "error {e} at distance {d}");
        }
    }

    #[test]
    fn five_neighbours_in_one_quadrant_beat_one_elsewhere(
        heading in 0.0..TAU,
        q in 0usize..4,
        other in 1usize..4,
        cluster in prop::collection::vec((0.3f64..1.0, 15f64..75.0), 5),
        lone in (0.3f64..1.0, 15f64..75.0),
    ) {
        // 15° margins from the quadrant edges exceed the 11.25° BOM error, so every
        // estimate stays in its true quadrant.
        let base = |quad: usize| quad as f64 * 90.0;
        let mut polar: Vec<(f64, f64)> = cluster
            .iter()
            .map(|&(rho, a)| (rho, (base(q) + a).to_radians()))
            .collect();
        polar.push((lone.0, (base((q + other) % 4) + lone.1).to_radians()));
        for radius in [1.0, 2.0] {
            let map = map_of(&layout(heading, &polar, radius), 0);
            let dens = densest_quadrant(&map).expect("robots known");
            prop_assert_eq!(dens.quadrant, q);
            prop_assert_eq!(dens.counts[q], 5);
            let want = circular_mean(polar[..5].iter().map(|p| p.1)).unwrap();
            prop_assert!(
                wrap_signed(dens.mean_angle - want).abs() <= HALF_SECTOR + 1e-6,
                "mean {}° want {}°", dens.mean_angle.to_degrees(), want.to_degrees()
            );
        }
    }
}

#[test]
fn the_thesis_side_test_puts_robots_below_the_x_axis_when_the_angles_disagree() {
    // m at origin, r on +x at 1, s at 90°, n at −60° (below the axis).
    let pos: [(u32, f64, f64); 3] = [
        (1u32, 1.0, 0.0),
        (2, 0.0, 0.8),
        (3, 0.5 * 0.6, -0.6 * 0.866_025_403_784_438_6),
    ];
    let mut d = Distances::default();
    for i in 0..3 {
        for j in i + 1..3 {
            let (a, b) = (pos[i], pos[j]);
            d.insert(a.0, b.0, (a.1 - b.1).hypot(a.2 - b.2));
        }
    }
    let readings: Vec<Neighbour> = pos
        .iter()
        .map(|&(id, x, y)| Neighbour {
            id,
            range: x.hypot(y),
            ..Neighbour::EMPTY
        })
        .collect();
    let lcs = build_lcs(&readings, &d, &LcsParams::default()).expect("a usable pair");
    assert_eq!((lcs.r, lcs.s), (1, 2));
    for &(id, x, y) in &pos {
        let got = lcs.positions.iter().find(|p| p.0 == id).unwrap();
        assert!(
            (got.1 - x).abs() < 1e-9 && (got.2 - y).abs() < 1e-9,
            "{id}: {got:?}"
        );
    }
}

#[test]
fn collinear_neighbours_give_no_lcs_and_fall_back_to_bom_positions() {
    // Two neighbours ahead and behind: sin θ_rs = 0.
    let world = layout(0.3, &[(0.5, 0.0), (0.5, PI)], 2.0);
    let map = map_of(&world, 0);
    assert!(map.lcs.is_none());
    assert!(map.one_hop.iter().all(|p| p.fix == Fix::Bom));
}

#[test]
fn a_lone_neighbour_is_placed_at_its_bom_bearing() {
    let world = layout(1.0, &[(0.6, 2.0)], 1.0);
    let map = map_of(&world, 0);
    let p = map.one_hop[0];
    assert_eq!(p.fix, Fix::Bom);
    assert!(wrap_signed(p.angle() - 2.0).abs() <= HALF_SECTOR + 1e-9);
    assert!((p.x.hypot(p.y) - 0.6).abs() < 1e-12);
}

#[test]
fn two_hop_robots_are_trilaterated_or_counted_with_their_hearer() {
    // 0 at origin heading East; 1 at (0.6, 0.3), 2 at (0.6, −0.3) both sense 3 at
    // (1.3, 0): 3 is out of 0's range 1 and is a 2-hop robot heard twice. 4 at
    // (−1.5, 0) is heard only by 5 at (−0.7, 0).
    let world = World::new(
        1.0,
        &[
            (0.0, 0.0, 0.0),
            (0.6, 0.3, 0.0),
            (0.6, -0.3, 0.0),
            (1.3, 0.0, 0.0),
            (-1.5, 0.0, 0.0),
            (-0.7, 0.0, 0.0),
        ],
    );
    let map = map_of(&world, 0);
    let ids: Vec<u32> = map.two_hop.iter().map(|p| p.id).collect();
    assert_eq!(ids, vec![3, 4]);
    let three = map.two_hop[0];
    assert_eq!(three.fix, Fix::Trilaterated);
    assert!(
        (three.x - 1.3).abs() < 0.25 && three.y.abs() < 0.25,
        "{three:?}"
    );
    let four = map.two_hop[1];
    assert_eq!(four.fix, Fix::Hearer);
    assert_eq!(quadrant_of(four.angle()), quadrant_of(PI));
}

#[test]
fn a_quadrant_tie_goes_to_the_smaller_turn() {
    let at = |id, deg: f64| {
        let a = deg.to_radians();
        Placed {
            id,
            x: a.cos(),
            y: a.sin(),
            fix: Fix::Bom,
        }
    };
    let map = LocalMap {
        one_hop: vec![at(1, 100.0), at(2, 120.0), at(3, 300.0), at(4, 340.0)],
        two_hop: vec![],
        lcs: None,
        fit: None,
    };
    let d = densest_quadrant(&map).unwrap();
    assert_eq!(d.counts, [0, 2, 0, 2]);
    assert_eq!(d.quadrant, 3);
    assert!((d.mean_angle.to_degrees() + 40.0).abs() < 1e-9);
    let empty = LocalMap {
        one_hop: vec![],
        ..map
    };
    assert_eq!(densest_quadrant(&empty), None);
}

/// Figures of one noisy batch: position error (p50, p90, max), bearing error in
/// degrees (p50, p90, max), the share of clear-cut quadrants picked right, and the
/// same for BOM positions alone (position p50, p90; bearing p50, p90).
struct NoiseFigures {
    pos: [f64; 3],
    bearing: [f64; 3],
    quadrant_right: f64,
    bom_pos: [f64; 2],
    bom_bearing: [f64; 2],
    positions: usize,
}

fn pct(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * p).round() as usize]
}

/// 2000 random separated layouts (r = 1) and 2000 clear-cut density layouts, all
/// ranges and broadcast ranges with the thesis's `noise` (0.25 = 25 %), fixed seed.
fn noisy_batch(params: &LcsParams, noise: f64) -> NoiseFigures {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(20_250_601);
    let (mut errs, mut angs, mut bom_errs, mut bom_angs) = (vec![], vec![], vec![], vec![]);
    let (mut quad_ok, trials) = (0u32, 2000u64);
    for trial in 0..trials {
        let k = rng.random_range(3..=10);
        let heading = rng.random::<f64>() * TAU;
        let mut slots: Vec<u32> = (0..12).collect();
        let polar: Vec<(f64, f64)> = (0..k)
            .map(|_| {
                let s = slots.swap_remove(rng.random_range(0..slots.len()));
                let a = (f64::from(s) * 30.0 + rng.random_range(-3.0..3.0)).to_radians();
                (rng.random_range(0.25..1.0), a)
            })
            .collect();
        let world = layout(heading, &polar, 1.0).with_noise(noise, trial);
        let heard = world.neighbour_lists(trial);
        let f = world.frame(0, trial, &heard);
        let map = local_map(0, f.neighbours(), f.broadcasts(), params);
        for (e, a, _) in errors(&map, &truth(&polar)) {
            errs.push(e);
            angs.push(a.to_degrees());
        }
        let bom = local_map(0, f.neighbours(), &[] as &[Broadcast], params);
        for (e, a, _) in errors(&bom, &truth(&polar)) {
            bom_errs.push(e);
            bom_angs.push(a.to_degrees());
        }
        // Clear-cut density: 5 in one quadrant, 1 elsewhere, 15° margins.
        let q = rng.random_range(0..4usize);
        let mut polar: Vec<(f64, f64)> = (0..5)
            .map(|_| {
                let a = q as f64 * 90.0 + rng.random_range(15.0..75.0);
                (rng.random_range(0.3..1.0), a.to_radians())
            })
            .collect();
        let other = (q + rng.random_range(1..4)) % 4;
        let a = other as f64 * 90.0 + rng.random_range(15.0..75.0);
        polar.push((rng.random_range(0.3..1.0), a.to_radians()));
        let world = layout(heading, &polar, 1.0).with_noise(noise, trial + 1_000_000);
        let heard = world.neighbour_lists(trial);
        let f = world.frame(0, trial, &heard);
        let map = local_map(0, f.neighbours(), f.broadcasts(), params);
        if densest_quadrant(&map).map(|d| d.quadrant) == Some(q) {
            quad_ok += 1;
        }
    }
    NoiseFigures {
        positions: errs.len(),
        pos: [
            pct(&mut errs, 0.5),
            pct(&mut errs, 0.9),
            pct(&mut errs, 1.0),
        ],
        bearing: [
            pct(&mut angs, 0.5),
            pct(&mut angs, 0.9),
            pct(&mut angs, 1.0),
        ],
        quadrant_right: f64::from(quad_ok) / trials as f64,
        bom_pos: [pct(&mut bom_errs, 0.5), pct(&mut bom_errs, 0.9)],
        bom_bearing: [pct(&mut bom_angs, 0.5), pct(&mut bom_angs, 0.9)],
    }
}

/// Run with `cargo test -p robot-agent --lib range_noise -- --nocapture` for figures.
#[test]
fn with_25_percent_range_noise_the_localisation_error_stays_bounded() {
    let raw_params = LcsParams {
        clamp_to_sector: false,
        ..LcsParams::default()
    };
    let clamped = noisy_batch(&LcsParams::default(), 0.25);
    let raw = noisy_batch(&raw_params, 0.25);
    let exact = noisy_batch(&raw_params, 0.0);
    for (name, f) in [
        ("25% noise, clamped to BOM sector (default)", &clamped),
        ("25% noise, raw LCS", &raw),
        ("exact ranges, raw LCS", &exact),
    ] {
        println!(
            "LCS, r = 1, {} positions, {name}: position error p50 {:.3} p90 {:.3} max \
             {:.3}; bearing error p50 {:.1}° p90 {:.1}° max {:.1}°; clear-cut quadrant \
             right {:.1}%; BOM alone: position p50 {:.3} p90 {:.3}, bearing p50 {:.1}° \
             p90 {:.1}°",
            f.positions,
            f.pos[0],
            f.pos[1],
            f.pos[2],
            f.bearing[0],
            f.bearing[1],
            f.bearing[2],
            100.0 * f.quadrant_right,
            f.bom_pos[0],
            f.bom_pos[1],
            f.bom_bearing[0],
            f.bom_bearing[1],
        );
    }
    // Clamped: the range error is at most 25 % of d ≤ 1 and the bearing error at most
    // one sector (22.5°), so a position error of at most 0.25 + 2·sin(11.25°) ≈ 0.64.
    assert!(clamped.pos[2] <= 0.25 + 2.0 * HALF_SECTOR.sin() + 1e-9);
    assert!(clamped.bearing[2] <= 2.0 * HALF_SECTOR.to_degrees() + 1e-6);
    assert!(
        clamped.pos[0] < 0.2,
        "median position error {}",
        clamped.pos[0]
    );
    assert!(
        clamped.quadrant_right > 0.9,
        "quadrant {}",
        clamped.quadrant_right
    );
    // Unclamped the LCS may fold a robot to the wrong side; generous bounds only.
    assert!(raw.pos[0] < 0.4 && raw.bearing[0] < 30.0);
    assert!(raw.quadrant_right > 0.8);
}
