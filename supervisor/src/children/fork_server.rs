//! The supervisor's side of a run's fork server (`robot_agent::fork_server`): robots
//! started by forking one loaded `robot-agent` instead of one `exec` each.
//!
//! The server is a child of the run like any robot ([`child_command`], in the run's
//! group, dying with the supervisor); its robots are its children, so their exit
//! statuses come back over its socket: a reader thread keeps them ([`Exits`], which a
//! forked robot's [`Tracked`] reads) and raises SIGCHLD in this process, so the run's
//! loop looks at once, as for a child of its own.

use crate::children::logs::RobotLogs;
use crate::children::process::{child_command, log_of, reap_all, Exits, RunGroup, Tracked};
use anyhow::{bail, Context, Result};
use nix::sys::socket::{
    recv, sendmsg, socketpair, AddressFamily, ControlMessage, MsgFlags, SockFlag, SockType,
};
use robot_agent::fork_server::Request;
use shared::controller_config::ControllerConfig;
use shared::timeline::TraceOut;
use std::io::IoSlice;
use std::os::fd::{AsRawFd, OwnedFd};
use std::os::unix::process::ExitStatusExt;
use std::path::Path;
use std::process::{ExitStatus, Stdio};
use std::sync::{mpsc, Arc};
use std::time::Duration;

/// How long the server may take to say `ready` (a loaded machine takes seconds).
const READY_TIMEOUT: Duration = Duration::from_secs(60);
/// How long one spawn's answer may take.
const SPAWN_TIMEOUT: Duration = Duration::from_secs(60);

/// A running fork server.
pub struct ForkServer {
    /// The server process (a child of ours).
    pub process: Tracked,
    socket: OwnedFd,
    answers: mpsc::Receiver<String>,
    exits: Arc<Exits>,
    reader: Option<std::thread::JoinHandle<()>>,
    /// Whether it said `ready` (once asked).
    ready: Option<bool>,
}

impl std::fmt::Debug for ForkServer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ForkServer")
            .field("pid", &self.process.pid())
            .finish_non_exhaustive()
    }
}

/// Whether a run of `s` wants a fork server for robots `ids`: `spawn = "fork"` and one of
/// them is [`forkable`].
pub fn wanted(s: &shared::scenario::Scenario, mut ids: impl Iterator<Item = u32>) -> bool {
    s.spawn == shared::scenario::Spawn::Fork
        && ids.any(|i| forkable(&ControllerConfig::for_robot(s, i)))
}

/// Whether robot `cfg` is forked: a Rust controller (an interpreter is not forked, so
/// Python robots are exec'd).
pub fn forkable(cfg: &ControllerConfig) -> bool {
    cfg.algorithm.python().is_none()
}

/// What the server is asked for robot `cfg`: its configuration, its timeline (`trace`)
/// and its log, for [`ForkServer::spawn`].
pub fn ask(
    cfg: &ControllerConfig,
    trace: Option<TraceOut>,
    logs: Option<&RobotLogs>,
) -> Result<(Request, Option<OwnedFd>)> {
    let req = Request {
        config: cfg.clone(),
        trace,
    };
    Ok((req, log_of(cfg.id, logs)?))
}

/// The fork server in `slot` if it serves; one that cannot (a robot binary not built on
/// `robot_agent::cli`) is closed and dropped, once, with a warning naming `bin`.
pub fn serving<'a>(slot: &'a mut Option<ForkServer>, bin: &Path) -> Option<&'a ForkServer> {
    if slot.as_mut()?.ready() {
        return slot.as_ref();
    }
    tracing::warn!(
        "{} cannot serve as a fork server: one exec per robot",
        bin.display()
    );
    if let Some(mut gone) = slot.take() {
        gone.close();
    }
    None
}

impl ForkServer {
    /// Starts `bin --fork-server` for the run with `prefix`, in `group`, its own output
    /// to `log` (nowhere without one). It loads while the caller goes on; [`Self::ready`]
    /// says whether it can serve.
    pub fn start(bin: &Path, prefix: &str, group: &RunGroup, log: Option<&Path>) -> Result<Self> {
        let (ours, theirs) = socketpair(
            AddressFamily::Unix,
            SockType::SeqPacket,
            None,
            SockFlag::SOCK_CLOEXEC,
        )
        .context("fork server socket")?;
        let mut c = child_command(bin, prefix);
        c.arg("--fork-server").stdin(Stdio::from(theirs));
        match log {
            Some(p) => {
                let f = std::fs::OpenOptions::new()
                    .create(true)
                    .append(true)
                    .open(p)
                    .with_context(|| format!("{}", p.display()))?;
                c.stdout(Stdio::from(f.try_clone()?)).stderr(Stdio::from(f));
            }
            None => {
                c.stdout(Stdio::null()).stderr(Stdio::null());
            }
        }
        group.enrol(&mut c);
        let child = c
            .spawn()
            .with_context(|| format!("starting the fork server {}", bin.display()))?;
        let exits = Arc::new(Exits::default());
        let (tx, answers) = mpsc::channel();
        let reader = {
            let fd = ours.try_clone()?;
            let exits = Arc::clone(&exits);
            std::thread::Builder::new()
                .name("fork-server".into())
                .spawn(move || read_reports(&fd, &tx, &exits))?
        };
        Ok(Self {
            process: Tracked::new(child),
            socket: ours,
            answers,
            exits,
            reader: Some(reader),
            ready: None,
        })
    }

    /// Whether the server said it is ready (waits for it the first time): a binary not
    /// built on `robot_agent::cli` refuses `--fork-server` and exits instead.
    pub fn ready(&mut self) -> bool {
        *self.ready.get_or_insert_with(
            || matches!(self.answers.recv_timeout(READY_TIMEOUT), Ok(l) if l == "ready"),
        )
    }

    /// The exit statuses of the server's robots.
    pub fn exits(&self) -> Arc<Exits> {
        Arc::clone(&self.exits)
    }

    /// Asks for every robot of `robots` (its request and log descriptor), one after the
    /// other without waiting, then takes the answers: each robot's pid, in order. Each
    /// log descriptor is made only when its request goes out and closed right after, so a
    /// fleet of 10,000 never holds them all (the hard limit is 20,000).
    pub fn spawn(
        &self,
        robots: impl IntoIterator<Item = Result<(Request, Option<OwnedFd>)>>,
    ) -> Result<Vec<u32>> {
        let mut n = 0;
        for robot in robots {
            let (req, log) = robot?;
            n += 1;
            let text = format!("spawn {}", serde_json::to_string(&req)?);
            let iov = [IoSlice::new(text.as_bytes())];
            let fds: Vec<i32> = log.iter().map(AsRawFd::as_raw_fd).collect();
            let cmsg: Vec<ControlMessage> = if fds.is_empty() {
                vec![]
            } else {
                vec![ControlMessage::ScmRights(&fds)]
            };
            loop {
                match sendmsg::<()>(
                    self.socket.as_raw_fd(),
                    &iov,
                    &cmsg,
                    MsgFlags::MSG_NOSIGNAL,
                    None,
                ) {
                    Err(nix::Error::EINTR) => continue,
                    r => {
                        r.with_context(|| {
                            format!("asking the fork server for robot {}", req.config.id)
                        })?;
                        break;
                    }
                }
            }
            // Sent: the server holds its own copy now.
            drop(log);
        }
        let mut pids = Vec::with_capacity(n);
        for _ in 0..n {
            let answer = self
                .answers
                .recv_timeout(SPAWN_TIMEOUT)
                .map_err(|_| anyhow::anyhow!("the fork server did not answer"))?;
            let mut w = answer.split_whitespace();
            match (w.next(), w.next(), w.next()) {
                (Some("spawned"), Some(_), Some(pid)) => {
                    pids.push(pid.parse().context("fork server's pid")?)
                }
                _ => bail!("the fork server: {answer}"),
            }
        }
        Ok(pids)
    }

    /// Ends the server (closing its socket ends it; it kills what is left of its robots)
    /// and reaps it.
    pub fn close(&mut self) {
        let _ =
            nix::sys::socket::shutdown(self.socket.as_raw_fd(), nix::sys::socket::Shutdown::Both);
        reap_all(
            std::slice::from_mut(&mut self.process),
            Duration::from_secs(2),
        );
        if let Some(r) = self.reader.take() {
            let _ = r.join();
        }
        self.exits.close();
    }
}

impl Drop for ForkServer {
    fn drop(&mut self) {
        self.close();
    }
}

/// The server's messages: answers to spawns to `answers`, exits into `exits` (and a
/// SIGCHLD to this process, which the run's loop waits on), until the socket closes.
fn read_reports(fd: &OwnedFd, answers: &mpsc::Sender<String>, exits: &Exits) {
    let mut buf = [0u8; 4096];
    let wake = || {
        let _ = nix::sys::signal::kill(nix::unistd::Pid::this(), nix::sys::signal::SIGCHLD);
    };
    loop {
        let n = match recv(fd.as_raw_fd(), &mut buf, MsgFlags::empty()) {
            Ok(0) => break,
            Ok(n) => n,
            Err(nix::Error::EINTR) => continue,
            Err(_) => break,
        };
        let line = String::from_utf8_lossy(&buf[..n]).into_owned();
        let mut w = line.split_whitespace();
        let kind = w.next();
        if kind == Some("exited") {
            let pid = w.next().and_then(|p| p.parse::<u32>().ok());
            let status = w.next().and_then(|s| s.parse::<i32>().ok());
            if let (Some(pid), Some(status)) = (pid, status) {
                exits.record(pid, ExitStatus::from_raw(status));
                wake();
            }
            continue;
        }
        // The server reports a pid's end before it can fork a new robot under it, so
        // an end recorded before this answer is an earlier robot's.
        if kind == Some("spawned") {
            if let Some(pid) = w.nth(1).and_then(|p| p.parse::<u32>().ok()) {
                exits.forget(pid);
            }
        }
        // Nobody listens any more: the reports still count.
        let _ = answers.send(line);
    }
    // Gone: its robots died with it.
    exits.close();
    wake();
}
