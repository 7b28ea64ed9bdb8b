"""Concurrent use of the planner and the whole loop, as a service wrapping them would: several
threads of one process on different problems, and several processes at once. Each result must
equal the same call made alone (real model, real Fast Downward, real PyBullet)."""

from __future__ import annotations

import json
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor

import pytest

from sgdt.data import domain_path
from sgdt.symbolic.pddl import parse_task
from sgdt.symbolic.problems import generate

pytestmark = [pytest.mark.llm, pytest.mark.slow]

SPECS = [("sandwich", 5, 10301), ("sandwich", 6, 10302), ("grocery", 6, 10303),
         ("sandwich", 8, 10304)]


def _spec(task, items, seed):
    return generate(task, seed=seed, **({"items": items} if task == "sandwich" else {}))


def _plan_key(result) -> tuple:
    return (tuple(map(str, result.steps)), result.source, result.replans,
            tuple(a.text for a in result.attempts))


def test_plan_with_llm_from_four_threads_equals_each_call_alone():
    from sgdt.planner.backend import load_llm
    from sgdt.planner.loop import plan_with_llm

    tasks = [parse_task(domain_path(s.domain).read_text(), s.to_pddl())
             for s in (_spec(*x) for x in SPECS)]
    alone = []
    for task in tasks:
        load_llm().llama.reset()  # alone: nothing else ran on the model before it
        alone.append(_plan_key(plan_with_llm(task)))
    # together, in the other order: each call finds the model's cache left by another problem
    with ThreadPoolExecutor(4) as pool:
        together = list(pool.map(lambda t: _plan_key(plan_with_llm(t)), tasks[::-1]))
    assert together == alone[::-1]
    assert all(k[1] == "llm" for k in alone)


def test_plan_and_execute_from_four_threads_equals_each_call_alone():
    from sgdt.pipeline import plan_and_execute

    specs = [_spec(*x) for x in SPECS]

    def key(out):
        return (out.source, tuple(out.plan), out.success, out.steps, out.subgoal_rate,
                out.replans, tuple(a["text"] for a in out.attempts))

    alone = [key(plan_and_execute(s, seed=3)) for s in specs]
    with ThreadPoolExecutor(4) as pool:
        together = [key(o) for o in pool.map(lambda s: plan_and_execute(s, seed=3), specs)]
    assert together == alone
    assert all(k[2] for k in alone)


def test_two_processes_planning_at_once_equal_each_alone(tmp_path):
    """Two processes share sgdt's cache (the assembled model, the saved prompt prefixes):
    started together, each writes the plan the same call writes alone (here, in-process)."""
    from sgdt.planner.loop import plan_with_llm

    paths, alone = [], []
    for task, items, seed in SPECS[:2]:
        spec = _spec(task, items, seed)
        p = tmp_path / f"{task}-{items}-{seed}.pddl"
        p.write_text(spec.to_pddl())
        paths.append(p)
        result = plan_with_llm(parse_task(domain_path(spec.domain).read_text(), spec.to_pddl()))
        alone.append((result.plan, result.source, result.replans))
    cmd = [sys.executable, "-m", "sgdt", "plan", "--planner", "llm", "--json",
           str(domain_path("sandwich-making"))]
    procs = [subprocess.Popen(cmd + [str(p)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True) for p in paths]
    together = []
    for proc in procs:
        out, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, err
        d = json.loads(out)
        together.append((d["plan"], d["source"], d["replans"]))
    assert together == alone and all(k[1] == "llm" for k in alone)
