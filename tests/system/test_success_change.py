"""benchmarks/success_change.py runs the shipped checkpoint's episodes as Table 2 does and lists
those the strict placement check and the contact check judge otherwise: on two validation
grocery seeds, one of them (20016: the cereal box knocked onto the banana) is listed."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

pytestmark = [pytest.mark.sim, pytest.mark.slow]


def _run(tmp_path: Path, *args: str) -> dict:
    out = tmp_path / "change.json"
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "success_change.py"), *args,
                           "--out", str(out)], capture_output=True, text=True, timeout=600,
                          check=False)
    assert proc.returncode == 0, proc.stderr
    assert "judged otherwise" in proc.stdout
    return json.loads(out.read_text())


def test_it_lists_the_episodes_the_two_checks_judge_otherwise(tmp_path):
    report = _run(tmp_path, "--task", "grocery", "--checkpoint", str(ROOT / "checkpoints/grocery"),
                  "--episodes", "2", "--seed", "20015")
    assert report["task"] == "grocery" and report["checkpoint"] == "checkpoints/grocery"
    assert report["seeds"] == [20015, 20016] and report["episodes"] == 2
    assert [e["seed"] for e in report["all_episodes"]] == [20015, 20016]
    assert report["passed_contact_only"] == [20016] and report["changed"] == 1
    (changed,) = report["changed_episodes"]
    assert changed["contact"] and not changed["strict"] and changed["placement_faults"]
    sandwich = _run(tmp_path, "--task", "sandwich", "--items", "5", "--episodes", "1")
    assert sandwich["items"] == 5 and sandwich["seeds"] == [20000, 20000]
    assert sandwich["checkpoint"] == "checkpoints/default"
