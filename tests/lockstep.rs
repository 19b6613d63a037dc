//! Lockstep runs over both transports.

use crate::common::*;
use radio_medium::cpus;

#[test]
fn an_eight_robot_run_is_eight_robot_processes_and_one_medium_with_one_metrics_row_per_tick() {
    let dir = scratch("eight");
    let out = dir.join("run");
    let mut sup = Running::long_run(8, &["--algorithm", "alpha"], &out);
    sup.wait_for_rows(19);
    let kids = children_of_run(sup.pid());
    assert_eq!(
        kids.iter().filter(|(_, n)| n == "robot-agent").count(),
        8,
        "{kids:?}"
    );
    assert_eq!(
        kids.iter().filter(|(_, n)| n == "radio-medium").count(),
        1,
        "{kids:?}"
    );
    let status = sup.stop(nix::sys::signal::Signal::SIGTERM);
    assert!(!status.success(), "an interrupted run exits non-zero");
    let s = summary(&out);
    assert_eq!(s["reason"], "interrupted");
    let n = s["ticks_recorded"].as_u64().unwrap() as usize;
    assert!(n > 20);
    assert_one_row_per_tick(&out, n);

    // And a run that ends by itself records ticks 0..=steps.
    let out2 = dir.join("short");
    assert!(run(&[
        "run",
        "--robots",
        "8",
        "--steps",
        "50",
        "--algorithm",
        "alpha",
        "--out",
        out2.to_str().unwrap()
    ])
    .status
    .success());
    assert_one_row_per_tick(&out2, 51);
    let s2 = summary(&out2);
    for key in [
        "robots",
        "steps",
        "seed",
        "algorithm",
        "transport",
        "final",
        "wall_seconds",
    ] {
        assert!(!s2[key].is_null(), "summary.json lacks {key}");
    }
    assert_eq!(s2["final"]["tick"], 50);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn both_transports_give_identical_poses_for_alpha_with_twenty_robots() {
    let dir = scratch("twins");
    let (a, b) = (dir.join("ipc"), dir.join("inproc"));
    let args = [
        "--robots",
        "20",
        "--steps",
        "300",
        "--algorithm",
        "alpha",
        "--seed",
        "7",
    ];
    let pa = poses_of_run(&args, "iceoryx2", &a);
    let pb = poses_of_run(&args, "inproc", &b);
    assert_eq!(
        pa.iter().filter(|&&c| c == b'\n').count(),
        1 + 301 * 20,
        "one row per robot per tick"
    );
    assert!(pa == pb, "poses.csv differ between iceoryx2 and inproc");
    // The robots really moved and did not all stay together, so the comparison means something.
    let rows = csv_rows(&a.join("metrics.csv"));
    assert!(rows.last().unwrap()[4].parse::<f64>().unwrap() > 0.0);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn port_workers_give_the_same_run_and_hold_the_medium_s_descriptors() {
    let dir = scratch("ports");
    // 130 robots in workers of 64: three workers, the last with two robots.
    let args = [
        "--robots",
        "130",
        "--robots-per-port-worker",
        "64",
        "--steps",
        "60",
        "--seed",
        "5",
    ];
    let pa = poses_of_run(&args, "iceoryx2", &dir.join("ipc"));
    let pb = poses_of_run(&args, "inproc", &dir.join("inproc"));
    assert!(pa == pb, "poses.csv differ between port workers and inproc");
    // The workers sense the frames: what they left out for lack of capacity is what the
    // in-process medium left out, tick by tick, and the start is crowded enough for some.
    let truncated = |run: &str| metric_column(&dir.join(run), "truncated");
    let (ta, tb) = (truncated("ipc"), truncated("inproc"));
    assert_eq!(ta, tb, "truncated neighbours per tick");
    assert!(ta.iter().any(|&t| t > 0), "nothing was truncated: {ta:?}");

    let out = dir.join("long");
    let mut sup = Running::long_run(130, &["--robots-per-port-worker", "64"], &out);
    sup.wait_for_rows(5);
    let medium = medium_pid(sup.pid()).expect("the medium");
    let workers = children_of_run(medium);
    assert_eq!(workers.len(), 3, "{workers:?}");
    // `auto` splits a lockstep run of 130: each worker and its 64 robots on one CPU, the
    // blocks dealt round the CPUs, the medium left to the scheduler.
    let allowed = cpus::allowed();
    let of_block = |b: u32| vec![allowed[b as usize % allowed.len()]];
    assert_eq!(
        cpus::of_process(medium),
        allowed,
        "the medium is not pinned"
    );
    let mut worker_cpus: Vec<Vec<usize>> =
        workers.iter().map(|(w, _)| cpus::of_process(*w)).collect();
    worker_cpus.sort();
    let mut wanted: Vec<Vec<usize>> = (0..3).map(of_block).collect();
    wanted.sort();
    assert_eq!(worker_cpus, wanted);
    let robots: Vec<(u32, u32)> = children_of_run(sup.pid())
        .into_iter()
        .filter(|(_, name)| name == "robot-agent")
        .map(|(pid, _)| (pid, robot_id_of(pid).expect("a robot's id")))
        .collect();
    assert_eq!(robots.len(), 130);
    for (pid, id) in robots {
        assert_eq!(cpus::of_process(pid), of_block(id / 64), "robot {id}");
    }
    // The medium holds ten descriptors per robot without workers (1,300+ here).
    let fds = std::fs::read_dir(format!("/proc/{medium}/fd"))
        .unwrap()
        .count();
    assert!(fds < 200, "the medium holds {fds} descriptors");
    let status = sup.stop(nix::sys::signal::Signal::SIGTERM);
    assert!(!status.success(), "an interrupted run exits non-zero");
    assert_nothing_left(sup.pid());
    assert!(children_of_run(medium).is_empty(), "a port worker is left");
    // summary.json names the CPUs a split run dealt its blocks round (`cpu` is null).
    let s = summary(&out);
    assert!(s["cpu"].is_null(), "{}", s["cpu"]);
    assert_eq!(s["cpus"], serde_json::json!(allowed), "summary.json's cpus");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn forked_and_execd_robots_give_identical_poses() {
    let dir = scratch("spawn");
    let (a, b) = (dir.join("fork"), dir.join("exec"));
    let args = |spawn: &'static str| {
        [
            "--robots", "12", "--steps", "200", "--seed", "11", "--spawn", spawn,
        ]
    };
    let pa = poses_of_run(&args("fork"), "iceoryx2", &a);
    let pb = poses_of_run(&args("exec"), "iceoryx2", &b);
    assert_eq!(pa.iter().filter(|&&c| c == b'\n').count(), 1 + 201 * 12);
    assert!(
        pa == pb,
        "poses.csv differ between forked and exec'd robots"
    );
    // Only the forked fleet had a fork server (its log is made when it starts).
    assert!(a.join("logs/fork-server.log").exists());
    assert!(!b.join("logs/fork-server.log").exists());
    let _ = std::fs::remove_dir_all(&dir);
}
