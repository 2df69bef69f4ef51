"""The rover's world in numbers (thesis 4.2.1-4.2.7, figs 4.3-4.5, 4.12, 4.13), in metres and radians.

One definition for both backends and for the MJCF files beside this one
(``tests/test_rover.py`` checks the XML against these numbers).

Arena: a 3 m x 3 m floor ``[0, 3]^2`` inside four walls.  The charging station
sits in the top-right corner facing the arena's centre along the diagonal (as
in fig. 4.19, whose LED light runs along the diagonal): an open box 0.30 m
wide and 0.35 m deep with the IR LED in the middle of its back wall, and a +
and a - pad on its floor, offset towards the opening (depth 0.04-0.16 m), so
that a rover driven all the way in is past them and does not charge (4.2.6).

Rovers, in their own frame (x forward, y left):

* real (4.2.1): a 0.20 m x 0.14 m box; two driven wheels longitudinally offset
  (front-left at x = +0.02, rear-right at x = -0.02), so turning slides; a
  frictionless support pad; range finders at the front (facing +x) and on the
  right (facing -y); the IR receiver at the front; charging pads underneath at
  y = +-0.05 (left = +, right = -).
* simple: a disc of radius 0.09 m, frictionless, range finders front, right,
  back and left, the IR receiver at the front, the same charging pads.
"""
from __future__ import annotations

import numpy as np

ARENA = 3.0
WALL = 0.05  # wall thickness (outside the floor square)
HEIGHT = 0.15  # wall height

# station frame: origin at the middle of the opening, "in" towards the corner, "left" 90 degrees from it
STATION_IN = np.array([1.0, 1.0]) / np.sqrt(2.0)
STATION_LEFT = np.array([-1.0, 1.0]) / np.sqrt(2.0)
STATION_WIDTH = 0.30  # inner width
STATION_DEPTH = 0.35
STATION_WALL = 0.02
STATION_BACK = np.array([2.8, 2.8])  # inner face of the back wall, middle
STATION_OPENING = STATION_BACK - STATION_DEPTH * STATION_IN
LED = STATION_BACK.copy()  # on the back wall, shining out along -STATION_IN
LED_HALF_ANGLE = np.deg2rad(20.0)  # narrow directivity of the LED (4.2.3)
PAD_DEPTH = (0.04, 0.16)  # along STATION_IN from the opening
PLUS_PAD = (0.02, 0.12)  # along STATION_LEFT: the + pad on the left, looking in
MINUS_PAD = (-0.12, -0.02)

RANGE_MAX = 2.0  # time-of-flight sensor limit
IR_CUTOFF = np.deg2rad(70.0)  # eq. 4.1: no signal beyond 70 degrees


def wall_boxes() -> list[tuple[np.ndarray, np.ndarray, float]]:
    """Every wall as ``(centre, half_sizes, yaw)``: the arena's four, then the station's back and sides."""
    h, a = WALL / 2, ARENA
    boxes = [(np.array([a / 2, -h]), np.array([a / 2 + WALL, h]), 0.0),
             (np.array([a / 2, a + h]), np.array([a / 2 + WALL, h]), 0.0),
             (np.array([-h, a / 2]), np.array([h, a / 2 + WALL]), 0.0),
             (np.array([a + h, a / 2]), np.array([h, a / 2 + WALL]), 0.0)]
    yaw = float(np.arctan2(STATION_IN[1], STATION_IN[0]))
    t = STATION_WALL / 2
    back = STATION_BACK + t * STATION_IN
    boxes.append((back, np.array([t, STATION_WIDTH / 2 + STATION_WALL]), yaw))
    for side in (+1, -1):
        centre = STATION_OPENING + (STATION_DEPTH / 2) * STATION_IN + side * (STATION_WIDTH / 2 + t) * STATION_LEFT
        boxes.append((centre, np.array([STATION_DEPTH / 2, t]), yaw))
    return boxes


class Body:
    """One rover kind's footprint and sensor placement, in its own frame."""

    def __init__(self, kind: str):
        self.kind = kind
        self.radius = 0.09 if kind == "simple" else None
        self.half = np.array([0.10, 0.07]) if kind == "real" else None
        # range finders: (position, direction); front and right first (the real agent's two)
        if kind == "real":
            self.rangers = [((0.10, 0.0), (1.0, 0.0)), ((0.0, -0.07), (0.0, -1.0))]
            self.receiver = (0.10, 0.02)
            # sample points of the footprint used for collisions in the kinematic backend
            hx, hy = self.half
            self.outline = np.array([[sx * hx, sy * hy] for sx in (-1, 0, 1) for sy in (-1, 0, 1)
                                     if (sx, sy) != (0, 0)])
        else:
            r = self.radius
            self.rangers = [((r, 0.0), (1.0, 0.0)), ((0.0, -r), (0.0, -1.0)), ((-r, 0.0), (-1.0, 0.0)),
                            ((0.0, r), (0.0, 1.0))]
            self.receiver = (r, 0.0)
            angles = np.linspace(0, 2 * np.pi, 16, endpoint=False)
            self.outline = np.stack([r * np.cos(angles), r * np.sin(angles)], 1)
        self.pads = ((0.0, 0.05), (0.0, -0.05))  # left (+), right (-)

    @property
    def obs_size(self) -> int:
        return len(self.rangers) + 6  # ranges, IR, vx, vy, compass x, compass y, charging


BODIES = {"real": Body("real"), "simple": Body("simple")}
