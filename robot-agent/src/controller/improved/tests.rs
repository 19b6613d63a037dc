use super::*;
use crate::controller::test_world::{broadcasts, config, World};
use shared::geometry::{wrap_signed, BOM_SECTOR_WIDTH};
use shared::scenario::{Algorithm, FollowHeading, FollowPriority, FollowTiming};

const HALF_SECTOR: f64 = BOM_SECTOR_WIDTH / 2.0;

fn fleet(n: usize, tweak: impl Fn(&mut ControllerConfig)) -> Vec<Box<dyn Controller>> {
    (0..n as u32)
        .map(|id| {
            let mut cfg = config(id, Algorithm::Improved);
            tweak(&mut cfg);
            Box::new(Improved::new(&cfg)) as Box<dyn Controller>
        })
        .collect()
}

/// Two ticks of a static world: tick 1 hears what tick 0 broadcast.
fn two_ticks(world: &World, tweak: impl Fn(&mut ControllerConfig)) -> (Vec<Action>, Vec<Action>) {
    let mut c = fleet(world.robots.len(), tweak);
    let a0 = world.step(&mut c, 0, &[]);
    let a1 = world.step(&mut c, 1, &broadcasts(&a0));
    (a0, a1)
}

fn deg(d: f64) -> f64 {
    d.to_radians()
}

fn near(a: f64, b: f64, tol: f64) -> bool {
    wrap_signed(a - b).abs() <= tol + 1e-9
}

fn flagged(a: &Action) -> Vec<u32> {
    a.broadcast
        .entries()
        .iter()
        .filter(|e| e.follow == 1)
        .map(|e| e.id)
        .collect()
}

/// A (id 0) at the origin heading 30° with C (id 2) close behind; B (id 1) at 0.9, in
/// A's annulus, heading 200°, with A as its only link: A is a cut vertex.
fn cut_vertex() -> World {
    cut_vertex_with_b_at(0.9)
}

/// [`cut_vertex`] with B at `x` from A.
fn cut_vertex_with_b_at(x: f64) -> World {
    World::new(
        1.0,
        &[
            (0.0, 0.0, deg(30.0)),
            (x, 0.0, deg(200.0)),
            (-0.3, 0.0, deg(100.0)),
        ],
    )
}

#[test]
fn a_robot_whose_only_link_is_a_bridge_robot_adopts_its_heading() {
    let (a0, a1) = two_ticks(&cut_vertex(), |_| {});
    assert_eq!(flagged(&a0[0]), vec![1], "A asks B, not C, to follow");
    assert!(flagged(&a0[1]).is_empty(), "B bridges nobody");
    assert_eq!(a1[1].robot_state(), RobotState::BridgeAvoidance);
    assert_eq!(a1[1].heading, a0[0].broadcast.heading, "B copies A exactly");
    assert!(near(a1[1].heading, deg(30.0), 0.0));
    assert_eq!((a1[1].broadcast.root, a1[1].broadcast.hops), (0, 1));
    assert_eq!(a1[0].robot_state(), RobotState::Forward);
    assert!(near(a1[0].heading, deg(30.0), 0.0));
}

#[test]
fn in_a_mutual_follow_the_higher_id_wins() {
    // 0 - 1 ~~ 2 - 3: robots 1 and 2 are both bridges and in each other's annulus.
    let world = World::new(
        1.0,
        &[
            (-0.3, 0.0, 0.0),
            (0.0, 0.0, 1.0),
            (0.9, 0.0, 2.0),
            (1.2, 0.0, 3.0),
        ],
    );
    let (a0, _) = two_ticks(&world, |_| {});
    assert_eq!((flagged(&a0[1]), flagged(&a0[2])), (vec![2], vec![1]));
    for priority in [FollowPriority::Chain, FollowPriority::Pair] {
        let (_, a1) = two_ticks(&world, |c| c.follow_priority = priority);
        assert_eq!(a1[1].robot_state(), RobotState::BridgeAvoidance);
        assert_eq!(a1[1].heading, 2.0);
        assert_eq!(a1[2].robot_state(), RobotState::Forward);
        assert_eq!(a1[2].heading, 2.0);
    }
}

#[test]
fn asked_by_several_robots_it_follows_the_highest_id() {
    // 3 - 1 ~~ 0 ~~ 2 - 4: robot 0 sits in the annulus of the bridges 1 and 2.
    let world = World::new(
        1.0,
        &[
            (0.0, 0.0, 0.0),
            (-0.9, 0.0, 1.0),
            (0.9, 0.0, 2.0),
            (-1.2, 0.0, 3.0),
            (1.2, 0.0, 4.0),
        ],
    );
    for priority in [FollowPriority::Chain, FollowPriority::Pair] {
        let (_, a1) = two_ticks(&world, |c| c.follow_priority = priority);
        assert_eq!(a1[0].robot_state(), RobotState::BridgeAvoidance);
        assert_eq!(a1[0].heading, 2.0);
    }
}

#[test]
fn with_bridge_avoidance_off_no_one_asks_or_follows() {
    let (a0, a1) = two_ticks(&cut_vertex(), |c| c.bridge_avoidance = false);
    assert!(a0.iter().all(|a| flagged(a).is_empty()));
    assert_eq!(a1[1].robot_state(), RobotState::Forward);
    assert!(near(a1[1].heading, deg(200.0), 0.0));
    // A robot with the layer off ignores a Follow from one with it on.
    let world = cut_vertex();
    let mut on = fleet(3, |_| {});
    let heard = broadcasts(&world.step(&mut on, 0, &[]));
    let mut off = Improved::new(&{
        let mut c = config(1, Algorithm::Improved);
        c.bridge_avoidance = false;
        c
    });
    let b = off.step(&world.frame(1, 1, &heard));
    assert_eq!(b.robot_state(), RobotState::Forward);
}

#[test]
fn collision_avoidance_beats_bridge_avoidance() {
    // B (id 0) heading 250° links to A (id 2) through A's annulus, and D (id 3) closes
    // in on B inside r_a; B and A both bridge, B has the lower id, so B would follow A.
    let at = |d_y: f64| {
        World::new(
            1.0,
            &[
                (0.9, 0.0, deg(250.0)),
                (-0.3, 0.0, deg(100.0)),
                (0.0, 0.0, deg(30.0)),
                (0.9, d_y, deg(90.0)),
            ],
        )
    };
    let run = |avoid: bool| {
        let mut c = fleet(4, |c| c.collision_avoidance = avoid);
        let a0 = at(0.15).step(&mut c, 0, &[]);
        at(0.1).step(&mut c, 1, &broadcasts(&a0))
    };
    let with = run(true);
    assert_eq!(with[0].robot_state(), RobotState::Avoidance);
    assert!(near(with[0].heading, deg(70.0), 0.0));
    let without = run(false);
    assert_eq!(without[0].robot_state(), RobotState::BridgeAvoidance);
    assert!(near(without[0].heading, deg(30.0), 0.0));
}

#[test]
fn losing_connection_turns_towards_the_densest_quadrant() {
    // α = 5 with four neighbours: three behind-left (Q2), one front-right (Q4), none
    // in the bridge annulus (which would steer first).
    let h = 0.3;
    let polar = [(0.5, 120.0), (0.7, 135.0), (0.75, 150.0), (0.6, -60.0)];
    let mut robots = vec![(0.0, 0.0, h)];
    robots.extend(polar.iter().map(|&(r, a): &(f64, f64)| {
        let a = h + deg(a);
        (r * a.cos(), r * a.sin(), 0.0)
    }));
    let world = World::new(1.0, &robots);
    let mut cfg = config(0, Algorithm::Improved);
    cfg.alpha = 5;
    let mut r = Improved::new(&cfg);
    let a = r.step(&world.frame(0, 0, &world.neighbour_lists(0)));
    assert_eq!(a.robot_state(), RobotState::Coherence);
    assert!(
        near(a.heading, h + deg(135.0), HALF_SECTOR),
        "{}°",
        a.heading.to_degrees()
    );
}

#[test]
fn a_robot_that_just_lost_its_last_neighbour_turns_to_where_it_was() {
    let h = 1.0;
    let place = |d: f64| {
        let a = h + deg(200.0);
        World::new(1.0, &[(0.0, 0.0, h), (d * a.cos(), d * a.sin(), 0.0)])
    };
    let mut r = Improved::new(&config(0, Algorithm::Improved));
    let a0 = r.step(&place(0.95).frame(0, 0, &[]));
    assert_eq!(a0.robot_state(), RobotState::Forward);
    let a1 = r.step(&place(1.2).frame(0, 1, &[]));
    assert_eq!(a1.robot_state(), RobotState::Coherence);
    assert!(
        near(a1.heading, h + deg(200.0), HALF_SECTOR),
        "{}°",
        a1.heading.to_degrees()
    );
}

#[test]
fn with_no_neighbours_now_or_before_it_keeps_its_heading_or_makes_a_u_turn() {
    let world = World::new(1.0, &[(0.0, 0.0, 0.5)]);
    let mut keep = Improved::new(&config(0, Algorithm::Improved));
    let a = keep.step(&world.frame(0, 0, &[]));
    assert_eq!(a.robot_state(), RobotState::Coherence);
    assert!(near(a.heading, 0.5, 0.0));
    let mut uturn = Improved::new(&{
        let mut c = config(0, Algorithm::Improved);
        c.lone_turn = LoneTurn::Uturn;
        c
    });
    let a = uturn.step(&world.frame(0, 0, &[]));
    assert_eq!(a.robot_state(), RobotState::Coherence);
    assert!(near(a.heading, 0.5 + PI, 0.0));
    let b = uturn.step(&world.frame(0, 1, &[]));
    assert_eq!(b.robot_state(), RobotState::Forward);
    assert!(near(b.heading, 0.5, 0.0));
}

#[test]
fn exact_copies_the_leaders_heading_where_bom_leaves_a_follower_inside_its_sector() {
    // B heads 8° off A's heading: inside A's orientation sector 0, so BOM reads 0.
    let world = World::new(
        1.0,
        &[
            (0.0, 0.0, deg(30.0)),
            (0.9, 0.0, deg(38.0)),
            (-0.3, 0.0, deg(100.0)),
        ],
    );
    let (_, exact) = two_ticks(&world, |_| {});
    assert_eq!(exact[1].robot_state(), RobotState::BridgeAvoidance);
    assert!(near(exact[1].heading, deg(30.0), 0.0));
    let (_, bom) = two_ticks(&world, |c| c.follow_heading = FollowHeading::Bom);
    assert_eq!(bom[1].robot_state(), RobotState::BridgeAvoidance);
    assert!(near(bom[1].heading, deg(38.0), 0.0), "BOM never corrects");
}

#[test]
fn sensed_timing_follows_on_the_tick_the_follower_enters_the_annulus() {
    // Tick 0: B (id 1) 0.7 from A, inside the annulus's inner edge: A asks no one.
    // Tick 1: B is 0.9 from A, in the annulus.
    let at = cut_vertex_with_b_at;
    let run = |timing: FollowTiming| {
        let mut c = fleet(3, |c| c.follow_timing = timing);
        let a0 = at(0.7).step(&mut c, 0, &[]);
        assert!(flagged(&a0[0]).is_empty());
        at(0.9).step(&mut c, 1, &broadcasts(&a0))
    };
    let sensed = run(FollowTiming::Sensed);
    assert_eq!(sensed[1].robot_state(), RobotState::BridgeAvoidance);
    assert!(near(sensed[1].heading, deg(30.0), 0.0));
    let signal = run(FollowTiming::Signal);
    assert_eq!(
        signal[1].robot_state(),
        RobotState::Forward,
        "the flag is a tick late"
    );
}

/// Runs a static world for `ticks` ticks and returns every tick's actions.
fn ticks(world: &World, ticks: u64, tweak: impl Fn(&mut ControllerConfig)) -> Vec<Vec<Action>> {
    let mut c = fleet(world.robots.len(), tweak);
    let mut heard = Vec::new();
    (0..ticks)
        .map(|t| {
            let a = world.step(&mut c, t, &heard);
            heard = broadcasts(&a);
            a
        })
        .collect()
}

#[test]
fn on_a_four_robot_ring_chain_priority_gives_everyone_the_highest_ids_heading() {
    // A square of side 0.9 (diagonals 1.27, out of range), ids 0, 2, 1, 3 around it:
    // every link is in both robots' annuli and every robot is a bridge (mutual).
    // With pair priority robot 2 has two lower-id neighbours and keeps its heading
    // while they follow robot 3: 2 leaves them. With chain priority they carry root 3,
    // which outranks 2, so 2 follows them too.
    let world = World::new(
        1.0,
        &[
            (0.0, 0.0, 0.0),
            (0.9, 0.9, 1.0),
            (0.9, 0.0, 2.0),
            (0.0, 0.9, 3.0),
        ],
    );
    let chain = ticks(&world, 4, |_| {});
    let last = chain.last().unwrap();
    for a in last {
        assert!(
            near(a.heading, 3.0, 0.0),
            "robot {} heads {}",
            a.robot,
            a.heading
        );
        assert_eq!(a.broadcast.root, 3);
    }
    assert_eq!(last[2].robot_state(), RobotState::BridgeAvoidance);
    assert_eq!(last[2].broadcast.hops, 2);
    let pair = ticks(&world, 4, |c| c.follow_priority = FollowPriority::Pair);
    let last = pair.last().unwrap();
    assert!(near(last[0].heading, 3.0, 0.0) && near(last[1].heading, 3.0, 0.0));
    assert_eq!(last[2].robot_state(), RobotState::Forward);
    assert!(
        near(last[2].heading, 2.0, 0.0),
        "pair: robot 2 keeps its own heading"
    );
}

#[test]
fn along_a_four_robot_chain_root_and_hops_travel_one_hop_per_tick() {
    // 3 ~~ 0 ~~ 2 ~~ 1 on a line, 0.9 apart. The interior robots 0 and 2 are bridges;
    // 2 outranks 0; the ends obey their only link.
    let world = World::new(
        1.0,
        &[
            (0.9, 0.0, 0.0),
            (2.7, 0.0, 1.0),
            (1.8, 0.0, 2.0),
            (0.0, 0.0, 3.0),
        ],
    );
    let t = ticks(&world, 4, |_| {});
    let chain = |k: usize| -> Vec<(u32, u32)> {
        t[k].iter()
            .map(|a| (a.broadcast.root, a.broadcast.hops))
            .collect()
    };
    assert_eq!(chain(0), vec![(0, 0), (1, 0), (2, 0), (3, 0)]);
    // Tick 1: 0 follows 2, 1 follows 2, 3 follows 0 (whose root was still 0).
    assert_eq!(chain(1), vec![(2, 1), (2, 1), (2, 0), (0, 1)]);
    // Tick 2: 3 learns the root through 0.
    assert_eq!(chain(2), vec![(2, 1), (2, 1), (2, 0), (2, 2)]);
    for a in &t[3] {
        assert!(
            near(a.heading, 2.0, 0.0),
            "robot {} heads {}",
            a.robot,
            a.heading
        );
    }
}

#[test]
fn a_chain_never_loops_back_to_the_follower() {
    // B (id 0) hears A (id 1) ask it, but A's chain has B as its root: following A
    // would make a loop, so B keeps its heading; the same for a chain as long as the
    // fleet (a stale loop counting up).
    let world = cut_vertex();
    let mut b = Improved::new(&config(1, Algorithm::Improved));
    let mut heard = broadcasts(&world.step(&mut fleet(3, |_| {}), 0, &[]));
    (heard[0].root, heard[0].hops) = (1, 2);
    let a = b.step(&world.frame(1, 1, &heard));
    assert_eq!(a.robot_state(), RobotState::Forward);
    (heard[0].root, heard[0].hops) = (2, 15);
    let a = b.step(&world.frame(1, 2, &heard));
    assert_eq!(
        a.robot_state(),
        RobotState::Forward,
        "16 robots: 15 hops is too long"
    );
    (heard[0].root, heard[0].hops) = (2, 14);
    let a = b.step(&world.frame(1, 3, &heard));
    assert_eq!(a.robot_state(), RobotState::BridgeAvoidance);
    assert_eq!((a.broadcast.root, a.broadcast.hops), (2, 15));
}

#[test]
fn asked_by_several_with_chains_it_follows_the_highest_root_not_the_highest_id() {
    // Robot 0 between bridges 1 and 2 (as above), but 1's broadcast says it follows
    // a chain rooted at 4: chain priority prefers 1, pair priority 2.
    let world = World::new(
        1.0,
        &[
            (0.0, 0.0, 0.0),
            (-0.9, 0.0, 1.0),
            (0.9, 0.0, 2.0),
            (-1.2, 0.0, 3.0),
            (1.2, 0.0, 4.0),
        ],
    );
    let mut heard = broadcasts(&world.step(&mut fleet(5, |_| {}), 0, &[]));
    (heard[1].root, heard[1].hops) = (4, 3);
    let step = |priority| {
        let mut cfg = config(0, Algorithm::Improved);
        cfg.follow_priority = priority;
        Improved::new(&cfg).step(&world.frame(0, 1, &heard))
    };
    let chain = step(FollowPriority::Chain);
    assert_eq!(chain.heading, 1.0);
    assert_eq!((chain.broadcast.root, chain.broadcast.hops), (4, 4));
    assert_eq!(step(FollowPriority::Pair).heading, 2.0);
}

#[test]
fn regaining_connection_in_coherence_turns_a_quarter_into_forward() {
    let alone = World::new(1.0, &[(0.0, 0.0, 0.5)]);
    let paired = World::new(1.0, &[(0.0, 0.0, 0.5), (0.3, 0.0, 0.0)]);
    let mut r = Improved::new(&config(0, Algorithm::Improved));
    r.step(&alone.frame(0, 0, &[]));
    let a = r.step(&paired.frame(0, 1, &[]));
    assert_eq!(a.robot_state(), RobotState::Forward);
    assert!(near(a.heading, 0.5 + FRAC_PI_2, 0.0) || near(a.heading, 0.5 - FRAC_PI_2, 0.0));
}

#[test]
fn inward_regains_its_connection_turning_towards_the_neighbour_it_senses_and_keep_not_at_all() {
    // The neighbour is 0.5 rad to the right of heading 0.5 (then 0.5 to the left of
    // heading -0.5): the quarter turn goes its way, whatever the seed.
    for (heading, side) in [(0.5, -FRAC_PI_2), (-0.5, FRAC_PI_2)] {
        for seed in 0..8 {
            let alone = World::new(1.0, &[(0.0, 0.0, heading)]);
            let paired = World::new(1.0, &[(0.0, 0.0, heading), (0.3, 0.0, 0.0)]);
            let mut cfg = config(0, Algorithm::Improved);
            (cfg.seed, cfg.rules.regain_turn) = (seed, RegainTurn::Inward);
            let mut r = Improved::new(&cfg);
            r.step(&alone.frame(0, 0, &[]));
            let a = r.step(&paired.frame(0, 1, &[]));
            assert_eq!(a.robot_state(), RobotState::Forward);
            assert!(
                near(a.heading, heading + side, 0.0),
                "seed {seed}: {}",
                a.heading
            );
            cfg.rules.regain_turn = RegainTurn::Keep;
            let mut r = Improved::new(&cfg);
            r.step(&alone.frame(0, 0, &[]));
            let a = r.step(&paired.frame(0, 1, &[]));
            assert_eq!(a.robot_state(), RobotState::Forward);
            assert!(near(a.heading, heading, 0.0), "keep: {}", a.heading);
        }
    }
}

#[test]
fn the_same_seed_and_frames_give_the_same_actions() {
    let world = cut_vertex().with_noise(0.25, 9);
    let run = || {
        let mut c = fleet(3, |_| {});
        let mut heard = Vec::new();
        let mut out = Vec::new();
        for t in 0..10 {
            let a = world.step(&mut c, t, &heard);
            heard = broadcasts(&a);
            out.extend(a);
        }
        out
    };
    assert_eq!(run(), run());
}

#[test]
fn annulus_hysteresis_keeps_a_follower_following_across_a_tick_just_inside_the_edge() {
    // Tick 0: B (id 1) 0.9 from A, in the annulus; tick 1: it reads 0.78, just inside
    // the inner radius 0.8 (as a noisy tick would), a step length from leaving.
    let at = cut_vertex_with_b_at;
    let run = |annulus: Annulus| {
        let mut c = fleet(3, |c| c.rules.annulus = annulus);
        let a0 = at(0.9).step(&mut c, 0, &[]);
        assert_eq!(flagged(&a0[0]), vec![1]);
        at(0.78).step(&mut c, 1, &broadcasts(&a0))
    };
    let kept = run(Annulus::Hysteresis);
    assert_eq!(kept[1].robot_state(), RobotState::BridgeAvoidance);
    assert!(near(kept[1].heading, deg(30.0), 0.0));
    assert_eq!(flagged(&kept[0]), vec![1], "A still asks B");
    let fixed = run(Annulus::Fixed);
    assert_ne!(fixed[1].robot_state(), RobotState::BridgeAvoidance);
    assert!(flagged(&fixed[0]).is_empty());
}

#[test]
fn a_lost_broadcast_is_bridged_by_the_last_one_heard() {
    let world = cut_vertex();
    let run = |gap: BroadcastGap| {
        let mut c = fleet(3, |c| c.rules.broadcast_gap = gap);
        let a0 = world.step(&mut c, 0, &[]);
        let a1 = world.step(&mut c, 1, &broadcasts(&a0));
        assert_eq!(a1[1].robot_state(), RobotState::BridgeAvoidance);
        // Tick 2: A's broadcast is lost; B still senses A.
        let heard: Vec<_> = broadcasts(&a1)
            .into_iter()
            .filter(|b| b.sender != 0)
            .collect();
        world.step(&mut c, 2, &heard)
    };
    let held = run(BroadcastGap::Hold);
    assert_eq!(held[1].robot_state(), RobotState::BridgeAvoidance);
    assert!(near(held[1].heading, deg(30.0), 0.0), "A's last heading");
    let dropped = run(BroadcastGap::Drop);
    assert_ne!(dropped[1].robot_state(), RobotState::BridgeAvoidance);
}

#[test]
fn with_settle_a_robot_stands_for_as_many_ticks_as_the_fleet_has_robots_then_steps() {
    let world = cut_vertex();
    let mut c = fleet(3, |cfg| (cfg.robots, cfg.rules.start) = (3, Start::Settle));
    let mut heard = Vec::new();
    for t in 0..5 {
        let a = world.step(&mut c, t, &heard);
        let standing: Vec<u8> = a.iter().map(|a| a.stand).collect();
        let want = u8::from(t < 3);
        assert_eq!(standing, vec![want; 3], "tick {t}");
        if t == 1 {
            assert_eq!(
                a[1].robot_state(),
                RobotState::BridgeAvoidance,
                "it still follows"
            );
        }
        heard = broadcasts(&a);
    }
    let a = fleet(3, |_| {})[0].step(&world.frame(0, 0, &[]));
    assert_eq!(a.stand, 0, "the thesis's robots step from the first tick");
}
