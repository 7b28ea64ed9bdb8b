"""Task families in the simulator: what a family's PyBullet scene is, asked by name.

A family's symbolic side (:class:`sgdt.symbolic.tasks.TaskFamily`) names its simulator side
in ``scene`` (``"module:Class"``, by convention ``sgdt.tasks.<name>.sim``): a
:class:`SceneTask` with its arms, the fixtures it adds to the table, the places a PUT may
name and their top faces, the table spots items lie on, how the expert travels, how a
release lands, which disturbances it has, its constraint rules and the success checks. The
env, the scene, the encoder h(·), the expert, the constraint rules, the reachability check and
the disturbances ask it instead of branching on the family's name, so a new family with a
scene edits none of them.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from functools import lru_cache
from types import MappingProxyType
from typing import TYPE_CHECKING

import numpy as np

from sgdt.errors import InputError
from sgdt.sim.layout import FREE_RADIUS

if TYPE_CHECKING:
    from pathlib import Path

    from sgdt.sim.robots import ArmSpec
    from sgdt.symbolic.tasks import TaskSpec


class SceneTask:
    """A task family's PyBullet side. A family overrides what it has."""

    name: str = ""
    """The family's name (``TaskSpec.task``)."""
    arms: "tuple[ArmSpec, ...]" = ()
    """Its arms, in the order the env's action and the encoder's subgoal list them."""
    table_spots: Mapping[str, tuple[tuple[float, float], ...]] = MappingProxyType({})
    """Where an item may lie on the table, by the arm whose side it is: a put-down sets an
    item there, a knock or a move too."""
    hover: float = 0.30
    """The expert's travel height (m, world z) between a grasp and a place."""
    square_release: bool = False
    """Whether a release turns the held item to yaw 0 first (square in a slot)."""
    turn_moved: bool = False
    """Whether an item a disturbance moves lands turned at random (else at yaw 0)."""
    refused_disturbances: Mapping[str, str] = MappingProxyType({})
    """Disturbance kinds this family has no such thing for, with the reason (``block`` is
    refused as well wherever :meth:`block_slots` is empty)."""
    shapes: Mapping[str, tuple] = MappingProxyType({})
    """The family's own items (those :data:`sgdt.sim.layout.SHAPES` does not hold yet): half
    extents (x, y, z) of a box, ``("sphere", r)`` or ``("cylinder", r, half height)``."""
    colors: Mapping[str, tuple[float, float, float]] = MappingProxyType({})
    """Their colours (RGB, 0-1)."""
    masses: Mapping[str, float] = MappingProxyType({})
    """Their masses (kg; 0.1 where not given)."""

    @property
    def robots(self) -> tuple[str, ...]:
        return tuple(a.name for a in self.arms)

    @property
    def rest(self) -> np.ndarray:
        """The arms' rest poses (tool xyz each), shape (arms, 3)."""
        return np.array([a.rest for a in self.arms], float)

    def episode(self, seed: int, *, items: int, recipe: str | None, change: int,
                unseen: bool) -> "TaskSpec":
        """The env's episode for a seed, from the env's options (those the family has)."""
        from sgdt.symbolic.problems import generate
        from sgdt.symbolic.tasks import family

        return generate(self.name, seed=seed, **family(self.name).take(
            items=items, recipe=recipe, change=change, unseen=unseen))

    def rules_file(self) -> "Path":
        """Its constraint rules (TOML, :mod:`sgdt.sim.constraints`): the shipped
        ``rules/<name>.toml`` by default."""
        from sgdt.data import data_dir

        return data_dir("rules") / f"{self.name}.toml"

    def build(self, scene) -> None:
        """Add the family's fixtures to a scene that holds the table (``scene.add_fixture``)."""

    def places(self) -> dict[str, tuple[float, float, float]]:
        """Every fixture a PUT may name, with the centre of its top face (world, m)."""
        return {}

    def block_slots(self) -> dict[str, tuple[float, float, float]]:
        """The places a ``block`` disturbance may put a foreign object into (the bin's slots),
        with the centre of each one's floor; empty: the family has no ``block``."""
        return {}

    def free_spots(self, robot: str, occupied) -> list[tuple[float, float]]:
        """The table spots of ``robot``'s side that no point of ``occupied`` (xy) is near."""
        return [s for s in self.table_spots[robot]
                if all(math.dist(s, o[:2]) >= FREE_RADIUS for o in occupied)]

    def placement_faults(self, scene, spec: "TaskSpec") -> list[str]:
        """What keeps the items from being placed, by the strict check (empty: placed)."""
        raise NotImplementedError

    def contact_faults(self, scene, spec: "TaskSpec") -> list[str]:
        """What keeps the items from being placed, by the looser contact check."""
        raise NotImplementedError


def scene_task(name: str) -> SceneTask:
    """The simulator side of the family ``name`` as it is registered now; InputError for a
    family without one."""
    from sgdt.symbolic.tasks import family, loaded

    target = family(name).scene
    if not target:
        from sgdt.sim.rocobench import TASKS as ROCOBENCH_TASKS

        have = ", ".join(f.name for f in loaded() if f.scene)
        raise InputError(f"the {name} task has no PyBullet scene (tasks with one: {have})"
                         + ("; 'sgdt simulate --sim rocobench' runs it in RoCoBench's MuJoCo "
                            "scene" if name in ROCOBENCH_TASKS else ""))
    return _load(name, target)


@lru_cache(maxsize=None)
def _load(name: str, target: str) -> SceneTask:
    """A scene's class, imported and made once per (family, target): a family registered
    again with another scene gets that one."""
    from sgdt.sim.layout import add_items
    from sgdt.symbolic.tasks import load_plugin

    task = load_plugin(target, SceneTask, name, f"the scene of task {name!r}")
    add_items(dict(task.shapes), dict(task.colors), dict(task.masses), name)
    return task
