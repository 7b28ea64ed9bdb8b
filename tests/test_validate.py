"""The validator against PDDL semantics on domains sgdt did not write, and on its own."""

from __future__ import annotations

import random

import pytest

from conftest import IPC_OPTIMAL, ipc_instances
from reference_strips import judge
from sgdt.data import domain_path
from sgdt.symbolic.pddl import load_task, parse_task
from sgdt.symbolic.plan import Step, parse_plan
from sgdt.symbolic.problems import generate
from sgdt.symbolic.solve import solve
from sgdt.symbolic.validate import validate, validate_steps


def mutations(plan: list[Step], rng: random.Random, count: int) -> list[list[Step]]:
    out = []
    for _ in range(count):
        p = list(plan)
        kind = rng.choice(["drop", "swap", "dup", "truncate"])
        if kind == "drop" and p:
            del p[rng.randrange(len(p))]
        elif kind == "swap" and len(p) > 1:
            i, j = rng.sample(range(len(p)), 2)
            p[i], p[j] = p[j], p[i]
        elif kind == "dup" and p:
            i = rng.randrange(len(p))
            p.insert(i, p[i])
        elif p:
            p = p[: rng.randrange(len(p))]
        out.append(p)
    return out


def check_against_reference(task, steps):
    verdict = validate_steps(task, steps)
    plan = [(s.action.lower(), [a.lower() for a in s.args]) for s in steps]
    valid, failed = judge(task.domain_text, task.problem_text, plan)
    assert verdict.valid == valid, (steps, verdict)
    assert verdict.failed_step == failed, (steps, verdict)
    if not verdict.valid:
        assert verdict.unsatisfied, verdict
    return verdict


@pytest.mark.parametrize("domain,instance", ipc_instances())
def test_ipc_plans_judged_as_pddl_semantics_say(ipc_paths, domain, instance):
    task = load_task(*ipc_paths(domain, instance))
    solution = solve(task)
    assert solution.optimal and solution.length == IPC_OPTIMAL[domain][instance - 1]
    verdict = check_against_reference(task, solution.plan)
    assert verdict.valid and verdict.failed_step is None
    rng = random.Random(f"{domain}{instance}")
    invalid = 0
    for mutated in mutations(solution.plan, rng, 25):
        invalid += not check_against_reference(task, mutated).valid
    assert invalid > 0  # the mutations really exercise failing plans


@pytest.mark.parametrize("task_name,kwargs", [
    ("sandwich", dict(items=5, seed=11)), ("sandwich", dict(items=8, seed=12)),
    ("sandwich", dict(items=6, change=2, seed=13)), ("grocery", dict(seed=14)),
])
def test_own_domains_against_reference(task_name, kwargs):
    spec = generate(task_name, **kwargs)
    task = parse_task(domain_path(spec.domain).read_text(), spec.to_pddl())
    plan = solve(task).plan
    assert check_against_reference(task, plan).valid
    for mutated in mutations(plan, random.Random(0), 30):
        check_against_reference(task, mutated)


def test_failed_step_names_false_preconditions_in_plain_words():
    spec = generate("sandwich", items=5, seed=3)
    task = parse_task(domain_path(spec.domain).read_text(), spec.to_pddl())
    first = spec.order[0]
    wrong = "chad" if spec.owners[first] == "dave" else "dave"
    verdict = validate(task, f"PICK {wrong} {first}\n")
    assert not verdict.valid and verdict.failed_step == 1
    assert verdict.unsatisfied == [f"(belongs-to {first} {wrong}) is false"]
    assert "step 1" in verdict.reason


def test_negative_precondition_reported(ipc_paths):
    # satellite's turn_to needs (not (= ?d_new ?d_prev)): turning to where it points fails
    task = load_task(*ipc_paths("satellite", 1))
    text = task.problem_text
    import re

    sat, direction = re.search(r"\(pointing (\S+) (\S+)\)", text).groups()
    verdict = validate(task, f"(turn_to {sat} {direction} {direction})")
    assert verdict.failed_step == 1
    assert any(u.startswith("(not (=") for u in verdict.unsatisfied), verdict.unsatisfied


def test_unmet_goals_listed_one_by_one():
    spec = generate("grocery", seed=2)
    task = parse_task(domain_path(spec.domain).read_text(), spec.to_pddl())
    verdict = validate(task, "")
    assert not verdict.valid and verdict.failed_step is None and verdict.plan_length == 0
    assert len(verdict.unsatisfied) == 6
    assert all(u.startswith("goal (packed ") for u in verdict.unsatisfied)


def test_plan_formats_and_comments_are_equivalent():
    spec = generate("sandwich", items=6, seed=4)
    task = parse_task(domain_path(spec.domain).read_text(), spec.to_pddl())
    plan = solve(task).plan
    ipc = "; a comment\n\n" + "\n".join(s.pddl() for s in plan) + "\n; cost = 12 (unit cost)\n"
    verbs = "\n".join(s.verb().lower() if i % 2 else s.verb() for i, s in enumerate(plan))
    assert [(s.action, s.args) for s in parse_plan(ipc, task)] == \
           [(s.action, s.args) for s in parse_plan(verbs, task)] == \
           [(s.action, s.args) for s in plan]
    assert validate(task, ipc).valid and validate(task, verbs).valid
