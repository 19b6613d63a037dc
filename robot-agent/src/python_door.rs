//! The Python door as the rest of the workspace sees it, built or not: the door itself
//! ([`crate::python`]) is behind the cargo feature `python`, since it embeds CPython and
//! so needs libpython to build and to run. Without the feature a Python controller is
//! refused with [`NOT_BUILT`], which says how to build it.

use crate::brain::{Controller, ControllerError};
use shared::controller_config::ControllerConfig;
use shared::scenario::PythonController;

/// Whether this build has the Python door.
pub const BUILT: bool = cfg!(feature = "python");

/// Why a Python controller cannot run in a build without the door, and how to get one.
pub const NOT_BUILT: &str = "this build has no Python door; build it with \
    `cargo build --release --features python` (it embeds CPython 3.11: on Debian, \
    `apt-get install libpython3.11-dev`; see docs/python.md)";

/// Loads `spec`'s file and class and constructs it for `cfg` (see [`crate::python::check`]),
/// or [`NOT_BUILT`].
pub fn check(spec: &PythonController, cfg: &ControllerConfig) -> Result<PythonController, String> {
    #[cfg(feature = "python")]
    return crate::python::check(spec, cfg).map_err(|e| e.to_string());
    #[cfg(not(feature = "python"))]
    {
        let _ = (spec, cfg);
        Err(NOT_BUILT.into())
    }
}

/// The Python controller `spec` names, for `cfg`, or [`NOT_BUILT`] as its error.
pub fn robot(
    cfg: &ControllerConfig,
    spec: &PythonController,
) -> Result<Box<dyn Controller>, ControllerError> {
    #[cfg(feature = "python")]
    return Ok(Box::new(crate::python::PythonRobot::new(cfg, spec)?));
    #[cfg(not(feature = "python"))]
    {
        let _ = (cfg, spec);
        Err(ControllerError {
            last_line: NOT_BUILT.into(),
            traceback: NOT_BUILT.into(),
        })
    }
}

/// Interrupts the Python controllers of this process (see [`crate::python::interrupt`]);
/// nothing without the door, where there are none.
pub fn interrupt() {
    #[cfg(feature = "python")]
    crate::python::interrupt();
}
