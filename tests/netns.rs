//! Machines made on one: a network namespace per remote host, joined to this one by a
//! veth pair with addresses of our own (10.X.Y.1 here, 10.X.Y.2 there, a /24 no interface
//! of this machine has, chosen from the process id so that test runs of several checkouts
//! at once do not collide), and a mount namespace with a private tmpfs on `/dev/shm`, so
//! no shared-memory path crosses hosts. Hosts are reached over TLS with the credentials of
//! [`keys`]. Everything made is deleted on drop, a panic included. Needs root (as CI has);
//! without it the test fails, loudly.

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

/// A keys folder for the supervisor and `hosts` in `dir` (`supervisor keys init`).
pub fn keys(dir: &Path, hosts: &[&str]) -> PathBuf {
    let k = dir.join("keys");
    let o = crate::common::supervisor()
        .args(["keys", "init"])
        .arg(&k)
        .args(["--hosts", &hosts.join(",")])
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "keys init: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    k
}

/// A /24 of 10.0.0.0/8 for machine `n` of this process that no interface here uses, and
/// a lock that keeps other test processes from taking one until it is dropped (after our
/// address is on the link, where their scan sees it).
fn free_subnet(n: u32) -> ((u8, u8), std::fs::File) {
    let lock = std::fs::OpenOptions::new()
        .create(true)
        .write(true)
        .truncate(false)
        .open("/tmp/swarm-netns.lock")
        .unwrap();
    flock_exclusive(&lock);
    let out = Command::new("ip")
        .args(["-o", "-4", "addr"])
        .output()
        .unwrap();
    let used = String::from_utf8_lossy(&out.stdout).to_string();
    const SPAN: u32 = 200 * 256;
    let start = std::process::id().wrapping_mul(64).wrapping_add(n) % SPAN;
    for k in 0..SPAN {
        let i = (start + k) % SPAN;
        let (x, y) = (20 + (i / 256) as u8, (i % 256) as u8);
        if !used.contains(&format!(" 10.{x}.{y}.")) {
            return ((x, y), lock);
        }
    }
    panic!("no free 10.x.y.0/24 for a test machine");
}

/// Waits for an exclusive `flock` on `f` (released when `f` closes).
fn flock_exclusive(f: &std::fs::File) {
    use std::os::fd::AsRawFd;
    extern "C" {
        fn flock(fd: i32, op: i32) -> i32;
    }
    const LOCK_EX: i32 = 2;
    // SAFETY: flock(2) on a descriptor this function's caller owns and keeps open.
    let r = unsafe { flock(f.as_raw_fd(), LOCK_EX) };
    assert_eq!(r, 0, "flock /tmp/swarm-netns.lock");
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
    /// Variables set for the agent, beside ours.
    pub env: Vec<(String, String)>,
}

impl Machine {
    /// A fresh namespace linked to this one.
    pub fn new(name: &str, dir: &Path) -> Self {
        let n = NEXT.fetch_add(1, Ordering::Relaxed);
        let pid = std::process::id();
        let ns = format!("sw{pid}n{n}");
        let link = format!("sw{pid}v{n}");
        let peer = format!("sw{pid}p{n}");
        let ((x, y), lock) = free_subnet(n);
        let m = Self {
            ns: ns.clone(),
            link: link.clone(),
            addr: format!("10.{x}.{y}.2"),
            name: name.into(),
            agent: None,
            log: dir.join(format!("host-{name}.log")),
            env: Vec::new(),
        };
        ip(&["netns", "add", &ns]);
        ip(&["link", "add", &link, "type", "veth", "peer", "name", &peer]);
        ip(&["link", "set", &peer, "netns", &ns]);
        ip(&["addr", "add", &format!("10.{x}.{y}.1/24"), "dev", &link]);
        ip(&["link", "set", &link, "up"]);
        ip(&[
            "-n",
            &ns,
            "addr",
            "add",
            &format!("10.{x}.{y}.2/24"),
            "dev",
            &peer,
        ]);
        ip(&["-n", &ns, "link", "set", &peer, "up"]);
        ip(&["-n", &ns, "link", "set", "lo", "up"]);
        // Our address is on the link now: the next machine's scan sees it.
        drop(lock);
        m
    }

    /// `quic/ADDRESS:PORT` of its agent.
    pub fn endpoint(&self) -> String {
        format!("quic/{}:{PORT}", self.addr)
    }

    /// `NAME=ENDPOINT:SHARE` for `--host`.
    pub fn host_flag(&self, share: u32) -> String {
        format!("{}={}:{share}", self.name, self.endpoint())
    }

    /// Starts `supervisor host` inside, with a private `/dev/shm`, and with a clock
    /// `clock_ahead_s` seconds ahead of ours when given (a time namespace: the agent and
    /// its robots all read the moved `CLOCK_MONOTONIC`). Waits until it listens.
    pub fn start_agent(&mut self, keys: &Path, clock_ahead_s: Option<u32>) {
        let exe = bin_dir().join("supervisor");
        let script = format!(
            "mount -t tmpfs tmpfs /dev/shm && exec '{}' host --listen quic/{}:{PORT} --name {} --keys '{}'",
            exe.display(),
            self.addr,
            self.name,
            keys.display()
        );
        let log = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&self.log)
            .unwrap();
        let mut c = Command::new("ip");
        c.args([
            "netns",
            "exec",
            &self.ns,
            "unshare",
            "--mount",
            "--propagation",
            "private",
        ]);
        if let Some(s) = clock_ahead_s {
            // A time namespace holds only the children of who made it.
            c.args([
                "--time",
                "--monotonic",
                &s.to_string(),
                "--fork",
                "--kill-child",
            ]);
        }
        c.args(["sh", "-c", &script])
            .envs(self.env.iter().map(|(k, v)| (k, v)))
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(log);
        self.agent = Some(c.spawn().expect("starting the host agent"));
        let log = self.log.clone();
        eventually("the host agent listens", Duration::from_secs(20), || {
            std::fs::read_to_string(&log).is_ok_and(|t| t.contains("waiting for a run"))
        });
    }

    /// The agent's pid (the child of `unshare --fork`, when it forked).
    pub fn agent_pid(&self) -> u32 {
        let pid = self.agent.as_ref().expect("agent running").id();
        let comm = std::fs::read_to_string(format!("/proc/{pid}/comm")).unwrap_or_default();
        if comm.trim() != "unshare" {
            return pid;
        }
        let mut found = None;
        eventually("the forked agent", Duration::from_secs(10), || {
            let kids = std::fs::read_to_string(format!("/proc/{pid}/task/{pid}/children"))
                .unwrap_or_default();
            found = kids.split_whitespace().next().and_then(|k| k.parse().ok());
            found.is_some()
        });
        found.unwrap()
    }

    /// What the agent logged so far.
    pub fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    /// Pids of the robot processes the agent started (they name it as parent; its fork
    /// server does too, and is not a robot).
    pub fn robots(&self) -> Vec<u32> {
        let pid = self.agent_pid();
        crate::common::children_of_run(pid)
            .into_iter()
            .filter(|(_, name)| name != "fork-server")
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

/// A UDP relay on this machine (the link is QUIC) that passes datagrams on to `target`
/// at once one way and `delay_us` ± `jitter_us` (uniform, order kept) late the other way
/// (what the target sends). A real delay in the link's path: this test kernel has no
/// `sch_netem`.
pub struct DelayRelay {
    /// `quic/127.0.0.1:PORT` to connect to instead of the target.
    pub endpoint: String,
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    /// How long each delayed datagram was really held, µs.
    held: std::sync::Arc<std::sync::Mutex<Vec<u64>>>,
}

impl DelayRelay {
    /// Starts relaying to `target` (`ADDRESS:PORT`).
    pub fn start(target: &str, delay_us: u64, jitter_us: u64) -> Self {
        use std::collections::HashMap;
        use std::net::UdpSocket;
        use std::sync::atomic::AtomicBool;
        use std::sync::Arc;
        use std::time::Instant;
        let front = Arc::new(UdpSocket::bind("127.0.0.1:0").unwrap());
        front
            .set_read_timeout(Some(Duration::from_millis(50)))
            .unwrap();
        let endpoint = format!("quic/{}", front.local_addr().unwrap());
        let stop = Arc::new(AtomicBool::new(false));
        let held = Arc::new(std::sync::Mutex::new(Vec::new()));
        let (target, halt, record) = (target.to_string(), Arc::clone(&stop), Arc::clone(&held));
        std::thread::spawn(move || {
            let mut seed = 0x9E37_79B9_7F4A_7C15u64;
            // One upstream socket per client address (a reconnect comes from a new port).
            let mut upstream: HashMap<std::net::SocketAddr, Arc<UdpSocket>> = HashMap::new();
            let mut buf = vec![0u8; 65536];
            while !halt.load(Ordering::Relaxed) {
                let Ok((n, from)) = front.recv_from(&mut buf) else {
                    continue;
                };
                let up = upstream.entry(from).or_insert_with(|| {
                    let up = Arc::new(UdpSocket::bind("0.0.0.0:0").unwrap());
                    up.connect(&target).unwrap();
                    up.set_read_timeout(Some(Duration::from_millis(50)))
                        .unwrap();
                    seed = seed
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    let mut rng = seed;
                    // Target → client: each datagram held until its time, never before
                    // the last.
                    let (tx, rx) = std::sync::mpsc::channel::<(Instant, Instant, Vec<u8>)>();
                    let (reader, halt) = (Arc::clone(&up), Arc::clone(&halt));
                    std::thread::spawn(move || {
                        let mut last = Instant::now();
                        let mut buf = vec![0u8; 65536];
                        while !halt.load(Ordering::Relaxed) {
                            let Ok(n) = reader.recv(&mut buf) else {
                                continue;
                            };
                            rng ^= rng << 13;
                            rng ^= rng >> 7;
                            rng ^= rng << 17;
                            let spread = 2 * jitter_us + 1;
                            let d = delay_us + (rng % spread) - jitter_us;
                            let now = Instant::now();
                            last = last.max(now + Duration::from_micros(d));
                            if tx.send((now, last, buf[..n].to_vec())).is_err() {
                                break;
                            }
                        }
                    });
                    let (back, record) = (Arc::clone(&front), Arc::clone(&record));
                    std::thread::spawn(move || {
                        for (read, at, bytes) in rx {
                            let now = Instant::now();
                            if at > now {
                                std::thread::sleep(at - now);
                            }
                            if back.send_to(&bytes, from).is_err() {
                                break;
                            }
                            let h = read.elapsed().as_micros() as u64;
                            record.lock().unwrap().push(h);
                        }
                    });
                    up
                });
                let _ = up.send(&buf[..n]);
            }
        });
        Self {
            endpoint,
            stop,
            held,
        }
    }

    /// The median of how long chunks were really held, µs.
    pub fn median_held_us(&self) -> f64 {
        let mut v = self.held.lock().unwrap().clone();
        assert!(!v.is_empty(), "nothing went through the relay");
        v.sort_unstable();
        v[v.len() / 2] as f64
    }
}

impl Drop for DelayRelay {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}
