//! Part 1: lockstep ticks/s of the real `supervisor run --algorithm improved`, over
//! iceoryx2 and in-process, per fleet size, with a step count adapted after each
//! repetition so that a run ticks for about the plan's target time. Also how parts 1 and 3
//! start a supervisor run ([`SupervisorRun`]).

use super::common::{stop_child, wait_timeout};
use super::leftovers;
use super::plan::Plan;
use super::report::{
    fmt_rate, median, no_valid_run, Figures, PartReport, Report, SystemFigure, Targets,
};
use super::setup::Ctx;
use super::startup;
use anyhow::{bail, Context, Result};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// The runs at one fleet size.
#[derive(Default)]
pub struct SystemRow {
    pub iox: Vec<RunResult>,
    pub inproc: Vec<RunResult>,
}

#[derive(Clone, Debug)]
pub struct RunResult {
    pub tps: f64,
    pub startup: f64,
    pub steps: u64,
    pub misses: u64,
    /// The supervisor process's wall time, s (start-up, placement, ticks, teardown).
    pub process_secs: f64,
    /// `cpu` of summary.json: the CPU the run's processes were pinned to, if any.
    pub cpu: Option<u64>,
}

/// Part 1's runs, per fleet size (part 2 reads their start-up).
#[derive(Default)]
pub struct SystemReport {
    pub system: BTreeMap<u32, SystemRow>,
}

impl SystemReport {
    /// The median of `field` over the runs `runs` picks at `n` robots; None without any.
    pub fn median_of(
        &self,
        n: u32,
        runs: fn(&SystemRow) -> &[RunResult],
        field: fn(&RunResult) -> f64,
    ) -> Option<f64> {
        self.system
            .get(&n)
            .map(runs)
            .filter(|v| !v.is_empty())
            .map(|v| median(&v.iter().map(field).collect::<Vec<_>>()))
    }

    pub fn iox_tps(&self, n: u32) -> Option<f64> {
        self.median_of(n, |r| &r.iox, |x| x.tps)
    }

    pub fn inproc_tps(&self, n: u32) -> Option<f64> {
        self.median_of(n, |r| &r.inproc, |x| x.tps)
    }

    /// A 1,000-robot run over iceoryx2 was tried and none was valid.
    pub fn tried_iox_1k(&self) -> bool {
        self.system.get(&1000).is_some_and(|r| r.iox.is_empty())
    }

    /// The median start-up of the iceoryx2 runs of `n` robots.
    pub fn startup(&self, n: u32) -> Option<f64> {
        self.median_of(n, |r| &r.iox, |x| x.startup)
    }

    /// What part 4 shows beside its floors.
    fn figures(&self) -> BTreeMap<u32, SystemFigure> {
        self.system
            .iter()
            .map(|(&n, r)| {
                let figure = SystemFigure {
                    iox_tps: self.iox_tps(n),
                    pinned: pinned(&r.iox),
                };
                (n, figure)
            })
            .collect()
    }
}

/// "CPU 1", "no", or the mix, of the runs' `cpu` fields.
pub fn pinned(v: &[RunResult]) -> String {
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

pub fn run(plan: &Plan, ctx: &Ctx, report: &mut Report) -> SystemReport {
    let mut out = SystemReport::default();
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
        out.system.insert(n, row);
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
                Err(e) => report.fail(format!("inproc N = {n} rep {}", rep + 1), e),
            }
        }
        out.system.insert(n, row);
    }
    report.figures.system = out.figures();
    out
}

/// What [`SupervisorRun::start_algorithm`] runs, named: transport, algorithm and tag are
/// all strings.
pub struct RunSpec<'a> {
    pub robots: u32,
    pub steps: u64,
    pub transport: &'a str,
    pub algorithm: &'a str,
    /// Names the run's folder in the scratch folder.
    pub tag: &'a str,
}

/// `supervisor run --robots n --steps s --algorithm improved --transport t` in a fresh
/// folder of the scratch folder, its stderr in a file beside it.
pub struct SupervisorRun {
    pub child: Child,
    pub pid: u32,
    pub out: PathBuf,
    err_path: PathBuf,
    /// When the process was started.
    pub started: Instant,
}

impl SupervisorRun {
    /// Starts it (after `adjust` had its say on the command); its pid goes into the report
    /// for the final leftovers check.
    pub fn start(
        ctx: &Ctx,
        n: u32,
        steps: u64,
        transport: &str,
        tag: &str,
        report: &mut Report,
        adjust: impl FnOnce(&mut Command),
    ) -> Result<Self> {
        let spec = RunSpec {
            robots: n,
            steps,
            transport,
            algorithm: "improved",
            tag,
        };
        Self::start_algorithm(ctx, &spec, report, adjust)
    }

    /// [`SupervisorRun::start`] with another `--algorithm`.
    pub fn start_algorithm(
        ctx: &Ctx,
        spec: &RunSpec,
        report: &mut Report,
        adjust: impl FnOnce(&mut Command),
    ) -> Result<Self> {
        let RunSpec {
            robots: n,
            steps,
            transport,
            algorithm,
            tag,
        } = *spec;
        let out = ctx.out_dir(tag);
        let err_path = ctx.scratch.join(format!(
            "{}.stderr",
            out.file_name().unwrap().to_string_lossy()
        ));
        let mut c = Command::new(ctx.bins.join("supervisor"));
        c.env("SWARM_BIN_DIR", &ctx.bins)
            .args([
                "run",
                "--robots",
                &n.to_string(),
                "--steps",
                &steps.to_string(),
                "--algorithm",
                algorithm,
                "--transport",
                transport,
                "--out",
            ])
            .arg(&out)
            .stdin(Stdio::null())
            .stdout(Stdio::null());
        c.stderr(std::fs::File::create(&err_path)?);
        adjust(&mut c);
        let started = Instant::now();
        let child = c.spawn().context("starting supervisor")?;
        let pid = child.id();
        report.supervisor_pids.push(pid);
        Ok(Self {
            child,
            pid,
            out,
            err_path,
            started,
        })
    }

    /// Waits up to `limit` for the run to end (stopping it past that), checks it left
    /// nothing behind, removes its files and returns its `summary.json` if it completed.
    pub fn completed_summary(
        &mut self,
        limit: Duration,
        report: &mut Report,
    ) -> Result<serde_json::Value> {
        let status = match wait_timeout(&mut self.child, limit)? {
            Some(s) => s,
            None => {
                stop_child(&mut self.child, Duration::from_secs(10));
                bail!("supervisor overran {limit:?}");
            }
        };
        leftovers::check_run(self.pid, report);
        if !status.success() {
            bail!("supervisor exited with {status}: {}", self.stderr());
        }
        let s: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(self.out.join("summary.json"))
                .context("reading summary.json")?,
        )?;
        self.remove_files();
        if s["reason"] != "completed" {
            bail!("run ended with reason {}", s["reason"]);
        }
        Ok(s)
    }

    /// What it wrote to stderr so far.
    pub fn stderr(&self) -> String {
        std::fs::read_to_string(&self.err_path).unwrap_or_default()
    }

    /// Removes its folder and its stderr file.
    pub fn remove_files(&self) {
        let _ = std::fs::remove_dir_all(&self.out);
        let _ = std::fs::remove_file(&self.err_path);
    }
}

fn run_supervisor(
    ctx: &Ctx,
    n: u32,
    steps: u64,
    transport: &str,
    report: &mut Report,
) -> Result<RunResult> {
    let tag = format!("{transport}-{n}");
    let mut run = SupervisorRun::start(ctx, n, steps, transport, &tag, report, |_| {})?;
    let limit = Duration::from_secs(120) + Duration::from_millis(40 * u64::from(n));
    let status = match wait_timeout(&mut run.child, limit)? {
        Some(s) => s,
        None => {
            stop_child(&mut run.child, Duration::from_secs(10));
            bail!("supervisor overran {limit:?}");
        }
    };
    let process_secs = run.started.elapsed().as_secs_f64();
    leftovers::check_run(run.pid, report);
    if !status.success() {
        let err = run.stderr();
        bail!(
            "supervisor exited with {status}: {}",
            err.lines().rev().take(5).collect::<Vec<_>>().join(" / ")
        );
    }
    let s: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(run.out.join("summary.json")).context("reading summary.json")?,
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
    run.remove_files();
    Ok(r)
}

impl PartReport for SystemReport {
    /// Table 1 and the per-run figures, then table 2 (start-up, from the same runs).
    fn tables(&self, figures: &Figures, o: &mut String) {
        if self.system.is_empty() {
            return;
        }
        self.table(o);
        let startups = self
            .system
            .iter()
            .filter(|(_, r)| !r.iox.is_empty())
            .map(|(&n, r)| (n, r.iox.iter().map(|x| x.startup).collect()))
            .collect();
        startup::table(&startups, figures, o);
    }

    fn targets(&self, _: &Figures, t: &mut Targets) {
        self.targets_of_part_1(t);
        startup::targets(self.startup(1000), self.tried_iox_1k(), t);
    }
}

impl SystemReport {
    fn table(&self, o: &mut String) {
        let _ = writeln!(
            o,
            "## 1. Lockstep throughput, `supervisor run --algorithm improved` (median ticks/s)\n"
        );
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
    }

    fn targets_of_part_1(&self, t: &mut Targets) {
        let tried_iox_1k = self.tried_iox_1k();
        let i20 = self.iox_tps(20);
        t.row(
            "lockstep iceoryx2, 20 robots ≥ 5,000 ticks/s",
            i20.map(|v| format!("{} ticks/s", fmt_rate(v))),
            i20.map(|v| v >= 5000.0),
        );
        let i1k = self.iox_tps(1000);
        t.row(
            "1,000 robot processes ≥ 100 ticks/s",
            i1k.map(|v| format!("{} ticks/s", fmt_rate(v)))
                .or_else(|| no_valid_run(tried_iox_1k)),
            i1k.map(|v| v >= 100.0).or(tried_iox_1k.then_some(false)),
        );
        let r20 = i20.zip(self.inproc_tps(20)).map(|(a, b)| b / a);
        t.row(
            "20 robots multi-process within 5× of inproc",
            r20.map(|r| format!("inproc {r:.1}× faster")),
            r20.map(|r| r <= 5.0),
        );
        let p100k = self.inproc_tps(100_000);
        t.row(
            "inproc 100,000 robots ≥ 10 ticks/s (improved)",
            p100k.map(|v| format!("{} ticks/s", fmt_rate(v))),
            p100k.map(|v| v >= 10.0),
        );
        if let Some(v) = self.inproc_tps(1_000_000) {
            t.row(
                "inproc 1,000,000 robots runs (improved; `--only million`)",
                Some(format!("{} ticks/s", fmt_rate(v))),
                Some(true),
            );
        }
    }
}
