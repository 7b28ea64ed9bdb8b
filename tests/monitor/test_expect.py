"""What a plan says each step leaves: the validator's simulator, read as facts."""

from __future__ import annotations

import pytest

from sgdt.errors import InputError
from sgdt.monitor.expect import expected_states
from sgdt.monitor.state import State
from sgdt.symbolic.plan import Plan
from sgdt.symbolic.problem import Problem
from sgdt.symbolic.problems import canonical_plan, generate, pick, put

SPEC = generate("sandwich", recipe="bacon", items=5, seed=1)  # b1, bacon, cheese, tomato, b2


@pytest.fixture(scope="module")
def pddl():
    return Problem.of(SPEC).pddl


def test_the_first_state_is_the_problems_init_and_each_step_adds_one(pddl):
    plan = canonical_plan(SPEC)
    states = expected_states(pddl, plan)
    assert len(states) == len(plan) + 1
    assert states[0] == {(p, *a) for p, args in pddl.initial_facts().items() for a in args}
    picked = states[0] - {("on-table", "bread_slice1"), ("gripper-free", "dave")} \
        | {("holding", "dave", "bread_slice1")}
    assert plan[0].verb() == "PICK dave bread_slice1" and states[1] == picked
    put_down = picked - {("holding", "dave", "bread_slice1"), ("top", "cutting_board")} \
        | {("on", "bread_slice1", "cutting_board"), ("top", "bread_slice1"),
           ("gripper-free", "dave")}
    assert states[2] == put_down
    goal = {("on", f, s) for f, s in zip(SPEC.order, ("cutting_board", *SPEC.order))}
    assert goal <= states[-1]


def test_a_step_that_does_not_apply_is_refused_by_name(pddl):
    plan = Plan([pick("dave", "bread_slice1"), put("dave", "bread_slice1", "bacon")])
    with pytest.raises(InputError, match=r"step 2 \(PUT dave bread_slice1 bacon\).*"
                                         r"\(next-item bread_slice1 bacon\) is false"):
        expected_states(pddl, plan)


def test_a_state_of_the_expected_facts_writes_the_same_init(pddl):
    facts = expected_states(pddl, [])[0]
    state = State("sandwich", facts)
    assert state.dynamic == {f for f in facts if f[0] != "next-item"}
    lines = state.init_lines()
    assert lines[:2] == ["(gripper-free chad)", "(gripper-free dave)"]
    assert lines[-1].startswith("(next-item ")


def test_keep_going_puts_the_subgoal_under_way_first_where_the_plan_allows(pddl):
    """A replan whose plan has the step under way later: that step is moved first when the
    reordered plan applies and ends in the same state; otherwise the plan is kept as it is."""
    from sgdt.monitor.watch import keep_going

    plan = list(canonical_plan(SPEC))
    owner = {s.args[1]: s.args[0] for s in plan if s.action == "pick"}
    second = pick(owner["bacon"], "bacon")  # may be picked before the slice is put
    assert plan.index(second) == 2
    moved, states = keep_going(pddl, plan, second)
    assert moved[0] == second and sorted(map(str, moved)) == sorted(map(str, plan))
    assert states == expected_states(pddl, moved)  # the states of the plan handed back
    assert states[-1] == expected_states(pddl, plan)[-1]
    # a put cannot come before its item is picked: kept as planned
    late = plan[3]
    assert late.action == "put" and keep_going(pddl, plan, late)[0] == plan
    assert keep_going(pddl, plan, None) == (plan, expected_states(pddl, plan))
    assert keep_going(pddl, plan, plan[0])[0] == plan
    # a plan the reachability check refuses in that order is kept too
    assert keep_going(pddl, plan, second, lambda p: "no") == (plan, expected_states(pddl, plan))
