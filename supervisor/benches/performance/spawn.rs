//! Part 2b (`--only startup`; with `scale` asked too, at its sizes as well): robots
//! forked from the run's fork server against one exec each (`--spawn fork|exec`), runs of
//! a few ticks taken in turn (fork, exec, fork, exec…) so that both see the same load:
//! the start-up (medium spawn → every robot registered), the whole process's time, and
//! the deadline misses of ticks 0-5. After each pair, the same size through
//! [`spawn_floor`](super::spawn_floor): iceoryx2's own cost of the fleet's services and
//! ports, forked the same way, with nothing of the system around it.

use super::common::wait_timeout;
use super::plan::Plan;
use super::report::{max, median, Figures, PartReport, Report, Targets};
use super::setup::Ctx;
use super::spawn_floor::{self, FloorStart};
use super::system::SupervisorRun;
use anyhow::Result;
use std::fmt::Write as _;
use std::time::Duration;

/// How the robots of a run were started.
pub const MODES: [&str; 2] = ["fork", "exec"];
/// Ticks of a start-up run: the first ones, where a slow start misses deadlines.
const STEPS: u64 = 6;

/// One start-up run.
pub struct SpawnRow {
    pub n: u32,
    pub mode: &'static str,
    /// Medium spawn → every robot registered (`startup_seconds`).
    pub startup_s: f64,
    /// The supervisor process from start to exit (the teardown included).
    pub process_s: f64,
    /// Deadline misses in ticks 0-5 (`metrics.csv`).
    pub early_misses: u64,
}

/// The start-up runs.
#[derive(Default)]
pub struct SpawnReport {
    pub rows: Vec<SpawnRow>,
    /// The floor's runs, by size.
    pub floor: Vec<(u32, FloorStart)>,
}

/// Every start-up run, fork and exec in turn, `plan.reps` of each per size.
pub fn run(plan: &Plan, ctx: &Ctx, report: &mut Report) -> SpawnReport {
    let mut out = SpawnReport::default();
    for &n in &plan.startup {
        for rep in 0..plan.reps {
            for mode in MODES {
                eprintln!(
                    "bench: start-up of {n} robots by {mode} ({}/{})",
                    rep + 1,
                    plan.reps
                );
                match one(ctx, n, mode, report) {
                    Ok(r) => {
                        eprintln!(
                            "bench:   up in {:.2} s, process {:.2} s, {} misses in ticks 0-5",
                            r.startup_s, r.process_s, r.early_misses
                        );
                        out.rows.push(r);
                    }
                    Err(e) => report.fail(format!("start-up of {n} robots by {mode}"), e),
                }
            }
            eprintln!("bench: iceoryx2's start-up floor of {n} robots");
            match spawn_floor::run(n, report) {
                Ok(f) => {
                    eprintln!(
                        "bench:   up in {:.2} s, CPU {:.2} s (the medium's side {:.2} s)",
                        f.up_s, f.cpu_s, f.medium_cpu_s
                    );
                    out.floor.push((n, f));
                }
                Err(e) => report.fail(format!("start-up floor of {n} robots"), e),
            }
        }
    }
    out
}

fn one(ctx: &Ctx, n: u32, mode: &'static str, report: &mut Report) -> Result<SpawnRow> {
    let tag = format!("spawn-{mode}-{n}");
    let mut run = SupervisorRun::start(ctx, n, STEPS, "iceoryx2", &tag, report, |c| {
        c.args(["--spawn", mode]);
    })?;
    let limit = Duration::from_secs(120) + Duration::from_millis(40 * u64::from(n));
    let status = wait_timeout(&mut run.child, limit)?;
    let process_s = run.started.elapsed().as_secs_f64();
    // Read before `completed_summary` removes the folder.
    let early = match status {
        Some(_) => early_misses(&run.out.join("metrics.csv")),
        None => Ok(0),
    };
    let s = run.completed_summary(Duration::from_secs(1), report)?;
    Ok(SpawnRow {
        n,
        mode,
        startup_s: s["startup_seconds"].as_f64().unwrap_or(f64::NAN),
        process_s,
        early_misses: early?,
    })
}

/// The two columns of `metrics.csv` a start-up run reads.
#[derive(serde::Deserialize)]
struct Misses {
    tick: u64,
    deadline_misses: u64,
}

/// Deadline misses of ticks 0-5 in the `metrics.csv` at `path`.
fn early_misses(path: &std::path::Path) -> Result<u64> {
    let rows: Vec<Misses> = supervisor::observe::table::read(path, &[])?;
    Ok(rows
        .iter()
        .filter(|r| r.tick <= 5)
        .map(|r| r.deadline_misses)
        .sum())
}

impl PartReport for SpawnReport {
    /// Each size's medians by mode, side by side.
    fn tables(&self, _: &Figures, o: &mut String) {
        if self.rows.is_empty() {
            return;
        }
        let _ = writeln!(
            o,
            "\n## 2b. Start-up by the fork server against one exec per robot (`--only startup`)\n"
        );
        let _ = writeln!(o, "Runs of {STEPS} ticks, fork and exec in turn. Start-up: medium spawn → every robot registered (`startup_seconds`); process: the supervisor from start to exit, the teardown included.\n");
        let _ = writeln!(o, "The floor: iceoryx2 alone making the same services and ports, the robots forked the same way, nothing else (`spawn_floor`); its CPU is the whole floor's, the medium's side in brackets.\n");
        let _ = writeln!(o, "| N | runs each | fork start-up median (min–max) s | exec start-up median (min–max) s | fork / exec | fork process s | exec process s | misses in ticks 0-5, fork / exec (most) | floor up median (min–max) s | fork / floor | floor CPU s (medium's side) |");
        let _ = writeln!(
            o,
            "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
        );
        let mut sizes: Vec<u32> = self.rows.iter().map(|r| r.n).collect();
        sizes.dedup();
        for n in sizes {
            let of = |mode: &str| -> Vec<&SpawnRow> {
                self.rows
                    .iter()
                    .filter(|r| r.n == n && r.mode == mode)
                    .collect()
            };
            let (f, e) = (of("fork"), of("exec"));
            let up = |v: &[&SpawnRow]| v.iter().map(|r| r.startup_s).collect::<Vec<f64>>();
            let proc_ =
                |v: &[&SpawnRow]| median(&v.iter().map(|r| r.process_s).collect::<Vec<_>>());
            let range = |v: &[f64]| {
                format!(
                    "{:.2} ({:.2}–{:.2})",
                    median(v),
                    v.iter().copied().fold(f64::INFINITY, f64::min),
                    max(v)
                )
            };
            let most = |v: &[&SpawnRow]| v.iter().map(|r| r.early_misses).max().unwrap_or(0);
            let fl: Vec<&FloorStart> = self
                .floor
                .iter()
                .filter(|(m, _)| *m == n)
                .map(|(_, f)| f)
                .collect();
            let fl_up: Vec<f64> = fl.iter().map(|f| f.up_s).collect();
            let (floor, ratio, cpu) = if fl.is_empty() {
                ("—".to_string(), "—".to_string(), "—".to_string())
            } else {
                (
                    range(&fl_up),
                    format!("{:.2}×", median(&up(&f)) / median(&fl_up)),
                    format!(
                        "{:.2} ({:.2})",
                        median(&fl.iter().map(|f| f.cpu_s).collect::<Vec<_>>()),
                        median(&fl.iter().map(|f| f.medium_cpu_s).collect::<Vec<_>>())
                    ),
                )
            };
            let _ = writeln!(
                o,
                "| {n} | {} / {} | {} | {} | {:.2}× | {:.2} | {:.2} | {} / {} | {floor} | {ratio} | {cpu} |",
                f.len(),
                e.len(),
                range(&up(&f)),
                range(&up(&e)),
                median(&up(&f)) / median(&up(&e)),
                proc_(&f),
                proc_(&e),
                most(&f),
                most(&e)
            );
        }
        let _ = writeln!(o);
    }

    /// The fork server's targets: only a run at the size says.
    fn targets(&self, _: &Figures, t: &mut Targets) {
        let fork = |n: u32| -> Vec<&SpawnRow> {
            self.rows
                .iter()
                .filter(|r| r.n == n && r.mode == "fork")
                .collect()
        };
        for (n, limit) in [(1000, 1.0), (10_000, 8.0)] {
            let v = fork(n);
            let m =
                (!v.is_empty()).then(|| median(&v.iter().map(|r| r.startup_s).collect::<Vec<_>>()));
            t.row(
                &format!("{n} robots forked, up and registered ≤ {limit} s"),
                m.map(|m| format!("{m:.2} s (median of {})", v.len())),
                m.map(|m| m <= limit),
            );
        }
        let v = fork(10_000);
        let most = v.iter().map(|r| r.early_misses).max();
        t.row(
            "… no deadline miss in ticks 0-5 at 10,000 forked robots",
            most.map(|m| format!("{m} (most of {} runs)", v.len())),
            most.map(|m| m == 0),
        );
    }
}
