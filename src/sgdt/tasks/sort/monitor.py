"""Cube sorting as perception reads it: the panel each cube lies on (``on``), the panels no cube
or foreign object takes (``clear``), and the arms' reach (``reaches``) from the spec.

The domain has one place for a cube that no arm holds: a panel. A cube lies on its target
panel when its perceived centre lies over that panel's square, as the strict success check
has it (:func:`sgdt.tasks.sort.sim.over_panel`), and else on the free panel whose centre is
nearest (a cube the expert put down lies within a few millimetres of it; a cube knocked or
dropped between two panels, on the nearer one that is not its target, so that a cube near its
target but off it is never taken for sorted). That is the nearest thing the domain can say
of a cube off every panel, and enough to act on: the
encoder aims a PICK at the cube where it lies, never at the panel's centre, and the
reachability check asks the acting arm to reach that point. Two cubes nearest one panel (one
fallen on the other, or beside it): the nearer has it, the other the nearest panel still
free (the domain's one cube per panel), so the plan may count that panel taken. A foreign
object takes the panel nearest it. Stable under noise: panels lie 32 cm or more apart, so a
cube on one lies 16 cm (32 deviations of 5 mm noise) from the halfway line to the next.
"""

from __future__ import annotations

import math

from sgdt.monitor.tasks import Grounding
from sgdt.tasks.sort.sim import over_panel
from sgdt.tasks.sort.symbolic import PANEL_XY, PANELS, REACH, TARGETS


class SortGrounding(Grounding):
    name = "sort"
    predicates = ("gripper-free", "holding", "on", "clear", "reaches")
    static = frozenset({"reaches"})

    def places(self, look, spec, loose, facts, reaches, robots=()):
        """The ``on`` and ``clear`` facts: every cube no arm holds lies on a panel (none stays
        loose); the panels a foreign object takes."""
        taken: dict[str, str] = {}
        free = list(PANELS)
        # the cubes nearest a panel's centre first: each takes its nearest free panel
        order = sorted(loose, key=lambda c: min(math.dist(look.at[c][:2], PANEL_XY[p])
                                               for p in PANELS))
        for cube in order:
            at = look.at[cube]
            target = TARGETS[cube]
            if target in free and over_panel(at, target):
                panel = target
            else:
                panel = min((p for p in free if p != target),
                            key=lambda p: math.dist(at[:2], PANEL_XY[p]))
            taken[panel] = cube
            free.remove(panel)
            facts.add(("on", cube, panel))
        blocked = {min(PANELS, key=lambda p: math.dist(at[:2], PANEL_XY[p]))
                   for at, _, _ in look.foreign}
        facts |= {("clear", p) for p in PANELS if p not in taken and p not in blocked}
        return [], sorted(blocked - set(taken), key=PANELS.index)

    def static_facts(self, spec):
        return {("reaches", r, p) for r, panels in REACH.items() for p in panels}
