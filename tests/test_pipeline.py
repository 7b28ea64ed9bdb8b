"""problem → plan → subgoals → actions → report, with the shipped checkpoint and real parts."""

from __future__ import annotations

import json
import re

import pytest

from conftest import run_sgdt
from sgdt.data import domain_path
from sgdt.errors import InputError, ResourceError
from sgdt.symbolic.pddl import parse_task
from sgdt.symbolic.problem import spec_of, strip_layout
from sgdt.symbolic.problems import generate

pytestmark = [pytest.mark.slow, pytest.mark.sim]


def test_scene_from_facts_when_the_problem_has_no_layout():
    spec = generate("sandwich", items=6, seed=3)
    text = strip_layout(spec.to_pddl())
    task = parse_task(domain_path(spec.domain).read_text(), text)
    rebuilt = spec_of(task)
    assert rebuilt.order == spec.order and rebuilt.owners == spec.owners
    assert all((rebuilt.positions[f][0] < 0) == (spec.owners[f] == "dave") for f in spec.objects)
    g = generate("grocery", seed=4)
    task = parse_task(domain_path(g.domain).read_text(), strip_layout(g.to_pddl()))
    rebuilt = spec_of(task)
    from sgdt.symbolic.problems import closest_first

    assert rebuilt.order == g.order
    assert closest_first(rebuilt.positions) == (g.order, g.owners)  # the scene keeps the rule


def test_plan_and_execute_with_shipped_checkpoint():
    import sgdt

    spec = generate("sandwich", items=8, seed=10007)  # a held-out seed
    result = sgdt.plan_and_execute(spec, seed=0)
    assert result.plan and len(result.plan) == 16 and result.source in ("llm", "fallback")
    assert len(result.outcomes) == 16 and result.steps > 16
    assert 0 <= result.subgoal_rate <= 1
    assert result.timings["inference_ms_per_step"] > 0
    assert result.success and result.subgoal_rate == 1.0  # the shipped model does its job


@pytest.mark.parametrize("items,paper_steps", [(5, 54), (6, 66), (8, 89)])
def test_shipped_checkpoint_keeps_the_table2_goals_on_held_out_seeds(items, paper_steps):
    """A small-sample guard of the shipped model (benchmarks/results/gcdt has 100 episodes):
    five episodes, of which one may fail, and 96 % of their subgoals done."""
    from sgdt.pipeline import default_checkpoint
    from sgdt.eval.table2 import evaluate

    (col,) = evaluate([str(default_checkpoint())], "sandwich", items, 5, 10050)["columns"]
    assert col["success_rate"] >= 80 and col["subgoal_rate"] >= 96
    assert col["mean_steps"] <= paper_steps


def test_evaluate_in_worker_processes_matches_one_process():
    """Workers use one torch thread each; one process with one thread gives the same episodes."""
    import torch

    from sgdt.pipeline import default_checkpoint
    from sgdt.eval.table2 import evaluate

    ck = str(default_checkpoint())
    parallel = evaluate([ck], "sandwich", 5, 2, 10070, workers=2)["columns"][0]  # one each
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        serial = evaluate([ck], "sandwich", 5, 2, 10070)["columns"][0]
    finally:
        torch.set_num_threads(threads)
    for key in ("subgoal_rate", "success_rate", "mean_steps", "mean_steps_ci95"):
        assert parallel[key] == serial[key], key


def test_grocery_runs_on_the_shipped_grocery_checkpoint(tmp_path):
    """A grocery problem picks checkpoints/grocery; the sandwich model alone cannot pack."""
    from sgdt.pipeline import default_checkpoint
    from sgdt.eval.table2 import evaluate

    assert default_checkpoint("grocery").name == "grocery"
    assert default_checkpoint("sandwich").name == "default"
    problem = tmp_path / "g.pddl"
    run_sgdt("problem", "grocery", "--seed", "10021", "-o", str(problem))
    proc = run_sgdt("run", str(problem), "--planner", "fast-downward-opt", "--json")
    out = json.loads(proc.stdout)
    assert out["checkpoint"].endswith("grocery") and out["success"] and proc.returncode == 0
    (tuned,) = evaluate([str(default_checkpoint("grocery"))], "grocery", 6, 5, 10060)["columns"]
    # one episode of the sandwich model, open loop (the closed loop would replan each time
    # an item lands astray; the model's own skill is what is asked): a failure runs to h·L
    (zero_shot,) = evaluate([str(default_checkpoint("sandwich"))], "grocery", 6, 1,
                            10060, monitor=False)["columns"]
    assert tuned["success_rate"] >= 80 > zero_shot["success_rate"]


def test_unreachable_plan_is_refused_before_execution():
    import sgdt

    spec = generate("sandwich", items=5, seed=2)
    text = spec.to_pddl()
    first = spec.order[0]
    other = "chad" if spec.owners[first] == "dave" else "dave"
    text = text.replace(f"(belongs-to {first} {spec.owners[first]})",
                        f"(belongs-to {first} {other})")
    with pytest.raises(InputError, match="not reachable"):
        sgdt.plan_and_execute(text, planner="fast-downward-opt")


def test_llm_path_checks_reachability_and_refuses_when_even_the_fallback_fails(monkeypatch):
    """plan_and_execute hands the planner its reachability hook: an LLM plan that is valid but
    unreachable goes back as a replan reason, and when Fast Downward's plan is unreachable too
    the call fails before anything executes. A scripted LLM stands in for the model."""
    import sgdt
    import sgdt.planner.loop as loop
    from sgdt.symbolic.problems import canonical_plan

    spec = generate("sandwich", items=5, seed=2)
    first = spec.order[0]
    other = "chad" if spec.owners[first] == "dave" else "dave"
    text = spec.to_pddl().replace(f"(belongs-to {first} {spec.owners[first]})",
                                  f"(belongs-to {first} {other})")
    spec.owners[first] = other
    prompts = []

    class Scripted:
        name = "scripted"

        def render(self, system, turns, answer_prefix="PLAN:\n"):
            return system + "\n".join(turns) + answer_prefix

        def complete(self, prompt, **kwargs):
            from sgdt.planner.backend import Completion

            prompts.append(prompt)
            return Completion(canonical_plan(spec).text() + "\n", 10, 10, 0.01)

    real = loop.plan_with_llm
    monkeypatch.setattr(loop, "plan_with_llm",
                        lambda task, config, **kw: real(task, config, llm=Scripted(), **kw))
    with pytest.raises(InputError, match="no feasible plan"):
        sgdt.plan_and_execute(text, planner="llm", decoding="free", max_replans=1)
    assert len(prompts) == 2 and "not reachable" in prompts[1]


def test_cli_run_json_and_gif(tmp_path):
    problem = tmp_path / "g.pddl"
    run_sgdt("problem", "sandwich", "--items", "5", "--seed", "10011", "-o", str(problem))
    gif = tmp_path / "run.gif"
    proc = run_sgdt("run", str(problem), "--planner", "fast-downward-opt", "--json", "--gif",
                    str(gif))
    assert proc.returncode == 0, proc.stderr  # the shipped checkpoint stacks this one
    out = json.loads(proc.stdout)
    assert out["success"] is True and out["subgoal_rate"] == 1.0 and out["replans"] == 0
    assert out["placement_success"] is True
    assert out["collisions"] == {"arm-arm": 0, "arm-fixture": 0, "arm-item": 0}
    assert len(out["plan"]) == 10 and 10 < out["steps"] < 200
    plan = tmp_path / "g.plan"
    plan.write_text("\n".join(out["plan"]) + "\n")
    check = run_sgdt("validate", str(domain_path("sandwich-making")), str(problem), str(plan),
                     "--optimal")
    assert check.returncode == 0, check.stdout
    from PIL import Image

    with Image.open(gif) as im:
        assert im.format == "GIF" and im.n_frames > 10


def test_cli_evaluate_writes_table2(tmp_path):
    from sgdt.gcdt.rollout import run_gcdt
    from sgdt.gcdt.train import load_model
    from sgdt.pipeline import default_checkpoint
    from sgdt.sim.env import CollabEnv

    proc = run_sgdt("evaluate", "sandwich", "--checkpoint", str(default_checkpoint()), "--items",
                    "5", "--episodes", "2", "--seed", "10007", "--out", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    report = json.loads((tmp_path / "gcdt-sandwich-5.json").read_text())
    (col,) = report["columns"]
    # the same episodes run here, one by one, give the report's figures
    env, model = CollabEnv(task="sandwich", items=5), load_model(default_checkpoint())
    runs = [run_gcdt(env, model, seed=s) for s in (10007, 10008)]
    env.close()
    assert [(e["seed"], e["success"], e["steps"]) for e in col["episodes"]] == \
        [(s, r["success"], r["steps"]) for s, r in zip((10007, 10008), runs)]
    # collisions per episode by kind, and the placement alone beside physical success
    assert [(e["placement_success"], e["collisions"]) for e in col["episodes"]] == \
        [(r["placement_success"], r["collisions"]) for r in runs]
    assert col["placement_success_rate"] == 50.0 * sum(r["placement_success"] for r in runs)
    assert col["episodes_with_collisions"] == sum(any(r["collisions"].values()) for r in runs)
    assert set(col["collisions_per_episode"]) == {"arm-arm", "arm-fixture", "arm-item"}
    assert col["success_rate"] == 50.0 * sum(r["success"] for r in runs)
    assert col["mean_steps"] == pytest.approx(sum(r["steps"] for r in runs) / 2)
    assert col["subgoal_rate"] == pytest.approx(50.0 * sum(r["subgoal_rate"] for r in runs))
    lo, hi = col["success_ci95"]
    assert lo <= col["success_rate"] <= hi
    md = (tmp_path / "gcdt-sandwich-5.md").read_text()
    assert f"{col['success_rate']:.1f} %" in md and "95.33" in md


def test_rtg_modes_set_what_the_model_is_fed(tmp_path):
    """The return-to-go ablation: the token the model sees is α·L lowered by the rules (paper),
    α·L throughout (constant) or 0 throughout (zero); the CLI names the report by the mode."""
    from sgdt.gcdt.rollout import InferenceReward, run_gcdt
    from sgdt.gcdt.train import load_model
    from sgdt.pipeline import default_checkpoint
    from sgdt.sim.env import CollabEnv

    model = load_model(default_checkpoint())
    seen: list = []

    class Spy:
        cfg = model.cfg

        def __call__(self, R, *rest):
            seen.append(float(R[0, -1, 0]))
            return model(R, *rest)

    env = CollabEnv(task="sandwich", items=5)
    step, infos = env.step, []

    def spy_step(action):
        out = step(action)
        infos.append((out[4]["d"], out[4]["subgoal_index"]))
        return out

    env.step = spy_step
    env.reset(seed=10007)
    L = len(env.subgoals)
    for mode, value in (("constant", L), ("zero", 0.0)):
        seen.clear()
        report = run_gcdt(env, Spy(), seed=10007, rtg_mode=mode)
        assert seen == [value] * report["steps"], mode
    # paper: the rules, replayed on the distances the env reported, lower the token step by
    # step and start afresh at each new subgoal
    seen.clear()
    infos.clear()
    run_gcdt(env, Spy(), seed=10007, rtg_mode="paper")
    env.close()
    rule, rtg, k, expected = InferenceReward(), float(L), 0, []
    for d, index in infos:
        expected.append(rtg)
        rtg -= rule.step(d)
        if index != k:
            rule.new_subgoal()
            k = index
    assert seen == pytest.approx(expected, abs=1e-5) and len(set(seen)) > 10
    with pytest.raises(ValueError, match="rtg_mode"):
        run_gcdt(env, model, rtg_mode="half")
    proc = run_sgdt("evaluate", "sandwich", "--checkpoint", str(default_checkpoint()), "--items",
                    "5", "--episodes", "1", "--seed", "10007", "--rtg", "zero", "--out",
                    str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    report = json.loads((tmp_path / "gcdt-sandwich-5-rtg-zero.json").read_text())
    assert report["rtg"] == "zero"
    assert "return-to-go token is zeroed" in (tmp_path / "gcdt-sandwich-5-rtg-zero.md").read_text()


def test_cli_collect_and_bad_checkpoint(tmp_path, monkeypatch):
    proc = run_sgdt("collect", "grocery", "--episodes", "2", "--seed", "3", "--noise", "0.0",
                    "--out", str(tmp_path / "d"), "--workers", "1")
    assert proc.returncode == 0, proc.stderr
    meta = json.loads(proc.stdout)  # stdout is the record alone: progress goes to stderr
    assert meta["kept"] == 2 and meta["task"] == "grocery"
    # no terminal: a plain line per episode instead of a bar
    assert re.findall(r"^collecting: (\d)/2$", proc.stderr, re.M) == ["1", "2"]
    assert "━" not in proc.stderr  # nor the bar's last frame
    import minari

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "d"))
    assert minari.load_dataset("sgdt/grocery-6-v0").total_episodes == 2
    again = run_sgdt("collect", "grocery", "--episodes", "1", "--out", str(tmp_path / "d"))
    assert again.returncode == 6 and "already exists" in again.stderr
    bad = tmp_path / "ck"
    bad.mkdir()
    (bad / "config.json").write_text("{not json")
    proc = run_sgdt("evaluate", "grocery", "--checkpoint", str(bad), "--episodes", "1",
                    "--out", str(tmp_path))
    assert proc.returncode == 6 and f"{bad / 'config.json'}: bad checkpoint config" in proc.stderr
    with pytest.raises(ResourceError):
        from sgdt.gcdt.train import load_model

        load_model(tmp_path)
