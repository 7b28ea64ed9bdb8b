"""Cube sorting as perception reads it: the panel each cube lies on (``on``), the panels no cube
or foreign object takes (``clear``), and the arms' reach (``reaches``) from the spec.

The domain has one place for a cube that no arm holds: a panel. A cube lies on its target
panel when its perceived centre lies over that panel's square and it rests there, as the
strict success check has it (:func:`sgdt.tasks.sort.sim.over_panel`, ``resting``), and else
on the free panel whose centre is nearest, other than its target (a cube the expert put down
lies within a few millimetres of it; a cube knocked or dropped between two panels, on the
nearer one), so that a cube near its target but off it, or on another cube over it, is never
taken for sorted. That is the nearest thing the domain can say of a cube off every panel, and
enough to act on: the encoder aims a PICK at the cube where it lies, never at the panel's
centre, and the reachability check asks the acting arm to reach that point. Two cubes
nearest one panel: the nearer has it, the other the nearest panel still free (the domain's
one cube per panel), so the plan may count that panel taken. A foreign object takes the panel
nearest it, before any cube. Stable under noise: panels lie 32 cm or more apart, so a cube on
one lies 16 cm (32 deviations of 5 mm noise) from the halfway line to the next, and resting
or not is 7 deviations either way.
"""

from __future__ import annotations

import math

from sgdt.errors import InputError
from sgdt.monitor.tasks import Grounding
from sgdt.tasks.sort.sim import over_panel, resting
from sgdt.tasks.sort.symbolic import PANEL_XY, PANELS, REACH, TARGETS


class SortGrounding(Grounding):
    name = "sort"
    predicates = ("gripper-free", "holding", "on", "clear", "reaches")
    static = frozenset({"reaches"})

    def places(self, look, spec, loose, facts, reaches, robots=()):
        """The ``on`` and ``clear`` facts: every cube no arm holds lies on a panel (none stays
        loose); the panels a foreign object takes."""
        blocked = {min(PANELS, key=lambda p: math.dist(at[:2], PANEL_XY[p]))
                   for at, _, _ in look.foreign}
        taken: dict[str, str] = {}
        free = [p for p in PANELS if p not in blocked]
        # the cubes nearest a panel's centre first: each takes its nearest free panel
        order = sorted(loose, key=lambda c: min(math.dist(look.at[c][:2], PANEL_XY[p])
                                               for p in PANELS))
        for cube in order:
            at = look.at[cube]
            target = TARGETS[cube]
            others = [p for p in free if p != target]
            if target in free and over_panel(at, target) and resting(cube, at):
                panel = target
            elif others:
                panel = min(others, key=lambda p: math.dist(at[:2], PANEL_XY[p]))
            elif target in free:  # the one panel left
                panel = target
            else:  # every panel taken: no state of the domain has this cube
                raise InputError(f"perception: no free panel is left for {cube} (foreign "
                                 "objects take the others)")
            taken[panel] = cube
            free.remove(panel)
            facts.add(("on", cube, panel))
        facts |= {("clear", p) for p in free}
        return [], sorted(blocked, key=PANELS.index)

    def static_facts(self, spec):
        return {("reaches", r, p) for r, panels in REACH.items() for p in panels}
