"""Concurrent use of the planner and the whole loop, as a service wrapping them would: several
threads of one process on different problems, and several processes at once. Each result must
equal the same call made alone (real model, real Fast Downward, real PyBullet)."""

from __future__ import annotations

import json
import os
import signal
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


def test_plan_and_execute_from_three_threads_equals_each_call_alone():
    """plan_and_execute (and so plan_with_llm inside it) from 3 threads at once, on three
    problems of different families, in the reverse order of the calls made alone: every
    draft the model wrote, the plan and the episode are the same."""
    from sgdt.planner.backend import load_llm
    from sgdt.pipeline import plan_and_execute

    specs = [_spec(*x) for x in SPECS[:3]]  # 5- and 6-item sandwiches, grocery

    def key(out):
        return (out.source, tuple(out.plan), out.success, out.steps, out.subgoal_rate,
                out.replans, tuple(a["text"] for a in out.attempts))

    alone = []
    for s in specs:
        load_llm().llama.reset()  # alone: nothing else ran on the model before it
        alone.append(key(plan_and_execute(s, seed=3)))
    with ThreadPoolExecutor(len(specs)) as pool:
        together = [key(o) for o in pool.map(lambda s: plan_and_execute(s, seed=3), specs[::-1])]
    assert together == alone[::-1]
    assert all(k[0] == "llm" and k[2] for k in alone)


def test_two_processes_planning_at_once_equal_each_alone(tmp_path, monkeypatch):
    """Two processes share sgdt's cache (the assembled model, the saved prompt prefixes):
    started together, each writes the plan the same call writes alone (here, in-process).
    One llama.cpp thread on both sides: two processes on this machine's cores, not twice as
    many spinning threads, and the same arithmetic alone and together."""
    from sgdt.planner.loop import plan_with_llm

    monkeypatch.setenv("SGDT_THREADS", "1")

    paths, alone = [], []
    for task, items, seed in SPECS[:2]:
        spec = _spec(task, items, seed)
        p = tmp_path / f"{task}-{items}-{seed}.pddl"
        p.write_text(spec.to_pddl())
        paths.append(p)
        result = plan_with_llm(parse_task(domain_path(spec.domain).read_text(), spec.to_pddl()))
        alone.append((result.plan.verbs(), result.source, result.replans))
    cmd = [sys.executable, "-m", "sgdt", "plan", "--planner", "llm", "--json",
           str(domain_path("sandwich-making"))]
    # a child that hangs dumps its Python stacks (SIGABRT + faulthandler)
    env = dict(os.environ, PYTHONFAULTHANDLER="1")
    procs = [subprocess.Popen(cmd + [str(p)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True, env=env) for p in paths]
    with ThreadPoolExecutor(len(procs)) as pool:  # drain both pipes at once
        outputs = list(pool.map(_communicate, procs))
    together = []
    for proc, (out, err) in zip(procs, outputs):
        assert proc.returncode == 0, err
        d = json.loads(out)
        together.append((d["plan"], d["source"], d["replans"]))
    assert together == alone and all(k[1] == "llm" for k in alone)


def _communicate(proc: subprocess.Popen, timeout: float = 600.0) -> tuple[str, str]:
    try:
        return proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGABRT)
        try:
            out, err = proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, err = proc.communicate()
        pytest.fail(f"{proc.args[-1]}: no answer within {timeout:.0f} s; its stacks:\n{err}")
