"""The shipped adapter and checkpoints give the same plans and episodes on fixed held-out seeds
as recorded in ``tests/data/fixed-seeds.json``: a refactoring that changes what the planner
writes or what the arms do fails here. The calls run from several threads of one process at
once, as a service wrapping the planner would make them, in the reverse order of the record,
which one process wrote call after call: every draft, plan and episode must still be the one
recorded (the shared model, its saved prefixes, Fast Downward, PyBullet and torch per call).

The record was written by the code before the plan and problem objects replaced plan strings
(``python tests/system/test_fixed_seeds.py --write`` rewrites it; do that only for a change
that is meant to change behaviour, and say so in the commit).
"""

from __future__ import annotations

import json
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

RECORD = Path(__file__).resolve().parents[1] / "data" / "fixed-seeds.json"
PLANNED = [("sandwich", 5, 10000), ("sandwich", 6, 10001), ("sandwich", 8, 10002),
           ("grocery", 6, 10003)]
EXECUTED = [("sandwich", 5, 10010), ("sandwich", 8, 10011), ("grocery", 6, 10012)]


def _spec(family: str, items: int, seed: int):
    from sgdt.symbolic.problems import generate

    return generate(family, seed=seed, **({"items": items} if family == "sandwich" else {}))


def _plan(problem) -> tuple[str, dict]:
    from sgdt.data import domain_path
    from sgdt.planner.loop import PlannerConfig, plan_with_llm
    from sgdt.symbolic.pddl import parse_task

    spec = _spec(*problem)
    task = parse_task(domain_path(spec.domain).read_text(), spec.to_pddl())
    d = plan_with_llm(task, PlannerConfig()).to_dict()
    return spec.name, {"plan": d["plan"], "source": d["source"], "replans": d["replans"],
                       "attempts": [(a["text"], a["prompt_tokens"], a["completion_tokens"])
                                    for a in d["attempts"]]}


def _execute(problem) -> tuple[str, dict]:
    from sgdt.pipeline import plan_and_execute

    spec = _spec(*problem)
    d = plan_and_execute(spec, planner="fast-downward-opt", seed=problem[2]).to_dict()
    out = {key: d[key] for key in ("plan", "success", "placement_success", "collisions",
                                   "steps", "subgoal_rate")}
    out["outcomes"] = [(o["subgoal"], o["completed"], o["step"], o["min_distance"])
                       for o in d["outcomes"]]
    return spec.name, out


def planned(threads: int = 1) -> dict:
    """The LLM planner's output (embedded model, shipped adapter, free decoding), from
    ``threads`` threads at once (the last problem first)."""
    return _calls(_plan, PLANNED, threads)


def executed(threads: int = 1) -> dict:
    """Fast Downward's plan executed by the shipped GCDT through plan_and_execute: every
    subgoal's completion step."""
    return _calls(_execute, EXECUTED, threads)


def _calls(call, problems, threads: int) -> dict:
    if threads == 1:
        return dict(map(call, problems))
    with ThreadPoolExecutor(threads) as pool:
        return dict(pool.map(call, problems[::-1]))


def _plain(value):
    return json.loads(json.dumps(value))


@pytest.mark.slow
@pytest.mark.llm
def test_the_shipped_adapter_writes_the_recorded_plans_from_four_threads_at_once():
    record = json.loads(RECORD.read_text())["planned"]
    assert all(r["source"] == "llm" and r["replans"] == 0 for r in record.values())
    assert _plain(planned(threads=len(PLANNED))) == record


@pytest.mark.slow
@pytest.mark.sim
def test_the_shipped_checkpoints_run_the_recorded_episodes_from_three_threads_at_once():
    record = json.loads(RECORD.read_text())["executed"]
    assert all(r["success"] for r in record.values())
    assert _plain(executed(threads=len(EXECUTED))) == record


if __name__ == "__main__":
    if sys.argv[1:] != ["--write"]:
        sys.exit("usage: python tests/system/test_fixed_seeds.py --write")
    RECORD.parent.mkdir(exist_ok=True)
    RECORD.write_text(json.dumps({"planned": _plain(planned()), "executed": _plain(executed())},
                                 indent=1) + "\n")
    print(f"wrote {RECORD}")
