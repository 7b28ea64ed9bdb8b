"""Sandwich making as perception reads it: the stack on the cutting board, read from the
board up in recipe order (``on``, ``top``), and the recipe (``next-item``) from the spec.

Resting on: f rests on s when the vertical line through f's perceived centre, shifted by the
offset of s's perceived centre from its own, passes through s's body (the strict success
check's footprint test, :func:`sgdt.sim.geometry.over`), and the gap from s's top face to f's
underside is within :data:`HEIGHT_BAND` either way (module docstring of
:mod:`sgdt.monitor.perceive`: why the thresholds are stable under noise).
"""

from __future__ import annotations

import numpy as np

from sgdt.monitor.tasks import Grounding
from sgdt.sim.geometry import over
from sgdt.sim.layout import BOARD, half_height

# m: the gap from the top face of the item below to the underside of the one above, either
# way, within which it rests on it: a stacked item's is within a millimetre; 35 mm is 4.9
# standard deviations of the difference of two perceptions at 5 mm of noise
HEIGHT_BAND = 0.035


def rests_on(look, item: str, below: str) -> bool:
    """Whether ``item`` rests on ``below`` (an item, or the cutting board), as perceived."""
    at = look.at[item]
    if below == BOARD:
        point, top, margin = at, float(look.scene.top(BOARD)[2]), look.band  # as it lies
    else:  # the perceived offset, laid on ``below``'s body as it lies
        point = look.true[below] + (at - look.at[below])
        top, margin = look.at[below][2] + half_height(below), look.band2
    margin = margin if ("on", item, below) in look.prior else 0.0
    gap = at[2] - half_height(item) - top
    return abs(gap) <= HEIGHT_BAND + margin and over(look.scene, below, point, margin)


class SandwichGrounding(Grounding):
    name = "sandwich"
    predicates = ("gripper-free", "holding", "top", "on", "on-table", "belongs-to", "next-item")
    static = frozenset({"next-item"})

    def places(self, look, spec, loose, facts, reaches, robots=()):
        """The stack's ``on`` and ``top`` facts. Its first item counts as on the board only
        where every arm reaches its top (the recipe's later items are put on it by either
        arm); elsewhere on the board it is loose, to be picked and put down again."""
        def everyone_reaches(item: str) -> bool:
            point = look.at[item] + np.array([0.0, 0.0, half_height(item)])
            margin = look.band if ("on", item, BOARD) in look.prior else 0.0
            return all(reaches(r, point, margin) for r in robots)

        loose, below = list(loose), BOARD
        for item in spec.order:
            if item not in loose or not rests_on(look, item, below) or (
                    below == BOARD and not everyone_reaches(item)):
                break
            facts.add(("on", item, below))
            loose.remove(item)
            below = item
        # an item the recipe no longer has (left out or replaced by the operator's guidance)
        # that lies on the stack's top is part of the stack: nothing of the recipe can go on
        # what it covers, and it is not on the table (an item of the recipe out of order stays
        # loose, to be picked off and put where it belongs)
        foreign = [i for i in loose if i not in spec.order and rests_on(look, i, below)]
        if foreign:
            facts.add(("on", foreign[0], below))
            loose.remove(foreign[0])
            below = foreign[0]
        facts.add(("top", below))
        return loose, []

    def static_facts(self, spec):
        order = spec.order
        return {("next-item", f, order[k - 1] if k else BOARD) for k, f in enumerate(order)}
