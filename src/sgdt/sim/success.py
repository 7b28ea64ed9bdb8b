"""Whether an episode left its items placed: the strict check, which is what ``success`` and
``placement_success`` mean, and the looser contact check beside it (``contact_success``).

Strict (:func:`placement_faults`). No arm holds an item, and

- sandwich: each recipe item, in order, rests on the one before it (the first on the cutting
  board): its centre lies over the item below (the vertical line through its centre passes
  through that item's body, as its real shape and pose in the scene give it), above it (its
  centre higher than the item below's) and touching it; no food outside the recipe touches
  the board;
- grocery: each item of the packing lies in a bin slot: its centre within
  :data:`SLOT_TOLERANCE` of the slot's centre (:func:`sgdt.sim.layout.slot_position`, the
  point the encoder puts it at) and above the bin's floor, with at most one item per slot;
  an item that guidance leaves out of the packing is not in the bin. Any slot will do, not
  only the one the plan named: the task's goal (``packed`` for every item, each PUT into a
  free slot) asks for nothing more (a slot that guidance names is the plan's to obey:
  :func:`sgdt.symbolic.guidance.violations`).

Contact (:func:`contact_faults`), RoCo's check: each recipe item touches the one before it
(the first the board) and the other foods do not touch the board; every grocery item's centre
is over the bin's footprint, above its base. An item leaning on the side of the one below, or
lying under it, passes it, and so do two items in one slot.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from sgdt.sim.layout import BIN_CENTER, BIN_HALF, SHAPES, SLOT_OFFSETS, slot_position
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


def _others_on_board(scene, spec: TaskSpec) -> list[str]:
    return [f"{f} (not in the recipe) touches the board" for f in spec.objects
            if f not in spec.order and scene.touching(f, BOARD)]


def placement_faults(scene, spec: TaskSpec, robots) -> list[str]:
    """What keeps the items from being placed, by the strict check (empty: placed)."""
    faults = _held(scene, robots)
    if spec.task == "sandwich":
        below = BOARD
        for item in spec.order:
            at, under = scene.position(item), scene.position(below)
            if not over(scene, below, at):
                faults.append(f"{item}: its centre is not over {below}")
            if at[2] <= under[2]:
                faults.append(f"{item}: not above {below}")
            if not scene.touching(item, below):
                faults.append(f"{item}: does not touch {below}")
            below = item
        return faults + _others_on_board(scene, spec)
    slots = {s: np.array(slot_position(s)[:2]) for s in SLOT_OFFSETS}
    held: dict[str, list[str]] = {}
    for item in (i for i in spec.objects if i in spec.order):  # (guidance may leave some out)
        at = scene.position(item)
        if at[2] <= BIN_FLOOR:
            faults.append(f"{item}: not above the bin's floor")
        off = {s: float(np.linalg.norm(at[:2] - xy)) for s, xy in slots.items()}
        slot = min(off, key=off.get)
        if off[slot] > SLOT_TOLERANCE:
            faults.append(f"{item}: in no slot ({100 * off[slot]:.1f} cm from {slot}'s centre)")
        else:
            held.setdefault(slot, []).append(item)
    faults += [f"{slot} holds {', '.join(items)}" for slot, items in held.items()
               if len(items) > 1]
    return faults + _others_in_bin(scene, spec)


def _in_bin(scene, item: str) -> bool:
    x, y, z = scene.position(item)
    return (abs(x - BIN_CENTER[0]) <= BIN_HALF[0] and abs(y - BIN_CENTER[1]) <= BIN_HALF[1]
            and z > BIN_CENTER[2])


def _others_in_bin(scene, spec: TaskSpec) -> list[str]:
    return [f"{i} (left out of the packing) is in the bin" for i in spec.objects
            if i not in spec.order and _in_bin(scene, i)]


def contact_faults(scene, spec: TaskSpec, robots) -> list[str]:
    """What keeps the items from being placed, by the contact check (empty: placed)."""
    faults = _held(scene, robots)
    if spec.task == "sandwich":
        below = BOARD
        for item in spec.order:
            if not scene.touching(item, below):
                faults.append(f"{item}: does not touch {below}")
            below = item
        return faults + _others_on_board(scene, spec)
    faults += [f"{item}: not in the bin" for item in spec.objects
               if item in spec.order and not _in_bin(scene, item)]
    return faults + _others_in_bin(scene, spec)
