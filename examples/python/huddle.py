"""A small controller of our own, not the thesis's: huddle.

A robot with at least alpha neighbours within r goes on, wobbling by a seeded random turn
of up to WOBBLE_DEG each tick. One that has fewer turns towards the neighbours it still
senses (the mean of their BOM bearing sectors); one that senses no one turns back (the
thesis's blind U-turn). It broadcasts the neighbours it senses, as beta does.

It shows the parts of the door a port of alpha does not: bearing sectors, a broadcast,
and a random generator seeded from the robot's own seed (the same run gives the same
poses, over every transport).
"""

import math
import random

from swarm import Action, Frame, Params

WOBBLE_DEG = 10.0  # the largest random turn of a connected robot, degrees
SECTOR = 2.0 * math.pi / 16.0  # one BOM sector, 22.5 degrees


class Huddle:
    def __init__(self, params: Params):
        self.p = params
        # One generator per robot, from its own seed: never the shared `random` module,
        # which all robots of an in-process run would share.
        self.rng = random.Random(params.seed)

    def step(self, frame: Frame) -> Action:
        p = self.p
        near = [n for n in frame.neighbours if n.range <= p.radius]
        heard = tuple((n.id, n.range, False) for n in frame.neighbours)
        if len(near) >= p.alpha:
            turn = math.radians(self.rng.uniform(-WOBBLE_DEG, WOBBLE_DEG))
            return Action(frame.compass + turn, "forward", heard)
        if frame.neighbours:
            # The circular mean of the bearings, relative to our heading.
            x = sum(math.cos(n.bearing_sector * SECTOR) for n in frame.neighbours)
            y = sum(math.sin(n.bearing_sector * SECTOR) for n in frame.neighbours)
            return Action(frame.compass + math.atan2(y, x), "coherence", heard)
        return Action(frame.compass + math.pi, "coherence", heard)
