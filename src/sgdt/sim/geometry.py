"""Where bodies lie relative to each other in a scene: whether the vertical line through a
point passes through a body as its shape lies now (:func:`over`), the footprint test of the
strict success checks and of perception."""

from __future__ import annotations

import math

import numpy as np

from sgdt.sim.layout import SHAPES

_EPS = 1e-9


def _slab(origin: float, direction: float, half: float) -> tuple[float, float] | None:
    """The interval of t with |origin + t·direction| <= half (None: empty)."""
    if abs(direction) < _EPS:
        return (-math.inf, math.inf) if abs(origin) <= half else None
    a, b = (-half - origin) / direction, (half - origin) / direction
    return min(a, b), max(a, b)


def _disc(origin: np.ndarray, direction: np.ndarray, radius: float) -> tuple[float, float] | None:
    """The interval of t with |origin + t·direction| <= radius, in the plane (None: empty)."""
    a = float(direction @ direction)
    b, c = 2 * float(origin @ direction), float(origin @ origin) - radius * radius
    if a < _EPS:
        return (-math.inf, math.inf) if c <= 0 else None
    root = b * b - 4 * a * c
    if root < 0:
        return None
    root = math.sqrt(root)
    return (-b - root) / (2 * a), (-b + root) / (2 * a)


def _meet(*intervals) -> bool:
    if any(i is None for i in intervals):
        return False
    return max(i[0] for i in intervals) <= min(i[1] for i in intervals)


def over(scene, below: str, point, margin: float = 0.0) -> bool:
    """Whether the vertical line through ``point`` passes through ``below`` (an item, or the
    cutting board), as its shape (:data:`sgdt.sim.layout.SHAPES`) lies in the scene now:
    ``point`` is over its footprint, tilted or turned as it may be. ``margin`` (m) widens the
    shape's radius, or a box's half widths along its own x and y (a box lying on its side is
    widened along those axes as they lie)."""
    c = scene.client
    if below in scene.boxes:
        centre, half = scene.boxes[below]
        orn, shape = (0.0, 0.0, 0.0, 1.0), tuple(half)
    else:
        centre, orn = c.getBasePositionAndOrientation(scene.bodies[below])
        shape = SHAPES[below]
    if margin and shape[0] in ("sphere", "cylinder"):  # (kind, radius[, half height])
        shape = (shape[0], shape[1] + margin, *shape[2:])
    elif margin:  # a box's half extents
        shape = (shape[0] + margin, shape[1] + margin, shape[2])
    if shape[0] == "sphere":
        return math.hypot(point[0] - centre[0], point[1] - centre[1]) <= shape[1]
    rot = np.array(c.getMatrixFromQuaternion(orn)).reshape(3, 3)  # local -> world
    origin = rot.T @ (np.array([point[0], point[1], centre[2]]) - np.array(centre))
    direction = rot.T @ np.array([0.0, 0.0, 1.0])
    if shape[0] == "cylinder":  # PyBullet's cylinders stand along their local z
        return _meet(_disc(origin[:2], direction[:2], shape[1]),
                     _slab(origin[2], direction[2], shape[2]))
    return _meet(*(_slab(origin[k], direction[k], shape[k]) for k in range(3)))
