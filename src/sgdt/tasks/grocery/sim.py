"""Grocery packing in PyBullet: the bin with its walls and six slots, Alice and Bob, and when
the groceries are packed.

Strict check: no arm holds an item, and each item of the packing lies in a bin slot: its
centre within :data:`sgdt.sim.layout.SLOT_TOLERANCE` of the slot's centre
(:func:`sgdt.sim.layout.slot_position`, the point the encoder puts it at) and above the bin's
floor, with at most one item per slot; an item that guidance leaves out of the packing is not
in the bin. Any slot will do, not only the one the plan named: the task's goal (``packed`` for
every item, each PUT into a free slot) asks for nothing more (a slot that guidance names is the
plan's to obey: :func:`sgdt.symbolic.guidance.violations`). Contact check (RoCo's): every item's
centre is over the bin's footprint, above its base; two items in one slot pass it.
"""

from __future__ import annotations

import numpy as np

from sgdt.sim.layout import (ARMS, BIN_CENTER, BIN_FLOOR, BIN_HALF, BIN_WALL, SLOT_OFFSETS,
                             SLOT_TOLERANCE, slot_position)
from sgdt.sim.tasks import SceneTask
from sgdt.tasks.grocery.symbolic import GROCERY_CELLS

GREY = (0.35, 0.35, 0.4)
WALL_HALF_THICKNESS = 0.01


class GroceryScene(SceneTask):
    name = "grocery"
    arms = ARMS["grocery"]
    table_spots = {"alice": GROCERY_CELLS, "bob": GROCERY_CELLS}  # both reach every cell
    hover = 0.55
    square_release = True  # the wrist turns the item square to the slot before letting go
    turn_moved = True

    def build(self, scene) -> None:
        cx, cy, cz = BIN_CENTER
        hx, hy, hz = BIN_HALF
        t = WALL_HALF_THICKNESS
        scene.add_fixture("bin", BIN_CENTER, BIN_HALF, GREY)
        wall_z = cz + hz + BIN_WALL / 2
        scene.add_fixture("bin_wall_front", (cx, cy - hy - t, wall_z),
                          (hx + 2 * t, t, BIN_WALL / 2), GREY)
        scene.add_fixture("bin_wall_back", (cx, cy + hy + t, wall_z),
                          (hx + 2 * t, t, BIN_WALL / 2), GREY)
        scene.add_fixture("bin_wall_left", (cx - hx - t, cy, wall_z), (t, hy, BIN_WALL / 2), GREY)
        scene.add_fixture("bin_wall_right", (cx + hx + t, cy, wall_z), (t, hy, BIN_WALL / 2),
                          GREY)

    def places(self):
        return {slot: slot_position(slot) for slot in SLOT_OFFSETS}

    def block_slots(self):
        return self.places()

    def placement_faults(self, scene, spec) -> list[str]:
        faults: list[str] = []
        slots = {s: np.array(slot_position(s)[:2]) for s in SLOT_OFFSETS}
        held: dict[str, list[str]] = {}
        for item in (i for i in spec.objects if i in spec.order):  # (guidance may leave some out)
            at = scene.position(item)
            if at[2] <= BIN_FLOOR:
                faults.append(f"{item}: not above the bin's floor")
            off = {s: float(np.linalg.norm(at[:2] - xy)) for s, xy in slots.items()}
            slot = min(off, key=off.get)
            if off[slot] > SLOT_TOLERANCE:
                faults.append(f"{item}: in no slot ({100 * off[slot]:.1f} cm from {slot}'s "
                              "centre)")
            else:
                held.setdefault(slot, []).append(item)
        faults += [f"{slot} holds {', '.join(items)}" for slot, items in held.items()
                   if len(items) > 1]
        return faults + _others_in_bin(scene, spec)

    def contact_faults(self, scene, spec) -> list[str]:
        faults = [f"{item}: not in the bin" for item in spec.objects
                  if item in spec.order and not _in_bin(scene, item)]
        return faults + _others_in_bin(scene, spec)


def _in_bin(scene, item: str) -> bool:
    x, y, z = scene.position(item)
    return (abs(x - BIN_CENTER[0]) <= BIN_HALF[0] and abs(y - BIN_CENTER[1]) <= BIN_HALF[1]
            and z > BIN_CENTER[2])


def _others_in_bin(scene, spec) -> list[str]:
    return [f"{i} (left out of the packing) is in the bin" for i in spec.objects
            if i not in spec.order and _in_bin(scene, i)]
