"""Plans with parallel steps: unified-planning's deordering of a sequential plan, and rounds."""

from __future__ import annotations

from sgdt.symbolic.problem import Problem
from sgdt.symbolic.problems import canonical_plan, generate
from sgdt.symbolic.schedule import schedule
from sgdt.symbolic.solve import solve
from sgdt.symbolic.tasks import TaskSpec
from sgdt.tasks.sort.symbolic import CUBES, PANEL_XY, all_layouts, fastest_plan


def test_steps_of_different_arms_on_different_panels_share_a_round():
    problem = Problem(generate("sort", seed=10003, layout="roco"))
    plan = canonical_plan(problem.spec)
    sched = schedule(plan, problem.pddl)
    assert sched.makespan < len(plan)
    for r in sched.rounds:
        robots = [s.args[0] for s in r]
        panels = [s.args[2] for s in r]
        assert len(set(robots)) == len(robots) and len(set(panels)) == len(panels)
    # every step starts after the steps it waits for, and those share its arm or its panel
    for k, (step, waits) in enumerate(zip(plan, sched.waits_for)):
        for j in waits:
            assert j < k and sched.start[j] < sched.start[k]
            other = plan[j]
            assert other.args[0] == step.args[0] or other.args[2] == step.args[2] \
                or other.args[1] == step.args[1]
    assert sched.to_dict()["makespan"] == sched.makespan
    assert sum(len(r) for r in sched.rounds) == len(plan)


def test_a_sandwich_stacks_in_order_but_the_other_arm_picks_meanwhile():
    problem = Problem(generate("sandwich", items=5, seed=1))
    plan = canonical_plan(problem.spec)
    sched = schedule(plan, problem.pddl)
    puts = [sched.start[k] for k, s in enumerate(plan) if s.action == "put"]
    assert puts == sorted(puts) and len(set(puts)) == len(puts)  # the stack is one chain
    assert sched.makespan < len(plan)


def test_the_sorting_target_overlaps_at_least_as_much_as_fast_downwards_plan():
    """The family's canonical plan is the shortest plan of least makespan: never more rounds
    than Fast Downward's optimal plan for the same layout, and as many steps."""
    gains = []
    for start in all_layouts("roco")[::3]:
        problem = Problem(TaskSpec("sort", CUBES, {}, {c: PANEL_XY[p] for c, p in start.items()},
                                   30000, "roco"))
        ours = schedule(fastest_plan(tuple(start[c] for c in CUBES)), problem.pddl)
        fd = solve(problem.pddl, "fast-downward-opt", 60.0)
        theirs = schedule(fd.plan, problem.pddl)
        assert len(ours.plan) == fd.length and ours.makespan <= theirs.makespan
        gains.append(ours.makespan / len(ours.plan))
    assert min(gains) < 0.8


def test_on_roco_s_layouts_the_rounds_are_a_quarter_fewer_than_the_steps():
    """Issue 32's parallel goal, on the plans themselves: over all 18 RoCo layouts the
    canonical plans' makespan is at least 25 % below their length on average."""
    ratios = []
    for start in all_layouts("roco"):
        problem = Problem(TaskSpec("sort", CUBES, {}, {c: PANEL_XY[p] for c, p in start.items()},
                                   30000, "roco"))
        sched = schedule(canonical_plan(problem.spec), problem.pddl)
        ratios.append(sched.makespan / len(sched.plan))
    assert sum(ratios) / len(ratios) <= 0.75, ratios
