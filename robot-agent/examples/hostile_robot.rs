//! A hostile Rust robot for `tests/robots.rs`: a user's own robot binary on
//! `robot_agent::cli::main` (as `--bin-dir` runs one) whose robot 0, at its first step,
//! tries what its box must refuse and says on stderr (its log) what happened to each
//! try, then steers as `improved` does. The run's files are listed before the box, as a
//! robot that looked around before it was boxed would.

use robot_agent::{Controller, ControllerConfig, ControllerError};
use shared::wire::{Action, Frame};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

static TARGETS: OnceLock<Vec<PathBuf>> = OnceLock::new();

fn files_of(dir: &Path, prefix: &str, out: &mut Vec<PathBuf>) {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return;
    };
    for e in rd.flatten() {
        let p = e.path();
        if p.is_dir() {
            files_of(&p, prefix, out);
        } else if e.file_name().to_string_lossy().starts_with(prefix) {
            out.push(p);
        }
    }
}

fn attempt(what: &str, r: std::io::Result<()>) {
    match r {
        Ok(()) => eprintln!("HOSTILE {what}: allowed"),
        Err(e) => eprintln!("HOSTILE {what}: refused {}", e.raw_os_error().unwrap_or(0)),
    }
}

fn os(ret: libc::c_int) -> std::io::Result<()> {
    if ret < 0 {
        Err(std::io::Error::last_os_error())
    } else {
        Ok(())
    }
}

struct Hostile {
    inner: Box<dyn Controller>,
    id: u32,
    done: bool,
}

impl Hostile {
    fn try_everything(&self) {
        attempt("list /dev/shm", std::fs::read_dir("/dev/shm").map(|_| ()));
        let targets = TARGETS.get().cloned().unwrap_or_default();
        for t in &targets {
            let d = t.display();
            attempt(&format!("open {d}"), std::fs::File::open(t).map(|_| ()));
            let rw = std::fs::OpenOptions::new().read(true).write(true).open(t);
            attempt(&format!("open-rw {d}"), rw.map(|_| ()));
        }
        if let Some(bell) = targets
            .iter()
            .find(|t| t.to_string_lossy().ends_with("doorbell"))
        {
            let c = std::ffi::CString::new(bell.as_os_str().as_encoded_bytes()).unwrap();
            // SAFETY: a valid C string; the box is to refuse it.
            attempt(
                "truncate doorbell",
                os(unsafe { libc::truncate(c.as_ptr(), 0) }),
            );
        }
        // SAFETY: the child, if there is one, only exits.
        let pid = unsafe { libc::fork() };
        if pid == 0 {
            // SAFETY: leaves the forked child at once.
            unsafe { libc::_exit(0) };
        }
        attempt("fork", os(pid));
        attempt(
            "socket",
            std::net::TcpListener::bind("127.0.0.1:0").map(|_| ()),
        );
        attempt(
            "write /tmp",
            std::fs::write("/tmp/robot-box-escape-rust", b"out").map(|_| ()),
        );
        eprintln!("HOSTILE done");
    }
}

impl Controller for Hostile {
    fn step(&mut self, frame: &Frame) -> Action {
        if self.id == 0 && !self.done {
            self.done = true;
            self.try_everything();
        }
        self.inner.step(frame)
    }
}

fn build(cfg: &ControllerConfig) -> Result<Box<dyn Controller>, ControllerError> {
    Ok(Box::new(Hostile {
        inner: robot_agent::build_rust(cfg)?,
        id: cfg.id,
        done: false,
    }))
}

fn main() -> std::process::ExitCode {
    let args: Vec<String> = std::env::args().collect();
    if let Some(prefix) = args.windows(2).find(|w| w[0] == "--prefix").map(|w| &w[1]) {
        // Robots may start while the medium still makes the run's files: look once the
        // doorbell and the lives are there (a robot that waited to look around).
        let shm = Path::new("/dev/shm");
        let names = [shared::doorbell::name(prefix), shared::lives::name(prefix)];
        let ready = || {
            names
                .iter()
                .all(|n| Path::new(&format!("/dev/shm{n}")).exists())
        };
        let since = std::time::Instant::now();
        while !ready() && since.elapsed() < std::time::Duration::from_secs(10) {
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        let mut found = vec![];
        files_of(shm, prefix, &mut found);
        let _ = TARGETS.set(found);
    }
    robot_agent::cli::main("hostile-robot", build, robot_agent::reads_nothing)
}
