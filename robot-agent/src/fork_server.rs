//! The fork server: one loaded, initialised robot binary that starts a run's robots by
//! forking itself, instead of one `exec` per robot.
//!
//! Starting a robot by `exec` pays the dynamic loader every time (35-55 % of a robot's
//! start in this VM, where glibc's `cpuid` probing traps to the hypervisor: see
//! BENCHMARKS.md); a fork of a process that is already loaded does not. The server is
//! started like a robot (in the run's group, dying with the supervisor) with
//! `--fork-server`; it opens nothing of the run and never enters a box (it must fork).
//! For each robot the supervisor asks for, it forks, and the child — its log on stdout
//! and stderr, `/dev/null` on stdin, every other descriptor closed, signal handlers back
//! to their defaults — runs [`crate::process::run`] exactly as an exec'd robot does: it
//! opens its own ports, enters its own box ([`crate::sandbox`]) and only then builds its
//! controller. A forked robot is in the run's cgroup (it inherits the server's), dies
//! with the server (`PR_SET_PDEATHSIG`, as the server dies with the supervisor), and its
//! exit status goes to the supervisor.
//!
//! The protocol, on the server's stdin, a `SOCK_SEQPACKET` socket (one message each):
//!
//! - supervisor → server: `spawn <`[`Request`]` as JSON>`, with the robot's log
//!   descriptor attached (`SCM_RIGHTS`; none: its output goes nowhere);
//! - server → supervisor: `ready` once, then `spawned <id> <pid>` or `failed <id> <why>`
//!   for each request in order, and `exited <pid> <wait status>` as it reaps a robot.
//!
//! It ends when the socket closes or the supervisor is gone: it then kills and reaps the
//! robots left.

use crate::process::run;
use crate::{Builder, ControllerConfig, Readable};
use nix::sys::socket::{recvmsg, send, ControlMessageOwned, MsgFlags};
use shared::timeline::TraceOut;
use std::io::IoSliceMut;
use std::os::fd::{AsFd, AsRawFd, FromRawFd, OwnedFd, RawFd};
use std::sync::atomic::{AtomicBool, Ordering};

/// One robot the supervisor asks for: what an exec'd robot gets on its command line.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Request {
    /// Its configuration (`--config`).
    pub config: ControllerConfig,
    /// Its timeline, when the run is traced (`--trace`, `--trace-cap`).
    pub trace: Option<TraceOut>,
}

/// What the server makes robots of: the binary's name, the run, its controllers.
pub struct Robot {
    /// The binary's name, for the robots' messages.
    pub name: &'static str,
    /// The run's iceoryx2 prefix.
    pub prefix: String,
    /// The controllers.
    pub build: Builder,
    /// What a controller may read in its box.
    pub readable: Readable,
}

/// The largest request (a configuration is a few hundred bytes; a Python path more).
const MAX_REQUEST: usize = 1 << 16;
/// How long one wait for a request lasts before the server looks at its parent, ms (a
/// robot's end interrupts it at once, through SIGCHLD).
const WAKE_BOUND_MS: u16 = 200;

/// Set by SIGCHLD; the handler's only job is to interrupt the wait.
static CHILD_ENDED: AtomicBool = AtomicBool::new(false);

extern "C" fn on_sigchld(_: libc::c_int) {
    CHILD_ENDED.store(true, Ordering::Relaxed);
}

/// Serves robots on stdin until it closes; the exit code (0, or 1 on a broken socket).
pub fn serve(robot: &Robot, parent: Option<u32>) -> u8 {
    // SAFETY: fd 0 is the socket the supervisor handed us, ours for good.
    let socket = unsafe { OwnedFd::from_raw_fd(0) };
    let me = std::process::id();
    // No SA_RESTART: a robot's end interrupts `poll`, so its report goes out at once.
    let action = nix::sys::signal::SigAction::new(
        nix::sys::signal::SigHandler::Handler(on_sigchld),
        nix::sys::signal::SaFlags::SA_NOCLDSTOP,
        nix::sys::signal::SigSet::empty(),
    );
    // SAFETY: the handler only stores to an atomic.
    if unsafe { nix::sys::signal::sigaction(nix::sys::signal::Signal::SIGCHLD, &action) }.is_err() {
        return 1;
    }
    // Once here, not once per robot: the box's shared part (every robot inherits it),
    // and the CPU's features, which the standard library probes on first use (each probe
    // traps to the hypervisor in a VM).
    if let Err(e) =
        crate::sandbox::enter_shared().and_then(|()| crate::sandbox::compile_own_filters())
    {
        eprintln!("{}: fork server: cannot enter the box: {e}", robot.name);
        return 1;
    }
    #[cfg(target_arch = "x86_64")]
    let _ = std::arch::is_x86_feature_detected!("avx2");
    if say(&socket, "ready").is_err() {
        return 1;
    }
    let mut children: std::collections::HashSet<u32> = std::collections::HashSet::new();
    let mut buf = vec![0u8; MAX_REQUEST];
    let code = loop {
        // Only after a SIGCHLD: each wait scans every child (10,000 in a big fleet).
        if CHILD_ENDED.swap(false, Ordering::Relaxed) {
            reap(&socket, &mut children);
        }
        if parent.is_some_and(|p| nix::unistd::getppid().as_raw() as u32 != p) {
            break 0;
        }
        match next_request(&socket, &mut buf) {
            Ok(None) => continue,
            Ok(Some((text, log))) => {
                let line = match spawn(robot, me, &text, log) {
                    (id, Ok(pid)) => {
                        children.insert(pid);
                        format!("spawned {id} {pid}")
                    }
                    (id, Err(why)) => format!("failed {id} {why}"),
                };
                if say(&socket, &line).is_err() {
                    break 1;
                }
            }
            // The supervisor closed its end: the run is over.
            Err(None) => break 0,
            Err(Some(e)) => {
                eprintln!("{}: fork server: {e}", robot.name);
                break 1;
            }
        }
    };
    for &pid in &children {
        let _ = nix::sys::signal::kill(
            nix::unistd::Pid::from_raw(pid as i32),
            nix::sys::signal::Signal::SIGKILL,
        );
    }
    for _ in &children {
        let mut status = 0;
        // SAFETY: a plain blocking wait for any child.
        if unsafe { libc::waitpid(-1, &mut status, 0) } <= 0 {
            break;
        }
    }
    code
}

/// Sends one message, again when a robot's end (SIGCHLD, no `SA_RESTART`) interrupts
/// a send that waits for room: 1,000 robots ending at once fill the socket, and a report
/// dropped on `EINTR` left the supervisor waiting 4 s for a robot already gone.
fn say(socket: &OwnedFd, line: &str) -> nix::Result<usize> {
    loop {
        match send(socket.as_raw_fd(), line.as_bytes(), MsgFlags::MSG_NOSIGNAL) {
            Err(nix::Error::EINTR) => continue,
            r => return r,
        }
    }
}

/// Reports every robot that ended since the last look.
fn reap(socket: &OwnedFd, children: &mut std::collections::HashSet<u32>) {
    loop {
        let mut status = 0;
        // SAFETY: a non-blocking wait for any child; `status` is ours.
        let pid = unsafe { libc::waitpid(-1, &mut status, libc::WNOHANG) };
        if pid <= 0 {
            return;
        }
        children.remove(&(pid as u32));
        let _ = say(socket, &format!("exited {pid} {status}"));
    }
}

/// The next request within [`WAKE_BOUND_MS`]: `Ok(None)` if none came (or a robot
/// ended), `Err(None)` when the socket closed.
fn next_request(
    socket: &OwnedFd,
    buf: &mut [u8],
) -> Result<Option<(String, Option<OwnedFd>)>, Option<nix::Error>> {
    let mut fds = [nix::poll::PollFd::new(
        socket.as_fd(),
        nix::poll::PollFlags::POLLIN,
    )];
    match nix::poll::poll(&mut fds, nix::poll::PollTimeout::from(WAKE_BOUND_MS)) {
        Ok(0) | Err(nix::Error::EINTR) => return Ok(None),
        Ok(_) => {}
        Err(e) => return Err(Some(e)),
    }
    let mut space = nix::cmsg_space!([RawFd; 1]);
    let mut iov = [IoSliceMut::new(buf)];
    let msg = match recvmsg::<()>(
        socket.as_raw_fd(),
        &mut iov,
        Some(&mut space),
        MsgFlags::MSG_CMSG_CLOEXEC,
    ) {
        Ok(m) => m,
        Err(nix::Error::EINTR) => return Ok(None),
        Err(e) => return Err(Some(e)),
    };
    let mut log = None;
    for c in msg.cmsgs().map_err(Some)? {
        if let ControlMessageOwned::ScmRights(fds) = c {
            for fd in fds {
                // SAFETY: the kernel just gave us this descriptor; we own it.
                let fd = unsafe { OwnedFd::from_raw_fd(fd) };
                log.get_or_insert(fd);
            }
        }
    }
    let n = msg.bytes;
    if n == 0 {
        return Err(None);
    }
    let text = String::from_utf8_lossy(&iov[0][..n]).into_owned();
    Ok(Some((text, log)))
}

/// Forks the robot `text` asks for (`spawn <json>`): its id and pid, or why not.
fn spawn(robot: &Robot, me: u32, text: &str, log: Option<OwnedFd>) -> (u32, Result<u32, String>) {
    let Some(json) = text.strip_prefix("spawn ") else {
        return (u32::MAX, Err(format!("not a request: {text:.40}")));
    };
    let req: Request = match serde_json::from_str(json) {
        Ok(c) => c,
        Err(e) => return (u32::MAX, Err(format!("invalid request: {e}"))),
    };
    let id = req.config.id;
    // SAFETY: this process has one thread (nothing here starts any), so the child may
    // run anything; it ends with `exit` and never returns here.
    match unsafe { nix::unistd::fork() } {
        // The log descriptor is the child's now; ours closes here.
        Ok(nix::unistd::ForkResult::Parent { child }) => (id, Ok(child.as_raw() as u32)),
        Ok(nix::unistd::ForkResult::Child) => {
            let code = become_robot(robot, me, &req, log);
            std::process::exit(i32::from(code));
        }
        Err(e) => (id, Err(format!("fork: {e}"))),
    }
}

/// In a fresh child of the server: its log on stdout and stderr, nothing else of the
/// server's open, the server's SIGCHLD handler gone, dying with the server, named
/// `robot-<id>`; then the robot, as an exec'd one runs.
fn become_robot(robot: &Robot, server: u32, req: &Request, log: Option<OwnedFd>) -> u8 {
    // SAFETY: plain descriptor and signal calls on what this process owns.
    unsafe {
        libc::signal(libc::SIGCHLD, libc::SIG_DFL);
        let null = libc::open(c"/dev/null".as_ptr(), libc::O_RDWR);
        let out = log.as_ref().map_or(null, AsRawFd::as_raw_fd);
        // stdin was the server's socket: a robot must not be able to talk on it.
        libc::dup2(null, 0);
        libc::dup2(out, 1);
        libc::dup2(out, 2);
        // The log's own descriptor, anything else: none is the robot's.
        libc::syscall(libc::SYS_close_range, 3u32, u32::MAX, 0u32);
    }
    // Closed above already.
    std::mem::forget(log);
    let cfg = &req.config;
    // As `ps` and the tests see it (an exec'd robot shows its `--config`).
    let _ = nix::sys::prctl::set_name(
        &std::ffi::CString::new(format!("robot-{}", cfg.id)).unwrap_or_default(),
    );
    if nix::sys::prctl::set_pdeathsig(nix::sys::signal::Signal::SIGKILL).is_err()
        || nix::unistd::getppid().as_raw() as u32 != server
    {
        return 3;
    }
    let r = run(
        robot.name,
        &robot.prefix,
        cfg,
        Some(server),
        req.trace.as_ref(),
        robot.build,
        robot.readable,
    );
    crate::process::exit_code(robot.name, cfg, r)
}
