//! `supervisor run --trace`: the merged timeline of real processes, checked structurally
//! (no viewer runs here: Perfetto's UI needs the network). Each check could fail on a
//! wrong trace: an unclosed or overlapping span, a flow that ends before it starts or
//! binds to no slice, a decide outside its sense and act, a track of an untraced robot.

use crate::common::{run, scratch};
use serde_json::Value;
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// Tolerance of a comparison of two µs times written with ns digits.
const EPS: f64 = 5e-4;

/// A track: (pid, tid).
type Track = (u64, u64);
/// A span: start, end (µs), name, tick.
type Span = (f64, f64, String, u64);
/// One end of a flow: its time and track.
type End = Option<(f64, Track)>;

/// What a trace holds, once its structure is checked.
struct Checked {
    /// Robot ids with a track.
    robots: BTreeSet<u32>,
    /// (robot, tick) of every robot whose sense, decide and act of a tick were all found.
    answered: BTreeSet<(u32, u64)>,
    /// Flows by category.
    flows: BTreeMap<String, usize>,
    /// Names of instants.
    instants: BTreeMap<String, usize>,
    /// Names of counters.
    counters: BTreeSet<String>,
    events: Vec<Value>,
}

fn num(e: &Value, k: &str) -> f64 {
    e[k].as_f64().unwrap_or_else(|| panic!("{k} of {e}"))
}

fn track(e: &Value) -> (u64, u64) {
    (e["pid"].as_u64().unwrap(), e["tid"].as_u64().unwrap())
}

/// Parses `path` and checks every structural rule; panics naming the first broken one.
fn check(path: &Path) -> Checked {
    let text = std::fs::read_to_string(path).expect("the trace file");
    let doc: Value = serde_json::from_str(&text).expect("the trace parses as JSON");
    let events = doc["traceEvents"].as_array().expect("traceEvents").clone();
    assert!(!events.is_empty());
    let mut robots = BTreeSet::new();
    let mut spans: BTreeMap<Track, Vec<Span>> = BTreeMap::new();
    let mut flow_ends: BTreeMap<u64, (End, End, String)> = BTreeMap::new();
    let (mut instants, mut counters) = (BTreeMap::new(), BTreeSet::new());
    let mut open: BTreeMap<(u64, u64), i64> = BTreeMap::new();
    for e in &events {
        let ph = e["ph"].as_str().expect("ph");
        match ph {
            "M" => {
                if e["name"] == "thread_name" {
                    if let Some(id) = e["args"]["name"].as_str().unwrap().strip_prefix("robot ") {
                        robots.insert(id.parse::<u32>().unwrap());
                    }
                }
            }
            "X" => {
                let (ts, dur) = (num(e, "ts"), num(e, "dur"));
                assert!(ts >= 0.0 && dur >= 0.0, "a span with a negative time: {e}");
                let tick = e["args"]["tick"].as_u64().expect("a span's tick");
                let name = e["name"].as_str().unwrap().to_string();
                spans
                    .entry(track(e))
                    .or_default()
                    .push((ts, ts + dur, name, tick));
            }
            "B" => *open.entry(track(e)).or_default() += 1,
            "E" => *open.entry(track(e)).or_default() -= 1,
            "s" | "f" => {
                let id = e["id"].as_u64().expect("a flow's id");
                let end = (num(e, "ts"), track(e));
                let cat = e["cat"].as_str().unwrap().to_string();
                let slot = flow_ends.entry(id).or_insert((None, None, cat));
                let which = if ph == "s" { &mut slot.0 } else { &mut slot.1 };
                assert!(which.replace(end).is_none(), "flow {id} has two {ph} ends");
            }
            "i" => {
                *instants
                    .entry(e["name"].as_str().unwrap().to_string())
                    .or_insert(0) += 1
            }
            "C" => {
                counters.insert(e["name"].as_str().unwrap().to_string());
            }
            other => panic!("an event of an unexpected phase {other}: {e}"),
        }
    }
    assert!(open.values().all(|&n| n == 0), "B/E unbalanced: {open:?}");
    for (t, v) in spans.iter_mut() {
        v.sort_by(|a, b| a.0.total_cmp(&b.0));
        for w in v.windows(2) {
            assert!(
                w[1].0 + EPS >= w[0].1,
                "spans overlap on track {t:?}: {:?} and {:?}",
                w[0],
                w[1]
            );
        }
    }
    let inside = |(ts, t): (f64, (u64, u64))| {
        spans
            .get(&t)
            .is_some_and(|v| v.iter().any(|s| s.0 <= ts + EPS && ts <= s.1 + EPS))
    };
    let mut flows = BTreeMap::new();
    for (id, (s, f, cat)) in &flow_ends {
        let (s, f) = (
            s.expect("a flow without its start"),
            f.expect("a flow without its end"),
        );
        assert!(
            f.0 + EPS >= s.0,
            "flow {id} ends at {} before it starts at {}",
            f.0,
            s.0
        );
        assert!(
            inside(s) && inside(f),
            "flow {id}'s ends are not inside slices"
        );
        *flows.entry(cat.clone()).or_insert(0) += 1;
    }
    let mut answered = BTreeSet::new();
    for id in &robots {
        let Some(v) = spans.get(&(3, 1000 + u64::from(*id))) else {
            continue;
        };
        let mut by_tick: BTreeMap<u64, BTreeMap<&str, (f64, f64)>> = BTreeMap::new();
        for (a, b, name, tick) in v {
            by_tick.entry(*tick).or_default().insert(name, (*a, *b));
        }
        for (tick, m) in by_tick {
            if let (Some(s), Some(d), Some(a)) = (m.get("sense"), m.get("decide"), m.get("act")) {
                assert!(
                    s.1 <= d.0 + EPS && d.1 <= a.0 + EPS,
                    "robot {id} tick {tick}: decide {d:?} is not between sense {s:?} and act {a:?}"
                );
                answered.insert((*id, tick));
            }
        }
    }
    Checked {
        robots,
        answered,
        flows,
        instants,
        counters,
        events,
    }
}

fn traced_run(name: &str, extra: &[&str]) -> (std::path::PathBuf, Checked, String) {
    let dir = scratch(name);
    let (out, file) = (dir.join("run"), dir.join("trace.json"));
    let mut args = vec![
        "run",
        "--out",
        out.to_str().unwrap(),
        "--trace",
        file.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let o = run(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(
        !out.join("trace").exists(),
        "the processes' own files are removed after the merge"
    );
    let c = check(&file);
    (dir, c, String::from_utf8_lossy(&o.stderr).into_owned())
}

#[test]
fn a_lockstep_trace_holds_every_traced_robot_s_sense_decide_act_with_flows_and_the_kill() {
    let (dir, c, _) = traced_run(
        "lockstep",
        &[
            "--robots",
            "6",
            "--steps",
            "12",
            "--tick-period-ms",
            "40",
            "--trace-robots",
            "1-2,4",
            "--kill",
            "2@8",
        ],
    );
    assert_eq!(
        c.robots,
        BTreeSet::from([1, 2, 4]),
        "--trace-robots limits the tracks"
    );
    for id in [1, 4] {
        for tick in 0..12 {
            assert!(c.answered.contains(&(id, tick)), "robot {id} tick {tick}");
        }
    }
    // Killed at tick 8: it answered until then (what it held, at most 100 ms = 2.5 ticks,
    // is lost with it), never after.
    assert!(c.answered.contains(&(2, 2)), "{:?}", c.answered);
    assert!(!c.answered.contains(&(2, 11)));
    // One frame flow and one action flow per traced answer (the medium used each).
    assert!(c.flows["frame"] >= c.answered.len(), "{:?}", c.flows);
    assert!(c.flows["action"] + 3 >= c.answered.len(), "{:?}", c.flows);
    assert!(
        c.instants.get("kill") >= Some(&2),
        "on the supervisor's and robot 2's tracks: {:?}",
        c.instants
    );
    for phase in ["frames", "wait", "step", "snapshot"] {
        assert!(
            c.events.iter().any(|e| e["pid"] == 2 && e["name"] == phase),
            "the medium's {phase}"
        );
    }
    assert!(c.counters.contains("aoi_p50_us") && c.counters.contains("latency_p50_us"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_medium_s_dropped_counter_adds_up_to_the_messages_metrics_csv_says_were_lost() {
    for transport in ["iceoryx2", "inproc"] {
        let (dir, c, _) = traced_run(
            &format!("dropped-{transport}"),
            &[
                "--robots",
                "12",
                "--steps",
                "40",
                "--radio-loss",
                "0.3",
                "--transport",
                transport,
            ],
        );
        let counted: u64 = c
            .events
            .iter()
            .filter(|e| e["ph"] == "C" && e["name"] == "dropped" && e["pid"] == 2)
            .map(|e| e["args"]["dropped"].as_u64().unwrap())
            .sum();
        let mut m = csv::Reader::from_path(dir.join("run/metrics.csv")).unwrap();
        let h = m.headers().unwrap().clone();
        let col = |n: &str| h.iter().position(|c| c == n).unwrap();
        let (df, db) = (col("dropped_frames"), col("dropped_broadcasts"));
        let lost: u64 = m
            .records()
            .map(|r| {
                let r = r.unwrap();
                r[df].parse::<u64>().unwrap() + r[db].parse::<u64>().unwrap()
            })
            .sum();
        assert!(lost > 0, "{transport}: a 30 % loss loses messages");
        assert_eq!(counted, lost, "{transport}: the counter and metrics.csv");
        let _ = std::fs::remove_dir_all(&dir);
    }
}

#[test]
fn an_async_trace_has_the_same_structure_and_flows_to_the_step_that_used_the_action() {
    let (dir, c, _) = traced_run(
        "async",
        &["--robots", "4", "--steps", "40", "--timing", "async"],
    );
    assert_eq!(c.robots, BTreeSet::from([0, 1, 2, 3]));
    assert!(c.answered.len() >= 40, "{} answers", c.answered.len());
    assert!(
        c.flows["frame"] >= 40 && c.flows["action"] >= 20,
        "{:?}",
        c.flows
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_in_process_trace_has_every_robot_s_tick_and_the_engine_s_phases() {
    let (dir, c, _) = traced_run(
        "inproc",
        &["--robots", "4", "--steps", "10", "--transport", "inproc"],
    );
    assert_eq!(c.robots, BTreeSet::from([0, 1, 2, 3]));
    assert_eq!(c.answered.len(), 40);
    assert_eq!(
        c.flows.get("action"),
        Some(&40),
        "each action to the step that used it"
    );
    for phase in ["robots", "step"] {
        assert!(
            c.events.iter().any(|e| e["pid"] == 2 && e["name"] == phase),
            "{phase}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_trace_past_its_limit_is_cut_says_so_and_still_parses() {
    let (dir, c, stderr) = traced_run(
        "cap",
        &["--robots", "3", "--steps", "2500", "--trace-limit-mb", "1"],
    );
    assert!(
        stderr.contains("reached its share of --trace-limit-mb 1"),
        "{stderr}"
    );
    assert!(c.instants.get("trace file full") >= Some(&1));
    assert!(std::fs::metadata(dir.join("trace.json")).unwrap().len() <= 1 << 20);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_trace_of_an_untraceable_run_or_of_robots_outside_the_fleet_is_refused() {
    let dir = scratch("refused");
    let (file, o_dir) = (dir.join("t.json"), dir.join("o"));
    for (extra, field) in [
        (
            &["--transport", "matrix", "--algorithm", "alpha"][..],
            "trace",
        ),
        (&["--trace-robots", "2-7"][..], "trace_robots"),
        (&["--trace-robots", "x"][..], "--trace-robots"),
    ] {
        let mut args = vec![
            "run",
            "--robots",
            "5",
            "--steps",
            "2",
            "--trace",
            file.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        args.extend(["--out", o_dir.to_str().unwrap()]);
        let o = run(&args);
        assert_eq!(o.status.code(), Some(2), "{extra:?}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(field), "{extra:?}: {err}");
        assert!(!file.exists());
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn verify_finds_a_lockstep_recording_identical_on_both_transports_and_says_async_is_not_deterministic(
) {
    let dir = scratch("verify");
    for (name, extra, want_code, want) in [
        (
            "iox",
            &["--transport", "iceoryx2"][..],
            0,
            "identical, 16 ticks",
        ),
        (
            "inproc",
            &["--transport", "inproc"][..],
            0,
            "identical, 16 ticks",
        ),
        // Async may by chance come out the same; when it differs, verify says why.
        ("async", &["--timing", "async"][..], -1, ""),
    ] {
        let (out, rec) = (dir.join(name), dir.join(format!("{name}.swarm")));
        let mut args = vec![
            "run",
            "--robots",
            "4",
            "--steps",
            "15",
            "--out",
            out.to_str().unwrap(),
        ];
        args.extend(["--record", rec.to_str().unwrap()]);
        args.extend_from_slice(extra);
        assert!(run(&args).status.success());
        let o = run(&["verify", rec.to_str().unwrap()]);
        let said = String::from_utf8_lossy(&o.stdout);
        if want_code < 0 {
            match o.status.code() {
                Some(0) => assert!(said.contains("identical, 16 ticks"), "{said}"),
                Some(1) => assert!(
                    said.contains("differs at tick") && said.contains("not deterministic"),
                    "{said}"
                ),
                c => panic!("{name}: exit {c:?}: {said}"),
            }
            continue;
        }
        assert_eq!(o.status.code(), Some(want_code), "{name}: {said}");
        assert!(said.contains(want), "{name}: {said}");
    }
    let o = run(&["verify", dir.join("none.swarm").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("REC"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// The spans of robot `id`'s track named `name`, by tick: (start, end) µs.
fn robot_spans(c: &Checked, id: u32, name: &str) -> BTreeMap<u64, (f64, f64)> {
    let tid = 1000 + u64::from(id);
    c.events
        .iter()
        .filter(|e| e["ph"] == "X" && e["pid"] == 3 && e["tid"] == tid && e["name"] == name)
        .map(|e| {
            let ts = num(e, "ts");
            (
                e["args"]["tick"].as_u64().unwrap(),
                (ts, ts + num(e, "dur")),
            )
        })
        .collect()
}

/// The medium's spans named `name`, by tick (the first of a tick).
fn medium_spans(c: &Checked, name: &str) -> BTreeMap<u64, (f64, f64)> {
    let mut out = BTreeMap::new();
    for e in c
        .events
        .iter()
        .filter(|e| e["ph"] == "X" && e["pid"] == 2 && e["name"] == name)
    {
        let ts = num(e, "ts");
        out.entry(e["args"]["tick"].as_u64().unwrap())
            .or_insert((ts, ts + num(e, "dur")));
    }
    out
}

/// Flows of `cat` with their `ph` end on robot `id`'s track.
fn flows_on(c: &Checked, cat: &str, ph: &str, id: u32) -> usize {
    let tid = 1000 + u64::from(id);
    c.events
        .iter()
        .filter(|e| e["ph"] == ph && e["cat"] == cat && e["pid"] == 3 && e["tid"] == tid)
        .count()
}

#[test]
fn a_two_host_trace_puts_the_remote_robots_on_the_supervisor_s_clock_beside_the_host_s_relays() {
    use crate::netns::{keys, Machine};
    let dir = scratch("trace-hosts");
    let key = keys(&dir, &["b"]);
    let mut b = Machine::new("b", &dir);
    // Five seconds ahead: a remote mark not moved by the offset would be 5 s off.
    b.start_agent(&key, Some(5));
    let host = b.host_flag(3);
    let hosts = ["--host", &host, "--keys", key.to_str().unwrap()];
    let steps = 20u64;
    let mut lockstep = vec!["--robots", "6", "--steps", "20", "--tick-period-ms", "40"];
    lockstep.extend(["--trace-robots", "1-4"]);
    lockstep.extend(hosts);
    let (run_dir, c, stderr) = traced_run("hosts-lockstep", &lockstep);
    assert!(!stderr.contains("trace:"), "nothing left out: {stderr}");
    assert_eq!(c.robots, BTreeSet::from([1, 2, 3, 4]), "3 and 4 are on b");
    for id in 1..=4 {
        for tick in 0..steps {
            assert!(c.answered.contains(&(id, tick)), "robot {id} tick {tick}");
        }
    }
    let s = crate::common::summary(&run_dir.join("run"));
    let offset = s["hosts"][0]["clock_offset_ns"].as_i64().unwrap();
    assert!(
        (offset - 5_000_000_000).abs() < 100_000_000,
        "offset {offset}"
    );
    // On the supervisor's clock within the offset's uncertainty: each remote robot
    // senses after the medium began publishing the tick's frames and has acted before the
    // medium's step of the tick ends (the step waits for the action).
    let u = s["hosts"][0]["clock_uncertainty_ns"].as_f64().unwrap() / 1000.0 + EPS;
    let (frames, steps_of) = (medium_spans(&c, "frames"), medium_spans(&c, "step"));
    for id in [3, 4] {
        let (sense, act) = (robot_spans(&c, id, "sense"), robot_spans(&c, id, "act"));
        for tick in 0..steps {
            let (f, st) = (frames[&tick], steps_of[&tick]);
            assert!(
                sense[&tick].0 + u >= f.0 && act[&tick].1 <= st.1 + u,
                "robot {id} tick {tick}: sense {:?} act {:?} outside frames {f:?} .. step {st:?} (± {u} µs)",
                sense[&tick],
                act[&tick]
            );
        }
        // The frame's own stamp crossed the link: its arrow is found every tick.
        assert!(
            flows_on(&c, "frame", "f", id) >= steps as usize,
            "robot {id}'s frame arrows"
        );
        assert!(
            flows_on(&c, "action", "s", id) + 2 >= steps as usize,
            "robot {id}'s action arrows"
        );
    }
    // Host b's process: its agent's and its bridge's relay loops, a batch a tick each.
    for (tid, name) in [
        (100, "agent: frames in"),
        (101, "agent: actions out"),
        (102, "bridge: frames out"),
        (103, "bridge: actions in"),
    ] {
        assert!(
            c.events.iter().any(|e| e["ph"] == "M"
                && e["pid"] == 10
                && e["tid"] == tid
                && e["args"]["name"] == name),
            "{name}'s track"
        );
        let spans = c
            .events
            .iter()
            .filter(|e| e["ph"] == "X" && e["pid"] == 10 && e["tid"] == tid)
            .count();
        assert!(spans as u64 >= steps, "{name}: {spans} batches");
    }

    // Async: the same structure; which step used a remote robot's action is not known,
    // so it has no action arrows, but its frame arrows are found.
    let mut async_args = vec!["--robots", "4", "--steps", "40", "--timing", "async"];
    async_args.extend(hosts);
    let (_, a, stderr) = traced_run("hosts-async", &async_args);
    assert!(!stderr.contains("trace:"), "nothing left out: {stderr}");
    assert_eq!(a.robots, BTreeSet::from([0, 1, 2, 3]));
    for id in [2, 3] {
        let answers = a.answered.iter().filter(|(r, _)| *r == id).count();
        assert!(answers >= 10, "remote robot {id}: {answers} answers");
        assert!(
            flows_on(&a, "frame", "f", id) >= 10,
            "remote robot {id}'s frame arrows"
        );
        assert_eq!(
            flows_on(&a, "action", "s", id),
            0,
            "remote robot {id}'s action arrows"
        );
    }
    assert!(
        flows_on(&a, "action", "s", 0) >= 5,
        "a local robot keeps its action arrows"
    );
    b.assert_nothing_left();
    let _ = std::fs::remove_dir_all(&dir);
}
