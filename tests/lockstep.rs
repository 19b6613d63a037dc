//! Lockstep runs over both transports.

use crate::common::*;
use std::time::Duration;

#[test]
fn an_eight_robot_run_is_eight_robot_processes_and_one_medium_with_one_metrics_row_per_tick() {
    let dir = scratch("eight");
    let out = dir.join("run");
    let mut sup = Running::start(&[
        "run",
        "--robots",
        "8",
        "--steps",
        "1000000",
        "--algorithm",
        "alpha",
        "--out",
        out.to_str().unwrap(),
    ]);
    let metrics = out.join("metrics.csv");
    eventually(
        "the run has recorded 20 ticks",
        Duration::from_secs(60),
        || std::fs::read_to_string(&metrics).is_ok_and(|t| t.lines().count() > 20),
    );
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
    sup.signal(nix::sys::signal::Signal::SIGTERM);
    assert!(!sup.wait().success(), "an interrupted run exits non-zero");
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
    for (out, t) in [(&a, "iceoryx2"), (&b, "inproc")] {
        let o = run(&[
            "run",
            "--robots",
            "20",
            "--steps",
            "300",
            "--algorithm",
            "alpha",
            "--seed",
            "7",
            "--transport",
            t,
            "--poses",
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(o.status.success());
        assert_eq!(
            summary(out)["deadline_misses"],
            0,
            "a deadline miss would break determinism"
        );
    }
    let pa = std::fs::read(a.join("poses.csv")).unwrap();
    let pb = std::fs::read(b.join("poses.csv")).unwrap();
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
