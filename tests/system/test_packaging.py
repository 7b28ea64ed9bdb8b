"""The data folders are found from an installed wheel, not only from the checkout."""

from __future__ import annotations

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_wheel_carries_data_and_cli_works_from_it(tmp_path):
    build = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps",
                            "--no-build-isolation",
                            "-q", "-w", str(tmp_path / "dist"), str(ROOT)],
                           capture_output=True, text=True)
    if build.returncode != 0:  # hatchling not in the venv: build in isolation instead
        build = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w",
                                str(tmp_path / "dist"), str(ROOT)], capture_output=True, text=True)
    assert build.returncode == 0, build.stderr
    wheel = next((tmp_path / "dist").glob("sgdt-*.whl"))
    names = zipfile.ZipFile(wheel).namelist()
    for required in ("sgdt/_data/domains/sandwich-making.pddl",
                     "sgdt/_data/domains/grocery-packing.pddl"):
        assert required in names
    assert any(n.startswith("sgdt/_data/prompts/") for n in names)
    assert any(n.startswith("sgdt/_data/rules/") for n in names)
    for shipped in ("default", "grocery", "zero-shot-5-6", "grocery-pretrained"):  # no optimizer
        assert f"sgdt/_data/checkpoints/{shipped}/model.safetensors" in names
        assert f"sgdt/_data/checkpoints/{shipped}/config.json" in names
    assert not any(n.endswith("optimizer.safetensors") for n in names)
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    env = dict(os.environ, PYTHONPATH=str(site))
    # Run from an unrelated folder so nothing can fall back to the checkout.
    code = ("import sgdt, sgdt.data as d; print(sgdt.__file__); "
            "print(d.data_dir('domains')); print(d.data_dir('prompts')); "
            "from sgdt.pipeline import default_checkpoint as c; print(c('grocery'))")
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env,
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.split()
    assert all(line.startswith(str(site)) for line in lines), lines
    problem = subprocess.run([sys.executable, "-m", "sgdt.cli", "problem", "grocery", "-o",
                              str(tmp_path / "g.pddl")], cwd=tmp_path, env=env,
                             capture_output=True, text=True)
    assert problem.returncode == 0, problem.stderr
    plan = subprocess.run([sys.executable, "-m", "sgdt.cli", "plan",
                           str(site / "sgdt/_data/domains/grocery-packing.pddl"),
                           str(tmp_path / "g.pddl")], cwd=tmp_path, env=env,
                          capture_output=True, text=True)
    assert plan.returncode == 0 and len(plan.stdout.split("\n")) >= 12, plan.stderr
