//! Robots on other machines: host agents in network namespaces (see `netns`), reached
//! over Zenoh QUIC (TLS certificates) on veth links.

use crate::common::{
    assert_nothing_left, csv_rows, eventually, poses_of_run, run, scratch, summary, Running,
};
use crate::netns::{keys, Machine};
use std::time::Duration;

fn out_of(dir: &std::path::Path, name: &str) -> std::path::PathBuf {
    dir.join(name)
}

#[test]
fn forty_robots_split_twenty_and_twenty_give_the_poses_of_one_host_and_of_inproc() {
    let dir = scratch("hosts-lockstep");
    let key = keys(&dir, &["b", "c"]);
    let mut b = Machine::new("b", &dir);
    b.start_agent(&key, None);
    for algorithm in ["improved", "alpha"] {
        let common = ["--robots", "40", "--steps", "60", "--algorithm", algorithm];
        let host = b.host_flag(20);
        let mut split: Vec<&str> = common.to_vec();
        split.extend(["--host", &host, "--keys", key.to_str().unwrap()]);
        let two = poses_of_run(
            &split,
            "iceoryx2",
            &out_of(&dir, &format!("two-{algorithm}")),
        );
        let one = poses_of_run(
            &common,
            "iceoryx2",
            &out_of(&dir, &format!("one-{algorithm}")),
        );
        let inproc = poses_of_run(&common, "inproc", &out_of(&dir, &format!("in-{algorithm}")));
        assert!(two.len() > 1000, "poses.csv too short");
        assert!(two == one, "{algorithm}: two hosts differ from one");
        assert!(two == inproc, "{algorithm}: two hosts differ from inproc");
        let s = summary(&out_of(&dir, &format!("two-{algorithm}")));
        let hosts = s["hosts"].as_array().expect("summary names the hosts");
        assert_eq!(hosts.len(), 1);
        assert_eq!(hosts[0]["name"], "b");
        let ids: Vec<u64> = hosts[0]["robots"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap())
            .collect();
        assert_eq!(ids, (20..40).collect::<Vec<u64>>());
        assert!(b.log_text().contains("started robots [20, 21,"));
    }
    // A kill on each side on one tick: the remote robot dies on the tick the local one
    // does (the bridge drops its stand-in at the order, not when the host reports back),
    // so the poses are still one host's.
    let kill = ["--robots", "40", "--steps", "60", "--kill", "3,30@20"];
    let host = b.host_flag(20);
    let mut split: Vec<&str> = kill.to_vec();
    split.extend(["--host", &host, "--keys", key.to_str().unwrap()]);
    let two = poses_of_run(&split, "iceoryx2", &out_of(&dir, "two-kill"));
    let one = poses_of_run(&kill, "iceoryx2", &out_of(&dir, "one-kill"));
    assert!(two == one, "a kill on two hosts differs from one host's");
    let deaths: Vec<(String, String)> = csv_rows(&out_of(&dir, "two-kill").join("events.csv"))
        .iter()
        .filter(|e| &e[3] == "death")
        .map(|e| (e[0].to_string(), e[2].to_string()))
        .collect();
    assert_eq!(
        deaths,
        [("21".into(), "3".into()), ("21".into(), "30".into())],
        "both deaths on the tick after the kill"
    );
    b.assert_nothing_left();
}

#[test]
fn remote_deaths_are_detected_and_a_lost_host_loses_only_its_robots() {
    let dir = scratch("hosts-faults");
    let key = keys(&dir, &["b", "c"]);
    let mut b = Machine::new("b", &dir);
    let mut c = Machine::new("c", &dir);
    b.start_agent(&key, None);
    c.start_agent(&key, None);
    let (hb, hc) = (b.host_flag(4), c.host_flag(4));
    let out = out_of(&dir, "faults");
    let mut r = Running::start(&[
        "run",
        "--robots",
        "12",
        "--steps",
        "300",
        "--tick-period-ms",
        "20",
        "--deadline-ms",
        "3000",
        "--host",
        &hb,
        "--host",
        &hc,
        "--kill",
        "9@5",
        "--keys",
        key.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    eventually(
        "both hosts run their robots",
        Duration::from_secs(30),
        || b.robots().len() == 4 && c.robots().len() == 4,
    );
    // As here, a host forks robots with a Rust controller from its fork server.
    for p in b.robots().into_iter().chain(c.robots()) {
        assert!(
            crate::common::forked_robot_id(p).is_some_and(|id| (4..12).contains(&id)),
            "host robot {p} was not forked from the host's fork server"
        );
    }
    let rows = || crate::common::rows_so_far(&out.join("metrics.csv"));
    eventually("the run is going", Duration::from_secs(30), || rows() > 20);
    // A robot on b killed from outside.
    let victim = b.robots()[0];
    crate::common::signal_pid(victim, nix::sys::signal::Signal::SIGKILL);
    eventually("b's robot is dead", Duration::from_secs(10), || {
        csv_rows(&out.join("events.csv"))
            .iter()
            .any(|e| &e[3] == "death" && &e[4] == "external" && &e[5] == "b")
    });
    // c's agent killed: c's robots still alive (9 was killed by the schedule) dead, cause
    // host-lost; the run goes on.
    let c_agent = c.agent_pid();
    c.kill_agent();
    eventually("c's robots are dead", Duration::from_secs(10), || {
        csv_rows(&out.join("events.csv"))
            .iter()
            .filter(|e| &e[3] == "death" && &e[4] == "host-lost" && &e[5] == "c")
            .count()
            == 3
    });
    let st = r.wait();
    assert!(st.success(), "{st}");
    let s = summary(&out);
    assert_eq!(s["reason"], "completed");
    crate::common::assert_one_row_per_tick(&out, 301);
    let f = &s["final"];
    // Robots 0..4 here, 4..8 on b, 8..12 on c: 9 killed by the schedule, one of b's
    // from outside, the other three of c's with their host.
    assert_eq!(f["alive"], 12 - 1 - 1 - 3);
    let events = csv_rows(&out.join("events.csv"));
    let kill = events
        .iter()
        .find(|e| &e[3] == "kill")
        .expect("the scheduled kill");
    assert_eq!(&kill[2], "9");
    assert_eq!(&kill[5], "c");
    assert_nothing_left(r.pid());
    b.assert_nothing_left();
    eventually(
        "c's robots died with their agent",
        Duration::from_secs(10),
        || crate::common::children_of_run(c_agent).is_empty(),
    );

    // A link cut: b's robots are lost; when the run ends, b ends its part on its own.
    let out2 = out_of(&dir, "link");
    let mut r = Running::start(&[
        "run",
        "--robots",
        "8",
        "--steps",
        "200",
        "--tick-period-ms",
        "20",
        "--deadline-ms",
        "3000",
        "--host",
        &hb,
        "--keys",
        key.to_str().unwrap(),
        "--out",
        out2.to_str().unwrap(),
    ]);
    eventually("b runs its robots", Duration::from_secs(30), || {
        b.robots().len() == 4
    });
    eventually("the run is going", Duration::from_secs(30), || {
        crate::common::rows_so_far(&out2.join("metrics.csv")) > 10
    });
    b.link(false);
    eventually("b's robots are dead", Duration::from_secs(10), || {
        csv_rows(&out2.join("events.csv"))
            .iter()
            .filter(|e| &e[4] == "host-lost" && &e[5] == "b")
            .count()
            == 4
    });
    let st = r.wait();
    assert!(st.success(), "{st}");
    crate::common::assert_one_row_per_tick(&out2, 201);
    assert_eq!(summary(&out2)["hosts"][0]["lost"], true);
    assert_nothing_left(r.pid());
    b.assert_nothing_left();

    // The link back, and c's agent again: both serve a later run.
    b.link(true);
    c.start_agent(&key, None);
    let out3 = out_of(&dir, "again");
    let o = run(&[
        "run",
        "--robots",
        "12",
        "--steps",
        "20",
        "--host",
        &hb,
        "--host",
        &hc,
        "--keys",
        key.to_str().unwrap(),
        "--out",
        out3.to_str().unwrap(),
    ]);
    assert!(o.status.success());
    assert_eq!(summary(&out3)["final"]["alive"], 12);
    b.assert_nothing_left();
    c.assert_nothing_left();
}

/// The median of a column of `metrics.csv` over ticks where it is above zero.
fn median_of(dir: &std::path::Path, column: &str) -> f64 {
    let mut r = csv::Reader::from_path(dir.join("metrics.csv")).unwrap();
    let at = r
        .headers()
        .unwrap()
        .iter()
        .position(|h| h == column)
        .unwrap();
    let mut v: Vec<f64> = r
        .records()
        .map(|x| x.unwrap()[at].parse::<f64>().unwrap())
        .filter(|&x| x > 0.0)
        .collect();
    assert!(
        v.len() > 50,
        "{column}: only {} ticks with a value",
        v.len()
    );
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

#[test]
fn async_over_a_delayed_link_measures_the_delay_and_the_hosts_clock_offset() {
    let dir = scratch("hosts-async");
    let key = keys(&dir, &["b", "c"]);
    // Two hosts whose clocks are 5 s ahead of ours, each reached through a relay on its
    // link: b's adds nothing, c's delays what c sends by 20 ms ± 1 ms (2 ms, measured alone,
    // rose the median by 1.87 ms, but under a loaded 2-vCPU CI machine the noise of
    // either run's median is a few ms). The same extra hop on
    // both, and both runs at once, so the hop's own cost and the load hit both alike.
    let mut b = Machine::new("b", &dir);
    let mut c = Machine::new("c", &dir);
    b.start_agent(&key, Some(5));
    c.start_agent(&key, Some(5));
    let to = |m: &Machine| format!("{}:{}", m.addr, crate::netns::PORT);
    let relay_b = crate::netns::DelayRelay::start(&to(&b), 0, 0);
    let relay_c = crate::netns::DelayRelay::start(&to(&c), 20_000, 1000);
    let direct = format!("b={}:8", relay_b.endpoint);
    let delayed_host = format!("c={}:8", relay_c.endpoint);
    let start = |name: &str, host: &str| {
        let out = out_of(&dir, name);
        // Every robot remote; physics at 1 kHz: an action late by the delay lands at most
        // 1 ms later than that (at 50 Hz it would lose a whole 20 ms step).
        let r = Running::start(&[
            "run",
            "--robots",
            "8",
            "--steps",
            "3000",
            "--timing",
            "async",
            "--physics-hz",
            "1000",
            "--sense-hz",
            "500",
            "--host",
            host,
            "--keys",
            key.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        (r, out)
    };
    let (mut rp, plain) = start("plain", &direct);
    let (mut rd, delayed) = start("delayed", &delayed_host);
    for r in [&mut rp, &mut rd] {
        let st = r.wait();
        assert!(st.success(), "{st}");
    }
    for out in [&plain, &delayed] {
        assert_eq!(summary(out)["reason"], "completed");
        let h = &summary(out)["hosts"][0];
        // A link that drops and comes back at once (Zenoh's TLS link does, under load)
        // loses no host.
        assert_eq!(h["lost"], false, "host lost: {h}");
        assert!(h["link_drops"].is_u64(), "no link_drops in {h}");
        let off = h["clock_offset_ns"].as_i64().unwrap();
        let unc = h["clock_uncertainty_ns"].as_i64().unwrap();
        // The estimate's bound holds by construction; 5 s ± what a ping round trip allows.
        assert!(
            (off - 5_000_000_000).abs() <= unc + 1_000,
            "offset {off} ± {unc}"
        );
        assert!(unc < 20_000_000, "uncertainty {unc} ns");
    }
    // Each applied action came back through its relay; c's held it longer by `held`
    // (20 ms median). Tolerance -5 / +8 ms: the physics step (1 ms), the load's noise on
    // each median, and what the relays cannot see of their own delay (the time a chunk
    // waits to be read), which grows with the load.
    let held = relay_c.median_held_us() - relay_b.median_held_us();
    let (before, after) = (
        median_of(&plain, "aoi_p50_us"),
        median_of(&delayed, "aoi_p50_us"),
    );
    let rise = after - before;
    assert!(
        (held - 5000.0..=held + 8000.0).contains(&rise),
        "median age of information rose {rise} µs ({before} → {after}); c's relay held {held} µs more"
    );
    assert!(
        (19_000.0..=24_000.0).contains(&held),
        "the relay held {held} µs"
    );
    b.assert_nothing_left();
    c.assert_nothing_left();
}

#[test]
fn remote_robots_obey_pause_resume_kill_and_respawn_orders() {
    let dir = scratch("hosts-orders");
    let key = keys(&dir, &["b", "c"]);
    let mut b = Machine::new("b", &dir);
    b.start_agent(&key, None);
    let host = b.host_flag(4);
    let out = out_of(&dir, "orders");
    // Robots 4..8 on b: 5 paused, 6 killed and respawned.
    let o = run(&[
        "run",
        "--robots",
        "8",
        "--steps",
        "80",
        "--deadline-ms",
        "100",
        "--pause",
        "5@10+20",
        "--kill",
        "6@15",
        "--respawn-after",
        "10",
        "--host",
        &host,
        "--keys",
        key.to_str().unwrap(),
        "--record",
        dir.join("orders.swarm").to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success());
    let s = summary(&out);
    assert_eq!(s["reason"], "completed");
    assert_eq!(s["final"]["alive"], 8, "the respawned robot is back");
    // Its replay names the same hosts: in events.csv and in summary.json.
    let replayed = out_of(&dir, "orders-replayed");
    let o = run(&[
        "replay",
        dir.join("orders.swarm").to_str().unwrap(),
        "--out",
        replayed.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(
        std::fs::read_to_string(out.join("events.csv")).unwrap(),
        std::fs::read_to_string(replayed.join("events.csv")).unwrap(),
        "events.csv of the replay"
    );
    assert_eq!(summary(&replayed), s, "summary.json of the replay");
    let events = csv_rows(&out.join("events.csv"));
    let seen = |kind: &str, robot: &str| {
        events
            .iter()
            .any(|e| &e[3] == kind && &e[2] == robot && &e[5] == "b")
    };
    for (kind, robot) in [
        ("pause", "5"),
        ("resume", "5"),
        ("kill", "6"),
        ("death", "6"),
        ("respawn", "6"),
    ] {
        assert!(
            seen(kind, robot),
            "no {kind} of robot {robot} on b: {events:?}"
        );
    }
    assert!(
        s["deadline_misses"].as_u64().unwrap() >= 15,
        "the paused remote robot missed its ticks"
    );
    b.assert_nothing_left();

    // An agent stopped (SIGTERM) mid-run ends its part: its robots gone, the run goes on.
    let out = out_of(&dir, "stopped");
    let mut r = Running::start(&[
        "run",
        "--robots",
        "8",
        "--steps",
        "300",
        "--tick-period-ms",
        "10",
        "--host",
        &host,
        "--keys",
        key.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    eventually("b runs its robots", Duration::from_secs(30), || {
        b.robots().len() == 4
    });
    // Once ticking: a run whose robots never all said hello does not start.
    eventually("the run is going", Duration::from_secs(30), || {
        crate::common::rows_so_far(&out.join("metrics.csv")) > 10
    });
    let agent = b.agent_pid();
    b.stop_agent();
    assert!(
        crate::common::children_of_run(agent).is_empty(),
        "robots left by the agent"
    );
    assert!(b.log_text().contains("stopped; ending run"));
    let st = r.wait();
    assert!(st.success(), "{st}");
    let events = csv_rows(&out.join("events.csv"));
    assert_eq!(
        events
            .iter()
            .filter(|e| &e[4] == "host-lost" && &e[5] == "b")
            .count(),
        4
    );
    assert_nothing_left(r.pid());
}

/// The names of process `pid`'s threads that Zenoh's runtimes made (`app-0`, `rx-1`, …).
fn zenoh_threads(pid: u32) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(format!("/proc/{pid}/task"))
        .unwrap()
        .flatten()
        .filter_map(|t| std::fs::read_to_string(t.path().join("comm")).ok())
        .map(|c| c.trim().to_string())
        .filter(|c| {
            c.split_once('-').is_some_and(|(rt, k)| {
                ["app", "acc", "tx", "rx", "net"].contains(&rt) && k.parse::<u32>().is_ok()
            })
        })
        .collect();
    names.sort();
    names
}

#[test]
fn zenoh_runs_on_one_runtime_unless_the_user_chose_its_runtimes() {
    let dir = scratch("hosts-runtime");
    let key = keys(&dir, &["b", "c"]);
    let mut b = Machine::new("b", &dir);
    b.start_agent(&key, None);
    let mut c = Machine::new("c", &dir);
    // Zenoh's own defaults, chosen by the user: a runtime per role again.
    c.env
        .push(("ZENOH_RUNTIME".into(), "(app: (worker_threads: 1))".into()));
    c.start_agent(&key, None);
    let one = zenoh_threads(b.agent_pid());
    assert!(
        !one.is_empty() && one.iter().all(|t| t.starts_with("app-")),
        "the agent's Zenoh threads should all be the application runtime's: {one:?}"
    );
    let own = zenoh_threads(c.agent_pid());
    assert!(
        own.iter().any(|t| t.starts_with("acc-")),
        "with the user's ZENOH_RUNTIME the listener runs on Zenoh's acceptor runtime: {own:?}"
    );
    // And the one runtime carries a run.
    let host = b.host_flag(4);
    let out = out_of(&dir, "run");
    let r = run(&[
        "run",
        "--robots",
        "8",
        "--steps",
        "30",
        "--host",
        &host,
        "--keys",
        key.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert_eq!(summary(&out)["reason"], "completed");
}

/// The CPU wake-up latency target in force now, µs.
fn cpu_latency_now() -> i32 {
    let b = std::fs::read("/dev/cpu_dma_latency").expect("reading /dev/cpu_dma_latency");
    i32::from_ne_bytes(b[..4].try_into().unwrap())
}

/// Whether process `pid` has `/dev/cpu_dma_latency` open.
fn holds_cpu_latency(pid: u32) -> bool {
    std::fs::read_dir(format!("/proc/{pid}/fd"))
        .map(|fds| {
            fds.flatten().any(|f| {
                std::fs::read_link(f.path())
                    .is_ok_and(|t| t == std::path::Path::new("/dev/cpu_dma_latency"))
            })
        })
        .unwrap_or(false)
}

#[test]
fn a_cpu_latency_target_is_held_here_and_on_the_host_while_the_run_lasts_and_changes_no_pose() {
    let dir = scratch("hosts-cpu-latency");
    let key = keys(&dir, &["b"]);
    let mut b = Machine::new("b", &dir);
    b.start_agent(&key, None);
    let before = cpu_latency_now();
    assert_ne!(
        before, 0,
        "something else holds the target at 0: ours cannot be told"
    );
    // Without write access to the device: bad input, exit 2, nothing written.
    let denied = out_of(&dir, "denied");
    let o = std::process::Command::new("setpriv")
        .args(["--reuid", "65534", "--regid", "65534", "--clear-groups"])
        .arg(crate::common::bin_dir().join("supervisor"))
        .args([
            "run",
            "--robots",
            "4",
            "--steps",
            "3",
            "--cpu-latency-us",
            "0",
            "--out",
        ])
        .arg(&denied)
        .output()
        .expect("running setpriv (util-linux)");
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("--cpu-latency-us") && err.contains("/dev/cpu_dma_latency"),
        "{err}"
    );
    assert!(!denied.exists(), "a refused run wrote its folder");
    let host = b.host_flag(4);
    let out = out_of(&dir, "held");
    let mut r = Running::start(&[
        "run",
        "--robots",
        "8",
        "--steps",
        "1000000",
        "--tick-period-ms",
        "5",
        "--cpu-latency-us",
        "0",
        "--host",
        &host,
        "--keys",
        key.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    eventually(
        "the target is 0, held here and on b",
        Duration::from_secs(30),
        || cpu_latency_now() == 0 && holds_cpu_latency(r.pid()) && holds_cpu_latency(b.agent_pid()),
    );
    r.stop(nix::sys::signal::Signal::SIGTERM);
    eventually(
        "the target is given back when the run ends",
        Duration::from_secs(20),
        || cpu_latency_now() == before && !holds_cpu_latency(b.agent_pid()),
    );
    // Timing only: a lockstep run's poses are one host's without it.
    let common = ["--robots", "16", "--steps", "60"];
    let mut split: Vec<&str> = common.to_vec();
    split.extend([
        "--cpu-latency-us",
        "0",
        "--host",
        &host,
        "--keys",
        key.to_str().unwrap(),
    ]);
    let held = poses_of_run(&split, "iceoryx2", &out_of(&dir, "held-poses"));
    let plain = poses_of_run(&common, "iceoryx2", &out_of(&dir, "plain-poses"));
    assert!(held.len() > 500, "poses.csv too short");
    assert!(held == plain, "holding the target changed the poses");
}
