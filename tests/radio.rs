//! Radio links as models in lockstep: a lossy run is the same over both transports, and
//! its `--radio-log` loses at the model's rates.

use crate::common::*;

/// The log's rows: (outcome, why, distance), each row's ticks checked.
fn log_rows(path: &std::path::Path) -> Vec<(String, String, f64)> {
    csv_rows(path)
        .iter()
        .map(|r| {
            let sent: u64 = r[0].parse().unwrap();
            match &r[4] {
                "delivered" => assert_eq!(r[1].parse::<u64>().unwrap(), sent + 1, "{r:?}"),
                "lost" => assert_eq!(&r[1], "", "{r:?}"),
                other => panic!("outcome {other:?}"),
            }
            (r[4].to_string(), r[5].to_string(), r[6].parse().unwrap())
        })
        .collect()
}

fn lost_share<'a>(rows: impl Iterator<Item = &'a (String, String, f64)>) -> (f64, usize) {
    let (mut lost, mut n) = (0usize, 0usize);
    for r in rows {
        n += 1;
        lost += usize::from(r.0 == "lost");
    }
    (lost as f64 / n.max(1) as f64, n)
}

#[test]
fn a_bursty_lockstep_run_is_the_same_over_both_transports_and_its_log_loses_at_the_model_s_rates() {
    let dir = scratch("radio-ge");
    let base = [
        "--robots",
        "20",
        "--steps",
        "200",
        "--algorithm",
        "beta",
        "--seed",
        "3",
    ];
    let mut args = base.to_vec();
    args.extend(["--radio-loss", "ge:0.05,0.2,0.02,0.9"]);
    let runs = twin_runs_with_radio_logs(&dir, &args);
    // The swarm's own figures too (the timing columns are wall clock, not the run's).
    let figures = |t: &str| {
        let names = [
            "tick",
            "alive",
            "connected",
            "subswarms",
            "distance",
            "dropped_broadcasts",
            "near_contacts",
            "min_distance",
        ];
        metric_columns(&dir.join(t), &names)
    };
    assert_eq!(figures("iceoryx2"), figures("inproc"));
    // The loss changed what the robots heard, so the equality means something.
    let clean = poses_of_run(&base, "inproc", &dir.join("clean"));
    assert!(
        clean != runs[1].0,
        "the lossy run moved as the lossless one"
    );

    let rows = log_rows(&runs[1].1);
    // 20 robots × ~9 sensed neighbours × 199 ticks.
    assert!(rows.len() > 5_000, "{} rows", rows.len());
    // Given its state a link loses by an independent draw: binomial bounds at 5 sd.
    for (state, p) in [("ge-good", 0.02), ("ge-bad", 0.9)] {
        let (rate, n) = lost_share(rows.iter().filter(|r| r.1 == state));
        let bound = 5.0 * (p * (1.0 - p) / n as f64).sqrt();
        assert!(
            n > 500 && (rate - p).abs() < bound,
            "{state}: lost {rate} of {n}, want {p} ± {bound}"
        );
    }
    // Bad a fifth of the time (0.05 / (0.05 + 0.2)), overall 0.196 lost. The chain's
    // draws are correlated in time (variance ×7) and a link's rows with it: 0.06 is
    // over 5 of those sd at these counts.
    let bad = rows.iter().filter(|r| r.1 == "ge-bad").count() as f64 / rows.len() as f64;
    assert!((bad - 0.2).abs() < 0.06, "bad share {bad}");
    let (rate, _) = lost_share(rows.iter());
    assert!((rate - 0.196).abs() < 0.06, "lost {rate}");
    // metrics.csv's dropped_broadcasts counts the same losses, tick by tick.
    let dropped: u64 = metric_column(&dir.join("inproc"), "dropped_broadcasts")
        .iter()
        .sum();
    assert_eq!(
        dropped as usize,
        rows.iter().filter(|r| r.0 == "lost").count()
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn distance_loss_cuts_the_long_links_of_a_run_more() {
    let dir = scratch("radio-distance");
    let log = dir.join("log.csv");
    let args = [
        "--robots",
        "20",
        "--steps",
        "100",
        "--seed",
        "4",
        "--radio-loss",
        "distance:0,1",
        "--radio-log",
        log.to_str().unwrap(),
    ];
    poses_of_run(&args, "inproc", &dir.join("run"));
    let rows = log_rows(&log);
    let mut d: Vec<f64> = rows.iter().map(|r| r.2).collect();
    d.sort_by(f64::total_cmp);
    let median = d[d.len() / 2];
    let (near, n_near) = lost_share(rows.iter().filter(|r| r.2 < median));
    let (far, n_far) = lost_share(rows.iter().filter(|r| r.2 >= median));
    assert!(rows.iter().all(|r| r.1 == "distance"));
    // Loss d / r: the far half loses more by far more than the binomial noise of each.
    let sd = (0.25 / n_near.min(n_far) as f64).sqrt();
    assert!(far - near > 10.0 * sd, "near {near}, far {far} (sd {sd})");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_radio_models_and_log_paths_exit_2_naming_the_flag_before_anything_is_written() {
    let dir = scratch("radio-bad");
    let out = dir.join("run");
    let o = out.to_str().unwrap();
    for (args, flag) in [
        (vec!["--radio-loss", "ge:0.1,0.2"], "--radio-loss"),
        (vec!["--radio-loss", "1.5"], "--radio-loss"),
        (
            vec!["--radio-loss", "distance:0,1", "--timing", "async"],
            "--radio-loss",
        ),
        (
            vec!["--radio-log", "/nonexistent-folder/log.csv"],
            "--radio-log",
        ),
        (
            vec!["--radio-log", "log.csv", "--timing", "async"],
            "--radio-log",
        ),
        (
            vec!["--radio-delay", "normal:20", "--timing", "async"],
            "--radio-delay",
        ),
        // Lockstep delays: none in the matrix model, none out of range; a rate only with
        // a delay (it is the length of a tick then).
        (
            vec![
                "--radio-delay",
                "20",
                "--transport",
                "matrix",
                "--algorithm",
                "alpha",
            ],
            "asynchronous.radio_delay",
        ),
        (
            vec!["--radio-delay", "lognormal:20,6"],
            "asynchronous.radio_delay",
        ),
        (vec!["--physics-hz", "25"], "--timing async"),
    ] {
        let mut a = vec!["run", "--robots", "4", "--steps", "5", "--out", o];
        a.extend(args.iter().copied());
        let r = run(&a);
        let err = String::from_utf8_lossy(&r.stderr);
        assert_eq!(r.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(flag), "{args:?}: {err}");
        assert!(!out.exists(), "{args:?} wrote its folder");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn verify_proves_a_lossy_lockstep_rerun_identical_and_finds_a_difference_planted_in_a_copy() {
    let dir = scratch("radio-verify");
    let rec = dir.join("run.swarm");
    let o = run(&[
        "run",
        "--robots",
        "8",
        "--steps",
        "30",
        "--seed",
        "6",
        "--algorithm",
        "beta",
        "--transport",
        "inproc",
        "--radio-loss",
        "ge:0.1,0.3,0,1",
        "--record",
        rec.to_str().unwrap(),
        "--out",
        dir.join("run").to_str().unwrap(),
    ]);
    assert!(o.status.success());
    let o = run(&["verify", rec.to_str().unwrap()]);
    let said = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(0), "{said}");
    assert!(said.contains("identical, 31 ticks"), "{said}");

    // A copy whose tick 7 has robot 2 moved by a nanometre's worth.
    let planted = dir.join("planted.swarm");
    crate::verify::planted(&rec, &planted, 7, 2);
    let o = run(&["verify", planted.to_str().unwrap()]);
    let said = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(1), "{said}");
    assert!(said.contains("differs at tick 7 (robot 2 first)"), "{said}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn port_workers_hear_the_same_lossy_and_delayed_links_as_the_in_process_engine() {
    let dir = scratch("radio-ports");
    let loss = ["--radio-loss", "ge:0.05,0.2,0.02,0.9"];
    // Lossy: the workers sense, a third path to the same hearing. Delayed too: the
    // workers forward the frames the medium senses (the held broadcasts are its own).
    for (name, model) in [
        ("lossy", loss.to_vec()),
        (
            "delayed",
            [&loss[..], &["--radio-delay", "normal:30,20"]].concat(),
        ),
    ] {
        // 130 robots in workers of 64.
        let mut args = vec![
            "--robots",
            "130",
            "--robots-per-port-worker",
            "64",
            "--steps",
            "20",
            "--seed",
            "5",
            "--algorithm",
            "beta",
        ];
        args.extend(model);
        let (ipc, inproc) = (format!("{name}-ipc"), format!("{name}-inproc"));
        let pa = poses_of_run(&args, "iceoryx2", &dir.join(&ipc));
        let pb = poses_of_run(&args, "inproc", &dir.join(&inproc));
        assert!(
            pa == pb,
            "{name}: poses.csv differ between port workers and inproc"
        );
        let dropped = |run: &str| metric_column(&dir.join(run), "dropped_broadcasts");
        let (da, db) = (dropped(&ipc), dropped(&inproc));
        assert_eq!(da, db, "{name}: broadcasts lost per tick");
        assert!(
            da.iter().sum::<u64>() > 0,
            "{name}: nothing was lost: {da:?}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
