//! Part 3: private memory of each `robot-agent` process (and of the medium and the
//! supervisor) during a long iceoryx2 run, sampled after 20 ticks. The supervisor is
//! started with the usual soft RLIMIT_NOFILE of 1024 first, so the run shows it raising
//! the limit itself.

use super::common::stop_child;
use super::leftovers::{self, children_of_run};
use super::plan::Plan;
use super::report::{max, median, Figures, PartReport, Report, Targets};
use super::setup::Ctx;
use super::system::SupervisorRun;
use anyhow::{bail, Result};
use std::fmt::Write as _;
use std::os::unix::process::CommandExt;
use std::time::{Duration, Instant};

pub struct MemRow {
    pub n: u32,
    pub private_mib: Vec<f64>,
    pub rss_mib: Vec<f64>,
    pub pss_mib: Vec<f64>,
    pub medium_private_mib: f64,
    pub medium_fds: usize,
    pub medium_nofile: String,
    pub supervisor_private_mib: f64,
    /// The soft RLIMIT_NOFILE the supervisor was started with.
    pub started_soft: String,
    /// Robots alive in the medium's view when sampled.
    pub alive: u32,
}

/// Part 3's rows, one per fleet size.
#[derive(Default)]
pub struct MemoryReport {
    pub memory: Vec<MemRow>,
}

pub fn run(plan: &Plan, ctx: &Ctx, report: &mut Report) -> MemoryReport {
    let mut out = MemoryReport::default();
    for &n in &plan.memory {
        eprintln!("bench: memory at N = {n}");
        // First as a user would start it (soft limit 1024): the supervisor must raise
        // the limit itself. If that fails, say so and measure with the bench's limit.
        match measure(ctx, n, true, report) {
            Ok(m) => out.memory.push(m),
            Err(e) => {
                let _ = write!(
                    report.nofile,
                    " **Started with soft limit 1024, the {n}-robot run failed**: {e:#}."
                );
                eprintln!(
                    "bench:   failed with soft limit 1024 ({e:#}); again with the bench's limit"
                );
                match measure(ctx, n, false, report) {
                    Ok(m) => out.memory.push(m),
                    Err(e) => report.fail(format!("memory at N = {n}"), e),
                }
            }
        }
    }
    out
}

/// (Rss, Pss, Private_Clean + Private_Dirty) of process `pid`, MiB.
pub fn smaps_rollup(pid: u32) -> Option<(f64, f64, f64)> {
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

fn measure(ctx: &Ctx, n: u32, low_soft: bool, report: &mut Report) -> Result<MemRow> {
    let tag = format!("memory-{n}");
    let mut run = SupervisorRun::start(ctx, n, 100_000_000, "iceoryx2", &tag, report, |c| {
        // Start it with the usual default soft limit, so the run shows the supervisor
        // raising it.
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
    })?;
    let pid = run.pid;
    let result = sample(&mut run, n, low_soft);
    // SIGTERM to the supervisor: it tears the run down.
    if !stop_child(&mut run.child, Duration::from_secs(30)) {
        report.leftovers.push(format!(
            "memory run {pid} did not stop within 30 s of SIGTERM; killed"
        ));
    }
    leftovers::check_run(pid, report);
    run.remove_files();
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

/// Once every robot is registered and 20 ticks are done: the memory of every process of
/// the run.
pub fn sample(run: &mut SupervisorRun, n: u32, low_soft: bool) -> Result<MemRow> {
    let pid = run.pid;
    let metrics = run.out.join("metrics.csv");
    let alive;
    let start = Instant::now();
    loop {
        let rows =
            std::fs::read_to_string(&metrics).map_or(0, |t| t.lines().count().saturating_sub(1));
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
        if let Some(s) = run.child.try_wait()? {
            let err = run.stderr();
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
        // A robot: `robot-agent`, or `robot-agent-python` for a Python controller.
        if name == "robot-agent" || name == "robot-agent-python" {
            row.rss_mib.push(rss);
            row.pss_mib.push(pss);
            row.private_mib.push(private);
        } else if name == "radio-medium" {
            row.medium_private_mib = private;
            row.medium_fds = std::fs::read_dir(format!("/proc/{p}/fd")).map_or(0, |d| d.count());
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
}

impl PartReport for MemoryReport {
    fn tables(&self, _: &Figures, o: &mut String) {
        if self.memory.is_empty() {
            return;
        }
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

    fn targets(&self, _: &Figures, t: &mut Targets) {
        let worst_mem = self
            .memory
            .iter()
            .map(|m| max(&m.private_mib))
            .fold(f64::NAN, f64::max);
        t.row(
            "≤ 4 MiB private memory per robot",
            (!self.memory.is_empty()).then(|| format!("max {worst_mem:.2} MiB")),
            (!self.memory.is_empty()).then_some(worst_mem <= 4.0),
        );
    }
}
