//! Performance and scale: `cargo bench -p supervisor` (full, ~8 min on 2 cores) or
//! `cargo bench -p supervisor -- --quick` (a short run, < 2 min; also
//! `SWARM_BENCH_QUICK=1 cargo bench -p supervisor`). The supervisor's lib and bin are
//! `bench = false`, so `--quick` reaches only this suite.
//!
//! `tests/bench_smoke.rs` includes this folder as the `bench_smoke` test target, which
//! `cargo test --workspace` (CI) runs: built without optimisations (or run as
//! `bench_smoke`) it runs a smaller quick plan against the binaries next to
//! `CARGO_BIN_EXE_supervisor`, built in the test's own profile (`cargo build --bins`, as
//! the `tests` package does: `cargo test` builds no other package's binary), prints the
//! tables and exits non-zero if a measurement failed or anything was left behind. It
//! asserts no timings.
//!
//! Seven parts, each printed as a Markdown table (and written to
//! `target/swarm-bench-report.md`, the smoke run to `target/swarm-bench-smoke-report.md`):
//!
//! 1. lockstep ticks/s of the real `supervisor run` over iceoryx2 and in-process, side by
//!    side per fleet size, medians over repetitions, and whether the run was pinned to one
//!    CPU (`cpu` of `summary.json`);
//! 2. fleet start-up (medium spawn → first snapshot, every robot registered);
//! 3. private memory of each `robot-agent` process during a long run;
//! 4. the floor: a bare wake-up ping from one process to N child processes and back,
//!    through the run's doorbell (futex words, as the system wakes up; on one CPU when the
//!    system's `affinity = auto` would pin) and through iceoryx2 events (the former wake-up
//!    path, as a second reference), and the full system's ratio to them; and the payload
//!    floor, the doorbell floor plus one header-only frame and one action per child, its
//!    parent's side in shard processes above 1,024 children (as the medium's port workers);
//! 5. one frame medium → robot → medium over iceoryx2 (events + WaitSet, and busy
//!    polling) against a Unix domain socket, at 64 B, 4 KiB and 64 KiB;
//! 6. (see [`python`]) a Python controller against the Rust one;
//! 7. only with `--only scale` (it holds ~21 GB): the biggest fleet of robot processes,
//!    10,000 (quick: 2,000) — start-up, ticks/s, every robot alive, descriptors and
//!    private memory of the medium, its port workers and the robots, nothing left after
//!    SIGTERM; then part 4's doorbell and payload floors at the same N.
//! 8. robots on another host: a network namespace with its own `/dev/shm` and a
//!    `supervisor host` in it (needs root, as CI has), one host against N/2 + N/2, the
//!    CPU per relayed frame, and a Zenoh TCP round trip next to part 5's.
//! 9. recording and the matrix model (`record`);
//! 10. (only with `--only inproc`, or `inproc-floor` / `inproc-ticks` for one half; see
//!     [`inproc`]) the in-process engine's sensing and step beside a kernel floor doing
//!     the same work, and whole in-process runs of 10,000 / 100,000 / 1,000,000 robots,
//!     against the supervisor in `--before DIR` too when given.
//!
//! The child processes of parts 4 and 5 are this executable, re-executed with
//! `SWARM_BENCH_CHILD` set. Every child is reaped and every iceoryx2 and doorbell file is
//! removed; the bench checks and reports that at the end.
//!
//! 11. (see [`trace`]) what `--trace` costs at 100 robots, every robot traced.
//!
//! Options after `--`: `--quick`; `--only system,memory,floor,frames,python,scale,hosts,inproc,trace` to run
//! some parts; `--shards-of K` to shard the payload floor above K children; `--reps K` to override the repetitions of part 1; `--no-build` to use the
//! binaries already in `target/release` instead of running `cargo build --release`
//! first; `--sizes 20,100` to measure only these fleet sizes (parts 1, 3, 4, 6 and 7);
//! `--before DIR` to run part 10's whole runs with the `supervisor` in `DIR` too.
//!
//! The modules, in the order a bench run goes through them:
//!
//! - [`plan`]: the options above, turned into what to measure;
//! - [`setup`]: the binaries, the file-descriptor limit, the scratch folder, the load;
//! - [`system`] (part 1), [`startup`] (part 2), [`spawn`] (part 2b: fork against exec, beside [`spawn_floor`], iceoryx2's own cost), [`memory`] (part 3), [`floor`] (part 4;
//!   its payload floor in [`payload_floor`], sharded in [`payload_shard`], the parent's
//!   side of a child in [`payload_port`]), [`frames`] (part 5), [`python`] (part 6),
//!   [`scale`] (part 7), [`hosts`] (part 8), [`record`] (part 9), [`inproc`] (part 10),
//!   [`trace`] (part 11): each measures its part and returns its report (its rows, its
//!   tables and its targets), run from one list ([`PARTS`]);
//! - [`common`]: what the parts share: starting K child processes of this executable and
//!   reaping them, timing rounds and round trips, waiting for doorbell posts, CPU
//!   pinning, signals;
//! - [`leftovers`]: what a run or the bench left on the machine;
//! - [`report`]: the report types ([`report::PartReport`], the figures one part shows
//!   of another) and the writer; it knows no part, and no part imports another's report.

mod common;
mod floor;
mod frames;
mod hosts;
mod inproc;
mod leftovers;
mod memory;
mod payload_floor;
mod payload_port;
mod payload_shard;
mod plan;
mod python;
mod record;
mod report;
mod scale;
mod setup;
mod spawn;
mod spawn_floor;
mod startup;
mod system;
mod trace;

use anyhow::{anyhow, Result};
use plan::Plan;
use report::{PartReport, Report};
use std::time::Instant;

/// Also the entry point of the `bench_smoke` test target (`tests/bench_smoke.rs`).
pub fn main() {
    // The echo's two ends use Zenoh as the link does.
    supervisor::hosts::net::use_one_runtime();
    if let Ok(role) = std::env::var(common::CHILD_ENV) {
        std::process::exit(child_main(&role));
    }
    let args: Vec<String> = std::env::args().skip(1).collect();
    let plan = Plan::from_args(&args, is_smoke());
    let started = Instant::now();
    let mut report = Report::default();
    let code = match run_all(&plan, &mut report) {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("bench: {e:#}");
            report.failures.push(format!("{e:#}"));
            1
        }
    };
    let text = report.render(&plan, started.elapsed());
    println!("\n{text}");
    if let Some(dir) = setup::target_dir() {
        // The smoke run must not overwrite the last real report.
        let p = dir.join(if plan.smoke {
            "swarm-bench-smoke-report.md"
        } else {
            "swarm-bench-report.md"
        });
        if std::fs::write(&p, &text).is_ok() {
            eprintln!("bench: report written to {}", p.display());
        }
    }
    // Something left behind is a bug of the bench or of the product: fail on it too.
    let clean = report.failures.is_empty() && report.leftovers.is_empty();
    std::process::exit(if clean { code } else { 1 });
}

/// The CI smoke run: this folder built as the `bench_smoke` test target. `cargo test`
/// builds it without optimisations; `cargo test --release` still names it
/// `bench_smoke-<hash>`.
fn is_smoke() -> bool {
    cfg!(debug_assertions)
        || std::env::current_exe()
            .ok()
            .and_then(|e| e.file_name().map(|n| n.to_string_lossy().into_owned()))
            .is_some_and(|n| n.starts_with("bench_smoke"))
}

/// A part of the suite.
struct Part {
    /// The `--only` names that select it; the first is its label in the load line.
    selected_by: &'static [&'static str],
    /// Those of them that need the supervisor's binaries.
    needs_bins: &'static [&'static str],
    run: fn(&Plan, &setup::Ctx, &mut Report) -> Box<dyn PartReport>,
    /// Its report when it does not run (its targets still say "not measured").
    not_run: fn() -> Box<dyn PartReport>,
}

fn empty<R: PartReport + Default + 'static>() -> Box<dyn PartReport> {
    Box::new(R::default())
}

/// Every part, in the order they run and print.
const PARTS: &[Part] = &[
    Part {
        selected_by: &["system"],
        needs_bins: &["system"],
        run: |p, c, r| Box::new(system::run(p, c, r)),
        not_run: empty::<system::SystemReport>,
    },
    Part {
        selected_by: &["startup"],
        needs_bins: &["startup"],
        run: |p, c, r| Box::new(spawn::run(p, c, r)),
        not_run: empty::<spawn::SpawnReport>,
    },
    Part {
        selected_by: &["memory"],
        needs_bins: &["memory"],
        run: |p, c, r| Box::new(memory::run(p, c, r)),
        not_run: empty::<memory::MemoryReport>,
    },
    Part {
        selected_by: &["floor"],
        needs_bins: &[],
        run: |p, _, r| Box::new(floor::run(p, r)),
        not_run: empty::<floor::FloorReport>,
    },
    Part {
        selected_by: &["frames"],
        needs_bins: &[],
        run: |p, c, r| Box::new(frames::run(p, &c.scratch, r)),
        not_run: empty::<frames::FramesReport>,
    },
    Part {
        selected_by: &["python"],
        needs_bins: &["python"],
        run: |p, c, r| Box::new(python::run(p, c, r)),
        not_run: empty::<python::PythonReport>,
    },
    Part {
        selected_by: &["scale"],
        needs_bins: &["scale"],
        run: |p, c, r| Box::new(scale::run(p, c, r)),
        not_run: empty::<scale::ScaleReport>,
    },
    Part {
        selected_by: &["hosts"],
        needs_bins: &["hosts"],
        run: |p, c, r| Box::new(hosts::run(p, c, r)),
        not_run: empty::<hosts::HostsReport>,
    },
    Part {
        selected_by: &["record"],
        needs_bins: &["record"],
        run: |p, c, r| Box::new(record::run(p, c, r)),
        not_run: empty::<record::RecordReport>,
    },
    Part {
        selected_by: &["inproc", "inproc-floor", "inproc-ticks"],
        needs_bins: &["inproc", "inproc-ticks"],
        run: |p, c, r| Box::new(inproc::run(p, c, r)),
        not_run: empty::<inproc::InprocReport>,
    },
    Part {
        selected_by: &["trace"],
        needs_bins: &["trace"],
        run: |p, c, r| Box::new(trace::run(p, c, r)),
        not_run: empty::<trace::TraceReport>,
    },
];

/// Every part the plan wants, in order; the leftovers are checked whatever happened.
fn run_all(plan: &Plan, report: &mut Report) -> Result<()> {
    let (soft0, hard0, soft1, hard1) = setup::raise_nofile();
    report.nofile = format!("The bench found RLIMIT_NOFILE soft {soft0} / hard {hard0} and set it to soft {soft1} / hard {hard1} before starting any child (part 1, part 4 and part 5 children inherit it; part 3 starts the supervisor with soft 1024 to exercise its own raise).");
    let scratch = std::env::temp_dir().join(format!("swarm-bench-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&scratch);
    std::fs::create_dir_all(&scratch)?;
    let result = (|| -> Result<()> {
        let needs_bins = PARTS
            .iter()
            .flat_map(|p| p.needs_bins)
            .any(|name| plan.wants(name));
        let ctx = setup::Ctx::new(plan, needs_bins, &scratch)?;
        for part in PARTS {
            let r = if part.selected_by.iter().any(|name| plan.wants(name)) {
                report
                    .load
                    .push((part.selected_by[0].into(), setup::loadavg()));
                (part.run)(plan, &ctx, report)
            } else {
                (part.not_run)()
            };
            report.parts.push(r);
        }
        Ok(())
    })();
    // Parts not reached still say "not measured" in the targets.
    for part in &PARTS[report.parts.len()..] {
        report.parts.push((part.not_run)());
    }
    let _ = std::fs::remove_dir_all(&scratch);
    report.load.push(("end".into(), setup::loadavg()));
    leftovers::check_bench(report);
    result
}

/// A child process of parts 4 and 5: plays `role`, returns its exit code.
fn child_main(role: &str) -> i32 {
    // Die with the bench, even if it is SIGKILLed.
    if let Err(e) = nix::sys::prctl::set_pdeathsig(nix::sys::signal::Signal::SIGKILL) {
        eprintln!("bench child: set_pdeathsig: {e}");
        return 1;
    }
    let r = match role {
        "floor" => floor::child_events(),
        "bell" => floor::child_bell(),
        "payload" => payload_floor::child(),
        "payload-shard" => payload_shard::shard(),
        "frames-iox" => frames::child_iox(false),
        "frames-spin" => frames::child_iox(true),
        "frames-bell" => frames::child_bell(),
        "frames-uds" => frames::child_uds(),
        "hosts-echo" => hosts::child_echo(),
        spawn_floor::ROLE => spawn_floor::child(),
        other => Err(anyhow!("unknown child role {other:?}")),
    };
    match r {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("bench child {role}: {e:#}");
            1
        }
    }
}
