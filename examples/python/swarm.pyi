"""The `swarm` module a Python controller imports (the Python door).

Each robot-agent process embeds CPython 3.11 and provides this module; it is not on PyPI
and needs no install (this stub is for editors and type checkers). Run a controller with

    supervisor run --algorithm python:FILE.py[:CLASS]

or `algorithm = "python:FILE.py[:CLASS]"` in a scenario file; give only some robots a
Python (or another) controller with

    [[overrides]]
    robots = [0, 3]
    algorithm = "python:FILE.py:CLASS"

CLASS may be left out when the file defines exactly one class with a `step` method.
Relative paths are relative to the supervisor's working folder.

The contract:

- `CLASS(params: Params)` is constructed once per robot, before tick 0.
- `step(self, frame: Frame) -> Action` is called once per tick (lockstep) or at each of
  the robot's control instants with a new frame (async), and must return an `Action`.
- The frame holds what a Rust controller sees, nothing more: no positions, no one
  else's state. Ranges are measured (with the run's noise); bearings and orientations are
  BOM sectors relative to the robot's own heading.
- Headings are radians, East 0, counter-clockwise (North is pi/2). The action's heading
  is the compass heading to turn to before moving `step_length` along it.
- A class attribute `GRID = True` asks for the grid motion of the thesis's alpha (exact
  axis-aligned steps; headings are taken to the nearest of N, S, E, W). Every robot of a
  run must move the same way.

Errors:

- A missing file, a syntax error, an error while loading the file, a missing class or a
  constructor that raises (for the first robot that runs the class): `supervisor run`
  exits 2 before anything starts, naming the file, the line and what is wrong.
- An exception in `step` (or in the constructor of another robot): that robot stops and
  is dead from that tick on (over iceoryx2 its process exits), the run goes on. The
  event `controller-error` in events.csv carries the exception's last line, and the
  whole traceback is in the run folder's `logs/robot-<id>.traceback`.
- A return value that is not an `Action`, a non-finite or non-numeric heading, an
  unknown state, more than 32 entries, or an impossible chain: the answer is dropped and
  counted in `invalid_samples`; the robot keeps its heading that tick. Over iceoryx2 the
  medium, which drops it, then waits out `deadline_ms` for that robot, as for any
  garbage sample (a deadline miss too).
- A `step` that never returns: over iceoryx2 the robot misses every deadline and keeps
  its heading (lockstep), or is declared dead after `liveness_ms` (async), as a stuck
  Rust robot would be. In one process (`--transport inproc`) nothing can preempt it and
  the run hangs: use iceoryx2 for controllers you do not trust.

Randomness: use `random.Random(params.seed)` (or a NumPy generator seeded with it, if
NumPy is installed for the interpreter). Each robot's seed is derived from the run seed
and its id as a Rust robot's is, so runs are reproducible and identical across
transports. The shared `random` module is not seeded, and in-process all robots share it.

In-process runs call the robots' `step`s in a varying order on one interpreter: keep all
state on `self`, never in module globals.
"""

from typing import NamedTuple, Optional, Sequence, Tuple

STATES: Tuple[str, ...]
"""The state labels an action may carry: "forward", "coherence", "avoidance", "bridge"."""

class ControlInput(NamedTuple):
    """The thesis's control input (Section 4.2): from `from_tick` on, steer to
    `heading_deg` (degrees, East 0, North 90)."""

    heading_deg: float
    from_tick: int

class Params(NamedTuple):
    """The scenario's controller parameters for this robot, given at construction."""

    id: int
    """This robot's id, 0..robots."""
    robots: int
    """Fleet size."""
    seed: int
    """This robot's own seed (derived from the run seed and the id, as for Rust robots)."""
    alpha: int
    """alpha: the neighbours within `radius` a robot needs to count as connected."""
    beta: int
    """beta: shared connections to keep (the beta algorithm)."""
    radius: float
    """Connectivity radius r."""
    step_length: float
    """Step length d: how far the robot moves along its heading each tick."""
    avoid_radius: float
    """Collision-avoidance radius r_a."""
    bridge_inner_radius: float
    """Inner radius of the bridge-avoidance annulus."""
    collision_avoidance: bool
    """Whether the collision-avoidance layer is on."""
    bridge_avoidance: bool
    """Whether the bridge-avoidance layer is on."""
    control: Optional[ControlInput]
    """The control input, if the scenario has one."""
    follow_heading: str
    """Improved's options, by name (see the README): "exact" or "bom"."""
    follow_timing: str
    """"sensed" or "signal"."""
    follow_priority: str
    """"chain" or "pair"."""
    lone_turn: str
    """"keep" or "uturn"."""

class Neighbour(NamedTuple):
    """A sensed neighbour, as the IR range sensor and the BOM ring report it."""

    id: int
    range: float
    """Measured range (with the run's noise)."""
    bearing_sector: int
    """BOM sector 0..16 of its bearing relative to this robot's heading; sector k covers
    k * 22.5 deg +- 11.25 deg, sector 0 is straight ahead, counter-clockwise."""
    orientation_sector: int
    """BOM sector 0..16 of its heading relative to this robot's heading."""

class Heard(NamedTuple):
    """One entry of a neighbour's broadcast: a robot it senses."""

    id: int
    range: float
    """The sender's measured range to it."""
    follow: bool
    """The sender asks this robot to follow it (bridge avoidance)."""

class Broadcast(NamedTuple):
    """A broadcast heard from an in-range neighbour, sent at the previous tick."""

    sender: int
    heading: float
    """The sender's heading for the step it sent this with, radians in [0, 2pi)."""
    root: int
    """The head of the sender's Follow chain (the sender itself if it follows no one)."""
    hops: int
    """Follows between the sender and `root` (0 exactly when root == sender)."""
    entries: Tuple[Heard, ...]

class Frame(NamedTuple):
    """Everything this robot senses and hears at one tick."""

    robot: int
    """This robot's id."""
    tick: int
    compass: float
    """This robot's own compass heading, radians (East 0, counter-clockwise)."""
    neighbours: Tuple[Neighbour, ...]
    """Sensed neighbours, nearest first, at most 32."""
    broadcasts: Tuple[Broadcast, ...]
    """Broadcasts heard from in-range neighbours, at most 32."""

class Action(NamedTuple):
    """What `step` returns."""

    heading: float
    """The compass heading to turn to before moving, radians; must be finite."""
    state: str = "forward"
    """One of STATES; recorded in poses.csv and the metrics."""
    entries: Sequence[Tuple[int, float, bool]] = ()
    """What to broadcast: (id, range, follow) of robots this one senses, at most 32."""
    root: Optional[int] = None
    """The head of this robot's Follow chain; None for itself."""
    hops: int = 0
    """Follows between this robot and `root`."""

class LoadError(Exception):
    """A controller file or class that cannot be used (raised by the host)."""
