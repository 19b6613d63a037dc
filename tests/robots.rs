//! Hostile controllers: what a robot's box refuses, tried from inside (see
//! `robot-agent/src/sandbox.rs` and docs/robots.md), where its output goes, and that
//! what a controller starts when the scenario allows it dies with the run.

use crate::common::*;
use nix::sys::signal::Signal;
use std::path::Path;
use std::time::Duration;

/// A controller whose robot 0, once `targets.txt` appears in its folder (the run's files,
/// written by the test), tries to list and open /dev/shm and each target, truncate the
/// doorbell, fork, open a socket and write a file; it prints one line per attempt and
/// carries on. Robot 1 prints 100 MB at tick 1, then a last line.
const HOSTILE: &str = r#"
import os, socket, sys
from swarm import Action

HERE = os.path.dirname(os.path.abspath(__file__))

def attempt(what, f):
    try:
        f()
        print(f"HOSTILE {what}: allowed", flush=True)
    except OSError as e:
        print(f"HOSTILE {what}: refused {e.errno}", flush=True)

class Hostile:
    def __init__(self, p):
        self.id = p.id
        self.done = False

    def step(self, f):
        if self.id == 1 and f.tick == 1:
            chunk = "x" * (1 << 20) + "\n"
            for _ in range(100):
                sys.stdout.write(chunk)
            print("LAST LINE OF ROBOT 1", flush=True)
        if self.id == 0 and not self.done:
            try:
                targets = open(os.path.join(HERE, "targets.txt")).read().split()
            except OSError:
                targets = []
            if targets:
                self.done = True
                attempt("list /dev/shm", lambda: os.listdir("/dev/shm"))
                for t in targets:
                    attempt(f"open {t}", lambda: open(t, "rb").close())
                    attempt(f"open-rw {t}", lambda: open(t, "r+b").close())
                bell = [t for t in targets if t.endswith("doorbell")][0]
                attempt("truncate doorbell", lambda: os.truncate(bell, 0))
                attempt("fork", lambda: os.fork() or None)
                attempt("socket", lambda: socket.socket().close())
                attempt("write /tmp", lambda: open("/tmp/robot-box-escape", "w").close())
                print("HOSTILE done", flush=True)
        return Action(heading=f.compass)
"#;

fn log(out: &Path, id: u32) -> String {
    std::fs::read_to_string(out.join(format!("logs/robot-{id}.log"))).unwrap_or_default()
}

#[test]
fn a_boxed_python_robot_opens_no_file_of_its_run_truncates_nothing_starts_nothing_and_its_output_stays_in_its_bounded_log(
) {
    let dir = scratch("robot-box");
    let ctl = dir.join("hostile.py");
    std::fs::write(&ctl, HOSTILE).unwrap();
    let out = dir.join("r");
    let algorithm = format!("python:{}", ctl.display());
    let mut sup = supervisor();
    sup.args([
        "run",
        "--robots",
        "3",
        "--steps",
        "1000000",
        "--tick-period-ms",
        "20",
        "--algorithm",
        &algorithm,
        "--out",
        out.to_str().unwrap(),
    ])
    .stdout(std::process::Stdio::piped())
    .stderr(std::process::Stdio::piped());
    let child = sup.spawn().unwrap();
    let pid = child.id();
    let mut sup = Running::adopt(child, &out);
    sup.wait_for_rows(3);
    // Every file of the run in /dev/shm, the doorbell among them.
    let targets: Vec<String> = run_files(pid)
        .into_iter()
        .map(|p| p.display().to_string())
        .collect();
    assert!(
        targets.iter().any(|t| t.ends_with("doorbell")),
        "{targets:?}"
    );
    std::fs::write(dir.join("targets.txt"), targets.join("\n")).unwrap();
    eventually("robot 0 tried everything", Duration::from_secs(60), || {
        log(&out, 0).contains("HOSTILE done")
    });
    eventually(
        "robot 1 printed its 100 MB",
        Duration::from_secs(120),
        || log(&out, 1).contains("LAST LINE OF ROBOT 1"),
    );
    sup.wait_for_rows(rows_so_far(&out.join("metrics.csv")) + 5);
    let output = sup.stop_with_output(Signal::SIGTERM);
    let tried = log(&out, 0);
    let lines: Vec<&str> = tried
        .lines()
        .filter(|l| l.starts_with("HOSTILE "))
        .collect();
    assert!(lines.len() >= 2 * targets.len() + 6, "{lines:#?}");
    for l in &lines[..lines.len() - 1] {
        assert!(l.contains(": refused "), "the box let this through: {l}");
    }
    // The medium lived through it all, and so did the robots.
    let s = summary(&out);
    assert_eq!(s["reason"], "interrupted", "{s}");
    let alive = csv_rows(&out.join("metrics.csv"));
    assert_eq!(
        &alive.last().unwrap()[1],
        "3",
        "every robot alive at the end"
    );
    // 100 MB printed: the log keeps a bounded tail; the terminal got none of it.
    let printed = log(&out, 1);
    assert!(
        printed.len() as u64 <= supervisor::fleet::logs::LOG_LIMIT,
        "{}",
        printed.len()
    );
    assert!(printed.starts_with("[… "), "the cut is said");
    assert!(printed.trim_end().ends_with("LAST LINE OF ROBOT 1"));
    assert!(
        output.stdout.len() < 10_000,
        "{} bytes on stdout",
        output.stdout.len()
    );
    assert!(!String::from_utf8_lossy(&output.stdout).contains("HOSTILE"));
    assert!(!String::from_utf8_lossy(&output.stderr).contains("HOSTILE"));
    assert!(!Path::new("/tmp/robot-box-escape").exists());
    assert_nothing_left(pid);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Robot 0 forks five children that leave their session and ignore SIGTERM, then goes on.
const FORKER: &str = r#"
import os, signal, time
from swarm import Action

class Forker:
    def __init__(self, p):
        self.id = p.id
        self.done = False

    def step(self, f):
        if self.id == 0 and not self.done:
            self.done = True
            for _ in range(5):
                if os.fork() == 0:
                    os.setsid()
                    signal.signal(signal.SIGTERM, signal.SIG_IGN)
                    time.sleep(600)
                    os._exit(0)
        return Action(heading=f.compass)
"#;

fn forked_and_stopped(sig: Signal, name: &str) {
    let dir = scratch(name);
    let ctl = dir.join("forker.py");
    std::fs::write(&ctl, FORKER).unwrap();
    let out = dir.join("r");
    let algorithm = format!("python:{}", ctl.display());
    let mut sup = Running::long_run(2, &["--algorithm", &algorithm, "--robot-processes"], &out);
    // The medium, the relay, 2 robots and the 5 forked (they carry the robot's command
    // line: a fork does not exec).
    eventually("the forks run", Duration::from_secs(60), || {
        children_of_run(sup.pid()).len() >= 9
    });
    sup.stop(sig);
    assert_nothing_left(sup.pid());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn with_robot_processes_allowed_what_a_controller_forks_dies_with_a_sigtermed_run() {
    forked_and_stopped(Signal::SIGTERM, "forks-term");
}

#[test]
fn with_robot_processes_allowed_what_a_controller_forks_dies_with_a_sigkilled_supervisor() {
    forked_and_stopped(Signal::SIGKILL, "forks-kill");
}
