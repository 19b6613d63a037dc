//! What the parts share: K child processes of this executable under one iceoryx2 prefix
//! (started, stopped, reaped, their files removed), timed rounds and round trips, the
//! parent's wait for every child's doorbell post, the child's side of the start-up, CPU
//! pinning and signals.

use super::report::{percentiles, Report, Stats};
use anyhow::{anyhow, bail, Context, Result};
use iceoryx2::prelude::{NodeBuilder, ServiceName};
use nix::sys::signal::Signal;
use shared::doorbell::Doorbell;
use shared::ipc::{self, Service};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};
use supervisor::fleet::affinity::CpuPlan;

/// Set in a child's environment: which child role to play.
pub const CHILD_ENV: &str = "SWARM_BENCH_CHILD";
pub const PREFIX_ENV: &str = "SWARM_BENCH_PREFIX";
pub const ID_ENV: &str = "SWARM_BENCH_ID";
pub const SIZE_ENV: &str = "SWARM_BENCH_SIZE";
pub const SOCK_ENV: &str = "SWARM_BENCH_SOCK";
pub const TAG_ENV: &str = "SWARM_BENCH_TAG";
/// A payload floor shard's children per shard.
pub const PER_ENV: &str = "SWARM_BENCH_PER";

/// Event ids of the floor and frame services.
pub const PING: usize = 1;
pub const STOP: usize = 2;
/// Bound on one WaitSet wait (the medium uses 20 ms, the robots 100 ms).
pub const PARENT_WAKE: Duration = Duration::from_millis(20);
pub const CHILD_WAKE: Duration = Duration::from_millis(100);

/// How long K children may take to say hello: creating their ports, and the start of
/// every process on a small machine.
pub fn hello_limit(k: u32) -> Duration {
    Duration::from_secs(60) + Duration::from_millis(30 * u64::from(k))
}

/// Child processes of this executable (see `child_main` in `main.rs`) under one fresh
/// iceoryx2 prefix. [`Children::finish`] stops and reaps every child and removes the
/// prefix's files, whatever the measurement did.
pub struct Children {
    pub prefix: String,
    live: Vec<Child>,
}

impl Children {
    /// A fresh prefix, recorded in the report so the final check can clean up after it.
    pub fn new(report: &mut Report) -> Self {
        let prefix = ipc::run_prefix(std::process::id(), rand::random::<u32>());
        report.prefixes.push(prefix.clone());
        Self {
            prefix,
            live: Vec::new(),
        }
    }

    /// Starts child `id` playing `role`, with `extra` in its environment; returns its pid.
    pub fn spawn(&mut self, role: &str, id: u32, extra: &[(&str, String)]) -> Result<u32> {
        let mut c = Command::new(std::env::current_exe()?);
        c.env(CHILD_ENV, role)
            .env(PREFIX_ENV, &self.prefix)
            .env(ID_ENV, id.to_string())
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::inherit());
        for (k, v) in extra {
            c.env(k, v);
        }
        let child = c
            .spawn()
            .with_context(|| format!("starting child {role} {id}"))?;
        let pid = child.id();
        self.live.push(child);
        Ok(pid)
    }

    /// Starts children `0..n` playing `role` (told the size `n`), each put where `plan`
    /// puts that robot; their pids go to `pids` as they start.
    pub fn spawn_robots(
        &mut self,
        role: &str,
        n: u32,
        plan: &CpuPlan,
        pids: &mut Vec<u32>,
    ) -> Result<()> {
        for i in 0..n {
            let pid = self.spawn(role, i, &[(SIZE_ENV, n.to_string())])?;
            plan.apply_robot(pid, i);
            pids.push(pid);
        }
        Ok(())
    }

    /// The first of the children `pids` that has exited, with its status.
    pub fn exited(&mut self, pids: &[u32]) -> Option<(u32, ExitStatus)> {
        self.live
            .iter_mut()
            .filter(|c| pids.contains(&c.id()))
            .find_map(|c| Some((c.id(), c.try_wait().ok()??)))
    }

    /// Waits up to 10 s for every child to exit (they were sent their stop signal), then
    /// SIGKILLs and reaps the rest, which counts as a failure.
    pub fn reap(&mut self, report: &mut Report) {
        let grace = Duration::from_secs(10);
        let start = Instant::now();
        let mut left: Vec<Child> = std::mem::take(&mut self.live);
        while !left.is_empty() && start.elapsed() < grace {
            left.retain_mut(|c| !matches!(c.try_wait(), Ok(Some(_))));
            std::thread::sleep(Duration::from_millis(2));
        }
        if !left.is_empty() {
            report.failures.push(format!(
                "{} children did not exit on their stop signal; SIGKILLed",
                left.len()
            ));
        }
        for mut c in left {
            let _ = c.kill();
            let _ = c.wait();
        }
    }

    /// Reaps what is left and removes the prefix's iceoryx2 files.
    pub fn finish(mut self, report: &mut Report) {
        self.reap(report);
        radio_medium::cleanup::remove_run_files(&self.prefix);
    }
}

/// Runs `round` for `secs` of wall time and at least 20 times: rounds/s and round times.
pub fn timed(secs: f64, mut round: impl FnMut() -> Result<()>) -> Result<(f64, Stats)> {
    let mut times = Vec::new();
    let t0 = Instant::now();
    while t0.elapsed().as_secs_f64() < secs || times.len() < 20 {
        let r0 = Instant::now();
        round()?;
        times.push(r0.elapsed().as_nanos() as u64);
    }
    let total = t0.elapsed().as_secs_f64();
    Ok((times.len() as f64 / total, percentiles(&mut times)))
}

/// A warm-up of a tenth of `secs`, then `secs` of measured rounds: rounds/s, round times,
/// and what the measured rounds added to the counter `round` is given (its lost wake-ups
/// or timed-out waits).
pub fn warm_then_timed(
    secs: f64,
    mut round: impl FnMut(&mut u64) -> Result<()>,
) -> Result<(f64, Stats, u64)> {
    let mut missed = 0u64;
    timed(secs / 10.0, || round(&mut missed))?;
    missed = 0;
    let (rounds_per_s, st) = timed(secs, || round(&mut missed))?;
    Ok((rounds_per_s, st, missed))
}

/// The payload of a frame exchange; each round trip stamps it with a new sequence number.
pub struct Payload {
    pub src: Vec<u8>,
    pub dst: Vec<u8>,
    seq: u64,
}

impl Payload {
    pub fn new(size: usize) -> Self {
        Self {
            src: (0..size).map(|i| (i * 31 % 251) as u8).collect(),
            dst: vec![0u8; size],
            seq: 0,
        }
    }

    /// One timed round trip, ns: `echo` sends `src` and fills `dst` with the answer, which
    /// must carry this round trip's stamp and the payload's last byte.
    pub fn round_trip(
        &mut self,
        what: &str,
        echo: impl FnOnce(&[u8], &mut [u8]) -> Result<()>,
    ) -> Result<u64> {
        self.seq += 1;
        self.src[..8].copy_from_slice(&self.seq.to_le_bytes());
        let t = Instant::now();
        echo(&self.src, &mut self.dst)?;
        let ns = t.elapsed().as_nanos() as u64;
        let last = self.src.len() - 1;
        if self.dst[..8] != self.src[..8] || self.dst[last] != self.src[last] {
            bail!("{what} echo mismatch");
        }
        Ok(ns)
    }
}

/// Warm-up round trips (a tenth of `round_trips`, at least one), then `round_trips` timed
/// ones of `one`, which returns one round trip's time in ns.
pub fn timed_round_trips(
    round_trips: usize,
    mut one: impl FnMut() -> Result<u64>,
) -> Result<Stats> {
    let per = warm_up_round_trips(round_trips);
    let mut c = Vec::with_capacity(round_trips);
    for i in 0..round_trips + per {
        let ns = one()?;
        if i >= per {
            c.push(ns);
        }
    }
    Ok(percentiles(&mut c))
}

/// The round trips before the measured ones; also the block size of interleaved blocks.
pub fn warm_up_round_trips(round_trips: usize) -> usize {
    (round_trips / 10).max(1)
}

/// A doorbell floor at one N (part 4's, and the payload floor's beneath its payload).
pub struct BellRow {
    pub n: u32,
    pub rounds_per_s: f64,
    pub p50_us: f64,
    pub p99_us: f64,
    /// Parent waits that ran out their 20 ms bound during the measured rounds.
    pub timeouts: u64,
    /// The CPU parent and children were pinned to (`CpuPlan` of a lockstep run of N).
    pub cpu: Option<usize>,
}

/// Calls `drain` (it marks the children that answered in `answered` and says how many it
/// newly marked), then waits on the medium's word (20 ms bound), until every child is
/// marked or `limit` has passed; a timeout drains again, like a ring.
pub fn collect_until_all(
    bell: &Doorbell,
    answered: &mut [bool],
    limit: Duration,
    timeouts: &mut u64,
    mut drain: impl FnMut(&mut [bool]) -> Result<usize>,
) -> Result<()> {
    let mut pending = answered.iter().filter(|a| !**a).count();
    let start = Instant::now();
    loop {
        let seen = bell.medium_seq();
        pending -= drain(answered)?;
        if pending == 0 {
            return Ok(());
        }
        if start.elapsed() > limit {
            bail!(
                "{pending} of {} children did not answer within {limit:?}",
                answered.len()
            );
        }
        bell.wait_medium(seen, PARENT_WAKE);
        if bell.medium_seq() == seen {
            *timeouts += 1;
        }
    }
}

pub fn service_name(s: &str) -> Result<ServiceName> {
    s.try_into()
        .map_err(|e| anyhow!("service name {s:?}: {e:?}"))
}

/// A node of this process under iceoryx2 prefix `prefix`.
pub fn node(prefix: &str) -> Result<iceoryx2::node::Node<Service>> {
    let config = ipc::config(prefix).map_err(anyhow::Error::msg)?;
    NodeBuilder::new()
        .config(&config)
        .create::<Service>()
        .context("node")
}

/// In a child: a variable its parent set.
pub fn child_env(k: &str) -> Result<String> {
    std::env::var(k).with_context(|| format!("{k} not set"))
}

/// In a child: a node under the parent's prefix.
pub fn child_node() -> Result<iceoryx2::node::Node<Service>> {
    node(&child_env(PREFIX_ENV)?)
}

/// In a child: `f` until it succeeds (what it opens may not exist yet), for up to 30 s.
pub fn retry<T>(mut f: impl FnMut() -> Result<T>) -> Result<T> {
    let start = Instant::now();
    loop {
        match f() {
            Ok(v) => return Ok(v),
            Err(e) if start.elapsed() > Duration::from_secs(30) => return Err(e),
            Err(_) => std::thread::sleep(Duration::from_millis(5)),
        }
    }
}

pub use supervisor::children::process::cpu_seconds;

pub fn count_fds() -> usize {
    std::fs::read_dir("/proc/self/fd").map_or(0, |d| d.count())
}

/// The calling thread's CPU mask, put back on drop (after a part pinned the bench; the
/// children it starts meanwhile inherit the pinned mask at fork).
pub struct SavedAffinity(libc::cpu_set_t);

impl SavedAffinity {
    pub fn save() -> Option<Self> {
        // SAFETY: a plain syscall on a zeroed cpu_set_t owned by this frame.
        unsafe {
            let mut saved: libc::cpu_set_t = std::mem::zeroed();
            (libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut saved) == 0)
                .then_some(Self(saved))
        }
    }

    /// Narrows the calling thread to the first CPU of its mask until the value is dropped.
    pub fn pin_one() -> Option<Self> {
        let saved = Self::save()?;
        // SAFETY: plain syscalls on cpu_set_t values owned by this frame.
        unsafe {
            let cpu = (0..libc::CPU_SETSIZE as usize).find(|&c| libc::CPU_ISSET(c, &saved.0))?;
            let mut one: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(cpu, &mut one);
            if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &one) != 0 {
                return None;
            }
        }
        Some(saved)
    }
}

impl Drop for SavedAffinity {
    fn drop(&mut self) {
        // SAFETY: restores the mask read in `save`.
        unsafe {
            libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &self.0);
        }
    }
}

/// Polls `child` until it exits or `limit` passes (None then).
pub fn wait_timeout(child: &mut Child, limit: Duration) -> Result<Option<ExitStatus>> {
    let start = Instant::now();
    loop {
        if let Some(s) = child.try_wait()? {
            return Ok(Some(s));
        }
        if start.elapsed() > limit {
            return Ok(None);
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

pub fn signal(pid: u32, sig: Signal) {
    let _ = nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid as i32), sig);
}

/// SIGTERM, up to `grace` to exit, then SIGKILL; always reaps. False if it had to be killed.
pub fn stop_child(child: &mut Child, grace: Duration) -> bool {
    signal(child.id(), Signal::SIGTERM);
    let stopped = matches!(wait_timeout(child, grace), Ok(Some(_)));
    if !stopped {
        let _ = child.kill();
        let _ = child.wait();
    }
    stopped
}
