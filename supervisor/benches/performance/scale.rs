//! Part 7, only with `--only scale` (it holds ~10,000 processes and ~20 GB): the biggest
//! fleet of robot processes, `supervisor run` as a user starts it. Measured: start-up
//! (medium spawn → every robot registered, `startup_seconds`), lockstep ticks/s after it
//! (over the whole run, and running: over the 10 s after the memory sample),
//! the fewest robots alive over the run, descriptors and private memory of the medium,
//! of its port workers and of every robot (after 20 ticks), and what is left after a
//! SIGTERM to the supervisor. Then part 4's doorbell floor and payload floor at the same N,
//! side by side with the system's ticks/s.

use super::common::stop_child;
use super::leftovers::{self, children_of_run};
use super::memory::{sample, smaps_rollup};
use super::plan::Plan;
use super::report::{max, median, Figures, PartReport, Report, Targets};
use super::setup::Ctx;
use super::system::SupervisorRun;
use anyhow::{Context, Result};
use std::fmt::Write as _;
use std::time::{Duration, Instant};

pub struct ScaleRow {
    pub n: u32,
    pub startup_s: f64,
    pub tps: f64,
    /// Ticks/s over the 10 s after the memory sample (rows of `metrics.csv`, flushed
    /// every tick): the rate the fleet runs at, without its first tick (when every
    /// robot first touches its shared memory, 1 ms per robot of slack) and the sample.
    pub running_tps: f64,
    pub ticks: u64,
    pub alive_min: u32,
    pub medium_fds: usize,
    pub medium_private_mib: f64,
    pub workers: usize,
    pub worker_fds_max: usize,
    pub workers_private_mib: f64,
    pub robot_private_median: f64,
    pub robot_private_max: f64,
    pub robot_pss_median: f64,
    /// Whether the SIGTERM left no process (workers included) and no file.
    pub clean: bool,
    pub mem_available_gib: f64,
    /// The doorbell floor at the same N, measured right after the run.
    pub floor_rounds_per_s: f64,
    /// Part 4's payload floor at the same N, right after the doorbell floor, and its
    /// shards (0: its parent held every port).
    pub payload_rounds_per_s: f64,
    pub payload_shards: u32,
}

/// Part 7's rows, one per fleet size.
#[derive(Default)]
pub struct ScaleReport {
    pub scale: Vec<ScaleRow>,
}

pub fn run(plan: &Plan, ctx: &Ctx, report: &mut Report) -> ScaleReport {
    let mut out = ScaleReport::default();
    for &n in &plan.scale {
        eprintln!("bench: scale at N = {n}");
        match measure(ctx, n, report) {
            Ok(mut r) => {
                // Side by side: the bare wake-up of N processes bounds the ticks/s.
                eprintln!("bench: doorbell floor at N = {n} (for part 7)");
                match super::floor::doorbell_floor(n, plan.floor_secs, report) {
                    Ok(b) => r.floor_rounds_per_s = b.rounds_per_s,
                    Err(e) => report.fail(format!("doorbell floor at N = {n} (part 7)"), e),
                }
                // And what the transport allows: a header-only frame and an action each.
                eprintln!("bench: payload floor at N = {n} (for part 7)");
                let p =
                    super::payload_floor::payload_floor(n, plan.sharding, plan.floor_secs, report);
                match p {
                    Ok(p) => {
                        r.payload_rounds_per_s = p.floor.rounds_per_s;
                        r.payload_shards = p.shards;
                    }
                    Err(e) => report.fail(format!("payload floor at N = {n} (part 7)"), e),
                }
                out.scale.push(r)
            }
            Err(e) => report.fail(format!("scale at N = {n}"), e),
        }
    }
    out
}

fn mem_available_gib() -> f64 {
    std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find_map(|l| l.strip_prefix("MemAvailable:"))
                .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<f64>().ok())
        })
        .map_or(f64::NAN, |kb| kb / 1024.0 / 1024.0)
}

fn measure(ctx: &Ctx, n: u32, report: &mut Report) -> Result<ScaleRow> {
    let mem_available_gib = mem_available_gib();
    let mut run = SupervisorRun::start(
        ctx,
        n,
        100_000_000,
        "iceoryx2",
        &format!("scale-{n}"),
        report,
        |_| {},
    )?;
    let pid = run.pid;
    let measured = (|| -> Result<ScaleRow> {
        let mem = sample(&mut run, n, false)?;
        let medium = children_of_run(pid)
            .into_iter()
            .find(|(_, name)| name == "radio-medium")
            .map(|(p, _)| p)
            .context("no medium")?;
        let workers = children_of_run(medium);
        let fds = |p: u32| std::fs::read_dir(format!("/proc/{p}/fd")).map_or(0, |d| d.count());
        let mut row = ScaleRow {
            n,
            startup_s: f64::NAN,
            tps: f64::NAN,
            running_tps: f64::NAN,
            ticks: 0,
            alive_min: 0,
            medium_fds: mem.medium_fds,
            medium_private_mib: mem.medium_private_mib,
            workers: workers.len(),
            worker_fds_max: workers.iter().map(|(p, _)| fds(*p)).max().unwrap_or(0),
            workers_private_mib: workers
                .iter()
                .filter_map(|(p, _)| smaps_rollup(*p).map(|m| m.2))
                .sum(),
            robot_private_median: median(&mem.private_mib),
            robot_private_max: max(&mem.private_mib),
            robot_pss_median: median(&mem.pss_mib),
            clean: false,
            mem_available_gib,
            floor_rounds_per_s: f64::NAN,
            payload_rounds_per_s: f64::NAN,
            payload_shards: 0,
        };
        // Ten more seconds of ticks for the rate.
        let metrics = run.out.join("metrics.csv");
        let rows = || std::fs::read_to_string(&metrics).map_or(0, |t| t.lines().count());
        let (r0, t0) = (rows(), Instant::now());
        std::thread::sleep(Duration::from_secs(10));
        let (r1, secs) = (rows(), t0.elapsed().as_secs_f64());
        row.running_tps = r1.saturating_sub(r0) as f64 / secs;
        Ok(row)
    })();
    let medium = children_of_run(pid)
        .into_iter()
        .find(|(_, name)| name == "radio-medium")
        .map(|(p, _)| p);
    let t0 = Instant::now();
    let stopped = stop_child(&mut run.child, Duration::from_secs(60));
    eprintln!("bench:   stopped in {:.1} s", t0.elapsed().as_secs_f64());
    let before = report.leftovers.len();
    if !stopped {
        report.leftovers.push(format!(
            "scale run {pid} did not stop within 60 s of SIGTERM; killed"
        ));
    }
    leftovers::check_run(pid, report);
    if let Some(m) = medium {
        let left = children_of_run(m);
        if !left.is_empty() {
            report
                .leftovers
                .push(format!("scale run {pid}: port workers left: {left:?}"));
        }
    }
    let clean = report.leftovers.len() == before;
    let mut row = measured?;
    row.clean = clean;
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.out.join("summary.json"))?)?;
    row.startup_s = summary["startup_seconds"].as_f64().unwrap_or(f64::NAN);
    row.tps = summary["ticks_per_second"].as_f64().unwrap_or(f64::NAN);
    let metrics = std::fs::read_to_string(run.out.join("metrics.csv"))?;
    let alive: Vec<u32> = metrics
        .lines()
        .skip(1)
        .filter_map(|l| l.split(',').nth(1)?.parse().ok())
        .collect();
    row.ticks = alive.len() as u64;
    row.alive_min = alive.iter().copied().min().unwrap_or(0);
    run.remove_files();
    eprintln!(
        "bench:   start-up {:.1} s, {:.2} ticks/s over the run, {:.2} running, alive ≥ {}",
        row.startup_s, row.tps, row.running_tps, row.alive_min
    );
    Ok(row)
}

impl PartReport for ScaleReport {
    fn tables(&self, _: &Figures, o: &mut String) {
        if self.scale.is_empty() {
            return;
        }
        let _ = writeln!(
            o,
            "## 7. The biggest fleet of robot processes (`--only scale`)\n"
        );
        let _ = writeln!(o, "| N | MemAvailable before, GiB | start-up s | ticks/s over the run | ticks/s running | ticks | fewest alive | medium fds (per robot) | medium private MiB (KiB per robot) | port workers | worker fds, most | workers private MiB (KiB per robot) | robot private median / max MiB | robot PSS median MiB | nothing left after SIGTERM | doorbell floor at N, rounds/s | floor / system | payload floor at N, rounds/s | payload floor shards | payload floor / system |");
        let _ = writeln!(
        o,
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|---:|---:|---:|---:|---:|"
    );
        for r in &self.scale {
            let n = f64::from(r.n);
            let _ = writeln!(
            o,
            "| {} | {:.1} | {:.1} | {:.2} | {:.2} | {} | {} | {} ({:.3}) | {:.1} ({:.1}) | {} | {} | {:.1} ({:.1}) | {:.2} / {:.2} | {:.2} | {} | {:.1} | {:.1}× | {:.1} | {} | {:.1}× |",
            r.n,
            r.mem_available_gib,
            r.startup_s,
            r.tps,
            r.running_tps,
            r.ticks,
            r.alive_min,
            r.medium_fds,
            r.medium_fds as f64 / n,
            r.medium_private_mib,
            r.medium_private_mib * 1024.0 / n,
            r.workers,
            r.worker_fds_max,
            r.workers_private_mib,
            r.workers_private_mib * 1024.0 / n,
            r.robot_private_median,
            r.robot_private_max,
            r.robot_pss_median,
            if r.clean { "yes" } else { "**no**" },
            r.floor_rounds_per_s,
            r.floor_rounds_per_s / r.running_tps,
            r.payload_rounds_per_s,
            r.payload_shards,
            r.payload_rounds_per_s / r.running_tps
        );
        }
        let _ = writeln!(o, "\nThe medium's side of the robots' iceoryx2 ports lives in port workers above 1,024 robots (ten descriptors per robot there, under the hard limit per process); private memory sampled after 20 ticks. Ticks/s over the run is the run's own `ticks_per_second` (its first tick, when every robot first touches its shared memory, and the memory sample included); running is the rows of `metrics.csv` over the 10 s after the sample, and the floors (measured after a warm-up too) are compared with it. The doorbell floor (part 4's) runs right after at the same N: N bare processes woken by group and posting back, no payload, no controller; the system's ticks/s cannot pass it. Then part 4's payload floor at the same N: the doorbell floor plus one header-only frame and one action per child per round, its parent's side in shards of 1,024 children above 1,024 (as the medium's port workers): what the transport allows here, without sensing, controller or world step.\n");
    }

    fn targets(&self, _: &Figures, t: &mut Targets) {
        let r = self.scale.iter().max_by_key(|r| r.n);
        let at = |f: &dyn Fn(&ScaleRow) -> String| r.map(|r| format!("{} at N = {}", f(r), r.n));
        // Only a 10,000-robot run says met or missed; a smaller one is shown, not judged.
        let ok = |c: &dyn Fn(&ScaleRow) -> bool| r.filter(|r| r.n >= 10_000).map(c);
        t.row(
            "10,000 robot processes up and registered ≤ 30 s",
            at(&|r| format!("{:.1} s", r.startup_s)),
            ok(&|r| r.startup_s <= 30.0),
        );
        t.row(
        "… ≥ 5 ticks/s with every robot alive",
        at(&|r| {
            format!(
                "{:.2} ticks/s running ({:.2} over the whole run, first tick included), fewest alive {} (doorbell floor at N: {:.1} rounds/s; payload floor: {:.1})",
                r.running_tps, r.tps, r.alive_min, r.floor_rounds_per_s, r.payload_rounds_per_s
            )
        }),
        ok(&|r| r.running_tps >= 5.0 && r.alive_min == r.n),
    );
        t.row(
            "… ≤ 2 fds per robot in the medium",
            at(&|r| {
                format!(
                    "{:.3} per robot (port workers: {} fds for up to 1,024 robots each)",
                    r.medium_fds as f64 / f64::from(r.n),
                    r.worker_fds_max
                )
            }),
            ok(&|r| r.medium_fds as f64 <= 2.0 * f64::from(r.n)),
        );
        t.row(
            "… ≤ 1 MiB private memory per robot",
            at(&|r| format!("max {:.2} MiB", r.robot_private_max)),
            ok(&|r| r.robot_private_max <= 1.0),
        );
        t.row(
            "… ≤ 64 KiB per robot in the medium (port workers included)",
            at(&|r| {
                format!(
                    "{:.1} KiB",
                    (r.medium_private_mib + r.workers_private_mib) * 1024.0 / f64::from(r.n)
                )
            }),
            ok(&|r| {
                (r.medium_private_mib + r.workers_private_mib) * 1024.0 / f64::from(r.n) <= 64.0
            }),
        );
        t.row(
            "… nothing left after SIGTERM",
            at(&|r| {
                if r.clean {
                    "nothing".into()
                } else {
                    "something (see Left behind)".into()
                }
            }),
            ok(&|r| r.clean),
        );
    }
}
