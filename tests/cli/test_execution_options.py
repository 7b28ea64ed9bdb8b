"""The disturbance and return-to-go options of ``sgdt evaluate`` and ``sgdt run``: each reaches
the env or the rollout, the reports record them, and bad values exit 2 with a message before
anything runs. The rollout itself is a stand-in here (what each setting does to an episode is
tested in tests/sim/test_noise.py and tests/gcdt/test_rollout.py)."""

from __future__ import annotations

import json

import pytest

from conftest import ROOT
from sgdt.cli import main

CHECKPOINT = str(ROOT / "checkpoints" / "default")
PROBLEM = str(ROOT / "examples" / "sandwich-6.pddl")
FLAGS = ["--pose-noise", "0.005", "--tracking-noise", "0.002", "--latency", "2",
         "--randomize-physics", "0.3", "--rtg-alpha", "2", "--rtg-beta", "0.1", "--rtg-n", "3"]
ROBUSTNESS = {"pose_noise": 0.005, "tracking_noise": 0.002, "latency": 2,
              "randomize_physics": 0.3}
RULES = {"alpha": 2.0, "beta": 0.1, "n": 3}
DEFAULTS = ({"pose_noise": 0.0, "tracking_noise": 0.0, "latency": 0, "randomize_physics": 0.0},
            {"alpha": 1.0, "beta": 0.05, "n": 4})


def stand_in(seen: list):
    """A run_gcdt that records the env's disturbances and the rules' constants it was given,
    and reports a finished episode without running one."""

    def run_gcdt(env, model, seed=None, reward=None, record=False, rtg_mode="rules",
                 watch=None, observer=None):
        seen.append((env.robustness.to_dict(), reward.constants(), rtg_mode))
        return {"success": True, "placement_success": True, "contact_success": True,
                "subgoal_rate": 1.0, "steps": 40,
                "collisions": {"arm-arm": 0, "arm-fixture": 0, "arm-item": 0},
                "inference_ms_per_step": 1.0, "outcomes": [], "seconds": 0.0,
                "disturbances": [], "stopped": None, "plan_steps": [],
                **({"monitor": {"looks": 0, "look_ms": 0.0, "execution_replans": 0,
                                "regroundings": 0, "events": []}} if watch else {})}

    return run_gcdt


@pytest.mark.parametrize("flags", [FLAGS, []])
def test_evaluate_passes_the_settings_to_every_episode_and_records_them(flags, tmp_path,
                                                                        monkeypatch, capsys):
    seen: list = []
    monkeypatch.setattr("sgdt.gcdt.rollout.run_gcdt", stand_in(seen))
    code = main(["evaluate", "sandwich", "--checkpoint", CHECKPOINT, "--episodes", "2",
                 "--seed", "20000", "--out", str(tmp_path), *flags])
    assert code == 0, capsys.readouterr().err
    want = (ROBUSTNESS, RULES) if flags else DEFAULTS
    assert seen == [(*want, "rules")] * 2
    name = "gcdt-sandwich-5" + ("-pose-0.005-track-0.002-latency-2-physics-0.3-alpha-2-beta-"
                                "0.1-n-3" if flags else "")
    report = json.loads((tmp_path / f"{name}.json").read_text())
    assert (report["robustness"], report["rtg_rules"]) == want
    text = (tmp_path / f"{name}.md").read_text()
    assert ("Measured under pose noise 5 mm, tracking error 2 mm, latency 2 steps, friction and "
            "mass ±30 %. Return-to-go rules with α = 2, β = 0.1, n = 3." in text) == bool(flags)


@pytest.mark.parametrize("flags", [FLAGS, []])
def test_run_passes_the_settings_through_plan_and_execute(flags, monkeypatch, capsys):
    seen: list = []
    monkeypatch.setattr("sgdt.pipeline.run_gcdt", stand_in(seen))
    code = main(["run", PROBLEM, "--planner", "fast-downward-opt", "--json", *flags])
    out = json.loads(capsys.readouterr().out)
    assert code == 0
    want = (ROBUSTNESS, RULES) if flags else DEFAULTS
    assert seen == [(*want, "rules")]
    assert (out["robustness"], out["rtg_rules"]) == want


@pytest.mark.parametrize("flag, value, message", [
    ("--pose-noise", "-0.001", "pose_noise (--pose-noise) must be a number of 0 or more"),
    ("--tracking-noise", "-1", "tracking_noise (--tracking-noise) must be a number of 0 or more"),
    ("--latency", "-1", "latency (--latency) is a whole number of steps, 0 or more"),
    ("--latency", "1.5", "'1.5' is not a valid integer"),
    ("--randomize-physics", "1", "randomize_physics (--randomize-physics) is a fraction in "
                                 "[0, 1)"),
    ("--rtg-alpha", "0", "alpha (--rtg-alpha) must be a number above 0"),
    ("--rtg-beta", "-0.5", "beta (--rtg-beta) must be a number of 0 or more"),
    ("--rtg-n", "0", "n (--rtg-n) is a whole number of steps, 1 or more"),
])
@pytest.mark.parametrize("command", ["evaluate", "run"])
def test_bad_values_exit_2_with_a_message_before_anything_runs(command, flag, value, message,
                                                               tmp_path, monkeypatch, capsys):
    def refuse(*args, **kwargs):
        raise AssertionError("ran despite a bad option")

    monkeypatch.setattr("sgdt.pipeline.plan_and_execute", refuse)
    monkeypatch.setattr("sgdt.eval.table2.evaluate", refuse)
    head = (["evaluate", "sandwich", "--checkpoint", CHECKPOINT, "--out", str(tmp_path)]
            if command == "evaluate" else ["run", PROBLEM, "--planner", "fast-downward-opt"])
    assert main([*head, flag, value]) == 2
    assert message in capsys.readouterr().err
