"""A perceived state: the true facts of a task's domain, what perception could not place, and
the PDDL problem that starts from it.

A fact is a tuple of lower-case names, ``("on", "cheese", "bread_slice1")``, as
unified-planning spells them (:mod:`sgdt.monitor.expect` reads a plan's predicted states in
the same form, so the two compare as sets). :meth:`State.to_problem` writes the spec's own
problem (same objects, same goal) with the facts as its ``:init``, so a planner can go on from
where the scene is.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, field

from sgdt.monitor.tasks import grounding
from sgdt.symbolic.problem import strip_layout
from sgdt.symbolic.problems import TaskSpec

Fact = tuple[str, ...]

_INIT = re.compile(r"^  \(:init\n.*?^  \)\n(?=  \(:goal)", re.MULTILINE | re.DOTALL)
_NAME = re.compile(r"^\(define \(problem (\S+)\)", re.MULTILINE)


@dataclass(frozen=True)
class State:
    """The facts that hold in the scene now, and what perception found out of place.

    ``missing``: items of the spec that are no longer in the scene (removed, or fallen off the
    table): no fact names them, so a goal that needs one is unreachable. ``unreachable``: items
    lying loose where neither arm reaches: they have no ``belongs-to``, so no arm may pick
    them. ``blocked``: places (bin slots) that something other than a task item occupies (no
    ``slot-free``). ``positions``: each present item's perceived centre, world xyz.
    """

    task: str
    facts: frozenset[Fact]
    missing: tuple[str, ...] = ()
    unreachable: tuple[str, ...] = ()
    blocked: tuple[str, ...] = ()
    positions: Mapping[str, tuple[float, float, float]] = field(default_factory=dict,
                                                                 compare=False)

    def holds(self, *fact: str) -> bool:
        """Whether ``fact`` (``"on", "cheese", "bread_slice1"``) is true."""
        return tuple(fact) in self.facts

    def of(self, predicate: str) -> list[tuple[str, ...]]:
        """The argument tuples of ``predicate``'s true facts, sorted."""
        return sorted(f[1:] for f in self.facts if f[0] == predicate)

    @property
    def dynamic(self) -> frozenset[Fact]:
        """The facts of the predicates the perception reads from the scene: every one but
        the family's static ones (the recipe's ``next-item``, the packing order's ``after``),
        which come from the spec."""
        static = grounding(self.task).static
        return frozenset(f for f in self.facts if f[0] not in static)

    def init_lines(self) -> list[str]:
        """The facts as PDDL, one a line, in the domain's order of predicates."""
        rank = {p: k for k, p in enumerate(grounding(self.task).predicates)}
        ordered = sorted(self.facts, key=lambda f: (rank.get(f[0], len(rank)), f[1:]))
        return [f"({' '.join(f)})" for f in ordered]

    def to_problem(self, spec: TaskSpec) -> str:
        """The spec's PDDL problem (its objects and goal) with this state as ``:init``.

        The ``sgdt-`` layout comments are left out (they pin down the episode's first scene,
        not this one); what perception found out of place is said in comments instead."""
        if spec.task != self.task:
            raise ValueError(f"a {self.task} state cannot start a {spec.task} problem")
        text = strip_layout(spec.to_pddl())
        init = "".join(f"    {line}\n" for line in self.init_lines())
        text, n = _INIT.subn(lambda _: f"  (:init\n{init}  )\n", text, count=1)
        text, m = _NAME.subn(lambda match: f"(define (problem {match.group(1)}-now)", text,
                             count=1)
        if n != 1 or m != 1:  # the generator's layout is this module's to follow
            raise RuntimeError("the spec's problem text has no (:init ...) block to replace")
        notes = [f"; perceived: {what}: {', '.join(names)}" for what, names in (
            ("not in the scene", self.missing), ("no arm reaches", self.unreachable),
            ("a foreign object occupies", self.blocked)) if names]
        return "\n".join(notes + [text]) if notes else text
