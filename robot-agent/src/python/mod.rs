//! The Python door: a class in a user's file as a robot's controller.
//!
//! One CPython interpreter per process (PyO3, initialised without signal handlers, so
//! the robot's own SIGTERM handling stays), the GIL taken once per call. The class is
//! constructed with the robot's [`ControllerConfig`] as a `swarm.Params`, then called
//! `step(frame)` once per tick with a `swarm.Frame` holding what a Rust controller gets,
//! as plain values: own id, tick, compass heading, the sensed neighbours (id, measured
//! range, bearing sector, orientation sector) and the broadcasts heard (rule 1: no
//! coordinates, no one else's state). It returns a `swarm.Action`: heading, state label,
//! and what to broadcast. The types live in the embedded module `swarm` (`swarm.py`
//! beside this file), documented for users in `examples/python/swarm.pyi`.
//!
//! Errors cross the boundary as Rust values: a file, class or constructor that cannot be
//! used is a [`LoadError`] naming file and line; an exception in `step` is a
//! [`StepError::Raised`] with the whole traceback; an answer that is not a valid action
//! is a [`StepError::Garbage`]. Nothing here panics on what Python returns.

use crate::brain::{Controller, ControllerError, StepError};
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::{PyList, PyTuple};
use shared::controller_config::ControllerConfig;
use shared::scenario::PythonController;
use shared::wire::{Action, Frame, HeardNeighbour, RobotState, MAX_NEIGHBOURS};
use std::ffi::CString;

/// The source of the embedded `swarm` module.
const SWARM_SOURCE: &str = include_str!("swarm.py");

/// A controller file or class that cannot be used; the message names the file, the line
/// where it knows one, and what is wrong.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct LoadError(pub String);

/// The `swarm` module of this process's interpreter, created on first use.
fn swarm(py: Python<'_>) -> PyResult<&Bound<'_, PyModule>> {
    static MODULE: PyOnceLock<Py<PyModule>> = PyOnceLock::new();
    MODULE
        .get_or_try_init(py, || {
            let code = CString::new(SWARM_SOURCE).expect("swarm.py holds no NUL byte");
            let m = PyModule::from_code(py, &code, c"swarm.py", c"swarm")?;
            // Registered by name, so `import swarm` in a controller finds this one.
            py.import("sys")?
                .getattr("modules")?
                .set_item("swarm", &m)?;
            Ok::<_, PyErr>(m.unbind())
        })
        .map(|m| m.bind(py))
}

/// The traceback and last line of a Python error, for a Rust error.
fn controller_error(py: Python<'_>, e: &PyErr) -> ControllerError {
    // On 3.11 the traceback is held beside the exception, not on it.
    let formatted = swarm(py).and_then(|m| {
        m.getattr("_format")?
            .call1((e.value(py), e.traceback(py)))?
            .extract::<(String, String)>()
    });
    match formatted {
        Ok((traceback, last_line)) => ControllerError {
            last_line,
            traceback,
        },
        Err(_) => ControllerError {
            last_line: e.to_string(),
            traceback: e.to_string(),
        },
    }
}

/// A [`LoadError`] from a Python error: the message of a `swarm.LoadError`, else the
/// exception's last line.
fn load_error(py: Python<'_>, e: &PyErr) -> LoadError {
    let is_load = swarm(py)
        .and_then(|m| m.getattr("LoadError"))
        .is_ok_and(|t| e.value(py).is_instance(&t).unwrap_or(false));
    if is_load {
        LoadError(e.value(py).to_string())
    } else {
        LoadError(controller_error(py, e).last_line)
    }
}

/// The `swarm.Params` fields of `cfg`, in order.
fn params<'py>(py: Python<'py>, cfg: &ControllerConfig) -> PyResult<Bound<'py, PyTuple>> {
    let control = match cfg.control {
        Some(c) => swarm(py)?
            .getattr("ControlInput")?
            .call1((c.heading_deg, c.from_tick))?,
        None => py.None().into_bound(py),
    };
    let items: Vec<Bound<'py, PyAny>> = vec![
        cfg.id.into_pyobject(py)?.into_any(),
        cfg.robots.into_pyobject(py)?.into_any(),
        cfg.seed.into_pyobject(py)?.into_any(),
        cfg.alpha.into_pyobject(py)?.into_any(),
        cfg.beta.into_pyobject(py)?.into_any(),
        cfg.radius.into_pyobject(py)?.into_any(),
        cfg.step_length.into_pyobject(py)?.into_any(),
        cfg.avoid_radius.into_pyobject(py)?.into_any(),
        cfg.bridge_inner_radius.into_pyobject(py)?.into_any(),
        pyo3::types::PyBool::new(py, cfg.collision_avoidance)
            .to_owned()
            .into_any(),
        pyo3::types::PyBool::new(py, cfg.bridge_avoidance)
            .to_owned()
            .into_any(),
        control,
        cfg.follow_heading.name().into_pyobject(py)?.into_any(),
        cfg.follow_timing.name().into_pyobject(py)?.into_any(),
        cfg.follow_priority.name().into_pyobject(py)?.into_any(),
        cfg.lone_turn.name().into_pyobject(py)?.into_any(),
    ];
    PyTuple::new(py, items)
}

/// Loads `spec`'s file and class and constructs it for `cfg`: what the supervisor does
/// before a run starts, so that a bad file is exit 2 with nothing started. Returns the
/// spec resolved: absolute path, the class name, and its `GRID` attribute.
pub fn check(
    spec: &PythonController,
    cfg: &ControllerConfig,
) -> Result<PythonController, LoadError> {
    Python::attach(|py| {
        let (cls, name, grid) = load(py, spec)?;
        let path = absolute(spec);
        construct(py, &cls, &path, cfg)?;
        Ok(PythonController {
            path: path.into(),
            class: Some(name),
            grid,
        })
    })
}

fn absolute(spec: &PythonController) -> String {
    std::path::absolute(&spec.path)
        .unwrap_or_else(|_| spec.path.clone())
        .to_string_lossy()
        .into_owned()
}

/// (class, its name, GRID) of `spec`.
fn load<'py>(
    py: Python<'py>,
    spec: &PythonController,
) -> Result<(Bound<'py, PyAny>, String, bool), LoadError> {
    let m = swarm(py).map_err(|e| LoadError(format!("the swarm module: {e}")))?;
    let path = absolute(spec);
    m.getattr("_load")
        .and_then(|f| f.call1((path, spec.class.as_deref())))
        .and_then(|r| r.extract::<(Bound<'py, PyAny>, String, bool)>())
        .map_err(|e| load_error(py, &e))
}

fn construct<'py>(
    py: Python<'py>,
    cls: &Bound<'py, PyAny>,
    path: &str,
    cfg: &ControllerConfig,
) -> Result<Bound<'py, PyAny>, LoadError> {
    let p = params(py, cfg).map_err(|e| load_error(py, &e))?;
    swarm(py)
        .and_then(|m| m.getattr("_construct"))
        .and_then(|f| f.call1((cls, path, p)))
        .map_err(|e| load_error(py, &e))
}

/// What a Python controller may read in its robot's box: its own folder and the
/// interpreter's import path (the standard library, site packages). Starts the
/// interpreter (before the box: its start-up reads files the box would refuse); a
/// configuration that names no Python controller reads nothing.
pub fn readable(cfg: &ControllerConfig) -> Vec<std::path::PathBuf> {
    let shared::scenario::Algorithm::Python(spec) = &cfg.algorithm else {
        return Vec::new();
    };
    let own = std::path::PathBuf::from(absolute(spec));
    let mut paths: Vec<std::path::PathBuf> = own.parent().map(Into::into).into_iter().collect();
    Python::attach(|py| {
        let listed = py
            .import("sys")
            .and_then(|sys| sys.getattr("path"))
            .and_then(|p| p.extract::<Vec<String>>());
        // The interpreter's own files: loaded before the box, readable after it.
        if swarm(py).is_ok() {
            paths.extend(listed.unwrap_or_default().into_iter().map(Into::into));
        }
    });
    paths.retain(|p| p.is_absolute());
    paths
}

/// Raises `KeyboardInterrupt` in every other thread running Python code in this
/// process, at its next bytecode: what ends an in-process run whose controller never
/// returns (the interpreter's own signal handling is off, and only its main thread would
/// see one). A controller blocked in a C call sees it when the call returns.
pub fn interrupt() {
    Python::attach(|py| {
        let frames = py
            .import("sys")
            .and_then(|s| s.call_method0("_current_frames"));
        let me = py
            .import("threading")
            .and_then(|t| t.call_method0("get_ident"))
            .and_then(|i| i.extract::<u64>())
            .ok();
        let Ok(frames) = frames.and_then(|f| f.call_method0("keys")) else {
            return;
        };
        let exc = py.get_type::<pyo3::exceptions::PyKeyboardInterrupt>();
        for id in frames.try_iter().into_iter().flatten().flatten() {
            let Ok(id) = id.extract::<u64>() else {
                continue;
            };
            if Some(id) != me {
                // SAFETY: the GIL is held and `exc` is a live exception type.
                unsafe {
                    pyo3::ffi::PyThreadState_SetAsyncExc(id as std::ffi::c_long, exc.as_ptr());
                }
            }
        }
    });
}

/// One robot's Python controller.
pub struct PythonRobot {
    id: u32,
    robots: u32,
    /// The instance's bound `step` method.
    step: Py<PyAny>,
    /// `swarm._frame`.
    frame: Py<PyAny>,
    /// `swarm.Action`.
    action: Py<PyAny>,
}

impl std::fmt::Debug for PythonRobot {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PythonRobot").field("id", &self.id).finish()
    }
}

impl PythonRobot {
    /// Loads `spec` (once per process) and constructs its class for robot `cfg.id`.
    pub fn new(cfg: &ControllerConfig, spec: &PythonController) -> Result<Self, ControllerError> {
        Python::attach(|py| {
            let as_error = |e: LoadError| ControllerError {
                last_line: e.0.clone(),
                traceback: e.0,
            };
            let (cls, _, _) = load(py, spec).map_err(as_error)?;
            let obj = construct(py, &cls, &absolute(spec), cfg).map_err(as_error)?;
            let m = swarm(py).map_err(|e| controller_error(py, &e))?;
            let get = |o: &Bound<'_, PyAny>, name: &str| {
                o.getattr(name)
                    .map(Bound::unbind)
                    .map_err(|e| controller_error(py, &e))
            };
            Ok(Self {
                id: cfg.id,
                robots: cfg.robots,
                step: get(&obj, "step")?,
                frame: get(m.as_any(), "_frame")?,
                action: get(m.as_any(), "Action")?,
            })
        })
    }

    /// The frame as a `swarm.Frame`.
    fn frame_of<'py>(&self, py: Python<'py>, f: &Frame) -> PyResult<Bound<'py, PyAny>> {
        let neighbours = PyList::empty(py);
        for n in f.neighbours() {
            neighbours.append((n.id, n.range, n.bearing_sector, n.orientation_sector))?;
        }
        let broadcasts = PyList::empty(py);
        for b in f.broadcasts() {
            let entries = PyList::empty(py);
            for e in b.entries() {
                entries.append((e.id, e.range, e.follow == 1))?;
            }
            broadcasts.append((b.sender, b.heading, b.root, b.hops, entries))?;
        }
        self.frame
            .bind(py)
            .call1((f.robot, f.tick, f.compass, neighbours, broadcasts))
    }

    /// The action a `swarm.Action` describes, checked as the medium would.
    fn action_of(&self, r: &Bound<'_, PyAny>, tick: u64) -> Result<Action, String> {
        let py = r.py();
        let type_name = || {
            r.get_type()
                .name()
                .map_or_else(|_| "?".into(), |n| n.to_string())
        };
        if !r.is_instance(self.action.bind(py)).unwrap_or(false) {
            return Err(format!("step returned {}, not swarm.Action", type_name()));
        }
        let field = |name: &str| r.getattr(name).map_err(|e| format!("Action.{name}: {e}"));
        let heading: f64 = field("heading")?
            .extract()
            .map_err(|_| "Action.heading is not a number".to_string())?;
        if !heading.is_finite() {
            return Err(format!("Action.heading is {heading}, not a finite number"));
        }
        let state: String = field("state")?
            .extract()
            .map_err(|_| "Action.state is not a string".to_string())?;
        let state = [
            RobotState::Forward,
            RobotState::Coherence,
            RobotState::Avoidance,
            RobotState::BridgeAvoidance,
        ]
        .into_iter()
        .find(|s| s.name() == state)
        .ok_or_else(|| {
            format!("Action.state is {state:?}, not forward, coherence, avoidance or bridge")
        })?;
        let mut a = Action::new(self.id, tick, heading, state);
        let entries = field("entries")?;
        let len = entries
            .len()
            .map_err(|_| "Action.entries is not a sequence")?;
        if len > MAX_NEIGHBOURS {
            return Err(format!(
                "Action.entries holds {len}, over the {MAX_NEIGHBOURS} a broadcast carries"
            ));
        }
        for e in entries
            .try_iter()
            .map_err(|_| "Action.entries is not a sequence")?
        {
            let (id, range, follow): (u32, f64, bool) = e
                .and_then(|e| e.extract())
                .map_err(|_| "an Action.entries item is not (id, range, follow)".to_string())?;
            a.broadcast.push(HeardNeighbour {
                id,
                follow: u8::from(follow),
                range,
                ..HeardNeighbour::EMPTY
            });
        }
        let root: Option<u32> = field("root")?
            .extract()
            .map_err(|_| "Action.root is not a robot id or None".to_string())?;
        a.broadcast.root = root.unwrap_or(self.id);
        a.broadcast.hops = field("hops")?
            .extract()
            .map_err(|_| "Action.hops is not a count".to_string())?;
        a.validate(self.id, self.robots)
            .map_err(|e| e.to_string())?;
        Ok(a)
    }
}

impl Controller for PythonRobot {
    /// Only for callers that cannot handle errors: an action the medium drops (a
    /// non-finite heading) when the class raised or returned garbage.
    fn step(&mut self, frame: &Frame) -> Action {
        self.try_step(frame)
            .unwrap_or_else(|_| Action::new(self.id, frame.tick, f64::NAN, RobotState::Forward))
    }

    fn try_step(&mut self, frame: &Frame) -> Result<Action, StepError> {
        Python::attach(|py| {
            let f = self
                .frame_of(py, frame)
                .map_err(|e| StepError::Raised(controller_error(py, &e)))?;
            let r = self
                .step
                .bind(py)
                .call1((f,))
                .map_err(|e| StepError::Raised(controller_error(py, &e)))?;
            self.action_of(&r, frame.tick).map_err(StepError::Garbage)
        })
    }
}
