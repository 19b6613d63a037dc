//! Starting, watching and reaping the run's processes.
//!
//! Children are put in their own process group, so a Ctrl-C in the terminal reaches
//! only the supervisor, which then tears the run down in order. Each child also asks the
//! kernel to signal it when the supervisor dies (`PR_SET_PDEATHSIG`): robots get SIGKILL,
//! the medium SIGTERM so that it can remove the run's files. Every child is reaped.

use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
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

/// A child process and its last known status.
#[derive(Debug)]
pub struct Tracked {
    /// The child.
    pub child: Child,
    /// Its exit status once reaped.
    pub status: Option<ExitStatus>,
}

impl Tracked {
    /// Tracks a spawned child.
    pub fn new(child: Child) -> Self {
        Self {
            child,
            status: None,
        }
    }

    /// Reaps the child if it has exited; returns true if it is gone.
    pub fn poll(&mut self) -> bool {
        if self.status.is_none() {
            if let Ok(Some(s)) = self.child.try_wait() {
                self.status = Some(s);
            }
        }
        self.status.is_some()
    }

    /// Sends a signal unless the child has been reaped (a reaped pid may be reused).
    pub fn signal(&mut self, sig: Signal) {
        if !self.poll() {
            let _ = kill(Pid::from_raw(self.child.id() as i32), sig);
        }
    }

    /// The pid.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }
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
            if let Ok(s) = c.child.wait() {
                c.status = Some(s);
            }
        }
    }
}
