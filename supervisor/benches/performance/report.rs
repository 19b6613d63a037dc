//! The rows every part measured and the Markdown report they make: a header, each part's
//! table, the file-descriptor limits, the targets (each part's, in part order), what was
//! left behind and what failed.

use super::floor::{BellRow, FloorRow};
use super::frames::FrameRow;
use super::hosts::{EchoRow, HostRow};
use super::inproc::{FloorCmp, TickRun};
use super::memory::MemRow;
use super::payload_floor::PayloadRow;
use super::plan::Plan;
use super::python::PyRow;
use super::record::{MatrixRow, RecordRow};
use super::scale::ScaleRow;
use super::system::SystemRow;
use super::trace::TraceRow;
use super::{floor, frames, hosts, inproc, memory, python, record, scale, startup, system, trace};
use shared::ipc;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::time::Duration;

#[derive(Default)]
pub struct Report {
    pub nofile: String,
    /// Load average (1, 5, 15 min) when each part started, and at the end.
    pub load: Vec<(String, String)>,
    pub system: BTreeMap<u32, SystemRow>,
    pub memory: Vec<MemRow>,
    pub floor: Vec<FloorRow>,
    pub bell: Vec<BellRow>,
    /// The payload floor (doorbell + one frame and one action per child per round).
    pub payload: Vec<PayloadRow>,
    pub frames: Vec<FrameRow>,
    pub python: Vec<PyRow>,
    pub scale: Vec<ScaleRow>,
    pub hosts: Vec<HostRow>,
    pub host_echo: Vec<EchoRow>,
    pub record: Vec<RecordRow>,
    pub trace: Vec<TraceRow>,
    pub matrix: Vec<MatrixRow>,
    pub inproc_floor: Vec<FloorCmp>,
    pub inproc_ticks: Vec<TickRun>,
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
        if !self.system.is_empty() {
            system::table(self, &mut o);
            startup::table(self, &mut o);
        }
        if !self.memory.is_empty() {
            memory::table(self, &mut o);
        }
        if !self.floor.is_empty() || !self.bell.is_empty() {
            floor::table(self, &mut o);
        }
        if !self.frames.is_empty() {
            frames::table(self, &mut o);
        }
        if !self.python.is_empty() {
            python::table(self, &mut o);
        }
        if !self.scale.is_empty() {
            scale::table(self, &mut o);
        }
        if !self.hosts.is_empty() || !self.host_echo.is_empty() {
            hosts::table(self, &mut o);
        }
        if !self.record.is_empty() || !self.matrix.is_empty() {
            record::table(self, &mut o);
        }
        inproc::table(self, &mut o);
        if !self.trace.is_empty() {
            trace::table(self, &mut o);
        }
        let _ = writeln!(o, "## RLIMIT_NOFILE\n\n{}\n", self.nofile);
        let _ = writeln!(o, "## Targets\n");
        let _ = writeln!(o, "| target | measured | |\n|---|---|---|");
        let mut t = Targets(&mut o);
        system::targets(self, &mut t);
        startup::targets(self, &mut t);
        memory::targets(self, &mut t);
        floor::targets(self, &mut t);
        frames::targets(self, &mut t);
        scale::targets(self, &mut t);
        hosts::targets(self, &mut t);
        inproc::targets(self, &mut t);
        trace::targets(self, &mut t);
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
