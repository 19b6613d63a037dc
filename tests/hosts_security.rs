//! The hosts' link against outsiders and forgers, tried with real clients: the official
//! Python Zenoh client (`eclipse-zenoh`, installed by `.ci/run`) from outside, and this
//! crate's own Zenoh session holding the supervisor's credentials (an insider) for
//! forgeries and replays.

use crate::common::{
    client_python, csv_rows, eventually, rows_so_far, run, scratch, summary, Running,
};
use crate::netns::{keys, Machine, PORT};
use std::path::{Path, PathBuf};
use std::process::{Child, Stdio};
use std::time::Duration;
use supervisor::hosts::batch::{BatchWriter, FrameBatch, DEAD, DOWN, UP};
use supervisor::hosts::bridge::ask;
use supervisor::hosts::keys::{Credentials, SUPERVISOR};
use supervisor::hosts::protocol::{
    host_key, open_challenge, run_key, Challenger, Nonce, Order, Reply, RunSeal, Start,
};
use zenoh::Wait;

/// A Python Zenoh client: `attempt(label, endpoint, tls)` opens a session or says why not;
/// `spy` watches everything it may until a file appears; `flood` queries challenges.
const CLIENT: &str = r#"
import json, os, sys, time, zenoh

def config(endpoint, tls):
    c = zenoh.Config()
    c.insert_json5("mode", '"client"')
    c.insert_json5("connect/endpoints", json.dumps([endpoint]))
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("connect/timeout_ms", "3000")
    for k, v in tls.items():
        c.insert_json5("transport/link/tls/" + k, json.dumps(v))
    return c

def tls(ca, cert=None, key=None):
    t = {"root_ca_certificate": ca, "verify_name_on_connect": False}
    if cert:
        t.update(connect_certificate=cert, connect_private_key=key, enable_mtls=True)
    return t

what, endpoint, stop = sys.argv[1], sys.argv[2], sys.argv[3]
if what == "attempt":
    for label, ep, t in json.loads(sys.argv[4]):
        try:
            s = zenoh.open(config(ep, t))
            print(label, "opened", flush=True)
            s.close()
        except Exception as e:
            print(label, "refused", type(e).__name__, flush=True)
else:
    ca, cert, key = sys.argv[4:7]
    s = zenoh.open(config(endpoint, tls(ca, cert, key)))
    seen = {"samples": 0, "queries": 0, "challenges": 0}
    def sample(x): seen["samples"] += 1
    def query(q): seen["queries"] += 1
    if what == "spy":
        subs = [s.declare_subscriber("**", sample)]
        subs += [s.declare_queryable("swarm/host/*/" + w, query) for w in ("order", "challenge", "clock")]
        print("opened", flush=True)
    while not os.path.exists(stop):
        if what == "flood":
            for r in s.get("swarm/host/b/challenge", payload=os.urandom(16)):
                pass
            seen["challenges"] += 1
            if seen["challenges"] % 50 == 0:
                open(stop + ".count", "w").write(str(seen["challenges"]))
        else:
            time.sleep(0.05)
    print(json.dumps(seen), flush=True)
    s.close()
"#;

fn client_script(dir: &Path) -> PathBuf {
    let p = dir.join("client.py");
    std::fs::write(&p, CLIENT).unwrap();
    p
}

/// The Python client in the background (`spy` or `flood`) with `identity`'s credentials
/// from `k`; it stops when `stop` exists and prints what it saw.
fn client(dir: &Path, what: &str, m: &Machine, k: &Path, identity: &str, stop: &Path) -> Child {
    let child = client_python("zenoh")
        .arg(client_script(dir))
        .args([what, &m.endpoint(), stop.to_str().unwrap()])
        .arg(k.join("ca.pem"))
        .arg(k.join(format!("{identity}.pem")))
        .arg(k.join(format!("{identity}.key")))
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    child
}

fn finish(mut c: Child, stop: &Path) -> String {
    std::fs::write(stop, "").unwrap();
    let out = std::io::read_to_string(c.stdout.take().unwrap()).unwrap();
    assert!(
        c.wait().unwrap().success(),
        "the Python client failed: {out}"
    );
    out
}

fn out_text(o: &std::process::Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// The id of the `nth` run (from 1) the host started, from its log.
fn run_id(m: &Machine, nth: usize) -> String {
    let mut id = None;
    eventually("the host starts the run", Duration::from_secs(30), || {
        id = m
            .log_text()
            .lines()
            .filter(|l| l.contains(": started robots"))
            .filter_map(|l| Some(l.split("run ").nth(1)?.split(':').next()?.to_string()))
            .nth(nth - 1);
        id.is_some()
    });
    id.unwrap()
}

fn args<'a>(host: &'a str, k: &'a Path, out: &'a Path, extra: &[&'a str]) -> Vec<&'a str> {
    let mut a = vec![
        "run",
        "--robots",
        "8",
        "--host",
        host,
        "--keys",
        k.to_str().unwrap(),
    ];
    a.extend_from_slice(extra);
    a.extend(["--out", out.to_str().unwrap()]);
    a
}

/// A session to `m` with the supervisor's credentials from `k` (an insider).
fn insider(m: &Machine, k: &Path) -> (zenoh::Session, Credentials) {
    let creds = Credentials::load(k, SUPERVISOR, "keys").unwrap();
    let s = supervisor::hosts::net::connect(&m.endpoint(), &m.name, &creds).expect("reaching b");
    (s, creds)
}

#[test]
fn an_outsider_cannot_open_a_session_and_a_wrong_credential_stops_at_the_door() {
    let dir = scratch("hosts-outsider");
    let k = keys(&dir, &["b", "c"]);
    let other = keys(&dir.join("other"), &["b"]);
    let mut b = Machine::new("b", &dir);
    b.start_agent(&k, None);
    let (ep, raw) = (b.endpoint(), format!("tcp/{}:{PORT}", b.addr));
    let f = |d: &Path, n: &str| d.join(n).display().to_string();
    let tries = serde_json::json!([
        ["tcp", raw, {}],
        ["quic-bare", ep, {"verify_name_on_connect": false}],
        ["quic-ca-only", ep, {"root_ca_certificate": f(&k, "ca.pem"), "verify_name_on_connect": false}],
        ["other-ca", ep, {"root_ca_certificate": f(&other, "ca.pem"), "connect_certificate": f(&other, "supervisor.pem"),
          "connect_private_key": f(&other, "supervisor.key"), "enable_mtls": true, "verify_name_on_connect": false}],
        ["other-cert", ep, {"root_ca_certificate": f(&k, "ca.pem"), "connect_certificate": f(&other, "supervisor.pem"),
          "connect_private_key": f(&other, "supervisor.key"), "enable_mtls": true, "verify_name_on_connect": false}],
    ]);
    let o = client_python("zenoh")
        .arg(client_script(&dir))
        .args(["attempt", &ep, "-", &tries.to_string()])
        .output()
        .unwrap();
    let said = String::from_utf8_lossy(&o.stdout).to_string();
    for label in ["tcp", "quic-bare", "quic-ca-only", "other-ca", "other-cert"] {
        assert!(
            said.contains(&format!("{label} refused")),
            "{label}: {said}{}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
    assert!(
        b.log_text().contains("connection refused"),
        "{}",
        b.log_text()
    );

    // Another host's certificate (this CA's) opens a session but is let see nothing: no
    // frame, no action, no query of the supervisor's, while a run goes on.
    let stop = dir.join("spy-stop");
    let spy = client(&dir, "spy", &b, &k, "host-c", &stop);
    let host = b.host_flag(4);
    let out = dir.join("watched");
    let o = run(&args(&host, &k, &out, &["--steps", "60"]));
    assert!(o.status.success(), "{}", out_text(&o));
    let seen: serde_json::Value =
        serde_json::from_str(finish(spy, &stop).lines().last().unwrap()).unwrap();
    assert_eq!(seen["samples"], 0, "{seen}");
    assert_eq!(seen["queries"], 0, "{seen}");
    // The run's own log lines are plain: no colour codes, no source paths.
    let text = out_text(&o) + &b.log_text();
    assert!(
        !text.contains("\x1b[") && !text.contains(".cargo/"),
        "{text}"
    );

    // Credentials of another CA at the supervisor: stopped at the TLS handshake.
    let o = run(&args(
        &host,
        &other,
        &dir.join("other-run"),
        &["--steps", "10"],
    ));
    assert_eq!(o.status.code(), Some(1), "{}", out_text(&o));
    assert!(
        out_text(&o).contains("host b is unreachable"),
        "{}",
        out_text(&o)
    );
    assert!(
        !out_text(&o).contains("final tick"),
        "a run that never started: {}",
        out_text(&o)
    );
    assert_eq!(b.log_text().matches("started robots").count(), 1);
    // A host that is down is unreachable, not "refusing".
    let down = format!("c=quic/{}:{}:2", b.addr, PORT + 1);
    let o = run(&args(&down, &k, &dir.join("down"), &["--steps", "10"]));
    assert_eq!(o.status.code(), Some(1));
    let t = out_text(&o);
    assert!(
        t.contains("host c is unreachable") && !t.contains("refused"),
        "{t}"
    );

    // Bad credentials and endpoints are bad input (exit 2), naming what is wrong.
    let sup = |a: &[&str]| crate::common::supervisor().args(a).output().unwrap();
    let host_flag = b.host_flag(4);
    let kp = k.to_str().unwrap();
    for (a, says) in [
        (vec!["run", "--robots", "8", "--host", &host_flag], "keys"),
        (
            vec![
                "run",
                "--robots",
                "8",
                "--host",
                "b=tcp/10.0.0.2:7447:4",
                "--keys",
                kp,
            ],
            "hosts.endpoint",
        ),
        (vec!["host", "--name", "b"], "--keys"),
        (
            vec![
                "host",
                "--name",
                "b",
                "--keys",
                kp,
                "--listen",
                "tcp/127.0.0.1:7447",
            ],
            "--listen",
        ),
        (
            vec![
                "host",
                "--name",
                "b",
                "--keys",
                kp,
                "--listen",
                "quic/127.0.0.1:99999",
            ],
            "--listen",
        ),
        (
            vec![
                "host",
                "--name",
                "b",
                "--keys",
                kp,
                "--listen",
                "quic/10.255.254.253:7447",
            ],
            "--listen",
        ),
        (vec!["host", "--name", "x", "--keys", kp], "host-x.pem"),
    ] {
        let o = sup(&a);
        assert_eq!(o.status.code(), Some(2), "{a:?}: {}", out_text(&o));
        assert!(out_text(&o).contains(says), "{a:?}: {}", out_text(&o));
    }
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(
        k.join("supervisor.key"),
        std::fs::Permissions::from_mode(0o644),
    )
    .unwrap();
    let o = sup(&args(&host_flag, &k, &dir.join("open-key"), &[]));
    assert_eq!(o.status.code(), Some(2));
    assert!(
        out_text(&o).contains("supervisor.key") && out_text(&o).contains("0644"),
        "{}",
        out_text(&o)
    );
    b.assert_nothing_left();
}

#[test]
fn forged_frames_actions_and_deaths_are_counted_and_change_nothing() {
    let dir = scratch("hosts-forged");
    let k = keys(&dir, &["b"]);
    let mut b = Machine::new("b", &dir);
    b.start_agent(&k, None);
    let host = b.host_flag(4);
    let steps = ["--steps", "120", "--tick-period-ms", "10", "--poses"];
    let clean = dir.join("clean");
    let o = run(&args(&host, &k, &clean, &steps));
    assert!(o.status.success(), "{}", out_text(&o));

    let forged = dir.join("forged");
    let mut r = Running::start(&args(&host, &k, &forged, &steps));
    let id = run_id(&b, 2);
    eventually("the run is going", Duration::from_secs(30), || {
        rows_so_far(&forged.join("metrics.csv")) > 10
    });
    let (session, creds) = insider(&b, &k);
    // A run key this insider can make (it holds seal.key) but not the run's: it never
    // saw the challenge the host gave the run's bridge.
    let guess = creds
        .seal
        .run_key("b", &id, &Challenger::new().issue(&[0; 16], 0));
    let batch = |tick: u64, label: &str, robot: u32, body: &[u8]| {
        let mut w = BatchWriter::new(vec![], 1 << 40, tick);
        w.push(robot, |b| b.extend_from_slice(body));
        w.seal(&guess, label)
    };
    let mut f = shared::wire::Frame::empty(4, 100_000);
    f.compass = 1.0;
    let mut far = FrameBatch::new(vec![], Default::default(), 1 << 40, 100_000);
    far.push(&f);
    let (far, _) = far.seal(&guess);
    let mut act = vec![];
    let a = shared::wire::Action::new(5, 30, 1.0, shared::wire::RobotState::Forward);
    supervisor::hosts::batch::encode_action(&a, &mut act);
    let garbage = |n: usize| (0..n).map(|i| (i * 37 + 11) as u8).collect::<Vec<u8>>();
    // To the host: a far-tick frame for robot 4, and garbage. To the bridge (through the
    // host): an action for robot 5, a death of robot 5, and garbage.
    let down = [far, garbage(0), garbage(64), garbage(5000)];
    let up = [batch(30, UP, 5, &act), garbage(3), garbage(5000)];
    let dead = [batch(0, DEAD, 5, &[0]), garbage(40)];
    for (what, msgs) in [(DOWN, &down[..]), (UP, &up[..]), (DEAD, &dead[..])] {
        for m in msgs {
            session.put(run_key(&id, what), m.clone()).wait().unwrap();
        }
    }
    let st = r.wait();
    assert!(st.success(), "{st}");
    let _ = session.close().wait();
    assert!(
        std::fs::read(forged.join("poses.csv")).unwrap()
            == std::fs::read(clean.join("poses.csv")).unwrap(),
        "the forgeries changed the poses"
    );
    let s = summary(&forged);
    assert_eq!(s["reason"], "completed");
    assert_eq!(s["deadline_misses"], 0);
    assert_eq!(s["final"]["alive"], 8);
    let h = &s["hosts"][0];
    assert_eq!(h["invalid_messages_host"], down.len() as u64, "{h}");
    assert_eq!(
        h["invalid_messages_bridge"],
        (up.len() + dead.len()) as u64,
        "{h}"
    );
    assert_eq!(
        s["invalid_samples"]["network"],
        (down.len() + up.len() + dead.len()) as u64
    );
    assert_eq!(summary(&clean)["invalid_samples"]["network"], 0);
    // One message a tick each way (121 ticks, the stop frames, the robots' hellos).
    let (to, from) = (
        h["messages_to_host"].as_u64().unwrap(),
        h["messages_from_host"].as_u64().unwrap(),
    );
    assert!((121..=124).contains(&to), "{h}");
    assert!((121..=126).contains(&from), "{h}");
    b.assert_nothing_left();
}

/// What run A's orders looked like, recorded as sent: the bytes, and the seal their
/// replies open with.
struct Recorded {
    seal: RunSeal,
    orders: Vec<(u64, Vec<u8>)>,
}

/// Run A driven through the real host with the bridge's own calls: start robots 4..8,
/// kill robot 5, end; every order's bytes kept.
fn record_a_run(session: &zenoh::Session, creds: &Credentials) -> Recorded {
    let requester: Nonce = std::array::from_fn(|i| {
        (std::process::id() as u8).wrapping_add((i as u8).wrapping_mul(31))
    });
    let c = ask(session, &host_key("b", "challenge"), requester.to_vec()).unwrap();
    let c = open_challenge(&creds.seal, "b", &requester, &c).expect("a sealed challenge");
    let seal = RunSeal::new(&creds.seal, "b", "recorded-run", requester, c);
    let s = shared::scenario::Scenario {
        robots: 8,
        ..Default::default()
    };
    let timing = r#"{"timing":"lockstep","clock":{"epoch_ns":0,"time_scale":1.0},"control_hz":1.0,"jitter":0.0,"drift_ppm":0.0}"#;
    let start = Order::Start(Start {
        scenario: serde_json::to_string(&s).unwrap(),
        ids: (4..8).collect(),
        timing: timing.into(),
        clock_offset_ns: 0,
    });
    let mut orders = vec![];
    for (seq, o) in [(0, start), (1, Order::Kill(5)), (2, Order::End)] {
        let bytes = seal.order(seq, &o);
        let reply = seal.reply(
            seq,
            &ask(session, &host_key("b", "order"), bytes.clone()).unwrap(),
        );
        assert!(
            matches!(reply, Some(Reply::Ok | Reply::Ended { .. })),
            "{o:?}: {reply:?}"
        );
        orders.push((seq, bytes));
    }
    Recorded { seal, orders }
}

#[test]
fn orders_recorded_in_one_run_are_refused_in_a_later_one_and_kill_nothing() {
    let dir = scratch("hosts-replay");
    let k = keys(&dir, &["b"]);
    let mut b = Machine::new("b", &dir);
    b.start_agent(&k, None);
    let (session, creds) = insider(&b, &k);
    let rec = record_a_run(&session, &creds);
    b.assert_nothing_left();
    let host = b.host_flag(4);
    let out = dir.join("later");
    let mut r = Running::start(&args(
        &host,
        &k,
        &out,
        &["--steps", "200", "--tick-period-ms", "10"],
    ));
    let id = run_id(&b, 2);
    eventually("the run is going", Duration::from_secs(30), || {
        rows_so_far(&out.join("metrics.csv")) > 10
    });
    for (seq, bytes) in &rec.orders {
        let reply = ask(&session, &host_key("b", "order"), bytes.clone()).unwrap();
        let reply = rec.seal.reply(*seq, &reply);
        assert!(
            matches!(reply, Some(Reply::Refused(_))),
            "order {seq}: {reply:?}"
        );
    }
    // A kill for this very run, sealed by an insider without the run's challenge.
    let c = Challenger::new().issue(&[1; 16], 0);
    let forged = RunSeal::new(&creds.seal, "b", &id, [1; 16], c).order(7, &Order::Kill(5));
    let reply = ask(&session, &host_key("b", "order"), forged).unwrap();
    assert!(!reply.is_empty());
    let st = r.wait();
    assert!(st.success(), "{st}");
    let _ = session.close().wait();
    let s = summary(&out);
    assert_eq!(s["reason"], "completed");
    assert_eq!(s["final"]["alive"], 8, "nothing was killed");
    let events = csv_rows(&out.join("events.csv"));
    assert!(events.iter().all(|e| &e[3] != "death"), "{events:?}");
    let log = b.log_text();
    assert!(log.contains("order refused: a replayed order"), "{log}");
    assert!(
        log.contains("order refused: an order of another run"),
        "{log}"
    );
    // Refusals during the run count among its invalid messages.
    assert_eq!(
        s["hosts"][0]["invalid_messages_host"],
        rec.orders.len() as u64 + 1
    );
    b.assert_nothing_left();
}

#[test]
fn a_challenge_flood_and_500_junk_datagrams_do_not_stop_a_run_from_starting() {
    let dir = scratch("hosts-flood");
    let k = keys(&dir, &["b"]);
    let mut b = Machine::new("b", &dir);
    b.start_agent(&k, None);
    // Another requester with the supervisor's own credentials asks for challenges as fast
    // as it can.
    let stop = dir.join("flood-stop");
    let flood = client(&dir, "flood", &b, &k, SUPERVISOR, &stop);
    let count = |_: ()| {
        std::fs::read_to_string(dir.join("flood-stop.count"))
            .ok()
            .and_then(|t| t.trim().parse::<u64>().ok())
            .unwrap_or(0)
    };
    eventually("the flood is on", Duration::from_secs(30), || {
        count(()) >= 100
    });
    // 500 sockets each send the host's port a datagram of junk the size of a QUIC
    // Initial, and stay open.
    raise_own_open_file_limit();
    let idle: Vec<std::net::UdpSocket> = (0..500u32)
        .map(|i| {
            let s = std::net::UdpSocket::bind("0.0.0.0:0").expect("a socket");
            let junk: Vec<u8> = (0..1200u32)
                .map(|j| (i.wrapping_mul(2654435761) ^ j.wrapping_mul(40503)) as u8)
                .collect();
            s.send_to(&junk, (b.addr.as_str(), PORT))
                .expect("a datagram");
            s
        })
        .collect();
    let host = b.host_flag(4);
    for n in 0..2 {
        let out = dir.join(format!("run-{n}"));
        let o = run(&args(&host, &k, &out, &["--steps", "20"]));
        assert!(o.status.success(), "run {n}: {}", out_text(&o));
        assert_eq!(summary(&out)["final"]["alive"], 8);
    }
    let before = count(());
    let seen: serde_json::Value =
        serde_json::from_str(finish(flood, &stop).lines().last().unwrap()).unwrap();
    assert!(seen["challenges"].as_u64().unwrap() >= before, "{seen}");
    drop(idle);
    b.assert_nothing_left();
}

fn raise_own_open_file_limit() {
    use nix::sys::resource::{getrlimit, setrlimit, Resource};
    let (_, hard) = getrlimit(Resource::RLIMIT_NOFILE).unwrap();
    setrlimit(Resource::RLIMIT_NOFILE, hard, hard).unwrap();
}

#[test]
fn a_remote_python_exception_gives_controller_error_and_its_traceback_here() {
    let dir = scratch("hosts-python");
    let k = keys(&dir, &["b"]);
    let mut b = Machine::new("b", &dir);
    b.start_agent(&k, None);
    let ctl = dir.join("faulty.py");
    std::fs::write(
        &ctl,
        "from swarm import Action\n\n\ndef helper(frame):\n    return 1 / 0\n\n\nclass Faulty:\n    def __init__(self, p):\n        self.id = p.id\n\n    def step(self, frame):\n        if self.id == 6 and frame.tick >= 5:\n            return helper(frame)\n        return Action(frame.compass)\n",
    )
    .unwrap();
    let algorithm = format!("python:{}", ctl.display());
    let host = b.host_flag(4);
    let out = dir.join("py");
    let o = run(&args(
        &host,
        &k,
        &out,
        &["--steps", "30", "--algorithm", &algorithm],
    ));
    assert!(o.status.success(), "{}", out_text(&o));
    let s = summary(&out);
    assert_eq!(s["final"]["alive"], 7);
    let events = csv_rows(&out.join("events.csv"));
    let err: Vec<_> = events
        .iter()
        .filter(|e| &e[3] == "controller-error")
        .collect();
    assert_eq!(err.len(), 1, "{events:?}");
    assert_eq!((&err[0][0], &err[0][2]), ("5", "6"));
    assert_eq!(&err[0][4], "ZeroDivisionError: division by zero");
    assert!(
        events.iter().any(|e| &e[3] == "death"
            && &e[2] == "6"
            && &e[4] == "controller-error"
            && &e[5] == "b"),
        "{events:?}"
    );
    let tb = std::fs::read_to_string(out.join("logs/robot-6.traceback")).unwrap();
    for w in [
        "at tick 5",
        "Traceback (most recent call last)",
        "faulty.py",
        "in helper",
    ] {
        assert!(tb.contains(w), "traceback lacks {w:?}:\n{tb}");
    }
    b.assert_nothing_left();
}
