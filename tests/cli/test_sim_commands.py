"""The simulator's commands as a user runs them: simulate (JSON and GIF), check-reach, and
collect's default observation."""

from __future__ import annotations

import json
import re

import pytest

from conftest import run_sgdt
from sgdt.sim.encoder import DEFAULT_OBS
from sgdt.symbolic.problems import generate

pytestmark = pytest.mark.sim


def test_cli_simulate_json_and_gif(tmp_path):
    gif = tmp_path / "ep.gif"
    proc = run_sgdt("simulate", "grocery", "--episodes", "2", "--seed", "7", "--json", "--gif",
                    str(gif))
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert set(out) >= {"episodes", "success_rate", "subgoal_rate", "mean_steps", "seconds",
                        "placement_success_rate", "collisions_per_episode",
                        "episodes_with_collisions"}
    assert out["episodes"] == 2 and out["success_rate"] == 1.0
    assert out["placement_success_rate"] == 1.0 and out["episodes_with_collisions"] == 0
    assert out["collisions_per_episode"] == {"arm-arm": 0, "arm-fixture": 0, "arm-item": 0}
    from PIL import Image

    with Image.open(gif) as im:
        assert im.n_frames > 20 and im.size == (640, 480)


def test_cli_simulate_departs_from_the_ideal_robot_as_told_and_refuses_a_bad_level():
    proc = run_sgdt("simulate", "grocery", "--seed", "7", "--pose-noise", "0.005",
                    "--latency", "1")
    assert proc.returncode == 0, proc.stderr
    assert "departing from the ideal robot: pose noise 5 mm, latency 1 step" in proc.stdout
    bad = run_sgdt("simulate", "grocery", "--tracking-noise", "-0.002")
    assert bad.returncode == 2 and "tracking_noise (--tracking-noise) must be a number of 0 " \
        "or more" in bad.stderr and "Traceback" not in bad.stderr
    roco = run_sgdt("simulate", "sort", "--sim", "rocobench", "--pose-noise", "0.005")
    assert roco.returncode != 0 and "not available on --sim rocobench" in roco.stderr
    wrong = run_sgdt("simulate", "sort", "--waypoints")
    assert wrong.returncode != 0 and "--waypoints is for --sim rocobench" in wrong.stderr


def test_cli_check_reach(tmp_path):
    problem = tmp_path / "p.pddl"
    run_sgdt("problem", "sandwich", "--items", "5", "--seed", "4", "-o", str(problem))
    from sgdt.data import domain_path

    plan = run_sgdt("plan", str(domain_path("sandwich-making")), str(problem)).stdout
    ok = run_sgdt("check-reach", str(problem), "-", stdin=plan)
    assert ok.returncode == 0 and "all 10 subgoals reachable" in ok.stdout
    spec = generate("sandwich", items=5, seed=4)
    first = spec.order[0]
    other = "chad" if spec.owners[first] == "dave" else "dave"
    text = problem.read_text().replace(f"(belongs-to {first} {spec.owners[first]})",
                                       f"(belongs-to {first} {other})")
    problem.write_text(text)
    bad_plan = plan.replace(f"PICK {spec.owners[first]} {first}", f"PICK {other} {first}", 1)
    bad_plan = bad_plan.replace(f"PUT {spec.owners[first]} {first}", f"PUT {other} {first}", 1)
    proc = run_sgdt("check-reach", str(problem), "-", "--json", stdin=bad_plan)
    assert proc.returncode == 1, proc.stderr
    out = json.loads(proc.stdout)
    assert not out["reachable"] and out["unreachable"][0]["robot"] == other
    assert "outside its workspace" in out["unreachable"][0]["reason"]


def test_collect_records_the_default_observation_on_the_command_line_too():
    from sgdt.cli.sim import Obs

    assert Obs.paper.value == DEFAULT_OBS  # the CLI's default does not import the encoder
    result = run_sgdt("collect", "--help")
    assert "[default: paper]" in re.sub(r"\s+", " ", re.sub(r"[│╭╮╰╯─]", " ", result.stdout))


def test_collect_keep_failed_keeps_what_the_default_drops(tmp_path):
    """Under 15 cm of waypoint noise the expert finishes 1 of the 10 subgoals of seed 2 in its
    200 steps: by default the episode is dropped and, with none left, collect exits 6 (saying
    how to keep it); with --keep-failed it is kept and counted."""
    args = ["collect", "sandwich", "--items", "5", "--episodes", "1", "--seed", "2", "--noise",
            "0.15", "--detour", "1", "--hesitate", "0.9", "--miss", "1", "--workers", "1"]
    proc = run_sgdt(*args, "--out", str(tmp_path / "dropped"))
    assert proc.returncode == 6 and "--keep-failed" in proc.stderr
    proc = run_sgdt(*args, "--keep-failed", "--out", str(tmp_path / "kept"))
    assert proc.returncode == 0, proc.stderr
    meta = json.loads(proc.stdout)
    assert meta["kept"] == meta["kept_failed"] == 1 and meta["episode_finished"] == [False]
    assert meta["episode_returns"][0] < 10 - 0.5 and meta["success_rate"] == 0
