//! The robot's side of the transport: what a robot opens in a run and how it talks.
//!
//! A robot is the one subscriber of `frame/<id>/<life>` and the one publisher of
//! `action/<id>/<life>`, both created by the medium for the robot's current life (read
//! from the run's [`Lives`]), and after every action it posts to the run's [`Doorbell`].
//! A life that is refused it (its one subscriber or publisher already taken: a process
//! that is not the run's got there first) is given up by the medium; the robot waits on
//! its word in [`Lives`] and opens the next. The `robot-agent` process opens all of it at
//! once ([`RobotPort::open`]); a process that stands in for robots of another host (the
//! supervisor's bridge) opens the two halves ([`FrameInbox`], [`ActionOutbox`]) on its
//! own nodes and threads, so each half may wait on its own source.

use anyhow::{Context, Result};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use shared::clock::{RobotTiming, TIMING_ATTRIBUTE};
use shared::doorbell::Doorbell;
use shared::ipc;
use shared::lives::Lives;
use shared::wire::{Action, Frame};
use std::time::{Duration, Instant};

/// How long to wait for the medium's services to appear.
const OPEN_TIMEOUT: Duration = Duration::from_secs(30);

/// A node of the run with iceoryx2 prefix `prefix`, named `name`.
pub fn node(prefix: &str, name: &str) -> Result<Node<ipc::Service>> {
    let config = ipc::config(prefix).map_err(anyhow::Error::msg)?;
    let name = NodeName::new(name).context("node name")?;
    NodeBuilder::new()
        .name(&name)
        .config(&config)
        .create::<ipc::Service>()
        .context("creating node")
}

/// The run's doorbell, retried until the medium has made it.
pub fn doorbell(prefix: &str, robots: u32) -> Result<Doorbell> {
    open_with_retry("doorbell", || Ok(Doorbell::open(prefix, robots)?))
}

/// The run's lives, read-only, retried until the medium has made them.
pub fn lives(prefix: &str, robots: u32) -> Result<Lives> {
    open_with_retry("lives", || Ok(Lives::open(prefix, robots)?))
}

fn open_with_retry<T>(what: &str, mut f: impl FnMut() -> Result<T>) -> Result<T> {
    let start = Instant::now();
    loop {
        match f() {
            Ok(v) => return Ok(v),
            Err(e) if start.elapsed() > OPEN_TIMEOUT => {
                return Err(e.context(format!("opening {what}")))
            }
            Err(e) => {
                tracing::debug!(what, error = %e, "retrying");
                std::thread::sleep(Duration::from_millis(10));
            }
        }
    }
}

fn service_name(s: &str) -> Result<ServiceName> {
    s.try_into().context("service name")
}

/// The timing the medium set on the frame service; lockstep on the plain monotonic clock
/// when it set none.
fn timing_of(attributes: &AttributeSet) -> Result<RobotTiming> {
    let key = iceoryx2::service::attribute::AttributeKey::try_from(TIMING_ATTRIBUTE)
        .map_err(|e| anyhow::anyhow!("attribute key: {e:?}"))?;
    match attributes.key_value(&key, 0) {
        Some(v) => RobotTiming::from_attribute(&v.to_string()).map_err(anyhow::Error::msg),
        None => Ok(RobotTiming::plain_lockstep()),
    }
}

/// A received frame that passed [`Frame::validate`], still in the medium's shared memory
/// (a robot may hold it to recall it a tick later instead of copying it).
pub type FrameSample = Sample<ipc::Service, Frame, ()>;

/// Robot `id`'s frames: the one subscriber of `frame/<id>/<life>`.
pub struct FrameInbox {
    subscriber: Subscriber<ipc::Service, Frame, ()>,
    timing: RobotTiming,
    id: u32,
    robots: u32,
    life: u32,
}

impl FrameInbox {
    /// Opens robot `id`'s frame subscriber of life `life` in a run of `robots`, once:
    /// the service may not exist yet, or its one subscriber may be taken.
    pub fn try_open(node: &Node<ipc::Service>, id: u32, robots: u32, life: u32) -> Result<Self> {
        let name = service_name(&ipc::frame_service(id, life))?;
        let service = node
            .service_builder(&name)
            .publish_subscribe::<Frame>()
            .open()?;
        let subscriber = service.subscriber_builder().create()?;
        Ok(Self {
            timing: timing_of(service.attributes())?,
            subscriber,
            id,
            robots,
            life,
        })
    }

    /// Opens robot `id`'s frame subscriber in a run of `robots`, in its current life in
    /// `lives` (retried until it is there and free, following the life as it moves).
    pub fn open(node: &Node<ipc::Service>, id: u32, robots: u32, lives: &Lives) -> Result<Self> {
        follow_life(lives, id, "frame subscriber", |life| {
            Self::try_open(node, id, robots, life)
        })
    }

    /// The life it belongs to.
    pub fn life(&self) -> u32 {
        self.life
    }

    /// The timing the medium set for the run.
    pub fn timing(&self) -> &RobotTiming {
        &self.timing
    }

    /// The next valid frame waiting, if any: invalid ones are dropped (counted in
    /// `invalid`).
    pub fn next(&self, invalid: &mut u64) -> Result<Option<FrameSample>> {
        while let Some(sample) = self.subscriber.receive().context("receiving frame")? {
            match sample.payload().validate(self.id, self.robots) {
                Ok(()) => return Ok(Some(sample)),
                Err(e) => {
                    *invalid += 1;
                    tracing::warn!(error = %e, "dropping invalid frame");
                }
            }
        }
        Ok(None)
    }

    /// Takes every frame waiting, dropping invalid ones (counted in `invalid`), and calls
    /// `on_frame` with each valid one; true when the medium sent a stop frame.
    pub fn drain(
        &self,
        invalid: &mut u64,
        mut on_frame: impl FnMut(&Frame) -> Result<()>,
    ) -> Result<bool> {
        while let Some(sample) = self.next(invalid)? {
            if sample.is_stop() {
                return Ok(true);
            }
            on_frame(&sample)?;
        }
        Ok(false)
    }
}

/// Robot `id`'s actions: the one publisher of `action/<id>/<life>`.
pub struct ActionOutbox {
    publisher: Publisher<ipc::Service, Action, ()>,
    id: u32,
    life: u32,
}

impl ActionOutbox {
    /// Opens robot `id`'s action publisher of life `life`, once.
    pub fn try_open(node: &Node<ipc::Service>, id: u32, life: u32) -> Result<Self> {
        let name = service_name(&ipc::action_service(id, life))?;
        let service = node
            .service_builder(&name)
            .publish_subscribe::<Action>()
            .open()?;
        let publisher = service.publisher_builder().create()?;
        Ok(Self {
            publisher,
            id,
            life,
        })
    }

    /// Opens robot `id`'s action publisher in its current life (as [`FrameInbox::open`]).
    pub fn open(node: &Node<ipc::Service>, id: u32, lives: &Lives) -> Result<Self> {
        follow_life(lives, id, "action publisher", |life| {
            Self::try_open(node, id, life)
        })
    }

    /// The life it belongs to.
    pub fn life(&self) -> u32 {
        self.life
    }

    /// Sends `a` as it is and posts to the medium.
    pub fn send(&self, bell: &Doorbell, a: Action) -> Result<()> {
        let delivered = self.publisher.send_copy(a).context("sending action")?;
        if delivered == 0 {
            tracing::debug!(tick = a.tick, "action reached no subscriber");
        }
        bell.post(self.id);
        Ok(())
    }
}

/// How long a robot waits on its life's word before it tries the same life again (a
/// node slot taken for a moment frees itself).
const LIFE_RETRY: Duration = Duration::from_millis(5);

/// `open(life)` for robot `id`'s current life in `lives`, tried until it works: when the
/// life moves on (the medium gave it up), the next one (within [`OPEN_TIMEOUT`]).
fn follow_life<T>(
    lives: &Lives,
    id: u32,
    what: &str,
    mut open: impl FnMut(u32) -> Result<T>,
) -> Result<T> {
    let start = Instant::now();
    loop {
        let life = lives.life(id);
        match open(life) {
            Ok(v) => return Ok(v),
            Err(e) if start.elapsed() > OPEN_TIMEOUT => {
                return Err(e.context(format!("opening {what} of life {life}")))
            }
            Err(e) => {
                tracing::debug!(what, life, error = %e, "retrying");
                lives.wait_change(id, life, LIFE_RETRY);
            }
        }
    }
}

/// Everything one robot process opens in a run.
pub struct RobotPort {
    /// The robot's node (`robot-<id>`): the medium watches its liveness.
    pub node: Node<ipc::Service>,
    /// Its frames.
    pub frames: FrameInbox,
    /// Its actions.
    pub actions: ActionOutbox,
    /// The run's wake-ups.
    pub bell: Doorbell,
    /// The run's lives: the robot's word moves when the medium ends the life it is in.
    pub lives: Lives,
}

impl RobotPort {
    /// Opens robot `id`'s node, ports (of its current life) and the doorbell in the run
    /// with prefix `prefix`.
    pub fn open(prefix: &str, id: u32, robots: u32) -> Result<Self> {
        let node = node(prefix, &ipc::robot_node_name(id))?;
        let lives = lives(prefix, robots)?;
        let (frames, actions) = follow_life(&lives, id, "ports", |life| {
            let frames = FrameInbox::try_open(&node, id, robots, life)?;
            // Held while the publisher is tried again: a free subscriber slot is a
            // taker's otherwise.
            let t0 = Instant::now();
            loop {
                match ActionOutbox::try_open(&node, id, life) {
                    Ok(a) => return Ok((frames, a)),
                    Err(e) if lives.life(id) != life || t0.elapsed() > OPEN_TIMEOUT => {
                        return Err(e)
                    }
                    Err(_) => lives.wait_change(id, life, LIFE_RETRY),
                }
            }
        })?;
        let bell = doorbell(prefix, robots)?;
        Ok(Self {
            node,
            frames,
            actions,
            bell,
            lives,
        })
    }

    /// Whether the medium has ended the life the robot's ports belong to.
    pub fn life_ended(&self) -> bool {
        self.lives.life(self.frames.id) != self.frames.life
    }
}
