//! The thesis's improved algorithm (chapter 5): continuous headings, neighbour-density
//! turns and bridge avoidance.
//!
//! Transitions (§5.2): `Fw + con` keeps the heading; `Fw + ~con` turns towards the mean
//! bearing of the densest quadrant ([`super::lcs`]) into Coherence; `Coh + ~con` keeps
//! the heading into Forward; `Coh + con` turns ±90° into Forward; a robot asked to Follow
//! adopts the asker's heading into Forward. Layers (§5.5, Fig 11): collision avoidance (a
//! U-turn) > bridge avoidance > control input > coherence rules.
//!
//! Choices the thesis leaves open:
//! - Follow (§5.3): m flags a neighbour n in its annulus (`bridge_inner_radius < range ≤ r`)
//!   only when m has another connection besides n, i.e. m is acting as a bridge for n. With
//!   symmetric ranges every annulus pair would otherwise flag each other, and the robot
//!   whose only link is m could never follow m.
//! - Deadlock: when n flags m and m flags n, the higher id wins: the lower follows, the
//!   higher ignores the lower's Follow. Asked by several, n follows the highest id.
//! - Transition 5 fires while n still senses m (any measured range): the new heading is
//!   the compass plus the centre of m's orientation sector, so it is m's heading ±11.25°.
//! - Density: the LCS uses every sensed neighbour, also those measured beyond `r`. With
//!   none sensed (α = 1 means a disconnected robot senses none), the robot uses the frame
//!   of the previous tick, the one proximity reading it may remember (§3.1), turning
//!   towards that tick's compass plus its density bearing; with none then either, U-turn.
//! - The ±90° of transition 4 is a fair coin; the Fw/Coh state follows Table 1 on ticks
//!   collision avoidance or the control input steer, and bridge avoidance leaves Forward.

use super::alpha_grid::next_state;
use super::avoidance::CollisionObserver;
use super::connections;
use super::control_input::active_heading;
use super::lcs::{density_turn, fill_broadcast, LcsParams};
use crate::Controller;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use shared::controller_config::ControllerConfig;
use shared::geometry::{bom_sector_centre, within_radius, wrap_angle};
use shared::wire::{Action, Frame, Neighbour, RobotState};
use std::f64::consts::{FRAC_PI_2, PI};

/// Ids this robot asks to Follow: neighbours in its bridge-avoidance annulus
/// `(inner, radius]`, provided it has another connection within `radius` besides each.
pub fn follow_targets(frame: &Frame, radius: f64, inner: f64) -> Vec<u32> {
    let ns = frame.neighbours();
    ns.iter()
        .filter(|n| n.range > inner && within_radius(n.range, radius))
        .filter(|n| {
            ns.iter()
                .any(|o| o.id != n.id && within_radius(o.range, radius))
        })
        .map(|n| n.id)
        .collect()
}

/// The robot this one should follow: among the senders of heard broadcasts that flag it
/// and that it still senses, the highest id, except that a lower-id sender it flags
/// itself (`flagging`) is ignored (deadlock: the higher id wins).
pub fn leader<'a>(frame: &'a Frame, flagging: &[u32]) -> Option<&'a Neighbour> {
    let me = frame.robot;
    frame
        .broadcasts()
        .iter()
        .filter(|b| b.sender != me)
        .filter(|b| b.entries().iter().any(|e| e.id == me && e.follow == 1))
        .filter(|b| !(b.sender < me && flagging.contains(&b.sender)))
        .filter_map(|b| frame.neighbours().iter().find(|n| n.id == b.sender))
        .max_by_key(|n| n.id)
}

/// The improved algorithm for one robot.
#[derive(Debug)]
pub struct Improved {
    cfg: ControllerConfig,
    params: LcsParams,
    coherence: bool,
    observer: CollisionObserver,
    rng: ChaCha8Rng,
    previous: Option<Box<Frame>>,
}

impl Improved {
    /// A robot that starts in the Forward state, with the default LCS tuning.
    pub fn new(cfg: &ControllerConfig) -> Self {
        Self::with_params(cfg, LcsParams::default())
    }

    /// The same with a chosen LCS tuning.
    pub fn with_params(cfg: &ControllerConfig, params: LcsParams) -> Self {
        Self {
            cfg: cfg.clone(),
            params,
            coherence: false,
            observer: CollisionObserver::new(),
            rng: ChaCha8Rng::seed_from_u64(cfg.seed),
            previous: None,
        }
    }

    /// The absolute heading towards neighbour density, from this frame or the last.
    fn density_heading(&self, frame: &Frame) -> Option<f64> {
        let source = if frame.neighbours().is_empty() {
            self.previous.as_deref()?
        } else {
            frame
        };
        density_turn(source, &self.params).map(|d| source.compass + d.mean_angle)
    }

    /// Transitions 1-4.
    fn coherence_rules(&mut self, frame: &Frame, connected: bool) -> f64 {
        let heading = match (self.coherence, connected) {
            (false, true) | (true, false) => frame.compass,
            (false, false) => self.density_heading(frame).unwrap_or(frame.compass + PI),
            (true, true) => {
                let turn = if self.rng.random_bool(0.5) {
                    FRAC_PI_2
                } else {
                    -FRAC_PI_2
                };
                frame.compass + turn
            }
        };
        self.coherence = next_state(self.coherence, !connected);
        heading
    }
}

impl Controller for Improved {
    fn step(&mut self, frame: &Frame) -> Action {
        let cfg = &self.cfg;
        let connected = connections(frame, cfg.radius) >= cfg.alpha as usize;
        let threatened = self.observer.threatened(frame, cfg.avoid_radius);
        let flagging = if cfg.bridge_avoidance {
            follow_targets(frame, cfg.radius, cfg.bridge_inner_radius)
        } else {
            Vec::new()
        };
        let lead = if cfg.bridge_avoidance {
            leader(frame, &flagging).copied()
        } else {
            None
        };
        let (heading, state) = if cfg.collision_avoidance && threatened {
            self.coherence = next_state(self.coherence, !connected);
            (frame.compass + PI, RobotState::Avoidance)
        } else if let Some(m) = lead {
            self.coherence = false;
            let h = frame.compass + bom_sector_centre(m.orientation_sector);
            (h, RobotState::BridgeAvoidance)
        } else {
            let h = match active_heading(cfg.control, frame.tick) {
                Some(h) => {
                    self.coherence = next_state(self.coherence, !connected);
                    h
                }
                None => self.coherence_rules(frame, connected),
            };
            let s = if self.coherence {
                RobotState::Coherence
            } else {
                RobotState::Forward
            };
            (h, s)
        };
        match &mut self.previous {
            Some(p) => p.copy_valid_from(frame),
            None => {
                let mut p = Frame::boxed_zeroed();
                p.copy_valid_from(frame);
                self.previous = Some(p);
            }
        }
        let mut action = Action::new(frame.robot, frame.tick, wrap_angle(heading), state);
        fill_broadcast(&mut action, frame, |n| flagging.contains(&n.id));
        action
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controller::test_world::{broadcasts, config, World};
    use shared::geometry::{wrap_signed, BOM_SECTOR_WIDTH};
    use shared::scenario::Algorithm;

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
    fn two_ticks(
        world: &World,
        tweak: impl Fn(&mut ControllerConfig),
    ) -> (Vec<Action>, Vec<Action>) {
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
        World::new(
            1.0,
            &[
                (0.0, 0.0, deg(30.0)),
                (0.9, 0.0, deg(200.0)),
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
        assert!(
            near(a1[1].heading, deg(30.0), HALF_SECTOR),
            "B heads {}°",
            a1[1].heading.to_degrees()
        );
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
        let (a0, a1) = two_ticks(&world, |_| {});
        assert_eq!((flagged(&a0[1]), flagged(&a0[2])), (vec![2], vec![1]));
        assert_eq!(a1[1].robot_state(), RobotState::BridgeAvoidance);
        assert!(near(a1[1].heading, 2.0, HALF_SECTOR));
        assert_eq!(a1[2].robot_state(), RobotState::Forward);
        assert!(near(a1[2].heading, 2.0, 0.0));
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
        let (_, a1) = two_ticks(&world, |_| {});
        assert_eq!(a1[0].robot_state(), RobotState::BridgeAvoidance);
        assert!(near(a1[0].heading, 2.0, HALF_SECTOR));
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
        assert!(near(without[0].heading, deg(30.0), HALF_SECTOR));
    }

    #[test]
    fn losing_connection_turns_towards_the_densest_quadrant() {
        // α = 5 with four neighbours: three behind-left (Q2), one front-right (Q4).
        let h = 0.3;
        let polar = [(0.5, 120.0), (0.7, 135.0), (0.9, 150.0), (0.6, -60.0)];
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
    fn with_no_neighbours_now_or_before_it_makes_a_u_turn_then_goes_forward() {
        let world = World::new(1.0, &[(0.0, 0.0, 0.5)]);
        let mut r = Improved::new(&config(0, Algorithm::Improved));
        let a = r.step(&world.frame(0, 0, &[]));
        assert_eq!(a.robot_state(), RobotState::Coherence);
        assert!(near(a.heading, 0.5 + PI, 0.0));
        let b = r.step(&world.frame(0, 1, &[]));
        assert_eq!(b.robot_state(), RobotState::Forward);
        assert!(near(b.heading, 0.5, 0.0));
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
}
