//! Part 6: a Python controller against the Rust one — `examples/python/alpha_grid.py`
//! (byte-identical to `--algorithm alpha`, tested in tests/python.rs) and Rust grid alpha,
//! side by side in one run of the suite: lockstep over iceoryx2, µs of wall time per
//! robot-tick (median of the repetitions), and the private memory of one robot process of
//! each kind after 20 ticks (part 3's sampling).

use super::common::stop_child;
use super::leftovers;
use super::memory::sample;
use super::plan::Plan;
use super::report::{median, Figures, PartReport, Report};
use super::setup::Ctx;
use super::system::{RunSpec, SupervisorRun};
use anyhow::{bail, Context, Result};
use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::Duration;

pub struct PyRow {
    pub n: u32,
    pub rust_us: Vec<f64>,
    pub python_us: Vec<f64>,
    pub rust_private_mib: f64,
    pub python_private_mib: f64,
}

fn python_alpha() -> String {
    let file = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../examples/python/alpha_grid.py")
        .canonicalize()
        .unwrap_or_else(|_| PathBuf::from("examples/python/alpha_grid.py"));
    format!("python:{}", file.display())
}

/// Part 6's rows, one per fleet size.
#[derive(Default)]
pub struct PythonReport {
    pub python: Vec<PyRow>,
}

pub fn run(plan: &Plan, ctx: &Ctx, report: &mut Report) -> PythonReport {
    let mut out = PythonReport::default();
    let py = python_alpha();
    for &n in &plan.python {
        eprintln!("bench: python against rust at N = {n}");
        let mut row = PyRow {
            n,
            rust_us: vec![],
            python_us: vec![],
            rust_private_mib: f64::NAN,
            python_private_mib: f64::NAN,
        };
        // Alternating, so load changes hit both alike.
        for _ in 0..plan.reps {
            for (alg, out) in [("alpha", 0), (py.as_str(), 1)] {
                match us_per_robot_tick(ctx, n, plan.python_steps, alg, report) {
                    Ok(us) if out == 0 => row.rust_us.push(us),
                    Ok(us) => row.python_us.push(us),
                    Err(e) => report.fail(format!("python part, {alg} at N = {n}"), e),
                }
            }
        }
        for (alg, slot) in [("alpha", 0), (py.as_str(), 1)] {
            match private_per_robot(ctx, n, alg, report) {
                Ok(m) if slot == 0 => row.rust_private_mib = m,
                Ok(m) => row.python_private_mib = m,
                Err(e) => report.fail(format!("python part, memory of {alg} at N = {n}"), e),
            }
        }
        out.python.push(row);
    }
    out
}

fn us_per_robot_tick(ctx: &Ctx, n: u32, steps: u64, alg: &str, report: &mut Report) -> Result<f64> {
    let spec = RunSpec {
        robots: n,
        steps,
        transport: "iceoryx2",
        algorithm: alg,
        tag: &format!("python-{n}"),
    };
    let mut run = SupervisorRun::start_algorithm(ctx, &spec, report, |_| {})?;
    let s = run.completed_summary(Duration::from_secs(300), report)?;
    let tps = s["ticks_per_second"].as_f64().context("ticks_per_second")?;
    if tps <= 0.0 {
        bail!("no ticks measured");
    }
    Ok(1e6 / (tps * f64::from(n)))
}

/// The median private memory of the run's robot processes, MiB.
fn private_per_robot(ctx: &Ctx, n: u32, alg: &str, report: &mut Report) -> Result<f64> {
    let spec = RunSpec {
        robots: n,
        steps: 100_000_000,
        transport: "iceoryx2",
        algorithm: alg,
        tag: &format!("python-memory-{n}"),
    };
    let mut run = SupervisorRun::start_algorithm(ctx, &spec, report, |_| {})?;
    let pid = run.pid;
    let row = sample(&mut run, n, false);
    stop_child(&mut run.child, Duration::from_secs(30));
    leftovers::check_run(pid, report);
    run.remove_files();
    Ok(median(&row?.private_mib))
}

impl PartReport for PythonReport {
    fn tables(&self, _: &Figures, o: &mut String) {
        if self.python.is_empty() {
            return;
        }
        let _ = writeln!(
            o,
            "## 6. Python against Rust controllers (grid alpha, lockstep over iceoryx2)\n"
        );
        let _ = writeln!(o, "| N | Rust µs per robot-tick | Python µs per robot-tick | Python / Rust | private MiB per robot, Rust | private MiB per robot, Python |");
        let _ = writeln!(o, "|---:|---:|---:|---:|---:|---:|");
        for r in &self.python {
            let (a, b) = (median(&r.rust_us), median(&r.python_us));
            let _ = writeln!(
                o,
                "| {} | {a:.1} | {b:.1} | {:.1}× | {:.2} | {:.2} |",
                r.n,
                b / a,
                r.rust_private_mib,
                r.python_private_mib
            );
        }
        let _ = writeln!(
        o,
        "\nµs per robot-tick = 1e6 / (ticks/s × N), the run's own `ticks_per_second`; medians over the repetitions, the two controllers alternating. Memory: Private_Clean + Private_Dirty of each robot process after 20 ticks, median over the fleet.\n"
    );
    }
}
