"""Grocery packing as perception reads it: which bin slot each item lies in (``in``,
``packed``), which slots are free (``slot-free``: neither an item nor a foreign object is in
it), and the packing order (``after``) from the spec."""

from __future__ import annotations

import math

import numpy as np

from sgdt.monitor.tasks import Grounding
from sgdt.sim.layout import BIN_CENTER, SLOT_TOLERANCE, slot_position
from sgdt.tasks.grocery.symbolic import BIN_SLOTS

# an item or object is inside the bin when its centre is above the bin base's middle plane:
# lower than any item lying in it by 4 cm (a slot's column holds nothing below its floor)
IN_BIN = BIN_CENTER[2]


def slot_of(look, at: np.ndarray, item: str | None = None) -> str | None:
    """The bin slot a perceived centre (of ``item``, if it is one) lies in, if any: the
    nearest within the tolerance, or the prior's slot of the item within its band."""
    if at[2] <= IN_BIN:
        return None
    off = {s: math.dist(at[:2], slot_position(s)[:2]) for s in BIN_SLOTS}
    kept = next((s for s in BIN_SLOTS if ("in", item, s) in look.prior), None)
    if kept and off[kept] <= SLOT_TOLERANCE + look.band:
        return kept
    slot = min(off, key=off.get)
    return slot if off[slot] <= SLOT_TOLERANCE else None


class GroceryGrounding(Grounding):
    name = "grocery"
    predicates = ("gripper-free", "holding", "packed", "in", "slot-free", "on-table",
                  "belongs-to", "after")
    static = frozenset({"after"})

    def places(self, look, spec, loose, facts, reaches, robots=()):
        """The ``in``, ``packed`` and ``slot-free`` facts; the slots a foreign object takes
        (in a slot, or over a slot's centre)."""
        filled, rest = set(), []
        for item in loose:
            slot = slot_of(look, look.at[item], item)
            if slot is None:
                rest.append(item)
            else:
                facts |= {("in", item, slot), ("packed", item)}
                filled.add(slot)
        blocked = set()
        for at, lo, hi in look.foreign:
            slot = slot_of(look, at)
            if slot is not None:
                blocked.add(slot)
            if hi[2] > IN_BIN:
                blocked |= {s for s in BIN_SLOTS
                            if all(lo[k] <= slot_position(s)[k] <= hi[k] for k in (0, 1))}
        facts |= {("slot-free", s) for s in BIN_SLOTS if s not in filled | blocked}
        return rest, sorted(blocked - filled, key=BIN_SLOTS.index)

    def static_facts(self, spec):
        order = spec.order
        return {("after", i, order[k - 1] if k else "bin") for k, i in enumerate(order)} \
            | {("packed", "bin")}
