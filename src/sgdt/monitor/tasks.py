"""Task families in the closed loop: how a family's domain is read from the scene, asked by
name.

A family's symbolic side (:class:`sgdt.symbolic.tasks.TaskFamily`) names its perception in
``perception`` (``"module:Class"``, by convention ``sgdt.tasks.<name>.monitor``): a
:class:`Grounding` with the domain's predicates in the order a problem's ``:init`` lists
them, which of them no action changes, the facts of where placed items lie (a stack, a bin's
slots) and the static facts from the spec. :func:`sgdt.monitor.perceive.perceive` reads what
every family shares (grasps, loose items, ownership by reach) and asks the family for the
rest; the perceived :class:`~sgdt.monitor.state.State` and the execution monitor ask it for
the predicates.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import lru_cache
from typing import TYPE_CHECKING

from sgdt.errors import InputError

if TYPE_CHECKING:
    import numpy as np

    from sgdt.symbolic.tasks import TaskSpec

Fact = tuple[str, ...]
# (robot, point, margin) -> whether the robot reaches the point (workspace box widened by the
# margin in x and y, and IK), as perception judges it
Reaches = Callable[[str, "np.ndarray", float], bool]


class Grounding:
    """A task family's perception. ``look`` is one perception of the scene
    (:class:`sgdt.monitor.perceive.Look`): its ``scene``, ``at`` (perceived centres), ``true``,
    ``foreign`` objects, the ``prior`` facts and the ``band``/``band2`` a threshold moves for
    them. Its ``name`` is the family's (a subclass of a shipped grounding sets its own).

    What :func:`sgdt.monitor.perceive.perceive` reads itself asks four predicates of the
    domain: ``gripper-free``, ``holding``, ``on-table`` (an item :meth:`places` leaves loose;
    a family whose items always have a place leaves none) and ``belongs-to`` (a loose item's
    arm by reach, another item's from ``spec.owners``; only if :attr:`predicates` has it)."""

    name: str = ""
    """The family's name (``TaskSpec.task``)."""
    predicates: tuple[str, ...] = ()
    """The domain's predicates in the order a problem's ``:init`` lists them, static ones last."""
    static: frozenset[str] = frozenset()
    """The predicates no action changes: read from the spec, not the scene."""

    def places(self, look, spec: "TaskSpec", loose: list[str], facts: set[Fact],
               reaches: Reaches, robots: tuple[str, ...] = ()) -> tuple[list[str], list[str]]:
        """Add the facts of where the placed items lie to ``facts`` (``loose``: the items
        neither held nor gone; ``robots``: the scene's arms); return the items still loose,
        and the places a foreign object takes (for ``State.blocked``)."""
        raise NotImplementedError

    def static_facts(self, spec: "TaskSpec") -> set[Fact]:
        """The facts no action changes and no scene shows (a recipe, a packing order)."""
        return set()


def grounding(name: str) -> Grounding:
    """The perception of the family ``name`` as it is registered now; InputError for a family
    that has none."""
    from sgdt.symbolic.tasks import family, loaded

    target = family(name).perception
    if not target:
        have = ", ".join(f.name for f in loaded() if f.perception) or "no task"
        raise InputError(f"perception grounds the domains of {have}; the {name} task has none "
                         "yet (run it with --open-loop)")
    return _load(name, target)


@lru_cache(maxsize=None)
def _load(name: str, target: str) -> Grounding:
    """A grounding, imported and made once per (family, target), as the scenes are."""
    from sgdt.symbolic.tasks import load_plugin

    return load_plugin(target, Grounding, name, f"the perception of task {name!r}")
