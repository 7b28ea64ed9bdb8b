"""Fast Downward through `solve`: a problem solved once in a process is answered from memory
the next time (the same plan, without another run), and only the very same problem is."""

from __future__ import annotations

from sgdt.data import domain_path
from sgdt.symbolic import solve as solve_module
from sgdt.symbolic.pddl import load_task
from sgdt.symbolic.problems import generate
from sgdt.symbolic.solve import forget_solutions, solve


def _task(seed: int, **kw):
    spec = generate("sandwich", items=5, seed=seed, **kw)
    return load_task(domain_path(spec.domain), spec.to_pddl())


def test_a_problem_solved_before_is_answered_from_memory_and_only_that_problem(monkeypatch):
    forget_solutions()
    runs = []
    real = solve_module._solve
    monkeypatch.setattr(solve_module, "_solve",
                        lambda pddl, planner, timeout: runs.append(planner)
                        or real(pddl, planner, timeout))
    first = solve(_task(3))
    again = solve(_task(3))  # parsed anew: the same problem, another object
    assert runs == ["fast-downward-opt"]
    assert again.plan == first.plan and again.optimal and again.extra == {"kept": True}
    assert "kept" not in first.extra and again.seconds < first.seconds
    # another problem, another planner, or a changed goal: Fast Downward runs
    solve(_task(4))
    solve(_task(3), "fast-downward")
    changed = _task(3)
    changed.problem.clear_goals()
    assert len(solve(changed).plan) == 0
    assert runs == ["fast-downward-opt", "fast-downward-opt", "fast-downward", "fast-downward-opt"]
    forget_solutions()
    solve(_task(3))
    assert len(runs) == 5


def test_memory_is_bounded_and_forgets_the_least_recently_asked(monkeypatch):
    forget_solutions()
    monkeypatch.setattr(solve_module, "SOLVED_KEPT", 2)
    solve(_task(5))
    solve(_task(6))
    solve(_task(5))  # asked again: now the most recent
    solve(_task(7))
    assert len(solve_module._solved) == 2
    assert solve(_task(5)).extra == {"kept": True}
    assert "kept" not in solve(_task(6)).extra  # the least recently asked went
    # what a caller does to its solution does not reach the kept one
    mine = solve(_task(6))
    mine.extra["mine"] = 1
    assert solve(_task(6)).extra == {"kept": True}
