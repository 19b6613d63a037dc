"""The thesis's grid alpha (chapter 3), a line-for-line port of the Rust `alpha`
(robot-agent/src/controller/alpha_grid.rs): with the same seed its poses.csv is
byte-identical to `--algorithm alpha`, which is the proof that the Python door hands a
controller exactly what a Rust one gets.

Each tick the robot computes its own row of the thesis's matrices: Connect from its sensed
ranges (at least alpha neighbours within r), State by (State and Connect) xor Connect
(Table 1), the direction from the State-Connect pair (Table 2). Collision avoidance (Table
3, a U-turn) beats the control input (Table 4), which beats the coherence rules.
Floating point follows the Rust operations one for one.
"""

import math

from swarm import Action, Frame, Params

TAU = 2.0 * math.pi
FRAC_PI_2 = math.pi / 2.0

# Grid directions by their two-bit code (Section 3.3.3): N 00, S 01, E 10, W 11.
NORTH, SOUTH, EAST, WEST = (False, False), (False, True), (True, False), (True, True)
HEADING = {EAST: 0.0, NORTH: FRAC_PI_2, WEST: math.pi, SOUTH: 3.0 * FRAC_PI_2}


def wrap_angle(a: float) -> float:
    """Into [0, 2pi), as shared::geometry::wrap_angle (rem_euclid, then TAU -> 0)."""
    w = math.fmod(a, TAU)
    if w < 0.0:
        w += TAU
    return 0.0 if w >= TAU else w


def nearest(heading: float):
    """The grid direction nearest a heading."""
    k = int(math.floor((wrap_angle(heading) + math.pi / 4.0) / FRAC_PI_2)) % 4
    return (EAST, NORTH, WEST, SOUTH)[k]


def next_state(state: bool, connect: bool) -> bool:
    """Table 1. True = Coherence in state, true = not connected in connect."""
    return (state and connect) != connect


def next_direction(state: bool, connect: bool, d):
    """Table 2: State-Connect xor Direction, the all-ones row zeroed."""
    s, c = (False, False) if (state and connect) else (state, connect)
    return (d[0] != s, d[1] != c)


def avoidance_direction(d):
    """Table 3: xor with Observer 0, Dummy 1 (a U-turn)."""
    return (d[0], not d[1])


class AlphaGrid:
    GRID = True  # robots move in exact axis-aligned steps, as the Rust alpha's do

    def __init__(self, params: Params):
        self.p = params
        self.coherence = False
        self.previous = None  # {id: range} of the previous tick; None at the first

    def threatened(self, frame: Frame) -> bool:
        """A neighbour inside r_a and closer than at the previous tick (Section 4.1)."""
        r_a = self.p.avoid_radius
        fires = False
        if self.previous is not None:
            for n in frame.neighbours:
                before = self.previous.get(n.id, math.inf)
                if n.range - r_a < 0.0 and n.range - before < 0.0:
                    fires = True
                    break
        self.previous = {n.id: n.range for n in frame.neighbours}
        return fires

    def step(self, frame: Frame) -> Action:
        p = self.p
        d = nearest(frame.compass)
        connected = sum(1 for n in frame.neighbours if n.range <= p.radius)
        connect = connected < p.alpha
        threatened = self.threatened(frame)
        control = p.control
        if p.collision_avoidance and threatened:
            new = avoidance_direction(d)
        elif control is not None and frame.tick >= control.from_tick:
            # Table 4: (Input xor Direction) xor Direction is the input.
            new = nearest(wrap_angle(math.radians(control.heading_deg)))
        else:
            new = next_direction(self.coherence, connect, d)
        self.coherence = next_state(self.coherence, connect)
        if p.collision_avoidance and threatened:
            state = "avoidance"
        elif self.coherence:
            state = "coherence"
        else:
            state = "forward"
        return Action(HEADING[new], state)
