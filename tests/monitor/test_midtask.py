"""Mid-task problems for the planner's distillation: perceived states after real disturbances
in the PyBullet scene, their natural plan (canonical_plan_from) valid and of Fast Downward's
optimal length, and the distillation's examples posed from them."""

from __future__ import annotations

import pytest

from sgdt.data import domain_path
from sgdt.monitor.midtask import perceived_problem
from sgdt.planner.distill.config import DistillConfig
from sgdt.planner.distill.data import MIDTASK_KINDS, build_examples, training_problems
from sgdt.symbolic.pddl import parse_task
from sgdt.symbolic.problems import canonical_plan, canonical_plan_from, generate
from sgdt.symbolic.solve import solve
from sgdt.symbolic.validate import validate_steps

pytestmark = pytest.mark.sim


@pytest.mark.parametrize("task,items", [("sandwich", 5), ("sandwich", 8), ("grocery", 6)])
def test_from_the_initial_state_it_is_the_canonical_plan(task, items):
    spec = generate(task, items=items, seed=4) if task == "sandwich" else generate(task, seed=4)
    pddl = parse_task(domain_path(spec.domain).read_text(), spec.to_pddl())
    assert canonical_plan_from(task, pddl.initial_facts()) == canonical_plan(spec)


@pytest.mark.parametrize("task,items,kind,seed", [
    ("sandwich", 6, "knock", 8), ("sandwich", 6, "drop", 5), ("sandwich", 8, "knock", 2),
    ("grocery", 6, "drop", 3)])
def test_from_a_perceived_disturbed_state_it_is_valid_and_optimal(task, items, kind, seed):
    spec = generate(task, items=items, seed=seed) if task == "sandwich" \
        else generate(task, seed=seed)
    text = perceived_problem(spec, kind, seed)
    assert text is not None and "sgdt-layout" not in text  # no generator comments
    pddl = parse_task(domain_path(spec.domain).read_text(), text)
    plan = canonical_plan_from(task, pddl.initial_facts())
    assert validate_steps(pddl, plan).valid
    assert len(plan) == solve(pddl).length


def test_a_held_food_whose_turn_is_not_next_is_put_down_first():
    # seed 7: the stack's top is knocked off while dave holds the next food, and the knocked
    # food lies on dave's side: dave must put its food down to pick the knocked one
    spec = generate("sandwich", items=5, seed=7)
    pddl = parse_task(domain_path(spec.domain).read_text(), perceived_problem(spec, "knock", 7))
    plan = canonical_plan_from("sandwich", pddl.initial_facts())
    assert plan[0].action == "put-down"
    robot, food = plan[0].args
    assert plan[1].action == "pick" and plan[1].args[0] == robot
    assert any(s.action == "pick" and s.args == (robot, food) for s in plan[2:])


def test_the_distillation_poses_a_share_of_problems_from_perceived_states():
    cfg = DistillConfig(tasks=("sandwich-5", "grocery"), problems=4, seed=0, midtask_share=1.0)
    problems, _ = training_problems(cfg)
    assert all(p.midtask for p in problems if not p.guided)
    examples = build_examples(cfg, midtask=perceived_problem)
    posed = [e for e in examples if e.midtask]
    assert posed, "no example from a perceived state"
    for e in posed:
        assert "-now)" in e.prompt  # the perceived state's problem, not the initial one
        assert e.target.endswith("\n") and e.plan_length == len(e.target.split("\n")) - 1


@pytest.mark.parametrize("task,items,kind,seed", [
    ("sandwich", 5, "knock", 7), ("sandwich", 6, "drop", 5), ("grocery", 6, "knock", 3)])
def test_a_held_state_is_one_in_which_an_arm_holds_an_item(task, items, kind, seed):
    spec = generate(task, items=items, seed=seed) if task == "sandwich" \
        else generate(task, seed=seed)
    first, held = perceived_problem(spec, kind, seed), perceived_problem(spec, kind, seed, True)
    assert first is not None
    if held is not None:
        assert "(holding " in held
    if "(holding " in first:
        assert held == first  # the first state the monitor replanned from already has one
    else:
        assert held != first


def test_a_share_of_mid_task_problems_asks_for_a_held_item():
    base = dict(tasks=("sandwich-5", "sandwich-6"), problems=6, seed=0, midtask_share=1.0)
    without, _ = training_problems(DistillConfig(**base))
    assert not any(p.held for p in without)
    every, _ = training_problems(DistillConfig(**base, midtask_held_share=1.0))
    assert all(p.held for p in every if p.midtask) and any(p.midtask for p in every)
    cfg = DistillConfig(**{**base, "problems": 2}, midtask_held_share=1.0)
    problems, _ = training_problems(cfg)
    examples = build_examples(cfg, midtask=perceived_problem)
    assert [(e.task, e.seed) for e in examples] == [(p.task, p.seed) for p in problems]
    for e, p in zip(examples, problems):  # from a held state wherever the episode has one
        if "(holding " not in e.prompt:
            assert all(perceived_problem(p.spec(), kind, p.seed, True) is None
                       for kind in MIDTASK_KINDS), (p, e.midtask)
    assert any("(holding " in e.prompt for e in examples)
