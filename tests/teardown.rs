//! Nothing left behind: no process and no iceoryx2 file of a run, however it ends.

use crate::common::*;
use nix::sys::signal::Signal;
use std::time::Duration;

#[test]
fn a_run_that_ends_normally_leaves_nothing_behind() {
    let dir = scratch("normal");
    let mut sup = Running::start(&[
        "run",
        "--robots",
        "6",
        "--steps",
        "30",
        "--out",
        dir.join("r").to_str().unwrap(),
    ]);
    assert!(sup.wait().success());
    assert!(
        children_of_run(sup.pid()).is_empty(),
        "children left right after a normal end"
    );
    assert!(
        run_files(sup.pid()).is_empty(),
        "files left right after a normal end: {:?}",
        run_files(sup.pid())
    );
    let _ = std::fs::remove_dir_all(&dir);
}

fn interrupt_mid_run(sig: Signal, name: &str) {
    let dir = scratch(name);
    let out = dir.join("r");
    let mut sup = Running::long_run(6, &[], &out);
    sup.wait_for_rows(9);
    assert!(
        !run_files(sup.pid()).is_empty(),
        "the run should have iceoryx2 files while it runs"
    );
    // The medium, the supervisor's snapshot relay, the fork server and 6 robots.
    assert_eq!(children_of_run(sup.pid()).len(), 9);
    sup.stop(sig);
    // Processes and files go away right after the supervisor; the medium's cleanup after
    // a SIGKILLed supervisor has a bounded time.
    assert_nothing_left(sup.pid());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn sigterm_to_the_supervisor_leaves_nothing_behind() {
    interrupt_mid_run(Signal::SIGTERM, "sigterm");
}

#[test]
fn sigint_to_the_supervisor_leaves_nothing_behind() {
    interrupt_mid_run(Signal::SIGINT, "sigint");
}

#[test]
fn sigkill_to_the_supervisor_leaves_nothing_behind() {
    interrupt_mid_run(Signal::SIGKILL, "sigkill");
}

/// Every process of a run stopped (`kill -STOP`, as a debugger or a user may), then its
/// supervisor SIGKILLed: the medium, in a process group of its own, is orphaned with a
/// stopped member, so the kernel sends it SIGHUP and SIGCONT. It must take the hangup as
/// the end of the run and clean up, not die of it and leave the run's files.
#[test]
fn a_stopped_run_whose_supervisor_is_killed_leaves_nothing_behind() {
    let dir = scratch("stopped-run");
    let mut sup = Running::long_run(6, &[], &dir.join("r"));
    sup.wait_for_rows(9);
    let mut stopped = children_of_run(sup.pid());
    assert!(
        stopped.iter().any(|(_, n)| n == "radio-medium"),
        "{stopped:?}"
    );
    stopped.push((sup.pid(), "supervisor".into()));
    for (p, _) in &stopped {
        signal_pid(*p, Signal::SIGSTOP);
    }
    // Stopped indeed: the kernel looks for stopped members when the group is orphaned.
    let state = |p: u32| {
        std::fs::read_to_string(format!("/proc/{p}/stat"))
            .ok()
            .and_then(|s| s.rsplit_once(") ")?.1.chars().next())
    };
    eventually(
        "every process of the run is stopped",
        Duration::from_secs(20),
        || stopped.iter().all(|(p, _)| state(*p) == Some('T')),
    );
    sup.stop(Signal::SIGKILL);
    assert_nothing_left(sup.pid());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn sighup_ends_a_run_like_sigterm_with_its_summary_and_exit_130() {
    let dir = scratch("sighup");
    let out = dir.join("r");
    let mut sup = Running::long_run(6, &[], &out);
    sup.wait_for_rows(9);
    let status = sup.stop(Signal::SIGHUP);
    assert_eq!(status.code(), Some(130), "a hangup is an interruption");
    assert_eq!(summary(&out)["reason"], "interrupted");
    assert_nothing_left(sup.pid());
    let _ = std::fs::remove_dir_all(&dir);
}
