//! Async timing: real-time physics, robots on their own clocks, a lossy and slow radio,
//! and what the timestamps report.
//!
//! These runs are real time on a small, often busy machine, so no test asserts how long
//! anything takes: bounds are on what the run records (ages, counts, deaths), each with its
//! margin explained, and every wait has a watchdog.

use crate::common::*;
use nix::sys::signal::Signal;
use std::path::Path;
use std::process::Stdio;
use std::time::{Duration, Instant};

/// A column of `metrics.csv` by name, as numbers.
fn column(dir: &Path, name: &str) -> Vec<f64> {
    let path = dir.join("metrics.csv");
    let mut r = csv::Reader::from_path(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let i = r
        .headers()
        .unwrap()
        .iter()
        .position(|h| h == name)
        .unwrap_or_else(|| panic!("no column {name}"));
    r.records()
        .map(|x| x.unwrap()[i].parse::<f64>().unwrap())
        .collect()
}

fn median(v: &[f64]) -> f64 {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    v[(v.len() - 1) / 2]
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

fn sample_sd(v: &[f64]) -> f64 {
    let m = mean(v);
    (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (v.len() - 1) as f64).sqrt()
}

fn final_subswarms(dir: &Path) -> f64 {
    *column(dir, "subswarms").last().unwrap()
}

/// Runs the supervisor to the end with the medium's info log on, returns the log
/// (stderr) with colour codes removed. Watchdog: 90 s.
fn run_logged(args: &[&str]) -> String {
    let mut c = supervisor();
    c.args(args)
        .env("RUST_LOG", "radio_medium=info")
        .env("NO_COLOR", "1")
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    let mut child = c.spawn().expect("starting supervisor");
    let mut err = child.stderr.take().unwrap();
    let reader = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = std::io::Read::read_to_string(&mut err, &mut s);
        s
    });
    let start = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if start.elapsed() > Duration::from_secs(90) {
            let _ = child.kill();
            let _ = child.wait();
            panic!("supervisor {args:?} did not exit");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let log = reader.join().unwrap();
    assert!(
        status.success(),
        "supervisor {args:?} failed: {status}\n{log}"
    );
    strip_ansi(&log)
}

fn strip_ansi(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    let mut it = s.chars();
    while let Some(c) = it.next() {
        if c == '\u{1b}' {
            for d in it.by_ref() {
                if d.is_ascii_alphabetic() {
                    break;
                }
            }
        } else {
            out.push(c);
        }
    }
    out
}

/// `key=<number>` from the medium's "channel totals" line.
fn total(log: &str, key: &str) -> f64 {
    let line = log
        .lines()
        .find(|l| l.contains("channel totals"))
        .unwrap_or_else(|| panic!("no channel totals in the log:\n{log}"));
    let pat = format!("{key}=");
    let at = line
        .find(&pat)
        .unwrap_or_else(|| panic!("no {key} in {line}"))
        + pat.len();
    line[at..]
        .split(|c: char| !c.is_ascii_digit())
        .next()
        .unwrap()
        .parse()
        .unwrap()
}

/// CPU time (user + system) of process `pid` so far, in clock ticks; 0 once it is gone.
fn cpu_ticks(pid: u32) -> u64 {
    let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
        return 0;
    };
    let Some((_, rest)) = stat.rsplit_once(')') else {
        return 0;
    };
    let f: Vec<&str> = rest.split_whitespace().collect();
    // After the name: state (field 3) ... utime is field 14, stime field 15.
    f.get(11).and_then(|u| u.parse::<u64>().ok()).unwrap_or(0)
        + f.get(12).and_then(|s| s.parse::<u64>().ok()).unwrap_or(0)
}

/// Async runs with zero jitter, delay and loss end with as many sub-swarms as lockstep
/// runs do, statistically.
///
/// The comparison needs outcomes that vary between seeds: the improved default keeps
/// every seed at one sub-swarm, so this test runs the first reading of §5.3
/// (`bom,signal,pair`, lone U-turn), whose sub-swarm counts spread.
///
/// Lockstep: M = 24 seeds over the in-process transport (bit-identical to lockstep over
/// iceoryx2, which tests/algorithms.rs checks). Async: K = 6 seeds over iceoryx2, 3 at a
/// time. The tolerance is 4 standard errors of the difference of the two means, with the
/// spread σ measured between the lockstep seeds: `4 σ √(1/K + 1/M)`. (Measured while
/// writing this test: σ ≈ 1.37 sub-swarms, mean 5.67, so the tolerance is ≈ 2.5; async
/// means seen: 5.8 to 6.5.) If async and lockstep outcomes have the same distribution,
/// the difference exceeds 4 standard errors with probability below 1e-3 (t distribution
/// with 23 degrees of freedom, as σ is itself estimated: 6e-4); the lockstep side is
/// fixed by its seeds, so only the async runs' timing can vary. A broken async loop does
/// not hide in it: robots that never act keep their initial random headings for 15
/// distance units and scatter, far outside.
#[test]
fn async_runs_without_jitter_delay_or_loss_agree_with_lockstep_on_sub_swarms() {
    let dir = scratch("async-vs-lockstep");
    let base = [
        "--robots",
        "12",
        "--steps",
        "150",
        "--algorithm",
        "improved",
        "--follow-heading",
        "bom",
        "--follow-timing",
        "signal",
        "--follow-priority",
        "pair",
        "--lone-turn",
        "uturn",
    ];
    let lockstep: Vec<f64> = (1..=24)
        .map(|seed| {
            let out = dir.join(format!("lockstep-{seed}"));
            let s = seed.to_string();
            let mut a = vec![
                "run",
                "--transport",
                "inproc",
                "--seed",
                &s,
                "--out",
                out.to_str().unwrap(),
            ];
            a.extend_from_slice(&base);
            assert!(run(&a).status.success());
            final_subswarms(&out)
        })
        .collect();
    let mut asynchronous = Vec::new();
    for chunk in [[1, 2, 3], [4, 5, 6]] {
        let mut running: Vec<(Running, std::path::PathBuf)> = chunk
            .iter()
            .map(|seed| {
                let out = dir.join(format!("async-{seed}"));
                let s = seed.to_string();
                let mut a = vec![
                    "run",
                    "--timing",
                    "async",
                    "--jitter",
                    "0",
                    "--radio-delay",
                    "0",
                    "--radio-loss",
                    "0",
                    "--seed",
                    &s,
                    "--out",
                    out.to_str().unwrap(),
                ];
                a.extend_from_slice(&base);
                (Running::start(&a), out)
            })
            .collect();
        for (r, out) in running.iter_mut() {
            assert!(r.wait().success(), "async run {}", out.display());
            assert_one_row_per_tick(out, 151);
            assert_eq!(summary(out)["reason"], "completed");
            asynchronous.push(final_subswarms(out));
        }
    }
    let (ml, ma) = (mean(&lockstep), mean(&asynchronous));
    let sd = sample_sd(&lockstep);
    let tolerance =
        4.0 * sd * (1.0 / asynchronous.len() as f64 + 1.0 / lockstep.len() as f64).sqrt();
    eprintln!("lockstep {lockstep:?} mean {ml:.2} sd {sd:.2}; async {asynchronous:?} mean {ma:.2}; tolerance {tolerance:.2}");
    assert!(
        sd > 0.0,
        "the lockstep seeds should differ, or the comparison means nothing"
    );
    assert!(
        (ma - ml).abs() <= tolerance,
        "async mean {ma:.2} vs lockstep mean {ml:.2}: more than {tolerance:.2} apart"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// A fixed radio delay adds itself to the age of information and to the loop latency.
///
/// Two async runs differ only by `--radio-delay 100`. Hard bound: a robot can only act on
/// a frame 100 ms after it was sensed, so once every robot acts on delayed frames the
/// median age is at least 100 ms at every tick. Soft bound: the medians over the run of
/// the per-tick medians differ by at least the delay less 30 ms (1.5 control periods:
/// each run's own median age is about one physics period plus the wait for the robot's
/// next control instant, the same on average in both runs) and at most 250 ms: CPU
/// contention on a loaded machine (measured: +152 ms in a parallel CI run) only adds age.
#[test]
fn radio_delay_shows_up_in_the_age_of_information_by_the_amount_added() {
    let dir = scratch("delay");
    let common = [
        "run",
        "--timing",
        "async",
        "--robots",
        "8",
        "--steps",
        "150",
        "--seed",
        "3",
        "--physics-hz",
        "50",
        "--sense-hz",
        "50",
        "--control-hz",
        "50",
    ];
    let mut runs = Vec::new();
    for delay in ["0", "100"] {
        let out = dir.join(format!("d{delay}"));
        let mut a = common.to_vec();
        a.extend_from_slice(&["--radio-delay", delay, "--out", out.to_str().unwrap()]);
        runs.push((Running::start(&a), out));
    }
    for (r, out) in runs.iter_mut() {
        assert!(r.wait().success());
        assert_one_row_per_tick(out, 151);
    }
    let (plain, slow) = (&runs[0].1, &runs[1].1);
    let settled = |dir: &Path, name: &str| column(dir, name)[20..].to_vec();
    let aoi_plain = settled(plain, "aoi_p50_us");
    let aoi_slow = settled(slow, "aoi_p50_us");
    let lowest = aoi_slow.iter().cloned().fold(f64::INFINITY, f64::min);
    assert!(
        lowest >= 100_000.0,
        "with 100 ms of delay no median age can be below 100 ms: {lowest} µs"
    );
    let added = median(&aoi_slow) - median(&aoi_plain);
    eprintln!(
        "AoI p50: {} µs without, {} µs with 100 ms of delay",
        median(&aoi_plain),
        median(&aoi_slow)
    );
    // At least the 100 ms added (less 30 ms of measurement slack); on a loaded 2-core
    // CI machine robots also lag, which can only add age, so the upper bound is generous.
    assert!(
        (70_000.0..=250_000.0).contains(&added),
        "the delay added {added} µs to the age of information"
    );
    let lat = median(&settled(slow, "latency_p50_us")) - median(&settled(plain, "latency_p50_us"));
    assert!(
        (70_000.0..=250_000.0).contains(&lat),
        "the delay added {lat} µs to the loop latency"
    );
    assert!(
        column(plain, "dropped_frames")
            .iter()
            .chain(column(slow, "dropped_frames").iter())
            .all(|&d| d == 0.0),
        "no loss asked, none counted"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Radio loss drops close to `loss × messages` of the frames and of the broadcasts.
///
/// 12 robots × 200 physics steps with sense rate = physics rate is 2400 frames; at loss
/// 0.3 the fraction dropped has a binomial standard deviation of 0.0094, and the ± 0.05
/// asked is over 5 of them (about 1700 broadcasts: 4.5 of them). The draws are seeded per
/// (tick, robot, message), so for frames the count is the same every time.
#[test]
fn radio_loss_shows_up_in_the_dropped_counts() {
    let dir = scratch("loss");
    let out = dir.join("r");
    let log = run_logged(&[
        "run",
        "--timing",
        "async",
        "--robots",
        "12",
        "--steps",
        "200",
        "--seed",
        "5",
        "--radio-loss",
        "0.3",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_one_row_per_tick(&out, 201);
    let (sent, dropped) = (total(&log, "frames_sent"), total(&log, "frames_dropped"));
    let (b_sent, b_dropped) = (
        total(&log, "broadcasts_sent"),
        total(&log, "broadcasts_dropped"),
    );
    let csv_frames: f64 = column(&out, "dropped_frames").iter().sum();
    let csv_broadcasts: f64 = column(&out, "dropped_broadcasts").iter().sum();
    assert_eq!(
        csv_frames, dropped,
        "metrics.csv counts every frame the medium dropped"
    );
    assert_eq!(csv_broadcasts, b_dropped, "and every broadcast");
    assert!(
        sent + dropped >= 12.0 * 190.0,
        "about one frame per robot per step: {sent} + {dropped}"
    );
    let f = dropped / (sent + dropped);
    let b = b_dropped / b_sent;
    eprintln!(
        "frames {dropped}/{} dropped ({f:.3}), broadcasts {b_dropped}/{b_sent} ({b:.3})",
        sent + dropped
    );
    assert!((f - 0.3).abs() < 0.05, "frame loss {f}");
    assert!(
        b_sent > 1000.0 && (b - 0.3).abs() < 0.05,
        "broadcast loss {b} of {b_sent}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn async_runs_with_port_workers_forward_the_medium_s_frames_and_every_robot_answers() {
    // In lockstep port workers sense from the world the medium hands them; in async the
    // channel model delays frames, so the medium senses and the workers forward them.
    let dir = scratch("async-ports");
    let out = dir.join("r");
    let log = run_logged(&[
        "run",
        "--timing",
        "async",
        "--robots",
        "70",
        "--robots-per-port-worker",
        "64",
        "--steps",
        "150",
        "--seed",
        "6",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_one_row_per_tick(&out, 151);
    let (frames, broadcasts) = (total(&log, "frames_sent"), total(&log, "broadcasts_sent"));
    assert!(
        frames >= 70.0 * 140.0,
        "about one frame per robot per step: {frames}"
    );
    assert!(
        broadcasts >= 70.0 * 100.0,
        "the robots of both workers answered: {broadcasts}"
    );
    assert!(
        column(&out, "distance").last().copied().unwrap_or(0.0) > 0.0,
        "the swarm moved"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Starts an async run of 10 robots, pauses robot 3 with SIGSTOP for `pause` once the run
/// is under way, resumes it, waits for the end. Returns the folder and the rows recorded
/// when the pause began and ended.
fn paused_run(
    name: &str,
    pause: Duration,
    liveness_ms: &str,
) -> (std::path::PathBuf, usize, usize) {
    let dir = scratch(name);
    let out = dir.join("r");
    let mut sup = Running::start(&[
        "run",
        "--timing",
        "async",
        "--robots",
        "10",
        "--steps",
        "350",
        "--seed",
        "2",
        "--liveness-ms",
        liveness_ms,
        "--out",
        out.to_str().unwrap(),
    ]);
    let metrics = out.join("metrics.csv");
    sup.wait_for_fleet(10);
    sup.wait_for_rows(50);
    let pid = robot_pids(sup.pid())[&3];
    signal_pid(pid, Signal::SIGSTOP);
    let from = rows_so_far(&metrics);
    std::thread::sleep(pause);
    let to = rows_so_far(&metrics);
    signal_pid(pid, Signal::SIGCONT);
    assert!(sup.wait().success(), "the run completes");
    assert_one_row_per_tick(&out, 351);
    assert!(
        to + 20 < 351,
        "the pause ended well before the run did (rows {from}..{to})"
    );
    (out, from, to)
}

/// A robot paused for less than the liveness limit shows a rising age of information and
/// is not declared dead.
///
/// At 10 robots the 99th percentile is the largest age: the paused robot's, which grows
/// with the pause (1.5 s here, the limit 5 s). Before the pause and after it the ages are
/// about a physics period.
#[test]
fn a_paused_robot_ages_but_is_not_declared_dead_within_the_liveness_limit() {
    let (out, from, to) = paused_run("async-pause", Duration::from_millis(1500), "5000");
    let alive = column(&out, "alive");
    assert!(
        alive.iter().all(|&a| a == 10.0),
        "a robot paused for less than the limit stays alive"
    );
    let p99 = column(&out, "aoi_p99_us");
    let before = median(&p99[20..from.saturating_sub(2).max(21)]);
    let during = p99[from..(to + 10).min(p99.len())]
        .iter()
        .cloned()
        .fold(0.0, f64::max);
    let after = median(&p99[p99.len() - 40..]);
    eprintln!("AoI p99: {before} µs before, up to {during} µs while paused (rows {from}..{to}), {after} µs at the end");
    assert!(
        during >= 1_000_000.0,
        "a 1.5 s pause should age the paused robot's information past 1 s: {during} µs"
    );
    assert!(during > 3.0 * before, "the age rose: {before} → {during}");
    assert!(
        after < during / 2.0,
        "and fell back once the robot answered again: {after}"
    );
    let _ = std::fs::remove_dir_all(out.parent().unwrap());
}

/// A robot paused for longer than the liveness limit is declared dead, not before the
/// limit has passed.
///
/// The limit is 1000 ms = 50 physics steps at 50 Hz. The medium's tick when the pause
/// began is at least the rows recorded then minus one, so the death cannot be recorded
/// before row `from + 48`; 40 is asked, leaving slack for a late physics step.
#[test]
fn a_robot_paused_past_the_liveness_limit_is_declared_dead() {
    let (out, from, _) = paused_run("async-pause-dead", Duration::from_millis(2500), "1000");
    let alive = column(&out, "alive");
    assert!(
        alive[..from].iter().all(|&a| a == 10.0),
        "nobody dies before the pause"
    );
    let died = alive
        .iter()
        .position(|&a| a < 10.0)
        .expect("the paused robot is declared dead");
    assert!(
        died >= from + 40,
        "declared dead at row {died}, the pause began at row {from}: before the 1 s limit"
    );
    assert_eq!(
        *alive.last().unwrap(),
        9.0,
        "it stays dead after it resumes (only a hello revives a robot)"
    );
    let events = csv_rows(&out.join("events.csv"));
    assert!(
        events.iter().any(|r| &r[2] == "3" && &r[3] == "death"),
        "the death is logged"
    );
    let _ = std::fs::remove_dir_all(out.parent().unwrap());
}

/// An async fleet at a low control rate sleeps: 50 robots at 10 Hz sensing and control
/// use well under one core.
///
/// The robots' CPU time (utime + stime from /proc) is sampled over 3 s of the run; the
/// bound is 0.5 core-seconds per wall second. Measured while writing this test (debug
/// build, improved controller): about 0.14. A busy-waiting robot alone would use a whole
/// core.
#[test]
fn an_idle_async_fleet_of_fifty_robots_uses_well_under_one_core() {
    let dir = scratch("async-cpu");
    let out = dir.join("r");
    let mut sup = Running::start(&[
        "run",
        "--timing",
        "async",
        "--robots",
        "50",
        "--steps",
        "1000000",
        "--sense-hz",
        "10",
        "--control-hz",
        "10",
        "--out",
        out.to_str().unwrap(),
    ]);
    sup.wait_for_fleet(50);
    sup.wait_for_rows(25);
    let pids: Vec<u32> = robot_pids(sup.pid()).into_values().collect();
    let total = || pids.iter().map(|&p| cpu_ticks(p)).sum::<u64>();
    let (c0, t0) = (total(), Instant::now());
    std::thread::sleep(Duration::from_secs(3));
    let (c1, wall) = (total(), t0.elapsed().as_secs_f64());
    // /proc/PID/stat counts in USER_HZ, which is 100 on Linux whatever the kernel's HZ.
    let hz = 100.0;
    let cores = (c1 - c0) as f64 / hz / wall;
    eprintln!("50 async robots used {cores:.3} cores over {wall:.1} s");
    assert_eq!(
        robot_pids(sup.pid()).len(),
        50,
        "every robot was alive throughout"
    );
    sup.stop(Signal::SIGTERM);
    assert!(cores < 0.5, "the idle fleet used {cores:.3} cores");
    let _ = std::fs::remove_dir_all(&dir);
}

/// `supervisor study timing` writes one row per run, each run's folder, and the plots.
#[test]
fn a_timing_study_writes_its_table_runs_and_plots() {
    let dir = scratch("study");
    let out = dir.join("s");
    let o = run(&[
        "study",
        "timing",
        "--parameter",
        "delay",
        "--values",
        "0,40",
        "--repetitions",
        "1",
        "--robots",
        "6",
        "--steps",
        "60",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rows = csv_rows(&out.join("study.csv"));
    assert_eq!(rows.len(), 2);
    let mut r = csv::Reader::from_path(out.join("study.csv")).unwrap();
    let h: Vec<String> = r.headers().unwrap().iter().map(String::from).collect();
    let col = |name: &str| {
        h.iter()
            .position(|c| c == name)
            .unwrap_or_else(|| panic!("no column {name}"))
    };
    for (row, value) in rows.iter().zip(["0", "40"]) {
        assert_eq!(&row[col("parameter")], "delay");
        assert_eq!(&row[col("value")], value);
        assert_eq!(&row[col("reason")], "completed");
        assert_eq!(&row[col("final_tick")], "60");
        assert_eq!(&row[col("radio_delay")], format!("{value}+0"));
        assert!(out.join(&row[col("dir")]).join("metrics.csv").is_file());
    }
    let aoi = |i: usize| rows[i][col("aoi_p50_us")].parse::<f64>().unwrap();
    assert!(
        aoi(1) >= 40_000.0 && aoi(1) > aoi(0),
        "the delayed run reports the older information"
    );
    for stem in [
        "subswarms_vs_delay",
        "connected_vs_delay",
        "speed_vs_delay",
        "aoi_vs_delay",
    ] {
        for ext in ["svg", "png"] {
            let f = out.join("plots").join(format!("{stem}.{ext}"));
            assert!(
                std::fs::metadata(&f).is_ok_and(|m| m.len() > 1000),
                "{} missing or empty",
                f.display()
            );
        }
    }
    let bad = run(&[
        "study",
        "timing",
        "--parameter",
        "jitter",
        "--values",
        "0,2",
        "--out",
        dir.join("bad").to_str().unwrap(),
    ]);
    assert_eq!(
        bad.status.code(),
        Some(2),
        "a jitter of 200 % is refused before anything starts"
    );
    assert!(!dir.join("bad").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_printed_summary_says_async_defines_its_metrics_and_ends_with_the_folder() {
    let dir = scratch("async-summary-line");
    let out = dir.join("r");
    let o = run(&[
        "run",
        "--timing",
        "async",
        "--robots",
        "4",
        "--steps",
        "20",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success());
    let text = String::from_utf8_lossy(&o.stdout);
    let first = text.lines().next().unwrap_or("");
    assert!(first.contains("over iceoryx2 (async)"), "{text}");
    for term in ["connected:", "sub-swarms:", "distance:"] {
        assert!(
            text.lines().any(|l| l.trim_start().starts_with(term)),
            "{term} is not defined: {text}"
        );
    }
    assert!(
        text.trim_end().ends_with(out.to_str().unwrap()),
        "the summary ends with the results folder: {text}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
