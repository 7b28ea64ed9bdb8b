"""Sandwich making in PyBullet: the cutting board, Chad and Dave on their rails, and when a
sandwich stands.

Strict check: no arm holds an item, each recipe item, in order, rests on the one before it
(the first on the cutting board): its centre lies over the item below (the vertical line
through its centre passes through that item's body, as its real shape and pose in the scene
give it), above it (its centre higher than the item below's) and touching it; no food outside
the recipe touches the board. Contact check (RoCo's): each recipe item touches the one before
it and the other foods do not touch the board; an item leaning on the side of the one below,
or lying under it, passes it.
"""

from __future__ import annotations

from sgdt.sim.geometry import over
from sgdt.sim.layout import ARMS, BOARD, BOARD_CENTER, BOARD_HALF
from sgdt.sim.tasks import SceneTask
from sgdt.tasks.sandwich.symbolic import LEFT_PANELS, RIGHT_PANELS

BOARD_COLOUR = (0.6, 0.45, 0.3)


class SandwichScene(SceneTask):
    name = "sandwich"
    arms = ARMS["sandwich"]
    table_spots = {"dave": LEFT_PANELS, "chad": RIGHT_PANELS}
    hover = 0.30
    refused_disturbances = {"block": "block puts a foreign object into a bin slot: a grocery "
                                     "disturbance (the sandwich task has no slots)"}

    def build(self, scene) -> None:
        scene.add_fixture(BOARD, BOARD_CENTER, BOARD_HALF, BOARD_COLOUR)

    def places(self):
        return {BOARD: (BOARD_CENTER[0], BOARD_CENTER[1], BOARD_CENTER[2] + BOARD_HALF[2])}

    def placement_faults(self, scene, spec) -> list[str]:
        faults, below = [], BOARD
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

    def contact_faults(self, scene, spec) -> list[str]:
        faults, below = [], BOARD
        for item in spec.order:
            if not scene.touching(item, below):
                faults.append(f"{item}: does not touch {below}")
            below = item
        return faults + _others_on_board(scene, spec)


def _others_on_board(scene, spec) -> list[str]:
    return [f"{f} (not in the recipe) touches the board" for f in spec.objects
            if f not in spec.order and scene.touching(f, BOARD)]
