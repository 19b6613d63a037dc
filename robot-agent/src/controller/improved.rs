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
//! - Follow (§5.3): who asks whom, when, which heading and whose priority are in
//!   [`super::follow`], each a scenario option (`follow_heading`, `follow_timing`,
//!   `follow_priority`).
//! - Density: the LCS uses every sensed neighbour, also those measured beyond `r`. With
//!   none sensed (α = 1 means a disconnected robot senses none), the robot uses the frame
//!   of the previous tick, the one proximity reading it may remember (§3.1: robots "can
//!   store proximity sensor data of one previous state"), turning towards that tick's
//!   compass plus its density bearing; with none then either, `lone_turn` decides:
//!   `keep` (default) makes no turn, so a robot that has just turned towards where its
//!   last neighbour was keeps going there; `uturn` is the thesis's blind 180° turn, which
//!   at α = 1 turns such a robot back every second tick ("Fw + ~con" then "Coh + ~con").
//! - The ±90° of transition 4 is a fair coin; the Fw/Coh state follows Table 1 on ticks
//!   collision avoidance or the control input steer, and bridge avoidance leaves Forward.

use super::alpha_grid::next_state;
use super::avoidance::{Avoider, Threat};
use super::connections;
use super::control_input::active_heading;
use super::follow::{
    adopted_heading, askers, chain_after, follow_targets_into, in_annulus, leader, Priority,
};
use super::lcs::{density_turn, fill_broadcast, LcsParams};
use super::tracker::{TrackParams, Tracker};
use crate::{Controller, Recall, Senses, StepError};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use shared::controller_config::ControllerConfig;
use shared::geometry::{within_radius, wrap_angle, wrap_signed};
use shared::rules::{
    Annulus, AvoidBroadcast, BroadcastGap, RangeEstimate, RangeSharing, RegainTurn, Rules, Vanished,
};
use shared::scenario::LoneTurn;
use shared::wire::{Action, Broadcast, Frame, Neighbour, RobotState, MAX_NEIGHBOURS};
use std::f64::consts::{FRAC_PI_2, PI};

/// The improved algorithm for one robot.
#[derive(Debug)]
pub struct Improved {
    cfg: ControllerConfig,
    params: LcsParams,
    coherence: bool,
    avoider: Avoider,
    /// The heading broadcast while avoiding (`avoid_broadcast = kept`).
    kept: f64,
    rng: ChaCha8Rng,
    previous: Option<Box<Frame>>,
    /// Whom this robot asks to Follow this tick; kept to reuse its buffer.
    flagging: Vec<u32>,
    /// The robust rules' state: tracks of the neighbours (none with the thesis's rules).
    tracker: Option<Tracker>,
    /// Neighbours in the annulus this tick (robust rules); kept to reuse its buffer.
    in_annulus: Vec<u32>,
    /// Whether the rules keep tracks (then `in_annulus` says who is in the annulus).
    tracked: bool,
    /// The (root, hops) of the Follow chain this robot broadcast last.
    chain: (u32, u32),
}

impl Improved {
    /// A robot that starts in the Forward state, with the default LCS tuning.
    pub fn new(cfg: &ControllerConfig) -> Self {
        Self::with_params(cfg, LcsParams::default())
    }

    /// The same with a chosen LCS tuning.
    pub fn with_params(cfg: &ControllerConfig, params: LcsParams) -> Self {
        let tracked = cfg.rules.range_estimate == RangeEstimate::Tracked
            || cfg.rules.vanished == Vanished::Hold
            || cfg.rules.annulus == Annulus::Hysteresis;
        Self {
            cfg: cfg.clone(),
            params,
            coherence: false,
            avoider: Avoider::new(
                cfg.rules.avoid_closing,
                cfg.rules.avoid_contact,
                cfg.rules.avoid_until,
            )
            .with_again(cfg.rules.avoid_again),
            kept: 0.0,
            rng: ChaCha8Rng::seed_from_u64(cfg.seed),
            previous: None,
            flagging: Vec::new(),
            tracker: tracked.then(Tracker::new),
            in_annulus: Vec::with_capacity(if tracked { MAX_NEIGHBOURS } else { 0 }),
            tracked,
            chain: (cfg.id, 0),
        }
    }

    /// The absolute heading towards neighbour density, from this frame or the last.
    fn density_heading<S: Senses + ?Sized>(
        &self,
        frame: &S,
        recall: &mut dyn Recall,
    ) -> Option<f64> {
        if frame.neighbours().is_empty() {
            let source = recall.previous()?;
            density_turn(source, &self.params).map(|d| source.compass + d.mean_angle)
        } else {
            density_turn(frame, &self.params).map(|d| frame.compass() + d.mean_angle)
        }
    }

    /// Transitions 1-4.
    fn coherence_rules<S: Senses + ?Sized>(
        &mut self,
        frame: &S,
        connected: bool,
        recall: &mut dyn Recall,
    ) -> f64 {
        let compass = frame.compass();
        let heading = match (self.coherence, connected) {
            (false, true) | (true, false) => compass,
            (false, false) => {
                self.density_heading(frame, recall)
                    .unwrap_or(match self.cfg.lone_turn {
                        LoneTurn::Uturn => compass + PI,
                        LoneTurn::Keep => compass,
                    })
            }
            (true, true) => self.regain_heading(frame, compass),
        };
        self.coherence = next_state(self.coherence, !connected);
        heading
    }

    /// The heading of a robot regaining its connection in Coherence ("Coh + con").
    fn regain_heading<S: Senses + ?Sized>(&mut self, frame: &S, compass: f64) -> f64 {
        let inward = match self.cfg.rules.regain_turn {
            RegainTurn::Keep => return compass,
            RegainTurn::Random => None,
            // Positive when the density is to the left of the heading.
            RegainTurn::Inward => density_turn(frame, &self.params)
                .map(|d| wrap_signed(d.mean_angle))
                .filter(|a| a.abs() > 1e-9),
        };
        let left = match inward {
            Some(a) => a > 0.0,
            None => self.rng.random_bool(0.5),
        };
        compass + if left { FRAC_PI_2 } else { -FRAC_PI_2 }
    }
}

/// The previous frame kept by the controller itself.
struct Kept(Option<Box<Frame>>);

impl Recall for Kept {
    fn previous(&mut self) -> Option<&Frame> {
        self.0.as_deref()
    }
}

/// A previous frame already fetched.
struct Fetched<'a>(Option<&'a Frame>);

impl Recall for Fetched<'_> {
    fn previous(&mut self) -> Option<&Frame> {
        self.0
    }
}

/// What a robot with the robust rules acts on: its frame with each neighbour at its
/// tracked range (and, held, the vanished ones), and the broadcasts of its frame plus, for
/// a neighbour whose broadcast is missing, the one of the previous frame.
struct Acting<'a, S: ?Sized> {
    frame: &'a S,
    neighbours: &'a [Neighbour],
    broadcasts: [Option<&'a Broadcast>; MAX_NEIGHBOURS],
    heard: usize,
}

impl<'a, S: Senses + ?Sized> Acting<'a, S> {
    fn new(frame: &'a S, neighbours: &'a [Neighbour], previous: Option<&'a Frame>) -> Self {
        let mut broadcasts = [None; MAX_NEIGHBOURS];
        let mut heard = 0;
        for k in 0..frame.heard().min(MAX_NEIGHBOURS) {
            broadcasts[heard] = Some(frame.broadcast(k));
            heard += 1;
        }
        if let Some(prev) = previous {
            for n in neighbours {
                if heard == MAX_NEIGHBOURS {
                    break;
                }
                let has = broadcasts[..heard]
                    .iter()
                    .any(|b| b.is_some_and(|b| b.sender == n.id));
                if has {
                    continue;
                }
                if let Some(b) = prev.broadcasts().iter().find(|b| b.sender == n.id) {
                    broadcasts[heard] = Some(b);
                    heard += 1;
                }
            }
        }
        Self {
            frame,
            neighbours,
            broadcasts,
            heard,
        }
    }
}

static NO_BROADCAST: Broadcast = Broadcast::empty(0);

impl<S: Senses + ?Sized> Senses for Acting<'_, S> {
    fn robot(&self) -> u32 {
        self.frame.robot()
    }
    fn tick(&self) -> u64 {
        self.frame.tick()
    }
    fn compass(&self) -> f64 {
        self.frame.compass()
    }
    fn neighbours(&self) -> &[Neighbour] {
        self.neighbours
    }
    fn heard(&self) -> usize {
        self.heard
    }
    fn broadcast(&self, k: usize) -> &Broadcast {
        self.broadcasts[k].unwrap_or(&NO_BROADCAST)
    }
}

impl Controller for Improved {
    fn step(&mut self, frame: &Frame) -> Action {
        let mut kept = Kept(self.previous.take());
        let action = self.decide(frame, &mut kept);
        let mut p = kept.0.unwrap_or_else(Frame::boxed_zeroed);
        p.copy_valid_from(frame);
        self.previous = Some(p);
        action
    }

    fn try_step_recalling(
        &mut self,
        frame: &Frame,
        recall: &mut dyn Recall,
    ) -> Result<Action, StepError> {
        Ok(self.decide(frame, recall))
    }

    fn try_step_senses(
        &mut self,
        senses: &dyn Senses,
        recall: &mut dyn Recall,
        _frame: &mut Frame,
    ) -> Result<Action, StepError> {
        Ok(self.decide(senses, recall))
    }
}

impl Improved {
    /// One step, the previous frame (needed only when this one senses no one, or with
    /// held broadcasts) from `recall`.
    fn decide<S: Senses + ?Sized>(&mut self, frame: &S, recall: &mut dyn Recall) -> Action {
        let Some(mut tracker) = self.tracker.take() else {
            let gap = self.cfg.rules.broadcast_gap == BroadcastGap::Hold;
            if !gap {
                return self.decide_on(frame, recall);
            }
            let previous = if missing_broadcast(frame, frame.neighbours()) {
                recall.previous()
            } else {
                None
            };
            let acting = Acting::new(frame, frame.neighbours(), previous);
            return self.decide_on(&acting, &mut Fetched(previous));
        };
        let rules = self.cfg.rules;
        let (r, inner, d) = (
            self.cfg.radius,
            self.cfg.bridge_inner_radius,
            self.cfg.step_length,
        );
        tracker.update(
            frame,
            &TrackParams {
                radius: r,
                step: d,
                sharing: rules.range_sharing == RangeSharing::Shared,
                hold: rules.vanished == Vanished::Hold,
            },
            rules.range_estimate == RangeEstimate::Tracked || rules.vanished == Vanished::Hold,
        );
        // Who is in the annulus this tick: past the inner radius, or, with hysteresis and
        // inside it at the last tick, not yet a step length inside it.
        let hysteresis = rules.annulus == Annulus::Hysteresis;
        tracker.mark_annulus(
            |n, was| {
                let edge = if hysteresis && was { inner - d } else { inner };
                n.range > edge && within_radius(n.range, r)
            },
            &mut self.in_annulus,
        );
        let neighbours = tracker.neighbours();
        let gap = rules.broadcast_gap == BroadcastGap::Hold;
        let previous = if neighbours.is_empty() || (gap && missing_broadcast(frame, neighbours)) {
            recall.previous()
        } else {
            None
        };
        let acting = Acting::new(frame, neighbours, previous.filter(|_| gap));
        let action = self.decide_on(&acting, &mut Fetched(previous));
        self.tracker = Some(tracker);
        action
    }

    /// Whether the robot is in its annulus with `n` this tick.
    fn annulus(&self, n: &Neighbour) -> bool {
        if self.tracked {
            return self.in_annulus.contains(&n.id);
        }
        in_annulus(n.range, self.cfg.radius, self.cfg.bridge_inner_radius)
    }

    /// The thesis's layers on `frame`, as the rules read them.
    fn decide_on<S: Senses + ?Sized>(&mut self, frame: &S, recall: &mut dyn Recall) -> Action {
        let cfg = &self.cfg;
        let rules: Rules = cfg.rules;
        let connected = connections(frame, cfg.radius) >= cfg.alpha as usize;
        let threat = self.avoider.check(frame, cfg.avoid_radius);
        let mut flagging = std::mem::take(&mut self.flagging);
        flagging.clear();
        let annulus = |n: &Neighbour| self.annulus(n);
        if cfg.bridge_avoidance {
            follow_targets_into(frame, cfg.radius, annulus, &mut flagging);
        }
        let lead = if cfg.bridge_avoidance {
            leader(
                frame.robot(),
                cfg.robots,
                askers(frame, cfg, &flagging, annulus),
                Priority {
                    priority: cfg.follow_priority,
                    mutual: rules.mutual_follow,
                    own: self.chain,
                },
            )
        } else {
            None
        };
        let mut broadcast_heading = None;
        let (heading, state) = if cfg.collision_avoidance && threat != Threat::None {
            self.coherence = next_state(self.coherence, !connected);
            if threat == Threat::Turn {
                // The heading it would take but for the avoidance.
                self.kept = match &lead {
                    Some(m) => adopted_heading(frame, m, cfg.follow_heading),
                    None => frame.compass(),
                };
            }
            if rules.avoid_broadcast == AvoidBroadcast::Kept {
                broadcast_heading = Some(self.kept);
            }
            let turn = if threat == Threat::Turn { PI } else { 0.0 };
            (frame.compass() + turn, RobotState::Avoidance)
        } else if let Some(m) = &lead {
            self.coherence = false;
            let h = adopted_heading(frame, m, cfg.follow_heading);
            (h, RobotState::BridgeAvoidance)
        } else {
            let h = match active_heading(cfg.control, frame.tick()) {
                Some(h) => {
                    self.coherence = next_state(self.coherence, !connected);
                    h
                }
                None => self.coherence_rules(frame, connected, recall),
            };
            let s = if self.coherence {
                RobotState::Coherence
            } else {
                RobotState::Forward
            };
            (h, s)
        };
        // The chain is the one this robot follows now, whether or not a higher layer
        // steers it this tick: it stays part of the chain.
        let (root, hops) = chain_after(frame.robot(), self.cfg.robots, lead.as_ref());
        let mut action = Action::new(frame.robot(), frame.tick(), wrap_angle(heading), state);
        if let Some(h) = broadcast_heading {
            action.broadcast.heading = wrap_angle(h);
        }
        (action.broadcast.root, action.broadcast.hops) = (root, hops);
        self.chain = (root, hops);
        fill_broadcast(&mut action, frame, |n| flagging.contains(&n.id));
        self.flagging = flagging;
        action
    }
}

/// Whether a neighbour in `neighbours` has no broadcast in `frame`.
fn missing_broadcast<S: Senses + ?Sized>(frame: &S, neighbours: &[Neighbour]) -> bool {
    neighbours
        .iter()
        .any(|n| !(0..frame.heard()).any(|k| frame.broadcast(k).sender == n.id))
}

#[cfg(test)]
mod tests {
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
}
