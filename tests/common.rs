//! Building the binaries once, starting runs, and looking at what they leave behind.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// The folder holding the built binaries (same profile as the tests).
pub fn bin_dir() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf();
        let release = !cfg!(debug_assertions);
        let mut c = Command::new(env!("CARGO"));
        c.current_dir(&root).args(["build", "--bins", "-p", "supervisor", "-p", "robot-agent", "-p", "radio-medium"]);
        if release {
            c.arg("--release");
        }
        let st = c.status().expect("running cargo build");
        assert!(st.success(), "building the binaries failed");
        let target = std::env::var_os("CARGO_TARGET_DIR").map(PathBuf::from).unwrap_or_else(|| root.join("target"));
        target.join(if release { "release" } else { "debug" })
    })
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
        eprintln!("supervisor {args:?} failed: {}\n{}", out.status, String::from_utf8_lossy(&out.stderr));
    }
    out
}

/// A supervisor started in the background; killed and reaped if the test fails.
pub struct Running {
    /// The child.
    pub child: Child,
}

impl Running {
    /// Starts `supervisor args` in the background.
    pub fn start(args: &[&str]) -> Self {
        let mut c = supervisor();
        c.args(args).stdout(Stdio::null()).stderr(Stdio::inherit());
        Self { child: c.spawn().expect("starting supervisor") }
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
            assert!(start.elapsed() < Duration::from_secs(60), "supervisor did not exit");
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

impl Drop for Running {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Polls `cond` until it holds (watchdog: `limit`); panics with `what` otherwise.
pub fn eventually(what: &str, limit: Duration, mut cond: impl FnMut() -> bool) {
    let start = Instant::now();
    while !cond() {
        assert!(start.elapsed() < limit, "timed out waiting until {what}");
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// Pids and names of the live processes started by supervisor `pid` (they carry
/// `--parent-pid <pid>` on their command line).
pub fn children_of_run(pid: u32) -> Vec<(u32, String)> {
    let mut out = vec![];
    let Ok(entries) = std::fs::read_dir("/proc") else { return out };
    for e in entries.flatten() {
        let Some(p) = e.file_name().to_str().and_then(|s| s.parse::<u32>().ok()) else { continue };
        let Ok(cmd) = std::fs::read(format!("/proc/{p}/cmdline")) else { continue };
        let args: Vec<String> = cmd.split(|&b| b == 0).map(|a| String::from_utf8_lossy(a).into_owned()).collect();
        if args.windows(2).any(|w| w[0] == "--parent-pid" && w[1] == pid.to_string()) {
            // A zombie still counts: it was not reaped.
            let name = Path::new(&args[0]).file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            out.push((p, name));
        }
        let _ = cmd;
    }
    out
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

/// The rows of a CSV file as string records, header excluded.
pub fn csv_rows(path: &Path) -> Vec<csv::StringRecord> {
    let mut r = csv::Reader::from_path(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    r.records().map(|x| x.unwrap()).collect()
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
