"""Problem generation across task families, as PDDL the shipped domains read.

The facade over the task families (:mod:`sgdt.symbolic.tasks`): :func:`generate` draws an
episode of any registered family by name, and :func:`canonical_plan`, :func:`random_plan` and
:func:`canonical_plan_from` ask the episode's family. The layout is also written into the PDDL
as ``; sgdt-layout`` comments, so a problem file alone is enough to rebuild its scene
(:func:`sgdt.symbolic.problem.spec_of` reads it back). The two-arm families' names and
constants are re-exported here for the modules that use them.
"""

from __future__ import annotations

import numpy as np

from sgdt.errors import InputError
from sgdt.symbolic.plan import Plan, Step
from sgdt.symbolic.tasks import TaskSpec, family
from sgdt.tasks.grocery.symbolic import (BIN_SLOTS, GROCERIES, GROCERY_CELLS, GROCERY_ROBOTS,
                                         ROCOBENCH_BASES, closest_first, grocery, grocery_pddl)
from sgdt.tasks.sandwich.symbolic import (FOODS, JITTER, LEFT_PANELS, RECIPES, RECIPES_BY_SIZE,
                                          RIGHT_PANELS, SANDWICH_ROBOTS, UNSEEN_FOODS, sandwich,
                                          sandwich_pddl)

__all__ = ["BIN_SLOTS", "FOODS", "GROCERIES", "GROCERY_CELLS", "GROCERY_ROBOTS", "JITTER",
           "LEFT_PANELS", "RECIPES", "RECIPES_BY_SIZE", "RIGHT_PANELS", "ROCOBENCH_BASES",
           "SANDWICH_ROBOTS", "UNSEEN_FOODS", "TaskSpec", "canonical_plan", "canonical_plan_from",
           "closest_first", "generate", "grocery", "grocery_pddl", "pick", "put", "random_plan",
           "sandwich", "sandwich_pddl"]


def generate(task: str, **kwargs) -> TaskSpec:
    """``generate("sandwich", items=8, seed=3)``, ``generate("grocery", seed=3)``, or any
    registered family's episode with its own options; an unknown task names the known ones."""
    if not isinstance(task, str):
        raise InputError(f"a task is named by a string, not {task!r}")
    return family(task).generate(**kwargs)


def pick(robot: str, obj: str) -> Step:
    return Step("pick", (robot, obj))


def put(robot: str, obj: str, target: str) -> Step:
    return Step("put", (robot, obj, target))


def canonical_plan(spec: TaskSpec) -> Plan:
    """The spec's natural optimal plan (its family's: sandwich, each food in recipe order onto
    the previous one; grocery, each item in packing order into the slots front to back)."""
    return spec.family.canonical_plan(spec)


def random_plan(spec: TaskSpec, rng: np.random.Generator) -> Plan:
    """A random optimal plan of the spec: the demonstrations must cover every plan a planner
    may write, not only :func:`canonical_plan`."""
    return spec.family.random_plan(spec, rng)


def canonical_plan_from(task: str, facts: dict[str, list[tuple[str, ...]]]) -> Plan:
    """The natural optimal plan from a mid-task state (``facts``: predicate -> argument
    tuples, as :meth:`sgdt.symbolic.pddl.Task.initial_facts` gives them), in the form of
    :func:`canonical_plan`: the planner's targets from perceived states."""
    return family(task).plan_from(facts)
