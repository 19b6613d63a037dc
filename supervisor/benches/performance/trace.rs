//! Part 11: what `--trace` costs. `supervisor run --robots N --steps S` over iceoryx2
//! (lockstep), without and with `--trace FILE` (every robot traced), alternating A B A B:
//! ticks/s of both (`summary.json`), the CPU time of the whole run (the supervisor and
//! every process under it, reaped: `RUSAGE_CHILDREN` of the bench around the run) per
//! tick, and the trace's size.

use super::plan::Plan;
use super::report::{median, Figures, PartReport, Report, Targets};
use super::setup::Ctx;
use super::system::SupervisorRun;
use anyhow::{bail, Context, Result};
use std::fmt::Write as _;
use std::time::Duration;

pub struct TraceRow {
    pub n: u32,
    pub steps: u64,
    pub plain_tps: Vec<f64>,
    pub traced_tps: Vec<f64>,
    /// CPU seconds of whole runs.
    pub plain_cpu: Vec<f64>,
    pub traced_cpu: Vec<f64>,
    /// Size of the last trace, bytes.
    pub bytes: u64,
}

fn children_cpu() -> f64 {
    super::common::cpu_seconds(nix::sys::resource::UsageWho::RUSAGE_CHILDREN).unwrap_or(0.0)
}

/// Part 11's rows.
#[derive(Default)]
pub struct TraceReport {
    pub trace: Vec<TraceRow>,
}

pub fn run(plan: &Plan, ctx: &Ctx, report: &mut Report) -> TraceReport {
    let mut out = TraceReport::default();
    let (n, steps) = plan.trace;
    eprintln!("bench: trace overhead at N = {n}, {steps} steps");
    let mut row = TraceRow {
        n,
        steps,
        plain_tps: vec![],
        traced_tps: vec![],
        plain_cpu: vec![],
        traced_cpu: vec![],
        bytes: 0,
    };
    for rep in 0..plan.reps.max(3) {
        for traced in [false, true] {
            let file = ctx.scratch.join(format!("trace-{n}-{rep}.json"));
            let cpu0 = children_cpu();
            match one_run(ctx, n, steps, traced.then_some(&file), report) {
                Ok(tps) => {
                    let cpu = children_cpu() - cpu0;
                    if traced {
                        row.traced_tps.push(tps);
                        row.traced_cpu.push(cpu);
                        row.bytes = std::fs::metadata(&file).map_or(0, |m| m.len());
                    } else {
                        row.plain_tps.push(tps);
                        row.plain_cpu.push(cpu);
                    }
                }
                Err(e) => report.fail(format!("trace part at N = {n} (traced {traced})"), e),
            }
            let _ = std::fs::remove_file(&file);
        }
    }
    out.trace.push(row);
    out
}

fn one_run(
    ctx: &Ctx,
    n: u32,
    steps: u64,
    trace: Option<&std::path::PathBuf>,
    report: &mut Report,
) -> Result<f64> {
    let tag = format!("trace-{n}-{}", trace.is_some());
    let mut run = SupervisorRun::start(ctx, n, steps, "iceoryx2", &tag, report, |c| {
        if let Some(f) = trace {
            c.arg("--trace").arg(f);
        }
    })?;
    let s = run.completed_summary(Duration::from_secs(600), report)?;
    let tps = s["ticks_per_second"].as_f64().context("ticks_per_second")?;
    if tps <= 0.0 {
        bail!("no ticks measured");
    }
    if trace.is_some_and(|f| !f.exists()) {
        bail!("no trace written");
    }
    Ok(tps)
}

/// Traced over plain: CPU per run and ticks/s.
fn ratios(r: &TraceRow) -> (f64, f64) {
    (
        median(&r.traced_cpu) / median(&r.plain_cpu),
        median(&r.plain_tps) / median(&r.traced_tps),
    )
}

impl PartReport for TraceReport {
    fn tables(&self, _: &Figures, o: &mut String) {
        if self.trace.is_empty() {
            return;
        }
        let _ = writeln!(o, "## 11. The trace's cost\n");
        let _ = writeln!(o, "| N | steps | ticks/s | with `--trace` | CPU s per run | with `--trace` | CPU cost | trace MB | bytes per robot-tick |");
        let _ = writeln!(o, "|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
        for r in &self.trace {
            let (cpu, _) = ratios(r);
            let _ = writeln!(
                o,
                "| {} | {} | {:.1} | {:.1} | {:.2} | {:.2} | {:+.1} % | {:.2} | {:.0} |",
                r.n,
                r.steps,
                median(&r.plain_tps),
                median(&r.traced_tps),
                median(&r.plain_cpu),
                median(&r.traced_cpu),
                100.0 * (cpu - 1.0),
                r.bytes as f64 / 1e6,
                r.bytes as f64 / ((r.steps + 1) * u64::from(r.n)) as f64
            );
        }
        let _ = writeln!(
        o,
        "\nLockstep over iceoryx2, every robot traced, the two alternating; medians; CPU is the whole run's (supervisor, medium, relay, robots; the merge included).\n"
    );
    }

    fn targets(&self, _: &Figures, t: &mut Targets) {
        let r = self.trace.iter().find(|r| r.n == 100);
        let cpu = r.map(|r| ratios(r).0);
        t.row(
            "`--trace` costs ≤ 10 % CPU at 100 robots, every robot traced",
            cpu.map(|x| format!("{:+.1} %", 100.0 * (x - 1.0))),
            cpu.map(|x| x <= 1.10),
        );
    }
}
