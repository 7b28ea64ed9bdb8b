"""The real embedded model through llama-cpp-python: a handful of short generations."""

from __future__ import annotations

import json

import pytest

from conftest import run_sgdt
from sgdt.data import domain_path
from sgdt.errors import ResourceError
from sgdt.llm.backend import embedded_model_path, load_llm, resolve_model
from sgdt.pddl import parse_task
from sgdt.planner import PlannerConfig, plan_with_llm
from sgdt.problems import generate
from sgdt.validate import validate

pytestmark = [pytest.mark.llm, pytest.mark.slow]


def _task(spec):
    return parse_task(domain_path(spec.domain).read_text(), spec.to_pddl())


def test_embedded_model_is_assembled_once_and_checked():
    path = embedded_model_path()
    assert path.is_file() and path.read_bytes()[:4] == b"GGUF"
    stamp = path.with_suffix(".sha256-ok")
    assert stamp.is_file()
    mtime = path.stat().st_mtime_ns
    assert embedded_model_path() == path and path.stat().st_mtime_ns == mtime
    llm = load_llm()
    assert load_llm() is llm  # once per process
    assert not llm.is_chat and "Gemma" in llm.name


def test_greedy_generation_repeats_and_prefix_cache_is_reused():
    llm = load_llm()
    prompt = llm.render("You plan robot actions.", ["List three fruits."])
    a = llm.complete(prompt, max_tokens=12)
    b = llm.complete(prompt, max_tokens=12)
    assert a.text == b.text and a.completion_tokens > 0
    longer = prompt + a.text + "\nAnd three vegetables:"
    llm.complete(longer, max_tokens=4)
    # llama.cpp kept the common prefix: the cache holds more than the new suffix alone
    assert llm.llama.n_tokens >= llm.count_tokens(longer) - 1


def test_state_decoding_gives_executable_drafts_on_grocery():
    task = _task(generate("grocery", seed=1))
    result = plan_with_llm(task, PlannerConfig(decoding="state", max_replans=1))
    assert result.valid and len(result.plan) == 12
    for attempt in result.attempts:
        if attempt.text:
            assert validate(task, attempt.text).failed_step is None  # every step applies


def test_grammar_decoding_only_writes_domain_actions():
    from sgdt.llm.parse import parse_llm_plan

    task = _task(generate("sandwich", items=5, seed=3))
    result = plan_with_llm(task, PlannerConfig(decoding="grammar", max_replans=0))
    text = result.attempts[0].text
    parsed = parse_llm_plan(text, task)
    assert parsed.steps and not parsed.problems
    assert all(line.split()[0] in ("PICK", "PUT") for line in text.strip().splitlines())
    assert result.valid  # LLM plan or the optimal fallback, never an invalid plan


def test_cli_llm_json_fields(tmp_path):
    problem = tmp_path / "g.pddl"
    run_sgdt("problem", "grocery", "--seed", "2", "-o", str(problem))
    proc = run_sgdt("plan", str(domain_path("grocery-packing")), str(problem), "--planner",
                    "llm", "--decoding", "state", "--max-replans", "1", "--json")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert set(out) >= {"plan", "valid", "optimal_length", "source", "replans", "attempts",
                        "seconds"}
    assert out["valid"] and out["optimal_length"] == 12 and len(out["plan"]) == 12
    assert out["source"] in ("llm", "fallback")
    assert out["replans"] == len(out["attempts"]) - 1 or out["source"] == "fallback"
    assert all(set(a) >= {"text", "valid", "reason"} for a in out["attempts"])


@pytest.mark.parametrize("content,message", [
    (None, "model file not found"), (b"", "not a GGUF"), (b"GGUF" + b"\0" * 64, "could not load"),
])
def test_missing_or_corrupt_model(tmp_path, content, message):
    path = tmp_path / "m.gguf"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(ResourceError, match=message):
        load_llm(path)
    problem = tmp_path / "g.pddl"
    run_sgdt("problem", "grocery", "-o", str(problem))
    proc = run_sgdt("plan", str(domain_path("grocery-packing")), str(problem), "--planner", "llm",
                    "--model", str(path))
    assert proc.returncode == 6 and message in proc.stderr


def test_model_from_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("SGDT_MODEL", str(tmp_path / "none.gguf"))
    with pytest.raises(ResourceError, match="not found"):
        resolve_model(None)
    monkeypatch.setenv("SGDT_MODEL", str(embedded_model_path()))
    assert resolve_model(None) == embedded_model_path()


def test_evaluate_planner_writes_table1(tmp_path):
    proc = run_sgdt("evaluate-planner", "--tasks", "grocery", "--problems", "1", "--decoding",
                    "state", "--max-replans", "0", "--out", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    report = json.loads((tmp_path / "planner-report.json").read_text())
    (row,) = report["rows"]
    assert row["task"] == "grocery" and row["decoding"] == "state" and row["problems"] == 1
    assert set(row) >= {"accuracy", "first_attempt_accuracy", "avg_replans", "fallback_rate",
                        "mean_seconds", "tokens_per_second"}
    assert row["accuracy"] + row["fallback_rate"] == 100.0
    md = (tmp_path / "planner-report.md").read_text()
    assert "Gemma 3 270m" in md and "90% / 0.67" in md and "ours, state" in md


def test_evaluate_planner_rejects_bad_arguments(tmp_path):
    proc = run_sgdt("evaluate-planner", "--tasks", "sandwich-7", "--out", str(tmp_path))
    assert proc.returncode == 2 and "unknown task" in proc.stderr
    proc = run_sgdt("evaluate-planner", "--decoding", "beam", "--out", str(tmp_path))
    assert proc.returncode == 2 and "unknown decoding" in proc.stderr
