//! Faults: what the swarm survives, and what the system around it survives.

use crate::common::*;
use nix::sys::signal::Signal;
use std::time::Duration;

fn column(dir: &std::path::Path, file: &str, col: usize) -> Vec<String> {
    csv_rows(&dir.join(file))
        .iter()
        .map(|r| r[col].to_string())
        .collect()
}

#[test]
fn half_the_fleet_killed_from_outside_is_detected_within_two_ticks_and_nothing_is_lost() {
    let dir = scratch("external-kills");
    let out = dir.join("r");
    let mut sup = Running::start(&[
        "run",
        "--robots",
        "40",
        "--steps",
        "600",
        "--tick-period-ms",
        "15",
        "--transport",
        "iceoryx2",
        "--out",
        out.to_str().unwrap(),
    ]);
    let metrics = out.join("metrics.csv");
    sup.wait_for_fleet(40);
    let pids = robot_pids(sup.pid());
    // 20 victims at ticks spread over the run (fixed, so the test is repeatable).
    let victims: Vec<(u32, usize)> = (0..20u32)
        .map(|k| ((k * 7) % 40, 30 + (k as usize * 97) % 500))
        .collect();
    let mut observed = vec![];
    for &(id, at) in &victims {
        eventually(
            &format!("tick {at} is recorded"),
            Duration::from_secs(120),
            || rows_so_far(&metrics) > at,
        );
        let seen = rows_so_far(&metrics) - 1;
        signal_pid(pids[&id], Signal::SIGKILL);
        observed.push(seen);
    }
    assert!(sup.wait().success(), "the run completes");
    assert_one_row_per_tick(&out, 601);
    let alive: Vec<usize> = column(&out, "metrics.csv", 1)
        .iter()
        .map(|v| v.parse().unwrap())
        .collect();
    for (t, &a) in alive.iter().enumerate() {
        let killed_before = observed.iter().filter(|&&s| s < t).count();
        // `seen` may lag the medium by a tick, hence 3 = the 2-tick bound + that lag.
        let surely_dead = observed.iter().filter(|&&s| s + 3 <= t).count();
        assert!(
            a >= 40 - killed_before,
            "tick {t}: {a} alive but only {killed_before} kills sent"
        );
        assert!(
            a <= 40 - surely_dead,
            "tick {t}: {a} alive, {surely_dead} kills older than 3 ticks"
        );
    }
    let kinds = column(&out, "events.csv", 3);
    let causes = column(&out, "events.csv", 4);
    assert_eq!(kinds.iter().filter(|k| *k == "death").count(), 20);
    assert!(causes.iter().all(|c| c == "external"));
    assert_eq!(summary(&out)["events"]["death"], 20);
    assert!(zombies_of(sup.pid()).is_empty());
    assert_no_process_left(sup.pid());
    assert!(
        run_files(sup.pid()).is_empty(),
        "iceoryx2 files left: {:?}",
        run_files(sup.pid())
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_paused_robot_misses_deadlines_is_not_declared_dead_and_carries_on_after() {
    let dir = scratch("pause");
    let out = dir.join("r");
    let o = run(&[
        "run",
        "--robots",
        "8",
        "--steps",
        "80",
        "--pause",
        "2@20+10",
        "--deadline-ms",
        "50",
        "--poses",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success());
    let events: Vec<(String, String, String)> = csv_rows(&out.join("events.csv"))
        .iter()
        .map(|r| (r[0].to_string(), r[2].to_string(), r[3].to_string()))
        .collect();
    assert_eq!(
        events,
        [
            ("20".into(), "2".into(), "pause".into()),
            ("30".into(), "2".into(), "resume".into())
        ]
    );
    let misses: Vec<u32> = column(&out, "metrics.csv", 5)
        .iter()
        .map(|v| v.parse().unwrap())
        .collect();
    let during: u32 = misses[21..=30].iter().sum();
    assert!(
        during >= 9,
        "the frozen robot misses the deadline while paused: {:?}",
        &misses[18..34]
    );
    assert_eq!(
        misses[35..].iter().sum::<u32>(),
        0,
        "and answers again after"
    );
    let alive = column(&out, "metrics.csv", 1);
    assert!(
        alive.iter().all(|a| a == "8"),
        "a paused robot is not declared dead"
    );
    // It moves again after the resume.
    let poses = csv_rows(&out.join("poses.csv"));
    let mut after: Vec<(String, String)> = poses
        .iter()
        .filter(|r| &r[1] == "2" && r[0].parse::<usize>().unwrap() >= 35)
        .map(|r| (r[2].to_string(), r[3].to_string()))
        .collect();
    after.sort();
    after.dedup();
    assert!(
        after.len() > 2,
        "robot 2 should keep moving after its resume: {after:?}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn respawns_stop_at_the_restart_limit() {
    let dir = scratch("restarts");
    let out = dir.join("r");
    let o = run(&[
        "run",
        "--robots",
        "6",
        "--steps",
        "260",
        "--tick-period-ms",
        "10",
        "--kill",
        "1@10",
        "--kill",
        "1@90",
        "--kill",
        "1@170",
        "--respawn-after",
        "5",
        "--max-restarts",
        "2",
        "--restart-window",
        "1000",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success());
    let kinds = column(&out, "events.csv", 3);
    let robots = column(&out, "events.csv", 2);
    assert!(robots.iter().all(|r| r == "1"));
    assert_eq!(
        kinds,
        [
            "kill",
            "death",
            "respawn",
            "kill",
            "death",
            "respawn",
            "kill",
            "death",
            "restart-limit"
        ]
    );
    let alive = column(&out, "metrics.csv", 1);
    assert_eq!(alive.last().unwrap(), "5", "it stays dead after the limit");
    assert!(
        alive[60..80].iter().all(|a| a == "6"),
        "it was back between the kills"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_medium_killed_mid_run_is_noticed_and_what_was_recorded_is_saved() {
    let dir = scratch("medium-kill");
    let out = dir.join("r");
    let mut sup = Running::long_run(6, &[], &out);
    sup.wait_for_rows(20);
    signal_pid(medium_pid(sup.pid()).unwrap(), Signal::SIGKILL);
    let status = sup.wait();
    assert!(!status.success(), "a run whose medium died exits non-zero");
    let s = summary(&out);
    assert_eq!(s["reason"], "medium-died");
    assert_one_row_per_tick(&out, s["ticks_recorded"].as_u64().unwrap() as usize);
    assert!(column(&out, "events.csv", 3).contains(&"medium-death".to_string()));
    assert_nothing_left(sup.pid());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn after_the_supervisor_is_killed_the_next_run_starts_and_ends_cleanly() {
    let dir = scratch("next-run");
    let mut sup = Running::long_run(6, &[], &dir.join("a"));
    sup.wait_for_rows(20);
    sup.stop(Signal::SIGKILL);
    let mut next = Running::start(&[
        "run",
        "--robots",
        "6",
        "--steps",
        "40",
        "--out",
        dir.join("b").to_str().unwrap(),
    ]);
    assert!(next.wait().success());
    assert_one_row_per_tick(&dir.join("b"), 41);
    for p in [sup.pid(), next.pid()] {
        assert_nothing_left(p);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn with_port_workers_killed_robots_are_detected_and_respawned_and_a_paused_one_carries_on() {
    let dir = scratch("ports-faults");
    let out = dir.join("r");
    // 130 robots in three workers; kills in the first and the last worker, a pause in the
    // first (the medium's dead-node cleanup runs, and must leave the workers alone).
    let o = run(&[
        "run",
        "--robots",
        "130",
        "--robots-per-port-worker",
        "64",
        "--steps",
        "150",
        "--tick-period-ms",
        "5",
        "--kill",
        "3,129@30",
        "--pause",
        "7@40+10",
        "--respawn-after",
        "20",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let kinds = column(&out, "events.csv", 3);
    assert_eq!(
        kinds.iter().filter(|k| *k == "death").count(),
        2,
        "{kinds:?}"
    );
    assert_eq!(
        kinds.iter().filter(|k| *k == "respawn").count(),
        2,
        "{kinds:?}"
    );
    let alive = column(&out, "metrics.csv", 1);
    assert_eq!(alive[35], "128", "the two killed are dead");
    assert_eq!(alive.last().unwrap(), "130", "both are back");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_kill_has_a_recovery_entry_that_agrees_with_metrics_csv() {
    let dir = scratch("recovery");
    let out = dir.join("r");
    let o = run(&[
        "run",
        "--robots",
        "8",
        "--steps",
        "150",
        "--kill",
        "2,5@40",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success());
    let s = summary(&out);
    let rec = s["recovery"].as_array().expect("a recovery array");
    assert_eq!(rec.len(), 1, "{rec:?}");
    let f = &rec[0];
    assert_eq!(f["kind"], "kill");
    assert_eq!(f["cause"], "schedule");
    assert_eq!(f["robots"], serde_json::json!([2, 5]));
    let kills: Vec<u64> = csv_rows(&out.join("events.csv"))
        .iter()
        .filter(|r| &r[3] == "kill")
        .map(|r| r[0].parse().unwrap())
        .collect();
    let at = f["at"].as_u64().unwrap();
    assert_eq!(kills, [at, at]);
    // The same measure, taken again from metrics.csv: (tick, alive, connected, subswarms).
    let rows: Vec<(u64, u32, u32, u32)> = csv_rows(&out.join("metrics.csv"))
        .iter()
        .map(|r| {
            (
                r[0].parse().unwrap(),
                r[1].parse().unwrap(),
                r[2].parse().unwrap(),
                r[3].parse().unwrap(),
            )
        })
        .collect();
    let whole = |r: &(u64, u32, u32, u32)| r.3 == 1 && r.2 == r.1;
    let after: Vec<_> = rows.iter().filter(|r| r.0 > at).collect();
    assert!(
        after.iter().any(|r| r.1 == 6),
        "the two deaths show in metrics.csv"
    );
    let (heal, upto) = match after.iter().position(|r| !whole(r)) {
        None => (Some(0), after.len()),
        Some(d) => match after[d..].iter().position(|r| whole(r)) {
            Some(h) => (Some(after[d + h].0 - at), d + h + 1),
            None => (None, after.len()),
        },
    };
    assert_eq!(f["heal_ticks"].as_u64(), heal, "{f}");
    let least = after[..upto].iter().map(|r| r.2).min();
    assert_eq!(f["min_connected"].as_u64(), least.map(u64::from), "{f}");
    let lost = f["lost"].as_u64().unwrap();
    let (first, last) = (rows[at as usize], rows[rows.len() - 1]);
    if whole(&first) && whole(&last) {
        assert_eq!(lost, u64::from(first.1 - last.1), "{f}");
    }
    assert!(lost <= 8);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_toml_schedule_of_mute_partition_and_bias_gives_the_same_run_over_both_transports() {
    let dir = scratch("radio-faults");
    let cfg = dir.join("faults.toml");
    std::fs::write(
        &cfg,
        r#"
[[faults.schedule]]
kind = "mute"
robots = [0, 3]
at = 20
for = 60

[[faults.schedule]]
kind = "partition"
line = { x = 0.0 }
at = 50
for = 100

[[faults.schedule]]
kind = "sensor-bias"
robots = [5]
scale = 1.3
offset = 0.1
at = 160
for = 30
"#,
    )
    .unwrap();
    let base = [
        "--robots",
        "16",
        "--steps",
        "200",
        "--algorithm",
        "beta",
        "--seed",
        "5",
    ];
    let mut args = base.to_vec();
    args.extend(["--config", cfg.to_str().unwrap()]);
    let runs = twin_runs_with_radio_logs(&dir, &args);
    let log = std::fs::read_to_string(&runs[0].1).unwrap();
    // Each fault cut something, and only in its span (frames of at+1..=at+for).
    for (why, span) in [("mute", 21..=80u64), ("partition", 51..=150)] {
        let ticks: Vec<u64> = log
            .lines()
            .skip(1)
            .map(|l| l.split(',').collect::<Vec<_>>())
            .filter(|c| c[5] == why)
            .map(|c| c[0].parse::<u64>().unwrap() + 1)
            .collect();
        assert!(!ticks.is_empty(), "no broadcast lost to {why}");
        assert!(ticks.iter().all(|t| span.contains(t)), "{why}: {ticks:?}");
    }
    for t in ["iceoryx2", "inproc"] {
        let ev: Vec<(String, String, String)> = csv_rows(&dir.join(t).join("events.csv"))
            .iter()
            .map(|r| (r[0].to_string(), r[2].to_string(), r[3].to_string()))
            .collect();
        let want = |tick: &str, robot: &str, kind: &str| {
            assert!(
                ev.contains(&(tick.into(), robot.into(), kind.into())),
                "{t}: no {kind} of {robot:?} at {tick}: {ev:?}"
            );
        };
        want("20", "0", "mute");
        want("20", "3", "mute");
        want("80", "0", "fault-end");
        want("50", "", "partition");
        want("150", "", "fault-end");
        want("160", "5", "sensor-bias");
        want("190", "5", "fault-end");
        let kinds: Vec<String> = summary(&dir.join(t))["recovery"]
            .as_array()
            .unwrap()
            .iter()
            .map(|f| f["kind"].as_str().unwrap().to_string())
            .collect();
        assert_eq!(kinds, ["mute", "partition", "sensor-bias"], "{t}");
    }
    // The faults changed what the robots heard, so the equality means something.
    let clean = poses_of_run(&base, "inproc", &dir.join("clean"));
    assert!(clean != runs[1].0, "the faults changed nothing");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_sensor_freeze_repeats_frames_the_same_way_in_port_workers_and_in_process() {
    let dir = scratch("sensor-freeze");
    let cfg = dir.join("faults.toml");
    std::fs::write(
        &cfg,
        "[[faults.schedule]]\nkind = \"sensor-freeze\"\nrobots = [2, 7]\nat = 5\nfor = 60\n",
    )
    .unwrap();
    // Early, while headings still differ (later the whole swarm follows one heading).
    // The improved controller reads broadcasts and recalls its previous frame; the
    // medium senses in a port worker, the in-process engine keeps its own copies.
    let base = ["--robots", "16", "--steps", "160", "--seed", "5"];
    let mut args = base.to_vec();
    args.extend([
        "--robots-per-port-worker",
        "64",
        "--config",
        cfg.to_str().unwrap(),
    ]);
    let runs = twin_runs_with_radio_logs(&dir, &args);
    // A frozen robot's frames of ticks 6..=65 are not sensed: nothing is offered to
    // it then, and it hears again before and after.
    let log = std::fs::read_to_string(&runs[0].1).unwrap();
    let heard_at: Vec<(u32, u64)> = log
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect::<Vec<_>>())
        .map(|c| (c[3].parse().unwrap(), c[0].parse::<u64>().unwrap() + 1))
        .collect();
    let offered =
        |id: u32| -> Vec<u64> { heard_at.iter().filter(|r| r.0 == id).map(|r| r.1).collect() };
    for id in [2, 7] {
        let ticks = offered(id);
        assert!(
            ticks.iter().all(|t| !(6..=65).contains(t)),
            "{id}: {ticks:?}"
        );
        assert!(ticks.iter().any(|&t| t <= 5), "{id}: {ticks:?}");
    }
    // After the span it senses again (unless the freeze lost it from the swarm).
    assert!(
        [2, 7].iter().any(|&id| offered(id).iter().any(|&t| t > 65)),
        "no frozen robot heard again"
    );
    assert!(heard_at.iter().any(|r| (6..=65).contains(&r.1)));
    for t in ["iceoryx2", "inproc"] {
        let ev: Vec<(String, String, String)> = csv_rows(&dir.join(t).join("events.csv"))
            .iter()
            .map(|r| (r[0].to_string(), r[2].to_string(), r[3].to_string()))
            .collect();
        for id in ["2", "7"] {
            assert!(
                ev.contains(&("5".into(), id.into(), "sensor-freeze".into())),
                "{t}: {ev:?}"
            );
            assert!(
                ev.contains(&("65".into(), id.into(), "fault-end".into())),
                "{t}: {ev:?}"
            );
        }
        let kinds = summary(&dir.join(t))["recovery"].as_array().unwrap().len();
        assert_eq!(kinds, 1, "{t}");
    }
    let clean = poses_of_run(&base, "inproc", &dir.join("clean"));
    assert!(clean != runs[1].0, "the freeze changed nothing");
    let _ = std::fs::remove_dir_all(&dir);
}

/// (id, x, y) of the live robots of a run's `poses.csv` at `tick`.
fn live_at(dir: &std::path::Path, tick: u64) -> Vec<(u32, f64, f64)> {
    csv_rows(&dir.join("poses.csv"))
        .iter()
        .filter(|r| r[0].parse::<u64>().unwrap() == tick && &r[6] == "1")
        .map(|r| {
            (
                r[1].parse().unwrap(),
                r[2].parse().unwrap(),
                r[3].parse().unwrap(),
            )
        })
        .collect()
}

/// A region holding the live robots of `live` whose x is at most the median's, and no
/// other: `(x0, x1, y0, y1)`.
fn west_half(live: &[(u32, f64, f64)]) -> (f64, f64, f64, f64) {
    let mut xs: Vec<f64> = live.iter().map(|r| r.1).collect();
    xs.sort_by(f64::total_cmp);
    let ys = live.iter().map(|r| r.2);
    let (lo, hi) = ys.fold((f64::MAX, f64::MIN), |(a, b), y| (a.min(y), b.max(y)));
    (xs[0] - 1.0, xs[xs.len() / 2], lo - 1.0, hi + 1.0)
}

/// The robots of `events.csv` rows of `kind` at `tick`, ascending.
fn hit(dir: &std::path::Path, tick: u64, kind: &str) -> Vec<u32> {
    let mut ids: Vec<u32> = csv_rows(&dir.join("events.csv"))
        .iter()
        .filter(|r| r[0] == *tick.to_string() && &r[3] == kind)
        .map(|r| r[2].parse().unwrap())
        .collect();
    ids.sort_unstable();
    ids
}

#[test]
fn a_kill_and_a_mute_by_region_hit_exactly_the_robots_inside_it_at_their_tick() {
    let dir = scratch("region-faults");
    let base = ["--robots", "16", "--steps", "60", "--seed", "9"];
    // The clean run's poses at ticks 10 and 20 are the faulted runs' too: a fault at
    // `at` acts after that tick.
    poses_of_run(&base, "inproc", &dir.join("clean"));
    let region = |tick| {
        let (x0, x1, y0, y1) = west_half(&live_at(&dir.join("clean"), tick));
        format!("{{ region = {{ x = [{x0}, {x1}], y = [{y0}, {y1}] }} }}")
    };
    let cfg = dir.join("faults.toml");
    std::fs::write(
        &cfg,
        format!(
            "[[faults.schedule]]\nkind = \"mute\"\nrobots = {}\nat = 10\nfor = 30\n\n\
             [[faults.schedule]]\nkind = \"kill\"\nrobots = {}\nat = 20\n",
            region(10),
            region(20)
        ),
    )
    .unwrap();
    let mut args = base.to_vec();
    args.extend(["--config", cfg.to_str().unwrap()]);
    let out = dir.join("iceoryx2");
    poses_of_run(&args, "iceoryx2", &out);
    for (tick, kind) in [(10, "mute"), (20, "kill")] {
        let live = live_at(&out, tick);
        let (x0, x1, y0, y1) = west_half(&live_at(&dir.join("clean"), tick));
        let inside: Vec<u32> = live
            .iter()
            .filter(|r| (x0..=x1).contains(&r.1) && (y0..=y1).contains(&r.2))
            .map(|r| r.0)
            .collect();
        assert!(
            !inside.is_empty() && inside.len() < live.len(),
            "{inside:?}"
        );
        assert_eq!(hit(&out, tick, kind), inside, "{kind}");
    }
    // The medium (and the in-process engine) muted the robots the supervisor logged.
    let mute = dir.join("mute.toml");
    std::fs::write(
        &mute,
        format!(
            "[[faults.schedule]]\nkind = \"mute\"\nrobots = {}\nat = 10\nfor = 30\n",
            region(10)
        ),
    )
    .unwrap();
    let mut args = base.to_vec();
    args.extend(["--config", mute.to_str().unwrap()]);
    let twins = dir.join("twins");
    std::fs::create_dir_all(&twins).unwrap();
    let runs = twin_runs_with_radio_logs(&twins, &args);
    let muted = hit(&twins.join("inproc"), 10, "mute");
    assert_eq!(muted, hit(&out, 10, "mute"));
    let cut: std::collections::BTreeSet<u32> = std::fs::read_to_string(&runs[0].1)
        .unwrap()
        .lines()
        .map(|l| l.split(',').collect::<Vec<_>>())
        .filter(|c| c[5] == "mute")
        .map(|c| c[2].parse().unwrap())
        .collect();
    assert!(
        !cut.is_empty() && cut.iter().all(|id| muted.contains(id)),
        "{cut:?} {muted:?}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// (tick, robot, kind, cause) of a run's `events.csv` rows of `kinds`.
fn events_of(dir: &std::path::Path, kinds: &[&str]) -> Vec<(String, String, String, String)> {
    csv_rows(&dir.join("events.csv"))
        .iter()
        .filter(|r| kinds.contains(&&r[3]))
        .map(|r| (r[0].into(), r[2].into(), r[3].into(), r[4].into()))
        .collect()
}

#[test]
fn chaos_mutes_and_deafs_are_the_same_over_both_transports_at_their_rate() {
    let dir = scratch("chaos-radio");
    let (robots, steps, rate) = (30u32, 300u64, 0.01);
    let (r, n) = (robots.to_string(), steps.to_string());
    let args = [
        "--robots",
        &r,
        "--steps",
        &n,
        "--seed",
        "3",
        "--algorithm",
        "beta",
        "--chaos",
        "mute:0.01:3",
        "--chaos",
        "deaf:0.005:2",
        "--chaos",
        "sensor-freeze:0.005:4",
    ];
    let runs = twin_runs_with_radio_logs(&dir, &args);
    let kinds = ["mute", "deaf", "sensor-freeze", "fault-end"];
    let ev = events_of(&dir.join("iceoryx2"), &kinds);
    assert_eq!(ev, events_of(&dir.join("inproc"), &kinds));
    assert!(
        ev.iter()
            .all(|e| e.2 == "fault-end" || e.3.starts_with("chaos, ")),
        "{ev:?}"
    );
    // Nobody dies: every robot draws at every tick 0..=steps. Binomial(n, p): the count
    // lies within 5 standard deviations of np (a miss has probability below 1e-6).
    let tries = f64::from(robots) * (steps + 1) as f64;
    let (mean, sd) = (tries * rate, (tries * rate * (1.0 - rate)).sqrt());
    let mutes = ev.iter().filter(|e| e.2 == "mute").count() as f64;
    assert!(
        (mutes - mean).abs() < 5.0 * sd,
        "{mutes} mutes, expected {mean} ± {sd}"
    );
    // The medium cut exactly while a drawn mute held: a lost broadcast's sender was muted.
    let log = std::fs::read_to_string(&runs[0].1).unwrap();
    let muted_at = |sender: &str, tick: u64| {
        ev.iter().any(|e| {
            let at: u64 = e.0.parse().unwrap();
            e.2 == "mute" && e.1 == sender && at < tick && tick <= at + 3
        })
    };
    let cuts: Vec<(String, u64)> = log
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(str::to_string).collect::<Vec<_>>())
        .filter(|c| c[5] == "mute")
        .map(|c| (c[2].clone(), c[0].parse::<u64>().unwrap() + 1))
        .collect();
    assert!(!cuts.is_empty());
    assert!(cuts.iter().all(|(s, t)| muted_at(s, *t)), "{cuts:?}");
    // A frozen robot's frame is not sensed: no row has it as receiver while it is frozen.
    let freezes: Vec<(String, u64)> = ev
        .iter()
        .filter(|e| e.2 == "sensor-freeze")
        .map(|e| (e.1.clone(), e.0.parse().unwrap()))
        .collect();
    assert!(!freezes.is_empty(), "no chaos freeze drawn");
    let frozen_rows = log
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(str::to_string).collect::<Vec<_>>())
        .filter(|c| {
            let got: u64 = c[0].parse::<u64>().unwrap() + 1;
            freezes
                .iter()
                .any(|(r, at)| &c[3] == r && *at < got && got <= at + 4)
        })
        .count();
    assert_eq!(frozen_rows, 0, "rows offered to a frozen robot");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_seeded_chaos_of_kills_and_pauses_injects_the_same_faults_twice() {
    let dir = scratch("chaos-fleet");
    let args = [
        "--robots",
        "20",
        "--steps",
        "150",
        "--seed",
        "4",
        "--chaos",
        "kill:0.002",
        "--chaos",
        "pause:0.004:5",
    ];
    let kinds = ["kill", "pause", "resume"];
    let ev: Vec<_> = ["a", "b"]
        .iter()
        .map(|k| {
            // Paused robots miss deadlines; the faults land on their ticks all the same.
            let out = dir.join(k);
            let mut a = vec![
                "run",
                "--transport",
                "iceoryx2",
                "--out",
                out.to_str().unwrap(),
            ];
            a.extend(args);
            assert!(run(&a).status.success(), "{a:?}");
            events_of(&out, &kinds)
        })
        .collect();
    assert_eq!(ev[0], ev[1]);
    for kind in ["kill", "pause"] {
        assert!(
            ev[0].iter().any(|e| e.2 == kind),
            "no chaos {kind}: {:?}",
            ev[0]
        );
    }
    assert!(
        ev[0].iter().all(|e| e.3.starts_with("chaos")),
        "{:?}",
        ev[0]
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_clock_stepped_back_robot_acts_late_and_its_age_of_information_shows_the_jump() {
    let dir = scratch("clock-step");
    let cfg = dir.join("faults.toml");
    std::fs::write(
        &cfg,
        "[[faults.schedule]]\nkind = \"clock-step\"\nrobots = [2]\nat = 40\noffset_ms = -2000\n",
    )
    .unwrap();
    let out = dir.join("r");
    let o = run(&[
        "run",
        "--transport",
        "iceoryx2",
        "--timing",
        "async",
        "--robots",
        "6",
        "--steps",
        "200",
        "--config",
        cfg.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success());
    assert_eq!(
        events_of(&out, &["clock-step"]),
        [(
            "40".into(),
            "2".into(),
            "clock-step".into(),
            "schedule, -2000 ms".into()
        )]
    );
    // Robot 2 waits 2 s more for its next control instant: the age of the frame its
    // heading was decided on climbs to about 2 s after tick 40, and never before.
    let aoi: Vec<(u64, f64)> = csv_rows(&out.join("metrics.csv"))
        .iter()
        .map(|r| (r[0].parse().unwrap(), r[10].parse().unwrap()))
        .collect();
    let max = |from: u64, to: u64| {
        aoi.iter()
            .filter(|a| (from..to).contains(&a.0))
            .map(|a| a.1)
            .fold(0.0, f64::max)
    };
    assert!(max(41, 201) >= 1.8e6, "{aoi:?}");
    assert!(max(0, 41) < 1.0e6, "{aoi:?}");
    let _ = std::fs::remove_dir_all(&dir);
}
