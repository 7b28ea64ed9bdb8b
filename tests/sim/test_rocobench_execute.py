"""The RoCoBench expert's scheduler (Expert._execute) with stand-in motions: no MuJoCo. Each
motion lasts a fixed number of control steps; the scheduler must start a move once the moves
it waits for are done and its arm is free, keep an arm's moves in order, and move every arm
that has a move under way in the same control steps."""

from __future__ import annotations

import pytest

from sgdt.errors import InputError
from sgdt.sim.rocobench_expert import Expert


class _Stand(Expert):
    """An expert whose physics is a clock: each control step records which arms moved."""

    def __init__(self):  # no scene
        self.ticks: list[tuple[str, ...]] = []
        self.log: list[tuple[str, int, int]] = []  # (started|done, move, tick)

    def _tick(self, robots):
        self.ticks.append(tuple(sorted(robots)))


def _moves(expert, spec):
    """(robot, a maker of a motion of n control steps) for each (robot, n) of ``spec``."""
    def motion(k, n):
        for _ in range(n):
            yield

    return [(robot, lambda k=k, n=n: motion(k, n)) for k, (robot, n) in enumerate(spec)]


def _run(spec, waits):
    e = _Stand()
    e._execute(_moves(e, spec), waits,
               lambda k: e.log.append(("started", k, len(e.ticks))),
               lambda k: e.log.append(("done", k, len(e.ticks))))
    return e


def test_one_after_another_when_each_waits_for_the_one_before():
    e = _run([("a", 2), ("b", 3), ("a", 1)], [(), (0,), (1,)])
    assert e.ticks == [("a",), ("a",), ("b",), ("b",), ("b",), ("a",)]
    # a move starts in the tick after the one before it ends: no idle step between
    assert [x for x in e.log if x[0] == "started"] == [("started", 0, 0), ("started", 1, 2),
                                                       ("started", 2, 5)]


def test_independent_moves_of_two_arms_run_together_and_an_arm_keeps_its_order():
    # move 2 (a) waits for nothing, but a's move 0 comes first; move 3 (b) waits for 2
    e = _run([("a", 3), ("b", 2), ("a", 1), ("b", 1)], [(), (), (), (2,)])
    assert e.ticks[:2] == [("a", "b"), ("a", "b")] and e.ticks[2] == ("a",)
    assert e.ticks[3] == ("a",) and e.ticks[4] == ("b",) and len(e.ticks) == 5
    done = {k: t for kind, k, t in e.log if kind == "done"}
    started = {k: t for kind, k, t in e.log if kind == "started"}
    assert started[2] >= done[0] and started[3] >= done[2]
    # a's second move waits for nothing, its first for b's: the second still comes after it
    e = _run([("b", 2), ("a", 1), ("a", 1)], [(), (0,), ()])
    assert e.ticks == [("b",), ("b",), ("a",), ("a",)]


def test_a_move_without_a_step_ends_at_once_and_a_cycle_is_refused():
    e = _run([("a", 0), ("b", 1)], [(), (0,)])
    assert e.ticks == [("b",)] and ("done", 0, 0) in e.log
    with pytest.raises(InputError, match="cycle"):
        _run([("a", 1), ("b", 1)], [(1,), (0,)])
