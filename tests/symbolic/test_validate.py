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


def _sandwich(items=5, seed=3):
    spec = generate("sandwich", items=items, seed=seed)
    return spec, parse_task(domain_path(spec.domain).read_text(), spec.to_pddl())


def test_verdict_wording_for_each_outcome():
    from sgdt.symbolic.problems import canonical_plan

    spec, task = _sandwich()
    good = canonical_plan(spec).verbs()
    verdict = validate(task, "\n".join(good))
    assert verdict.valid and verdict.failed_step is None and verdict.unsatisfied == []
    assert verdict.reason == "all 10 step(s) apply and every goal holds"
    assert verdict.plan_length == 10 and verdict.failed_action is None
    # the second step put before its pick: which step, which action, how many false
    bad = validate(task, "\n".join([good[1], good[0]]))
    assert (bad.valid, bad.failed_step, bad.failed_action) == (False, 1, good[1])
    assert bad.reason == (f"step 1 ({good[1]}) is not applicable: "
                          f"{len(bad.unsatisfied)} precondition(s) false")
    robot, food = good[0].split()[1:]
    assert f"(holding {robot} {food}) is false" in bad.unsatisfied
    # a later step fails: the earlier ones were applied
    later = validate(task, "\n".join(good[:2] + [good[1]]))
    assert later.failed_step == 3 and later.plan_length == 3
    assert later.reason.startswith(f"step 3 ({good[1]}) is not applicable: ")
    short = validate(task, "\n".join(good[:2]))
    assert short.reason == "every step applies, but 4 goal(s) are unmet at the end"
    assert short.unsatisfied[0].startswith("goal (on ") and short.unsatisfied[0].endswith(
        " is not reached")
    assert len(short.unsatisfied) == 4 and short.failed_step is None


def test_a_negative_condition_is_explained_as_what_holds():
    from sgdt.symbolic.validate import _plain

    spec, task = _sandwich()
    em = task.problem.environment.expression_manager
    top = task.problem.fluent("top")
    board = task.problem.object("cutting_board")
    assert _plain(em.Not(top(board))) == "(not (top cutting_board)) is false: " \
                                         "(top cutting_board) holds"
    assert _plain(top(board)) == "(top cutting_board) is false"


def test_expressions_are_written_back_as_pddl():
    from unified_planning.shortcuts import BoolType, Fluent, Object, UserType, Variable

    from sgdt.symbolic.validate import to_pddl

    _, task = _sandwich()
    em = task.problem.environment.expression_manager
    thing = UserType("thing")
    a, b = Object("a", thing), Object("b", thing)
    near = Fluent("near", BoolType(), x=thing, y=thing)
    lit = Fluent("lit", BoolType())
    v = Variable("v", thing)
    assert to_pddl(em.FluentExp(near, [a, b])) == "(near a b)"
    assert to_pddl(em.FluentExp(lit)) == "(lit)"
    assert to_pddl(em.ObjectExp(a)) == "a"
    assert to_pddl(em.VariableExp(v)) == "?v"
    assert to_pddl(em.Not(em.FluentExp(lit))) == "(not (lit))"
    assert to_pddl(em.And(em.FluentExp(lit), em.FluentExp(near, [b, a]))) == \
        "(and (lit) (near b a))"
    assert to_pddl(em.Or(em.FluentExp(lit), em.Not(em.FluentExp(lit)))) == \
        "(or (lit) (not (lit)))"
    assert to_pddl(em.Exists(em.FluentExp(near, [em.VariableExp(v), a]), v)) == \
        "(exists (?v - thing) (near ?v a))"
    assert to_pddl(em.Forall(em.FluentExp(near, [a, em.VariableExp(v)]), v)) == \
        "(forall (?v - thing) (near a ?v))"
    assert to_pddl(em.Equals(em.ObjectExp(a), em.ObjectExp(b))) == "(= a b)"
    assert to_pddl(em.TRUE()) == "true"
    # the domain's own preconditions, as domains/sandwich-making.pddl writes them
    assert [to_pddl(p) for p in task.problem.action("put").preconditions] == [
        "(and (holding ?r ?f) (next-item ?f ?s) (top ?s) (not (on ?f ?s)))"]


def test_verdict_explains_itself_and_serialises():
    from sgdt.symbolic.validate import Verdict

    v = Verdict(False, 3, 2, "step 2 (PUT x) is not applicable: 1 precondition(s) false",
                ["(top y) is false"], "PUT x")
    assert v.explain() == ("INVALID: step 2 (PUT x) is not applicable: 1 precondition(s) "
                           "false\n  - (top y) is false")
    assert v.to_dict() == {"valid": False, "plan_length": 3, "failed_step": 2,
                           "reason": v.reason, "unsatisfied": ["(top y) is false"],
                           "failed_action": "PUT x", "optimal_length": None, "optimal": None}
    ok = Verdict(True, 12, None, "all 12 step(s) apply", optimal_length=10, optimal=False)
    assert ok.explain() == ("VALID: all 12 step(s) apply\n"
                            "plan length 12, optimal length 10: not optimal")
    best = Verdict(True, 10, None, "fine", optimal_length=10, optimal=True)
    assert best.explain().endswith("plan length 10, optimal length 10: optimal")


def test_a_problem_the_simulator_cannot_run_is_unsupported():
    from unified_planning.shortcuts import DurativeAction, Problem

    from sgdt.errors import UnsupportedError
    from sgdt.symbolic.pddl import Task
    from sgdt.symbolic.validate import simulator

    problem = Problem("timed")
    problem.add_action(DurativeAction("wait"))
    task = Task(problem, "", "", domain_source="d.pddl")
    with pytest.raises(UnsupportedError, match="sgdt validates sequential \\(classical\\) plans; "
                                               "this problem needs ") as err:
        simulator(task)
    assert "continuous time" in str(err.value) and err.value.source == "d.pddl"
