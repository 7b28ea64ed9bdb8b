"""One plan object and one problem object from the planner to the env: no plan is read back
from text inside sgdt, no spec is rendered to PDDL and read back, and a plan is encoded once."""

from __future__ import annotations

import pytest

import sgdt.sim.encoder as encoder
import sgdt.symbolic.plan as plan_module
import sgdt.symbolic.problem as problem_module
from sgdt.errors import InputError
from sgdt.symbolic.plan import Plan, Step, parse_plan
from sgdt.symbolic.problem import Problem, spec_of
from sgdt.symbolic.problems import canonical_plan, generate

SPEC = generate("sandwich", items=5, seed=3)


@pytest.fixture(autouse=True)
def fresh_encodings():
    """Each test counts its own encodings: none kept from an earlier test in this worker."""
    encoder._ENCODED.clear()
    yield


def test_a_plan_is_an_immutable_sequence_of_steps():
    plan = canonical_plan(SPEC)
    assert isinstance(plan, Plan) and all(isinstance(s, Step) for s in plan)
    assert isinstance(plan[2:], Plan) and isinstance(plan[:1] + plan[1:], Plan)
    assert plan[:1] + plan[1:] == plan and hash(plan[:1] + plan[1:]) == hash(plan)
    with pytest.raises(TypeError, match="parse_plan"):
        Plan(["PICK dave ham"])
    with pytest.raises(TypeError):
        plan[0] = plan[1]  # noqa: the point is that it fails
    assert Step("pick", ["dave", "ham"]).args == ("dave", "ham")  # hashable whatever was given


def test_text_is_only_an_edge_format_and_reads_back_to_the_same_plan():
    problem = Problem(SPEC)
    plan = canonical_plan(SPEC)
    for style in ("verbs", "pddl"):
        again = parse_plan(plan.text(style), problem.pddl)
        assert again == plan and [s.line for s in again] == list(range(1, len(plan) + 1))
    assert plan.verbs()[0].split()[0] == "PICK"


def test_a_problem_from_a_spec_parses_its_pddl_once_and_only_when_asked():
    problem = Problem.of(SPEC)
    assert Problem.of(problem) is problem and problem.spec is SPEC
    assert "pddl" not in vars(problem)  # nothing parsed yet
    task = problem.pddl
    assert problem.pddl is task and task.name == SPEC.name
    assert problem.family == "sandwich" and problem.name == SPEC.name


def test_a_problem_file_gives_back_its_spec(tmp_path):
    path = tmp_path / "p.pddl"
    path.write_text(SPEC.to_pddl())
    loaded = Problem.load(path)
    assert loaded.spec == SPEC and spec_of(loaded.pddl) == SPEC
    with pytest.raises(InputError, match="not found"):
        Problem.load(tmp_path / "missing.pddl")


def _forbid(monkeypatch, module, name):
    """Make ``module.name`` fail when called, there and in every sgdt module that imported it."""
    import sys

    def refuse(*args, **kwargs):
        raise AssertionError(f"{name} was called inside the pipeline")

    original = getattr(module, name)
    for loaded in list(sys.modules.values()):
        if getattr(loaded, "__name__", "").startswith("sgdt.") and \
                getattr(loaded, name, None) is original:
            monkeypatch.setattr(loaded, name, refuse)


@pytest.mark.sim
def test_the_env_takes_the_plan_as_it_is_and_the_reach_check_shares_its_encoding(monkeypatch):
    from sgdt.sim.env import CollabEnv
    from sgdt.sim.reach import check_reach

    spec = generate("sandwich", items=5, seed=11)
    plan = canonical_plan(spec)
    calls = []
    real = encoder._encode
    monkeypatch.setattr(encoder, "_encode",
                        lambda s, p, *rest: calls.append(p) or real(s, p, *rest))
    for name in ("parse_plan", "split_line"):
        _forbid(monkeypatch, plan_module, name)
    _forbid(monkeypatch, problem_module, "spec_of")
    assert check_reach(spec, plan) == []
    env = CollabEnv(task="sandwich", problem=Problem(spec), plan=plan)  # check_plan on
    env.reset(seed=0)
    assert env.plan is plan and len(env.subgoals) == len(plan)
    assert calls == [plan]  # one encoding for the reachability check and the env
    with pytest.raises(ValueError):
        env.subgoals[0].g[0] = 1.0  # shared, so read-only
    env.close()


@pytest.mark.sim
def test_the_env_refuses_a_plan_that_does_not_fit_and_reads_step_texts_at_its_edge():
    from sgdt.sim.env import CollabEnv

    spec = generate("grocery", seed=5)
    plan = canonical_plan(spec)
    env = CollabEnv(task="grocery", problem=spec, plan=plan.verbs())
    env.reset(seed=0)
    assert env.plan == plan
    env.close()
    with pytest.raises(InputError, match="does not fit"):
        CollabEnv(task="grocery", problem=spec, plan=plan[2:]).reset()
    with pytest.raises(InputError, match="unknown object"):
        CollabEnv(task="grocery", problem=spec, plan=["PICK alice pickle"])


@pytest.mark.slow
@pytest.mark.sim
def test_plan_and_execute_passes_no_plan_through_text(monkeypatch):
    from sgdt.pipeline import plan_and_execute

    calls = []
    real = encoder._encode
    monkeypatch.setattr(encoder, "_encode",
                        lambda s, p, *rest: calls.append(p) or real(s, p, *rest))
    for name in ("parse_plan", "split_line", "format_plan"):
        _forbid(monkeypatch, plan_module, name)
    _forbid(monkeypatch, problem_module, "spec_of")
    spec = generate("sandwich", items=5, seed=12)
    result = plan_and_execute(spec, planner="fast-downward-opt")
    assert isinstance(result.plan, Plan) and len(result.plan) == 10
    assert calls == [result.plan]
    assert result.to_dict()["plan"] == result.plan.verbs()
