//! The report of a bench run and its writer: a header, each part's tables, the
//! file-descriptor limits, the targets (each part's, in part order), what was left behind
//! and what failed. A part's rows are its own ([`PartReport`]); this module knows no part.

use super::plan::Plan;
use shared::ipc;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::time::Duration;

/// What one part measured, kept until the report is written: its tables and its rows of
/// the Targets table are drawn then, so a table can show a figure of a later part.
pub trait PartReport {
    /// Its Markdown tables; nothing when it measured nothing.
    fn tables(&self, figures: &Figures, o: &mut String);
    /// Its rows of the Targets table ("not measured" when it measured nothing).
    fn targets(&self, _figures: &Figures, _t: &mut Targets) {}
}

/// Figures one part measures that another part's table shows beside its own.
#[derive(Default)]
pub struct Figures {
    /// Part 1, per fleet size: the iceoryx2 runs' median ticks/s (None: no valid run)
    /// and the CPUs they were pinned to.
    pub system: BTreeMap<u32, SystemFigure>,
    /// Part 4, per fleet size: the iceoryx2-event floor's start-up, s.
    pub floor_startup_s: BTreeMap<u32, f64>,
    /// Part 5, per payload size in bytes: the iceoryx2 + doorbell round trip.
    pub bell_round_trip: BTreeMap<usize, Stats>,
}

/// Part 1's figures at one fleet size.
pub struct SystemFigure {
    pub iox_tps: Option<f64>,
    /// "CPU 1", "no", or the mix (summary `cpu` of its iceoryx2 runs).
    pub pinned: String,
}

impl Figures {
    pub fn iox_tps(&self, n: u32) -> Option<f64> {
        self.system.get(&n).and_then(|s| s.iox_tps)
    }
}

/// The whole bench: each part's report, and what the bench keeps across parts (the
/// runs and prefixes to check for leftovers, what failed, what was left behind).
#[derive(Default)]
pub struct Report {
    pub nofile: String,
    /// Load average (1, 5, 15 min) when each part started, and at the end.
    pub load: Vec<(String, String)>,
    /// Every part's report in the order of main's list (a part not run: its empty one).
    pub parts: Vec<Box<dyn PartReport>>,
    pub figures: Figures,
    pub leftovers: Vec<String>,
    pub failures: Vec<String>,
    pub supervisor_pids: Vec<u32>,
    pub prefixes: Vec<String>,
}

/// Percentiles of a set of times.
#[derive(Clone, Copy, Default)]
pub struct Stats {
    pub p50_us: f64,
    pub p99_us: f64,
    pub n: usize,
}

pub fn median(v: &[f64]) -> f64 {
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

pub fn max(v: &[f64]) -> f64 {
    v.iter().copied().fold(f64::NAN, f64::max)
}

/// p50 and p99 of times in ns, in µs.
pub fn percentiles(ns: &mut [u64]) -> Stats {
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

pub fn fmt_rate(x: f64) -> String {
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

pub fn verdict(ok: bool) -> &'static str {
    if ok {
        "met"
    } else {
        "**missed**"
    }
}

pub fn human_size(b: usize) -> String {
    if b >= 1024 {
        format!("{} KiB", b / 1024)
    } else {
        format!("{b} B")
    }
}

/// The rows of the "Targets" table.
pub struct Targets<'a>(&'a mut String);

impl Targets<'_> {
    /// One target: what was measured (or "not measured") and whether it was met.
    pub fn row(&mut self, name: &str, measured: Option<String>, ok: Option<bool>) {
        let _ = writeln!(
            self.0,
            "| {name} | {} | {} |",
            measured.unwrap_or_else(|| "not measured".into()),
            ok.map_or("", verdict)
        );
    }
}

/// What a target measured when every run it needed failed.
pub fn no_valid_run(tried: bool) -> Option<String> {
    tried.then(|| "no valid run (see Failures)".to_string())
}

impl Report {
    /// Records a measurement that failed: `what`, then the error.
    pub fn fail(&mut self, what: String, e: anyhow::Error) {
        self.failures.push(format!("{what}: {e:#}"));
    }

    pub fn render(&self, plan: &Plan, took: Duration) -> String {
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
        for p in &self.parts {
            p.tables(&self.figures, &mut o);
        }
        let _ = writeln!(o, "## RLIMIT_NOFILE\n\n{}\n", self.nofile);
        let _ = writeln!(o, "## Targets\n");
        let _ = writeln!(o, "| target | measured | |\n|---|---|---|");
        let mut t = Targets(&mut o);
        for p in &self.parts {
            p.targets(&self.figures, &mut t);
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
