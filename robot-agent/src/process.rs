//! A robot process (`robot-agent` or `robot-agent-python`): one robot over iceoryx2.
//!
//! It opens its [`RobotPort`] (the per-robot services the medium created for its current
//! life and the run's doorbell), reads its timing from the frame service, says hello, then
//! runs until the medium sends a stop frame, a termination signal arrives, its parent
//! dies, or the medium ends its life (it declared the robot dead):
//!
//! - lockstep: it answers every frame with its controller's action, at once;
//! - async ([`async_loop`]): it runs its own control loop and acts on the newest frame it
//!   has, when it has a new one.
//!
//! The controller is built before the hello, so a slow one (a Python interpreter and
//! its file) is ready for tick 0, and after the robot entered its box
//! ([`crate::sandbox`]), so its first line already runs boxed. When it raises — at
//! construction or in a step — the robot stops: [`run`] returns [`ControllerFailed`],
//! and [`crate::cli::main`] writes the traceback ([`traceback_text`]) to stderr, the
//! robot's log (the supervisor keeps it in `robot-<id>.traceback`), and exits with
//! [`CONTROLLER_ERROR_EXIT`]; the medium then finds its node gone and marks it dead, as
//! for any dead robot. An answer that is not an action is sent as one the medium drops
//! and counts (a non-finite heading): the robot keeps its heading that tick.
//!
//! It waits on its doorbell word with a bounded timeout and drains its subscriber on every
//! wake-up, including timeouts; after each action it posts to the medium. Every action
//! carries the `sent_at_ns` of the frame it answers; in async runs it is also stamped with
//! the run clock (in lockstep nothing reads that stamp, and the clock read was ~2 % of a
//! 1,000-robot run's CPU: a cold vDSO page after every wake-up). The controller never
//! sees a clock.

mod answer;
#[path = "async_loop.rs"]
pub mod async_loop;
mod exit;
mod tracer;

pub(crate) use answer::decide;
use answer::{at, NAME};
pub use answer::{binary_name, ControllerFailed};
use exit::parent_alive;
pub use exit::Exit;
pub(crate) use tracer::monotonic_ns;
pub use tracer::Tracer;

use crate::brain::{Builder, Readable, Recall};
use crate::port::{FrameSample, RobotPort};
use crate::sandbox;
use anyhow::{bail, Context, Result};
use shared::controller_config::ControllerConfig;
use shared::ipc;
use shared::scenario::Timing;
use shared::timeline::{Recorder, TraceOut};
use shared::wire::{Action, Frame};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// Exit code of a robot whose controller raised; its traceback is in the log folder.
pub const CONTROLLER_ERROR_EXIT: u8 = 4;
/// Exit code of a robot whose life the medium ended ([`Exit::LifeEnded`]).
pub const LIFE_ENDED_EXIT: u8 = 5;

/// Where robot `id`'s tracebacks go in a log folder.
pub fn traceback_path(log_dir: &Path, id: u32) -> PathBuf {
    log_dir.join(format!("robot-{id}.traceback"))
}

/// The first words of a traceback block of robot `id`, as [`traceback_text`] writes it.
pub fn traceback_marker(id: u32) -> String {
    format!("robot {id}: controller error ")
}

/// `failed`'s traceback for robot `id` as a block whose first line starts with
/// [`traceback_marker`] and whose last line is the exception's last line.
pub fn traceback_text(id: u32, failed: &ControllerFailed) -> String {
    let tb = failed.error.traceback.trim_end();
    let mut text = format!("{}{}\n{tb}\n", traceback_marker(id), at(failed.tick));
    if !tb.ends_with(failed.error.last_line.as_str()) {
        text.push_str(&failed.error.last_line);
        text.push('\n');
    }
    text
}

/// How robot `cfg.id` of binary `name` ended, as its exit code (said on stderr when it
/// is not a plain end): 0 stopped or signalled, 3 orphaned, [`CONTROLLER_ERROR_EXIT`]
/// the controller raised, [`LIFE_ENDED_EXIT`] the medium ended the robot's life, 1 any
/// other failure (2 is bad arguments, before a robot runs).
pub fn exit_code(name: &str, cfg: &ControllerConfig, r: Result<Exit>) -> u8 {
    match r {
        Ok(Exit::Stopped | Exit::Signalled) => 0,
        Ok(Exit::Orphaned) => 3,
        Ok(Exit::LifeEnded) => {
            eprintln!(
                "{name} {}: the medium ended this robot's life (it was declared dead); exiting",
                cfg.id
            );
            LIFE_ENDED_EXIT
        }
        Err(e) => match e.downcast_ref::<ControllerFailed>() {
            Some(failed) => {
                // One write, so that nothing the controller printed lands inside it.
                eprint!(
                    "{name} {}: {failed}; the robot stops; its traceback:\n{}",
                    cfg.id,
                    traceback_text(cfg.id, failed)
                );
                CONTROLLER_ERROR_EXIT
            }
            None => {
                eprintln!("{name} {}: {e:#}", cfg.id);
                1
            }
        },
    }
}

/// Appends `text` (a [`traceback_text`]) to robot `id`'s traceback file in `log_dir`
/// (created if needed).
pub fn append_traceback(log_dir: &Path, id: u32, text: &str) -> std::io::Result<PathBuf> {
    use std::io::Write;
    std::fs::create_dir_all(log_dir)?;
    let path = traceback_path(log_dir, id);
    std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&path)?
        .write_all(text.as_bytes())?;
    Ok(path)
}

/// Appends `failed`'s traceback for robot `id` to its file in `log_dir` (created if
/// needed); the file's last line is then the exception's last line.
pub fn write_traceback(
    log_dir: &Path,
    id: u32,
    failed: &ControllerFailed,
) -> std::io::Result<PathBuf> {
    append_traceback(log_dir, id, &traceback_text(id, failed))
}

/// The frame the robot last stepped on, held in shared memory (two borrowed samples at a
/// time, iceoryx2's default bound): a controller that recalls it needs no copy per step.
struct Held(Option<FrameSample>);

impl Recall for Held {
    fn previous(&mut self) -> Option<&Frame> {
        self.0.as_deref()
    }
}

/// How long a lockstep robot's wait for its group's ring may block. Nothing is lost to
/// a long one: a ring always moves the word, SIGTERM interrupts the wait, and the kernel
/// kills the robot with its supervisor (`PR_SET_PDEATHSIG`); the bound only re-checks the
/// parent and drains the subscriber in case a faulty process wrote the word wrong. It is
/// long because a fleet of 10,000 waits between ticks that last longer than 100 ms, and
/// every robot waking on its own ten times a second is a run queue thousands deep.
pub const LOCKSTEP_WAKE_BOUND: Duration = Duration::from_secs(1);

/// Runs robot `cfg.id` of binary `name` in the run with iceoryx2 prefix `prefix`, its
/// controller made by `build` once the robot is in its box ([`crate::sandbox`]), which
/// lets the controller read what `readable` names; with `trace`, it records its timeline
/// there.
pub fn run(
    name: &'static str,
    prefix: &str,
    cfg: &ControllerConfig,
    parent: Option<u32>,
    trace: Option<&TraceOut>,
    build: Builder,
    readable: Readable,
) -> Result<Exit> {
    let _ = NAME.set(name);
    if cfg.id >= cfg.robots {
        bail!(
            "--config: id {} is outside the fleet 0..{}",
            cfg.id,
            cfg.robots
        );
    }
    // Never dropped: its files cannot be removed from inside the box (iceoryx2 would log
    // each failure); the medium removes a dead node's, the supervisor the run's.
    let port = std::mem::ManuallyDrop::new(RobotPort::open(prefix, cfg.id, cfg.robots)?);
    // Installs the signal handler before anyone can signal us.
    ipc::catch_termination();
    // Opened before the box, which opens nothing; a trace that cannot be written is
    // said and the robot runs untraced (the trace only observes).
    let rec = trace.and_then(|t| {
        Recorder::open(t)
            .map_err(|e| {
                eprintln!(
                    "{name} {}: cannot open its trace {}: {e}",
                    cfg.id,
                    t.path.display()
                )
            })
            .ok()
    });
    // Everything is open: from here on the process can open nothing, so neither can its
    // controller, which is built (a Python file imported) only inside the box.
    let policy = sandbox::Policy {
        read: readable(cfg),
        processes: cfg.processes,
    };
    let entered = sandbox::enter(&policy).context("entering the robot's box")?;
    if entered.landlock != landlock::RulesetStatus::FullyEnforced {
        eprintln!(
            "{name} {}: this kernel enforces Landlock {:?}: the box's file rules hold only in part",
            cfg.id, entered.landlock
        );
    }

    let timing = *port.frames.timing();
    let clock = timing.clock;
    let mut tracer = Tracer { rec, clock };
    let bell = &port.bell;
    let stamped = timing.timing == Timing::Async;
    let send = |mut a: Action| -> Result<()> {
        if stamped {
            a.sent_at_ns = clock.run_ns(monotonic_ns());
        }
        port.actions.send(bell, a)
    };
    // Built before the hello, so that it is ready for tick 0; a robot whose controller
    // cannot be built still says hello (the medium waits for every robot), then stops.
    let built = build(cfg);
    send(Action::hello(cfg.id))?;
    let mut controller = built.map_err(|error| ControllerFailed { tick: None, error })?;
    let mut warned = false;
    if timing.timing == Timing::Async {
        let io = async_loop::Io {
            frames: &port.frames,
            bell,
            send: &send,
            life_ended: &|| port.life_ended(),
        };
        return async_loop::run(&io, controller.as_mut(), cfg, &timing, parent, &mut tracer);
    }
    let mut next_tick = 0u64;
    let mut invalid = 0u64;
    let mut held = Held(None);
    // Read before looking, so a ring after the look ends the wait at once.
    let mut seen = bell.group_seq(cfg.id);
    loop {
        let stopped = loop {
            let t0 = tracer.now();
            let Some(frame) = port.frames.next(&mut invalid)? else {
                break false;
            };
            if frame.is_stop() {
                break true;
            }
            if frame.tick < next_tick {
                continue;
            }
            let t1 = tracer.now();
            let mut action = decide(&frame, &mut warned, |f| {
                controller.try_step_recalling(f, &mut held)
            })?;
            action.frame_sent_at_ns = frame.sent_at_ns;
            next_tick = frame.tick + 1;
            let t2 = tracer.now();
            send(action)?;
            tracer.answered(&frame, [t0, t1, t2, tracer.now()]);
            // After the send: releasing the older sample is off the medium's wait.
            held.0 = Some(frame);
        };
        if stopped {
            return Ok(Exit::Stopped);
        }
        // EINTR (e.g. SIGCONT after a pause) is not a request to stop.
        if ipc::termination_requested() {
            return Ok(Exit::Signalled);
        }
        if port.life_ended() {
            return Ok(Exit::LifeEnded);
        }
        bell.wait_group(cfg.id, seen, LOCKSTEP_WAKE_BOUND);
        let now = bell.group_seq(cfg.id);
        // No ring (a timeout, a signal): the time to look at our parent, not every tick.
        if now == seen && !parent_alive(parent) {
            return Ok(Exit::Orphaned);
        }
        seen = now;
    }
}
