//! The robust variant holds where the thesis's reading breaks (issue 27): one process per
//! robot over iceoryx2, 20 robots, 1,000 ticks, a Gaussian range error and asynchrony
//! with jitter and lost broadcasts. Seeds 1-3 and 1-6, the first ones, not picked.

use crate::common::*;

/// Runs 20 robots for 1,000 ticks with `seed`, `variant` and `extra` into `out`; the
/// sub-swarms column of every `metrics.csv` row, and the last row's distance.
fn run_20(out: &std::path::Path, seed: &str, variant: &str, extra: &[&str]) -> (Vec<u32>, f64) {
    let mut args = vec![
        "run",
        "--robots",
        "20",
        "--steps",
        "1000",
        "--seed",
        seed,
        "--variant",
        variant,
    ];
    args.extend_from_slice(extra);
    args.extend_from_slice(&["--out", out.to_str().unwrap()]);
    let status = run(&args).status;
    assert!(status.success(), "{args:?}: {status}");
    let rows = csv_rows(&out.join("metrics.csv"));
    let subs = rows.iter().map(|r| r[3].parse().unwrap()).collect();
    let distance = rows.last().expect("a metrics row")[4].parse().unwrap();
    (subs, distance)
}

const GAUSSIAN: &[&str] = &["--noise", "gaussian:0.1"];

#[test]
fn under_a_gaussian_range_error_the_robust_swarm_stays_whole_and_travels_where_the_thesis_s_splits()
{
    let dir = scratch("robust-gaussian");
    for seed in ["1", "2", "3"] {
        let (subs, distance) = run_20(
            &dir.join(format!("robust-{seed}")),
            seed,
            "robust",
            GAUSSIAN,
        );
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
    let (subs, _) = run_20(&dir.join("thesis-1"), "1", "thesis", GAUSSIAN);
    assert!(
        *subs.last().unwrap() > 1,
        "the thesis variant held: the test proves little"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Async runs are not reproducible (the OS schedules the robots), so one seed's outcome is
/// chance: measured on seeds 9801-9810 the robust swarm ended whole in 9 of 10, and here
/// seed 4 split in 3 of 3 tries while seed 1 split once in four. What must hold is the
/// rate: at least half of six seeds whole (failing by chance about 2 % of the time at a
/// true rate of 0.8), and every whole one still travelling. A split run's centroid may
/// travel less (its parts part ways: seed 9810 at 50 robots ended in 2 at 81.9, REPRODUCTION),
/// and a stopped swarm could only fool the count of whole ones.
#[test]
fn with_jitter_and_lost_broadcasts_the_robust_swarm_mostly_ends_whole_in_async_time() {
    let dir = scratch("robust-async");
    let lossy = [
        "--timing",
        "async",
        "--jitter",
        "0.2",
        "--radio-loss",
        "0.1",
    ];
    let mut ends = Vec::new();
    for seed in ["1", "2", "3", "4", "5", "6"] {
        let (subs, distance) = run_20(&dir.join(format!("async-{seed}")), seed, "robust", &lossy);
        let end = *subs.last().unwrap();
        assert!(
            end != 1 || distance > 80.0,
            "seed {seed}: whole, but travelled only {distance}; {}",
            how_it_ran(&dir.join(format!("async-{seed}")))
        );
        ends.push(end);
    }
    let whole = ends.iter().filter(|&&s| s == 1).count();
    assert!(whole >= 3, "sub-swarms at the end, seeds 1-6: {ends:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// What a failure should say of an async run besides its end: the robots alive at the
/// end, the ticks it was split, and its events (deaths say the machine starved robots
/// past their liveness limit).
fn how_it_ran(out: &std::path::Path) -> String {
    let rows = csv_rows(&out.join("metrics.csv"));
    let split = rows.iter().filter(|r| &r[3] != "1").count();
    let alive = rows.last().map_or(String::new(), |r| r[1].to_string());
    let events = std::fs::read_to_string(out.join("events.csv")).unwrap_or_default();
    format!(
        "{alive} alive at the end, split in {split} of {} ticks, events:\n{events}",
        rows.len()
    )
}

/// `start = settle` (robust): over iceoryx2, every robot of 8 stays where it was placed
/// for its first 8 ticks, turning as Follow chains settle, and steps from tick 8 on; the
/// thesis's robots step at once.
#[test]
fn robust_robots_stand_for_as_many_ticks_as_the_fleet_has_robots_then_step() {
    let dir = scratch("robust-settle");
    for (variant, still) in [("robust", 8usize), ("thesis", 0)] {
        let out = dir.join(variant);
        poses_of_run(
            &[
                "--robots",
                "8",
                "--steps",
                "12",
                "--seed",
                "5",
                "--variant",
                variant,
            ],
            "iceoryx2",
            &out,
        );
        let rows = csv_rows(&out.join("poses.csv"));
        for id in 0..8 {
            let at = |t: usize| {
                rows.iter()
                    .find(|r| r[0] == *t.to_string() && r[1] == *id.to_string())
                    .map(|r| (r[2].to_string(), r[3].to_string()))
                    .unwrap_or_else(|| panic!("{variant}: no pose of robot {id} at tick {t}"))
            };
            for t in 1..=still {
                assert_eq!(at(t), at(0), "{variant}: robot {id} moved at tick {t}");
            }
            assert_ne!(
                at(still + 1),
                at(still),
                "{variant}: robot {id} never stepped"
            );
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
