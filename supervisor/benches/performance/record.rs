//! Part 9: what recording costs, and the macroscopic model's speed, both with
//! `supervisor run` as a user starts it:
//! - `--transport inproc --robots N --steps S` without and with `--record FILE`,
//!   alternating: ticks/s of both and the file's size (bytes per tick, MB per 10,000
//!   ticks);
//! - `--transport matrix --algorithm alpha --robots N --steps S`: ticks/s of the
//!   thesis's matrix model.

use super::plan::Plan;
use super::report::{median, Figures, PartReport, Report};
use super::setup::Ctx;
use super::system::{RunSpec, SupervisorRun};
use anyhow::{bail, Context, Result};
use std::fmt::Write as _;
use std::time::Duration;

pub struct RecordRow {
    pub n: u32,
    pub steps: u64,
    pub plain_tps: Vec<f64>,
    pub recorded_tps: Vec<f64>,
    /// Size of the last recording, bytes.
    pub bytes: u64,
}

pub struct MatrixRow {
    pub n: u32,
    pub steps: u64,
    pub tps: Vec<f64>,
}

/// Part 9's rows: recording, and the matrix model.
#[derive(Default)]
pub struct RecordReport {
    pub record: Vec<RecordRow>,
    pub matrix: Vec<MatrixRow>,
}

pub fn run(plan: &Plan, ctx: &Ctx, report: &mut Report) -> RecordReport {
    let mut out = RecordReport::default();
    let (n, steps) = plan.record;
    eprintln!("bench: recording at N = {n}, {steps} steps");
    let mut row = RecordRow {
        n,
        steps,
        plain_tps: vec![],
        recorded_tps: vec![],
        bytes: 0,
    };
    for rep in 0..plan.reps {
        for record in [false, true] {
            let file = ctx.scratch.join(format!("record-{n}-{rep}.swarm"));
            match one_run(
                ctx,
                n,
                steps,
                "inproc",
                "improved",
                record.then_some(&file),
                report,
            ) {
                Ok(tps) if record => {
                    row.recorded_tps.push(tps);
                    row.bytes = std::fs::metadata(&file).map_or(0, |m| m.len());
                }
                Ok(tps) => row.plain_tps.push(tps),
                Err(e) => report.fail(format!("recording part at N = {n} (record {record})"), e),
            }
            let _ = std::fs::remove_file(&file);
        }
    }
    out.record.push(row);
    for &(n, steps) in &plan.matrix {
        eprintln!("bench: matrix model at N = {n}");
        let mut row = MatrixRow {
            n,
            steps,
            tps: vec![],
        };
        for _ in 0..plan.reps {
            match one_run(ctx, n, steps, "matrix", "alpha", None, report) {
                Ok(tps) => row.tps.push(tps),
                Err(e) => report.fail(format!("matrix model at N = {n}"), e),
            }
        }
        out.matrix.push(row);
    }
    out
}

/// One completed run's `ticks_per_second`.
fn one_run(
    ctx: &Ctx,
    n: u32,
    steps: u64,
    transport: &str,
    algorithm: &str,
    record: Option<&std::path::PathBuf>,
    report: &mut Report,
) -> Result<f64> {
    let tag = format!("{transport}-{algorithm}-{n}");
    let spec = RunSpec {
        robots: n,
        steps,
        transport,
        algorithm,
        tag: &tag,
    };
    let mut run = SupervisorRun::start_algorithm(ctx, &spec, report, |c| {
        if let Some(f) = record {
            c.arg("--record").arg(f);
        }
    })?;
    let s = run.completed_summary(Duration::from_secs(600), report)?;
    let tps = s["ticks_per_second"].as_f64().context("ticks_per_second")?;
    if tps <= 0.0 {
        bail!("no ticks measured");
    }
    Ok(tps)
}

impl PartReport for RecordReport {
    fn tables(&self, _: &Figures, o: &mut String) {
        if self.record.is_empty() && self.matrix.is_empty() {
            return;
        }
        let _ = writeln!(o, "## 9. Recording, and the matrix model\n");
        let _ = writeln!(o, "| N | steps | in-process ticks/s | with `--record` | recording's cost | file MB | bytes per tick | MB per 10,000 ticks |");
        let _ = writeln!(o, "|---:|---:|---:|---:|---:|---:|---:|---:|");
        for r in &self.record {
            let (a, b) = (median(&r.plain_tps), median(&r.recorded_tps));
            let per_tick = r.bytes as f64 / (r.steps + 1) as f64;
            let _ = writeln!(
                o,
                "| {} | {} | {a:.1} | {b:.1} | {:+.1} % | {:.2} | {per_tick:.0} | {:.1} |",
                r.n,
                r.steps,
                100.0 * (a / b - 1.0),
                r.bytes as f64 / 1e6,
                per_tick * 10_000.0 / 1e6
            );
        }
        let _ = writeln!(
        o,
        "\nImproved algorithm in process, the two alternating; medians of `ticks_per_second`; the cost is the time per tick the recording adds.\n"
    );
        let _ = writeln!(o, "| N | steps | matrix model ticks/s |\n|---:|---:|---:|");
        for r in &self.matrix {
            let _ = writeln!(o, "| {} | {} | {:.1} |", r.n, r.steps, median(&r.tps));
        }
        let _ = writeln!(
        o,
        "\n`--transport matrix --algorithm alpha` (the thesis's chapters 3-4 model); medians of `ticks_per_second`.\n"
    );
    }
}
