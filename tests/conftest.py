from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest_plugins = ["tests.console.servers"]  # the console's server fixtures

ROOT = Path(__file__).resolve().parents[1]
# RoCoBench (the RoCo checkout beside the clone, else $SGDT_ROCOBENCH): the MuJoCo backend's tests
os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco's first import, as sgdt does
ROCO = ROOT.parent / "shared" / "rocobench"
if not ROCO.is_dir():
    ROCO = Path(os.environ.get("SGDT_ROCOBENCH", ROCO))


def need_roco() -> None:
    """A RoCo checkout and MuJoCo, or (outside CI) a skip; CI must have both."""
    if not ROCO.is_dir():
        if os.environ.get("CI"):
            pytest.fail(f"shared/rocobench not found at {ROCO}")
        pytest.skip("shared/rocobench not found beside the checkout")
    if os.environ.get("CI"):
        __import__("mujoco")
    pytest.importorskip("mujoco")


BENCHMARKS = ROOT.parent / "shared" / "pddl-benchmarks"
if not BENCHMARKS.is_dir():  # CI lays shared/ beside the clone; allow an override
    BENCHMARKS = Path(os.environ.get("SGDT_PDDL_BENCHMARKS", BENCHMARKS))
IPC_DOMAINS = ("blocks", "gripper", "logistics", "depots", "satellite", "rovers")
IPC_OPTIMAL = {"blocks": (6, 10, 6), "gripper": (11, 17, 23), "logistics": (20, 19, 15),
               "depots": (10, 15, 27), "satellite": (9, 13, 11), "rovers": (10, 8, 11)}


def pytest_configure(config):
    # Under pytest-xdist (two workers on two cores) each worker runs one thread per library:
    # llama.cpp's threads and OpenMP's wait for each other by spinning, so two workers of two
    # threads each on two cores slow every test down. Subprocesses inherit it.
    if hasattr(config, "workerinput"):
        for var in ("SGDT_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
            os.environ.setdefault(var, "1")


def ipc_instances():
    return [(d, i) for d in IPC_DOMAINS for i in (1, 2, 3)]


@pytest.fixture
def ipc_paths():
    if not BENCHMARKS.is_dir():
        if os.environ.get("CI"):  # CI lays shared/ beside the clone: missing is a failure
            pytest.fail(f"shared/pddl-benchmarks not found at {BENCHMARKS}")
        pytest.skip("shared/pddl-benchmarks not found beside the checkout")

    def paths(domain: str, instance: int) -> tuple[Path, Path]:
        folder = BENCHMARKS / domain
        return folder / "domain.pddl", folder / f"instance-{instance}.pddl"

    return paths


def run_sgdt(*args: str, stdin: str | bytes | None = None, timeout: float = 300
             ) -> subprocess.CompletedProcess:
    """Run the installed CLI as a user would; bytes in, text out."""
    exe = Path(sys.executable).parent / "sgdt"
    data = stdin.encode() if isinstance(stdin, str) else stdin
    proc = subprocess.run([str(exe), *args], input=data, capture_output=True, timeout=timeout)
    proc.stdout = proc.stdout.decode("utf-8", "replace")
    proc.stderr = proc.stderr.decode("utf-8", "replace")
    assert "Traceback" not in proc.stderr, proc.stderr
    return proc


class ScriptedLLM:
    """A stand-in for the LLM in unit tests: answers each completion with the next scripted
    text (then ""), and records every prompt."""

    name = "scripted"

    def __init__(self, answers):
        self.answers = list(answers)
        self.prompts = []

    def render(self, system, turns, answer_prefix="PLAN:\n"):
        return system + "\n" + "\n".join(turns) + "\n" + answer_prefix

    def complete(self, prompt, **kwargs):
        from sgdt.planner.backend import Completion

        self.prompts.append(prompt)
        text = self.answers.pop(0) if self.answers else ""
        return Completion(text, len(prompt.split()), len(text.split()), 0.01)
