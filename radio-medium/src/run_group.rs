//! The run's cgroup: every process of a run, and whatever they start, in one cgroup v2
//! that `cgroup.kill` ends at once.
//!
//! The supervisor makes `<cgroup v2 mount><its own cgroup>/<run prefix>` (the mount is
//! read from `/proc/self/mountinfo`: `/sys/fs/cgroup` on a pure v2 machine,
//! `/sys/fs/cgroup/unified` on a hybrid one) and each child joins it between `fork` and
//! `exec`, so a process a controller forks, even one that calls `setsid` and ignores
//! SIGTERM, is in it too. The run ends with `cgroup.kill`; a medium that outlives its
//! supervisor (SIGKILLed) leaves the cgroup and kills it before it removes the run's
//! files; the next run kills and removes any cgroup of a run nobody holds (its owner lock
//! free), then that run's files. Where no cgroup
//! can be made (no v2 mount, no right to write one), the supervisor falls back to one
//! process group for the run and becomes a child subreaper (see the supervisor's
//! `children::process`).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// The environment variable that names the run's cgroup to the medium.
pub const ENV: &str = "SWARM_RUN_CGROUP";

/// One run's cgroup.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunCgroup {
    path: PathBuf,
}

/// The mount point of the cgroup v2 hierarchy, from `mountinfo` text.
fn v2_mount(mountinfo: &str) -> Option<PathBuf> {
    mountinfo.lines().find_map(|l| {
        let (left, right) = l.split_once(" - ")?;
        (right.split_whitespace().next()? == "cgroup2")
            .then(|| left.split_whitespace().nth(4).map(PathBuf::from))?
    })
}

/// This process's cgroup v2 path (`0::<path>` in `/proc/self/cgroup`).
fn own_v2_path(cgroup: &str) -> Option<String> {
    cgroup
        .lines()
        .find_map(|l| l.strip_prefix("0::"))
        .map(str::to_string)
}

/// The folder this process's run cgroups go in: its own cgroup v2.
fn parent_dir() -> Result<PathBuf, String> {
    let info = std::fs::read_to_string("/proc/self/mountinfo")
        .map_err(|e| format!("/proc/self/mountinfo: {e}"))?;
    let mount = v2_mount(&info).ok_or("no cgroup v2 hierarchy is mounted")?;
    let own = std::fs::read_to_string("/proc/self/cgroup")
        .ok()
        .and_then(|t| own_v2_path(&t))
        .ok_or("this process is in no cgroup v2")?;
    Ok(mount.join(own.trim_start_matches('/')))
}

impl RunCgroup {
    /// Makes the cgroup of the run with `prefix`, or says why it cannot.
    pub fn create(prefix: &str) -> Result<Self, String> {
        let dir = parent_dir()?;
        sweep_stale(&dir);
        let path = dir.join(prefix.trim_end_matches('_'));
        std::fs::create_dir(&path).map_err(|e| format!("{}: {e}", path.display()))?;
        Ok(Self { path })
    }

    /// The cgroup the supervisor named in [`ENV`], if it exists.
    pub fn from_env() -> Option<Self> {
        let path = PathBuf::from(std::env::var_os(ENV)?);
        path.join("cgroup.procs").exists().then_some(Self { path })
    }

    /// Its folder.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Its `cgroup.procs`, opened for writing (close-on-exec): writing `0` to it moves the
    /// writer in, which a child does between `fork` and `exec`.
    pub fn procs(&self) -> std::io::Result<std::fs::File> {
        std::fs::OpenOptions::new()
            .write(true)
            .open(self.path.join("cgroup.procs"))
    }

    /// Moves this process out of the run's cgroup (into the one above), so that it can
    /// end the run without ending itself.
    pub fn leave(&self) -> std::io::Result<()> {
        let parent = self.path.parent().unwrap_or(Path::new("/"));
        std::fs::OpenOptions::new()
            .write(true)
            .open(parent.join("cgroup.procs"))?
            .write_all(std::process::id().to_string().as_bytes())
    }

    /// Whether a process is still in it.
    pub fn populated(&self) -> bool {
        std::fs::read_to_string(self.path.join("cgroup.events")).map_or_else(
            |_| self.pids().next().is_some(),
            |t| t.lines().any(|l| l == "populated 1"),
        )
    }

    fn pids(&self) -> impl Iterator<Item = i32> {
        std::fs::read_to_string(self.path.join("cgroup.procs"))
            .unwrap_or_default()
            .lines()
            .filter_map(|l| l.trim().parse().ok())
            .collect::<Vec<i32>>()
            .into_iter()
    }

    /// Kills every process in it (`cgroup.kill`; SIGKILL to each where the kernel has no
    /// `cgroup.kill`) and waits up to `limit` for it to empty; whether it did.
    pub fn kill(&self, limit: Duration) -> bool {
        let killed = std::fs::OpenOptions::new()
            .write(true)
            .open(self.path.join("cgroup.kill"))
            .and_then(|mut f| f.write_all(b"1"));
        let start = Instant::now();
        while self.populated() {
            if killed.is_err() {
                sigkill_each(self.pids());
            }
            if start.elapsed() > limit {
                return false;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        true
    }

    /// Kills every process in it but this one (SIGKILL, pid by pid, until none is left or
    /// `limit` passes): what a medium that cannot step out of the cgroup does instead of
    /// `cgroup.kill`, which would end it too; whether only this one is left.
    pub fn kill_others(&self, limit: Duration) -> bool {
        let me = std::process::id() as i32;
        let start = Instant::now();
        loop {
            let others: Vec<i32> = self.pids().filter(|&p| p != me).collect();
            if others.is_empty() {
                return true;
            }
            sigkill_each(others.into_iter());
            if start.elapsed() > limit {
                return false;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// Kills what is in it and removes it; whether it emptied.
    pub fn remove(&self) -> bool {
        let empty = !self.populated() || self.kill(Duration::from_secs(5));
        let _ = std::fs::remove_dir(&self.path);
        empty
    }
}

/// SIGKILLs each of `pids` (one that is gone already is no error).
fn sigkill_each(pids: impl Iterator<Item = i32>) {
    for pid in pids {
        let _ = nix::sys::signal::kill(
            nix::unistd::Pid::from_raw(pid),
            nix::sys::signal::Signal::SIGKILL,
        );
    }
}

/// SIGKILLs every process but this one whose command line carries `--prefix <prefix>`:
/// the run's processes and what they forked without `exec` (a fork keeps the command
/// line). What ends a controller's setsid'd forks where the run has no cgroup; returns
/// how many were signalled.
pub fn kill_by_prefix(prefix: &str) -> usize {
    let me = std::process::id();
    let Ok(entries) = std::fs::read_dir("/proc") else {
        return 0;
    };
    let mut killed = 0;
    for pid in entries
        .flatten()
        .filter_map(|e| e.file_name().to_str()?.parse::<u32>().ok())
    {
        if pid == me {
            continue;
        }
        let Ok(cmd) = std::fs::read(format!("/proc/{pid}/cmdline")) else {
            continue;
        };
        let ours = cmd
            .split(|&b| b == 0)
            .collect::<Vec<_>>()
            .windows(2)
            .any(|w| w[0] == b"--prefix" && w[1] == prefix.as_bytes());
        if ours {
            sigkill_each(std::iter::once(pid as i32));
            killed += 1;
        }
    }
    killed
}

/// Kills and removes the run cgroups in `dir` of runs no process holds any more (their
/// owner lock is free), then their files: what a SIGKILLed supervisor whose medium could
/// not clean up left. A run whose supervisor is gone but whose medium still holds the lock
/// is left alone: that medium is cleaning up, and killing it here would leave its files.
fn sweep_stale(dir: &Path) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let Some(owner) = shared::ipc::prefix_owner(&name) else {
            continue;
        };
        let prefix = format!("{name}_");
        // Its files only once none of its processes is left.
        if !crate::cleanup::run_alive(&prefix, owner) && (RunCgroup { path: e.path() }).remove() {
            crate::cleanup::remove_run_files(&prefix);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kill_by_prefix_ends_exactly_the_processes_carrying_the_prefix() {
        use std::os::unix::process::ExitStatusExt;
        let prefix = format!("kill_by_prefix_test_{}_", std::process::id());
        // `sh` blocks in its builtin `read` on a pipe no one writes: one process, no child,
        // and no launcher in between (a `python3` on PATH may be a pyenv shim whose
        // short-lived shell carries the same arguments).
        let spawn = |p: &str| {
            std::process::Command::new("/bin/sh")
                .args(["-c", "read never", "sh", "--prefix", p])
                .stdin(std::process::Stdio::piped())
                .spawn()
                .expect("/bin/sh")
        };
        let (mut ours, mut other) = (spawn(&prefix), spawn(&format!("{prefix}x")));
        let start = Instant::now();
        // Wait until the shell shows its command line (it is set at exec).
        while !std::fs::read(format!("/proc/{}/cmdline", ours.id()))
            .unwrap_or_default()
            .windows(prefix.len())
            .any(|w| w == prefix.as_bytes())
        {
            assert!(
                start.elapsed() < Duration::from_secs(20),
                "sh never started"
            );
            std::thread::sleep(Duration::from_millis(5));
        }
        assert_eq!(kill_by_prefix(&prefix), 1);
        assert_eq!(ours.wait().unwrap().signal(), Some(9));
        assert!(
            other.try_wait().unwrap().is_none(),
            "another prefix was killed"
        );
        let _ = other.kill();
        let _ = other.wait();
    }

    /// A run whose supervisor is gone: its cgroup holds a process, and its owner lock is
    /// held (by this test, as a medium cleaning up would). The sweep leaves it alone;
    /// once the lock is free, it kills the process and removes the cgroup and the files.
    #[test]
    fn the_stale_sweep_spares_a_run_whose_lock_is_held_and_clears_it_once_free() {
        use std::os::unix::process::ExitStatusExt;
        let mut gone = std::process::Command::new("/bin/true").spawn().unwrap();
        let dead = gone.id();
        gone.wait().unwrap();
        let prefix = format!("swarm_{dead}_{:08x}_", rand::random::<u32>());
        let dir = parent_dir().expect("a cgroup v2 this process may write");
        let group = dir.join(prefix.trim_end_matches('_'));
        std::fs::create_dir(&group).unwrap();
        let mut member = std::process::Command::new("/bin/sleep")
            .arg("60")
            .spawn()
            .unwrap();
        let joined = std::fs::write(group.join("cgroup.procs"), member.id().to_string());
        let lock = crate::cleanup::RunLock::create(&prefix).unwrap();
        let file = PathBuf::from(format!("/dev/shm/{prefix}test.data"));
        std::fs::write(&file, b"x").unwrap();

        sweep_stale(&dir);
        let spared = (
            member.try_wait().unwrap().is_none(),
            group.exists(),
            file.exists(),
        );
        drop(lock);
        sweep_stale(&dir);
        let cleared = (group.exists(), file.exists());
        // Before our own kill below: the sweep's, reaped here.
        let ended = member.try_wait().unwrap();
        let _ = member.kill();
        let _ = member.wait();
        let _ = std::fs::remove_dir(&group);
        crate::cleanup::remove_run_files(&prefix);

        joined.expect("moving a process into the run's cgroup");
        assert_eq!(
            spared,
            (true, true, true),
            "(process, cgroup, file) while locked"
        );
        assert_eq!(cleared, (false, false), "(cgroup, file) once free");
        assert_eq!(
            ended.and_then(|s| s.signal()),
            Some(9),
            "the sweep killed the run's process"
        );
    }

    #[test]
    fn the_v2_mount_is_found_in_a_hybrid_and_a_pure_layout() {
        let hybrid = "35 25 0:30 / /sys/fs/cgroup/cpu rw,relatime shared:10 - cgroup cgroup rw,cpu\n\
                      40 25 0:35 / /sys/fs/cgroup/unified rw,relatime shared:15 - cgroup2 cgroup2 rw\n";
        assert_eq!(v2_mount(hybrid), Some("/sys/fs/cgroup/unified".into()));
        let pure =
            "30 23 0:26 / /sys/fs/cgroup rw,nosuid shared:4 - cgroup2 cgroup2 rw,nsdelegate\n";
        assert_eq!(v2_mount(pure), Some("/sys/fs/cgroup".into()));
        assert_eq!(v2_mount("1 2 0:1 / /proc rw - proc proc rw\n"), None);
        assert_eq!(
            own_v2_path("4:memory:/x\n0::/user.slice/a.scope\n"),
            Some("/user.slice/a.scope".into())
        );
        assert_eq!(own_v2_path("4:memory:/x\n"), None);
    }
}
