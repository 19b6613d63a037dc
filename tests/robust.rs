//! The robust variant holds where the thesis's reading breaks (issue 27): one process per
//! robot over iceoryx2, 20 robots, 1,000 ticks, a Gaussian range error and asynchrony
//! with jitter and lost broadcasts. Seeds 1-3 and 1-2, the first ones, not picked.

use crate::common::*;

/// The sub-swarms column of every `metrics.csv` row, and the last row's distance.
fn subswarms_and_distance(out: &std::path::Path) -> (Vec<u32>, f64) {
    let rows = csv_rows(&out.join("metrics.csv"));
    let subs = rows.iter().map(|r| r[3].parse().unwrap()).collect();
    let distance = rows.last().expect("a metrics row")[4].parse().unwrap();
    (subs, distance)
}

fn run_ok(args: &[&str]) {
    let out = run(args);
    assert!(out.status.success(), "{args:?}: {}", out.status);
}

#[test]
fn under_a_gaussian_range_error_the_robust_swarm_stays_whole_and_travels_where_the_thesis_s_splits()
{
    let dir = scratch("robust-gaussian");
    for seed in ["1", "2", "3"] {
        let out = dir.join(format!("robust-{seed}"));
        run_ok(&[
            "run",
            "--robots",
            "20",
            "--steps",
            "1000",
            "--seed",
            seed,
            "--variant",
            "robust",
            "--noise",
            "gaussian:0.1",
            "--out",
            out.to_str().unwrap(),
        ]);
        let (subs, distance) = subswarms_and_distance(&out);
        assert_eq!(subs.len(), 1001);
        assert!(
            subs.iter().all(|&s| s == 1),
            "seed {seed}: split at tick {:?}",
            subs.iter().position(|&s| s != 1)
        );
        // A swarm that stops is trivially whole: it must travel (d = 0.1 a tick).
        assert!(distance > 80.0, "seed {seed}: travelled {distance}");
    }
    // The same world with the thesis's reading of every rule breaks apart.
    let out = dir.join("thesis-1");
    run_ok(&[
        "run",
        "--robots",
        "20",
        "--steps",
        "1000",
        "--seed",
        "1",
        "--variant",
        "thesis",
        "--noise",
        "gaussian:0.1",
        "--out",
        out.to_str().unwrap(),
    ]);
    let (subs, _) = subswarms_and_distance(&out);
    assert!(
        *subs.last().unwrap() > 1,
        "the thesis variant held: the test proves little"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn with_jitter_and_lost_broadcasts_the_robust_swarm_ends_whole_in_async_time() {
    let dir = scratch("robust-async");
    for seed in ["1", "2"] {
        let out = dir.join(format!("async-{seed}"));
        run_ok(&[
            "run",
            "--robots",
            "20",
            "--steps",
            "1000",
            "--seed",
            seed,
            "--variant",
            "robust",
            "--timing",
            "async",
            "--jitter",
            "0.2",
            "--radio-loss",
            "0.1",
            "--out",
            out.to_str().unwrap(),
        ]);
        let (subs, distance) = subswarms_and_distance(&out);
        assert_eq!(*subs.last().unwrap(), 1, "seed {seed}: {subs:?}");
        assert!(distance > 80.0, "seed {seed}: travelled {distance}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
