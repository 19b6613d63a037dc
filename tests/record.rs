//! Recordings: `run --record`, `replay` and `watch` with the real binaries.

use crate::common::*;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};
use supervisor::observe::scene::{GROUND, LINK, PALETTE};

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn stderr(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn stdout(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// "readable up to tick T" → T.
fn readable_up_to(text: &str) -> Option<u64> {
    let at = text.find("readable up to tick ")? + "readable up to tick ".len();
    text[at..]
        .split(|c: char| !c.is_ascii_digit())
        .next()?
        .parse()
        .ok()
}

#[test]
fn a_recorded_run_replays_to_byte_identical_metrics_and_the_same_summary() {
    let dir = scratch("record-replay");
    let (f, d, d2) = (
        dir.join("run.swarm"),
        dir.join("live"),
        dir.join("replayed"),
    );
    let o = run(&[
        "run",
        "--robots",
        "8",
        "--steps",
        "60",
        "--transport",
        "iceoryx2",
        // Faults, so the recording holds kill, death and respawn events too.
        "--kill",
        "2@10",
        "--kill",
        "#2@30",
        "--respawn-after",
        "5",
        "--record",
        s(&f),
        "--out",
        s(&d),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        d.join("recording.swarm").exists(),
        "the run folder links to the recording"
    );
    let o = run(&["replay", s(&f), "--out", s(&d2)]);
    assert!(o.status.success(), "{}", stderr(&o));
    for file in ["metrics.csv", "scenario.toml", "events.csv"] {
        let a = std::fs::read(d.join(file)).unwrap();
        let b = std::fs::read(d2.join(file)).unwrap_or_else(|e| panic!("{file}: {e}"));
        assert!(a == b, "{file} differs between the live run and its replay");
    }
    assert_one_row_per_tick(&d2, 61);
    assert_eq!(
        summary(&d),
        summary(&d2),
        "summary.json: the end record carries the wall-clock fields"
    );
    assert!(
        stdout(&o).contains("identical to the live run's"),
        "{}",
        stdout(&o)
    );

    // With poses, over the in-process transport: poses.csv too.
    let (f, d, d2) = (
        dir.join("poses.swarm"),
        dir.join("live-poses"),
        dir.join("replayed-poses"),
    );
    let o = run(&[
        "run",
        "--robots",
        "20",
        "--steps",
        "100",
        "--transport",
        "inproc",
        "--poses",
        "--record",
        s(&f),
        "--out",
        s(&d),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = run(&["replay", s(&f), "--out", s(&d2)]);
    assert!(o.status.success(), "{}", stderr(&o));
    for file in ["metrics.csv", "poses.csv"] {
        assert!(
            std::fs::read(d.join(file)).unwrap() == std::fs::read(d2.join(file)).unwrap(),
            "{file} differs"
        );
    }
    // An existing recording is never overwritten.
    let o = run(&[
        "run",
        "--robots",
        "4",
        "--steps",
        "5",
        "--transport",
        "inproc",
        "--record",
        s(&f),
        "--out",
        s(&dir.join("again")),
    ]);
    assert!(!o.status.success());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_cut_recording_is_refused_with_its_last_tick_and_partial_replays_that_much() {
    let dir = scratch("record-cut");
    let (f, d) = (dir.join("run.swarm"), dir.join("live"));
    let o = run(&[
        "run",
        "--robots",
        "8",
        "--steps",
        "200",
        "--transport",
        "inproc",
        "--record",
        s(&f),
        "--out",
        s(&d),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let bytes = std::fs::read(&f).unwrap();
    let live: Vec<String> = std::fs::read_to_string(d.join("metrics.csv"))
        .unwrap()
        .lines()
        .map(String::from)
        .collect();
    for (i, cut) in [bytes.len() / 3, bytes.len() / 2 + 7, bytes.len() - 1]
        .into_iter()
        .enumerate()
    {
        let g = dir.join(format!("cut{i}.swarm"));
        std::fs::write(&g, &bytes[..cut]).unwrap();
        let o = run(&[
            "replay",
            s(&g),
            "--out",
            s(&dir.join(format!("refused{i}"))),
        ]);
        assert_eq!(o.status.code(), Some(1), "a damaged recording is an error");
        let t = readable_up_to(&stderr(&o)).unwrap_or_else(|| panic!("no tick in: {}", stderr(&o)));
        assert!(stderr(&o).contains("--partial"), "{}", stderr(&o));
        let out = dir.join(format!("partial{i}"));
        let o = run(&["replay", s(&g), "--partial", "--out", s(&out)]);
        assert!(o.status.success(), "{}", stderr(&o));
        let got: Vec<String> = std::fs::read_to_string(out.join("metrics.csv"))
            .unwrap()
            .lines()
            .map(String::from)
            .collect();
        assert_eq!(got.len() as u64, t + 2, "header and ticks 0..={t}");
        assert_eq!(
            got[..],
            live[..got.len()],
            "the readable ticks are the live run's"
        );
        assert_eq!(summary(&out)["reason"], "partial-recording");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_run_killed_with_sigkill_leaves_a_recording_readable_to_its_last_tick() {
    let dir = scratch("record-kill");
    let (f, d) = (dir.join("run.swarm"), dir.join("live"));
    let mut sup = Running::long_run(8, &["--record", s(&f)], &d);
    let metrics = d.join("metrics.csv");
    sup.wait_for_rows(39);
    let _ = sup.stop(nix::sys::signal::Signal::SIGKILL);
    assert_no_process_left(sup.pid());
    let o = run(&["replay", s(&f), "--out", s(&dir.join("refused"))]);
    assert_eq!(o.status.code(), Some(1));
    let t = readable_up_to(&stderr(&o)).unwrap_or_else(|| panic!("{}", stderr(&o)));
    // The recording is written right after metrics.csv, so a kill between the two
    // leaves it at most one tick behind.
    let rows = rows_so_far(&metrics) as u64;
    assert!(
        t >= 38 && t + 2 >= rows,
        "readable up to tick {t}, metrics.csv has {rows} rows"
    );
    let out = dir.join("partial");
    let o = run(&["replay", s(&f), "--partial", "--out", s(&out)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let live = std::fs::read_to_string(&metrics).unwrap();
    let got = std::fs::read_to_string(out.join("metrics.csv")).unwrap();
    assert_eq!(got.lines().count() as u64, t + 2);
    assert!(
        live.starts_with(&got),
        "the replayed rows are the live run's"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// A private tmux server for one test, killed when dropped.
struct Tmux {
    socket: String,
}

impl Tmux {
    /// Fails the test when tmux is missing (`.ci/provision` installs it): a watch test
    /// never passes without having watched.
    fn require() {
        let ok = Command::new("tmux")
            .arg("-V")
            .output()
            .is_ok_and(|o| o.status.success());
        assert!(
            ok,
            "tmux is not installed (bash .ci/provision, or apt-get install tmux)"
        );
    }

    fn new(name: &str) -> Self {
        Self {
            socket: format!("swarm-it-{}-{name}", std::process::id()),
        }
    }

    fn cmd(&self, args: &[&str]) -> std::process::Output {
        Command::new("tmux")
            .arg("-L")
            .arg(&self.socket)
            .args(args)
            .output()
            .expect("running tmux")
    }

    fn start(&self, command: &str) {
        let o = self.cmd(&[
            "new-session",
            "-d",
            "-s",
            "w",
            "-x",
            "120",
            "-y",
            "40",
            command,
        ]);
        assert!(o.status.success(), "tmux new-session: {}", stderr(&o));
    }

    fn screen(&self) -> String {
        stdout(&self.cmd(&["capture-pane", "-p", "-t", "w"]))
    }

    /// The screen with its colours, as escape sequences.
    fn colours(&self) -> String {
        stdout(&self.cmd(&["capture-pane", "-p", "-e", "-t", "w"]))
    }

    fn keys(&self, keys: &[&str]) {
        let mut a = vec!["send-keys", "-t", "w"];
        a.extend_from_slice(keys);
        assert!(self.cmd(&a).status.success());
    }

    fn alive(&self) -> bool {
        self.cmd(&["has-session", "-t", "w"]).status.success()
    }

    /// The pid of the pane's process (the command, when started with `exec`).
    fn pane_pid(&self) -> u32 {
        let o = self.cmd(&["display-message", "-p", "-t", "w", "#{pane_pid}"]);
        stdout(&o)
            .trim()
            .parse()
            .unwrap_or_else(|_| panic!("no pane pid: {}", stdout(&o)))
    }

    /// Kills the session: its terminal goes away.
    fn kill_session(&self) {
        let _ = self.cmd(&["kill-session", "-t", "w"]);
    }

    fn wait_screen(&self, what: &str, needle: &str) {
        eventually(what, Duration::from_secs(20), || {
            self.screen().contains(needle)
        });
    }

    /// The tick on the view's first line.
    fn tick(&self) -> Option<u64> {
        let screen = self.screen();
        let first = screen.lines().next()?;
        let at = first.find("tick ")? + 5;
        first[at..]
            .split(|c: char| !c.is_ascii_digit())
            .next()?
            .parse()
            .ok()
    }

    fn wait_tick(&self, what: &str, cond: impl Fn(u64) -> bool) -> u64 {
        let start = Instant::now();
        loop {
            if let Some(t) = self.tick() {
                if cond(t) {
                    return t;
                }
            }
            assert!(
                start.elapsed() < Duration::from_secs(20),
                "timed out waiting until {what}; screen:\n{}",
                self.screen()
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

impl Drop for Tmux {
    fn drop(&mut self) {
        let _ = self.cmd(&["kill-server"]);
    }
}

#[test]
fn watch_in_tmux_plays_pauses_steps_seeks_and_quits() {
    Tmux::require();
    let dir = scratch("watch-tmux");
    let f = dir.join("run.swarm");
    let o = run(&[
        "run",
        "--robots",
        "12",
        "--steps",
        "3000",
        "--transport",
        "inproc",
        "--record",
        s(&f),
        "--out",
        s(&dir.join("live")),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let tm = Tmux::new("watch");
    tm.start(&format!(
        "{} watch --recording {} --speed 40",
        s(&bin_dir().join("supervisor")),
        s(&f)
    ));
    let t1 = tm.wait_tick("the view shows a tick", |_| true);
    let t2 = tm.wait_tick("the tick advances", |t| t > t1 + 5);
    assert!(tm.screen().contains("playing"), "{}", tm.screen());
    assert!(tm.screen().contains("alive 12/12"), "{}", tm.screen());
    // The robots of the first sub-swarm in its colour, on the white ground, as the browser
    // and the video draw them (24-bit colour, which tmux keeps).
    let rgb = |c: [u8; 3]| format!("{};{};{}", c[0], c[1], c[2]);
    let colours = tm.colours();
    for (what, code) in [
        ("sub-swarm 0", format!("38;2;{}", rgb(PALETTE[0]))),
        ("ground", format!("48;2;{}", rgb(GROUND))),
        ("links", format!("38;2;{}", rgb(LINK))),
    ] {
        assert!(colours.contains(&code), "{what} ({code}):\n{colours}");
    }
    tm.keys(&["Space"]);
    let paused = tm.wait_tick("paused", |t| t >= t2 && tm.screen().contains("paused"));
    std::thread::sleep(Duration::from_millis(400));
    assert_eq!(tm.tick(), Some(paused), "paused: the tick stands still");
    tm.keys(&["Right"]);
    tm.wait_tick("one step forward", |t| t == paused + 1);
    tm.keys(&["Left", "Left"]);
    tm.wait_tick("two steps back", |t| t + 1 == paused);
    tm.keys(&["End"]);
    tm.wait_tick("the last tick", |t| t == 3000);
    tm.keys(&["Home"]);
    tm.wait_tick("the first tick", |t| t == 0);
    tm.keys(&["+"]);
    tm.wait_tick("a seek forward", |t| t == 150);
    tm.keys(&["q"]);
    eventually("q closes the view", Duration::from_secs(10), || !tm.alive());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn watch_in_tmux_follows_a_running_run_by_its_folder() {
    Tmux::require();
    let dir = scratch("watch-live");
    let d = dir.join("live");
    let mut sup = Running::long_run(8, &["--record", s(&d.join("recording.swarm"))], &d);
    eventually(
        "the run's recording exists",
        Duration::from_secs(60),
        || d.join("recording.swarm").exists(),
    );
    let tm = Tmux::new("live");
    tm.start(&format!(
        "{} watch --run {}",
        s(&bin_dir().join("supervisor")),
        s(&d)
    ));
    let t1 = tm.wait_tick("the view shows the run", |_| true);
    tm.wait_tick("the view follows the run", |t| t > t1 + 10);
    assert!(tm.screen().contains("following"), "{}", tm.screen());
    tm.keys(&["q"]);
    eventually("q closes the view", Duration::from_secs(10), || !tm.alive());
    let _ = sup.stop(nix::sys::signal::Signal::SIGTERM);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Whether process `pid` has exited (gone, or a zombie nobody reaped yet).
fn exited(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat")).map_or(true, |st| {
        st.rsplit_once(')')
            .is_some_and(|(_, rest)| rest.trim_start().starts_with('Z'))
    })
}

#[test]
fn watch_ends_when_its_terminal_goes_away() {
    Tmux::require();
    let dir = scratch("watch-hangup");
    let f = dir.join("run.swarm");
    let o = run(&[
        "run",
        "--robots",
        "6",
        "--steps",
        "2000",
        "--transport",
        "inproc",
        "--record",
        s(&f),
        "--out",
        s(&dir.join("live")),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let tm = Tmux::new("hangup");
    tm.start(&format!(
        "exec {} watch --recording {} --speed 5",
        s(&bin_dir().join("supervisor")),
        s(&f)
    ));
    tm.wait_tick("the view shows a tick", |_| true);
    let pid = tm.pane_pid();
    tm.kill_session();
    let gone = std::panic::catch_unwind(|| {
        eventually(
            "the watcher exits after its terminal went away",
            Duration::from_secs(20),
            || exited(pid),
        )
    });
    if gone.is_err() {
        signal_pid(pid, nix::sys::signal::Signal::SIGKILL);
        panic!("supervisor watch (pid {pid}) outlived its terminal");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn run_watch_prints_progress_after_q_and_ends_interrupted_when_its_terminal_goes_away() {
    Tmux::require();
    let dir = scratch("run-watch-hangup");
    let d = dir.join("live");
    let tm = Tmux::new("run-watch");
    tm.start(&format!(
        "exec {} run --robots 4 --steps 1000000 --tick-period-ms 5 --watch --bin-dir {} --out {}",
        s(&bin_dir().join("supervisor")),
        s(bin_dir()),
        s(&d)
    ));
    tm.wait_tick("the view shows the run", |_| true);
    let pid = tm.pane_pid();
    tm.keys(&["q"]);
    tm.wait_screen(
        "the terminal is back and says the run goes on",
        "the run goes on",
    );
    tm.wait_screen("the progress line shows a tick", " of 1000000");
    assert!(tm.alive(), "q closes the view, not the run");
    tm.kill_session();
    let gone = std::panic::catch_unwind(|| {
        eventually(
            "the run exits after its terminal went away",
            Duration::from_secs(30),
            || exited(pid),
        )
    });
    if gone.is_err() {
        signal_pid(pid, nix::sys::signal::Signal::SIGKILL);
        panic!("supervisor run --watch (pid {pid}) outlived its terminal");
    }
    assert_eq!(summary(&d)["reason"], "interrupted");
    assert_nothing_left(pid);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_record_paths_and_garbage_recordings_exit_2_and_write_nothing() {
    let dir = scratch("record-bad-input");
    let base = [
        "run",
        "--robots",
        "4",
        "--steps",
        "5",
        "--transport",
        "inproc",
    ];
    for (record, out) in [
        (dir.join("missing").join("x.swarm"), dir.join("o1")),
        (dir.join("o2").join("metrics.csv"), dir.join("o2")),
        (dir.join("o3").join("sub").join("x.swarm"), dir.join("o3")),
    ] {
        let mut a = base.to_vec();
        a.extend(["--record", s(&record), "--out", s(&out)]);
        let o = run(&a);
        assert_eq!(o.status.code(), Some(2), "{record:?}: {}", stderr(&o));
        assert!(stderr(&o).contains("--record"), "{}", stderr(&o));
        assert!(!out.exists(), "{record:?}: --out was created");
        assert!(!record.exists());
    }
    let garbage = dir.join("garbage.swarm");
    std::fs::write(&garbage, b"this is not a recording\n".repeat(100)).unwrap();
    let folder = dir.join("folder.swarm");
    std::fs::create_dir(&folder).unwrap();
    for f in [&garbage, &folder] {
        let out = dir.join("replayed");
        let o = run(&["replay", s(f), "--out", s(&out)]);
        assert_eq!(o.status.code(), Some(2), "replay {f:?}: {}", stderr(&o));
        assert!(!out.exists(), "replay {f:?} wrote its folder");
        let o = run(&["watch", "--recording", s(f)]);
        assert_eq!(o.status.code(), Some(2), "watch {f:?}: {}", stderr(&o));
    }
    // A FIFO is refused at once, not opened (an open blocks past every signal).
    let fifo = dir.join("fifo.swarm");
    assert!(std::process::Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .unwrap()
        .success());
    let mut r = Running::start(&["replay", s(&fifo), "--out", s(&dir.join("replayed"))]);
    assert_eq!(r.wait().code(), Some(2), "replay of a FIFO");
    // In a terminal too, garbage is refused before the view opens.
    Tmux::require();
    {
        let tm = Tmux::new("garbage");
        tm.start(&format!(
            "{} watch --recording {}; echo exit=$?; sleep 60",
            s(&bin_dir().join("supervisor")),
            s(&garbage)
        ));
        tm.wait_screen("watch refuses the garbage and exits 2", "exit=2");
        assert!(
            tm.screen().contains("not a readable recording"),
            "{}",
            tm.screen()
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// `watch --run DIR` works on any run folder: without a recording it follows
/// `metrics.csv`, a line per new tick, and ends with the run's reason — for a finished run
/// at once, for a live one when the run ends.
#[test]
fn watch_follows_a_run_folder_without_a_recording_from_its_metrics() {
    let dir = scratch("watch-metrics");
    let done = dir.join("done");
    assert!(run(&[
        "run",
        "--robots",
        "8",
        "--steps",
        "50",
        "--transport",
        "inproc",
        "--out",
        s(&done)
    ])
    .status
    .success());
    let o = run(&["watch", "--run", s(&done)]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(0), "{text}");
    assert!(text.contains("no recording"), "{text}");
    assert!(text.contains("tick 50: alive 8"), "{text}");
    assert!(text.contains("run ended: completed"), "{text}");

    let live = dir.join("live");
    let mut r = Running::long_run(4, &["--tick-period-ms", "5"], &live);
    r.wait_for_rows(5);
    let mut w = supervisor()
        .args(["watch", "--run", s(&live)])
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let stdout = w.stdout.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    let reader = std::thread::spawn(move || {
        use std::io::BufRead;
        for line in std::io::BufReader::new(stdout)
            .lines()
            .map_while(Result::ok)
        {
            let _ = tx.send(line);
        }
    });
    let first_tick = rx
        .iter()
        .find(|l| l.starts_with("tick "))
        .expect("a tick line while the run goes");
    assert!(first_tick.contains("alive 4"), "{first_tick}");
    r.stop(nix::sys::signal::Signal::SIGTERM);
    let start = Instant::now();
    let status = loop {
        if let Some(s) = w.try_wait().unwrap() {
            break s;
        }
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "watch did not end with the run"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(status.success());
    reader.join().unwrap();
    let rest: Vec<String> = rx.try_iter().collect();
    assert!(
        rest.iter().any(|l| l == "run ended: interrupted"),
        "{rest:?}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
