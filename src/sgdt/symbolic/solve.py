"""Classical planning with Fast Downward through unified-planning.

``fast-downward-opt`` (A* with an admissible heuristic) is the optimal yardstick and the
fallback of the LLM planner; the problem gets a plan-length metric so the engine can
report SOLVED_OPTIMALLY. ``fast-downward`` is the satisficing configuration.
"""

from __future__ import annotations

import os
import time
from collections import OrderedDict
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

from sgdt.errors import PlanningTimeout, UnsolvableError, UnsupportedError
from sgdt.symbolic.pddl import UP_LOCK, quiet_up
from sgdt.symbolic.plan import Plan, from_up_plan

if TYPE_CHECKING:
    from sgdt.symbolic.pddl import Task

PLANNERS = ("fast-downward", "fast-downward-opt")
SOLVED_KEPT = 256
"""Solutions a process keeps, by problem: the same problem asked again (the planner's
yardstick, a replan from a state seen before, an evaluation's second look) is answered
without another Fast Downward run."""
_solved: "OrderedDict[tuple[str, str], Solution]" = OrderedDict()


@dataclass
class Solution:
    """A classical planner's plan and how it was found."""

    plan: Plan
    planner: str
    optimal: bool
    status: str
    seconds: float
    extra: dict = field(default_factory=dict)

    @property
    def length(self) -> int:
        return len(self.plan)


def solve(pddl: "Task", planner: str = "fast-downward-opt", timeout: float | None = 60.0
          ) -> Solution:
    """Solve the parsed PDDL task ``pddl``; raise UnsolvableError, PlanningTimeout or
    UnsupportedError otherwise. A problem this process has solved before with ``planner`` is
    answered from memory (``extra["kept"]``; ``seconds`` is then the lookup's): Fast Downward
    is deterministic, so the plan is the one it would find again."""
    with UP_LOCK:
        start = time.perf_counter()
        key = (planner, str(pddl.problem))  # unified-planning's text of the whole problem
        kept = _solved.get(key)
        if kept is not None:
            _solved.move_to_end(key)
            return replace(kept, seconds=time.perf_counter() - start,
                           extra={**kept.extra, "kept": True})
        solution = _solve(pddl, planner, timeout)
        _solved[key] = replace(solution, extra=dict(solution.extra))  # the caller's is its own
        while len(_solved) > SOLVED_KEPT:
            _solved.popitem(last=False)
        return solution


def forget_solutions() -> None:
    """Empty the solutions kept by :func:`solve` (a benchmark that times cold plans)."""
    with UP_LOCK:
        _solved.clear()


def _solve(pddl: "Task", planner: str, timeout: float | None) -> Solution:
    from unified_planning.engines import PlanGenerationResultStatus as Status
    from unified_planning.model.metrics import MinimizeSequentialPlanLength
    from unified_planning.shortcuts import OneshotPlanner


    if planner not in PLANNERS:
        raise UnsupportedError(f"unknown planner {planner!r}; choose one of {', '.join(PLANNERS)}")
    quiet_up()
    problem = pddl.problem.clone()
    problem.clear_quality_metrics()
    problem.add_quality_metric(MinimizeSequentialPlanLength())
    start = time.perf_counter()
    try:
        with OneshotPlanner(name=planner) as engine:
            _private_sas_file(engine)
            if not engine.supports(problem.kind):
                raise UnsupportedError(f"{planner} does not support this problem's features: "
                                       f"{', '.join(sorted(problem.kind.features))}")
            result = engine.solve(problem, timeout=timeout)
    except UnsupportedError:
        raise
    except Exception as exc:
        raise UnsupportedError(f"{planner} failed: {exc}") from None
    seconds = time.perf_counter() - start
    status = result.status
    if status in (Status.SOLVED_OPTIMALLY, Status.SOLVED_SATISFICING) and result.plan is not None:
        return Solution(from_up_plan(result.plan), planner, status == Status.SOLVED_OPTIMALLY,
                        status.name, seconds)
    if status in (Status.UNSOLVABLE_PROVEN, Status.UNSOLVABLE_INCOMPLETELY):
        raise UnsolvableError(f"{pddl.name}: no plan exists ({planner}: {status.name}, "
                              f"{seconds:.2f} s)", source=pddl.problem_source)
    if status == Status.TIMEOUT:
        raise PlanningTimeout(f"{pddl.name}: {planner} found no plan within {timeout} s",
                              source=pddl.problem_source)
    if status == Status.UNSUPPORTED_PROBLEM:
        raise UnsupportedError(f"{pddl.name}: {planner} does not support this problem")
    logs = "; ".join(str(m.message)[-300:] for m in (result.log_messages or []))
    raise UnsupportedError(f"{pddl.name}: {planner} stopped with {status.name} {logs}")


def _private_sas_file(engine) -> None:
    """Make Fast Downward write its translator output beside the plan file, in the engine's
    private temporary folder. up-fast-downward passes no --sas-file, so FD writes
    ``output.sas`` into the current directory, and two planners running at once in one folder
    (threads, --workers, two commands) read each other's tasks: seen as a solvable problem
    reported UNSOLVABLE_PROVEN."""
    base = getattr(engine, "_base_cmd", None)
    if base is None:
        return

    def with_sas(plan_filename: str):
        sas = os.path.join(os.path.dirname(plan_filename), "output.sas")
        return base(plan_filename) + ["--sas-file", sas]

    engine._base_cmd = with_sas  # noqa: SLF001


def optimal_length(pddl: "Task", timeout: float | None = 60.0) -> int:
    """The length of an optimal plan (Fast Downward, A*)."""
    solution = solve(pddl, "fast-downward-opt", timeout)
    if not solution.optimal:
        raise UnsupportedError(f"{pddl.name}: fast-downward-opt did not prove optimality "
                               f"({solution.status})")
    return solution.length
