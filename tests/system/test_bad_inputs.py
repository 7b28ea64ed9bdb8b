"""Bad inputs: each gets a message naming file and line, and exit status 2, never a traceback."""

from __future__ import annotations

import json
import os

import pytest

from conftest import run_sgdt
from sgdt.data import domain_path
from sgdt.errors import InputError
from sgdt.symbolic.pddl import load_task, parse_task
from sgdt.symbolic.problems import generate
from sgdt.symbolic.solve import solve

DOMAIN = domain_path("sandwich-making")


@pytest.fixture
def sandwich(tmp_path):
    spec = generate("sandwich", items=5, seed=7)
    problem = tmp_path / "p.pddl"
    problem.write_text(spec.to_pddl())
    task = parse_task(DOMAIN.read_text(), spec.to_pddl())
    plan = tmp_path / "plan.txt"
    plan.write_text("\n".join(s.verb() for s in solve(task).plan) + "\n")
    return problem, plan


def _line_of(text: str, needle: str) -> int:
    return next(i for i, line in enumerate(text.splitlines(), 1) if needle in line)


def test_truncated_domain_names_file_and_line(tmp_path, sandwich):
    problem, _ = sandwich
    cut = tmp_path / "cut.pddl"
    text = DOMAIN.read_text()
    cut.write_text(text[: text.index("(:action put")])
    with pytest.raises(InputError) as err:
        load_task(cut, problem)
    assert str(cut) in str(err.value) and "truncated" in str(err.value)
    assert err.value.line is not None


@pytest.mark.parametrize("bad,needle,message", [
    ("(on-table bread_slice1)", "(on-table pickle)", "unknown object 'pickle'"),
    ("(on-table bread_slice1)", "(on-tabel bread_slice1)", "unknown predicate 'on-tabel'"),
    ("(on-table bread_slice1)", "(on-table bread_slice1 chad)", "takes 1 argument"),
    ("(on-table bread_slice1)", "(on-table chad)", "has type robot"),
])
def test_problem_names_are_checked_with_line(tmp_path, sandwich, bad, needle, message):
    problem, _ = sandwich
    text = problem.read_text().replace(f"    {bad}\n", f"    {needle}\n", 1)
    broken = tmp_path / "broken.pddl"
    broken.write_text(text)
    with pytest.raises(InputError) as err:
        load_task(DOMAIN, broken)
    assert message in str(err.value)
    assert err.value.line == _line_of(text, needle)
    assert str(err.value).startswith(f"{broken}:{err.value.line}: ")


@pytest.mark.parametrize("plan_text,line,message", [
    ("PICK dave bread_slice1\nPUT dave\n", 2, "takes 3 argument(s)"),
    ("; comment\n\n(pick dave pickle)\n", 3, "unknown object 'pickle'"),
    ("PICK dave bread_slice1\nFLY dave\n", 2, "unknown action 'FLY'"),
    ("(pick dave bread_slice1\n", 1, "cannot read step"),
    ("PICK cutting_board bread_slice1\n", 1, "expects robot"),
])
def test_bad_plans_exit_2_with_line(sandwich, plan_text, line, message):
    problem, _ = sandwich
    proc = run_sgdt("validate", str(DOMAIN), str(problem), "-", stdin=plan_text)
    assert proc.returncode == 2, proc.stderr
    assert f"<stdin>:{line}: " in proc.stderr and message in proc.stderr


def test_binary_missing_and_directory_inputs(tmp_path, sandwich):
    problem, plan = sandwich
    blob = tmp_path / "blob.bin"
    blob.write_bytes(bytes(range(256)) * 4)
    latin = tmp_path / "latin.txt"
    latin.write_bytes("PICK dave caf\xe9\n".encode("latin-1"))
    cases = [
        ((str(DOMAIN), str(problem), str(blob)), "binary data"),
        ((str(DOMAIN), str(problem), str(latin)), "not UTF-8"),
        ((str(blob), str(problem), str(plan)), "binary data"),
        ((str(DOMAIN), str(tmp_path / "nope.pddl"), str(plan)), "problem not found"),
        ((str(DOMAIN), str(problem), str(tmp_path)), "is a directory"),
        ((str(tmp_path), str(problem), str(plan)), "is a directory"),
    ]
    for args, message in cases:
        proc = run_sgdt("validate", *args)
        assert proc.returncode == 2, (args, proc.stderr)
        assert message in proc.stderr, (args, proc.stderr)


def test_empty_plan_is_judged_not_rejected(sandwich):
    problem, _ = sandwich
    proc = run_sgdt("validate", str(DOMAIN), str(problem), "-", "--json", stdin="")
    assert proc.returncode == 1
    out = json.loads(proc.stdout)
    assert out["valid"] is False and out["plan_length"] == 0 and out["failed_step"] is None
    assert len(out["unsatisfied"]) == 5


def test_syntax_error_in_problem_has_line(tmp_path, sandwich):
    problem, _ = sandwich
    text = problem.read_text().replace("chad dave - robot", "chad (dave) - robot", 1)
    broken = tmp_path / "syntax.pddl"
    broken.write_text(text)
    proc = run_sgdt("validate", str(DOMAIN), str(broken), "-", stdin="")
    assert proc.returncode == 2
    line = _line_of(text, "(dave)")
    assert f"{broken}:{line}: " in proc.stderr, proc.stderr


def test_threads_env_is_checked(monkeypatch, sandwich):
    """$SGDT_THREADS sets llama.cpp's threads; a bad value is refused by name."""
    from sgdt.planner.backend import default_threads

    monkeypatch.setenv("SGDT_THREADS", "3")
    assert default_threads() == 3
    monkeypatch.setenv("SGDT_THREADS", "")
    assert default_threads() == len(os.sched_getaffinity(0))
    for bad in ("0", "-2", "two", "1.5", "\u00b2", "\u0663"):
        monkeypatch.setenv("SGDT_THREADS", bad)
        with pytest.raises(InputError, match="SGDT_THREADS"):
            default_threads()
    out = run_sgdt("plan", "--planner", "llm", str(DOMAIN), str(sandwich[0]))
    assert out.returncode == 2 and "SGDT_THREADS" in out.stderr and "'\u0663'" in out.stderr
