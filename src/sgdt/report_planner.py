"""The planner evaluation: the paper's Table 1 (accuracy and average replans per task) for
one model and each decoding mode, written as JSON and Markdown."""

from __future__ import annotations

import os
import platform
import statistics
import time
from pathlib import Path
from typing import Callable, Optional

TASKS = ("sandwich-5", "sandwich-6", "sandwich-8", "grocery")
# Table 1 of the paper (LLaMA-3.1 8B, A100): accuracy %, average replans.
PAPER_TABLE1 = {"sandwich-5": (100.0, 0.0), "sandwich-6": (100.0, 0.0),
                "sandwich-8": (100.0, 0.0), "grocery": (90.0, 0.67)}


def problem_for(task_name: str, seed: int):
    """The TaskSpec of ``sandwich-N`` or ``grocery`` for a seed."""
    from sgdt.errors import InputError
    from sgdt.problems import generate

    if task_name == "grocery":
        return generate("grocery", seed=seed)
    if task_name.startswith("sandwich-") and task_name[9:].isdigit():
        return generate("sandwich", items=int(task_name[9:]), seed=seed)
    raise InputError(f"unknown task {task_name!r}; choose from {', '.join(TASKS)}")


def evaluate_planner(tasks: list[str], problems: int, seed: int, decodings: list[str],
                     model: Optional[str] = None, max_replans: int = 5,
                     progress: Optional[Callable[[str], None]] = None) -> dict:
    """Plan ``problems`` problems per task with each decoding mode; return the report dict."""
    from sgdt.data import domain_path
    from sgdt.llm.backend import load_llm, resolve_model
    from sgdt.pddl import parse_task
    from sgdt.planner import PlannerConfig, plan_with_llm

    llm = load_llm(model)
    rows, runs = [], []
    for decoding in decodings:
        config = PlannerConfig(decoding=decoding, model=model, max_replans=max_replans)
        for task_name in tasks:
            results = []
            for k in range(problems):
                spec = problem_for(task_name, seed + k)
                task = parse_task(domain_path(spec.domain).read_text(), spec.to_pddl())
                result = plan_with_llm(task, config, llm=llm)
                results.append(result)
                runs.append({"task": task_name, "decoding": decoding, "seed": seed + k,
                             "problem": spec.name, **result.to_dict()})
                if progress:
                    progress(f"{decoding} {task_name} seed {seed + k}: {result.source}, "
                             f"{result.replans} replans")
            rows.append(_row(task_name, decoding, results))
    return {"model": llm.name, "model_path": str(resolve_model(model)),
            "problems_per_task": problems, "seed": seed, "max_replans": max_replans,
            "machine": f"{platform.machine()}, {os.cpu_count() or 1} cores, CPU only",
            "created": time.strftime("%Y-%m-%d %H:%M:%S"), "rows": rows, "runs": runs,
            "paper": {k: {"accuracy": v[0], "replans": v[1]} for k, v in PAPER_TABLE1.items()}}


def _row(task_name: str, decoding: str, results: list) -> dict:
    n = len(results)
    llm_ok = [r for r in results if r.source == "llm"]
    toks = sum(a.completion_tokens for r in results for a in r.attempts)
    secs = sum(a.seconds for r in results for a in r.attempts)
    return {
        "task": task_name, "decoding": decoding, "problems": n,
        "accuracy": 100.0 * len(llm_ok) / n if n else 0.0,
        "first_attempt_accuracy": 100.0 * sum(r.first_attempt_correct for r in results) / n,
        # replans over every problem (a fallback counts its max replans) and over successes
        "avg_replans": statistics.fmean(r.replans for r in results) if n else 0.0,
        "avg_replans_when_correct": (statistics.fmean(r.replans for r in llm_ok)
                                     if llm_ok else None),
        "fallback_rate": 100.0 * (n - len(llm_ok)) / n if n else 0.0,
        "mean_seconds": statistics.fmean(r.seconds for r in results) if n else 0.0,
        "tokens_per_second": toks / secs if secs else 0.0,
    }


def to_markdown(report: dict) -> str:
    tasks = list(dict.fromkeys(r["task"] for r in report["rows"]))
    decodings = list(dict.fromkeys(r["decoding"] for r in report["rows"]))
    by = {(r["task"], r["decoding"]): r for r in report["rows"]}
    head = "| | " + " | ".join(tasks) + " |"
    sep = "|---|" + "---|" * len(tasks)
    out = ["# Planner evaluation (Table 1)", "",
           f"Model: **{report['model']}** (`{report['model_path']}`); "
           f"{report['problems_per_task']} problems per task, seeds {report['seed']}.."
           f"{report['seed'] + report['problems_per_task'] - 1}; up to {report['max_replans']} "
           f"replans; {report['machine']}; {report['created']}.", "",
           "Accuracy: share of problems where the LLM reached a valid, optimal plan within the "
           "replans. Replans: mean over all problems (a fallback counts its full budget).", "",
           head, sep]
    paper = report["paper"]
    out.append("| paper (LLaMA-3.1 8B): accuracy / replans | " + " | ".join(
        f"{paper[t]['accuracy']:.0f}% / {paper[t]['replans']:.2f}" if t in paper else "-"
        for t in tasks) + " |")
    for d in decodings:
        out.append(f"| ours, {d}: accuracy / replans | " + " | ".join(
            f"{by[t, d]['accuracy']:.0f}% / {by[t, d]['avg_replans']:.2f}" for t in tasks) + " |")
    out += ["", "## Details", "",
            "| decoding | task | problems | accuracy | first attempt | replans | replans when "
            "correct | fallback | s / plan | tokens / s |", "|---|---|---|---|---|---|---|---|---|---|"]
    for d in decodings:
        for t in tasks:
            r = by[t, d]
            rc = r["avg_replans_when_correct"]
            out.append(f"| {d} | {t} | {r['problems']} | {r['accuracy']:.0f}% | "
                       f"{r['first_attempt_accuracy']:.0f}% | {r['avg_replans']:.2f} | "
                       f"{'-' if rc is None else f'{rc:.2f}'} | {r['fallback_rate']:.0f}% | "
                       f"{r['mean_seconds']:.1f} | {r['tokens_per_second']:.1f} |")
    return "\n".join(out) + "\n"


def write_report(report: dict, out_dir: Path) -> tuple[Path, Path]:
    from sgdt.io import write_report_files

    return write_report_files(out_dir, "planner-report", report, to_markdown(report))
