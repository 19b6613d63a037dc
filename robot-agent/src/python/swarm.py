"""The module `swarm` a Python controller imports: what it is given and what it returns.

Embedded in every robot-agent (and in the supervisor, for in-process runs); documented for
users in examples/python/swarm.pyi. Names starting with `_` are the host's.
"""

import importlib.util
import os
import sys
import traceback
from typing import NamedTuple, Optional, Tuple

STATES = ("forward", "coherence", "avoidance", "bridge")


class ControlInput(NamedTuple):
    heading_deg: float
    from_tick: int


class Params(NamedTuple):
    id: int
    robots: int
    seed: int
    alpha: int
    beta: int
    radius: float
    step_length: float
    avoid_radius: float
    bridge_inner_radius: float
    collision_avoidance: bool
    bridge_avoidance: bool
    control: Optional[ControlInput]
    follow_heading: str
    follow_timing: str
    follow_priority: str
    lone_turn: str


class Neighbour(NamedTuple):
    id: int
    range: float
    bearing_sector: int
    orientation_sector: int


class Heard(NamedTuple):
    id: int
    range: float
    follow: bool


class Broadcast(NamedTuple):
    sender: int
    heading: float
    root: int
    hops: int
    entries: Tuple[Heard, ...]


class Frame(NamedTuple):
    robot: int
    tick: int
    compass: float
    neighbours: Tuple[Neighbour, ...]
    broadcasts: Tuple[Broadcast, ...]


class Action(NamedTuple):
    heading: float
    state: str = "forward"
    entries: Tuple[Tuple[int, float, bool], ...] = ()
    root: Optional[int] = None
    hops: int = 0


class LoadError(Exception):
    """A controller file or class that cannot be used; the message names file and line."""


_modules = {}


def _where(exc, path):
    """`path:line` of the deepest frame of `exc` in the user's file, else `path`."""
    line = None
    for fs in traceback.extract_tb(exc.__traceback__):
        if os.path.abspath(fs.filename) == path:
            line = fs.lineno
    return f"{path}:{line}" if line is not None else path


def _load(path, class_name):
    """(class, its name, GRID) of `class_name` in the file `path` (the one class with a
    `step` method when `class_name` is None), loading the file once per process."""
    path = os.path.abspath(path)
    module = _modules.get(path)
    if module is None:
        if os.path.isdir(path):
            raise LoadError(f"{path}: a folder; python:FILE.py[:CLASS] names a Python file")
        if not os.path.isfile(path):
            raise LoadError(f"{path}: no such file" if not os.path.exists(path)
                            else f"{path}: not a regular file; python:FILE.py[:CLASS] names a Python file")
        name = "swarm_controller_" + str(len(_modules))
        spec = importlib.util.spec_from_file_location(name, path)
        if spec is None or spec.loader is None:
            raise LoadError(f"{path}: not a Python source file")
        module = importlib.util.module_from_spec(spec)
        folder = os.path.dirname(path)
        if folder not in sys.path:
            sys.path.insert(0, folder)
        try:
            spec.loader.exec_module(module)
        except SyntaxError as e:
            where = f"{e.filename or path}:{e.lineno}" if e.lineno else path
            raise LoadError(f"{where}: {type(e).__name__}: {e.msg}") from None
        except Exception as e:
            last = traceback.format_exception_only(e)[-1].strip()
            raise LoadError(f"{_where(e, path)}: loading the file raised {last}") from None
        sys.modules[name] = module
        _modules[path] = module
    own = sorted(
        n
        for n, v in vars(module).items()
        if isinstance(v, type) and v.__module__ == module.__name__
    )
    if class_name is None:
        stepping = [n for n in own if callable(getattr(vars(module)[n], "step", None))]
        if len(stepping) != 1:
            found = ", ".join(stepping) if stepping else "none"
            raise LoadError(
                f"{path}: name the class (python:{path}:CLASS); classes with a step "
                f"method: {found}"
            )
        class_name = stepping[0]
    cls = vars(module).get(class_name)
    if not isinstance(cls, type):
        found = ", ".join(own) if own else "none"
        raise LoadError(f"{path}: no class {class_name!r} (classes defined: {found})")
    if not callable(getattr(cls, "step", None)):
        try:
            import inspect

            where = f"{path}:{inspect.getsourcelines(cls)[1]}"
        except Exception:
            where = path
        raise LoadError(f"{where}: class {class_name} has no step(self, frame) method")
    return cls, class_name, bool(getattr(cls, "GRID", False))


def _construct(cls, path, params):
    """`cls(params)`; a LoadError naming file and line if it raises."""
    try:
        return cls(Params(*params))
    except Exception as e:
        last = traceback.format_exception_only(e)[-1].strip()
        raise LoadError(
            f"{_where(e, os.path.abspath(path))}: {cls.__name__}(params) raised {last}"
        ) from None


def _frame(robot, tick, compass, neighbours, broadcasts):
    return Frame(
        robot,
        tick,
        compass,
        tuple(map(Neighbour._make, neighbours)),
        tuple(
            Broadcast(s, h, r, k, tuple(map(Heard._make, e)))
            for (s, h, r, k, e) in broadcasts
        ),
    )


def _format(exc, tb):
    """(whole traceback, last line) of an exception raised with traceback `tb`."""
    text = "".join(traceback.format_exception(type(exc), exc, tb))
    last = traceback.format_exception_only(exc)[-1].strip()
    return text, last
