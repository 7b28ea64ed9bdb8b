"""Cube sorting in PyBullet: seven panels in a row, three arms on rails, and when the cubes are
sorted.

RoCo's table (``rocobench/envs/task_sort.xml``) as :mod:`sgdt.tasks.sort.symbolic` has it:
panels 1-7 at RoCo's x (y = 0.5), the blue square to panel 2, the pink polygon to panel 4, the
yellow trapezoid to panel 6, with RoCo's cube sizes (the polygon as RoCo's own box stand-in for
its mesh). The arms are sgdt's (a UR5e, a Panda and a UR5e, as RoCo's Alice, Bob and Chad),
each on its own rail, and each one's workspace box (``rules/sort.toml``) holds its three panels
and no other: alice 1-3 and chad 5-7 from the near side, bob 3-5 from the far side, so a cube
changes hands on panel 3 or 5, as in RoCo. Where this differs from RoCo: every panel is a flat
marker 2 mm high (RoCo raises the three target panels 4 cm), and the arms move kinematically.

Strict check: no arm holds a cube, and each cube lies on its target panel: its centre over the
panel's 28 cm square (RoCo's target panels' size) and resting on it (its centre no higher
than where it would rest on its largest face, give or take 3.5 cm: not on another cube); on
its side will do. Contact
check (RoCo's ``get_reward_done``): each cube touches its target panel or its centre lies
within 10 cm of the panel's middle.
"""

from __future__ import annotations

import math

from sgdt.sim.layout import SHAPES, TABLE_TOP
from sgdt.sim.robots import ArmSpec
from sgdt.sim.tasks import SceneTask
from sgdt.tasks.sort.symbolic import CUBES, PANEL_XY, PANELS, REACH, TARGETS

PANEL_HALF_Z = 0.001
TARGET_HALF = 0.14  # m: RoCo's target panels, 28 cm square
MARKER_HALF = 0.06  # the other panels (RoCo's are invisible sites): small markers
ROCO_MIDDLE = 0.10  # m: RoCo's "within 10 cm of the panel's middle"
PANEL_COLOURS = {"panel2": (0.25, 0.4, 0.9), "panel4": (0.95, 0.55, 0.7),
                 "panel6": (0.95, 0.85, 0.25)}
MARKER_COLOUR = (0.75, 0.75, 0.75)
ARMS = (
    ArmSpec("alice", "ur5e", (-0.76, -0.07, TABLE_TOP), 0.0, (-0.45, 0.45), (-0.76, 0.2, 0.5),
            ((-1.3, -0.25), (-0.2, 0.8), (0.155, 1.0))),
    ArmSpec("bob", "panda", (0.0, 1.05, TABLE_TOP), math.pi, (-0.5, 0.5), (0.0, 0.8, 0.5),
            ((-0.55, 0.55), (0.2, 1.2), (0.155, 1.0))),
    ArmSpec("chad", "ur5e", (0.8, -0.07, TABLE_TOP), 0.0, (-0.45, 0.45), (0.8, 0.2, 0.5),
            ((0.25, 1.35), (-0.2, 0.8), (0.155, 1.0))),
)


def over_panel(at, panel: str) -> bool:
    """Whether a point's xy lies over the panel's square."""
    half = TARGET_HALF if panel in PANEL_COLOURS else MARKER_HALF
    x, y = PANEL_XY[panel]
    return abs(at[0] - x) <= half and abs(at[1] - y) <= half


# m: a cube rests on a panel when its centre lies no higher than this above where it would on
# its largest face; one on another cube lies 7 cm higher or more (the least cube is 7 cm tall)
RESTING_BAND = 0.035


def resting(cube: str, at) -> bool:
    """Whether a cube's centre at ``at`` lies no higher than it would resting on a panel on
    any of its faces (on its side will do), give or take :data:`RESTING_BAND`: not on another
    cube or object."""
    shape = SHAPES[cube]
    half = max(shape[1:] if isinstance(shape[0], str) else shape)
    return float(at[2]) <= TABLE_TOP + 2 * PANEL_HALF_Z + half + RESTING_BAND


def panel_top(panel: str) -> tuple[float, float, float]:
    x, y = PANEL_XY[panel]
    return (x, y, TABLE_TOP + 2 * PANEL_HALF_Z)


class SortScene(SceneTask):
    name = "sort"
    arms = ARMS
    table_spots = {r: tuple(PANEL_XY[p] for p in REACH[r]) for r in REACH}
    # the carried cube's bottom passes over the tallest cube's top (10.6 cm each) with 4 cm
    hover = 0.42
    shapes = {"blue_square": (0.04, 0.04, 0.04), "pink_polygon": (0.037, 0.037, 0.053),
              "yellow_trapezoid": (0.04, 0.06, 0.035)}
    colors = {"blue_square": (0.2, 0.35, 0.9), "pink_polygon": (0.95, 0.45, 0.65),
              "yellow_trapezoid": (0.95, 0.8, 0.15)}

    def episode(self, seed: int, *, items: int, recipe: str | None, change: int,
                unseen: bool):
        """The env's episode: ``recipe`` is the layout rule (``TaskSpec.recipe``; default
        ``any``); sorting has no items, changes or unseen foods to choose."""
        from sgdt.symbolic.problems import generate

        return generate(self.name, seed=seed, layout=recipe or "any")

    def build(self, scene) -> None:
        for panel in PANELS:
            half = TARGET_HALF if panel in PANEL_COLOURS else MARKER_HALF
            x, y, z = panel_top(panel)
            scene.add_fixture(panel, (x, y, z - PANEL_HALF_Z), (half, half, PANEL_HALF_Z),
                              PANEL_COLOURS.get(panel, MARKER_COLOUR))

    def places(self):
        return {p: panel_top(p) for p in PANELS}

    def placement_faults(self, scene, spec) -> list[str]:
        faults = []
        for cube in CUBES:
            panel = TARGETS[cube]
            at = scene.position(cube)
            if not over_panel(at, panel):
                off = math.dist(at[:2], PANEL_XY[panel])
                faults.append(f"{cube}: not over {panel} ({100 * off:.1f} cm from its centre)")
            elif not resting(cube, at):
                faults.append(f"{cube}: not resting on {panel}")
        return faults

    def contact_faults(self, scene, spec) -> list[str]:
        return [f"{cube}: neither on {TARGETS[cube]} nor within 10 cm of its middle"
                for cube in CUBES if not scene.touching(cube, TARGETS[cube])
                and math.dist(scene.position(cube)[:2], PANEL_XY[TARGETS[cube]]) > ROCO_MIDDLE]


