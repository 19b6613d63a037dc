//! Radio delays in lockstep: whole ticks drawn per link from the run's seed, the same over
//! both transports, with the model's statistics in `--radio-log`.

use crate::common::*;

/// The extra ticks each delivered broadcast of a log was held (`tick_delivered −
/// tick_sent − 1`; an undelayed one is heard the tick after it was sent), of the rows
/// sent at most `last_sent`; and the log's lost rows by why.
fn delays(log: &std::path::Path, last_sent: u64) -> (Vec<u64>, Vec<String>) {
    let (mut held, mut lost) = (Vec::new(), Vec::new());
    for r in csv_rows(log) {
        let sent: u64 = r[0].parse().unwrap();
        match &r[4] {
            "delivered" if sent <= last_sent => {
                held.push(r[1].parse::<u64>().unwrap() - sent - 1);
            }
            "delivered" => {}
            "lost" => lost.push(r[5].to_string()),
            other => panic!("outcome {other:?}"),
        }
    }
    (held, lost)
}

const BASE: [&str; 8] = [
    "--robots",
    "20",
    "--steps",
    "150",
    "--algorithm",
    "beta",
    "--seed",
    "9",
];

#[test]
fn a_delayed_lockstep_run_is_the_same_over_both_transports_and_differs_from_an_undelayed_one() {
    let dir = scratch("delay-twin");
    let mut args = BASE.to_vec();
    args.extend(["--radio-delay", "uniform:0,100", "--radio-loss", "0.1"]);
    let runs = twin_runs_with_radio_logs(&dir, &args);
    let figures = |t: &str| {
        let names = [
            "tick",
            "alive",
            "connected",
            "subswarms",
            "dropped_broadcasts",
            "delayed_broadcasts",
            "held_broadcasts",
        ];
        metric_columns(&dir.join(t), &names)
    };
    assert_eq!(figures("iceoryx2"), figures("inproc"));
    let mut lossy = BASE.to_vec();
    lossy.extend(["--radio-loss", "0.1"]);
    let undelayed = poses_of_run(&lossy, "inproc", &dir.join("undelayed"));
    assert!(undelayed != runs[1].0, "the delay changed nothing");
    // Every lost row is the link's or a dropped held one's, and metrics.csv counts them.
    let (held, lost) = delays(&runs[1].1, u64::MAX);
    assert!(held.iter().any(|&k| k > 0) && !lost.is_empty());
    let dropped: u64 = metric_column(&dir.join("inproc"), "dropped_broadcasts")
        .iter()
        .sum();
    assert_eq!(dropped as usize, lost.len(), "{lost:?}");
    // And those heard after a hold, which are the log's delivered rows held a tick or more.
    let delayed: u64 = metric_column(&dir.join("inproc"), "delayed_broadcasts")
        .iter()
        .sum();
    assert_eq!(delayed as usize, held.iter().filter(|&&k| k > 0).count());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn measured_lockstep_delays_match_their_model() {
    let dir = scratch("delay-stats");
    let steps = 150u64;
    let model_run = |name: &str, extra: &[&str]| {
        let log = dir.join(format!("{name}.csv"));
        let mut a = BASE.to_vec();
        a.extend(extra);
        a.extend(["--radio-log", log.to_str().unwrap()]);
        poses_of_run(&a, "inproc", &dir.join(name));
        log
    };
    // Fixed 70 ms at 25 Hz (40 ms ticks): 1.75 ticks, held exactly 2, every one.
    let log = model_run("fixed", &["--radio-delay", "70", "--physics-hz", "25"]);
    let (held, lost) = delays(&log, u64::MAX);
    assert!(held.len() > 2_000, "{} delivered", held.len());
    assert!(held.iter().all(|&k| k == 2), "{:?}", &held[..20]);
    assert!(lost.is_empty(), "{lost:?}");

    // uniform:0,100 at 50 Hz (20 ms ticks): D uniform on [0, 100) ms held ⌈D / 20⌉,
    // 1..=5 ticks, each a fifth; mean 3, variance (5² − 1) / 12 = 2. Only the rows sent
    // early enough that a 5-tick hold lands in the run count (a later one might not).
    let log = model_run("uniform", &["--radio-delay", "uniform:0,100"]);
    let (held, _) = delays(&log, steps - 8);
    let n = held.len() as f64;
    assert!(n > 2_000.0, "{n} delivered");
    let mean = held.iter().sum::<u64>() as f64 / n;
    let se = (2.0 / n).sqrt();
    assert!((mean - 3.0).abs() < 4.0 * se, "mean {mean} ± {se}");
    for k in 1..=5 {
        let share = held.iter().filter(|&&h| h == k).count() as f64 / n;
        let sd = (0.2 * 0.8 / n).sqrt();
        assert!((share - 0.2).abs() < 4.0 * sd, "{k} ticks: {share} ± {sd}");
    }
    assert!(held.iter().all(|&k| (1..=5).contains(&k)));
    let _ = std::fs::remove_dir_all(&dir);
}
