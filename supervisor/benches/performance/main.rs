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
//! - [`system`] (part 1), [`startup`] (part 2), [`memory`] (part 3), [`floor`] (part 4;
//!   its payload floor in [`payload_floor`], sharded in [`payload_shard`]),
//!   [`frames`] (part 5), [`python`] (part 6), [`scale`] (part 7), [`hosts`] (part 8): each measures its
//!   part, and prints its table and its targets;
//! - [`common`]: what the parts share: starting K child processes of this executable and
//!   reaping them, timing rounds and round trips, CPU pinning, signals;
//! - [`leftovers`]: what a run or the bench left on the machine;
//! - [`report`]: the rows of every part and the report they make.

mod common;
mod floor;
mod frames;
mod hosts;
mod inproc;
mod leftovers;
mod memory;
mod payload_floor;
mod payload_shard;
mod plan;
mod python;
mod record;
mod report;
mod scale;
mod setup;
mod startup;
mod system;
mod trace;

use anyhow::{anyhow, Result};
use plan::Plan;
use report::Report;
use std::time::Instant;

/// Also the entry point of the `bench_smoke` test target (`tests/bench_smoke.rs`).
pub fn main() {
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

/// Every part the plan wants, in order; the leftovers are checked whatever happened.
fn run_all(plan: &Plan, report: &mut Report) -> Result<()> {
    let (soft0, hard0, soft1, hard1) = setup::raise_nofile();
    report.nofile = format!("The bench found RLIMIT_NOFILE soft {soft0} / hard {hard0} and set it to soft {soft1} / hard {hard1} before starting any child (part 1, part 4 and part 5 children inherit it; part 3 starts the supervisor with soft 1024 to exercise its own raise).");
    let scratch = std::env::temp_dir().join(format!("swarm-bench-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&scratch);
    std::fs::create_dir_all(&scratch)?;
    let result = (|| -> Result<()> {
        let needs_bins = plan.wants("system")
            || plan.wants("memory")
            || plan.wants("python")
            || plan.wants("scale")
            || plan.wants("hosts")
            || plan.wants("record")
            || plan.wants("inproc")
            || plan.wants("inproc-ticks")
            || plan.wants("trace");
        let ctx = setup::Ctx::new(plan, needs_bins, &scratch)?;
        if plan.wants("system") {
            report.load.push(("system".into(), setup::loadavg()));
            system::run(plan, &ctx, report);
        }
        if plan.wants("memory") {
            report.load.push(("memory".into(), setup::loadavg()));
            memory::run(plan, &ctx, report);
        }
        if plan.wants("floor") {
            report.load.push(("floor".into(), setup::loadavg()));
            floor::run(plan, report);
        }
        if plan.wants("frames") {
            report.load.push(("frames".into(), setup::loadavg()));
            frames::run(plan, &scratch, report);
        }
        if plan.wants("python") {
            report.load.push(("python".into(), setup::loadavg()));
            python::run(plan, &ctx, report);
        }
        if plan.wants("scale") {
            report.load.push(("scale".into(), setup::loadavg()));
            scale::run(plan, &ctx, report);
        }
        if plan.wants("hosts") {
            report.load.push(("hosts".into(), setup::loadavg()));
            hosts::run(plan, &ctx, report);
        }
        if plan.wants("record") {
            report.load.push(("record".into(), setup::loadavg()));
            record::run(plan, &ctx, report);
        }
        if ["inproc", "inproc-floor", "inproc-ticks"]
            .iter()
            .any(|p| plan.wants(p))
        {
            report.load.push(("inproc".into(), setup::loadavg()));
            inproc::run(plan, &ctx, report);
        }
        if plan.wants("trace") {
            report.load.push(("trace".into(), setup::loadavg()));
            trace::run(plan, &ctx, report);
        }
        Ok(())
    })();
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
