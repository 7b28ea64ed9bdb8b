"""Plans with parallel steps: which steps of a sequential plan may run at the same time.

The sequential plan stays the validated object. unified-planning deorders it into a
partial-order plan: two steps stay ordered when one of them writes a grounded fluent the other
reads or writes (the same arm's gripper, a panel's ``clear``, a cube's ``on``), so any
linearisation of the partial order reaches the same state. The schedule starts each step in
the first round after every step it follows: steps of different arms that touch nothing in
common run together, and the makespan (rounds) stands beside the plan's length.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from sgdt.symbolic.pddl import UP_LOCK
from sgdt.symbolic.plan import Plan, Step, to_up_plan

if TYPE_CHECKING:
    from sgdt.symbolic.pddl import Task


@dataclass(frozen=True)
class Schedule:
    """A plan's steps in rounds: each round's steps may run at once."""

    plan: Plan
    waits_for: tuple[tuple[int, ...], ...]
    """For each step (by index in the plan), the earlier steps it must follow directly."""
    start: tuple[int, ...]
    """For each step, the round it starts in (0-based)."""

    @property
    def makespan(self) -> int:
        """Rounds from the first step to the last (the plan's length when nothing overlaps)."""
        return max(self.start, default=-1) + 1

    @property
    def rounds(self) -> tuple[tuple[Step, ...], ...]:
        """The steps of each round, in plan order."""
        out: list[list[Step]] = [[] for _ in range(self.makespan)]
        for step, r in zip(self.plan, self.start):
            out[r].append(step)
        return tuple(tuple(r) for r in out)

    def to_dict(self) -> dict:
        return {"length": len(self.plan), "makespan": self.makespan,
                "rounds": [[s.verb() for s in r] for r in self.rounds]}


def schedule(plan: Plan, pddl: "Task") -> Schedule:
    """The rounds in which ``plan``'s steps can run (see the module's docstring); the plan is
    grounded as the validator grounds it (InputError for an unknown action or object)."""
    from unified_planning.plans import PlanKind

    steps = list(plan)
    with UP_LOCK:
        sequential = to_up_plan(steps, pddl)
        partial = sequential.convert_to(PlanKind.PARTIAL_ORDER_PLAN, pddl.problem)
        index = {id(ai): k for k, ai in enumerate(sequential.actions)}
        before: list[list[int]] = [[] for _ in steps]
        for ai, successors in partial.get_adjacency_list.items():
            for nxt in successors:
                before[index[id(nxt)]].append(index[id(ai)])
    start: list[int] = []
    for k in range(len(steps)):  # the deordering keeps the plan's order: earlier steps first
        start.append(1 + max((start[j] for j in before[k]), default=-1))
    return Schedule(Plan(steps), tuple(tuple(sorted(b)) for b in before), tuple(start))
