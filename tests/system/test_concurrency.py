"""Concurrent use of the planner by several processes at once, sharing sgdt's cache: each
result must equal the one recorded by a single process (real model, real Fast Downward). Several
threads of one process are tested on the same record in tests/system/test_fixed_seeds.py."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from sgdt.data import domain_path
from sgdt.symbolic.problems import generate

pytestmark = [pytest.mark.llm, pytest.mark.slow]

RECORD = Path(__file__).resolve().parents[1] / "data" / "fixed-seeds.json"
TWO = [("sandwich", 5, 10000), ("sandwich", 6, 10001)]  # two of the record's planned problems


def test_two_processes_planning_at_once_write_the_recorded_plans(tmp_path, monkeypatch):
    """Two processes share sgdt's cache (the assembled model, the saved prompt prefixes):
    started together, each writes the plan that one process wrote alone (the record of
    tests/system/test_fixed_seeds.py). One llama.cpp thread each: two processes on this
    machine's cores, not twice as many spinning threads."""
    monkeypatch.setenv("SGDT_THREADS", "1")
    record = json.loads(RECORD.read_text())["planned"]
    paths, alone = [], []
    for task, items, seed in TWO:
        spec = generate(task, seed=seed, items=items)
        p = tmp_path / f"{task}-{items}-{seed}.pddl"
        p.write_text(spec.to_pddl())
        paths.append(p)
        r = record[spec.name]
        alone.append((r["plan"], r["source"], r["replans"]))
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
