"""The problem object: one episode's :class:`~sgdt.symbolic.problems.TaskSpec` (the scene's
objects, where they lie, who handles what, in what order) and its parsed PDDL task, together.

A :class:`Problem` is made once, at the edge (from a generated spec, or from a PDDL file or
text), and then flows through the planner, the validator, the reachability check and the env
as it is: nothing inside sgdt renders a spec to PDDL and reads it back. :func:`spec_of` is the
one reader from PDDL to a spec, used at that edge.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING, Optional, Union

from sgdt.data import domain_path
from sgdt.errors import InputError
from sgdt.symbolic.pddl import TextOrPath, load_task, parse_task, problem_domain_name, read_text
from sgdt.symbolic.problems import (FOODS, GROCERIES, LEFT_PANELS, RIGHT_PANELS, UNSEEN_FOODS,
                                    TaskSpec, closest_first)

if TYPE_CHECKING:
    from sgdt.symbolic.pddl import Task


@dataclass(frozen=True, eq=False)
class Problem:
    """A spec and its PDDL task; ``pddl`` is parsed on first use (the shipped domain of the
    spec's task family unless ``domain`` is given) and kept. A problem changed by guidance
    (:func:`sgdt.symbolic.guidance.apply`) carries its fact edits."""

    spec: TaskSpec
    domain: Optional[TextOrPath] = None
    _parsed: Optional["Task"] = None
    edits: tuple = ()
    """Operator guidance's fact edits (:mod:`sgdt.symbolic.guidance`), in the PDDL beside the
    spec's own facts; the order, owner and recipe edits are in the spec already."""

    @classmethod
    def of(cls, problem: Union["Problem", TaskSpec, TextOrPath],
           domain: Optional[TextOrPath] = None) -> "Problem":
        """A Problem from a Problem (as is), a TaskSpec, or a PDDL path or text."""
        if isinstance(problem, Problem):
            return problem
        if isinstance(problem, TaskSpec):
            return cls(problem, domain)
        return cls.load(problem, domain)

    @classmethod
    def load(cls, problem: TextOrPath, domain: Optional[TextOrPath] = None) -> "Problem":
        """Read a PDDL problem (path, ``-`` or text) and its domain (default: the shipped one
        its ``(:domain ...)`` names), and the spec of its scene (:func:`spec_of`)."""

        pddl = load_task(domain, problem)
        return cls(spec_of(pddl), domain, pddl)

    @cached_property
    def pddl(self) -> "Task":
        """The parsed PDDL task (unified-planning's problem and the texts it came from)."""
        if self._parsed is not None:
            return self._parsed

        domain_text, domain_src = read_text(self.domain or domain_path(self.spec.domain),
                                            "domain")
        text = self.spec.to_pddl()
        for edit in self.edits:  # (guidance's Edit objects; that module imports this one)
            text = edit.constrain(text)
        return parse_task(domain_text, text, domain_src, f"<{self.spec.name}>")

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def family(self) -> str:
        """The task family: ``sandwich`` or ``grocery``."""
        return self.spec.task


_SPEC = re.compile(r"^;\s*sgdt-spec\s+(.*)$", re.MULTILINE)
_LAYOUT = re.compile(r"^;\s*sgdt-layout\s+(\S+)\s+(\S+)\s+(\S+)(?:\s+(\S+))?\s*$", re.MULTILINE)


def has_layout(text: str) -> bool:
    """Whether a problem text carries the ``; sgdt-spec`` line of a generated problem."""
    return bool(_SPEC.search(text))


def spec_of(pddl: "Task") -> TaskSpec:
    """The TaskSpec of a parsed problem: from its ``sgdt-`` layout comments when it has them
    (a generated problem: the exact scene), else built from its facts (recipe chain or packing
    order, and ownership), with each item laid on its owner's side in order."""
    if has_layout(pddl.problem_text):
        return spec_from_layout(pddl.problem_text, pddl.problem_source)
    return _spec_from_facts(pddl)


def spec_from_layout(text: str, source: str = "<problem>") -> TaskSpec:
    """The TaskSpec of a generated problem text, from its ``sgdt-`` comments alone."""
    head = _SPEC.search(text)
    if not head:
        raise InputError("the problem carries no '; sgdt-spec' layout line, so its scene is "
                         "unknown; generate it with 'sgdt problem'", source=source)
    fields = dict(kv.split("=", 1) for kv in head.group(1).split())
    positions, yaw = {}, {}
    for name, x, y, w in _LAYOUT.findall(text):
        positions[name] = (float(x), float(y))
        yaw[name] = float(w or 0.0)
    family = fields.get("task")
    order = tuple(fields.get("order", "").split(","))
    if family == "sandwich":
        owners = {f: ("dave" if positions[f][0] < 0 else "chad") for f in positions}
    elif family == "grocery":
        _, owners = closest_first(positions)
    else:
        raise InputError(f"unknown task {family!r} in sgdt-spec", source=source)
    return TaskSpec(family, order, owners, positions, int(fields.get("seed", 0)),
                    None if fields.get("recipe") == "None" else fields.get("recipe"),
                    int(fields.get("changed", 0)), yaw)


def _chain(successor: dict[str, str], start: str, limit: int) -> list[str]:
    """Follow ``successor`` from ``start``: the recipe's or the packing's order."""
    order, current = [], start
    while current in successor and len(order) < limit:
        current = successor[current]
        order.append(current)
    return order


def _spec_from_facts(pddl: "Task") -> TaskSpec:
    facts = pddl.initial_facts()
    owners = {obj: robot for obj, robot in facts.get("belongs-to", [])}
    name = problem_domain_name(pddl.problem_text) or ""
    if name == "sandwich-making":
        after = {f: s for f, s in facts.get("next-item", [])}  # each item's one predecessor
        order = _chain({s: f for f, s in after.items()}, "cutting_board", len(FOODS))
        sides = {"dave": list(LEFT_PANELS), "chad": list(RIGHT_PANELS)}
        positions = {}
        # the foods the problem declares an owner for (all of them, in generated problems)
        foods = [f for f in (*FOODS, *UNSEEN_FOODS) if f in owners] or list(FOODS)
        for food in foods:
            robot = owners.get(food, "chad")
            if not sides[robot]:
                raise InputError(f"too many foods on {robot}'s side of the table",
                                 source=pddl.problem_source)
            positions[food] = sides[robot].pop(0)
        return TaskSpec("sandwich", tuple(order), {f: owners.get(f, "chad") for f in foods},
                        positions, 0, None, 0, {f: 0.0 for f in foods})
    if name == "grocery-packing":
        after = {i: p for i, p in facts.get("after", [])}  # each item's one predecessor
        order = _chain({p: i for i, p in after.items()}, "bin", len(GROCERIES))
        xs = {"alice": [-0.25, -0.05, -0.5, -0.75], "bob": [-0.25, -0.05, -0.5, -0.75]}
        rows = {"alice": 0.4, "bob": 0.6}
        positions = {}
        for item in order + [g for g in GROCERIES if g not in order]:
            robot = owners.get(item, "alice")
            positions[item] = (xs[robot].pop(0), rows[robot])
        return TaskSpec("grocery", tuple(order), {g: owners.get(g, "alice") for g in GROCERIES},
                        positions, 0, None, 0, {g: 0.0 for g in GROCERIES})
    raise InputError(f"no scene is known for domain {name!r}; sgdt simulates sandwich-making "
                     "and grocery-packing", source=pddl.problem_source)


def strip_layout(problem_text: str) -> str:
    """The problem without its ``sgdt-`` layout comments (what a hand-written problem looks
    like; the LLM prompt leaves them out too: they only cost tokens)."""
    return "\n".join(line for line in problem_text.splitlines()
                     if not re.match(r"^\s*;\s*sgdt-", line))
