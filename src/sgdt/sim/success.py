"""Whether an episode left its items placed: the strict check, which is what ``success`` and
``placement_success`` mean, and the looser contact check beside it (``contact_success``).

No arm may hold an item in either; what placed means beyond that is the task family's
(:class:`sgdt.sim.tasks.SceneTask`: a sandwich's stack in ``sgdt.tasks.sandwich.sim``, the
packed bin's slots in ``sgdt.tasks.grocery.sim``), on the geometry of :mod:`sgdt.sim.geometry`
and :mod:`sgdt.sim.layout`.
"""

from __future__ import annotations

from sgdt.sim.tasks import scene_task
from sgdt.symbolic.problems import TaskSpec


def _held(scene, robots) -> list[str]:
    return [f"{r} holds {scene.holding(r)}" for r in robots if scene.holding(r)]


def placement_faults(scene, spec: TaskSpec, robots) -> list[str]:
    """What keeps the items from being placed, by the strict check (empty: placed); a scene
    that judges by its benchmark's own rule (RoCoBench's) answers for itself."""
    if hasattr(scene, "placement_faults"):
        return _held(scene, robots) + scene.placement_faults(spec)
    return _held(scene, robots) + scene_task(spec.task).placement_faults(scene, spec)


def contact_faults(scene, spec: TaskSpec, robots) -> list[str]:
    """What keeps the items from being placed, by the contact check (empty: placed)."""
    if hasattr(scene, "contact_faults"):
        return _held(scene, robots) + scene.contact_faults(spec)
    return _held(scene, robots) + scene_task(spec.task).contact_faults(scene, spec)
