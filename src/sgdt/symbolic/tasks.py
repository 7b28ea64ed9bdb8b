"""Task families as plug-ins: the episode spec, what a family is, and the registry that finds
a family's symbolic side by name.

A task family (sandwich making, grocery packing, cube sorting) is one folder,
``sgdt/tasks/<name>/``, with a module per layer it takes part in. Its symbolic side,
``sgdt.tasks.<name>.symbolic``, defines a :class:`TaskFamily`: the PDDL domain it plans in, its
problem generator, its canonical plans, how a problem text is read back into a spec and what
keeps its splits apart by content. The generator facade, the problem object and the splits'
keys ask this registry for a family by its name or by its domain's name instead of branching
on it, the simulator asks the family's ``scene`` (:mod:`sgdt.sim.tasks`) and the closed loop
its ``perception`` (:mod:`sgdt.monitor.tasks`); what still branches (the guidance language, the
CLI's task choices) is listed in docs/tasks.md.

A :class:`TaskSpec` is the single description of an episode (which objects, where they lie,
who handles what, in what order): the simulator builds its scene from the same spec, so the
PDDL problem and the scene always agree. What the spec means (its domain, robots, problem text
and plans) is its family's.

Families are registered by name and imported when first asked for, as unified-planning
registers its engines: the built-in ones below, others through :func:`register` or the
``sgdt.tasks`` entry-point group (``name = "package.module:FamilyClass"``; a built-in name
is never replaced). A family that cannot be loaded is an InputError when asked for by name and
is passed over, with a warning, where every family is listed.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from functools import lru_cache
from typing import TYPE_CHECKING, Any

from sgdt.errors import InputError

if TYPE_CHECKING:
    import numpy as np

    from sgdt.symbolic.plan import Plan

# name -> "module:class" of the family's symbolic side (imported on first use)
BUILTIN = {
    "sandwich": "sgdt.tasks.sandwich.symbolic:Sandwich",
    "grocery": "sgdt.tasks.grocery.symbolic:Grocery",
    "sort": "sgdt.tasks.sort.symbolic:Sort",
}
ENTRY_POINTS = "sgdt.tasks"
_registered: dict[str, str] = {}


@dataclass
class TaskSpec:
    """One episode of a task family."""

    task: str  # the family's name: "sandwich", "grocery", "sort", ...
    order: tuple[str, ...]  # recipe bottom-to-top, packing order, or the family's objects
    owners: dict[str, str]  # object -> robot that handles it (empty where none does alone)
    positions: dict[str, tuple[float, float]]  # object -> table xy
    seed: int = 0
    recipe: str | None = None  # the family's variant: sandwich recipe, sorting layout rule
    changed: int = 0
    yaw: dict[str, float] = field(default_factory=dict)

    @property
    def family(self) -> "TaskFamily":
        return family(self.task)

    @property
    def items(self) -> int:
        return len(self.order)

    @property
    def domain(self) -> str:
        return self.family.domain

    @property
    def robots(self) -> tuple[str, ...]:
        return self.family.robots

    @property
    def objects(self) -> tuple[str, ...]:
        return self.family.objects(self)

    @property
    def unseen(self) -> tuple[str, ...]:
        """The objects of this episode that no training episode contains."""
        return self.family.unseen(self)

    @property
    def optimal_length(self) -> int:
        return self.family.optimal_length(self)

    @property
    def name(self) -> str:
        return self.family.problem_name(self)

    @property
    def key(self) -> tuple:
        """Everything that makes the episode what it is, hashable: equal keys, equal scenes."""
        return (self.task, self.order, tuple(sorted(self.owners.items())),
                tuple(sorted(self.positions.items())), self.seed, self.recipe, self.changed,
                tuple(sorted(self.yaw.items())))

    def to_pddl(self) -> str:
        return self.family.to_pddl(self)


def layout_lines(spec: TaskSpec) -> list[str]:
    """The ``; sgdt-spec`` and ``; sgdt-layout`` comment lines a generated problem carries, so
    that a problem file alone rebuilds its scene (:func:`sgdt.symbolic.problem.spec_of`)."""
    head = (f"; sgdt-spec task={spec.task} seed={spec.seed} recipe={spec.recipe} "
            f"changed={spec.changed} order={','.join(spec.order)}")
    lines = [head]
    for obj in spec.objects:
        x, y = spec.positions[obj]
        lines.append(f"; sgdt-layout {obj} {x} {y} {spec.yaw.get(obj, 0.0)}")
    return lines


def seeded(seed: int) -> "np.random.Generator":
    """A generator's random stream for ``seed``; InputError for a seed that is not one."""
    import numpy as np

    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InputError(f"the seed must be a non-negative integer, not {seed!r}")
    return np.random.default_rng(seed)


def from_fields(task: str, fields: dict[str, str], owners: dict[str, str],
                positions: dict[str, tuple[float, float]], yaw: dict[str, float]) -> TaskSpec:
    """A spec from a ``; sgdt-spec`` line's fields and the layout lines' positions and yaws."""
    order = tuple(fields.get("order", "").split(","))
    return TaskSpec(task, order, owners, positions, int(fields.get("seed", 0)),
                    None if fields.get("recipe") == "None" else fields.get("recipe"),
                    int(fields.get("changed", 0)), yaw)


def follow_chain(successor: dict[str, str], start: str, limit: int) -> list[str]:
    """Follow ``successor`` from ``start`` (at most ``limit`` steps): a recipe's or a
    packing's order from its chain facts."""
    order, current = [], start
    while current in successor and len(order) < limit:
        current = successor[current]
        order.append(current)
    return order


class TaskFamily:
    """What a task family is, symbolically. A family overrides what it has; the defaults suit a
    family whose items each go to one place in one order (``spec.order``), each handled by one
    robot (``spec.owners``)."""

    name: str = ""
    """The family's name: the CLI's TASK argument and ``TaskSpec.task``."""
    domain: str = ""
    """The name of its PDDL domain (``domains/<domain>.pddl``)."""
    robots: tuple[str, ...] = ()
    """Its robots, as the PDDL names them."""
    options: tuple[str, ...] = ()
    """The generator options it takes beyond the seed (``generate``'s keywords)."""
    gcdt_checkpoint: str = ""
    """The shipped GCDT its episodes run with by default (a folder of checkpoints/), and the
    script that trains it, ``"name:script"`` (empty: none is shipped; pass a checkpoint)."""
    scene: str = ""
    """Its simulator side, ``"module:Class"`` of a :class:`sgdt.sim.tasks.SceneTask` (by
    convention ``sgdt.tasks.<name>.sim``), imported when the simulator asks; empty: the family
    has no PyBullet scene."""
    perception: str = ""
    """Its perception for the closed loop, ``"module:Class"`` of a
    :class:`sgdt.monitor.tasks.Grounding` (by convention ``sgdt.tasks.<name>.monitor``);
    empty: the closed loop cannot read the family's scene (it runs open loop)."""
    planner_adapter: str = "planner-lora"
    """The shipped planner adapter (a folder of checkpoints/) the embedded model plans this
    family's problems with by default."""
    planner_decoding: str = "free"
    """How the planner decodes this family's problems by default: ``free``, ``grammar`` or
    ``state`` (:class:`sgdt.planner.loop.PlannerConfig`), a choice made on validation."""
    replan_adapter: str = "planner-lora-midtask"
    """The shipped adapter of the closed loop's replans from a perceived mid-task state."""
    evaluations: tuple[dict, ...] = ({},)
    """The generator options of every evaluation drawn from the family's test and validation
    seeds, whose problems' content no training set may have (:mod:`sgdt.symbolic.splits`)."""

    def take(self, **given: Any) -> dict[str, Any]:
        """Of ``given`` generator options, those this family takes (the others are options of
        other families, which a command that serves several passes alike)."""
        return {k: v for k, v in given.items() if k in self.options}

    def items_of(self, items: int) -> int:
        """How many items its episodes hold when ``items`` are asked for (a family without
        the option always has as many as its generator lays out)."""
        return items if "items" in self.options else len(self.generate(0).order)

    def generate(self, seed: int = 0, **options: Any) -> "TaskSpec":
        """One episode, drawn from ``seed``; an unknown or impossible option is an InputError."""
        raise NotImplementedError

    def objects(self, spec: "TaskSpec") -> tuple[str, ...]:
        """The movable objects of an episode, in the order the problem declares them."""
        return tuple(spec.positions)

    def unseen(self, spec: "TaskSpec") -> tuple[str, ...]:
        """The objects of an episode that no training episode contains."""
        return ()

    def problem_name(self, spec: "TaskSpec") -> str:
        return f"{self.name}-s{spec.seed}"

    def to_pddl(self, spec: "TaskSpec") -> str:
        """The PDDL problem, with the ``; sgdt-`` layout lines (:func:`layout_lines`)."""
        raise NotImplementedError

    def optimal_length(self, spec: "TaskSpec") -> int:
        """The length of an optimal plan (Fast Downward's optimum: a test checks it)."""
        return len(self.canonical_plan(spec))

    def canonical_plan(self, spec: "TaskSpec") -> "Plan":
        """The family's natural optimal plan: the planner's distillation target."""
        raise NotImplementedError

    def random_plan(self, spec: "TaskSpec", rng: "np.random.Generator") -> "Plan":
        """A random optimal plan (the demonstrations cover every plan a planner may write)."""
        return self.canonical_plan(spec)

    def plan_from(self, facts: dict[str, list[tuple[str, ...]]]) -> "Plan":
        """The canonical optimal plan from a mid-task state (predicate -> argument tuples)."""
        raise NotImplementedError

    def goal_variant(self, spec: "TaskSpec", rng: "np.random.Generator"
                     ) -> "tuple[str, Plan] | None":
        """(the episode's problem with another goal, an optimal plan of it), for a planner's
        training problems that teach it to read the goal; None: the family has no such
        variant (its goal follows from the episode)."""
        return None

    @property
    def offers_goal_variants(self) -> bool:
        """Whether the family overrides :meth:`goal_variant`."""
        return type(self).goal_variant is not TaskFamily.goal_variant

    def from_layout(self, fields: dict[str, str], positions: dict[str, tuple[float, float]],
                    yaw: dict[str, float], source: str) -> "TaskSpec":
        """The spec of a generated problem from its ``; sgdt-`` lines: the ``sgdt-spec`` line's
        fields and each object's layout."""
        raise NotImplementedError

    def from_facts(self, facts: dict[str, list[tuple[str, ...]]], source: str) -> "TaskSpec":
        """The spec of a hand-written problem, from its initial facts (a scene laid out by rule)."""
        raise InputError(f"a {self.name} problem without '; sgdt-spec' layout lines has no "
                         "known scene; generate it with 'sgdt problem'", source=source)

    def prompt_key(self, spec: "TaskSpec") -> tuple:
        """What the planner's prompt says about the episode (:mod:`sgdt.symbolic.splits`)."""
        return (spec.task, spec.order, tuple(sorted(spec.owners.items())))

    def layout_key(self, spec: "TaskSpec") -> tuple:
        """What an episode is beyond its prompt (the cell each object lies in)."""
        return (*self.prompt_key(spec), tuple(sorted(spec.positions.items())))


def register(name: str, target: str) -> None:
    """Register a family: ``target`` is ``"module:Class"``, imported when first asked for (a
    built-in family's name is refused)."""
    if ":" not in target:
        raise InputError(f"task family {name!r}: expected 'module:Class', not {target!r}")
    if name in BUILTIN:
        raise InputError(f"{name!r} is a built-in task family; register yours by another name")
    _registered[name] = target
    family.cache_clear()


def unregister(name: str) -> None:
    """Forget a family :func:`register` added (a no-op for any other name)."""
    _registered.pop(name, None)
    family.cache_clear()


@lru_cache(maxsize=1)
def _entry_points() -> tuple[tuple[str, str], ...]:
    """The ``sgdt.tasks`` entry points of the installed distributions (read once)."""
    try:
        from importlib.metadata import entry_points

        return tuple((e.name, e.value) for e in entry_points(group=ENTRY_POINTS))
    except Exception:  # a broken third-party distribution must not break the built-in tasks
        return ()


def _targets() -> dict[str, str]:
    found = dict(BUILTIN)
    found.update({k: v for k, v in _entry_points() if k not in BUILTIN})  # never a built-in's
    found.update(_registered)
    return found


def names() -> tuple[str, ...]:
    """Every registered family's name, built-in ones first."""
    return tuple(_targets())


def load_plugin(target: str, kind: type, name: str, what: str) -> Any:
    """A plug-in's ``"module:Class"``, imported and made: an instance of ``kind`` whose
    ``name`` is ``name``; InputError naming ``what`` (e.g. "task family 'sort'") otherwise.
    The registries of the families' sides (symbolic, sim, monitor) load through it."""
    module, _, attr = target.partition(":")
    try:
        made = getattr(importlib.import_module(module), attr)()
    except Exception as exc:  # whatever a third-party module raises: said, not a traceback
        raise InputError(f"{what} ({target}) cannot be loaded: "
                         f"{type(exc).__name__}: {exc}") from None
    if not isinstance(made, kind) or made.name != name:
        raise InputError(f"{what} ({target}) is not a {kind.__name__} named {name!r}")
    return made


@lru_cache(maxsize=None)
def family(name: str) -> TaskFamily:
    """The family registered as ``name``; InputError naming the known ones otherwise."""
    targets = _targets()
    if name not in targets:
        raise InputError(f"unknown task {name!r}; known: {', '.join(targets)}")
    return load_plugin(targets[name], TaskFamily, name, f"task family {name!r}")


def loaded() -> list[TaskFamily]:
    """Every registered family that loads, built-in ones first; one that cannot be loaded is
    passed over with a warning (a broken plug-in must not stop the others)."""
    import warnings

    out = []
    for name in names():
        try:
            out.append(family(name))
        except InputError as exc:
            warnings.warn(f"sgdt: {exc.message}; passed over", RuntimeWarning, stacklevel=2)
    return out


def family_of_domain(domain: str) -> TaskFamily:
    """The family whose PDDL domain is named ``domain`` (case as the problem spells it)."""
    families = loaded()
    for fam in families:
        if fam.domain == domain.lower():
            return fam
    known = ", ".join(f.domain for f in families)
    raise InputError(f"no task family plans in domain {domain!r}; known domains: {known}")
