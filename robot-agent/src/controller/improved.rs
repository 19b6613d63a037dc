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
use super::connections::connections;
use super::control_input::active_heading;
use super::follow::{
    adopted_heading, askers, chain_after, follow_targets_into, in_annulus, leader, Priority,
};
use super::lcs::{density_turn, fill_broadcast, LcsParams};
use super::tracker::{TrackParams, Tracker};
use crate::brain::{Controller, Recall, StepError};
use crate::senses::Senses;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use shared::controller_config::ControllerConfig;
use shared::geometry::{within_radius, wrap_angle, wrap_signed};
use shared::rules::{
    Annulus, AvoidBroadcast, BroadcastGap, RangeEstimate, RangeSharing, RegainTurn, Rules, Start,
    Vanished,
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
    /// The robot stands on every tick before this one (`start = settle`).
    settle: u64,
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
            settle: match cfg.rules.start {
                Start::Move => 0,
                Start::Settle => u64::from(cfg.robots),
            },
        }
    }

    /// Whether the robot stands at `tick` (`start = settle`), taking no step.
    fn stands(&self, tick: u64) -> bool {
        tick < self.settle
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
                // Everyone stood on the tick before: no step to predict.
                step: if frame.tick().checked_sub(1).is_some_and(|t| self.stands(t)) {
                    0.0
                } else {
                    d
                },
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
        action.stand = u8::from(self.stands(frame.tick()));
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
mod tests;
