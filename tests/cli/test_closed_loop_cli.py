"""The closed loop from the command line, as a user runs it (the real CLI, PyBullet, Fast
Downward and the shipped GCDT): ``sgdt run --disturb knock`` picks the knocked item up again
after an execution replan and lists it; ``--open-loop`` does not; ``sgdt simulate`` and
``sgdt evaluate`` report a goal made unreachable; bad values exit 2 with a message."""

from __future__ import annotations

import json

import pytest

from conftest import ROOT, run_sgdt

pytestmark = pytest.mark.sim

PROBLEM = str(ROOT / "examples" / "sandwich-6.pddl")


def test_run_replans_after_a_knock_and_says_so(tmp_path):
    gif = tmp_path / "knock.gif"
    proc = run_sgdt("run", PROBLEM, "--planner", "fast-downward-opt", "--disturb", "knock",
                    "--gif", str(gif))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    out = proc.stdout
    assert "disturbed knock cheese" in out
    assert "replan at step" in out and "+on-table cheese" in out
    assert "monitor   1 execution replan(s)" in out
    assert gif.stat().st_size > 0
    data = json.loads(run_sgdt("run", PROBLEM, "--planner", "fast-downward-opt", "--disturb",
                               "knock", "--json").stdout)
    assert data["success"] and data["execution_replans"] == 1
    assert data["executed_plan"][:len(data["plan"])] != data["plan"]  # the rest replaced
    assert data["monitor"]["events"][0]["source"] == "fast-downward-opt"


def test_open_loop_keeps_the_old_behaviour_and_fails_the_knock():
    proc = run_sgdt("run", PROBLEM, "--planner", "fast-downward-opt", "--disturb", "knock",
                    "--open-loop", "--json")
    data = json.loads(proc.stdout)
    assert proc.returncode == 1 and not data["success"]
    assert data["execution_replans"] == 0 and data["monitor"] == {}


def test_simulate_and_evaluate_report_an_unreachable_goal(tmp_path):
    proc = run_sgdt("simulate", "grocery", "--seed", "20003", "--disturb", "block", "--json")
    summary = json.loads(proc.stdout)
    assert list(summary["stopped"]) == ["20003"]
    assert "cannot be reached" in summary["stopped"]["20003"]
    proc = run_sgdt("evaluate", "sandwich", "--checkpoint", str(ROOT / "checkpoints/default"),
                    "--episodes", "1", "--seed", "20002", "--disturb", "remove", "--out",
                    str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    report = json.loads((tmp_path / "gcdt-sandwich-5-disturb-remove.json").read_text())
    row = report["columns"][0]["episodes"][0]
    assert "no longer in the scene" in row["stopped"]
    assert report["columns"][0]["stopped"] == 1


@pytest.mark.parametrize("args,message", [
    (["--disturb", "shake"], "unknown disturbance 'shake'"),
    (["--disturb", "block"], "grocery disturbance"),
    (["--look-every", "0"], "look_every"),
])
def test_bad_closed_loop_options_exit_2_with_a_message(args, message):
    proc = run_sgdt("run", PROBLEM, "--planner", "fast-downward-opt", *args)
    assert proc.returncode == 2 and message in proc.stderr
