//! Before any part runs: the three binaries, the bench's RLIMIT_NOFILE, the scratch
//! folder of the supervisor runs, and the load average each part starts under.

use super::plan::Plan;
use anyhow::{bail, Context, Result};
use std::path::{Path, PathBuf};
use std::process::Command;

/// The RLIMIT_NOFILE the bench gives itself and its children if it may: the medium of a
/// 1,000-robot run holds about 10 fds per robot, the event floor's parent 8 per child.
const WANT_NOFILE: u64 = 65_536;

/// Where the supervisor runs of parts 1 and 3 find their binaries and write their folders.
pub struct Ctx {
    pub bins: PathBuf,
    pub scratch: PathBuf,
    counter: std::cell::Cell<u32>,
}

impl Ctx {
    /// Builds the binaries first if `needs_bins` and the plan does not say `--no-build`.
    pub fn new(plan: &Plan, needs_bins: bool, scratch: &Path) -> Result<Self> {
        Ok(Self {
            bins: if needs_bins {
                build_binaries(!plan.no_build, plan.smoke)?
            } else {
                PathBuf::new()
            },
            scratch: scratch.to_path_buf(),
            counter: 0.into(),
        })
    }

    /// A fresh output folder under the scratch folder, numbered in order.
    pub fn out_dir(&self, tag: &str) -> PathBuf {
        let c = self.counter.get();
        self.counter.set(c + 1);
        self.scratch.join(format!("{c:03}-{tag}"))
    }
}

pub fn target_dir() -> Option<PathBuf> {
    // <target>/release/deps/performance-<hash>
    let exe = std::env::current_exe().ok()?;
    Some(exe.parent()?.parent()?.parent()?.to_path_buf())
}

/// Builds the three release binaries and returns their folder. The smoke run builds them
/// in its own profile, next to the supervisor cargo built for this test target: `cargo
/// test --workspace` builds no `robot-agent` or `radio-medium` binary (those packages have
/// no integration test), and the `tests` package builds them the same way.
fn build_binaries(build: bool, smoke: bool) -> Result<PathBuf> {
    let dir = if smoke {
        Path::new(env!("CARGO_BIN_EXE_supervisor"))
            .parent()
            .context("locating the supervisor binary's folder")?
            .to_path_buf()
    } else {
        let exe = std::env::current_exe()?;
        exe.parent()
            .and_then(Path::parent)
            .context("locating target/release")?
            .to_path_buf()
    };
    if build {
        cargo_build(!smoke || !cfg!(debug_assertions))?;
    }
    for b in [
        "supervisor",
        "robot-agent",
        "robot-agent-python",
        "radio-medium",
    ] {
        if !dir.join(b).is_file() {
            if smoke {
                bail!(
                    "{} not found: the bench smoke test needs every binary of the workspace; run the tests for the whole workspace (`cargo test --workspace`)",
                    dir.join(b).display()
                );
            }
            bail!("{} not found", dir.join(b).display());
        }
    }
    Ok(dir)
}

fn cargo_build(release: bool) -> Result<()> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .context("workspace root")?;
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| env!("CARGO").into());
    let profile = if release {
        "--release"
    } else {
        "--profile=dev"
    };
    eprintln!("bench: cargo build {profile} --bins -p supervisor -p robot-agent -p radio-medium --features robot-agent/python");
    let st = Command::new(cargo)
        .current_dir(root)
        .args([
            "build",
            profile,
            "--bins",
            "-p",
            "supervisor",
            "-p",
            "robot-agent",
            "-p",
            "radio-medium",
            // Part 6 runs `robot-agent-python`; the features of a test build, so that
            // the smoke run rebuilds nothing.
            "--features",
            "robot-agent/python",
        ])
        .status()
        .context("running cargo build")?;
    if !st.success() {
        bail!("building the binaries failed ({st})");
    }
    Ok(())
}

/// The 1, 5 and 15 minute load averages.
pub fn loadavg() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|l| l.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_default()
}

/// Raises RLIMIT_NOFILE for the bench and everything it starts: the hard limit to at least
/// [`WANT_NOFILE`] where the kernel allows it (root), the soft limit to the hard one.
/// Returns (soft before, hard before, soft after, hard after).
pub fn raise_nofile() -> (u64, u64, u64, u64) {
    use nix::sys::resource::{getrlimit, setrlimit, Resource};
    let Ok((soft, hard)) = getrlimit(Resource::RLIMIT_NOFILE) else {
        return (0, 0, 0, 0);
    };
    if hard < WANT_NOFILE && setrlimit(Resource::RLIMIT_NOFILE, WANT_NOFILE, WANT_NOFILE).is_ok() {
        // Raised both (privileged).
    } else if soft < hard {
        let _ = setrlimit(Resource::RLIMIT_NOFILE, hard, hard);
    }
    let (s2, h2) = getrlimit(Resource::RLIMIT_NOFILE).unwrap_or((soft, hard));
    (soft, hard, s2, h2)
}
