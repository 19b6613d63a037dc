//! `supervisor verify` of faulted and two-host lockstep runs: a rerun of the recorded
//! scenario (its faults, link models and hosts) is the same world tick by tick, and a
//! difference planted in a copy is found.

use crate::common::{run, scratch};
use crate::netns::{keys, Machine};
use std::path::Path;

/// `supervisor verify REC`: (exit code, stdout).
fn verify(rec: &Path) -> (Option<i32>, String) {
    let o = run(&["verify", rec.to_str().unwrap()]);
    (o.status.code(), String::from_utf8_lossy(&o.stdout).into())
}

/// A copy of `rec` at `to` with robot `robot` moved by a nanometre at `tick`.
pub fn planted(rec: &Path, to: &Path, tick: u64, robot: usize) {
    use supervisor::observe::record::{Item, Reader, Recording};
    use supervisor::observe::sink::TickSink;
    let mut r = Reader::open(rec).unwrap().unwrap();
    let mut w = Recording::create(to, r.scenario()).unwrap();
    while let Some(item) = r.next_item().unwrap() {
        if let Item::Tick(mut t) = item {
            if t.header.tick == tick {
                t.truth[robot].x += 1e-9;
            }
            w.tick(&t.header, &t.truth).unwrap();
        }
    }
}

/// Runs `supervisor run ARGS --record REC --out OUT` and asserts it completed.
fn recorded(args: &[&str], rec: &Path, out: &Path) {
    let mut a = vec!["run"];
    a.extend_from_slice(args);
    a.extend([
        "--record",
        rec.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(run(&a).status.success(), "{args:?}");
}

#[test]
fn verify_finds_a_faulted_lossy_delayed_iceoryx2_run_identical_and_a_planted_difference() {
    let dir = scratch("verify-faults");
    let cfg = dir.join("faults.toml");
    std::fs::write(
        &cfg,
        r#"
[[faults.schedule]]
kind = "mute"
robots = [0, 3]
at = 10
for = 20

[[faults.schedule]]
kind = "partition"
line = { x = 0.0 }
at = 25
for = 30
"#,
    )
    .unwrap();
    let rec = dir.join("run.swarm");
    recorded(
        &[
            "--transport",
            "iceoryx2",
            "--robots",
            "12",
            "--steps",
            "70",
            "--algorithm",
            "beta",
            "--seed",
            "7",
            "--config",
            cfg.to_str().unwrap(),
            "--kill",
            "5@30",
            "--radio-loss",
            "ge:0.05,0.2,0.02,0.9",
            "--radio-delay",
            "uniform:0,60",
        ],
        &rec,
        &dir.join("run"),
    );
    let events = std::fs::read_to_string(dir.join("run").join("events.csv")).unwrap();
    for kind in [",death", ",mute", ",partition"] {
        assert!(events.contains(kind), "no {kind} in events.csv:\n{events}");
    }
    let (code, said) = verify(&rec);
    assert_eq!(code, Some(0), "{said}");
    assert!(said.contains("identical, 71 ticks"), "{said}");

    let copy = dir.join("planted.swarm");
    planted(&rec, &copy, 40, 4);
    let (code, said) = verify(&copy);
    assert_eq!(code, Some(1), "{said}");
    assert!(
        said.contains("differs at tick 40 (robot 4 first)"),
        "{said}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn verify_reruns_a_two_host_run_across_the_same_hosts_identically() {
    let dir = scratch("verify-hosts");
    let key = keys(&dir, &["b"]);
    let mut b = Machine::new("b", &dir);
    b.start_agent(&key, None);
    let host = b.host_flag(10);
    let rec = dir.join("run.swarm");
    recorded(
        &[
            "--robots",
            "20",
            "--steps",
            "40",
            "--algorithm",
            "beta",
            "--seed",
            "2",
            "--kill",
            "3,15@20",
            "--radio-loss",
            "0.1",
            "--radio-delay",
            "30",
            "--host",
            &host,
            "--keys",
            key.to_str().unwrap(),
        ],
        &rec,
        &dir.join("run"),
    );
    let started = b.log_text().matches("started robots [10,").count();
    assert_eq!(started, 1, "{}", b.log_text());
    // The recording keeps the hosts and the keys folder: the rerun is split again.
    let (code, said) = verify(&rec);
    assert_eq!(code, Some(0), "{said}");
    assert!(said.contains("identical, 41 ticks"), "{said}");
    let started = b.log_text().matches("started robots [10,").count();
    assert_eq!(started, 2, "the rerun did not use host b: {}", b.log_text());
    b.assert_nothing_left();
    let _ = std::fs::remove_dir_all(&dir);
}
