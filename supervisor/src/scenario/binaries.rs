//! Where the executables a run starts are: `--bin-dir`, `SWARM_BIN_DIR`, or next to the
//! running executable.

use anyhow::{bail, Context, Result};
use robot_agent::PYTHON_BINARY;
use shared::scenario::{Algorithm, Scenario};
use std::path::{Path, PathBuf};

/// Where the `radio-medium` and robot executables are.
#[derive(Clone, Debug)]
pub struct Binaries {
    /// `radio-medium`.
    pub medium: PathBuf,
    /// `robot-agent`: a robot with a Rust controller (it never loads libpython).
    pub robot: PathBuf,
    /// `robot-agent-python`: a robot with a Python controller.
    pub python: PathBuf,
}

impl Binaries {
    /// The binaries scenario `s` needs in `dir`, or next to the running executable;
    /// `SWARM_BIN_DIR` overrides the default. `robot-agent-python` must be there only
    /// when some robot of `s` runs a Python controller.
    pub fn locate(dir: Option<&Path>, s: &Scenario) -> Result<Self> {
        let dir = match dir
            .map(Path::to_path_buf)
            .or_else(|| std::env::var_os("SWARM_BIN_DIR").map(PathBuf::from))
        {
            Some(d) => d,
            None => std::env::current_exe()
                .context("locating own executable")?
                .parent()
                .map(Path::to_path_buf)
                .context("executable has no folder")?,
        };
        let b = Self {
            medium: dir.join("radio-medium"),
            robot: dir.join("robot-agent"),
            python: dir.join(PYTHON_BINARY),
        };
        for p in [&b.medium, &b.robot] {
            if !p.is_file() {
                bail!("--bin-dir: {} not found (build with `cargo build --release` or pass --bin-dir)", p.display());
            }
        }
        if s.has_python() && !b.python.is_file() {
            bail!(
                "--bin-dir: {} not found: it runs this scenario's Python controllers (build with `cargo build --release --features python` or pass --bin-dir)",
                b.python.display()
            );
        }
        Ok(b)
    }

    /// The executable that runs a robot with controller `a`.
    pub fn robot_for(&self, a: &Algorithm) -> &Path {
        match a {
            Algorithm::Python(_) => &self.python,
            _ => &self.robot,
        }
    }
}
