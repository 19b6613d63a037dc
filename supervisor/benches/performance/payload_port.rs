//! The payload floor parent's side of one child, direct or in a shard: the child's
//! frame publisher and action subscriber, created as the medium creates them.

use anyhow::Result;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use radio_medium::process::{create_action_port, create_frame_port, loan_frame};
use shared::clock::RobotTiming;
use shared::ipc::Service;
use shared::wire::{Action, ActionKind, Frame};
use std::time::Duration;

/// Bound on one round's actions in the parent's wait, direct or sharded.
pub const ROUND_LIMIT: Duration = Duration::from_secs(30);

/// The medium's side of one child: its frame publisher and action subscriber.
pub struct Port {
    pub frames: Publisher<Service, Frame, ()>,
    pub actions: Subscriber<Service, Action, ()>,
}

impl Port {
    /// Creates child `i`'s `frame/<i>/0` and `action/<i>/0` as the medium does (the
    /// children stay in their first life).
    pub fn create(node: &iceoryx2::node::Node<Service>, i: u32) -> Result<Self> {
        let timing = RobotTiming::plain_lockstep().to_attribute();
        Ok(Self {
            frames: create_frame_port(node, i, 0, &timing)?,
            actions: create_action_port(node, i, 0)?,
        })
    }

    /// Sends child `i` a header-only frame for `tick` (with `flags`).
    pub fn send(&self, i: u32, tick: u64, flags: u32) -> Result<()> {
        let mut f = loan_frame(&self.frames)?;
        write_header(f.payload_mut(), i, tick);
        f.payload_mut().flags = flags;
        f.send()?;
        Ok(())
    }

    /// Takes what child `i` of a fleet of `robots` sent; marks it in `answered` (false
    /// before) if one of them is valid and what `tick` wants: an `Act` for that tick, its
    /// hello when `None`. Whether it newly marked it.
    pub fn take_answer(
        &self,
        i: u32,
        robots: u32,
        tick: Option<u64>,
        answered: &mut bool,
    ) -> Result<bool> {
        let mut newly = false;
        while let Some(s) = self.actions.receive()? {
            let a: &Action = s.payload();
            let wanted = match tick {
                None => a.kind() == Some(ActionKind::Hello),
                Some(t) => a.kind() == Some(ActionKind::Act) && a.tick == t,
            };
            if a.validate(i, robots).is_ok() && wanted && !*answered {
                *answered = true;
                newly = true;
            }
        }
        Ok(newly)
    }
}

/// A frame's header for `robot` at `tick`, no neighbours: the loaned sample's entries
/// past the counts are never read.
fn write_header(f: &mut Frame, robot: u32, tick: u64) {
    (f.tick, f.sent_at_ns, f.robot, f.flags, f.compass) = (tick, 0, robot, 0, 0.0);
    (f.neighbour_count, f.broadcast_count) = (0, 0);
}
