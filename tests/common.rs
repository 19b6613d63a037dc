//! Building the binaries once, starting runs, and looking at what they leave behind.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// The folder holding the built binaries (same profile as the tests), the Python door
/// included (`robot-agent-python`, and the supervisor's in-process door).
pub fn bin_dir() -> &'static Path {
    &built().0
}

/// A folder holding `supervisor`, `robot-agent` and `radio-medium` built without the
/// Python door, as a plain `cargo build` makes them.
pub fn bin_dir_without_python() -> &'static Path {
    &built().1
}

/// Builds the binaries twice, without the Python door and then with it (the binaries of
/// the first build are copied aside), before any test starts one: each build overwrites
/// the other's files in `target/<profile>/`. Cargo keeps both builds, so only the first
/// test run compiles twice.
fn built() -> &'static (PathBuf, PathBuf) {
    static DIRS: OnceLock<(PathBuf, PathBuf)> = OnceLock::new();
    DIRS.get_or_init(|| {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"))
            .parent()
            .unwrap()
            .to_path_buf();
        let release = !cfg!(debug_assertions);
        let target = std::env::var_os("CARGO_TARGET_DIR")
            .map(PathBuf::from)
            .unwrap_or_else(|| root.join("target"));
        let dir = target.join(if release { "release" } else { "debug" });
        let plain = dir.join("without-python");
        let build = |features: &[&str]| {
            let mut c = Command::new(env!("CARGO"));
            c.current_dir(&root).args([
                "build",
                "--bins",
                "-p",
                "supervisor",
                "-p",
                "robot-agent",
                "-p",
                "radio-medium",
            ]);
            c.args(features);
            if release {
                c.arg("--release");
            }
            // What `cargo test` sets for this crate would differ from a build in a shell
            // and make build scripts that watch it (ring's) rebuild everything after them.
            for (k, _) in std::env::vars_os() {
                let k = k.to_string_lossy().to_string();
                if k.starts_with("CARGO_PKG_")
                    || k.starts_with("CARGO_MANIFEST_")
                    || k == "CARGO_CRATE_NAME"
                    || k == "CARGO_PRIMARY_PACKAGE"
                {
                    c.env_remove(k);
                }
            }
            let st = c.status().expect("running cargo build");
            assert!(st.success(), "building the binaries failed ({features:?})");
        };
        build(&[]);
        std::fs::create_dir_all(&plain).unwrap();
        for b in ["supervisor", "robot-agent", "radio-medium"] {
            let to = plain.join(b);
            let _ = std::fs::remove_file(&to);
            std::fs::copy(dir.join(b), &to).unwrap_or_else(|e| panic!("copying {b}: {e}"));
        }
        build(&["--features", "robot-agent/python"]);
        (dir, plain)
    })
}

/// The Python that holds the official clients the tests play outsiders with
/// (`eclipse-zenoh`, `iceoryx2`): `.ci/run` installs them in a venv of their own and names
/// it in `SWARM_CI_PYTHON`; otherwise the `python3` on PATH.
pub fn client_python(module: &str) -> Command {
    let python = std::env::var_os("SWARM_CI_PYTHON").map_or_else(
        || PathBuf::from("python3"),
        |v| PathBuf::from(v).join("bin/python3"),
    );
    let ok = Command::new(&python)
        .args(["-c", &format!("import {module}")])
        .status()
        .is_ok_and(|s| s.success());
    assert!(
        ok,
        "{} with the Python package `{module}` is needed (.ci/run installs it)",
        python.display()
    );
    Command::new(python)
}

/// A fresh, empty scratch folder for one test.
pub fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("swarm-it-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A `supervisor` command with the test's binaries.
pub fn supervisor() -> Command {
    let mut c = Command::new(bin_dir().join("supervisor"));
    c.env("SWARM_BIN_DIR", bin_dir());
    c
}

/// Runs the supervisor to the end with `args`.
pub fn run(args: &[&str]) -> Output {
    let mut c = supervisor();
    c.args(args);
    let out = c.output().expect("starting supervisor");
    if !out.status.success() {
        eprintln!(
            "supervisor {args:?} failed: {}\n{}{}",
            out.status,
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
    }
    out
}

/// A supervisor started in the background; killed and reaped if the test fails.
pub struct Running {
    /// The child.
    pub child: Child,
    /// The folder after `--out`, if the arguments name one.
    out: Option<PathBuf>,
}

impl Running {
    /// Starts `supervisor args` in the background.
    pub fn start(args: &[&str]) -> Self {
        let mut c = supervisor();
        c.args(args);
        Self::spawn(c)
    }

    /// Starts `c`, a supervisor command, in the background.
    pub fn spawn(mut c: Command) -> Self {
        c.stdout(Stdio::null()).stderr(Stdio::inherit());
        let args: Vec<&std::ffi::OsStr> = c.get_args().collect();
        let out = args
            .windows(2)
            .find(|w| w[0] == "--out")
            .map(|w| PathBuf::from(w[1]));
        Self {
            child: c.spawn().expect("starting supervisor"),
            out,
        }
    }

    /// Starts `supervisor run --robots <robots> --steps 1000000 <extra> --out <out>`: a
    /// run that goes on until the test stops it.
    pub fn long_run(robots: u32, extra: &[&str], out: &Path) -> Self {
        let robots = robots.to_string();
        let mut args = vec!["run", "--robots", &robots, "--steps", "1000000"];
        args.extend_from_slice(extra);
        args.extend(["--out", out.to_str().unwrap()]);
        Self::start(&args)
    }

    /// Takes over a supervisor the test started itself, its run folder `out`.
    pub fn adopt(child: Child, out: &Path) -> Self {
        Self {
            child,
            out: Some(out.to_path_buf()),
        }
    }

    /// Sends `sig`, waits for it to exit (watchdog: 60 s) and returns what it wrote on
    /// its piped stdout and stderr.
    pub fn stop_with_output(&mut self, sig: nix::sys::signal::Signal) -> Output {
        fn drain(
            r: Option<impl std::io::Read + Send + 'static>,
        ) -> std::thread::JoinHandle<Vec<u8>> {
            std::thread::spawn(move || {
                let mut v = vec![];
                if let Some(mut r) = r {
                    let _ = r.read_to_end(&mut v);
                }
                v
            })
        }
        let out = drain(self.child.stdout.take());
        let err = drain(self.child.stderr.take());
        let status = self.stop(sig);
        Output {
            status,
            stdout: out.join().unwrap_or_default(),
            stderr: err.join().unwrap_or_default(),
        }
    }

    /// Its pid.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Sends a signal.
    pub fn signal(&self, sig: nix::sys::signal::Signal) {
        nix::sys::signal::kill(nix::unistd::Pid::from_raw(self.pid() as i32), sig).unwrap();
    }

    /// Waits for it to exit (watchdog: 60 s).
    pub fn wait(&mut self) -> std::process::ExitStatus {
        let start = Instant::now();
        loop {
            if let Some(s) = self.child.try_wait().unwrap() {
                return s;
            }
            assert!(
                start.elapsed() < Duration::from_secs(60),
                "supervisor did not exit"
            );
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// Sends `sig` and waits for it to exit (watchdog: 60 s).
    pub fn stop(&mut self, sig: nix::sys::signal::Signal) -> std::process::ExitStatus {
        self.signal(sig);
        self.wait()
    }

    /// Waits until its `metrics.csv` holds more than `rows` rows (watchdog: 60 s).
    pub fn wait_for_rows(&self, rows: usize) {
        let out = self.out.as_ref().expect("a run started with --out");
        let metrics = out.join("metrics.csv");
        eventually(
            &format!("the run has recorded more than {rows} ticks"),
            Duration::from_secs(60),
            || rows_so_far(&metrics) > rows,
        );
    }

    /// Waits until its `robots` robot processes are all up (watchdog: 60 s).
    pub fn wait_for_fleet(&self, robots: usize) {
        eventually("the fleet is up", Duration::from_secs(60), || {
            robot_pids(self.pid()).len() == robots
        });
    }
}

impl Drop for Running {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Polls `cond` until it holds (watchdog: `limit`); panics with `what` otherwise.
pub fn eventually(what: &str, limit: Duration, cond: impl FnMut() -> bool) {
    eventually_or(what, limit, cond, String::new);
}

/// [`eventually`], whose failure also says what `detail` finds then.
pub fn eventually_or(
    what: &str,
    limit: Duration,
    mut cond: impl FnMut() -> bool,
    detail: impl FnOnce() -> String,
) {
    let start = Instant::now();
    while !cond() {
        if start.elapsed() >= limit {
            panic!("timed out waiting until {what}{}", detail());
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// Every pid in /proc now.
fn all_pids() -> Vec<u32> {
    std::fs::read_dir("/proc").map_or_else(
        |_| Vec::new(),
        |entries| {
            entries
                .flatten()
                .filter_map(|e| e.file_name().to_str()?.parse().ok())
                .collect()
        },
    )
}

/// Pids and names of the live processes started by supervisor `pid` (they carry
/// `--parent-pid <pid>` on their command line).
pub fn children_of_run(pid: u32) -> Vec<(u32, String)> {
    let mut out = vec![];
    for p in all_pids() {
        let Ok(cmd) = std::fs::read(format!("/proc/{p}/cmdline")) else {
            continue;
        };
        let args: Vec<String> = cmd
            .split(|&b| b == 0)
            .map(|a| String::from_utf8_lossy(a).into_owned())
            .collect();
        if args
            .windows(2)
            .any(|w| w[0] == "--parent-pid" && w[1] == pid.to_string())
        {
            // A zombie still counts: it was not reaped.
            let mut name = Path::new(&args[0])
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            // A forked robot carries its fork server's command line; its name tells them
            // apart (`robot-<id>`).
            if args.iter().any(|a| a == "--fork-server") && forked_robot_id(p).is_none() {
                name = "fork-server".into();
            }
            out.push((p, name));
        }
    }
    out
}

/// Waits until no process of supervisor `pid`'s run is left (watchdog: 60 s, for the
/// medium's cleanup after a SIGKILLed supervisor on a loaded machine); on timeout says
/// which are left, their state and cgroup.
pub fn assert_no_process_left(pid: u32) {
    let start = Instant::now();
    loop {
        let left = children_of_run(pid);
        if left.is_empty() {
            return;
        }
        if start.elapsed() > Duration::from_secs(60) {
            let described: Vec<String> = left
                .iter()
                .map(|(p, name)| {
                    let read = |f: &str| std::fs::read_to_string(format!("/proc/{p}/{f}"));
                    let state = read("stat").ok().and_then(|s| {
                        Some(
                            s.rsplit_once(") ")?
                                .1
                                .split(' ')
                                .take(2)
                                .collect::<Vec<_>>()
                                .join(" ppid "),
                        )
                    });
                    let cgroup = read("cgroup").unwrap_or_default();
                    let v2 = cgroup.lines().find(|l| l.starts_with("0::")).unwrap_or("?");
                    format!("{p} {name} state {} cgroup {v2}", state.unwrap_or_default())
                })
                .collect();
            panic!("processes of the run still alive after 60 s: {described:?}");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// Waits until no process and no iceoryx2 file of supervisor `pid`'s run is left
/// (watchdog: 20 s each).
pub fn assert_nothing_left(pid: u32) {
    assert_no_process_left(pid);
    // Which files, and how old: what a failure needs to be traced to its writer.
    let detail = || {
        let left = run_files(pid);
        let some: Vec<String> = left
            .iter()
            .take(8)
            .map(|p| {
                let age = std::fs::metadata(p)
                    .and_then(|m| m.modified())
                    .ok()
                    .and_then(|t| t.elapsed().ok());
                format!("{} ({age:?} old)", p.display())
            })
            .collect();
        format!(": {} left, e.g. {some:?}", left.len())
    };
    eventually_or(
        &format!("no iceoryx2 file of the run of supervisor {pid} is left"),
        Duration::from_secs(20),
        || run_files(pid).is_empty(),
        detail,
    );
}

/// iceoryx2 files of runs started by supervisor `pid`.
pub fn run_files(pid: u32) -> Vec<PathBuf> {
    let stem = format!("swarm_{pid}_");
    let mut out = vec![];
    fn walk(d: &Path, stem: &str, out: &mut Vec<PathBuf>) {
        let Ok(rd) = std::fs::read_dir(d) else { return };
        for e in rd.flatten() {
            let p = e.path();
            if p.is_dir() {
                walk(&p, stem, out);
            } else if e.file_name().to_string_lossy().starts_with(stem) {
                out.push(p);
            }
        }
    }
    walk(Path::new("/dev/shm"), &stem, &mut out);
    walk(Path::new("/tmp/iceoryx2"), &stem, &mut out);
    out
}

/// Runs `supervisor run --transport <transport> --poses --out <out> <args>` to the end and
/// returns its `poses.csv`; asserts it succeeded without a deadline miss (a miss would
/// break determinism, which is what the poses are compared for).
pub fn poses_of_run(args: &[&str], transport: &str, out: &Path) -> Vec<u8> {
    let mut a: Vec<&str> = vec![
        "run",
        "--transport",
        transport,
        "--poses",
        "--out",
        out.to_str().unwrap(),
    ];
    a.extend_from_slice(args);
    let o = run(&a);
    assert!(o.status.success(), "{transport} {args:?}");
    assert_eq!(
        summary(out)["deadline_misses"],
        0,
        "a deadline miss would break determinism"
    );
    std::fs::read(out.join("poses.csv")).unwrap()
}

/// The rows of a CSV file as string records, header excluded.
pub fn csv_rows(path: &Path) -> Vec<csv::StringRecord> {
    let mut r = csv::Reader::from_path(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    r.records().map(|x| x.unwrap()).collect()
}

/// Column `name` of a run folder's `metrics.csv`, one whole number per tick, found by its
/// header (never by position: columns are added at the end over time).
pub fn metric_column(dir: &Path, name: &str) -> Vec<u64> {
    let path = dir.join("metrics.csv");
    let mut r = csv::Reader::from_path(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let at = r
        .headers()
        .unwrap()
        .iter()
        .position(|h| h == name)
        .unwrap_or_else(|| panic!("{}: no column {name}", path.display()));
    r.records()
        .map(|x| x.unwrap()[at].parse().unwrap())
        .collect()
}

/// The columns `names` of a run folder's `metrics.csv`, every row, as written.
pub fn metric_columns(dir: &Path, names: &[&str]) -> Vec<Vec<String>> {
    csv_columns(&dir.join("metrics.csv"), names)
}

/// The columns `names` of the CSV file at `path`, found by header, every row, as written.
pub fn csv_columns(path: &Path, names: &[&str]) -> Vec<Vec<String>> {
    let mut r = csv::Reader::from_path(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let header = r.headers().unwrap().clone();
    let at: Vec<usize> = names
        .iter()
        .map(|n| {
            header
                .iter()
                .position(|h| h == *n)
                .unwrap_or_else(|| panic!("{}: no column {n}", path.display()))
        })
        .collect();
    r.records()
        .map(|x| {
            let x = x.unwrap();
            at.iter().map(|&i| x[i].to_string()).collect()
        })
        .collect()
}

/// The run `args` over iceoryx2 and in process, each with `--poses` in `dir/<transport>`
/// and `--radio-log dir/<transport>.csv`: asserts both give the same poses and the same
/// radio log, and returns the poses and the log's path of each (iceoryx2 first).
pub fn twin_runs_with_radio_logs(dir: &Path, args: &[&str]) -> Vec<(Vec<u8>, PathBuf)> {
    let runs: Vec<(Vec<u8>, PathBuf)> = ["iceoryx2", "inproc"]
        .iter()
        .map(|t| {
            let log = dir.join(format!("{t}.csv"));
            let mut a = args.to_vec();
            a.extend(["--radio-log", log.to_str().unwrap()]);
            (poses_of_run(&a, t, &dir.join(t)), log)
        })
        .collect();
    assert!(
        runs[0].0 == runs[1].0,
        "poses.csv differ between iceoryx2 and inproc"
    );
    let logs: Vec<Vec<u8>> = runs.iter().map(|r| std::fs::read(&r.1).unwrap()).collect();
    assert!(logs[0] == logs[1], "the radio logs differ");
    runs
}

/// `summary.json` of a run folder.
pub fn summary(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
}

/// Asserts `metrics.csv` has exactly one row per tick, 0 first, `n` rows.
pub fn assert_one_row_per_tick(dir: &Path, n: usize) {
    let rows = csv_rows(&dir.join("metrics.csv"));
    assert_eq!(rows.len(), n, "metrics.csv rows");
    for (i, r) in rows.iter().enumerate() {
        assert_eq!(r[0].parse::<usize>().unwrap(), i, "tick column");
    }
}

/// Pids of the robot processes of supervisor `pid`, by robot id.
pub fn robot_pids(pid: u32) -> std::collections::BTreeMap<u32, u32> {
    let mut out = std::collections::BTreeMap::new();
    for (p, name) in children_of_run(pid) {
        if name != "robot-agent" && name != "robot-agent-python" {
            continue;
        }
        let Ok(cmd) = std::fs::read(format!("/proc/{p}/cmdline")) else {
            continue;
        };
        let text = String::from_utf8_lossy(&cmd);
        if let Some(id) = text
            .split("\"id\":")
            .nth(1)
            .and_then(|r| r.split(|c: char| !c.is_ascii_digit()).next())
            .and_then(|d| d.parse().ok())
            .or_else(|| forked_robot_id(p))
        {
            out.insert(id, p);
        }
    }
    out
}

/// The id of robot process `pid` if a fork server forked it: it has no `--config` of
/// its own, and names itself `robot-<id>`.
pub fn forked_robot_id(pid: u32) -> Option<u32> {
    let comm = std::fs::read_to_string(format!("/proc/{pid}/comm")).ok()?;
    comm.trim_end().strip_prefix("robot-")?.parse().ok()
}

/// The id of robot process `pid`: from its `--config`, or its name when it was forked.
pub fn robot_id_of(pid: u32) -> Option<u32> {
    let cmd = std::fs::read(format!("/proc/{pid}/cmdline")).ok()?;
    let args: Vec<String> = cmd
        .split(|&b| b == 0)
        .map(|a| String::from_utf8_lossy(a).into_owned())
        .collect();
    match args.windows(2).find(|w| w[0] == "--config") {
        Some(w) => {
            let v: serde_json::Value = serde_json::from_str(&w[1]).ok()?;
            Some(v["id"].as_u64()? as u32)
        }
        None => forked_robot_id(pid),
    }
}

/// Pid of the medium of supervisor `pid`.
pub fn medium_pid(pid: u32) -> Option<u32> {
    children_of_run(pid)
        .into_iter()
        .find(|(_, n)| n == "radio-medium")
        .map(|(p, _)| p)
}

/// Children of `pid` that are zombies (exited, not reaped).
pub fn zombies_of(pid: u32) -> Vec<u32> {
    let mut out = vec![];
    for p in all_pids() {
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{p}/stat")) else {
            continue;
        };
        // Fields after the parenthesised name: state, ppid, ...
        let Some(rest) = stat.rsplit_once(')').map(|(_, r)| r.trim().to_string()) else {
            continue;
        };
        let f: Vec<&str> = rest.split_whitespace().collect();
        if f.len() > 1 && f[0] == "Z" && f[1] == pid.to_string() {
            out.push(p);
        }
    }
    out
}

/// Number of data rows in a CSV file written so far (0 if absent).
pub fn rows_so_far(path: &Path) -> usize {
    std::fs::read_to_string(path).map_or(0, |t| t.lines().count().saturating_sub(1))
}

/// Sends `sig` to process `pid`.
pub fn signal_pid(pid: u32, sig: nix::sys::signal::Signal) {
    let _ = nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid as i32), sig);
}
