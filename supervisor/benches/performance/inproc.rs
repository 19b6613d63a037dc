//! Part 10 (`--only inproc`): the in-process engine against a floor of the machine.
//!
//! 1. A kernel doing the work of one tick's sensing and step as plainly as it can be
//!    done in f64 ([`kernel`]), side by side with the engine's own sensing (the code the
//!    medium senses with, broadcasts read in place as the in-process engine does) and
//!    world step, over the same world (placed as `supervisor run` places it, two ticks
//!    of the real controllers run so that broadcasts are in flight): CPU seconds of this
//!    process per tick, medians of interleaved repetitions, and their ratio.
//! 2. (also `--only inproc-ticks`; the first alone is `--only inproc-floor`) Whole
//!    `supervisor run --transport inproc --algorithm improved` runs (every robot
//!    deciding) at 10,000 / 100,000 / 1,000,000 robots: ticks/s of the ticking and the
//!    process's peak resident memory; with `--before DIR` the supervisor in `DIR` too,
//!    the two runs alternating (A B A B).

use super::common::{stop_child, wait_timeout};
use super::leftovers;
use super::plan::Plan;
use super::report::{fmt_rate, median, Figures, PartReport, Report, Targets};
use super::setup::Ctx;
use anyhow::{bail, Context, Result};
use nix::sys::resource::UsageWho;
use radio_medium::{initial_truth, Medium, MediumParams, SenseScratch};
use rayon::prelude::*;
use robot_agent::{Controller, Recall};
use shared::controller_config::ControllerConfig;
use shared::scenario::{Noise, Scenario};
use shared::wire::{Action, Frame, Neighbour, MAX_NEIGHBOURS};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};
use supervisor::scenario::placement::place;

mod kernel;

/// One fleet size of the floor comparison: CPU s per tick, medians.
pub struct FloorCmp {
    pub n: u32,
    pub neighbours: f64,
    pub candidates: f64,
    pub kernel_sort: f64,
    pub kernel_sense: f64,
    pub kernel_step: f64,
    pub engine_sense: f64,
    pub engine_step: f64,
    /// Sensing and every controller deciding (the engine's tick but for the step).
    pub engine_decide: f64,
}

impl FloorCmp {
    fn kernel(&self) -> f64 {
        self.kernel_sort + self.kernel_sense + self.kernel_step
    }
    fn engine(&self) -> f64 {
        self.engine_sense + self.engine_step
    }
    pub fn ratio(&self) -> f64 {
        self.engine() / self.kernel()
    }
}

/// One whole run of the supervisor.
pub struct TickRun {
    pub n: u32,
    /// "after" (this build) or "before" (`--before`).
    pub which: &'static str,
    pub steps: u64,
    pub tps: f64,
    pub peak_mib: f64,
    pub process_secs: f64,
}

fn cpu_seconds() -> f64 {
    super::common::cpu_seconds(UsageWho::RUSAGE_SELF).unwrap_or(f64::NAN)
}

fn cpu_of(pass: impl FnOnce()) -> f64 {
    let c0 = cpu_seconds();
    pass();
    cpu_seconds() - c0
}

/// No previous frame: the warm-up ticks need none (only a robot sensing no one asks).
struct Forgotten;

impl Recall for Forgotten {
    fn previous(&mut self) -> Option<&Frame> {
        None
    }
}

/// The scenario both sides run: the defaults at `n` robots, with the thesis's range noise
/// so that every reading draws its hash.
fn scenario(n: u32) -> Scenario {
    Scenario {
        robots: n,
        noise: Noise::Thesis { percent: 10.0 },
        ..Scenario::default()
    }
}

/// Part 10's rows: the kernel-floor comparisons and the whole in-process runs.
#[derive(Default)]
pub struct InprocReport {
    pub inproc_floor: Vec<FloorCmp>,
    pub inproc_ticks: Vec<TickRun>,
}

pub fn run(plan: &Plan, ctx: &Ctx, report: &mut Report) -> InprocReport {
    let mut out = InprocReport::default();
    let all = plan.wants("inproc");
    let floor: &[u32] = if all || plan.wants("inproc-floor") {
        &plan.inproc_floor
    } else {
        &[]
    };
    let ticks: &[(u32, u64)] = if all || plan.wants("inproc-ticks") {
        &plan.inproc_ticks
    } else {
        &[]
    };
    for &n in floor {
        eprintln!("bench: inproc floor N = {n}");
        match compare(n, plan.inproc_reps) {
            Ok(row) => {
                eprintln!(
                    "bench:   kernel {:.4} CPU s, engine {:.4} CPU s, ratio {:.2}",
                    row.kernel(),
                    row.engine(),
                    row.ratio()
                );
                out.inproc_floor.push(row)
            }
            Err(e) => report.fail(format!("inproc floor N = {n}"), e),
        }
    }
    for &(n, steps) in ticks {
        let mut bins: Vec<(&'static str, PathBuf)> = vec![("after", ctx.bins.clone())];
        if let Some(b) = &plan.before {
            bins.insert(0, ("before", b.clone()));
        }
        // A million robots take minutes a run (placement alone about one).
        let reps = if n >= 1_000_000 {
            1
        } else {
            plan.inproc_reps.min(3)
        };
        for rep in 0..reps {
            for (which, dir) in &bins {
                eprintln!(
                    "bench: inproc {which} N = {n} rep {} steps {steps}",
                    rep + 1
                );
                match tick_run(ctx, dir, n, steps, which, report) {
                    Ok(r) => {
                        eprintln!(
                            "bench:   {} ticks/s, peak {:.0} MiB",
                            fmt_rate(r.tps),
                            r.peak_mib
                        );
                        out.inproc_ticks.push(r)
                    }
                    Err(e) => report.fail(format!("inproc {which} N = {n} rep {}", rep + 1), e),
                }
            }
        }
    }
    out
}

/// The world after two warm ticks, and the actions of the last one.
type Controllers = Vec<Mutex<Box<dyn Controller>>>;

fn warm(s: &Scenario) -> Result<(Medium, Vec<Option<Action>>, Controllers)> {
    let mut medium = Medium::new(MediumParams::from_scenario(s), initial_truth(&place(s)));
    let controllers: Controllers = (0..s.robots)
        .map(|id| robot_agent::build(&ControllerConfig::for_robot(s, id)).map(Mutex::new))
        .collect::<Result<_, _>>()
        .map_err(|e| anyhow::anyhow!("building a controller: {}", e.last_line))?;
    let mut actions = vec![None; s.robots as usize];
    for tick in 0..2 {
        let order: Vec<u32> = medium.live_by_place().collect();
        actions = decide(&medium, &controllers, tick, &order);
        medium.step(&actions);
    }
    Ok((medium, actions, controllers))
}

/// Every robot of `order` senses its frame and decides on it; the actions by id.
fn decide(
    medium: &Medium,
    controllers: &Controllers,
    tick: u64,
    order: &[u32],
) -> Vec<Option<Action>> {
    let decided: Vec<(u32, Option<Action>)> = order
        .par_iter()
        .with_min_len(256)
        .map_init(
            || (Frame::boxed_zeroed(), SenseScratch::default()),
            |(frame, scratch), &id| {
                medium.sense_with(tick, id, frame, scratch);
                let mut c = controllers[id as usize].lock().expect("one user per robot");
                (id, c.try_step_recalling(frame, &mut Forgotten).ok())
            },
        )
        .collect();
    let mut actions = vec![None; medium.params().robots as usize];
    for (id, a) in decided {
        actions[id as usize] = a;
    }
    actions
}

/// The engine's sensing of every live robot at `tick`, as the in-process engine senses
/// (neighbours into a thread's scratch, broadcasts looked up in place); (kept, heard).
fn engine_sense(medium: &Medium, tick: u64, order: &[u32]) -> (u64, u64) {
    order
        .par_iter()
        .with_min_len(256)
        .map_init(
            || ([Neighbour::EMPTY; MAX_NEIGHBOURS], SenseScratch::default()),
            |(ns, scratch), &id| {
                let (kept, _) = medium.sense_neighbours(tick, id, ns, scratch);
                let heard = ns[..kept]
                    .iter()
                    .filter(|n| medium.in_flight(n.id).is_some())
                    .count();
                std::hint::black_box(&ns);
                (kept as u64, heard as u64)
            },
        )
        .reduce(|| (0, 0), |a, b| (a.0 + b.0, a.1 + b.1))
}

fn compare(n: u32, reps: usize) -> Result<FloorCmp> {
    let s = scenario(n);
    let (mut medium, actions, controllers) = warm(&s)?;
    let tick = 2;
    let order: Vec<u32> = medium.live_by_place().collect();
    let p = medium.params().clone();
    let truth = &medium.world().robots;
    let mut k = kernel::Kernel::new(
        truth.iter().map(|r| (r.x, r.y, r.heading)),
        p.radius,
        p.search_radius(),
        p.step_length,
        p.seed,
        p.noise.percent().unwrap_or(0.0),
    );
    let (mut ks, mut kn, mut kt, mut es, mut et, mut ed) =
        (vec![], vec![], vec![], vec![], vec![], vec![]);
    let (mut kept, mut candidates) = (0, 0);
    for rep in 0..reps {
        ks.push(cpu_of(|| k.sort()));
        kn.push(cpu_of(|| (kept, candidates) = k.sense(tick)));
        kt.push(cpu_of(|| k.step()));
        let mut engine_kept = 0;
        es.push(cpu_of(|| {
            engine_kept = engine_sense(&medium, tick, &order).0
        }));
        // Same world, same hash of (seed, tick, i, j), same rule: the kernel must keep
        // exactly as many neighbours as the engine (before either has stepped).
        if rep == 0 && kept != engine_kept {
            bail!("the kernel kept {kept} neighbours, the engine {engine_kept}: not the same work");
        }
        et.push(cpu_of(|| medium.step(&actions)));
        // The controllers decide on filled frames, as a robot process gets them.
        ed.push(cpu_of(|| {
            std::hint::black_box(decide(&medium, &controllers, tick, &order));
        }));
    }
    Ok(FloorCmp {
        n,
        neighbours: kept as f64 / f64::from(n),
        candidates: candidates as f64 / f64::from(n),
        kernel_sort: median(&ks),
        kernel_sense: median(&kn),
        kernel_step: median(&kt),
        engine_sense: median(&es),
        engine_step: median(&et),
        engine_decide: median(&ed),
    })
}

/// The peak resident memory of process `pid` so far (VmHWM), MiB.
fn peak_mib(pid: u32) -> Option<f64> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

fn tick_run(
    ctx: &Ctx,
    bins: &Path,
    n: u32,
    steps: u64,
    which: &'static str,
    report: &mut Report,
) -> Result<TickRun> {
    let out = ctx.out_dir(&format!("inproc-{which}-{n}"));
    let err = out.with_extension("stderr");
    let started = Instant::now();
    let mut child = Command::new(bins.join("supervisor"))
        .env("SWARM_BIN_DIR", bins)
        .args(["run", "--transport", "inproc", "--algorithm", "improved"])
        .args(["--robots", &n.to_string(), "--steps", &steps.to_string()])
        .arg("--out")
        .arg(&out)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&err)?)
        .spawn()
        .context("starting supervisor")?;
    let pid = child.id();
    report.supervisor_pids.push(pid);
    // Placing a million robots alone takes about a minute here.
    let limit = Duration::from_secs(120) + Duration::from_micros((steps + 10) * u64::from(n) * 20);
    let mut peak = 0.0f64;
    let status = loop {
        if let Some(s) = child.try_wait()? {
            break s;
        }
        peak = peak.max(peak_mib(pid).unwrap_or(0.0));
        if started.elapsed() > limit {
            stop_child(&mut child, Duration::from_secs(10));
            leftovers::check_run(pid, report);
            let _ = std::fs::remove_dir_all(&out);
            let _ = std::fs::remove_file(&err);
            bail!("supervisor overran {limit:?}");
        }
        let _ = wait_timeout(&mut child, Duration::from_millis(20))?;
    };
    let process_secs = started.elapsed().as_secs_f64();
    leftovers::check_run(pid, report);
    let stderr = std::fs::read_to_string(&err).unwrap_or_default();
    let _ = std::fs::remove_file(&err);
    if !status.success() {
        let _ = std::fs::remove_dir_all(&out);
        bail!(
            "supervisor exited with {status}: {}",
            stderr.lines().rev().take(3).collect::<Vec<_>>().join(" / ")
        );
    }
    let summary: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("summary.json")).context("reading summary.json")?,
    )?;
    let _ = std::fs::remove_dir_all(&out);
    if summary["reason"] != "completed" {
        bail!("run ended with reason {}", summary["reason"]);
    }
    Ok(TickRun {
        n,
        which,
        steps,
        tps: summary["ticks_per_second"]
            .as_f64()
            .context("ticks_per_second")?,
        peak_mib: peak,
        process_secs,
    })
}

/// (ticks/s, peak MiB, process wall s) medians and the number of runs.
fn ticks_median(ticks: &[TickRun], n: u32, which: &str) -> Option<(f64, f64, f64, usize)> {
    let runs: Vec<&TickRun> = ticks
        .iter()
        .filter(|r| r.n == n && r.which == which)
        .collect();
    if runs.is_empty() {
        return None;
    }
    let tps: Vec<f64> = runs.iter().map(|r| r.tps).collect();
    let mem: Vec<f64> = runs.iter().map(|r| r.peak_mib).collect();
    let wall: Vec<f64> = runs.iter().map(|r| r.process_secs).collect();
    Some((median(&tps), median(&mem), median(&wall), runs.len()))
}

impl PartReport for InprocReport {
    fn tables(&self, _: &Figures, o: &mut String) {
        if !self.inproc_floor.is_empty() {
            let _ = writeln!(o, "## 10. In-process sensing + step against a kernel floor (CPU s of this process per tick, medians)\n");
            let _ = writeln!(o, "Same world (placed as `supervisor run` places it, defaults with `--noise thesis:10`, two ticks of the improved controllers run); the kernel is `benches/performance/inproc/kernel.rs` (f64, structure of arrays, counting sort into cells, 3×3 runs, one SplitMix64 hash per reading, ≤ 32 nearest kept in order, sectors by sign tests and tangent comparisons, a step).\n");
            let _ = writeln!(o, "| N | neighbours / candidates per robot (kernel) | kernel: sort + sense + step | kernel total | engine: sense + step | engine total | engine / kernel | engine: frames sensed + every controller deciding |");
            let _ = writeln!(o, "|---:|---:|---:|---:|---:|---:|---:|---:|");
            for r in &self.inproc_floor {
                let _ = writeln!(
                o,
                "| {} | {:.1} / {:.1} | {:.4} + {:.4} + {:.4} | {:.4} | {:.4} + {:.4} | {:.4} | {:.2} | {:.4} |",
                r.n,
                r.neighbours,
                r.candidates,
                r.kernel_sort,
                r.kernel_sense,
                r.kernel_step,
                r.kernel(),
                r.engine_sense,
                r.engine_step,
                r.engine(),
                r.ratio(),
                r.engine_decide
            );
            }
            let _ = writeln!(o);
        }
        if !self.inproc_ticks.is_empty() {
            let _ = writeln!(o, "## 10b. `supervisor run --transport inproc --algorithm improved`, every robot deciding (medians)\n");
            let _ = writeln!(
            o,
            "| N | steps | build | ticks/s | peak resident memory | process wall s (placement included) | runs |"
        );
            let _ = writeln!(o, "|---:|---:|---|---:|---:|---:|---:|");
            let mut sizes: Vec<(u32, u64)> =
                self.inproc_ticks.iter().map(|r| (r.n, r.steps)).collect();
            sizes.dedup();
            for (n, steps) in sizes {
                for which in ["before", "after"] {
                    if let Some((tps, mem, wall, k)) = ticks_median(&self.inproc_ticks, n, which) {
                        let _ = writeln!(
                            o,
                            "| {n} | {steps} | {which} | {} | {mem:.0} MiB | {wall:.1} | {k} |",
                            fmt_rate(tps)
                        );
                    }
                }
            }
            let _ = writeln!(o);
        }
    }

    fn targets(&self, _: &Figures, t: &mut Targets) {
        for r in &self.inproc_floor {
            t.row(
                &format!(
                    "inproc sensing + step at {} robots ≤ 1.5× the kernel floor",
                    r.n
                ),
                Some(format!("{:.2}×", r.ratio())),
                Some(r.ratio() <= 1.5),
            );
        }
        for (n, want) in [(10_000, 100.0), (100_000, 10.0), (1_000_000, 1.0)] {
            if let Some((tps, mem, _, _)) = ticks_median(&self.inproc_ticks, n, "after") {
                t.row(
                    &format!("inproc {n} robots, improved, every robot deciding ≥ {want} ticks/s"),
                    Some(format!("{} ticks/s ({mem:.0} MiB)", fmt_rate(tps))),
                    Some(tps >= want),
                );
            }
        }
    }
}
