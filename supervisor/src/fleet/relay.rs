//! The snapshot relay: the only process of the supervisor's that maps the run's shared
//! memory.
//!
//! Any local process of the same user can truncate or overwrite a run's files in
//! `/dev/shm`, and iceoryx2 trusts what it finds there: a truncated segment faults with
//! SIGBUS, random bytes over a connection segment end in a panic inside
//! `Subscriber::receive` (an abort in a debug build) or a segfault. None of that can be
//! caught in the process that mapped the memory. So the supervisor does not map it: it
//! starts itself again as `supervisor fleet-relay` ([`main`]), which opens the snapshot
//! subscriber, the ack publisher and the doorbell, and passes each snapshot on over a pipe
//! ([`Relay`] is the supervisor's end). The supervisor answers with acks over the relay's
//! stdin. If the relay dies, whatever killed it, the supervisor is untouched: it notices the
//! closed pipe, writes the summary (`reason` `shared-memory-damaged`, naming the signal),
//! tears the run down and removes its files.
//!
//! On the pipe, relay to supervisor: `R` once the ports are open; per snapshot `S`, the
//! header's bytes, a `u32` count and that many [`RobotTruth`]s (0 when the sample's length
//! is not the fleet's, so the supervisor counts it invalid); `D` after a drain request.
//! Supervisor to relay: acks as `u64` ticks; [`DRAIN`] asks for everything pending and a
//! `D`. The relay ends when its stdin closes. Both ends run the same executable, so the
//! bytes are the types' own ([`shared::wire::invariants::as_bytes`]).

use crate::children::process::Tracked;
use anyhow::{bail, Context, Result};
use clap::Args;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use nix::poll::{poll, PollFd, PollFlags, PollTimeout};
use shared::ipc::{self, Service};
use shared::wire::invariants::{as_bytes, from_bytes};
use shared::wire::{RobotTruth, SnapshotHeader};
use std::io::{Read, Write};
use std::os::fd::{AsFd, BorrowedFd};
use std::process::{ChildStdin, ChildStdout, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// The ack value that asks the relay to pass on everything pending and answer `D`.
pub const DRAIN: u64 = u64::MAX;
const HEADER: usize = std::mem::size_of::<SnapshotHeader>();
const TRUTH: usize = std::mem::size_of::<RobotTruth>();
/// Bound on one wait of the relay.
const WAKE_BOUND: Duration = Duration::from_millis(50);

/// `supervisor fleet-relay` (started by the supervisor, not by hand).
#[derive(Args, Debug)]
pub struct RelayArgs {
    /// The run's iceoryx2 prefix.
    #[arg(long)]
    pub prefix: String,
    /// The supervisor's pid.
    #[arg(long)]
    pub parent_pid: u32,
    /// Fleet size.
    #[arg(long)]
    pub robots: u32,
}

/// The relay process: exit code 0 when its stdin closes or on SIGTERM.
pub fn main(a: &RelayArgs, stop: &AtomicBool) -> Result<u8> {
    radio_medium::fatal::announce_fatal_faults("supervisor fleet-relay");
    nix::sys::prctl::set_pdeathsig(nix::sys::signal::Signal::SIGKILL)
        .context("parent-death signal")?;
    if nix::unistd::getppid().as_raw() as u32 != a.parent_pid {
        return Ok(0);
    }
    let config = ipc::config(&a.prefix).map_err(anyhow::Error::msg)?;
    let node = NodeBuilder::new()
        .name(&NodeName::new(ipc::SUPERVISOR_NODE)?)
        .config(&config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Service>()?;
    let snap_name: ServiceName = ipc::SNAPSHOT_SERVICE.try_into()?;
    let subscriber = node
        .service_builder(&snap_name)
        .publish_subscribe::<[RobotTruth]>()
        .user_header::<SnapshotHeader>()
        .open()?
        .subscriber_builder()
        .create()?;
    let listener = node
        .service_builder(&snap_name)
        .event()
        .open()?
        .listener_builder()
        .create()?;
    let ack_name: ServiceName = ipc::ACK_SERVICE.try_into()?;
    let ack_pub = node
        .service_builder(&ack_name)
        .publish_subscribe::<u64>()
        .open()?
        .publisher_builder()
        .create()?;
    // The medium waits on the run's doorbell, which an ack rings.
    let bell = shared::doorbell::Doorbell::open(&a.prefix, a.robots)?;
    let mut out = std::io::BufWriter::with_capacity(1 << 16, std::io::stdout().lock());
    out.write_all(b"R")?;
    out.flush()?;
    let mut stdin = std::io::stdin().lock();
    // SAFETY: the listener's socket stays open while `listener` lives, past every use here.
    let event_fd = unsafe { BorrowedFd::borrow_raw(listener.file_descriptor().native_handle()) };
    let mut acks: Vec<u8> = Vec::with_capacity(64);
    let mut buf = [0u8; 4096];
    let robots = a.robots as usize;
    loop {
        let mut fds = [
            PollFd::new(event_fd, PollFlags::POLLIN),
            PollFd::new(stdin.as_fd(), PollFlags::POLLIN),
        ];
        // EINTR is fine: everything is checked below.
        let _ = poll(
            &mut fds,
            PollTimeout::try_from(WAKE_BOUND).unwrap_or(PollTimeout::MAX),
        );
        let input = fds[1]
            .revents()
            .is_some_and(|r| r.intersects(PollFlags::POLLIN | PollFlags::POLLHUP));
        if stop.load(Ordering::Relaxed) {
            return Ok(0);
        }
        let _ = listener.try_wait(|_| {});
        forward(&subscriber, robots, &mut out)?;
        out.flush()?;
        if !input {
            continue;
        }
        let n = stdin.read(&mut buf)?;
        if n == 0 {
            return Ok(0);
        }
        acks.extend_from_slice(&buf[..n]);
        let whole = acks.len() / 8 * 8;
        let mut ring = false;
        for chunk in acks[..whole].chunks_exact(8) {
            let tick = u64::from_le_bytes(chunk.try_into().unwrap_or_default());
            if tick == DRAIN {
                let _ = listener.try_wait(|_| {});
                forward(&subscriber, robots, &mut out)?;
                out.write_all(b"D")?;
                out.flush()?;
            } else {
                ack_pub.send_copy(tick)?;
                ring = true;
            }
        }
        acks.drain(..whole);
        if ring {
            bell.ring_medium();
        }
    }
}

/// Passes on every snapshot the subscriber holds.
fn forward(
    subscriber: &Subscriber<Service, [RobotTruth], SnapshotHeader>,
    robots: usize,
    out: &mut impl Write,
) -> Result<()> {
    while let Some(sample) = subscriber.receive()? {
        let truth = sample.payload();
        let truth = if truth.len() == robots { truth } else { &[] };
        out.write_all(b"S")?;
        out.write_all(as_bytes(std::slice::from_ref(sample.user_header())))?;
        out.write_all(&(truth.len() as u32).to_le_bytes())?;
        out.write_all(as_bytes(truth))?;
    }
    Ok(())
}

/// What the relay passed on.
#[derive(Debug)]
pub enum Message {
    /// A snapshot: the header and the truth (empty when the sample was the wrong length).
    Snapshot(SnapshotHeader, Vec<RobotTruth>),
    /// Everything pending before a [`DRAIN`] was passed on.
    Drained,
}

/// The supervisor's end of the relay.
pub struct Relay {
    /// The relay process.
    pub process: Tracked,
    to: Option<ChildStdin>,
    from: ChildStdout,
    buf: Vec<u8>,
    start: usize,
    closed: bool,
}

impl Relay {
    /// Starts the relay of the run with `prefix` (its medium is ready) and waits up to
    /// `limit` for it to open its ports.
    pub fn start(prefix: &str, robots: u32, limit: Duration) -> Result<Self> {
        let exe = std::env::current_exe().context("locating own executable")?;
        let mut c = Command::new(&exe);
        c.arg("fleet-relay")
            .arg("--prefix")
            .arg(prefix)
            .arg("--parent-pid")
            .arg(std::process::id().to_string())
            .arg("--robots")
            .arg(robots.to_string())
            .stdin(Stdio::piped())
            .stdout(Stdio::piped());
        std::os::unix::process::CommandExt::process_group(&mut c, 0);
        let mut child = c
            .spawn()
            .with_context(|| format!("starting {} fleet-relay", exe.display()))?;
        let to = child.stdin.take().context("relay stdin")?;
        let from = child.stdout.take().context("relay stdout")?;
        let mut r = Self {
            process: Tracked::new(child),
            to: Some(to),
            from,
            buf: Vec::with_capacity(1 << 16),
            start: 0,
            closed: false,
        };
        let t0 = Instant::now();
        while r.buf.is_empty() {
            if r.closed || t0.elapsed() > limit {
                bail!("the snapshot relay did not start (see its message above)");
            }
            r.fill(WAKE_BOUND)?;
        }
        if r.buf[0] != b'R' {
            bail!("the snapshot relay said {:?}, not ready", r.buf[0]);
        }
        r.start = 1;
        Ok(r)
    }

    /// Waits up to `wait` for bytes from the relay and reads what is there; false once
    /// the relay closed its end (it exited or died).
    pub fn fill(&mut self, wait: Duration) -> Result<bool> {
        if self.closed {
            return Ok(false);
        }
        let mut fds = [PollFd::new(self.from.as_fd(), PollFlags::POLLIN)];
        let _ = poll(
            &mut fds,
            PollTimeout::try_from(wait).unwrap_or(PollTimeout::MAX),
        );
        if fds[0].revents().is_none_or(|r| r.is_empty()) {
            return Ok(true);
        }
        if self.start > 0 && self.start == self.buf.len() {
            self.buf.clear();
            self.start = 0;
        }
        let old = self.buf.len();
        self.buf.resize(old + (1 << 16), 0);
        match self.from.read(&mut self.buf[old..]) {
            Ok(0) | Err(_) => {
                self.buf.truncate(old);
                self.closed = true;
                Ok(false)
            }
            Ok(n) => {
                self.buf.truncate(old + n);
                Ok(true)
            }
        }
    }

    /// The next whole message read, if any.
    pub fn next(&mut self, robots: u32) -> Result<Option<Message>> {
        let b = &self.buf[self.start..];
        let Some(&kind) = b.first() else {
            return Ok(None);
        };
        match kind {
            b'D' => {
                self.start += 1;
                Ok(Some(Message::Drained))
            }
            b'S' => {
                if b.len() < 1 + HEADER + 4 {
                    return Ok(None);
                }
                let count = u32::from_le_bytes(
                    b[1 + HEADER..1 + HEADER + 4].try_into().unwrap_or_default(),
                ) as usize;
                if count > robots as usize {
                    bail!("the snapshot relay sent {count} robots of {robots}");
                }
                let len = 1 + HEADER + 4 + count * TRUTH;
                if b.len() < len {
                    return Ok(None);
                }
                let header: SnapshotHeader = from_bytes(&b[1..1 + HEADER]);
                let truth = b[1 + HEADER + 4..len]
                    .chunks_exact(TRUTH)
                    .map(from_bytes::<RobotTruth>)
                    .collect();
                self.start += len;
                Ok(Some(Message::Snapshot(header, truth)))
            }
            k => bail!("the snapshot relay sent {k:#x}, not a message"),
        }
    }

    /// Acknowledges snapshot `tick` (or asks for a drain with [`DRAIN`]); false if the
    /// relay is gone.
    pub fn ack(&mut self, tick: u64) -> bool {
        self.to
            .as_mut()
            .is_some_and(|t| t.write_all(&tick.to_le_bytes()).is_ok())
    }

    /// Whether the relay closed its end of the pipe.
    pub fn closed(&self) -> bool {
        self.closed
    }

    /// Closes the relay's stdin: it exits.
    pub fn close(&mut self) {
        drop(self.to.take());
    }
}
