"""The shipped adapter and checkpoints give the same plans and episodes on fixed held-out seeds
as recorded in ``tests/data/fixed-seeds.json``: a refactoring that changes what the planner
writes or what the arms do fails here.

The record was written by the code before the plan and problem objects replaced plan strings
(``python tests/system/test_fixed_seeds.py --write`` rewrites it; do that only for a change
that is meant to change behaviour, and say so in the commit).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

RECORD = Path(__file__).resolve().parents[1] / "data" / "fixed-seeds.json"
PLANNED = [("sandwich", 5, 10000), ("sandwich", 6, 10001), ("sandwich", 8, 10002),
           ("grocery", 6, 10003)]
EXECUTED = [("sandwich", 5, 10010), ("sandwich", 8, 10011), ("grocery", 6, 10012)]


def _spec(family: str, items: int, seed: int):
    from sgdt.symbolic.problems import generate

    return generate(family, seed=seed, **({"items": items} if family == "sandwich" else {}))


def planned() -> dict:
    """The LLM planner's output (embedded model, shipped adapter, free decoding)."""
    from sgdt.data import domain_path
    from sgdt.planner.loop import PlannerConfig, plan_with_llm
    from sgdt.symbolic.pddl import parse_task

    out = {}
    for family, items, seed in PLANNED:
        spec = _spec(family, items, seed)
        task = parse_task(domain_path(spec.domain).read_text(), spec.to_pddl())
        d = plan_with_llm(task, PlannerConfig()).to_dict()
        out[spec.name] = {"plan": d["plan"], "source": d["source"], "replans": d["replans"],
                          "attempts": [(a["text"], a["prompt_tokens"], a["completion_tokens"])
                                       for a in d["attempts"]]}
    return out


def executed() -> dict:
    """Fast Downward's plan executed by the shipped GCDT: every subgoal's completion step."""
    from sgdt.pipeline import plan_and_execute

    out = {}
    for family, items, seed in EXECUTED:
        spec = _spec(family, items, seed)
        d = plan_and_execute(spec, planner="fast-downward-opt", seed=seed).to_dict()
        out[spec.name] = {key: d[key] for key in ("plan", "success", "placement_success",
                                                  "collisions", "steps", "subgoal_rate")}
        out[spec.name]["outcomes"] = [(o["subgoal"], o["completed"], o["step"],
                                       o["min_distance"]) for o in d["outcomes"]]
    return out


def _plain(value):
    return json.loads(json.dumps(value))


@pytest.mark.slow
@pytest.mark.llm
def test_the_shipped_adapter_writes_the_recorded_plans():
    assert _plain(planned()) == json.loads(RECORD.read_text())["planned"]


@pytest.mark.slow
@pytest.mark.sim
def test_the_shipped_checkpoints_run_the_recorded_episodes():
    assert _plain(executed()) == json.loads(RECORD.read_text())["executed"]


if __name__ == "__main__":
    if sys.argv[1:] != ["--write"]:
        sys.exit("usage: python tests/system/test_fixed_seeds.py --write")
    RECORD.parent.mkdir(exist_ok=True)
    RECORD.write_text(json.dumps({"planned": _plain(planned()), "executed": _plain(executed())},
                                 indent=1) + "\n")
    print(f"wrote {RECORD}")
