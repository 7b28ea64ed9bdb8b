"""The two-arm tasks' table as RoCoBench lays it out (shared/roco-facts.md), in metres: the
table, the cutting board, the bin and its slots, the items' shapes, masses and colours, and the
arms (model, base, rail, rest pose, workspace box). The families' scene sides
(``sgdt.tasks.sandwich.sim``, ``sgdt.tasks.grocery.sim``), the scene, the encoder h(·), the
geometry of the success checks and perception read it from here.
"""

from __future__ import annotations

import itertools
import math

from sgdt.sim.robots import ArmSpec

TABLE_TOP = 0.15
BOARD_CENTER = (0.0, 0.5, 0.16)
BOARD_HALF = (0.17, 0.25, 0.02)
BIN_CENTER = (0.45, 0.5, 0.16)
BIN_HALF = (0.35, 0.2, 0.02)
BIN_WALL = 0.12
SLOT_OFFSETS = {"bin_front_left": (-0.2, -0.085), "bin_front_middle": (0.0, -0.085),
                "bin_front_right": (0.2, -0.085), "bin_back_left": (-0.2, 0.085),
                "bin_back_middle": (0.0, 0.085), "bin_back_right": (0.2, 0.085)}

# half extents (x, y, z) of boxes; ("sphere", r) and ("cylinder", r, half height) otherwise
SHAPES = {
    "bread_slice1": (0.07, 0.07, 0.015), "bread_slice2": (0.07, 0.07, 0.015),
    "cheese": (0.07, 0.07, 0.005), "bacon": (0.06, 0.035, 0.005),
    "tomato": (0.06, 0.06, 0.005), "cucumber": (0.06, 0.06, 0.005),
    "ham": (0.06, 0.06, 0.005), "beef_patty": (0.06, 0.06, 0.005),
    "apple": ("sphere", 0.04), "banana": (0.07, 0.02, 0.02), "milk": (0.035, 0.035, 0.09),
    "soda_can": ("cylinder", 0.037, 0.06), "bread": (0.044, 0.058, 0.042),
    "cereal": (0.06, 0.022, 0.09),
    # foods no training episode contains (sgdt.symbolic.problems.UNSEEN_FOODS): thicker,
    # rounder and lighter than the known ones
    "lettuce": (0.075, 0.065, 0.012), "onion_rings": ("cylinder", 0.045, 0.012),
    "fried_egg": ("cylinder", 0.055, 0.006), "avocado": (0.05, 0.035, 0.014),
}
MASSES = {"lettuce": 0.03, "onion_rings": 0.05, "fried_egg": 0.04, "avocado": 0.06}  # else 0.1
COLORS = {
    "bread_slice1": (0.87, 0.72, 0.45), "bread_slice2": (0.80, 0.62, 0.35),
    "cheese": (1.0, 0.85, 0.1), "bacon": (0.8, 0.25, 0.2), "tomato": (0.95, 0.1, 0.1),
    "cucumber": (0.2, 0.7, 0.2), "ham": (1.0, 0.6, 0.7), "beef_patty": (0.4, 0.2, 0.1),
    "lettuce": (0.45, 0.85, 0.3), "onion_rings": (0.95, 0.85, 0.6),
    "fried_egg": (1.0, 0.98, 0.9), "avocado": (0.55, 0.7, 0.2),
    "apple": (0.85, 0.1, 0.1), "banana": (1.0, 0.9, 0.2), "milk": (0.95, 0.95, 0.95),
    "soda_can": (0.2, 0.4, 0.9), "bread": (0.75, 0.55, 0.3), "cereal": (0.9, 0.5, 0.1),
}

ARMS = {
    "sandwich": (
        ArmSpec("chad", "ur5e", (0.0, -0.12, TABLE_TOP), 0.0, (-0.2, 1.0), (0.45, 0.12, 0.45),
                ((-0.1, 1.3), (-0.2, 0.7), (0.155, 1.0))),
        ArmSpec("dave", "ur5e", (0.0, 1.12, TABLE_TOP), math.pi, (-0.2, 1.0),
                (-0.45, 0.88, 0.45), ((-1.4, 0.1), (0.3, 1.5), (0.155, 1.0))),
    ),
    "grocery": (
        ArmSpec("alice", "ur5e", (0.0, -0.07, TABLE_TOP), 0.0, (-0.9, 0.9), (-0.1, 0.15, 0.55),
                ((-1.0, 1.0), (-0.2, 1.2), (0.155, 1.0))),
        ArmSpec("bob", "panda", (0.0, 1.05, TABLE_TOP), math.pi, (-0.9, 0.9), (-0.1, 0.85, 0.55),
                ((-1.0, 1.0), (-0.2, 1.2), (0.155, 1.0))),
    ),
}


def add_items(shapes: dict, colors: dict, masses: dict, owner: str) -> None:
    """Make a task family's own items known to the scene, the encoder and the collision model
    (a family's :attr:`sgdt.sim.tasks.SceneTask.shapes`, added when its scene is loaded). An
    item already known with another shape or colour is refused: item names are shared by
    every family."""
    from sgdt.errors import InputError

    for name, shape in shapes.items():
        shape = tuple(shape)
        if name not in colors:
            raise InputError(f"the {owner} scene gives {name!r} a shape but no colour")
        if name in SHAPES and (SHAPES[name], COLORS[name]) != (shape, tuple(colors[name])):
            raise InputError(f"the {owner} scene's item {name!r} differs from the {name!r} "
                             "another task has: choose another name")
        SHAPES[name], COLORS[name] = shape, tuple(colors[name])
        if name in masses:
            MASSES[name] = float(masses[name])


def half_height(name: str) -> float:
    shape = SHAPES[name]
    if shape[0] == "sphere":
        return shape[1]
    if shape[0] == "cylinder":
        return shape[2]
    return shape[2]


def slot_position(slot: str) -> tuple[float, float, float]:
    dx, dy = SLOT_OFFSETS[slot]
    return (BIN_CENTER[0] + dx, BIN_CENTER[1] + dy, BIN_CENTER[2] + BIN_HALF[2])


BOARD = "cutting_board"
# the top of the bin's base, which the slots' centres lie on
BIN_FLOOR = BIN_CENTER[2] + BIN_HALF[2]
# m: an item lies in a slot when its centre is within a quarter of the distance between
# neighbouring slot centres (0.17 m) of that slot's centre, the inner half of the way to the
# line halfway between two slots; farther out it lies between them. A PUT completes with the
# tool within the env's tolerance (2 cm) of the slot's centre, well inside it.
SLOT_TOLERANCE = min(math.dist(slot_position(a)[:2], slot_position(b)[:2])
                     for a, b in itertools.combinations(SLOT_OFFSETS, 2)) / 4


# m: a table spot (a family's ``SceneTask.table_spots``) is free when no other item's centre
# lies this close (xy)
FREE_RADIUS = 0.12

