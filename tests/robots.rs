//! Hostile controllers: what a robot's box refuses, tried from inside (see
//! `robot-agent/src/sandbox.rs` and docs/robots.md), where its output goes, and that
//! what a controller starts when the scenario allows it dies with the run; and that a
//! process outside the run cannot take a dead robot's place.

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
        printed.len() as u64 <= supervisor::children::logs::LOG_LIMIT,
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

/// A rogue outside the run on the official iceoryx2 Python binding: every 5 ms a fresh
/// node (its creation removes dead nodes' resources), then robot ID's frame subscriber
/// and action publisher of every life it finds; it logs what it reads and sends an
/// action of its own on every publisher it holds, until STOP exists.
const ROGUE: &str = include_str!("rogue_lives.py");

#[test]
fn a_rogue_chasing_a_dead_robots_ports_reads_nothing_moves_nothing_is_counted_and_the_respawn_gets_in(
) {
    let dir = scratch("port-takeover");
    let rogue_py = dir.join("rogue.py");
    std::fs::write(&rogue_py, ROGUE).unwrap();
    let (rogue_log, stop) = (dir.join("rogue.log"), dir.join("stop"));
    let out = dir.join("r");
    let (kill_at, respawn_after, steps) = (30u64, 40u64, 150u64);
    let mut sup = supervisor();
    sup.args([
        "run",
        "--robots",
        "4",
        "--steps",
        &steps.to_string(),
        "--tick-period-ms",
        "20",
        "--poses",
        "--kill",
        &format!("3@{kill_at}"),
        "--respawn-after",
        &respawn_after.to_string(),
        "--out",
        out.to_str().unwrap(),
    ])
    .stdout(std::process::Stdio::null());
    let child = sup.spawn().unwrap();
    let pid = child.id();
    let mut sup = Running::adopt(child, &out);
    sup.wait_for_rows(2);
    let prefix = run_files(pid)
        .iter()
        .find_map(|p| {
            let name = p.file_name()?.to_str()?;
            let rest = name.strip_prefix(&format!("swarm_{pid}_"))?;
            Some(format!("swarm_{pid}_{}_", rest.split('_').next()?))
        })
        .expect("the run's prefix");
    let mut rogue = client_python("iceoryx2")
        .arg(&rogue_py)
        .args([&prefix, "3"])
        .arg(&rogue_log)
        .arg(&stop)
        .spawn()
        .expect("the rogue's Python");
    // Past the respawn, with time for the rogue to chase the respawned robot's lives.
    sup.wait_for_rows((kill_at + respawn_after + 30) as usize);
    std::fs::write(&stop, "").unwrap();
    eventually("the rogue ends", Duration::from_secs(30), || {
        rogue.try_wait().unwrap().is_some()
    });
    let status = sup.wait();
    assert!(status.success(), "{status}");
    let said = std::fs::read_to_string(&rogue_log).unwrap_or_default();
    assert!(
        said.contains("rogue done"),
        "the rogue ran to its end: {said}"
    );

    // It got ports (the lives made while robot 3 was dead), and they were counted...
    assert!(said.contains(" got "), "the rogue never got a port: {said}");
    let s = summary(&out);
    let counted = &s["invalid_samples"];
    assert!(counted["foreign_ports"].as_u64().unwrap() >= 1, "{s}");
    // (What it sent is dropped, counted when the medium reads it: a life it holds is
    // given up first, so most of it is never read at all.)
    // ...but it read no frame and moved nothing.
    assert!(!said.contains("read frame"), "{said}");
    let events = csv_rows(&out.join("events.csv"));
    let at = |kind: &str| -> Vec<u64> {
        events
            .iter()
            .filter(|e| &e[2] == "3" && &e[3] == kind)
            .map(|e| e[0].parse().unwrap())
            .collect()
    };
    let (deaths, respawns) = (at("death"), at("respawn"));
    assert_eq!(at("kill"), vec![kill_at], "{events:?}");
    assert!(
        deaths.len() == 1 && deaths[0] <= kill_at + 2,
        "the death seen within two ticks, once: {events:?}"
    );
    assert_eq!(respawns.len(), 1, "{events:?}");
    let poses = csv_rows(&out.join("poses.csv"));
    let dead: Vec<(&str, &str)> = poses
        .iter()
        .filter(|p| &p[1] == "3")
        .filter(|p| {
            let t: u64 = p[0].parse().unwrap();
            t >= deaths[0] && t < respawns[0]
        })
        .map(|p| (&p[2], &p[3]))
        .collect();
    assert!(
        dead.len() as u64 >= respawns[0] - deaths[0] - 1,
        "{}",
        dead.len()
    );
    assert!(
        dead.windows(2).all(|w| w[0] == w[1]),
        "the dead robot moved: {dead:?}"
    );
    // The respawned robot got in and is alive at the end.
    let last = poses.iter().rev().find(|p| &p[1] == "3").unwrap();
    assert_eq!((&last[0], &last[6]), (steps.to_string().as_str(), "1"));
    assert_nothing_left(pid);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A user's own robot binary (`robot-agent/examples/hostile_robot.rs`, on
/// `robot_agent::cli::main`) in a `--bin-dir` of its own, beside the real medium.
fn hostile_bin_dir(dir: &Path) -> std::path::PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    let mut c = std::process::Command::new(env!("CARGO"));
    c.current_dir(root)
        .args(["build", "--example", "hostile_robot", "-p", "robot-agent"]);
    if !cfg!(debug_assertions) {
        c.arg("--release");
    }
    assert!(c.status().unwrap().success(), "building the hostile robot");
    let bins = dir.join("bin");
    std::fs::create_dir_all(&bins).unwrap();
    let link = |from: &Path, name: &str| std::os::unix::fs::symlink(from, bins.join(name)).unwrap();
    link(&bin_dir().join("examples/hostile_robot"), "robot-agent");
    link(&bin_dir().join("radio-medium"), "radio-medium");
    bins
}

#[test]
fn a_hostile_rust_robot_binary_is_boxed_too_and_the_run_lives_on() {
    let dir = scratch("rust-box");
    let bins = hostile_bin_dir(&dir);
    let out = dir.join("r");
    let _ = std::fs::remove_file("/tmp/robot-box-escape-rust");
    let o = run(&[
        "run",
        "--robots",
        "2",
        "--steps",
        "40",
        "--tick-period-ms",
        "20",
        "--bin-dir",
        bins.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success());
    let tried = log(&out, 0);
    let lines: Vec<&str> = tried
        .lines()
        .filter(|l| l.starts_with("HOSTILE "))
        .collect();
    assert_eq!(lines.last(), Some(&"HOSTILE done"), "{tried}");
    // The doorbell and the lives at least, each opened two ways, and the five others.
    assert!(lines.len() >= 2 * 2 + 6, "{lines:#?}");
    assert!(tried.contains("HOSTILE truncate doorbell"), "{tried}");
    for l in &lines[..lines.len() - 1] {
        assert!(l.contains(": refused "), "the box let this through: {l}");
    }
    let s = summary(&out);
    assert_eq!(s["reason"], "completed", "{s}");
    assert_eq!(s["final"]["alive"], 2, "{s}");
    assert!(!Path::new("/tmp/robot-box-escape-rust").exists());
    assert!(!String::from_utf8_lossy(&o.stdout).contains("HOSTILE"));
    let _ = std::fs::remove_dir_all(&dir);
}
