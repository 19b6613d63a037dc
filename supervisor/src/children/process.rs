//! Starting, watching and reaping the run's processes.
//!
//! Children are put in their own process group, so a Ctrl-C in the terminal reaches
//! only the supervisor, which then tears the run down in order. Each child also asks the
//! kernel to signal it when the supervisor dies (`PR_SET_PDEATHSIG`): robots get SIGKILL,
//! the medium SIGTERM so that it can remove the run's files. Every child is reaped.
//!
//! Every child also joins the run's [`RunGroup`] before it runs a line of its own: the
//! run's cgroup where one can be made (see `radio_medium::run_group`), so that whatever a
//! robot starts dies with the run; elsewhere the supervisor is a child subreaper, so
//! that such processes become its children and are ended with the run. A robot is
//! started by [`robot_command`], the one place that says how (the host agent's robots
//! too): its box is its own business (it enters it at start-up), its output goes to its
//! log ([`crate::children::logs`]).

use crate::children::logs::RobotLogs;
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use radio_medium::run_group::RunCgroup;
use shared::controller_config::ControllerConfig;
use std::os::fd::{AsRawFd, OwnedFd};
use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// A command for a child of the run: own process group, parent pid passed along.
pub fn child_command(bin: &Path, prefix: &str) -> Command {
    let mut c = Command::new(bin);
    c.arg("--prefix")
        .arg(prefix)
        .arg("--parent-pid")
        .arg(std::process::id().to_string());
    c.process_group(0);
    c.stdin(Stdio::null());
    c
}

/// A command for robot `cfg.id` of the run with `prefix`, binary `bin`: in the run's
/// group, its output to its log in `logs` (to nothing without one).
pub fn robot_command(
    bin: &Path,
    prefix: &str,
    cfg: &ControllerConfig,
    group: &RunGroup,
    logs: Option<&RobotLogs>,
) -> anyhow::Result<Command> {
    let mut c = child_command(bin, prefix);
    c.arg("--config").arg(serde_json::to_string(cfg)?);
    match log_of(cfg.id, logs)? {
        Some(out) => {
            c.stdout(Stdio::from(out.try_clone()?))
                .stderr(Stdio::from(out));
        }
        None => {
            c.stdout(Stdio::null()).stderr(Stdio::null());
        }
    }
    if let Some(logs) = logs {
        c.arg("--log-dir").arg(logs.dir());
    }
    group.enrol(&mut c);
    Ok(c)
}

/// Gives the robot command `c` its trace file, when it has one.
pub fn trace_args(c: &mut Command, trace: Option<&shared::timeline::TraceOut>) {
    if let Some(t) = trace {
        c.arg("--trace")
            .arg(&t.path)
            .arg("--trace-cap")
            .arg(t.cap.to_string());
    }
}

/// Where robot `id`'s output goes: its log pipe, or (past this process's descriptors, a
/// fleet near the hard limit) straight to its file, unbounded; nowhere without logs.
pub fn log_of(id: u32, logs: Option<&RobotLogs>) -> anyhow::Result<Option<OwnedFd>> {
    let Some(logs) = logs else { return Ok(None) };
    Ok(Some(match logs.pipe_for(id) {
        Ok(p) => p,
        Err(e) => {
            tracing::warn!(robot = id, "no log pipe ({e}): output unbounded");
            std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(crate::children::logs::log_path(logs.dir(), id))?
                .into()
        }
    }))
}

/// What every process of a run belongs to, so that they all end together.
#[derive(Debug)]
pub struct RunGroup {
    /// The run's prefix, in every child's environment (as [`RUN_ENV`]): how the orphans
    /// of this run are told from another's without a cgroup.
    prefix: String,
    /// The run's cgroup and its `cgroup.procs`, open for the children to join.
    cgroup: Option<(RunCgroup, std::fs::File)>,
    /// Why there is none.
    pub fallback: Option<String>,
}

impl RunGroup {
    /// The group of the run with `prefix`: its cgroup, or else the supervisor becomes a
    /// child subreaper (what a child starts becomes ours when the child dies).
    pub fn create(prefix: &str) -> Self {
        let made = RunCgroup::create(prefix).and_then(|g| {
            let procs = g
                .procs()
                .map_err(|e| format!("{}: {e}", g.path().display()));
            match procs {
                Ok(p) => Ok((g, p)),
                Err(e) => {
                    g.remove();
                    Err(e)
                }
            }
        });
        match made {
            Ok(g) => Self {
                prefix: prefix.into(),
                cgroup: Some(g),
                fallback: None,
            },
            Err(why) => {
                tracing::info!("no cgroup for the run ({why}): process groups and a subreaper");
                let _ = nix::sys::prctl::set_child_subreaper(true);
                Self {
                    prefix: prefix.into(),
                    cgroup: None,
                    fallback: Some(why),
                }
            }
        }
    }

    /// The run's cgroup, if it has one.
    pub fn cgroup(&self) -> Option<&RunCgroup> {
        self.cgroup.as_ref().map(|(g, _)| g)
    }

    /// Makes `c`'s process join the group before it runs (and tells it the cgroup).
    pub fn enrol(&self, c: &mut Command) {
        c.env(RUN_ENV, &self.prefix);
        let Some((g, procs)) = &self.cgroup else {
            return;
        };
        c.env(radio_medium::run_group::ENV, g.path());
        let fd = procs.as_raw_fd();
        // SAFETY: between fork and exec only `write(2)` runs, on a descriptor this process
        // holds open for the whole run.
        unsafe {
            c.pre_exec(move || {
                let procs = std::os::fd::BorrowedFd::borrow_raw(fd);
                nix::unistd::write(procs, b"0")
                    .map(|_| ())
                    .map_err(std::io::Error::from)
            });
        }
    }

    /// Ends every process left in the group: `cgroup.kill` and the cgroup removed; without
    /// one, the orphans that came to us (SIGKILLed and reaped).
    pub fn end(&self) {
        match self.cgroup() {
            Some(g) => {
                g.remove();
            }
            None => reap_orphans(&self.prefix),
        }
    }
}

impl Drop for RunGroup {
    /// A run that failed before its teardown leaves no cgroup either.
    fn drop(&mut self) {
        if let Some(g) = self.cgroup() {
            g.remove();
        }
    }
}

/// The variable naming the run in the environment of each of its processes.
pub const RUN_ENV: &str = "SWARM_RUN";

/// Kills and reaps this process's children of run `prefix` (by their environment) that
/// no [`Tracked`] holds any more: once every tracked child is reaped, only orphans of
/// the run's children can be left.
fn reap_orphans(prefix: &str) {
    let mark = format!("{RUN_ENV}={prefix}");
    let children = std::fs::read_dir("/proc/self/task")
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|t| std::fs::read_to_string(t.path().join("children")).ok())
        .flat_map(|t| {
            t.split_whitespace()
                .filter_map(|p| p.parse::<i32>().ok())
                .collect::<Vec<_>>()
        });
    let of_run = |pid: i32| {
        std::fs::read(format!("/proc/{pid}/environ"))
            .is_ok_and(|e| e.split(|&b| b == 0).any(|v| v == mark.as_bytes()))
    };
    for pid in children.filter(|&p| of_run(p)) {
        let pid = Pid::from_raw(pid);
        let _ = kill(pid, Signal::SIGKILL);
        let _ = nix::sys::wait::waitpid(pid, None);
    }
}

/// A process of the run and its last known status: a child of ours, or a robot of the
/// run's fork server (its status comes from the server's reports).
#[derive(Debug)]
pub struct Tracked {
    of: Of,
    /// Its exit status once reaped.
    pub status: Option<ExitStatus>,
}

#[derive(Debug)]
enum Of {
    Child(Child),
    Forked(u32, std::sync::Arc<Exits>),
}

impl Tracked {
    /// Tracks a spawned child.
    pub fn new(child: Child) -> Self {
        Self {
            of: Of::Child(child),
            status: None,
        }
    }

    /// Tracks robot `pid` of the fork server whose reports go to `exits`.
    pub fn forked(pid: u32, exits: std::sync::Arc<Exits>) -> Self {
        Self {
            of: Of::Forked(pid, exits),
            status: None,
        }
    }

    /// Reaps the child if it has exited (a forked robot: whether its server reported
    /// it); returns true if it is gone.
    pub fn poll(&mut self) -> bool {
        if self.status.is_none() {
            self.status = match &mut self.of {
                Of::Child(c) => c.try_wait().ok().flatten(),
                Of::Forked(pid, exits) => exits.of(*pid),
            };
        }
        self.status.is_some()
    }

    /// Sends a signal unless the process is known to be gone (a reaped pid may be reused;
    /// a forked robot's pid is reaped by its server, which reports it at once).
    pub fn signal(&mut self, sig: Signal) {
        if !self.poll() {
            let _ = kill(Pid::from_raw(self.pid() as i32), sig);
        }
    }

    /// The pid.
    pub fn pid(&self) -> u32 {
        match &self.of {
            Of::Child(c) => c.id(),
            Of::Forked(pid, _) => *pid,
        }
    }

    /// Waits until it is gone (a forked robot: up to `bound` for its server's report).
    fn wait(&mut self, bound: Duration) {
        match &mut self.of {
            Of::Child(c) => {
                if let Ok(s) = c.wait() {
                    self.status = Some(s);
                }
            }
            Of::Forked(pid, exits) => self.status = exits.wait(*pid, bound),
        }
    }
}

/// Exit statuses of a fork server's robots, by pid, as the server reports them; once
/// the server is gone, every robot not reported counts as killed (it died with the
/// server: `PR_SET_PDEATHSIG`).
#[derive(Debug, Default)]
pub struct Exits {
    ended: std::sync::Mutex<Ended>,
    changed: std::sync::Condvar,
}

#[derive(Debug, Default)]
struct Ended {
    by_pid: std::collections::HashMap<u32, ExitStatus>,
    server_gone: bool,
}

impl Ended {
    fn of(&self, pid: u32) -> Option<ExitStatus> {
        use std::os::unix::process::ExitStatusExt;
        self.by_pid.get(&pid).copied().or_else(|| {
            self.server_gone
                .then(|| ExitStatus::from_raw(Signal::SIGKILL as i32))
        })
    }
}

impl Exits {
    fn lock(&self) -> std::sync::MutexGuard<'_, Ended> {
        self.ended.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Robot `pid`'s status, once it ended.
    pub fn of(&self, pid: u32) -> Option<ExitStatus> {
        self.lock().of(pid)
    }

    /// Robot `pid`'s status, waiting up to `bound` for it.
    pub fn wait(&self, pid: u32, bound: Duration) -> Option<ExitStatus> {
        let g = self.lock();
        let (g, _) = self
            .changed
            .wait_timeout_while(g, bound, |e| e.of(pid).is_none())
            .unwrap_or_else(|e| e.into_inner());
        g.of(pid)
    }

    /// Robot `pid` ended with `status`.
    pub fn record(&self, pid: u32, status: ExitStatus) {
        self.lock().by_pid.insert(pid, status);
        self.changed.notify_all();
    }

    /// Pid `pid` is a new robot's: an earlier robot's end under the same pid (the kernel
    /// reuses pids) is not its.
    pub fn forget(&self, pid: u32) {
        self.lock().by_pid.remove(&pid);
    }

    /// The server is gone.
    pub fn close(&self) {
        self.lock().server_gone = true;
        self.changed.notify_all();
    }
}

/// User + system CPU seconds of `who`: this process, or its children reaped so far.
pub fn cpu_seconds(who: nix::sys::resource::UsageWho) -> nix::Result<f64> {
    let u = nix::sys::resource::getrusage(who)?;
    let s = |t: nix::sys::time::TimeVal| t.tv_sec() as f64 + t.tv_usec() as f64 * 1e-6;
    Ok(s(u.user_time()) + s(u.system_time()))
}

/// Waits up to `grace` for every child to exit, then SIGKILLs the rest and reaps them.
pub fn reap_all(children: &mut [Tracked], grace: Duration) {
    let start = Instant::now();
    while children.iter_mut().any(|c| !c.poll()) && start.elapsed() < grace {
        std::thread::sleep(Duration::from_millis(5));
    }
    for c in children.iter_mut() {
        if !c.poll() {
            c.signal(Signal::SIGKILL);
        }
    }
    // A forked robot's end is reported by its server: together, not one bound each.
    let t0 = Instant::now();
    for c in children.iter_mut() {
        if !c.poll() {
            c.wait(Duration::from_secs(2).saturating_sub(t0.elapsed()));
        }
    }
}
