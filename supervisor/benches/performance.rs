//! Performance and scale: `cargo bench -p supervisor` (full, ~8 min on 2 cores) or
//! `cargo bench -p supervisor -- --quick` (a short run, < 2 min; also
//! `SWARM_BENCH_QUICK=1 cargo bench -p supervisor`). The supervisor's lib and bin are
//! `bench = false`, so `--quick` reaches only this suite.
//!
//! `tests/bench_smoke.rs` includes this file as the `bench_smoke` test target, which
//! `cargo test --workspace` (CI) runs: built without optimisations (or run as
//! `bench_smoke`) it runs a smaller quick plan against the binaries next to
//! `CARGO_BIN_EXE_supervisor`, built in the test's own profile (`cargo build --bins`, as
//! the `tests` package does: `cargo test` builds no other package's binary), prints the
//! tables and exits non-zero if a measurement failed or anything was left behind. It
//! asserts no timings.
//!
//! Five parts, each printed as a Markdown table (and written to
//! `target/swarm-bench-report.md`, the smoke run to `target/swarm-bench-smoke-report.md`):
//!
//! 1. lockstep ticks/s of the real `supervisor run` over iceoryx2 and in-process, side by
//!    side per fleet size, medians over repetitions, and whether the run was pinned to one
//!    CPU (`cpu` of `summary.json`);
//! 2. fleet start-up (medium spawn → first snapshot, every robot registered);
//! 3. private memory of each `robot-agent` process during a long run;
//! 4. the floor: a bare wake-up ping from one process to N child processes and back,
//!    through the run's doorbell (futex words, as the system wakes up; on one CPU when the
//!    system's `affinity = auto` would pin) and through iceoryx2 events (the former wake-up
//!    path, as a second reference), and the full system's ratio to them;
//! 5. one frame medium → robot → medium over iceoryx2 (events + WaitSet, and busy
//!    polling) against a Unix domain socket, at 64 B, 4 KiB and 64 KiB.
//!
//! The child processes of parts 4 and 5 are this executable, re-executed with
//! `SWARM_BENCH_CHILD` set. Every child is reaped and every iceoryx2 and doorbell file is
//! removed; the bench checks and reports that at the end.
//!
//! Options after `--`: `--quick`; `--only system,memory,floor,frames` to run some parts;
//! `--reps K` to override the repetitions of part 1; `--no-build` to use the binaries
//! already in `target/release` instead of running `cargo build --release` first;
//! `--sizes 20,100` to measure only these fleet sizes (parts 1, 3 and 4).

use anyhow::{anyhow, bail, Context, Result};
use iceoryx2::port::event_id::EventId;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::{
    CallbackProgression, NodeBuilder, ServiceName, WaitSetAttachmentId, WaitSetBuilder,
};
use iceoryx2::waitset::WaitSetRunResult;
use nix::sys::signal::Signal;
use shared::doorbell::Doorbell;
use shared::ipc::{self, Service};
use shared::scenario::Scenario;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::io::{Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};
use supervisor::fleet::affinity::CpuPlan;

/// Set in a child's environment: which child role to play.
const CHILD_ENV: &str = "SWARM_BENCH_CHILD";
const PREFIX_ENV: &str = "SWARM_BENCH_PREFIX";
const ID_ENV: &str = "SWARM_BENCH_ID";
const SIZE_ENV: &str = "SWARM_BENCH_SIZE";
const SOCK_ENV: &str = "SWARM_BENCH_SOCK";
const TAG_ENV: &str = "SWARM_BENCH_TAG";

/// Event ids of the floor and frame services.
const PING: usize = 1;
const STOP: usize = 2;
/// User header of a frame sample.
const DATA: u64 = 0;
const HELLO: u64 = 1;
const QUIT: u64 = 2;
/// Bound on one WaitSet wait (the medium uses 20 ms, the robots 100 ms).
const PARENT_WAKE: Duration = Duration::from_millis(20);
const CHILD_WAKE: Duration = Duration::from_millis(100);
const FRAME_SIZES: [usize; 3] = [64, 4096, 65536];
/// The RLIMIT_NOFILE the bench gives itself and its children if it may: the medium of a
/// 1,000-robot run holds about 10 fds per robot, the event floor's parent 8 per child.
const WANT_NOFILE: u64 = 65_536;

/// Also the entry point of the `bench_smoke` test target (`tests/bench_smoke.rs`).
pub fn main() {
    if let Ok(role) = std::env::var(CHILD_ENV) {
        std::process::exit(child::main(&role));
    }
    let args: Vec<String> = std::env::args().skip(1).collect();
    let plan = Plan::from_args(&args, is_smoke());
    let started = Instant::now();
    let mut report = Report::default();
    let code = match run_all(&plan, &mut report) {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("bench: {e:#}");
            report.failures.push(format!("{e:#}"));
            1
        }
    };
    let text = report.render(&plan, started.elapsed());
    println!("\n{text}");
    if let Some(dir) = target_dir() {
        // The smoke run must not overwrite the last real report.
        let p = dir.join(if plan.smoke {
            "swarm-bench-smoke-report.md"
        } else {
            "swarm-bench-report.md"
        });
        if std::fs::write(&p, &text).is_ok() {
            eprintln!("bench: report written to {}", p.display());
        }
    }
    // Something left behind is a bug of the bench or of the product: fail on it too.
    let clean = report.failures.is_empty() && report.leftovers.is_empty();
    std::process::exit(if clean { code } else { 1 });
}

/// The CI smoke run: this file built as the `bench_smoke` test target. `cargo test` builds
/// it without optimisations; `cargo test --release` still names it `bench_smoke-<hash>`.
fn is_smoke() -> bool {
    cfg!(debug_assertions)
        || std::env::current_exe()
            .ok()
            .and_then(|e| e.file_name().map(|n| n.to_string_lossy().into_owned()))
            .is_some_and(|n| n.starts_with("bench_smoke"))
}

// ---------------------------------------------------------------------------------------
// Plan and report
// ---------------------------------------------------------------------------------------

struct Plan {
    quick: bool,
    /// The CI smoke run (see [`is_smoke`]): the quick plan, smaller, the test's profile.
    smoke: bool,
    /// `--no-build`: use the binaries already in target/release.
    no_build: bool,
    parts: Vec<String>,
    reps: usize,
    /// Fleet sizes measured over both transports.
    both: Vec<u32>,
    /// Fleet sizes measured in-process only, with a fixed step count (None: adaptive).
    inproc_only: Vec<(u32, Option<u64>)>,
    /// Seconds of ticking a part-1 run aims at.
    target_secs: f64,
    memory: Vec<u32>,
    floor: Vec<u32>,
    floor_secs: f64,
    frame_round_trips: usize,
}

impl Plan {
    fn from_args(args: &[String], smoke: bool) -> Self {
        let quick = smoke
            || args.iter().any(|a| a == "--quick")
            || std::env::var("SWARM_BENCH_QUICK").is_ok_and(|v| !v.is_empty() && v != "0");
        let no_build = args.iter().any(|a| a == "--no-build");
        let value = |k: &str| {
            args.iter()
                .position(|a| a == k)
                .and_then(|i| args.get(i + 1))
                .cloned()
        };
        let parts = value("--only")
            .map(|v| v.split(',').map(str::to_string).collect())
            .unwrap_or_else(|| {
                ["system", "memory", "floor", "frames"]
                    .map(String::from)
                    .to_vec()
            });
        let reps = value("--reps")
            .and_then(|v| v.parse().ok())
            .unwrap_or(if quick { 1 } else { 3 });
        let sizes: Option<Vec<u32>> =
            value("--sizes").map(|v| v.split(',').filter_map(|x| x.parse().ok()).collect());
        let mut plan = if smoke {
            // Every part once at one small N: it has to run, not to measure.
            Self {
                quick,
                smoke,
                no_build,
                parts,
                reps: 1,
                both: vec![8],
                inproc_only: vec![],
                target_secs: 0.2,
                memory: vec![8],
                floor: vec![8],
                floor_secs: 0.2,
                frame_round_trips: 400,
            }
        } else if quick {
            Self {
                quick,
                smoke,
                no_build,
                parts,
                reps,
                both: vec![8, 20],
                inproc_only: vec![],
                target_secs: 0.5,
                memory: vec![20, 100],
                floor: vec![8, 20],
                floor_secs: 0.5,
                frame_round_trips: 3000,
            }
        } else {
            Self {
                quick,
                smoke,
                no_build,
                parts,
                reps,
                both: vec![8, 20, 100, 500, 1000],
                inproc_only: vec![(10_000, None), (100_000, Some(3))],
                target_secs: 3.0,
                memory: vec![20, 100, 1000],
                floor: vec![8, 20, 100, 500, 1000],
                floor_secs: 2.0,
                frame_round_trips: 20_000,
            }
        };
        if let Some(n) = sizes {
            plan.both = n.clone();
            plan.inproc_only.clear();
            plan.memory = n.clone();
            plan.floor = n;
        }
        plan
    }

    fn wants(&self, part: &str) -> bool {
        self.parts.iter().any(|p| p == part)
    }
}

#[derive(Default)]
struct Report {
    nofile: String,
    /// Load average (1, 5, 15 min) when each part started, and at the end.
    load: Vec<(String, String)>,
    system: BTreeMap<u32, SystemRow>,
    memory: Vec<MemRow>,
    floor: Vec<FloorRow>,
    bell: Vec<BellRow>,
    frames: Vec<FrameRow>,
    leftovers: Vec<String>,
    failures: Vec<String>,
    supervisor_pids: Vec<u32>,
    prefixes: Vec<String>,
}

#[derive(Default)]
struct SystemRow {
    iox: Vec<RunResult>,
    inproc: Vec<RunResult>,
}

#[derive(Clone, Debug)]
struct RunResult {
    tps: f64,
    startup: f64,
    steps: u64,
    misses: u64,
    /// The supervisor process's wall time, s (start-up, placement, ticks, teardown).
    process_secs: f64,
    /// `cpu` of summary.json: the CPU the run's processes were pinned to, if any.
    cpu: Option<u64>,
}

struct MemRow {
    n: u32,
    private_mib: Vec<f64>,
    rss_mib: Vec<f64>,
    pss_mib: Vec<f64>,
    medium_private_mib: f64,
    medium_fds: usize,
    medium_nofile: String,
    supervisor_private_mib: f64,
    /// The soft RLIMIT_NOFILE the supervisor was started with.
    started_soft: String,
    /// Robots alive in the medium's view when sampled.
    alive: u32,
}

struct FloorRow {
    n: u32,
    rounds_per_s: f64,
    p50_us: f64,
    p99_us: f64,
    startup_s: f64,
    recovered: u64,
    parent_fds: usize,
}

/// The doorbell floor at one N.
struct BellRow {
    n: u32,
    rounds_per_s: f64,
    p50_us: f64,
    p99_us: f64,
    /// Parent waits that ran out their 20 ms bound during the measured rounds.
    timeouts: u64,
    /// The CPU parent and children were pinned to (`CpuPlan` of a lockstep run of N).
    cpu: Option<usize>,
}

struct FrameRow {
    size: usize,
    iox: Stats,
    uds: Stats,
    /// Both processes on one CPU.
    iox_one: Stats,
    uds_one: Stats,
    spin: Stats,
    /// iceoryx2 pub-sub with the doorbell's futex wake-ups (the system's path).
    bell: Stats,
    bell_one: Stats,
    iox_timeouts: u64,
}

#[derive(Clone, Copy, Default)]
struct Stats {
    p50_us: f64,
    p99_us: f64,
    n: usize,
}

fn median(v: &[f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let m = s.len() / 2;
    if s.len() % 2 == 1 {
        s[m]
    } else {
        (s[m - 1] + s[m]) / 2.0
    }
}

fn max(v: &[f64]) -> f64 {
    v.iter().copied().fold(f64::NAN, f64::max)
}

fn percentiles(ns: &mut [u64]) -> Stats {
    if ns.is_empty() {
        return Stats::default();
    }
    ns.sort_unstable();
    let at = |q: f64| ns[((ns.len() as f64 - 1.0) * q).round() as usize] as f64 / 1000.0;
    Stats {
        p50_us: at(0.50),
        p99_us: at(0.99),
        n: ns.len(),
    }
}

fn fmt_rate(x: f64) -> String {
    if !x.is_finite() {
        "—".into()
    } else if x >= 100.0 {
        format!("{:.0}", x)
    } else if x >= 10.0 {
        format!("{:.1}", x)
    } else {
        format!("{:.2}", x)
    }
}

/// "CPU 1", "no", or the mix, of the runs' `cpu` fields.
fn pinned(v: &[RunResult]) -> String {
    let mut seen: Vec<String> = v
        .iter()
        .map(|r| r.cpu.map_or("no".into(), |c| format!("CPU {c}")))
        .collect();
    seen.dedup();
    if seen.is_empty() {
        "—".into()
    } else {
        seen.join(", ")
    }
}

fn verdict(ok: bool) -> &'static str {
    if ok {
        "met"
    } else {
        "**missed**"
    }
}

impl Report {
    fn iox_tps(&self, n: u32) -> Option<f64> {
        self.system
            .get(&n)
            .filter(|r| !r.iox.is_empty())
            .map(|r| median(&r.iox.iter().map(|x| x.tps).collect::<Vec<_>>()))
    }
    fn inproc_tps(&self, n: u32) -> Option<f64> {
        self.system
            .get(&n)
            .filter(|r| !r.inproc.is_empty())
            .map(|r| median(&r.inproc.iter().map(|x| x.tps).collect::<Vec<_>>()))
    }
    fn startup(&self, n: u32) -> Option<f64> {
        self.system
            .get(&n)
            .filter(|r| !r.iox.is_empty())
            .map(|r| median(&r.iox.iter().map(|x| x.startup).collect::<Vec<_>>()))
    }

    fn render(&self, plan: &Plan, took: Duration) -> String {
        let mut o = String::new();
        let _ = writeln!(
            o,
            "# swarm benchmarks ({} mode, {} repetitions of part 1, {} cores, took {:.0} s)\n",
            if plan.smoke {
                "smoke (CI; figures not comparable)"
            } else if plan.quick {
                "quick"
            } else {
                "full"
            },
            plan.reps,
            std::thread::available_parallelism().map_or(0, |n| n.get()),
            took.as_secs_f64()
        );
        let _ = writeln!(
            o,
            "Load average (1 5 15 min) when each part started: {}. Anything else running on the machine is in these figures.\n",
            self.load.iter().map(|(p, l)| format!("{p} {l}")).collect::<Vec<_>>().join("; ")
        );
        if !self.system.is_empty() {
            let _ = writeln!(o, "## 1. Lockstep throughput, `supervisor run --algorithm improved` (median ticks/s)\n");
            let _ = writeln!(o, "| N | iceoryx2 ticks/s | inproc ticks/s | iceoryx2 / inproc | inproc is × faster | steps (iceoryx2 / inproc) | runs | deadline misses | iceoryx2 runs pinned (summary `cpu`) |");
            let _ = writeln!(o, "|---:|---:|---:|---:|---:|---:|---:|---:|---|");
            for (n, r) in &self.system {
                let a = self.iox_tps(*n);
                let b = self.inproc_tps(*n);
                let steps = |v: &[RunResult]| {
                    let s: Vec<String> = v.iter().map(|x| x.steps.to_string()).collect();
                    if s.is_empty() {
                        "—".into()
                    } else {
                        s.join(",")
                    }
                };
                let misses: u64 = r.iox.iter().map(|x| x.misses).sum();
                let _ = writeln!(
                    o,
                    "| {n} | {} | {} | {} | {} | {} / {} | {} + {} | {} | {} |",
                    a.map_or("—".into(), fmt_rate),
                    b.map_or("—".into(), fmt_rate),
                    a.zip(b)
                        .map_or("—".into(), |(a, b)| format!("{:.3}", a / b)),
                    a.zip(b)
                        .map_or("—".into(), |(a, b)| format!("{:.1}×", b / a)),
                    steps(&r.iox),
                    steps(&r.inproc),
                    r.iox.len(),
                    r.inproc.len(),
                    misses,
                    pinned(&r.iox)
                );
            }
            let _ = writeln!(
                o,
                "\nPer-run ticks/s (iceoryx2 | inproc), supervisor process wall s and the pinned CPU in brackets:\n"
            );
            for (n, r) in &self.system {
                let l = |v: &[RunResult]| {
                    v.iter()
                        .map(|x| {
                            let cpu = x.cpu.map_or(String::new(), |c| format!(", cpu {c}"));
                            format!("{} [{:.1}{cpu}]", fmt_rate(x.tps), x.process_secs)
                        })
                        .collect::<Vec<_>>()
                        .join(", ")
                };
                let _ = writeln!(o, "- N = {n}: {} | {}", l(&r.iox), l(&r.inproc));
            }
            let _ = writeln!(
                o,
                "\n## 2. Fleet start-up over iceoryx2 (medium spawn → first snapshot, s)\n"
            );
            let _ = writeln!(
                o,
                "| N | median | min | max | floor start-up (part 4: create services, start processes, every hello) |"
            );
            let _ = writeln!(o, "|---:|---:|---:|---:|---:|");
            for (n, r) in &self.system {
                if r.iox.is_empty() {
                    continue;
                }
                let v: Vec<f64> = r.iox.iter().map(|x| x.startup).collect();
                let fl = self
                    .floor
                    .iter()
                    .find(|f| f.n == *n)
                    .map_or("—".into(), |f| format!("{:.3}", f.startup_s));
                let _ = writeln!(
                    o,
                    "| {n} | {:.3} | {:.3} | {:.3} | {fl} |",
                    median(&v),
                    v.iter().copied().fold(f64::INFINITY, f64::min),
                    max(&v)
                );
            }
            let _ = writeln!(o);
        }
        if !self.memory.is_empty() {
            let _ = writeln!(o, "## 3. Memory per robot process (smaps_rollup, MiB)\n");
            let _ = writeln!(o, "| N | robots sampled (alive for the medium) | private median | private max | RSS median | PSS median | medium private | supervisor private | medium fds (per robot) | supervisor started with soft NOFILE | medium's NOFILE (soft hard) |");
            let _ = writeln!(
                o,
                "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
            );
            for m in &self.memory {
                let _ = writeln!(
                    o,
                    "| {} | {} ({}) | {:.2} | {:.2} | {:.2} | {:.2} | {:.1} | {:.1} | {} ({:.1}) | {} | {} |",
                    m.n,
                    m.private_mib.len(),
                    m.alive,
                    median(&m.private_mib),
                    max(&m.private_mib),
                    median(&m.rss_mib),
                    median(&m.pss_mib),
                    m.medium_private_mib,
                    m.supervisor_private_mib,
                    m.medium_fds,
                    m.medium_fds as f64 / f64::from(m.n),
                    m.started_soft,
                    m.medium_nofile
                );
            }
            let _ = writeln!(o, "\nPrivate = Private_Clean + Private_Dirty (pages mapped by this process alone, shared memory included), sampled after 20 ticks.\n");
        }
        if !self.floor.is_empty() || !self.bell.is_empty() {
            let _ = writeln!(o, "## 4. The floor: bare wake-up ping 1 → N processes → 1, and the full system against it\n");
            let _ = writeln!(o, "Doorbell floor: one futex segment, `expect(N)` + one ring per group of 32 (`ring_group_of`, as the lockstep medium), each child `post(id)`; parent and children on one CPU when `affinity = auto` pins a lockstep run of N (as the system). The system wakes up this way: its ratio to this floor is the target. iceoryx2-event floor: one event service pair per child, WaitSets, no pinning (the former wake-up path), for reference.\n");
            let _ = writeln!(o, "| N | doorbell floor rounds/s | round p50 µs | round p99 µs | 20 ms timeouts | doorbell floor CPU | system ticks/s | system pinned | doorbell floor / system | ≤ 1.5× | iceoryx2-event floor rounds/s | event round p50 µs | event round p99 µs | lost wake-ups recovered | parent fds | event floor / system |");
            let _ = writeln!(
                o,
                "|---:|---:|---:|---:|---:|---|---:|---|---:|---|---:|---:|---:|---:|---:|---:|"
            );
            let mut ns: Vec<u32> = self
                .bell
                .iter()
                .map(|b| b.n)
                .chain(self.floor.iter().map(|f| f.n))
                .collect();
            ns.sort_unstable();
            ns.dedup();
            let dash = || "—".to_string();
            for n in ns {
                let sys = self.iox_tps(n);
                let b = self.bell.iter().find(|b| b.n == n);
                let f = self.floor.iter().find(|f| f.n == n);
                let b_ratio = b.zip(sys).map(|(b, s)| b.rounds_per_s / s);
                let f_ratio = f.zip(sys).map(|(f, s)| f.rounds_per_s / s);
                let _ = writeln!(
                    o,
                    "| {n} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                    b.map_or(dash(), |b| fmt_rate(b.rounds_per_s)),
                    b.map_or(dash(), |b| format!("{:.1}", b.p50_us)),
                    b.map_or(dash(), |b| format!("{:.1}", b.p99_us)),
                    b.map_or(dash(), |b| b.timeouts.to_string()),
                    b.map_or(dash(), |b| b.cpu.map_or("not pinned".into(), |c| format!("CPU {c}"))),
                    sys.map_or(dash(), fmt_rate),
                    self.system.get(&n).map_or(dash(), |r| pinned(&r.iox)),
                    b_ratio.map_or(dash(), |r| format!("{r:.1}×")),
                    b_ratio.map_or("—", |r| verdict(r <= 1.5)),
                    f.map_or(dash(), |f| fmt_rate(f.rounds_per_s)),
                    f.map_or(dash(), |f| format!("{:.1}", f.p50_us)),
                    f.map_or(dash(), |f| format!("{:.1}", f.p99_us)),
                    f.map_or(dash(), |f| f.recovered.to_string()),
                    f.map_or(dash(), |f| f.parent_fds.to_string()),
                    f_ratio.map_or(dash(), |r| format!("{r:.1}×")),
                );
            }
            let _ = writeln!(o);
        }
        if !self.frames.is_empty() {
            let _ = writeln!(
                o,
                "## 5. One frame medium → robot → medium (round trip, µs, p50 / p99)\n"
            );
            let _ = writeln!(o, "| payload | iceoryx2 events + WaitSet | Unix socket (blocking) | iceoryx2 / UDS (p50) | iceoryx2, both on one CPU | UDS, both on one CPU | iceoryx2 / UDS on one CPU (p50) | iceoryx2 + doorbell (the system's path) | doorbell / UDS (p50) | iceoryx2 + doorbell, one CPU | doorbell / UDS on one CPU (p50) | iceoryx2 busy-poll | round trips each |");
            let _ = writeln!(
                o,
                "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
            );
            let pq = |s: &Stats| {
                if s.n == 0 {
                    "—".to_string()
                } else {
                    format!("{:.1} / {:.1}", s.p50_us, s.p99_us)
                }
            };
            for f in &self.frames {
                let _ = writeln!(
                    o,
                    "| {} | {} | {} | {:.2} | {} | {} | {:.2} | {} | {:.2} | {} | {:.2} | {} | {} |",
                    human_size(f.size),
                    pq(&f.iox),
                    pq(&f.uds),
                    f.iox.p50_us / f.uds.p50_us,
                    pq(&f.iox_one),
                    pq(&f.uds_one),
                    f.iox_one.p50_us / f.uds_one.p50_us,
                    pq(&f.bell),
                    f.bell.p50_us / f.uds.p50_us,
                    pq(&f.bell_one),
                    f.bell_one.p50_us / f.uds_one.p50_us,
                    pq(&f.spin),
                    f.iox.n
                );
            }
            let t: u64 = self.frames.iter().map(|f| f.iox_timeouts).sum();
            let _ = writeln!(o, "\nBoth sides copy the payload in and out (iceoryx2: into the loaned sample and out of the received one; UDS: write and read). iceoryx2 waits that hit the {} ms bound (lost wake-ups): {t}.\n", CHILD_WAKE.as_millis());
        }
        let _ = writeln!(o, "## RLIMIT_NOFILE\n\n{}\n", self.nofile);
        let _ = writeln!(o, "## Targets\n");
        let _ = writeln!(o, "| target | measured | |\n|---|---|---|");
        let mut t = |name: &str, measured: Option<String>, ok: Option<bool>| {
            let _ = writeln!(
                o,
                "| {name} | {} | {} |",
                measured.unwrap_or_else(|| "not measured".into()),
                ok.map_or("", verdict)
            );
        };
        let tried_iox_1k = self.system.get(&1000).is_some_and(|r| r.iox.is_empty());
        let failed = || Some("no valid run (see Failures)".to_string());
        let i20 = self.iox_tps(20);
        t(
            "lockstep iceoryx2, 20 robots ≥ 5,000 ticks/s",
            i20.map(|v| format!("{} ticks/s", fmt_rate(v))),
            i20.map(|v| v >= 5000.0),
        );
        let i1k = self.iox_tps(1000);
        t(
            "1,000 robot processes ≥ 100 ticks/s",
            i1k.map(|v| format!("{} ticks/s", fmt_rate(v))).or_else(|| {
                if tried_iox_1k {
                    failed()
                } else {
                    None
                }
            }),
            i1k.map(|v| v >= 100.0).or(tried_iox_1k.then_some(false)),
        );
        let r20 = i20.zip(self.inproc_tps(20)).map(|(a, b)| b / a);
        t(
            "20 robots multi-process within 5× of inproc",
            r20.map(|r| format!("inproc {r:.1}× faster")),
            r20.map(|r| r <= 5.0),
        );
        let p100k = self.inproc_tps(100_000);
        t(
            "inproc 100,000 robots ≥ 10 ticks/s (improved)",
            p100k.map(|v| format!("{} ticks/s", fmt_rate(v))),
            p100k.map(|v| v >= 10.0),
        );
        let s1k = self.startup(1000);
        t(
            "1,000 robots up and registered ≤ 5 s",
            s1k.map(|v| format!("{v:.2} s"))
                .or_else(|| if tried_iox_1k { failed() } else { None }),
            s1k.map(|v| v <= 5.0).or(tried_iox_1k.then_some(false)),
        );
        let worst_mem = self
            .memory
            .iter()
            .map(|m| max(&m.private_mib))
            .fold(f64::NAN, f64::max);
        t(
            "≤ 4 MiB private memory per robot",
            (!self.memory.is_empty()).then(|| format!("max {worst_mem:.2} MiB")),
            (!self.memory.is_empty()).then_some(worst_mem <= 4.0),
        );
        let worst_floor = self
            .bell
            .iter()
            .filter_map(|f| self.iox_tps(f.n).map(|s| (f.n, f.rounds_per_s / s)))
            .fold(None, |a: Option<(u32, f64)>, b| {
                if a.is_none_or(|a| b.1 > a.1) {
                    Some(b)
                } else {
                    a
                }
            });
        t(
            "full system within 1.5× of the doorbell floor at every N",
            worst_floor.map(|(n, r)| format!("worst {r:.1}× at N = {n}")),
            worst_floor.map(|(_, r)| r <= 1.5),
        );
        let worst_event = self
            .floor
            .iter()
            .filter_map(|f| self.iox_tps(f.n).map(|s| (f.n, f.rounds_per_s / s)))
            .max_by(|a, b| a.1.total_cmp(&b.1));
        t(
            "(reference) full system against the iceoryx2-event floor",
            worst_event.map(|(n, r)| format!("worst {r:.1}× at N = {n}")),
            None,
        );
        let spread = |p: Vec<f64>| max(&p) / p.iter().copied().fold(f64::INFINITY, f64::min);
        // iceoryx2 events (the former path), then the system's path (pub-sub woken by the
        // doorbell), each against the socket, spread and on one CPU, and flat in size.
        type Path = fn(&FrameRow) -> (&Stats, &Stats);
        let paths: [(&str, Path); 2] = [
            ("iceoryx2 frame exchange", |f| (&f.iox, &f.iox_one)),
            ("iceoryx2 + doorbell (the system's path)", |f| {
                (&f.bell, &f.bell_one)
            }),
        ];
        for (name, path) in paths {
            let measured = !self.frames.is_empty() && self.frames.iter().all(|f| path(f).0.n > 0);
            let ratios = |one: bool| {
                self.frames
                    .iter()
                    .map(|f| {
                        let (s, s1) = path(f);
                        let r = if one {
                            s1.p50_us / f.uds_one.p50_us
                        } else {
                            s.p50_us / f.uds.p50_us
                        };
                        format!("{} {r:.2}×", human_size(f.size))
                    })
                    .collect::<Vec<_>>()
                    .join(", ")
            };
            let ok = measured.then(|| self.frames.iter().all(|f| path(f).0.p50_us <= f.uds.p50_us));
            let one_ok = self
                .frames
                .iter()
                .all(|f| path(f).1.p50_us <= f.uds_one.p50_us);
            t(
                &format!("{name} no slower than UDS at any size (p50 ratio / UDS)"),
                ok.map(|_| {
                    format!(
                        "{}; both on one CPU: {} ({})",
                        ratios(false),
                        ratios(true),
                        if one_ok { "met" } else { "missed" }
                    )
                }),
                ok,
            );
            let flat = (measured && self.frames.len() >= 2)
                .then(|| spread(self.frames.iter().map(|f| path(f).0.p50_us).collect()));
            let flat_one = spread(self.frames.iter().map(|f| path(f).1.p50_us).collect());
            let flat_uds = spread(self.frames.iter().map(|f| f.uds.p50_us).collect());
            t(
                "… and flat in size (largest / smallest p50, ≤ 1.5)",
                flat.map(|r| format!("{r:.2} (one CPU {flat_one:.2}; UDS {flat_uds:.2})")),
                flat.map(|r| r <= 1.5),
            );
        }
        let _ = writeln!(o, "\n## Left behind\n");
        if self.leftovers.is_empty() {
            let _ = writeln!(o, "Nothing: every child reaped, no zombie, no iceoryx2 or doorbell file of the bench or of its {} supervisor runs in /dev/shm (iceoryx2's root {} included).", self.supervisor_pids.len(), ipc::ROOT_PATH);
        } else {
            for l in &self.leftovers {
                let _ = writeln!(o, "- {l}");
            }
        }
        if !self.failures.is_empty() {
            let _ = writeln!(o, "\n## Failures\n");
            for f in &self.failures {
                let _ = writeln!(o, "- {f}");
            }
        }
        o
    }
}

fn human_size(b: usize) -> String {
    if b >= 1024 {
        format!("{} KiB", b / 1024)
    } else {
        format!("{b} B")
    }
}

// ---------------------------------------------------------------------------------------
// Orchestration
// ---------------------------------------------------------------------------------------

fn target_dir() -> Option<PathBuf> {
    // <target>/release/deps/performance-<hash>
    let exe = std::env::current_exe().ok()?;
    Some(exe.parent()?.parent()?.parent()?.to_path_buf())
}

/// Builds the three release binaries and returns their folder. The smoke run builds them
/// in its own profile, next to the supervisor cargo built for this test target: `cargo
/// test --workspace` builds no `robot-agent` or `radio-medium` binary (those packages have
/// no integration test), and the `tests` package builds them the same way.
fn build_binaries(build: bool, smoke: bool) -> Result<PathBuf> {
    let dir = if smoke {
        Path::new(env!("CARGO_BIN_EXE_supervisor"))
            .parent()
            .context("locating the supervisor binary's folder")?
            .to_path_buf()
    } else {
        let exe = std::env::current_exe()?;
        exe.parent()
            .and_then(Path::parent)
            .context("locating target/release")?
            .to_path_buf()
    };
    if build {
        cargo_build(!smoke || !cfg!(debug_assertions))?;
    }
    for b in ["supervisor", "robot-agent", "radio-medium"] {
        if !dir.join(b).is_file() {
            if smoke {
                bail!(
                    "{} not found: the bench smoke test needs every binary of the workspace; run the tests for the whole workspace (`cargo test --workspace`)",
                    dir.join(b).display()
                );
            }
            bail!("{} not found", dir.join(b).display());
        }
    }
    Ok(dir)
}

fn cargo_build(release: bool) -> Result<()> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .context("workspace root")?;
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| env!("CARGO").into());
    let profile = if release {
        "--release"
    } else {
        "--profile=dev"
    };
    eprintln!("bench: cargo build {profile} -p supervisor -p robot-agent -p radio-medium");
    let st = Command::new(cargo)
        .current_dir(root)
        .args([
            "build",
            profile,
            "--bins",
            "-p",
            "supervisor",
            "-p",
            "robot-agent",
            "-p",
            "radio-medium",
        ])
        .status()
        .context("running cargo build")?;
    if !st.success() {
        bail!("building the binaries failed ({st})");
    }
    Ok(())
}

/// Raises the soft RLIMIT_NOFILE to the hard limit; returns (before, after, hard).
/// The 1, 5 and 15 minute load averages.
fn loadavg() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|l| l.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_default()
}

/// Raises RLIMIT_NOFILE for the bench and everything it starts: the hard limit to at least
/// [`WANT_NOFILE`] where the kernel allows it (root), the soft limit to the hard one.
/// Returns (soft before, hard before, soft after, hard after).
fn raise_nofile() -> (u64, u64, u64, u64) {
    use nix::sys::resource::{getrlimit, setrlimit, Resource};
    let Ok((soft, hard)) = getrlimit(Resource::RLIMIT_NOFILE) else {
        return (0, 0, 0, 0);
    };
    if hard < WANT_NOFILE && setrlimit(Resource::RLIMIT_NOFILE, WANT_NOFILE, WANT_NOFILE).is_ok() {
        // Raised both (privileged).
    } else if soft < hard {
        let _ = setrlimit(Resource::RLIMIT_NOFILE, hard, hard);
    }
    let (s2, h2) = getrlimit(Resource::RLIMIT_NOFILE).unwrap_or((soft, hard));
    (soft, hard, s2, h2)
}

struct Ctx {
    bins: PathBuf,
    scratch: PathBuf,
    counter: std::cell::Cell<u32>,
}

impl Ctx {
    fn out_dir(&self, tag: &str) -> PathBuf {
        let c = self.counter.get();
        self.counter.set(c + 1);
        self.scratch.join(format!("{c:03}-{tag}"))
    }
}

fn run_all(plan: &Plan, report: &mut Report) -> Result<()> {
    let (soft0, hard0, soft1, hard1) = raise_nofile();
    report.nofile = format!("The bench found RLIMIT_NOFILE soft {soft0} / hard {hard0} and set it to soft {soft1} / hard {hard1} before starting any child (part 1, part 4 and part 5 children inherit it; part 3 starts the supervisor with soft 1024 to exercise its own raise).");
    let scratch = std::env::temp_dir().join(format!("swarm-bench-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&scratch);
    std::fs::create_dir_all(&scratch)?;
    let result = (|| -> Result<()> {
        let needs_bins = plan.wants("system") || plan.wants("memory");
        let ctx = Ctx {
            bins: if needs_bins {
                build_binaries(!plan.no_build, plan.smoke)?
            } else {
                PathBuf::new()
            },
            scratch: scratch.clone(),
            counter: 0.into(),
        };
        if plan.wants("system") {
            report.load.push(("system".into(), loadavg()));
            part_system(plan, &ctx, report);
        }
        if plan.wants("memory") {
            report.load.push(("memory".into(), loadavg()));
            for &n in &plan.memory {
                eprintln!("bench: memory at N = {n}");
                // First as a user would start it (soft limit 1024): the supervisor must raise
                // the limit itself. If that fails, say so and measure with the bench's limit.
                match measure_memory(&ctx, n, true, report) {
                    Ok(m) => report.memory.push(m),
                    Err(e) => {
                        let _ = write!(
                            report.nofile,
                            " **Started with soft limit 1024, the {n}-robot run failed**: {e:#}."
                        );
                        eprintln!("bench:   failed with soft limit 1024 ({e:#}); again with the bench's limit");
                        match measure_memory(&ctx, n, false, report) {
                            Ok(m) => report.memory.push(m),
                            Err(e) => report.failures.push(format!("memory at N = {n}: {e:#}")),
                        }
                    }
                }
            }
        }
        if plan.wants("floor") {
            report.load.push(("floor".into(), loadavg()));
            for &n in &plan.floor {
                eprintln!("bench: doorbell floor at N = {n}");
                match floor_doorbell(n, plan.floor_secs, report) {
                    Ok(b) => {
                        eprintln!(
                            "bench:   {} rounds/s, cpu {:?}",
                            fmt_rate(b.rounds_per_s),
                            b.cpu
                        );
                        report.bell.push(b)
                    }
                    Err(e) => report
                        .failures
                        .push(format!("doorbell floor at N = {n}: {e:#}")),
                }
                eprintln!("bench: iceoryx2-event floor at N = {n}");
                match floor(n, plan.floor_secs, report) {
                    Ok(f) => {
                        eprintln!(
                            "bench:   {} rounds/s, start-up {:.3} s",
                            fmt_rate(f.rounds_per_s),
                            f.startup_s
                        );
                        report.floor.push(f)
                    }
                    Err(e) => report
                        .failures
                        .push(format!("iceoryx2-event floor at N = {n}: {e:#}")),
                }
            }
            if let Some(f) = report.floor.iter().max_by_key(|f| f.n) {
                let _ = write!(report.nofile, " The iceoryx2-event floor parent held {} fds at N = {} (one listener socket per child, plus notifier sockets and the epoll fd).", f.parent_fds, f.n);
            }
        }
        if plan.wants("frames") {
            report.load.push(("frames".into(), loadavg()));
            for &size in &FRAME_SIZES {
                eprintln!("bench: frame exchange at {}", human_size(size));
                match frames(size, plan.frame_round_trips, &scratch, report) {
                    Ok(f) => report.frames.push(f),
                    Err(e) => report.failures.push(format!("frames at {size} B: {e:#}")),
                }
            }
        }
        Ok(())
    })();
    let _ = std::fs::remove_dir_all(&scratch);
    report.load.push(("end".into(), loadavg()));
    check_leftovers(report);
    result
}

// ---------------------------------------------------------------------------------------
// Parts 1 and 2: the real supervisor
// ---------------------------------------------------------------------------------------

/// A first guess of ticks/s, to choose the step count of the first repetition.
fn guess_tps(n: u32, iox: bool) -> f64 {
    let n = f64::from(n);
    if iox {
        (40_000.0 / n).min(4000.0)
    } else {
        (200_000.0 / n).min(20_000.0)
    }
}

fn steps_for(tps: f64, secs: f64) -> u64 {
    ((tps * secs).round() as u64).clamp(10, 200_000)
}

fn part_system(plan: &Plan, ctx: &Ctx, report: &mut Report) {
    for &n in &plan.both {
        let mut row = SystemRow::default();
        let mut steps = [
            steps_for(guess_tps(n, true), plan.target_secs),
            steps_for(guess_tps(n, false), plan.target_secs),
        ];
        let mut failed = [false; 2];
        for rep in 0..plan.reps {
            for (k, t) in ["iceoryx2", "inproc"].iter().enumerate() {
                if failed[k] {
                    continue;
                }
                eprintln!("bench: {t} N = {n} rep {} steps {}", rep + 1, steps[k]);
                match run_supervisor(ctx, n, steps[k], t, report) {
                    Ok(r) => {
                        eprintln!(
                            "bench:   {} ticks/s, start-up {:.3} s",
                            fmt_rate(r.tps),
                            r.startup
                        );
                        if r.tps > 0.0 {
                            steps[k] = steps_for(r.tps, plan.target_secs);
                        }
                        if k == 0 {
                            row.iox.push(r)
                        } else {
                            row.inproc.push(r)
                        }
                    }
                    Err(e) => {
                        // A failure repeats itself; do not spend the time budget on it.
                        failed[k] = true;
                        report.failures.push(format!(
                            "{t} N = {n} rep {}: {e:#} (further repetitions skipped)",
                            rep + 1
                        ))
                    }
                }
            }
        }
        report.system.insert(n, row);
    }
    for &(n, fixed) in &plan.inproc_only {
        let mut row = SystemRow::default();
        let mut steps = fixed.unwrap_or_else(|| steps_for(guess_tps(n, false), plan.target_secs));
        for rep in 0..plan.reps {
            eprintln!("bench: inproc N = {n} rep {} steps {steps}", rep + 1);
            match run_supervisor(ctx, n, steps, "inproc", report) {
                Ok(r) => {
                    eprintln!(
                        "bench:   {} ticks/s (process {:.1} s)",
                        fmt_rate(r.tps),
                        r.process_secs
                    );
                    if fixed.is_none() && r.tps > 0.0 {
                        steps = steps_for(r.tps, plan.target_secs);
                    }
                    row.inproc.push(r)
                }
                Err(e) => report
                    .failures
                    .push(format!("inproc N = {n} rep {}: {e:#}", rep + 1)),
            }
        }
        report.system.insert(n, row);
    }
}

fn supervisor_command(ctx: &Ctx, n: u32, steps: u64, transport: &str, out: &Path) -> Command {
    let mut c = Command::new(ctx.bins.join("supervisor"));
    c.env("SWARM_BIN_DIR", &ctx.bins)
        .args([
            "run",
            "--robots",
            &n.to_string(),
            "--steps",
            &steps.to_string(),
            "--algorithm",
            "improved",
            "--transport",
            transport,
            "--out",
        ])
        .arg(out)
        .stdin(Stdio::null())
        .stdout(Stdio::null());
    c
}

fn wait_timeout(child: &mut Child, limit: Duration) -> Result<Option<ExitStatus>> {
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

/// Stops a child that overran: SIGTERM, then SIGKILL; always reaps it.
fn stop_child(child: &mut Child, grace: Duration) {
    signal(child.id(), Signal::SIGTERM);
    if !matches!(wait_timeout(child, grace), Ok(Some(_))) {
        let _ = child.kill();
        let _ = child.wait();
    }
}

fn signal(pid: u32, sig: Signal) {
    let _ = nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid as i32), sig);
}

fn run_supervisor(
    ctx: &Ctx,
    n: u32,
    steps: u64,
    transport: &str,
    report: &mut Report,
) -> Result<RunResult> {
    let out = ctx.out_dir(&format!("{transport}-{n}"));
    let err_path = ctx.scratch.join(format!(
        "{}.stderr",
        out.file_name().unwrap().to_string_lossy()
    ));
    let mut c = supervisor_command(ctx, n, steps, transport, &out);
    c.stderr(std::fs::File::create(&err_path)?);
    let t0 = Instant::now();
    let mut child = c.spawn().context("starting supervisor")?;
    let pid = child.id();
    report.supervisor_pids.push(pid);
    let limit = Duration::from_secs(120) + Duration::from_millis(40 * u64::from(n));
    let status = match wait_timeout(&mut child, limit)? {
        Some(s) => s,
        None => {
            stop_child(&mut child, Duration::from_secs(10));
            bail!("supervisor overran {limit:?}");
        }
    };
    let process_secs = t0.elapsed().as_secs_f64();
    check_run_clean(pid, report);
    if !status.success() {
        let err = std::fs::read_to_string(&err_path).unwrap_or_default();
        bail!(
            "supervisor exited with {status}: {}",
            err.lines().rev().take(5).collect::<Vec<_>>().join(" / ")
        );
    }
    let s: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("summary.json")).context("reading summary.json")?,
    )?;
    if s["reason"] != "completed" {
        bail!("run ended with reason {}", s["reason"]);
    }
    // Ticks of a fleet the medium declared dead are not ticks of a fleet.
    let alive = s["final"]["alive"].as_u64().unwrap_or(0);
    if alive != u64::from(n) {
        bail!(
            "only {alive} of {n} robots alive at the end (events {}); ticks/s {:.0} not counted",
            s["events"],
            s["ticks_per_second"].as_f64().unwrap_or(0.0)
        );
    }
    let r = RunResult {
        tps: s["ticks_per_second"].as_f64().context("ticks_per_second")?,
        startup: s["startup_seconds"].as_f64().context("startup_seconds")?,
        steps,
        misses: s["deadline_misses"].as_u64().unwrap_or(0),
        process_secs,
        cpu: s["cpu"].as_u64(),
    };
    let _ = std::fs::remove_dir_all(&out);
    let _ = std::fs::remove_file(&err_path);
    Ok(r)
}

/// Live processes started by supervisor `pid` (they carry `--parent-pid <pid>`).
fn children_of_run(pid: u32) -> Vec<(u32, String)> {
    let mut out = vec![];
    let Ok(entries) = std::fs::read_dir("/proc") else {
        return out;
    };
    let want = pid.to_string();
    for e in entries.flatten() {
        let Some(p) = e.file_name().to_str().and_then(|s| s.parse::<u32>().ok()) else {
            continue;
        };
        let Ok(cmd) = std::fs::read(format!("/proc/{p}/cmdline")) else {
            continue;
        };
        let args: Vec<String> = cmd
            .split(|&b| b == 0)
            .map(|a| String::from_utf8_lossy(a).into_owned())
            .collect();
        if args
            .windows(2)
            .any(|w| w[0] == "--parent-pid" && w[1] == want)
        {
            let name = Path::new(&args[0])
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            out.push((p, name));
        }
    }
    out
}

/// Every file under /dev/shm and /tmp/iceoryx2 whose name starts with `stem`.
fn files_with_stem(stem: &str) -> Vec<PathBuf> {
    radio_medium::cleanup::files_with_prefix(&radio_medium::cleanup::iceoryx2_dirs(), stem)
}

fn check_run_clean(pid: u32, report: &mut Report) {
    // The supervisor reaps its children before it exits; give the kernel a moment.
    let start = Instant::now();
    while !children_of_run(pid).is_empty() && start.elapsed() < Duration::from_secs(3) {
        std::thread::sleep(Duration::from_millis(20));
    }
    let left = children_of_run(pid);
    if !left.is_empty() {
        report.leftovers.push(format!(
            "supervisor {pid} left {} processes: {:?}",
            left.len(),
            left.iter().take(5).collect::<Vec<_>>()
        ));
        for (p, _) in left {
            signal(p, Signal::SIGKILL);
        }
    }
    let files = files_with_stem(&format!("{}{pid}_", ipc::PREFIX_STEM));
    if !files.is_empty() {
        report.leftovers.push(format!(
            "supervisor {pid} left {} iceoryx2 files, e.g. {}",
            files.len(),
            files[0].display()
        ));
    }
}

// ---------------------------------------------------------------------------------------
// Part 3: memory
// ---------------------------------------------------------------------------------------

/// (Rss, Pss, Private_Clean + Private_Dirty) of process `pid`, MiB.
fn smaps_rollup(pid: u32) -> Option<(f64, f64, f64)> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/smaps_rollup")).ok()?;
    let kb = |key: &str| -> f64 {
        text.lines()
            .find_map(|l| {
                l.strip_prefix(key)
                    .and_then(|r| r.trim_start_matches(':').split_whitespace().next())
                    .and_then(|v| v.parse::<f64>().ok())
            })
            .unwrap_or(0.0)
    };
    Some((
        kb("Rss") / 1024.0,
        kb("Pss") / 1024.0,
        (kb("Private_Clean") + kb("Private_Dirty")) / 1024.0,
    ))
}

fn measure_memory(ctx: &Ctx, n: u32, low_soft: bool, report: &mut Report) -> Result<MemRow> {
    let out = ctx.out_dir(&format!("memory-{n}"));
    let mut c = supervisor_command(ctx, n, 100_000_000, "iceoryx2", &out);
    let err_path = ctx.scratch.join(format!(
        "{}.stderr",
        out.file_name().unwrap().to_string_lossy()
    ));
    c.stderr(std::fs::File::create(&err_path)?);
    // Start it with the usual default soft limit, so the run shows the supervisor raising it.
    // SAFETY: only async-signal-safe calls (getrlimit, setrlimit) between fork and exec.
    if low_soft {
        unsafe {
            c.pre_exec(|| {
                use nix::sys::resource::{getrlimit, setrlimit, Resource};
                if let Ok((_, hard)) = getrlimit(Resource::RLIMIT_NOFILE) {
                    let _ = setrlimit(Resource::RLIMIT_NOFILE, 1024.min(hard), hard);
                }
                Ok(())
            });
        }
    }
    let mut child = c.spawn().context("starting supervisor")?;
    let pid = child.id();
    report.supervisor_pids.push(pid);
    let result = (|| -> Result<MemRow> {
        // Every robot registered and 20 ticks done.
        let metrics = out.join("metrics.csv");
        let alive;
        let start = Instant::now();
        loop {
            let rows = std::fs::read_to_string(&metrics)
                .map_or(0, |t| t.lines().count().saturating_sub(1));
            if rows >= 20 {
                // The medium's view of the fleet at the last tick written.
                let text = std::fs::read_to_string(&metrics).unwrap_or_default();
                alive = text
                    .lines()
                    .last()
                    .and_then(|l| l.split(',').nth(1))
                    .and_then(|a| a.parse::<u32>().ok())
                    .unwrap_or(0);
                if alive != n && low_soft {
                    bail!("after 20 ticks the medium counts {alive} of {n} robots alive");
                }
                break;
            }
            if let Some(s) = child.try_wait()? {
                let err = std::fs::read_to_string(&err_path).unwrap_or_default();
                let last: Vec<&str> = err
                    .lines()
                    .filter(|l| !l.trim().is_empty() && l.len() < 300)
                    .rev()
                    .take(3)
                    .collect();
                bail!("supervisor exited early with {s}: {}", last.join(" / "));
            }
            if start.elapsed() > Duration::from_secs(120) {
                bail!("no 20 ticks within 120 s");
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        std::thread::sleep(Duration::from_millis(300));
        let kids = children_of_run(pid);
        let mut row = MemRow {
            n,
            private_mib: vec![],
            rss_mib: vec![],
            pss_mib: vec![],
            medium_private_mib: f64::NAN,
            medium_fds: 0,
            medium_nofile: String::new(),
            supervisor_private_mib: smaps_rollup(pid).map_or(f64::NAN, |m| m.2),
            started_soft: String::new(),
            alive,
        };
        for (p, name) in &kids {
            let Some((rss, pss, private)) = smaps_rollup(*p) else {
                continue;
            };
            if name == "robot-agent" {
                row.rss_mib.push(rss);
                row.pss_mib.push(pss);
                row.private_mib.push(private);
            } else if name == "radio-medium" {
                row.medium_private_mib = private;
                row.medium_fds =
                    std::fs::read_dir(format!("/proc/{p}/fd")).map_or(0, |d| d.count());
                row.medium_nofile = std::fs::read_to_string(format!("/proc/{p}/limits"))
                    .ok()
                    .and_then(|l| {
                        l.lines()
                            .find(|l| l.starts_with("Max open files"))
                            .map(|l| {
                                l.split_whitespace()
                                    .skip(3)
                                    .take(2)
                                    .collect::<Vec<_>>()
                                    .join(" ")
                            })
                    })
                    .unwrap_or_default();
            }
        }
        if row.private_mib.len() != n as usize {
            bail!("found {} of {n} robot processes", row.private_mib.len());
        }
        Ok(row)
    })();
    // SIGTERM to the supervisor: it tears the run down.
    signal(pid, Signal::SIGTERM);
    if !matches!(
        wait_timeout(&mut child, Duration::from_secs(30)),
        Ok(Some(_))
    ) {
        report.leftovers.push(format!(
            "memory run {pid} did not stop within 30 s of SIGTERM; killed"
        ));
        let _ = child.kill();
        let _ = child.wait();
    }
    check_run_clean(pid, report);
    let _ = std::fs::remove_dir_all(&out);
    let _ = std::fs::remove_file(&err_path);
    let mut result = result;
    if let Ok(r) = result.as_mut() {
        r.started_soft = if low_soft {
            "1024".into()
        } else {
            "bench's".into()
        };
    }
    result
}

// ---------------------------------------------------------------------------------------
// Part 4: the floor
// ---------------------------------------------------------------------------------------

fn service_name(s: &str) -> Result<ServiceName> {
    s.try_into()
        .map_err(|e| anyhow!("service name {s:?}: {e:?}"))
}

fn fresh_prefix(report: &mut Report) -> String {
    let p = ipc::run_prefix(std::process::id(), rand::random::<u32>());
    report.prefixes.push(p.clone());
    p
}

fn count_fds() -> usize {
    std::fs::read_dir("/proc/self/fd").map_or(0, |d| d.count())
}

fn spawn_child(role: &str, prefix: &str, id: u32, extra: &[(&str, String)]) -> Result<Child> {
    let mut c = Command::new(std::env::current_exe()?);
    c.env(CHILD_ENV, role)
        .env(PREFIX_ENV, prefix)
        .env(ID_ENV, id.to_string())
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::inherit());
    for (k, v) in extra {
        c.env(k, v);
    }
    c.spawn()
        .with_context(|| format!("starting child {role} {id}"))
}

/// Waits for every child to exit within `grace`, then SIGKILLs and reaps the rest.
fn reap_children(children: &mut Vec<Child>, grace: Duration, report: &mut Report) {
    let start = Instant::now();
    let mut left: Vec<Child> = std::mem::take(children);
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

fn floor(n: u32, secs: f64, report: &mut Report) -> Result<FloorRow> {
    let prefix = fresh_prefix(report);
    let mut children = Vec::new();
    let r = floor_inner(n, secs, &prefix, &mut children, report);
    reap_children(&mut children, Duration::from_secs(10), report);
    radio_medium::cleanup::remove_run_files(&prefix);
    r
}

fn floor_inner(
    n: u32,
    secs: f64,
    prefix: &str,
    children: &mut Vec<Child>,
    report: &mut Report,
) -> Result<FloorRow> {
    // Start-up as for the real fleet: creating every service, starting every process,
    // every child's hello.
    let t_start = Instant::now();
    let config = ipc::config(prefix).map_err(anyhow::Error::msg)?;
    let node = NodeBuilder::new()
        .config(&config)
        .create::<Service>()
        .context("node")?;
    let mut notifiers: Vec<Notifier<Service>> = Vec::with_capacity(n as usize);
    let mut listeners: Vec<Listener<Service>> = Vec::with_capacity(n as usize);
    for i in 0..n {
        let ping = node
            .service_builder(&service_name(&format!("floor/ping/{i}"))?)
            .event()
            .max_notifiers(1)
            .max_listeners(1)
            .max_nodes(2)
            .create()?;
        let pong = node
            .service_builder(&service_name(&format!("floor/pong/{i}"))?)
            .event()
            .max_notifiers(1)
            .max_listeners(1)
            .max_nodes(2)
            .create()?;
        notifiers.push(ping.notifier_builder().create()?);
        listeners.push(pong.listener_builder().create()?);
    }
    let waitset = WaitSetBuilder::new().create::<Service>()?;
    let mut ids = BTreeMap::new();
    let mut guards = Vec::with_capacity(n as usize);
    for (i, l) in listeners.iter().enumerate() {
        let g = waitset.attach_notification(l)?;
        ids.insert(WaitSetAttachmentId::from_guard(&g), i);
        guards.push(g);
    }
    for i in 0..n {
        children.push(spawn_child("floor", prefix, i, &[])?);
    }
    let mut answered = vec![false; n as usize];
    let mut recovered = 0u64;
    // One round: wait until every child with `answered == false` notified.
    let collect = |answered: &mut [bool], limit: Duration, recovered: &mut u64| -> Result<()> {
        let mut pending = answered.iter().filter(|a| !**a).count();
        let start = Instant::now();
        let mut fired = Vec::with_capacity(answered.len());
        while pending > 0 {
            if start.elapsed() > limit {
                bail!(
                    "{pending} of {} children did not answer within {limit:?}",
                    answered.len()
                );
            }
            fired.clear();
            let r = waitset.wait_and_process_once_with_timeout(
                |id| {
                    if let Some(&i) = ids.get(&id) {
                        fired.push(i);
                    }
                    CallbackProgression::Continue
                },
                PARENT_WAKE,
            );
            match r {
                Ok(WaitSetRunResult::TerminationRequest) => bail!("interrupted"),
                Ok(_) => {}
                Err(e) => bail!("waitset: {e:?}"),
            }
            if fired.is_empty() {
                // A timeout: look at everyone still pending (a wake-up can be lost).
                *recovered += 1;
                fired.extend((0..answered.len()).filter(|&i| !answered[i]));
            }
            for &i in &fired {
                let got = listeners[i].try_wait(|_| {})?;
                if got > 0 && !answered[i] {
                    answered[i] = true;
                    pending -= 1;
                }
            }
        }
        Ok(())
    };
    // Hellos: every child up and connected.
    collect(
        &mut answered,
        Duration::from_secs(60) + Duration::from_millis(30 * u64::from(n)),
        &mut recovered,
    )?;
    let startup_s = t_start.elapsed().as_secs_f64();
    recovered = 0;
    let parent_fds = count_fds();
    let round = |answered: &mut [bool], recovered: &mut u64| -> Result<()> {
        answered.iter_mut().for_each(|a| *a = false);
        for nt in &notifiers {
            nt.notify_with_custom_event_id(EventId::new(PING))?;
        }
        collect(answered, Duration::from_secs(30), recovered)
    };
    // Warm-up, then the measured rounds.
    timed(secs / 10.0, || round(&mut answered, &mut recovered))?;
    recovered = 0;
    let (rounds_per_s, st) = timed(secs, || round(&mut answered, &mut recovered))?;
    for nt in &notifiers {
        let _ = nt.notify_with_custom_event_id(EventId::new(STOP));
    }
    reap_children(children, Duration::from_secs(10), report);
    drop(guards);
    Ok(FloorRow {
        n,
        rounds_per_s,
        p50_us: st.p50_us,
        p99_us: st.p99_us,
        startup_s,
        recovered,
        parent_fds,
    })
}

/// The calling thread's CPU mask, put back on drop (after a floor pinned the bench).
struct SavedAffinity(libc::cpu_set_t);

impl SavedAffinity {
    fn save() -> Option<Self> {
        // SAFETY: a plain syscall on a zeroed cpu_set_t owned by this frame.
        unsafe {
            let mut saved: libc::cpu_set_t = std::mem::zeroed();
            (libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut saved) == 0)
                .then_some(Self(saved))
        }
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

/// The doorbell floor: the system's wake-up path and CPU rule without payload or
/// controller. Children are stopped, reaped, the bench's affinity restored and the
/// segment removed whatever happened.
fn floor_doorbell(n: u32, secs: f64, report: &mut Report) -> Result<BellRow> {
    let prefix = fresh_prefix(report);
    // What `affinity = auto` does for a lockstep run of N robots.
    let plan = CpuPlan::for_scenario(&Scenario {
        robots: n,
        ..Scenario::default()
    });
    let restore = SavedAffinity::save().context("reading the bench's CPU affinity")?;
    plan.apply(std::process::id());
    let mut children = Vec::new();
    let r = Doorbell::create(&prefix, n)
        .map_err(anyhow::Error::from)
        .and_then(|bell| {
            let r = bell_rounds(n, secs, &prefix, &bell, &plan, &mut children);
            // Stop: every child's own word moves, then one ring makes every waiter look.
            for i in 0..n {
                bell.ring_robot(i);
            }
            bell.ring_everyone();
            r
        });
    reap_children(&mut children, Duration::from_secs(10), report);
    drop(restore);
    radio_medium::cleanup::remove_run_files(&prefix);
    // The run's cleanup must take the doorbell too (its name starts with the prefix).
    let seg = Path::new("/dev/shm").join(shared::doorbell::name(&prefix).trim_start_matches('/'));
    if seg.exists() {
        report.leftovers.push(format!(
            "remove_run_files left the doorbell {}",
            seg.display()
        ));
        let _ = std::fs::remove_file(&seg);
    }
    let (rounds_per_s, st, timeouts) = r?;
    Ok(BellRow {
        n,
        rounds_per_s,
        p50_us: st.p50_us,
        p99_us: st.p99_us,
        timeouts,
        cpu: plan.cpu(),
    })
}

/// Starts the children, waits for their hellos, then times rounds. Returns (rounds/s,
/// round times, parent waits that timed out while measuring).
fn bell_rounds(
    n: u32,
    secs: f64,
    prefix: &str,
    bell: &Doorbell,
    plan: &CpuPlan,
    children: &mut Vec<Child>,
) -> Result<(f64, Stats, u64)> {
    let mut answered = vec![false; n as usize];
    let mut timeouts = 0u64;
    // Hellos: each child posts once it has the doorbell open.
    bell.expect(n);
    for i in 0..n {
        let c = spawn_child("bell", prefix, i, &[(SIZE_ENV, n.to_string())])?;
        plan.apply(c.id());
        children.push(c);
    }
    collect_posts(
        bell,
        &mut answered,
        Duration::from_secs(60) + Duration::from_millis(30 * u64::from(n)),
        &mut timeouts,
    )?;
    let round = |answered: &mut [bool], timeouts: &mut u64| -> Result<()> {
        answered.fill(false);
        bell.expect(n);
        // As the lockstep medium: one ring per group of robots.
        for first in (0..n).step_by(shared::doorbell::GROUP as usize) {
            bell.ring_group_of(first);
        }
        collect_posts(bell, answered, Duration::from_secs(30), timeouts)
    };
    timed(secs / 10.0, || round(&mut answered, &mut timeouts))?;
    timeouts = 0;
    let (rounds_per_s, st) = timed(secs, || round(&mut answered, &mut timeouts))?;
    Ok((rounds_per_s, st, timeouts))
}

/// Runs `round` for `secs` of wall time and at least 20 times: rounds/s and round times.
fn timed(secs: f64, mut round: impl FnMut() -> Result<()>) -> Result<(f64, Stats)> {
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

/// The medium's wait: drain the mail, then wait on the medium's word (20 ms bound) until
/// every child not yet `answered` posted; a timeout drains again, like a ring.
fn collect_posts(
    bell: &Doorbell,
    answered: &mut [bool],
    limit: Duration,
    timeouts: &mut u64,
) -> Result<()> {
    let mut pending = answered.iter().filter(|a| !**a).count();
    let start = Instant::now();
    loop {
        let seen = bell.medium_seq();
        bell.take_mail(|id| {
            if let Some(a) = answered.get_mut(id as usize) {
                if !*a {
                    *a = true;
                    pending -= 1;
                }
            }
        });
        if pending == 0 {
            return Ok(());
        }
        if start.elapsed() > limit {
            bail!(
                "{pending} of {} children did not post within {limit:?}",
                answered.len()
            );
        }
        bell.wait_medium(seen, PARENT_WAKE);
        if bell.medium_seq() == seen {
            *timeouts += 1;
        }
    }
}

// ---------------------------------------------------------------------------------------
// Part 5: frame exchange
// ---------------------------------------------------------------------------------------

/// The medium's side of one iceoryx2 frame channel pair.
struct IoxSide {
    publisher: Publisher<Service, [u8], u64>,
    notifier: Notifier<Service>,
    subscriber: Subscriber<Service, [u8], u64>,
    listener: Listener<Service>,
}

fn iox_side(node: &iceoryx2::node::Node<Service>, tag: &str, size: usize) -> Result<IoxSide> {
    let down = service_name(&format!("fx/{tag}/down"))?;
    let up = service_name(&format!("fx/{tag}/up"))?;
    let pubsub = |name: &ServiceName| {
        node.service_builder(name)
            .publish_subscribe::<[u8]>()
            .user_header::<u64>()
            .max_publishers(1)
            .max_subscribers(1)
            .max_nodes(2)
            .subscriber_max_buffer_size(2)
            .history_size(0)
            .create()
    };
    let event = |name: &ServiceName| {
        node.service_builder(name)
            .event()
            .max_notifiers(1)
            .max_listeners(1)
            .max_nodes(2)
            .create()
    };
    let d = pubsub(&down)?;
    let de = event(&down)?;
    let u = pubsub(&up)?;
    let ue = event(&up)?;
    Ok(IoxSide {
        publisher: d.publisher_builder().initial_max_slice_len(size).create()?,
        notifier: de.notifier_builder().create()?,
        subscriber: u.subscriber_builder().create()?,
        listener: ue.listener_builder().create()?,
    })
}

fn send_iox(p: &Publisher<Service, [u8], u64>, header: u64, data: &[u8]) -> Result<()> {
    let mut s = p.loan_slice_uninit(data.len())?;
    *s.user_header_mut() = header;
    s.write_from_slice(data).send()?;
    Ok(())
}

fn frames(
    size: usize,
    round_trips: usize,
    scratch: &Path,
    report: &mut Report,
) -> Result<FrameRow> {
    let prefix = fresh_prefix(report);
    let mut children = Vec::new();
    let sock = scratch.join(format!("uds-{size}.sock"));
    let r = frames_inner(size, round_trips, &prefix, &sock, &mut children, report);
    reap_children(&mut children, Duration::from_secs(10), report);
    let _ = std::fs::remove_file(&sock);
    radio_medium::cleanup::remove_run_files(&prefix);
    r
}

fn frames_inner(
    size: usize,
    round_trips: usize,
    prefix: &str,
    sock: &Path,
    children: &mut Vec<Child>,
    report: &mut Report,
) -> Result<FrameRow> {
    let config = ipc::config(prefix).map_err(anyhow::Error::msg)?;
    let node = NodeBuilder::new()
        .config(&config)
        .create::<Service>()
        .context("node")?;
    let mut src: Vec<u8> = (0..size).map(|i| (i * 31 % 251) as u8).collect();
    let mut dst = vec![0u8; size];
    let extra = [(SIZE_ENV, size.to_string())];
    let mut seq = 0u64;
    let per = (round_trips / 10).max(1);

    // Where the scheduler puts the two processes, then both on one CPU (children inherit
    // the affinity of the parent at fork).
    let (iox, uds, timeouts) = events_vs_uds(
        &node,
        "ev",
        size,
        round_trips,
        prefix,
        sock,
        &mut src,
        &mut dst,
        &mut seq,
        children,
        report,
    )?;
    let (iox_one, uds_one) = match OneCpu::pin() {
        Some(pin) => {
            let r = events_vs_uds(
                &node,
                "ev1",
                size,
                round_trips,
                prefix,
                sock,
                &mut src,
                &mut dst,
                &mut seq,
                children,
                report,
            );
            drop(pin);
            let (a, b, _) = r?;
            (a, b)
        }
        None => (Stats::default(), Stats::default()),
    };

    // The system's path: the same pub-sub, woken through a doorbell (one robot).
    let bell = Doorbell::create(prefix, 1)?;
    let bell_spread = bell_echo(
        &node,
        &bell,
        "bell",
        size,
        round_trips,
        prefix,
        &mut src,
        &mut dst,
        &mut seq,
        children,
        report,
    )?;
    let bell_one = match OneCpu::pin() {
        Some(pin) => {
            let r = bell_echo(
                &node,
                &bell,
                "bell1",
                size,
                round_trips,
                prefix,
                &mut src,
                &mut dst,
                &mut seq,
                children,
                report,
            );
            drop(pin);
            r?
        }
        None => Stats::default(),
    };

    // Busy polling: both sides spin on `receive()`, no events.
    let sp = iox_side(&node, "spin", size)?;
    children.push(spawn_child("frames-spin", prefix, 2, &extra)?);
    let start = Instant::now();
    loop {
        if let Some(s) = sp.subscriber.receive()? {
            if *s.user_header() == HELLO {
                break;
            }
        }
        if start.elapsed() > Duration::from_secs(30) {
            bail!("the spinning child did not say hello");
        }
        std::thread::sleep(Duration::from_micros(200));
    }
    let mut c = Vec::with_capacity(round_trips);
    for i in 0..round_trips + per {
        seq += 1;
        src[..8].copy_from_slice(&seq.to_le_bytes());
        let t = Instant::now();
        send_iox(&sp.publisher, DATA, &src)?;
        let spin_start = Instant::now();
        loop {
            if let Some(s) = sp.subscriber.receive()? {
                dst.copy_from_slice(s.payload());
                break;
            }
            if spin_start.elapsed() > Duration::from_secs(10) {
                bail!("the spinning child stopped answering");
            }
            std::hint::spin_loop();
        }
        if i >= per {
            c.push(t.elapsed().as_nanos() as u64);
        }
        if dst[..8] != src[..8] {
            bail!("busy-poll echo mismatch");
        }
    }
    send_iox(&sp.publisher, QUIT, &src[..1])?;
    reap_children(children, Duration::from_secs(10), report);
    Ok(FrameRow {
        size,
        iox,
        uds,
        iox_one,
        uds_one,
        spin: percentiles(&mut c),
        bell: bell_spread,
        bell_one,
        iox_timeouts: timeouts,
    })
}

/// Round trips medium → robot → medium over the pub-sub pair `fx/<tag>/…`, woken as the
/// system wakes: the parent rings the child's robot word after sending, the child posts
/// after answering. The child is stopped and reaped before returning.
#[allow(clippy::too_many_arguments)]
fn bell_echo(
    node: &iceoryx2::node::Node<Service>,
    bell: &Doorbell,
    tag: &str,
    size: usize,
    round_trips: usize,
    prefix: &str,
    src: &mut [u8],
    dst: &mut [u8],
    seq: &mut u64,
    children: &mut Vec<Child>,
    report: &mut Report,
) -> Result<Stats> {
    let side = iox_side(node, tag, size)?;
    let extra = [(SIZE_ENV, size.to_string()), (TAG_ENV, tag.to_string())];
    bell.expect(0);
    children.push(spawn_child("frames-bell", prefix, 0, &extra)?);
    // Waits for the child's next sample: (header, whether it came in time).
    let answer = |dst: &mut [u8]| -> Result<u64> {
        let start = Instant::now();
        loop {
            let seen = bell.medium_seq();
            bell.take_mail(|_| {});
            if let Some(s) = side.subscriber.receive()? {
                let n = s.payload().len().min(dst.len());
                dst[..n].copy_from_slice(&s.payload()[..n]);
                return Ok(*s.user_header());
            }
            if start.elapsed() > Duration::from_secs(30) {
                bail!("the doorbell child stopped answering");
            }
            bell.wait_medium(seen, PARENT_WAKE);
        }
    };
    if answer(dst)? != HELLO {
        bail!("the doorbell child did not say hello first");
    }
    let per = (round_trips / 10).max(1);
    let mut c = Vec::with_capacity(round_trips);
    for i in 0..round_trips + per {
        *seq += 1;
        src[..8].copy_from_slice(&seq.to_le_bytes());
        let t = Instant::now();
        send_iox(&side.publisher, DATA, src)?;
        bell.ring_robot(0);
        answer(dst)?;
        if i >= per {
            c.push(t.elapsed().as_nanos() as u64);
        }
        if dst[..8] != src[..8] {
            bail!("doorbell echo mismatch");
        }
    }
    send_iox(&side.publisher, QUIT, &src[..1])?;
    bell.ring_robot(0);
    reap_children(children, Duration::from_secs(10), report);
    Ok(percentiles(&mut c))
}

/// The calling thread's CPU affinity narrowed to one CPU, restored on drop.
struct OneCpu {
    saved: libc::cpu_set_t,
}

impl OneCpu {
    fn pin() -> Option<Self> {
        // SAFETY: plain syscalls on a zeroed cpu_set_t owned by this frame.
        unsafe {
            let mut saved: libc::cpu_set_t = std::mem::zeroed();
            if libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut saved) != 0 {
                return None;
            }
            let cpu = (0..libc::CPU_SETSIZE as usize).find(|&c| libc::CPU_ISSET(c, &saved))?;
            let mut one: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(cpu, &mut one);
            if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &one) != 0 {
                return None;
            }
            Some(Self { saved })
        }
    }
}

impl Drop for OneCpu {
    fn drop(&mut self) {
        // SAFETY: restores the mask read in `pin`.
        unsafe {
            libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &self.saved);
        }
    }
}

/// One iceoryx2 child (events and WaitSet) and one UDS child alive side by side, measured
/// in interleaved blocks so that a noisy neighbour hits both alike; both are stopped and
/// reaped before returning. Returns (iceoryx2, UDS, waits that timed out).
#[allow(clippy::too_many_arguments)]
fn events_vs_uds(
    node: &iceoryx2::node::Node<Service>,
    tag: &str,
    size: usize,
    round_trips: usize,
    prefix: &str,
    sock: &Path,
    src: &mut [u8],
    dst: &mut [u8],
    seq: &mut u64,
    children: &mut Vec<Child>,
    report: &mut Report,
) -> Result<(Stats, Stats, u64)> {
    let ev = iox_side(node, tag, size)?;
    let waitset = WaitSetBuilder::new().create::<Service>()?;
    let _g = waitset.attach_notification(&ev.listener)?;
    let _ = std::fs::remove_file(sock);
    let uds_listener = UnixListener::bind(sock)?;
    children.push(spawn_child(
        "frames-iox",
        prefix,
        0,
        &[(SIZE_ENV, size.to_string()), (TAG_ENV, tag.to_string())],
    )?);
    children.push(spawn_child(
        "frames-uds",
        prefix,
        1,
        &[
            (SIZE_ENV, size.to_string()),
            (SOCK_ENV, sock.display().to_string()),
        ],
    )?);
    // The iceoryx2 child says hello with a sample.
    let start = Instant::now();
    loop {
        if let Some(s) = ev.subscriber.receive()? {
            if *s.user_header() == HELLO {
                break;
            }
        }
        if start.elapsed() > Duration::from_secs(30) {
            bail!("the iceoryx2 child did not say hello");
        }
        let _ = waitset
            .wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, PARENT_WAKE);
        let _ = ev.listener.try_wait(|_| {});
    }
    uds_listener.set_nonblocking(true)?;
    let mut stream = loop {
        match uds_listener.accept() {
            Ok((s, _)) => break s,
            Err(e)
                if e.kind() == std::io::ErrorKind::WouldBlock
                    && start.elapsed() < Duration::from_secs(30) =>
            {
                std::thread::sleep(Duration::from_millis(2))
            }
            Err(e) => return Err(e).context("accepting the UDS child"),
        }
    };
    stream.set_nonblocking(false)?;
    drop(uds_listener);
    let _ = std::fs::remove_file(sock);

    let mut timeouts = 0u64;
    let iox_rt = |src: &[u8], dst: &mut [u8], timeouts: &mut u64| -> Result<u64> {
        let t = Instant::now();
        send_iox(&ev.publisher, DATA, src)?;
        ev.notifier.notify()?;
        loop {
            let r = waitset
                .wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, CHILD_WAKE);
            if matches!(r, Ok(WaitSetRunResult::TerminationRequest)) {
                bail!("interrupted");
            }
            let got = ev.listener.try_wait(|_| {})?;
            if let Some(s) = ev.subscriber.receive()? {
                dst.copy_from_slice(s.payload());
                break;
            }
            if got == 0 {
                *timeouts += 1;
            }
        }
        Ok(t.elapsed().as_nanos() as u64)
    };
    let uds_rt = |stream: &mut UnixStream, src: &[u8], dst: &mut [u8]| -> Result<u64> {
        let t = Instant::now();
        stream.write_all(src)?;
        stream.read_exact(dst)?;
        Ok(t.elapsed().as_nanos() as u64)
    };
    // The first block of each is a warm-up.
    let blocks = 10;
    let per = (round_trips / blocks).max(1);
    let (mut a, mut b) = (
        Vec::with_capacity(round_trips),
        Vec::with_capacity(round_trips),
    );
    for blk in 0..=blocks {
        for _ in 0..per {
            *seq += 1;
            src[..8].copy_from_slice(&seq.to_le_bytes());
            let ns = iox_rt(src, dst, &mut timeouts)?;
            if dst[..8] != src[..8] || dst[size - 1] != src[size - 1] {
                bail!("iceoryx2 echo mismatch");
            }
            if blk > 0 {
                a.push(ns);
            }
        }
        for _ in 0..per {
            *seq += 1;
            src[..8].copy_from_slice(&seq.to_le_bytes());
            let ns = uds_rt(&mut stream, src, dst)?;
            if dst[..8] != src[..8] || dst[size - 1] != src[size - 1] {
                bail!("UDS echo mismatch");
            }
            if blk > 0 {
                b.push(ns);
            }
        }
    }
    if dst != src {
        bail!("echo mismatch");
    }
    send_iox(&ev.publisher, QUIT, &src[..1])?;
    ev.notifier
        .notify_with_custom_event_id(EventId::new(STOP))?;
    drop(stream);
    reap_children(children, Duration::from_secs(10), report);
    Ok((percentiles(&mut a), percentiles(&mut b), timeouts))
}

// ---------------------------------------------------------------------------------------
// Leftovers
// ---------------------------------------------------------------------------------------

fn check_leftovers(report: &mut Report) {
    let me = std::process::id();
    // Children of this process that are still there (zombies included).
    let mut kids = vec![];
    if let Ok(entries) = std::fs::read_dir("/proc") {
        for e in entries.flatten() {
            let Some(p) = e.file_name().to_str().and_then(|s| s.parse::<u32>().ok()) else {
                continue;
            };
            let Ok(stat) = std::fs::read_to_string(format!("/proc/{p}/stat")) else {
                continue;
            };
            let Some(rest) = stat.rsplit_once(')').map(|(_, r)| r.trim().to_string()) else {
                continue;
            };
            let f: Vec<&str> = rest.split_whitespace().collect();
            if f.len() > 1 && f[1] == me.to_string() {
                kids.push(format!("{p} ({})", f[0]));
            }
        }
    }
    if !kids.is_empty() {
        report.leftovers.push(format!(
            "children of the bench still present: {}",
            kids.join(", ")
        ));
    }
    let mine = files_with_stem(&format!("{}{me}_", ipc::PREFIX_STEM));
    if !mine.is_empty() {
        report.leftovers.push(format!(
            "{} iceoryx2 files of the bench, e.g. {}",
            mine.len(),
            mine[0].display()
        ));
        for p in &report.prefixes {
            radio_medium::cleanup::remove_run_files(p);
        }
    }
    for &pid in &report.supervisor_pids.clone() {
        let f = files_with_stem(&format!("{}{pid}_", ipc::PREFIX_STEM));
        if !f.is_empty() {
            report.leftovers.push(format!(
                "{} iceoryx2 files of supervisor {pid}, e.g. {}",
                f.len(),
                f[0].display()
            ));
        }
        let c = children_of_run(pid);
        if !c.is_empty() {
            report
                .leftovers
                .push(format!("{} processes of supervisor {pid}", c.len()));
        }
    }
}

// ---------------------------------------------------------------------------------------
// Children
// ---------------------------------------------------------------------------------------

mod child {
    use super::*;

    pub fn main(role: &str) -> i32 {
        // Die with the bench, even if it is SIGKILLed.
        if let Err(e) = nix::sys::prctl::set_pdeathsig(Signal::SIGKILL) {
            eprintln!("bench child: set_pdeathsig: {e}");
            return 1;
        }
        let r = match role {
            "floor" => floor(),
            "bell" => bell(),
            "frames-iox" => frames_iox(false),
            "frames-spin" => frames_iox(true),
            "frames-bell" => frames_bell(),
            "frames-uds" => frames_uds(),
            other => Err(anyhow!("unknown child role {other:?}")),
        };
        match r {
            Ok(()) => 0,
            Err(e) => {
                eprintln!("bench child {role}: {e:#}");
                1
            }
        }
    }

    fn env(k: &str) -> Result<String> {
        std::env::var(k).with_context(|| format!("{k} not set"))
    }

    fn node() -> Result<iceoryx2::node::Node<Service>> {
        let config = ipc::config(&env(PREFIX_ENV)?).map_err(anyhow::Error::msg)?;
        Ok(NodeBuilder::new().config(&config).create::<Service>()?)
    }

    fn retry<T>(mut f: impl FnMut() -> Result<T>) -> Result<T> {
        let start = Instant::now();
        loop {
            match f() {
                Ok(v) => return Ok(v),
                Err(e) if start.elapsed() > Duration::from_secs(30) => return Err(e),
                Err(_) => std::thread::sleep(Duration::from_millis(5)),
            }
        }
    }

    fn floor() -> Result<()> {
        let id: u32 = env(ID_ENV)?.parse()?;
        let node = node()?;
        let ping_name = service_name(&format!("floor/ping/{id}"))?;
        let pong_name = service_name(&format!("floor/pong/{id}"))?;
        let ping = retry(|| Ok(node.service_builder(&ping_name).event().open()?))?;
        let pong = retry(|| Ok(node.service_builder(&pong_name).event().open()?))?;
        let listener = ping.listener_builder().create()?;
        let notifier = pong.notifier_builder().create()?;
        let waitset = WaitSetBuilder::new().create::<Service>()?;
        let _g = waitset.attach_notification(&listener)?;
        notifier.notify()?; // hello
        loop {
            match waitset
                .wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, CHILD_WAKE)
            {
                Ok(WaitSetRunResult::TerminationRequest) => return Ok(()),
                Ok(_) => {}
                Err(e) => bail!("waitset: {e:?}"),
            }
            let (mut ping, mut stop) = (false, false);
            listener.try_wait(|a| {
                if a.id == EventId::new(STOP) {
                    stop = true
                } else {
                    ping = true
                }
            })?;
            if stop {
                return Ok(());
            }
            if ping {
                notifier.notify()?;
            }
        }
    }

    /// A doorbell floor child: one post per move of its group's word (as a lockstep
    /// robot); its own word moving (from 0, as created) means stop.
    fn bell() -> Result<()> {
        let id: u32 = env(ID_ENV)?.parse()?;
        let n: u32 = env(SIZE_ENV)?.parse()?;
        let bell = Doorbell::open(&env(PREFIX_ENV)?, n)?;
        // Read before the hello: the parent rings only after every hello.
        let mut seen = bell.group_seq(id);
        bell.post(id); // hello
        loop {
            bell.wait_group(id, seen, CHILD_WAKE);
            if bell.robot_seq(id) != 0 {
                return Ok(());
            }
            let now = bell.group_seq(id);
            if now != seen {
                seen = now;
                bell.post(id);
            }
        }
    }

    /// The robot's side: echo every frame back; with `spin`, busy-poll instead of waiting.
    fn frames_iox(spin: bool) -> Result<()> {
        let size: usize = env(SIZE_ENV)?.parse()?;
        let node = node()?;
        let tag = if spin {
            "spin".to_string()
        } else {
            env(TAG_ENV)?
        };
        let down = service_name(&format!("fx/{tag}/down"))?;
        let up = service_name(&format!("fx/{tag}/up"))?;
        let d = retry(|| {
            Ok(node
                .service_builder(&down)
                .publish_subscribe::<[u8]>()
                .user_header::<u64>()
                .open()?)
        })?;
        let u = retry(|| {
            Ok(node
                .service_builder(&up)
                .publish_subscribe::<[u8]>()
                .user_header::<u64>()
                .open()?)
        })?;
        let de = retry(|| Ok(node.service_builder(&down).event().open()?))?;
        let ue = retry(|| Ok(node.service_builder(&up).event().open()?))?;
        let subscriber = d.subscriber_builder().create()?;
        let listener = de.listener_builder().create()?;
        let publisher = u.publisher_builder().initial_max_slice_len(size).create()?;
        let notifier = ue.notifier_builder().create()?;
        let waitset = WaitSetBuilder::new().create::<Service>()?;
        let _g = waitset.attach_notification(&listener)?;
        send_iox(&publisher, HELLO, &[0])?;
        notifier.notify()?;
        loop {
            if spin {
                match subscriber.receive()? {
                    Some(s) => {
                        if *s.user_header() == QUIT {
                            return Ok(());
                        }
                        send_iox(&publisher, DATA, s.payload())?;
                    }
                    None => std::hint::spin_loop(),
                }
                continue;
            }
            match waitset
                .wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, CHILD_WAKE)
            {
                Ok(WaitSetRunResult::TerminationRequest) => return Ok(()),
                Ok(_) => {}
                Err(e) => bail!("waitset: {e:?}"),
            }
            listener.try_wait(|_| {})?;
            while let Some(s) = subscriber.receive()? {
                if *s.user_header() == QUIT {
                    return Ok(());
                }
                send_iox(&publisher, DATA, s.payload())?;
                notifier.notify()?;
            }
        }
    }

    /// The robot's side woken by the doorbell: echo every frame, post, wait on its word.
    fn frames_bell() -> Result<()> {
        let tag = env(TAG_ENV)?;
        let size: usize = env(SIZE_ENV)?.parse()?;
        let node = node()?;
        let bell = retry(|| Ok(Doorbell::open(&env(PREFIX_ENV)?, 1)?))?;
        let down = service_name(&format!("fx/{tag}/down"))?;
        let up = service_name(&format!("fx/{tag}/up"))?;
        let open = |name: &ServiceName| {
            retry(|| {
                Ok(node
                    .service_builder(name)
                    .publish_subscribe::<[u8]>()
                    .user_header::<u64>()
                    .open()?)
            })
        };
        let subscriber = open(&down)?.subscriber_builder().create()?;
        let publisher = open(&up)?
            .publisher_builder()
            .initial_max_slice_len(size)
            .create()?;
        let mut seen = bell.robot_seq(0);
        send_iox(&publisher, HELLO, &[0])?;
        bell.post(0);
        loop {
            while let Some(s) = subscriber.receive()? {
                if *s.user_header() == QUIT {
                    return Ok(());
                }
                send_iox(&publisher, DATA, s.payload())?;
                bell.post(0);
            }
            bell.wait_robot(0, seen, CHILD_WAKE);
            seen = bell.robot_seq(0);
        }
    }

    /// The robot's side over a Unix domain socket: blocking read, write back; EOF stops.
    fn frames_uds() -> Result<()> {
        let size: usize = env(SIZE_ENV)?.parse()?;
        let mut s = retry(|| Ok(UnixStream::connect(env(SOCK_ENV)?)?))?;
        let mut buf = vec![0u8; size];
        loop {
            match s.read_exact(&mut buf) {
                Ok(()) => {}
                Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => return Ok(()),
                Err(e) => return Err(e.into()),
            }
            s.write_all(&buf)?;
        }
    }
}
