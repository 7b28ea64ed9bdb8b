"""What a plan says the state is after each of its steps: the validator's unified-planning
sequential simulator, stepped along the plan, each state read as facts.

The facts are tuples of names, as :class:`sgdt.monitor.state.State` holds them, so what a step
should leave and what perception finds compare as sets.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

from sgdt.errors import InputError
from sgdt.monitor.state import Fact
from sgdt.symbolic.pddl import UP_LOCK
from sgdt.symbolic.plan import Step, to_up_plan
from sgdt.symbolic.validate import Checker, to_pddl

if TYPE_CHECKING:
    from sgdt.symbolic.pddl import Task


def expected_states(pddl: Task, steps: Sequence[Step]) -> list[frozenset[Fact]]:
    """The true facts of the initial state and after each step (``len(steps) + 1`` sets);
    an InputError at the first step whose preconditions do not hold."""
    with UP_LOCK:
        checker = Checker(pddl)
        grounded = list(pddl.problem.initial_values)  # every grounding of every fluent

        def facts(state) -> frozenset[Fact]:
            return frozenset((f.fluent().name, *(str(a) for a in f.args)) for f in grounded
                             if state.get_value(f).bool_constant_value())

        state = checker.sim.get_initial_state()
        out = [facts(state)]
        for index, (step, ai) in enumerate(zip(steps, to_up_plan(list(steps), pddl).actions),
                                           1):
            false = checker.false_preconditions(state, ai)
            if false:
                raise InputError(f"step {index} ({step.verb()}) is not applicable: "
                                 + ", ".join(f"{to_pddl(c)} is false" for c in false))
            state = checker.sim.apply(state, ai)
            out.append(facts(state))
        return out
