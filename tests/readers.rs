//! Readers against hostile files, on the real binaries: `serve` over a runs folder whose
//! runs link out, hold a FIFO, a sparse 20 GB file or corrupt JSON; 500 connections at
//! once; `run --serve`, `render`, `sweep merge` and the CLI refusing bad input cleanly.

use crate::common::*;
use crate::view::{get_json, http, listing, recorded_run, serve, Served};
use rustix::fs::{FileType, Mode};
use serde_json::Value;
use std::io::{Read, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// What no answer may ever contain: the secret file's content, reachable only by links.
const SECRET: &str = "tick,secret\n1,swordfish\n";

fn mkfifo(p: &Path) {
    rustix::fs::mknodat(
        rustix::fs::CWD,
        p,
        FileType::Fifo,
        Mode::from_raw_mode(0o644),
        0,
    )
    .unwrap();
}

/// `/proc/PID/status`'s `Threads` and `VmRSS` (kB).
fn threads_and_rss(pid: u32) -> (u64, u64) {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    let field = |k: &str| {
        s.lines()
            .find_map(|l| l.strip_prefix(k))
            .and_then(|v| v.split_whitespace().next()?.parse().ok())
            .unwrap()
    };
    (field("Threads:"), field("VmRSS:"))
}

/// One GET over a fresh connection with the given `Host`: (status, body).
fn raw_get(base: &str, path: &str, host: &str) -> (u16, String) {
    let addr = base.trim_start_matches("http://");
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
    write!(
        s,
        "GET {path} HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\n\r\n"
    )
    .unwrap();
    let mut text = String::new();
    s.read_to_string(&mut text).unwrap();
    parse_response(&text)
}

fn parse_response(text: &str) -> (u16, String) {
    let status = text
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    let body = text.split_once("\r\n\r\n").map_or("", |b| b.1).to_string();
    (status, body)
}

/// The error message of a JSON error answer (panics if it is not one).
fn error_of(body: &str) -> String {
    let v: Value = serde_json::from_str(body).unwrap_or_else(|_| panic!("not JSON: {body:?}"));
    v["error"]
        .as_str()
        .expect("an \"error\" string")
        .to_string()
}

/// A runs folder a hostile user made: a real recorded run beside folders whose files link
/// out, are FIFOs, a sparse 20 GB file, corrupt JSON, or a truncated recording.
fn hostile_runs(root: &Path) -> PathBuf {
    let runs = root.join("runs");
    recorded_run(root, "r1", "40");
    let r1 = runs.join("r1");
    let secret = root.join("secret.csv");
    std::fs::write(&secret, SECRET).unwrap();
    let copy_meta = |to: &str| {
        let d = runs.join(to);
        std::fs::create_dir_all(&d).unwrap();
        for f in ["summary.json", "scenario.toml"] {
            std::fs::copy(r1.join(f), d.join(f)).unwrap();
        }
        d
    };
    let link = copy_meta("linkout");
    for f in ["metrics.csv", "events.csv", "recording.swarm"] {
        std::os::unix::fs::symlink(&secret, link.join(f)).unwrap();
    }
    let rel = copy_meta("rellink");
    std::os::unix::fs::symlink("../r1/metrics.csv", rel.join("metrics.csv")).unwrap();
    std::os::unix::fs::symlink("../r1/recording.swarm", rel.join("recording.swarm")).unwrap();
    let dev = copy_meta("dev");
    std::os::unix::fs::symlink("/dev/zero", dev.join("metrics.csv")).unwrap();
    std::os::unix::fs::symlink("/dev/zero", dev.join("recording.swarm")).unwrap();
    let fifo = copy_meta("fifo");
    for f in ["recording.swarm", "metrics.csv", "events.csv"] {
        mkfifo(&fifo.join(f));
    }
    let sparse = copy_meta("sparse");
    std::fs::File::create(sparse.join("metrics.csv"))
        .unwrap()
        .set_len(20 << 30)
        .unwrap();
    std::fs::create_dir_all(runs.join("empty")).unwrap();
    let corrupt = copy_meta("corrupt");
    std::fs::write(corrupt.join("summary.json"), b"{\"reason\": \"compl").unwrap();
    let zero = copy_meta("zero");
    std::fs::write(zero.join("summary.json"), b"").unwrap();
    // A finished run whose recording was cut in half afterwards.
    let cut = copy_meta("cut");
    let whole = std::fs::read(r1.join("recording.swarm")).unwrap();
    std::fs::write(cut.join("recording.swarm"), &whole[..whole.len() / 2]).unwrap();
    let events = copy_meta("events");
    std::fs::write(
        events.join("events.csv"),
        "tick,wall_seconds,robot,kind,cause,host\n250,0.43,3,kill,schedule,local\n",
    )
    .unwrap();
    std::os::unix::fs::symlink(&r1, runs.join("alias")).unwrap();
    runs
}

#[test]
fn serve_reads_only_regular_files_inside_runs_and_every_refusal_is_json() {
    let dir = scratch("readers-hostile");
    let runs = hostile_runs(&dir);
    let before = listing(&runs);
    let s = serve(&runs);
    let pid = s.child.id();
    let b = &s.base;
    let ask = |path: &str| http("GET", &format!("{b}{path}"), None);

    // Links out, a relative link, a device behind a link, FIFOs: each one 403 at once,
    // naming the file, never its content.
    for (path, names) in [
        ("/api/runs/linkout/metrics", "metrics.csv"),
        ("/api/runs/linkout/events", "events.csv"),
        ("/api/runs/rellink/metrics", "metrics.csv"),
        ("/api/runs/rellink", "recording.swarm"),
        ("/api/runs/dev/metrics", "metrics.csv"),
        ("/api/runs/dev", "recording.swarm"),
        ("/api/runs/fifo", "recording.swarm"),
        ("/api/runs/fifo/scene", "recording.swarm"),
        ("/api/runs/fifo/live", "recording.swarm"),
        ("/api/runs/fifo/metrics", "metrics.csv"),
        ("/api/runs/fifo/events", "events.csv"),
    ] {
        let (status, body) = ask(path);
        assert_eq!(status, 403, "{path}: {body}");
        let e = error_of(&body);
        assert!(e.contains(names), "{path}: {e}");
        assert!(!body.contains("swordfish"), "{path} leaked the secret");
    }
    // The --record style link to a regular file outside is the one link followed; the
    // secret is no recording, so it is refused as one, its content unread.
    let (status, body) = ask("/api/runs/linkout");
    assert_eq!(status, 422, "{body}");
    assert!(!body.contains("swordfish"));
    // Every other run still answers after the FIFOs were asked for.
    for path in [
        "/api/runs/r1",
        "/api/runs/r1/scene?tick=40&trail=5",
        "/api/runs/r1/ticks?from=0&to=3",
    ] {
        assert_eq!(ask(path).0, 200, "{path}");
    }

    // A sparse 20 GB metrics.csv costs one bounded read: 422, and no memory kept.
    let (_, rss0) = threads_and_rss(pid);
    let (status, body) = ask("/api/runs/sparse/metrics");
    assert_eq!(status, 422, "{body}");
    let (_, rss1) = threads_and_rss(pid);
    assert!(
        rss1 < rss0 + 32 * 1024,
        "the sparse file took {} kB",
        rss1 - rss0
    );
    // A real metrics.csv comes in pages that join up to the whole file.
    let mut rows = 0;
    let mut cursor = String::new();
    loop {
        let page = get_json(&format!("{b}/api/runs/r1/metrics?limit=15{cursor}"));
        rows += page["rows"].as_array().unwrap().len();
        if page["more"] == false {
            break;
        }
        cursor = format!("&cursor={}", page["next"]);
    }
    assert_eq!(rows, 41);
    let events = get_json(&format!("{b}/api/runs/events/events"));
    assert!(events["rows"][0][0].is_u64(), "{events}");
    assert!(events["rows"][0][2].is_u64(), "{events}");

    // Status from disk, the same in the index, the run's JSON and the live stream.
    let index = get_json(&format!("{b}/api/runs"));
    let entry = |id: &str| {
        index
            .as_array()
            .unwrap()
            .iter()
            .find(|r| r["id"] == id)
            .unwrap_or_else(|| panic!("{id} listed"))
            .clone()
    };
    for id in ["empty", "corrupt", "zero"] {
        let r = entry(id);
        assert_eq!(
            (r["reason"].as_str(), &r["live"]),
            (Some("incomplete"), &Value::Bool(false)),
            "{id}"
        );
        assert!(r["problem"].as_str().is_some(), "{id}");
    }
    assert!(index.as_array().unwrap().iter().all(|r| r["id"] != "alias"));
    assert_eq!(entry("linkout")["recording"], false);
    assert_eq!(entry("fifo")["recording"], false);
    let cut = entry("cut");
    assert_eq!(
        (cut["reason"].as_str(), &cut["live"]),
        (Some("completed"), &Value::Bool(false))
    );
    let meta = get_json(&format!("{b}/api/runs/cut"));
    assert_eq!(meta["live"], false);
    assert_eq!(meta["reason"], "completed");
    let (status, stream) = ask("/api/runs/cut/live");
    assert_eq!(status, 200);
    assert!(stream.contains("event: end"), "{stream}");

    // Who may ask: names other than localhost are refused, addresses are not.
    assert_eq!(raw_get(b, "/api/runs", "attacker.example").0, 403);
    let (status, body) = raw_get(b, "/api/runs/r1", "attacker.example:80");
    assert_eq!(status, 403);
    assert!(error_of(&body).contains("--allow-host"));
    assert!(!body.contains("improved") && !body.contains("alpha\""));
    assert_eq!(raw_get(b, "/api/runs", "localhost:1").0, 200);
    assert_eq!(raw_get(b, "/api/runs", "127.0.0.1").0, 200);

    // The one error shape, axum's rejections included.
    for (path, status) in [
        ("/api/runs/r1/ticks?from=abc", 400),
        ("/api/runs/r1/ticks?from=-1", 400),
        ("/api/runs/r1/scene?tick=NaN", 400),
        ("/api/runs/r1/scene?trail=-5", 400),
        ("/api/runs/r1/scene?trail=100000000000", 400),
        ("/api/runs/r1/live?trail=999999999999", 400),
        ("/api/runs/r1/metrics?cursor=3", 400),
        ("/api/runs/r1/metrics?limit=0", 400),
        ("/api/runs/alias", 400),
        ("/api/runs/%FF", 400),
        ("/runs/nothing-here", 404),
        ("/nothing-here", 404),
    ] {
        let (got, body) = ask(path);
        assert_eq!(got, status, "{path}: {body}");
        assert!(!error_of(&body).is_empty(), "{path}");
    }
    let (status, body) = http("POST", &format!("{b}/api/runs"), Some(&Value::Null));
    assert_eq!(status, 405);
    assert!(error_of(&body).contains("GET"));
    let (threads, _) = threads_and_rss(pid);
    assert!(threads <= 10, "{threads} threads");
    drop(s);
    assert_eq!(listing(&runs), before, "the server wrote under --runs");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn serve_stays_bounded_in_threads_and_memory_under_500_connections() {
    let dir = scratch("readers-load");
    recorded_run(&dir, "r1", "200");
    let s = serve(&dir.join("runs"));
    let pid = s.child.id();
    let addr = s.base.trim_start_matches("http://").to_string();
    assert_eq!(http("GET", &format!("{}/api/runs/r1", s.base), None).0, 200);
    let before = threads_and_rss(pid);
    let paths = |i: usize| match i % 6 {
        0 => format!("/api/runs/r1/scene?tick={}&trail=20", i % 200),
        1 => "/api/runs/r1/metrics".to_string(),
        2 => "/api/runs".to_string(),
        3 => format!("/api/runs/r1/ticks?from={}&to={}", i % 150, i % 150 + 40),
        4 => "/api/runs/r1/live?trail=20".to_string(),
        _ => "/api/runs/r1".to_string(),
    };
    let mut after_round = Vec::new();
    for round in 0..2 {
        // 500 connections open at once, every request written before any answer is read.
        let mut conns: Vec<TcpStream> = (0..500)
            .map(|_| TcpStream::connect(&addr).expect("connect"))
            .collect();
        for (i, c) in conns.iter_mut().enumerate() {
            c.set_read_timeout(Some(Duration::from_secs(120))).unwrap();
            let p = paths(i + round);
            write!(
                c,
                "GET {p} HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n"
            )
            .unwrap();
        }
        let (mut ok, mut busy) = (0, 0);
        for (i, c) in conns.iter_mut().enumerate() {
            let mut text = String::new();
            c.read_to_string(&mut text).expect("an answer");
            match parse_response(&text) {
                (200, _) => ok += 1,
                (503, body) if paths(i + round).contains("/live") => {
                    assert!(error_of(&body).contains("live streams"), "{body}");
                    busy += 1;
                }
                (status, body) => panic!("{}: {status} {body}", paths(i + round)),
            }
        }
        assert!(
            ok >= 500 - 500 / 6,
            "{ok} answered, {busy} live streams refused"
        );
        after_round.push(threads_and_rss(pid));
    }
    let (t0, m0) = before;
    let (t2, m2) = after_round[1];
    let (_, m1) = after_round[0];
    eprintln!(
        "500-connection load: threads {t0} -> {} -> {t2}, RSS {m0} kB -> {m1} kB -> {m2} kB",
        after_round[0].0
    );
    assert!(t2 <= 10, "{t2} threads after the load (from {t0})");
    assert!(m2 < m0 + 64 * 1024, "RSS {m0} kB -> {m2} kB");
    assert!(
        m2 < m1 + 16 * 1024,
        "the second round grew RSS from {m1} kB to {m2} kB"
    );
    drop(s);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn serve_warns_beyond_loopback_and_run_serve_shows_exactly_its_run_or_writes_nothing() {
    let dir = scratch("readers-serve-cli");
    std::fs::create_dir_all(dir.join("runs/other")).unwrap();
    // Beyond loopback: a warning on standard error, and names still need --allow-host.
    let mut c = supervisor();
    c.args(["serve", "--listen", "0.0.0.0:0", "--runs"])
        .arg(dir.join("runs"))
        .args(["--allow-host", "box.example"])
        .stderr(std::process::Stdio::piped());
    let mut s = Served::spawn(c);
    let mut err = s.child.stderr.take().unwrap();
    let mut line = [0u8; 300];
    let n = err.read(&mut line).unwrap();
    let warning = String::from_utf8_lossy(&line[..n]).to_string();
    assert!(warning.contains("not a loopback address"), "{warning}");
    let port = s.base.rsplit(':').next().unwrap().to_string();
    let local = format!("http://127.0.0.1:{port}");
    assert_eq!(raw_get(&local, "/api/runs", "box.example").0, 200);
    assert_eq!(raw_get(&local, "/api/runs", "attacker.example").0, 403);
    drop(s);

    // A busy port is bad input naming --serve, and leaves no folder.
    let busy = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let at = busy.local_addr().unwrap().to_string();
    let out = dir.join("runs/never");
    let o = supervisor()
        .args([
            "run",
            "--robots",
            "5",
            "--steps",
            "5",
            "--transport",
            "inproc",
        ])
        .args(["--serve", &at, "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("--serve") && !e.contains("--listen") && !e.contains("--runs"),
        "{e}"
    );
    assert!(!out.exists());
    drop(busy);

    // A bare --out name (no parent folder) serves exactly that run.
    let mut c = supervisor();
    c.current_dir(dir.join("runs"))
        .args([
            "run",
            "--robots",
            "5",
            "--steps",
            "400",
            "--tick-period-ms",
            "20",
        ])
        .args([
            "--transport",
            "inproc",
            "--serve",
            "127.0.0.1:0",
            "--out",
            "live1",
        ]);
    let mut s = Served::start(c);
    let index = get_json(&format!("{}/api/runs", s.base));
    let ids: Vec<&str> = index
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["id"].as_str().unwrap())
        .collect();
    assert_eq!(ids, ["live1"]);
    assert_eq!(index[0]["live"], true);
    assert_eq!(index[0]["reason"], "running");
    assert_eq!(
        http("GET", &format!("{}/api/runs/other", s.base), None).0,
        404
    );
    let start = Instant::now();
    while s.child.try_wait().unwrap().is_none() {
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "the run did not end"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    assert_eq!(summary(&dir.join("runs/live1"))["reason"], "completed");
    let _ = std::fs::remove_dir_all(&dir);
}

/// `supervisor render ARGS`: (exit code, stderr).
fn render(args: &[&str]) -> (Option<i32>, String) {
    let mut c = supervisor();
    c.arg("render").args(args);
    let o = c.output().unwrap();
    (
        o.status.code(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

/// `render` inside a private mount namespace whose `mnt` is a 64 KiB tmpfs (`opts`: `ro`
/// or `rw`): a full or read-only disk, for this process only.
fn render_on_tmpfs(rec: &Path, mnt: &Path, opts: &str) -> (Option<i32>, String) {
    // What the tmpfs holds afterwards is listed on standard error.
    let script = format!(
        "mount -t tmpfs -o {opts},size=64k none '{m}' || exit 99; \
         '{bin}' render '{r}' --out '{m}/x.gif' --size 160x120; code=$?; ls -A '{m}' >&2; exit $code",
        m = mnt.display(),
        bin = bin_dir().join("supervisor").display(),
        r = rec.display()
    );
    let o = std::process::Command::new("unshare")
        .args(["--mount", "sh", "-c", &script])
        .output()
        .expect("unshare (util-linux; the tests run as root, as the netns tests do)");
    (
        o.status.code(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

#[test]
fn render_refuses_what_it_cannot_draw_whole_and_never_leaves_a_file_behind() {
    let dir = scratch("readers-render");
    let rec = recorded_run(&dir, "r1", "80");
    let bytes = std::fs::read(&rec).unwrap();
    let p = |n: &str| dir.join(n);
    let s = |p: &Path| p.to_str().unwrap().to_string();
    // A byte flipped past the middle (a CRC error) and a cut file.
    let mut flipped = bytes.clone();
    let at = bytes.len() * 3 / 5;
    flipped[at] ^= 0xff;
    std::fs::write(p("crc.swarm"), &flipped).unwrap();
    std::fs::write(p("cut.swarm"), &bytes[..at]).unwrap();
    for name in ["crc", "cut"] {
        let input = s(&p(&format!("{name}.swarm")));
        let out = p(&format!("{name}.gif"));
        let (code, err) = render(&[&input, "--out", &s(&out)]);
        assert_eq!(code, Some(2), "{name}: {err}");
        assert!(
            err.contains("--partial") && err.contains("readable"),
            "{name}: {err}"
        );
        assert!(!out.exists());
        let (code, err) = render(&[&input, "--out", &s(&out), "--partial", "--every", "20"]);
        assert_eq!(code, Some(0), "{name}: {err}");
        assert!(
            err.contains("warning") && err.contains("only (--partial)"),
            "{name}: {err}"
        );
        assert!(out.exists());
    }
    let rec_s = s(&rec);
    let gif = s(&p("x.gif"));
    std::fs::write(p("zero.swarm"), b"").unwrap();
    mkfifo(&p("fifo.swarm"));
    std::fs::create_dir_all(p("folder.swarm")).unwrap();
    for (args, says) in [
        (
            vec![rec_s.clone(), "--out".into(), s(&p("nodir/x.gif"))],
            "the folder",
        ),
        (
            vec![
                rec_s.clone(),
                "--out".into(),
                gif.clone(),
                "--from".into(),
                "60".into(),
                "--to".into(),
                "20".into(),
            ],
            "--from 60 is after --to 20",
        ),
        (
            vec![
                rec_s.clone(),
                "--out".into(),
                gif.clone(),
                "--to".into(),
                "500".into(),
            ],
            "--to 500",
        ),
        (
            vec![s(&p("zero.swarm")), "--out".into(), gif.clone()],
            "empty file",
        ),
        (
            vec![s(&p("fifo.swarm")), "--out".into(), gif.clone()],
            "a FIFO",
        ),
        (
            vec![s(&p("folder.swarm")), "--out".into(), gif.clone()],
            "a folder",
        ),
        (
            vec!["/dev/zero".into(), "--out".into(), gif.clone()],
            "a character device",
        ),
    ] {
        let a: Vec<&str> = args.iter().map(String::as_str).collect();
        let (code, err) = render(&a);
        assert_eq!(code, Some(2), "{args:?}: {err}");
        assert!(err.contains(says), "{args:?}: {err}");
        assert!(!err.contains("Os {") && !err.contains("IOError"), "{err}");
    }
    assert!(!p("x.gif").exists());
    // A full disk (exit 1, the system's words) and a read-only one (bad input, exit 2):
    // nothing left on either.
    let mnt = p("mnt");
    std::fs::create_dir_all(&mnt).unwrap();
    for (opts, code, says) in [
        ("rw", 1, "No space left on device"),
        ("ro", 2, "Read-only file system"),
    ] {
        let (got, err) = render_on_tmpfs(&rec, &mnt, opts);
        assert_eq!(got, Some(code), "{opts}: {err}");
        assert!(
            err.contains(says) && err.contains("--out") && err.contains("nothing was written"),
            "{err}"
        );
        assert!(
            !err.contains("Os {") && !err.contains("GifEncodingError"),
            "{err}"
        );
        let last = err.lines().last().unwrap_or_default();
        assert!(
            last.starts_with("supervisor:"),
            "the {opts} tmpfs kept {last:?}"
        );
    }
    let leftovers: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().contains("partial"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn cli_help_says_each_default_once_and_bad_input_exits_2() {
    for sub in [
        &["serve"][..],
        &["render"],
        &["watch"],
        &["sweep"],
        &["sweep", "merge"],
        &["run"],
        &["study"],
        &["replay"],
        &["plot"],
    ] {
        let o = supervisor().args(sub).arg("--help").output().unwrap();
        let help = String::from_utf8_lossy(&o.stdout);
        for line in help.lines() {
            assert!(line.matches("[default:").count() <= 1, "{sub:?}: {line}");
        }
    }
    let dir = scratch("readers-cli");
    let o = supervisor()
        .args(["watch", "--recording"])
        .arg(recorded_run(&dir, "r1", "5"))
        .stdout(std::process::Stdio::piped())
        .output()
        .unwrap();
    assert_eq!(
        o.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let folder = dir.join("controller");
    std::fs::create_dir_all(&folder).unwrap();
    let o = supervisor()
        .args(["run", "--robots", "3", "--steps", "3", "--algorithm"])
        .arg(format!("python:{}", folder.display()))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("a folder"));
    let _ = std::fs::remove_dir_all(&dir);
}
