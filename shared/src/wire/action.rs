//! Robot → medium: the heading the robot turns to, its state, and its radio broadcast.

use super::frame::Broadcast;
use super::sample::{check_finite, check_id, InvalidSample, RobotState};
use crate::ids::RobotId;
use iceoryx2::prelude::ZeroCopySend;

/// What an [`Action`] sample means.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum ActionKind {
    /// The robot's ports are up; it is ready for tick 0.
    Hello = 0,
    /// A decision for [`Action::tick`].
    Act = 1,
}

/// A robot's answer to the frame of one tick. It takes effect in the step from tick `n`
/// to `n + 1`: the medium sets the heading, then moves the robot `d` along it.
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("swarm::Action")]
#[repr(C)]
pub struct Action {
    /// The tick of the frame this action answers.
    pub tick: u64,
    /// Run-clock time (ns) the robot sent it; 0 in lockstep runs, where nothing reads it.
    pub sent_at_ns: u64,
    /// `sent_at_ns` of the frame it answers, for loop latency and age of information.
    pub frame_sent_at_ns: u64,
    /// The robot speaking; must match the service it arrives on.
    pub robot: u32,
    /// [`RobotState`] as a byte.
    pub state: u8,
    /// [`ActionKind`] as a byte.
    pub kind: u8,
    /// 1: the robot turns to `heading` but takes no step this tick; 0: it steps.
    pub stand: u8,
    /// Explicit padding.
    pub _pad: [u8; 1],
    /// The compass heading to turn to before moving, radians.
    pub heading: f64,
    /// What the robot broadcasts; heard by robots in range at the next tick.
    pub broadcast: Broadcast,
}

impl Action {
    /// An action for `robot` at `tick` that turns to `heading` and broadcasts no
    /// neighbours: its broadcast carries only that heading (wrapped into `[0, 2π)`; 0
    /// when it is not finite, which [`Action::validate`] rejects anyway) and names the
    /// robot as the head of its own Follow chain.
    pub fn new(robot: RobotId, tick: u64, heading: f64, state: RobotState) -> Self {
        let mut broadcast = Broadcast::empty(robot);
        if heading.is_finite() {
            broadcast.heading = crate::geometry::wrap_angle(heading);
        }
        Self {
            tick,
            sent_at_ns: 0,
            frame_sent_at_ns: 0,
            robot,
            state: state as u8,
            kind: ActionKind::Act as u8,
            stand: 0,
            _pad: [0; 1],
            heading,
            broadcast,
        }
    }

    /// The hello a robot sends when its ports are ready.
    pub fn hello(robot: RobotId) -> Self {
        Self {
            kind: ActionKind::Hello as u8,
            ..Self::new(robot, 0, 0.0, RobotState::Forward)
        }
    }

    /// Decoded kind.
    pub fn kind(&self) -> Option<ActionKind> {
        match self.kind {
            0 => Some(ActionKind::Hello),
            1 => Some(ActionKind::Act),
            _ => None,
        }
    }

    /// Decoded state (only valid after [`Action::validate`]).
    pub fn robot_state(&self) -> RobotState {
        RobotState::from_u8(self.state).unwrap_or(RobotState::Forward)
    }

    /// Checks a received action: it must speak for the robot bound to its service, and
    /// every number and id must be sane. The tick is checked by the caller, who knows
    /// which tick it waits for.
    pub fn validate(&self, bound: RobotId, robots: u32) -> Result<(), InvalidSample> {
        if self.robot != bound || self.broadcast.sender != bound {
            let claimed = if self.robot != bound {
                self.robot
            } else {
                self.broadcast.sender
            };
            return Err(InvalidSample::WrongSender { claimed, bound });
        }
        check_id(self.robot, robots, "action.robot")?;
        if self.kind().is_none() {
            return Err(InvalidSample::UnknownCode {
                field: "action.kind",
                code: self.kind,
            });
        }
        if RobotState::from_u8(self.state).is_none() {
            return Err(InvalidSample::UnknownCode {
                field: "action.state",
                code: self.state,
            });
        }
        if self.stand > 1 {
            return Err(InvalidSample::UnknownCode {
                field: "action.stand",
                code: self.stand,
            });
        }
        check_finite(self.heading, "action.heading")?;
        self.broadcast.validate(robots)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_action_speaking_for_another_robot_is_rejected() {
        let a = Action::new(2, 5, 1.0, RobotState::Forward);
        assert_eq!(a.validate(2, 4), Ok(()));
        assert!(matches!(
            a.validate(1, 4),
            Err(InvalidSample::WrongSender {
                claimed: 2,
                bound: 1
            })
        ));
        let mut b = a;
        b.broadcast.sender = 3;
        assert!(matches!(
            b.validate(2, 4),
            Err(InvalidSample::WrongSender { claimed: 3, .. })
        ));
        let mut c = a;
        c.heading = f64::INFINITY;
        assert_eq!(
            c.validate(2, 4),
            Err(InvalidSample::NotFinite("action.heading"))
        );
        let mut d = a;
        d.state = 9;
        assert!(matches!(
            d.validate(2, 4),
            Err(InvalidSample::UnknownCode { .. })
        ));
        let mut e = a;
        e.stand = 1;
        assert_eq!(e.validate(2, 4), Ok(()));
        e.stand = 2;
        assert!(matches!(
            e.validate(2, 4),
            Err(InvalidSample::UnknownCode {
                field: "action.stand",
                code: 2
            })
        ));
    }
}
