//! One robot's services in one of its lives, on the side that holds them (the medium,
//! a port worker), and who may use them.
//!
//! A life's `frame/<id>/<life>` and `action/<id>/<life>` ([`shared::lives`]) belong to
//! the first process that says hello on them, if it is a robot of the run — a process
//! the supervisor started, or one descending from it within [`KIN_DEPTH`] generations (a
//! fork server's robots, the bridge that stands in for another host's robots) — and
//! holds the life's frame subscriber itself. From then on ([`Bound`]) only samples of
//! that publisher count, and a frame goes out only while the life's one subscriber is
//! still that process's; anything else is foreign: dropped and counted.
//!
//! Before a hello a life can be held against its robot: a process that is not a robot
//! of the run takes its only subscriber or publisher, or its nodes. [`LifePorts::intruders`]
//! finds that (ports at every look, nodes at a slower pace: a node's details are a file
//! to read), and the holder gives the life up: the robot's next life has fresh services,
//! and the robot, waiting on its word in the lives segment, opens them first.
//!
//! Which process owns a port is read from the port's node id, which iceoryx2 derives from
//! the creating process's pid. A process of the same user that writes the shared memory
//! by hand instead of through iceoryx2 is beyond what any such check can stop; the robots
//! themselves are kept from it by their box.

use anyhow::{Context, Result};
use iceoryx2::identifiers::UniquePublisherId;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::attribute::{AttributeKey, AttributeValue};
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSub;
use shared::clock::TIMING_ATTRIBUTE;
use shared::ipc::{self, Service};
use shared::wire::{Action, ActionKind, Frame};

/// The ports of one robot's services, medium side.
pub(crate) struct RobotPorts {
    pub(crate) frames: Publisher<Service, Frame, ()>,
    pub(crate) actions: Subscriber<Service, Action, ()>,
}

pub(crate) fn service_name(s: &str) -> Result<ServiceName> {
    s.try_into().with_context(|| format!("service name {s:?}"))
}

/// How many generations below the supervisor a robot process may be: its child (an
/// exec'd robot, the bridge), its grandchild (a robot forked by the fork server).
pub const KIN_DEPTH: usize = 2;

/// Who a process is to a run whose robots descend from `root`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kin {
    /// A robot process of the run (or the run's own: `root`, the medium, its workers).
    Robot,
    /// No such process any more (or a zombie).
    Gone,
    /// A live process that is not the run's.
    Foreign,
}

/// Parent pid and state letter from `/proc/<pid>/stat`.
fn parent_of(pid: u32) -> Option<(u32, char)> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let rest = &text[text.rfind(')')? + 1..];
    let mut fields = rest.split_whitespace();
    let state = fields.next()?.chars().next()?;
    let ppid = fields.next()?.parse().ok()?;
    Some((ppid, state))
}

/// Whether `pid` is `root` or descends from it within [`KIN_DEPTH`] generations (the
/// run's own processes sit two deep too: the medium's port workers).
pub fn kin(pid: u32, root: u32) -> Kin {
    let Some((mut parent, state)) = parent_of(pid) else {
        return Kin::Gone;
    };
    if matches!(state, 'Z' | 'X') {
        return Kin::Gone;
    }
    if pid == root {
        return Kin::Robot;
    }
    for _ in 0..KIN_DEPTH {
        if parent == root {
            return Kin::Robot;
        }
        match parent_of(parent) {
            Some((p, _)) if parent > 1 => parent = p,
            _ => break,
        }
    }
    Kin::Foreign
}

/// The pid a node id was made in (iceoryx2 puts it there); 0 when it cannot say.
fn pid_of(node: &iceoryx2::identifiers::UniqueNodeId) -> u32 {
    node.pid::<Service>().map_or(0, |p| p.value() as u32)
}

/// The process a life is bound to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Bound {
    publisher: UniquePublisherId,
    /// Its pid.
    pub(crate) pid: u32,
}

/// One received sample, sorted.
#[derive(Clone, Copy, Debug)]
pub(crate) enum Received {
    /// From the bound publisher.
    Action(Action),
    /// The hello that bound the life, from process `pid`.
    Hello(Action, u32),
    /// From anyone else: dropped.
    Foreign,
}

/// What [`LifePorts::intruders`] found on an unbound life.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(crate) struct Intruders {
    /// Ports (and nodes, when looked at) of processes that are not the run's.
    pub(crate) foreign: u32,
    /// Ports of processes that are gone: nobody cleans them while the life is unbound.
    pub(crate) stale: u32,
}

impl Intruders {
    /// Whether the life is to be given up.
    pub(crate) fn any(&self) -> bool {
        self.foreign + self.stale > 0
    }
}

/// Robot `id`'s services in life `life`, the holder's side.
pub(crate) struct LifePorts {
    pub(crate) id: u32,
    pub(crate) life: u32,
    frame_service: PubSub<Service, Frame, ()>,
    action_service: PubSub<Service, Action, ()>,
    pub(crate) ports: RobotPorts,
    bound: Option<Bound>,
    /// A hello from a robot whose frame subscriber was not there yet (a bridge opens
    /// the two on two threads): looked at again on every drain.
    pending: Option<(UniquePublisherId, u32, Action)>,
    /// Reported as held by intruders: the life is given up, nothing binds it any more.
    condemned: bool,
}

impl LifePorts {
    /// Creates robot `id`'s services of life `life`: `frame/<id>/<life>` (one publisher, one
    /// subscriber, with the run's timing attribute) and `action/<id>/<life>` (one publisher:
    /// the robot's).
    pub(crate) fn create(node: &Node<Service>, id: u32, life: u32, timing: &str) -> Result<Self> {
        let frame_service = frame_service(node, id, life, timing)?;
        let action_service = action_service(node, id, life)?;
        Ok(Self {
            id,
            life,
            ports: RobotPorts {
                frames: frame_service.publisher_builder().create()?,
                actions: action_service.subscriber_builder().create()?,
            },
            frame_service,
            action_service,
            bound: None,
            pending: None,
            condemned: false,
        })
    }

    /// The life is to be given up: no hello binds it from now on.
    pub(crate) fn condemn(&mut self) {
        self.condemned = true;
    }

    /// The process the life is bound to, if a hello bound it.
    pub(crate) fn bound(&self) -> Option<Bound> {
        self.bound
    }

    /// Whether a frame may go out: the life is bound and its one subscriber is still the
    /// bound process's (if its robot died, another process may have taken the slot).
    pub(crate) fn may_send(&self) -> bool {
        let Some(b) = self.bound else { return false };
        let mut ok = true;
        self.frame_service.dynamic_config().list_subscribers(|s| {
            ok &= pid_of(&s.node_id) == b.pid;
            CallbackProgression::Continue
        });
        ok
    }

    /// Calls `on` with every sample waiting, sorted; `root` is the run's root process.
    pub(crate) fn drain(&mut self, root: u32, on: &mut dyn FnMut(Received)) {
        if self.condemned {
            while let Ok(Some(_)) = self.ports.actions.receive() {}
            return;
        }
        if let Some((publisher, pid, hello)) = self.pending {
            if self.subscriber_is(pid) {
                self.pending = None;
                self.bound = Some(Bound { publisher, pid });
                on(Received::Hello(hello, pid));
            }
        }
        loop {
            let sample = match self.ports.actions.receive() {
                Ok(Some(s)) => s,
                Ok(None) => break,
                Err(e) => {
                    tracing::warn!(robot = self.id, error = ?e, "receive failed");
                    break;
                }
            };
            let Some(got) = self.sort(sample.origin(), *sample.payload(), root) else {
                continue;
            };
            if let Received::Foreign = got {
                tracing::warn!(
                    robot = self.id,
                    life = self.life,
                    "dropping a foreign sample"
                );
            }
            on(got);
        }
    }

    /// What a sample of `origin` is; `None`: nothing to hand on (yet).
    fn sort(&mut self, origin: UniquePublisherId, a: Action, root: u32) -> Option<Received> {
        match (self.bound, self.pending) {
            (Some(b), _) if b.publisher == origin => Some(Received::Action(a)),
            (Some(_), _) => Some(Received::Foreign),
            // What the pending hello's process sends before its subscriber is there.
            (None, Some((p, _, _))) if p == origin => None,
            (None, _) if a.kind() == Some(ActionKind::Hello) => self.hello(origin, a, root),
            // Nothing but a hello counts before one: a robot's first sample is its hello.
            (None, _) => Some(Received::Foreign),
        }
    }

    /// A hello on the unbound life: it binds the life if its process is a robot of the
    /// run holding the frame subscriber; it waits if there is no subscriber yet.
    fn hello(&mut self, origin: UniquePublisherId, a: Action, root: u32) -> Option<Received> {
        let mut pid = None;
        self.action_service.dynamic_config().list_publishers(|p| {
            if p.publisher_id == origin {
                pid = Some(pid_of(&p.node_id));
            }
            CallbackProgression::Continue
        });
        let Some(pid) = pid.filter(|&p| kin(p, root) == Kin::Robot) else {
            return Some(Received::Foreign);
        };
        if self.subscriber_is(pid) {
            self.bound = Some(Bound {
                publisher: origin,
                pid,
            });
            return Some(Received::Hello(a, pid));
        }
        if self.frame_service.dynamic_config().number_of_subscribers() == 0 {
            self.pending = Some((origin, pid, a));
            return None;
        }
        Some(Received::Foreign)
    }

    /// Whether the frame service's subscribers are exactly one, process `pid`'s.
    fn subscriber_is(&self, pid: u32) -> bool {
        let (mut n, mut ok) = (0, true);
        self.frame_service.dynamic_config().list_subscribers(|s| {
            n += 1;
            ok &= pid_of(&s.node_id) == pid;
            CallbackProgression::Continue
        });
        n == 1 && ok
    }

    /// Of a life not bound yet (any life with `even_bound`, as it is given up): the ports
    /// (and with `nodes`, the nodes) on its services that are not the run's, and those of
    /// processes gone.
    pub(crate) fn intruders(&self, root: u32, nodes: bool, even_bound: bool) -> Intruders {
        let mut found = Intruders::default();
        if self.bound.is_some() && !even_bound {
            return found;
        }
        let mut judge = |pid: u32| match kin(pid, root) {
            Kin::Robot => {}
            Kin::Gone => found.stale += 1,
            Kin::Foreign => found.foreign += 1,
        };
        let frames = self.frame_service.dynamic_config();
        let actions = self.action_service.dynamic_config();
        frames.list_subscribers(|s| {
            judge(pid_of(&s.node_id));
            CallbackProgression::Continue
        });
        actions.list_publishers(|p| {
            judge(pid_of(&p.node_id));
            CallbackProgression::Continue
        });
        if nodes {
            let mut look = |state: NodeState<Service>| {
                // A dead node's ports were counted above if it had any; its node alone
                // keeps nobody out for long (the cleaner removes it).
                if let NodeState::Alive(_) = state {
                    if kin(pid_of(state.node_id()), root) == Kin::Foreign {
                        found.foreign += 1;
                    }
                }
                CallbackProgression::Continue
            };
            let _ = self.frame_service.nodes(&mut look);
            let _ = self.action_service.nodes(&mut look);
        }
        found
    }
}

/// Robot `id`'s `frame/<id>/<life>` service as the medium makes it (the bench's start-up
/// floor makes them so too).
pub fn frame_service(
    node: &Node<Service>,
    id: u32,
    life: u32,
    timing: &str,
) -> Result<PubSub<Service, Frame, ()>> {
    let f = service_name(&ipc::frame_service(id, life))?;
    let key = AttributeKey::try_from(TIMING_ATTRIBUTE)
        .map_err(|e| anyhow::anyhow!("attribute key: {e:?}"))?;
    let value = AttributeValue::try_from(timing)
        .map_err(|e| anyhow::anyhow!("attribute value {timing:?}: {e:?}"))?;
    let attributes = AttributeSpecifier::new()
        .define(&key, &value)
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    node.service_builder(&f)
        .publish_subscribe::<Frame>()
        .max_publishers(1)
        .max_subscribers(1)
        .max_nodes(2)
        .subscriber_max_buffer_size(2)
        .history_size(0)
        .create_with_attributes(&attributes)
        .with_context(|| format!("creating {f}"))
}

/// Robot `id`'s `action/<id>/<life>` service as the medium makes it.
pub fn action_service(
    node: &Node<Service>,
    id: u32,
    life: u32,
) -> Result<PubSub<Service, Action, ()>> {
    let a = service_name(&ipc::action_service(id, life))?;
    node.service_builder(&a)
        .publish_subscribe::<Action>()
        .max_publishers(1)
        .max_subscribers(1)
        .max_nodes(2)
        .subscriber_max_buffer_size(4)
        .history_size(0)
        .create()
        .with_context(|| format!("creating {a}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn this_process_is_kin_to_itself_and_its_parent_and_init_is_not_to_us() {
        let me = std::process::id();
        let parent = nix::unistd::getppid().as_raw() as u32;
        assert_eq!(kin(me, me), Kin::Robot);
        assert_eq!(kin(me, parent), Kin::Robot);
        assert_eq!(kin(1, me), Kin::Foreign);
        assert_eq!(kin(u32::MAX - 1, me), Kin::Gone);
    }
}
