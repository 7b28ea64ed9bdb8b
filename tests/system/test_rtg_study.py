"""benchmarks/rtg_study.py end to end on tiny sizes (2 episodes per dataset, 5 training steps, 1
evaluation episode per mode): every stage writes its output, a rerun reuses them all, and a
rerun asking for other data refuses the folder instead of mixing the two."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
TINY = ["--expert", "2", "--perturbed", "2", "--failing", "2", "--steps", "5", "--episodes", "1",
        "--threads", "1", "--workers", "1"]

pytestmark = [pytest.mark.sim, pytest.mark.slow]


def _run(out: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(ROOT / "benchmarks" / "rtg_study.py"), *args,
                           "--out", str(out)], capture_output=True, text=True, timeout=900,
                          check=False)


def test_the_study_runs_resumes_and_refuses_other_settings(tmp_path):
    out = tmp_path / "study"
    proc = _run(out, *TINY)
    assert proc.returncode == 0, proc.stderr
    report = json.loads((out / "rtg-study.json").read_text())
    data = report["datasets"]
    assert list(data) == ["expert", "perturbed", "failing"]
    assert data["failing"]["keep_failed"] and data["failing"]["kept_failed"] >= 1
    assert data["failing"]["mean_return_failed"] < data["expert"]["mean_return"]
    assert data["expert"]["kept_failed"] == data["perturbed"]["kept_failed"] == 0
    assert data["expert"]["seeds"][0] == 0 and data["failing"]["seeds"][0] == 6000
    record = json.loads((out / "checkpoint" / "training.json").read_text())
    assert record["step"] == 5 and len(record["data"]) == 3
    assert list(report["modes"]) == ["rules", "constant", "zero", "inverted"]
    for mode, row in report["modes"].items():
        evaluated = json.loads((out / "eval" / f"{mode}.json").read_text())
        assert evaluated["rtg"] == mode and evaluated["seeds"] == [20000, 20000]
        assert len(row["success_ci95"]) == 2 and row["mean_steps"] > 0
        assert ("verdict" in row) == (mode != "rules")
    assert "| inverted |" in (out / "rtg-study.md").read_text()
    before = {p: p.read_bytes() for p in (out / "eval").glob("*.json")}

    again = _run(out, *TINY)
    assert again.returncode == 0, again.stderr
    assert again.stdout.count("kept from an earlier run") == 8  # 3 datasets, 1 model, 4 modes
    assert {p: p.read_bytes() for p in (out / "eval").glob("*.json")} == before

    other = _run(out, *TINY[:1], "3", *TINY[2:])
    assert other.returncode != 0 and "collected otherwise" in other.stderr
