//! Machines made on one: a network namespace per remote host, joined to this one by a
//! veth pair with addresses of our own (10.213.N.1 here, 10.213.N.2 there), and a mount
//! namespace with a private tmpfs on `/dev/shm`, so no shared-memory path crosses hosts.
//! Everything made is deleted on drop, a panic included. Needs root (as CI has); without
//! it the test fails, loudly.

use crate::common::{bin_dir, eventually};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Duration;

static NEXT: AtomicU32 = AtomicU32::new(1);

/// The Zenoh port the agents listen on.
pub const PORT: u16 = 7447;

fn ip(args: &[&str]) {
    let out = Command::new("ip")
        .args(args)
        .output()
        .expect("running `ip` (install iproute2)");
    assert!(
        out.status.success(),
        "ip {}: {} (these tests need root: network namespaces)",
        args.join(" "),
        String::from_utf8_lossy(&out.stderr).trim()
    );
}

/// A secret file (mode 0600) in `dir`.
pub fn secret(dir: &Path, name: &str, text: &str) -> PathBuf {
    use std::os::unix::fs::PermissionsExt;
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o600)).unwrap();
    p
}

/// One remote machine: a namespace, its link, and maybe its host agent.
pub struct Machine {
    /// The namespace's name.
    pub ns: String,
    /// Our end of the veth pair.
    pub link: String,
    /// Its address.
    pub addr: String,
    /// The host agent's name.
    pub name: String,
    /// The host agent, when running.
    pub agent: Option<Child>,
    /// Where the agent's stderr goes.
    pub log: PathBuf,
}

impl Machine {
    /// A fresh namespace linked to this one.
    pub fn new(name: &str, dir: &Path) -> Self {
        let n = NEXT.fetch_add(1, Ordering::Relaxed);
        let pid = std::process::id();
        let ns = format!("sw{pid}n{n}");
        let link = format!("sw{pid}v{n}");
        let peer = format!("sw{pid}p{n}");
        let net = 100 + (pid % 100) + n; // below 256 for up to 55 machines a process
        let m = Self {
            ns: ns.clone(),
            link: link.clone(),
            addr: format!("10.213.{net}.2"),
            name: name.into(),
            agent: None,
            log: dir.join(format!("host-{name}.log")),
        };
        ip(&["netns", "add", &ns]);
        ip(&["link", "add", &link, "type", "veth", "peer", "name", &peer]);
        ip(&["link", "set", &peer, "netns", &ns]);
        ip(&["addr", "add", &format!("10.213.{net}.1/24"), "dev", &link]);
        ip(&["link", "set", &link, "up"]);
        ip(&["-n", &ns, "addr", "add", &format!("10.213.{net}.2/24"), "dev", &peer]);
        ip(&["-n", &ns, "link", "set", &peer, "up"]);
        ip(&["-n", &ns, "link", "set", "lo", "up"]);
        m
    }

    /// `tcp/ADDRESS:PORT` of its agent.
    pub fn endpoint(&self) -> String {
        format!("tcp/{}:{PORT}", self.addr)
    }

    /// `NAME=ENDPOINT:SHARE` for `--host`.
    pub fn host_flag(&self, share: u32) -> String {
        format!("{}={}:{share}", self.name, self.endpoint())
    }

    /// Starts `supervisor host` inside, with a private `/dev/shm`; `env` is added to its
    /// environment. Waits until it listens.
    pub fn start_agent(&mut self, secret: &Path, env: &[(&str, &str)]) {
        let exe = bin_dir().join("supervisor");
        let script = format!(
            "mount -t tmpfs tmpfs /dev/shm && exec '{}' host --listen tcp/{}:{PORT} --name {} --secret-file '{}'",
            exe.display(),
            self.addr,
            self.name,
            secret.display()
        );
        let log = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&self.log)
            .unwrap();
        let mut c = Command::new("ip");
        c.args(["netns", "exec", &self.ns, "unshare", "--mount", "--propagation", "private"])
            .args(["sh", "-c", &script])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(log);
        for (k, v) in env {
            c.env(k, v);
        }
        self.agent = Some(c.spawn().expect("starting the host agent"));
        let log = self.log.clone();
        eventually("the host agent listens", Duration::from_secs(20), || {
            std::fs::read_to_string(&log).is_ok_and(|t| t.contains("waiting for a run"))
        });
    }

    /// The agent's pid.
    pub fn agent_pid(&self) -> u32 {
        self.agent.as_ref().expect("agent running").id()
    }

    /// What the agent logged so far.
    pub fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    /// Pids of the robot processes the agent started (they name it as parent).
    pub fn robots(&self) -> Vec<u32> {
        let pid = self.agent_pid();
        crate::common::children_of_run(pid)
            .into_iter()
            .map(|(p, _)| p)
            .collect()
    }

    /// The files in the machine's own `/dev/shm` (seen through the agent's root).
    pub fn shm_files(&self) -> Vec<String> {
        let mut out = vec![];
        fn walk(d: &Path, out: &mut Vec<String>) {
            let Ok(rd) = std::fs::read_dir(d) else { return };
            for e in rd.flatten() {
                if e.path().is_dir() {
                    walk(&e.path(), out);
                } else {
                    out.push(e.path().display().to_string());
                }
            }
        }
        walk(
            &PathBuf::from(format!("/proc/{}/root/dev/shm", self.agent_pid())),
            &mut out,
        );
        out
    }

    /// Waits until the agent has no robot process and no shared-memory file left.
    pub fn assert_nothing_left(&self) {
        eventually(
            "no robot process left on the host",
            Duration::from_secs(20),
            || self.robots().is_empty(),
        );
        eventually(
            "no shared-memory file left on the host",
            Duration::from_secs(20),
            || self.shm_files().iter().all(|f| !f.contains("swarm_")),
        );
    }

    /// SIGKILLs the agent and reaps it.
    pub fn kill_agent(&mut self) {
        if let Some(mut a) = self.agent.take() {
            let _ = a.kill();
            let _ = a.wait();
        }
    }

    /// Stops the agent with SIGTERM and reaps it (killed after 10 s).
    pub fn stop_agent(&mut self) {
        if let Some(mut a) = self.agent.take() {
            crate::common::signal_pid(a.id(), nix::sys::signal::Signal::SIGTERM);
            let t0 = std::time::Instant::now();
            while a.try_wait().unwrap().is_none() && t0.elapsed() < Duration::from_secs(10) {
                std::thread::sleep(Duration::from_millis(10));
            }
            let _ = a.kill();
            let _ = a.wait();
        }
    }

    /// Sets our end of the link down or up.
    pub fn link(&self, up: bool) {
        ip(&["link", "set", &self.link, if up { "up" } else { "down" }]);
    }

    /// Delays what the machine sends by `delay`, ± `jitter` (netem, on its end).
    pub fn delay_outgoing(&self, delay: &str, jitter: &str) {
        let peer = self.link.replace('v', "p");
        let out = Command::new("ip")
            .args(["netns", "exec", &self.ns, "tc", "qdisc", "add", "dev", &peer])
            .args(["root", "netem", "delay", delay, jitter])
            .output()
            .expect("running tc (install iproute2)");
        assert!(
            out.status.success(),
            "tc netem: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
}

impl Drop for Machine {
    fn drop(&mut self) {
        self.kill_agent();
        let _ = Command::new("ip")
            .args(["link", "del", &self.link])
            .stderr(Stdio::null())
            .status();
        let _ = Command::new("ip")
            .args(["netns", "del", &self.ns])
            .stderr(Stdio::null())
            .status();
    }
}
