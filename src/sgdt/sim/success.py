"""Whether an episode left its items placed: the strict check, which is what ``success`` and
``placement_success`` mean, and the looser contact check beside it (``contact_success``).

No arm may hold an item in either; what placed means beyond that is the task family's
(:class:`sgdt.sim.tasks.SceneTask`: a sandwich's stack in ``sgdt.tasks.sandwich.sim``, the
packed bin's slots in ``sgdt.tasks.grocery.sim``). The geometry they share is here: whether an
item's centre lies over another body as it lies now (:func:`over`), and the bin's floor and
slot tolerance.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from sgdt.sim.layout import BIN_CENTER, BIN_HALF, SHAPES, SLOT_OFFSETS, slot_position
from sgdt.sim.tasks import scene_task
from sgdt.symbolic.problems import TaskSpec

BOARD = "cutting_board"
# the top of the bin's base, which the slots' centres lie on
BIN_FLOOR = BIN_CENTER[2] + BIN_HALF[2]
# m: an item lies in a slot when its centre is within a quarter of the distance between
# neighbouring slot centres (0.17 m) of that slot's centre, the inner half of the way to the
# line halfway between two slots; farther out it lies between them. A PUT completes with the
# tool within the env's tolerance (2 cm) of the slot's centre, well inside it.
SLOT_TOLERANCE = min(math.dist(slot_position(a)[:2], slot_position(b)[:2])
                     for a, b in itertools.combinations(SLOT_OFFSETS, 2)) / 4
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


def _held(scene, robots) -> list[str]:
    return [f"{r} holds {scene.holding(r)}" for r in robots if scene.holding(r)]


def placement_faults(scene, spec: TaskSpec, robots) -> list[str]:
    """What keeps the items from being placed, by the strict check (empty: placed)."""
    return _held(scene, robots) + scene_task(spec.task).placement_faults(scene, spec)


def contact_faults(scene, spec: TaskSpec, robots) -> list[str]:
    """What keeps the items from being placed, by the contact check (empty: placed)."""
    return _held(scene, robots) + scene_task(spec.task).contact_faults(scene, spec)
