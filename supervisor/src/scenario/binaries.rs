//! Where the executables a run starts are: `--bin-dir`, `SWARM_BIN_DIR`, or next to the
//! running executable.

use anyhow::{bail, Context, Result};
use std::path::{Path, PathBuf};

/// Where the `radio-medium` and `robot-agent` executables are.
#[derive(Clone, Debug)]
pub struct Binaries {
    /// `radio-medium`.
    pub medium: PathBuf,
    /// `robot-agent`.
    pub robot: PathBuf,
}

impl Binaries {
    /// The binaries in `dir`, or next to the running executable; `SWARM_BIN_DIR` overrides
    /// the default.
    pub fn locate(dir: Option<&Path>) -> Result<Self> {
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
        };
        for p in [&b.medium, &b.robot] {
            if !p.is_file() {
                bail!("--bin-dir: {} not found (build with `cargo build --release` or pass --bin-dir)", p.display());
            }
        }
        Ok(b)
    }
}
