"""The CLI as a user runs it: exit statuses, JSON fields, the two plan formats."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from conftest import ROOT, run_sgdt
from sgdt.data import domain_path

SANDWICH = str(domain_path("sandwich-making"))
GROCERY = str(domain_path("grocery-packing"))


@pytest.fixture
def eight(tmp_path):
    path = tmp_path / "s8.pddl"
    proc = run_sgdt("problem", "sandwich", "--items", "8", "--seed", "5", "-o", str(path))
    assert proc.returncode == 0 and path.read_text().startswith("; Sandwich recipe")
    return path


def test_plan_validate_roundtrip_both_formats(tmp_path, eight):
    for fmt in ("verbs", "pddl"):
        proc = run_sgdt("plan", SANDWICH, str(eight), "--format", fmt)
        assert proc.returncode == 0, proc.stderr
        lines = proc.stdout.strip().splitlines()
        assert len(lines) == 16
        assert lines[0].startswith("(pick" if fmt == "pddl" else "PICK ")
        plan = tmp_path / f"plan.{fmt}"
        plan.write_text(proc.stdout)
        check = run_sgdt("validate", SANDWICH, str(eight), str(plan), "--json", "--optimal")
        assert check.returncode == 0, check.stderr
        verdict = json.loads(check.stdout)
        assert verdict["valid"] and verdict["optimal"] and verdict["optimal_length"] == 16
        assert verdict["plan_length"] == 16 and verdict["failed_step"] is None


def test_invalid_plan_exit_1_names_step_and_precondition(tmp_path, eight):
    from reference_strips import judge

    plan = run_sgdt("plan", SANDWICH, str(eight)).stdout.strip().splitlines()
    first_put = next(i for i, line in enumerate(plan) if line.startswith("PUT"))
    swapped = plan[:first_put] + plan[first_put + 1:]  # the board never gets its bread
    steps = [(line.split()[0].lower(), line.split()[1:]) for line in swapped]
    _, expected = judge(open(SANDWICH).read(), eight.read_text(), steps)
    assert expected is not None
    proc = run_sgdt("validate", SANDWICH, str(eight), "-", stdin="\n".join(swapped))
    assert proc.returncode == 1
    assert proc.stdout.startswith(f"INVALID: step {expected} ")
    assert "is false" in proc.stdout
    data = json.loads(run_sgdt("validate", SANDWICH, str(eight), "-", "--json",
                               stdin="\n".join(swapped)).stdout)
    assert data["failed_step"] == expected and data["valid"] is False and data["unsatisfied"]
    assert set(data) >= {"valid", "plan_length", "failed_step", "reason", "unsatisfied"}


def test_longer_valid_plan_reported_not_optimal(tmp_path):
    path = tmp_path / "s5.pddl"
    run_sgdt("problem", "sandwich", "--items", "5", "--seed", "2", "-o", str(path))
    plan = run_sgdt("plan", SANDWICH, str(path), "--json")
    data = json.loads(plan.stdout)
    assert data["optimal"] and data["length"] == 10 and data["status"] == "SOLVED_OPTIMALLY"
    from sgdt.symbolic.problem import spec_from_layout as spec_from_pddl
    from sgdt.symbolic.problems import FOODS

    spec = spec_from_pddl(path.read_text())
    spare = next(f for f in FOODS if f not in spec.order)
    steps = data["plan"]
    # An extra pick of a food outside the recipe by its owner, once that arm is free at the
    # end: valid (goals still hold) but 11 steps.
    steps = steps + [f"PICK {spec.owners[spare]} {spare}"]
    proc = run_sgdt("validate", SANDWICH, str(path), "-", "--json", "--optimal",
                    stdin="\n".join(steps))
    out = json.loads(proc.stdout)
    assert proc.returncode == 0 and out["valid"] and out["optimal"] is False
    assert out["plan_length"] == 11 and out["optimal_length"] == 10


def test_unsolvable_problem_exit_3(tmp_path):
    path = tmp_path / "s.pddl"
    run_sgdt("problem", "sandwich", "--items", "5", "--seed", "1", "-o", str(path))
    text = path.read_text()
    # nobody may pick the top bread: no plan exists
    import re

    text = re.sub(r"\s*\(belongs-to bread_slice2 \w+\)", "", text)
    path.write_text(text)
    proc = run_sgdt("plan", SANDWICH, str(path))
    assert proc.returncode == 3 and "no plan exists" in proc.stderr


def test_grocery_plan_alternates_and_follows_closest_first(tmp_path):
    path = tmp_path / "g.pddl"
    run_sgdt("problem", "grocery", "--seed", "9", "-o", str(path))
    data = json.loads(run_sgdt("plan", GROCERY, str(path), "--json").stdout)
    from sgdt.symbolic.problem import spec_from_layout as spec_from_pddl

    spec = spec_from_pddl(path.read_text())
    picks = [line.split() for line in data["plan"] if line.startswith("PICK")]
    assert [p[2] for p in picks] == list(spec.order)
    assert [p[1] for p in picks] == ["alice", "bob"] * 3


def test_usage_errors_and_help():
    assert run_sgdt("--help").returncode == 0
    proc = run_sgdt("validate", SANDWICH)
    assert proc.returncode == 2 and "Missing argument" in proc.stderr
    proc = run_sgdt("problem", "sandwich", "--items", "7")
    assert proc.returncode == 2 and "5, 6 or 8" in proc.stderr
    proc = run_sgdt("problem", "sandwich", "--items", "6", "--change", "3")
    assert proc.returncode == 2 and "at most 2" in proc.stderr


def test_problem_written_atomically_and_to_stdout(tmp_path):
    out = run_sgdt("problem", "grocery", "--seed", "3")
    target = tmp_path / "deep" / "g.pddl"
    run_sgdt("problem", "grocery", "--seed", "3", "-o", str(target))
    assert target.read_text() == out.stdout
    assert [p.name for p in target.parent.iterdir()] == ["g.pddl"]
    # overwritten by a rename, not in place: a reader holding the old file keeps it whole,
    # and the path never shows a half-written problem (an open(..., "w") keeps the inode)
    before = target.stat().st_ino
    with open(target) as held:
        run_sgdt("problem", "grocery", "--seed", "4", "-o", str(target))
        assert held.read() == out.stdout
    assert target.stat().st_ino != before
    assert target.read_text() == run_sgdt("problem", "grocery", "--seed", "4").stdout


def test_help_and_validate_import_no_heavy_module():
    """`sgdt --help` and `sgdt validate` stay fast: torch, pybullet, llama.cpp, Ray and
    transformers are imported only by the commands that use them, and SciPy (which
    unified-planning's engines would bring through ConfigSpace) not at all."""
    ex = ROOT / "examples"
    code = (
        "import sys\nfrom sgdt.cli import main\n"
        f"for args in (['--help'], ['validate', {str(ROOT / 'domains' / 'sandwich-making.pddl')!r},"
        f" {str(ex / 'sandwich-6.pddl')!r}, {str(ex / 'sandwich-6.plan')!r}]):\n"
        "    assert main(args) == 0, args\n"
        "heavy = ('torch', 'pybullet', 'llama_cpp', 'ray', 'transformers', 'gymnasium', 'peft',\n"
        "         'scipy')\n"
        "print('LOADED', [m for m in heavy if m in sys.modules])\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "VALID" in proc.stdout and proc.stdout.strip().endswith("LOADED []"), proc.stdout


def test_help_loads_no_numpy_and_no_planner_beyond_the_cli():
    """`sgdt --help` reads the configs' defaults from their source: it loads neither numpy nor
    the modules that hold the configs (the distillation package would bring both)."""
    code = ("import sys\nfrom sgdt.cli import main\nassert main(['--help']) == 0\n"
            "print('LOADED', sorted(m for m in sys.modules if m == 'numpy' or m.startswith("
            "('sgdt.planner', 'sgdt.gcdt', 'sgdt.parallel'))))\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().endswith("LOADED []"), proc.stdout


DURATIVE_DOMAIN = """(define (domain timed)
  (:requirements :strips :durative-actions)
  (:predicates (p) (q))
  (:durative-action a :parameters () :duration (= ?duration 1)
    :condition (at start (p)) :effect (at end (q))))
"""


def test_unsupported_pddl_exits_5_naming_the_file(tmp_path):
    domain, problem, plan = tmp_path / "timed.pddl", tmp_path / "p.pddl", tmp_path / "p.plan"
    domain.write_text(DURATIVE_DOMAIN)
    problem.write_text("(define (problem x) (:domain timed) (:init (p)) (:goal (q)))\n")
    plan.write_text("(a)\n")
    proc = run_sgdt("validate", str(domain), str(problem), str(plan))
    assert proc.returncode == 5, proc.stderr
    assert proc.stderr.startswith(f"sgdt: {domain}: ") and "continuous time" in proc.stderr
    assert "Traceback" not in proc.stderr and "Warning" not in proc.stderr
    proc = run_sgdt("plan", str(domain), str(problem), "--planner", "fast-downward-opt")
    assert proc.returncode == 5 and "does not support" in proc.stderr


def test_planner_timeout_exits_4(ipc_paths):
    domain, problem = ipc_paths("depots", 3)
    proc = run_sgdt("plan", str(domain), str(problem), "--planner", "fast-downward-opt",
                    "--timeout", "0.05")
    assert proc.returncode == 4, proc.stderr
    assert "found no plan within 0.05 s" in proc.stderr and "Traceback" not in proc.stderr


COMMANDS = ["problem", "validate", "plan", "demo", "evaluate-planner", "distill-planner",
            "check-reach", "simulate", "collect", "train", "evaluate", "reproduce", "run"]


def test_every_command_answers_help(capsys):
    from sgdt.cli import main

    assert main(["--help"]) == 0
    listed = capsys.readouterr().out
    for command in COMMANDS:
        assert command in listed
        assert main([command, "--help"]) == 0, command
        assert "--help" in capsys.readouterr().out


def test_options_read_from_the_configs_are_the_dataclasses_own():
    """The CLI reads a config's defaults and help texts from its source, importing nothing:
    what it reads must be what the dataclass holds, and every field read is documented."""
    import dataclasses
    import importlib

    import sgdt.cli as cli
    from sgdt.cli._common import Decoding
    from sgdt.cli._options import Config
    from sgdt.planner.loop import DECODINGS

    modules = (cli._common, cli.symbolic, cli.planner, cli.sim, cli.gcdt, cli.run, cli.reproduce)
    configs = {(c.module, c.name): c for m in modules for c in vars(m).values()
               if isinstance(c, Config)}
    assert {name for _, name in configs} == {"PlannerConfig", "DistillConfig", "TrainConfig",
                                             "Backend", "Robustness", "InferenceReward", "Disturb",
                                             "MonitorConfig"}
    for (module, name), config in configs.items():
        cls = getattr(importlib.import_module(module), name)
        defaults = {f.name: f.default for f in dataclasses.fields(cls)
                    if f.default is not dataclasses.MISSING}
        assert set(config.fields) == set(defaults), name  # every field documented, literal
        for field, (default, text) in config.fields.items():
            assert default == defaults[field] and type(default) is type(defaults[field]), field
            assert text and "\n" not in text, field
    assert [d.value for d in Decoding] == list(DECODINGS)


def test_options_mirroring_a_config_take_its_defaults():
    """Each option that mirrors a config field has the field's default (a tuple joined by
    commas) and its docstring as help."""
    import typer

    from sgdt.cli import app
    from sgdt.cli._options import read_fields
    from sgdt.console.app import Limits
    from sgdt.console.serve import ServeConfig
    from sgdt.gcdt.rollout import InferenceReward
    from sgdt.gcdt.train import TrainConfig
    from sgdt.parallel import Backend
    from sgdt.planner.distill import DistillConfig
    from sgdt.planner.loop import PlannerConfig
    from sgdt.sim.noise import Robustness

    planner = (PlannerConfig, ["timeout", "decoding", "model", "adapter", "max_replans", "seed",
                               "prompts"])
    mirrored = {
        "plan": [planner],
        "run": [(PlannerConfig, ["decoding", "model", "adapter", "prompts"])],
        "evaluate-planner": [(PlannerConfig, ["model", "adapter", "max_replans", "prompts"])],
        "distill-planner": [(DistillConfig, ["tasks", "problems", "seed", "steps", "rank", "alpha",
                                             "lr", "changed_share", "guided_share", "targets",
                                             "model", "checkpoint_every", "init", "warmup",
                                             "prompts", "bf16"])],
        "train": [(TrainConfig, ["steps", "batch_size", "lr", "seed", "checkpoint_every"])],
        "serve": [(ServeConfig, ["host", "port", "preload"]),
                  (Limits, ["max_body", "max_guidance", "max_fps"])],
    }
    for command in ("evaluate-planner", "collect", "evaluate", "reproduce"):
        mirrored.setdefault(command, []).append((Backend, ["kind", "address"]))
    for command in ("evaluate", "run"):
        mirrored.setdefault(command, []).extend([
            (Robustness, ["pose_noise", "tracking_noise", "latency", "randomize_physics"]),
            (InferenceReward, ["alpha", "beta", "n"])])
    # a field whose option is named otherwise
    param_of = {(Backend, "kind"): "backend", **{(InferenceReward, name): f"rtg_{name}"
                                                 for name in ("alpha", "beta", "n")}}
    group = typer.main.get_command(app)
    for command, configs in mirrored.items():
        params = {p.name: p for p in group.get_command(None, command).params}
        for cls, names in configs:
            docs = read_fields(cls.__module__, cls.__name__)
            for name in names:
                param = params[param_of.get((cls, name), name)]
                want = getattr(cls(), name)
                want = ",".join(want) if isinstance(want, tuple) else want
                got = getattr(param.default, "value", param.default)
                assert got == want, (command, name)
                assert param.help.startswith(docs[name][1]), (command, name)


def test_plan_with_a_missing_prompts_folder_exits_2_before_the_model_loads(tmp_path):
    path = tmp_path / "s5.pddl"
    run_sgdt("problem", "sandwich", "--items", "5", "--seed", "2", "-o", str(path))
    proc = run_sgdt("plan", SANDWICH, str(path), "--planner", "llm", "--prompts",
                    str(tmp_path / "nowhere"))
    assert proc.returncode == 2 and "prompts folder not found" in proc.stderr, proc.stderr
    assert str(tmp_path / "nowhere") in proc.stderr


@pytest.mark.parametrize("command", [
    ("evaluate-planner", "--tasks", "sandwich-5", "--problems", "1"),
    ("distill-planner", "--problems", "1", "--steps", "1")])
def test_planner_commands_refuse_a_prompts_folder_without_a_template(tmp_path, command):
    folder = tmp_path / "prompts"
    folder.mkdir()
    (folder / "system.txt").write_text("You plan.\n")
    out = ("--out", str(tmp_path / "out"))
    proc = run_sgdt(*command, *out, "--prompts", str(folder))
    assert proc.returncode == 2 and "has no plan.txt" in proc.stderr, proc.stderr
    assert not (tmp_path / "out" / "planner-report.json").exists()


def test_evaluate_offers_every_return_to_go_mode_the_rollout_knows():
    from sgdt.cli.gcdt import Rtg
    from sgdt.gcdt.rollout import RTG_ALIASES, RTG_MODES

    assert {m.value for m in Rtg} == set(RTG_MODES) | set(RTG_ALIASES)


def test_evaluate_planner_help_names_every_table1_task():
    """The option's help is written out (the CLI does not import Table 1 to start); every task
    Table 1 knows must be in it."""
    import inspect
    import re

    from sgdt.cli.planner import evaluate_planner
    from sgdt.eval.table1 import TASKS

    text = inspect.signature(evaluate_planner).parameters["tasks"].default.help
    assert [t for t in TASKS if t not in re.findall(r"[\w-]+", text)] == []
