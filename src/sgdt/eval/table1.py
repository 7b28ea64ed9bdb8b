"""The planner evaluation: the paper's Table 1 (accuracy and average replans per task) for
one model and each decoding mode, written as JSON and Markdown."""

from __future__ import annotations

import json
import os
import platform
import statistics
import time
from pathlib import Path
from typing import Callable, Optional

from sgdt.errors import InputError
from sgdt.eval import paper
from sgdt.io import write_report_files
from sgdt.parallel import Backend, Folder, run_jobs
from sgdt.planner.backend import load_llm, resolve_model, unload_all
from sgdt.planner.loop import PlannerConfig, plan_with_llm
from sgdt.symbolic.solve import forget_solutions
from sgdt.symbolic.problem import Problem
from sgdt.symbolic.splits import reserved, split_label

# cube sorting's columns: any placement, RoCo's layouts, and those with a cube handed over
# twice (the layout rule ``far``)
SORT_TASKS = ("sort", "sort-roco", "sort-far")
TASKS = ("sandwich-5", "sandwich-6", "sandwich-8", "grocery", "sandwich-changed",
         "grocery-guided", "grocery-compiled", *SORT_TASKS)
# the guided columns: the operator's sentence as a line of the prompt (the paper's way), or
# compiled by the guidance compiler into the problem's goal and then planned (sgdt's way)
GUIDED_TASKS = ("grocery-guided", "grocery-compiled")


VARIANTS: dict[str, tuple[str, Optional[str]]] = {
    "default": ("default", None),
    "none": ("none", None),
    "default-no-digest": ("default", "examples/prompts-no-digest"),
    "no-digest": ("checkpoints/planner-lora-no-digest", "examples/prompts-no-digest"),
}
"""The planner variants of the reproduction's Table 1: name -> (adapter, prompts folder).
``default`` is the shipped adapter with the installed prompts, ``none`` the base model, and the
``no-digest`` ones leave the order digest out of the prompt (paths from the checkout's root):
the shipped adapter on prompts it was not trained on, and the adapter trained on them."""

TRAIN_HINT = {
    "no-digest": "PROMPTS=examples/prompts-no-digest DEST=checkpoints/planner-lora-no-digest "
                 "OUT=runs/planner-lora-no-digest bash scripts/retrain/retrain-planner.sh",
}
"""How a variant's adapter is trained, where it is not shipped."""


def variant_missing(name: str) -> Optional[str]:
    """Why a variant whose adapter is trained, not shipped (:data:`TRAIN_HINT`), cannot run
    here: its adapter is not there yet (None: it can run)."""
    hint = TRAIN_HINT.get(name)
    adapter = VARIANTS[name][0]
    if hint is None or adapter in ("default", "none"):
        return None
    if _adapter_file(variant_path(adapter)).is_file():
        return None
    return f"its adapter {adapter} is not trained yet; train it with: {hint}"


def _adapter_file(adapter) -> Path:
    """A variant's adapter file: a checkpoint folder's ``adapter.gguf``, or the GGUF named."""
    from sgdt.planner.adapter import ADAPTER_FILE

    path = Path(adapter)
    return path if path.suffix == ".gguf" else path / ADAPTER_FILE


def variant_path(path: Optional[str]) -> Optional[str]:
    """A variant's folder path, from the checkout's root (None and the names stay)."""
    if path is None or path in ("default", "none"):
        return path
    return str(Path(__file__).resolve().parents[3] / path)


def variant_sha(name: str) -> str:
    """What a variant's plans depend on beyond the base model: its adapter's and prompts'
    bytes (InputError for a variant whose files are not there)."""
    import hashlib

    from sgdt.planner.adapter import default_adapter
    from sgdt.planner.prompts import folder_sha256, prompts_folder
    from sgdt.io import sha256_file

    adapter, prompts = (variant_path(p) for p in VARIANTS[name])
    if adapter == "default":
        adapter = default_adapter()
    gguf = None if adapter in (None, "none") else _adapter_file(adapter)
    if gguf is not None and not gguf.is_file():
        raise InputError(f"planner variant {name!r}: no adapter at {gguf}")
    folder = prompts_folder(prompts) if prompts else None
    parts = [sha256_file(gguf, remember=True) if gguf else "none", folder_sha256(folder)]
    return hashlib.sha256(" ".join(parts).encode()).hexdigest()


def problem_for(task_name: str, seed: int):
    """The TaskSpec of a task family for a seed: ``sandwich-N``, ``grocery``,
    ``sandwich-changed`` (5 or 6 items with 1 to 3 changed, by seed), ``grocery-guided`` and
    ``grocery-compiled``,
    ``sort`` (any placement), ``sort-roco`` (RoCo's layouts) or ``sort-far`` (a cube handed
    over twice)."""
    from sgdt.symbolic.problems import generate

    if task_name in SORT_TASKS:
        return generate("sort", seed=seed, layout=task_name[5:] or "any")
    if task_name in ("grocery", *GUIDED_TASKS):
        return generate("grocery", seed=seed)
    if task_name == "sandwich-changed":
        items = 5 if seed % 2 == 0 else 6
        change = 1 + (seed // 2) % (3 if items == 5 else 2)
        return generate("sandwich", items=items, seed=seed, change=change)
    if task_name.startswith("sandwich-") and task_name[9:].isdigit():
        return generate("sandwich", items=int(task_name[9:]), seed=seed)
    raise InputError(f"unknown task {task_name!r}; choose from {', '.join(TASKS)}")


def guidance_for(task_name: str, spec) -> tuple[Optional[str], Optional[str]]:
    """(operator guidance, the PUT line that follows it) for the guided columns; else Nones.
    The domain leaves the slots free, so any slot for any item keeps the plan optimal."""
    if task_name not in GUIDED_TASKS:
        return None, None
    from sgdt.symbolic.splits import slot_guidance_of

    return slot_guidance_of(spec)


def adapter_label(adapter: Optional[str]) -> str:
    return "default" if adapter in (None, "default") else str(adapter)


def plan_problem(shared: tuple, job: tuple):
    """Plan one held-out problem (a job of :func:`sgdt.parallel.run_jobs`): the PlanResult and
    the report's record of it. The LLM is loaded once per worker process."""
    model, max_replans, n_threads, prompts = shared
    adapter, label, decoding, task_name, seed = job
    if isinstance(adapter, Folder):
        adapter = str(adapter.local())
    spec = problem_for(task_name, seed)
    # "default" is the shipped adapter of the problem's family (sorting has its own)
    llm = load_llm(model, adapter=adapter, n_threads=n_threads,
                   default_adapter=spec.family.planner_adapter)
    config = PlannerConfig(decoding=decoding, model=model, max_replans=max_replans,
                           adapter=adapter, prompts=prompts)
    guidance, line = guidance_for(task_name, spec)
    forget_solutions()  # every cell's seconds are a cold plan's, whatever ran before it here
    if task_name == "grocery-compiled":
        result, followed, extra = _compiled_plan(spec, guidance, line, config, llm)
    else:
        result = plan_with_llm(Problem(spec).pddl, config, llm=llm, guidance=guidance)
        followed = None if line is None else (result.source == "llm"
                                              and line in result.plan.verbs())
        extra = {}
    return result, {"task": task_name, "decoding": decoding, "adapter": label, "seed": seed,
                    "problem": spec.name, "guidance": guidance, "followed": followed,
                    **extra, **result.to_dict()}


def _compiled_plan(spec, guidance: str, line: str, config, llm):
    """(PlanResult, followed, record) of a ``grocery-compiled`` problem: the guidance compiled
    by the shipped compiler (its own model, loaded once per process) into edits of the
    problem, then the changed problem planned without the guidance in the prompt. Followed:
    the LLM's own plan, obeying the edits (:func:`~sgdt.symbolic.guidance.violations`) and
    putting the item in the slot. A refused compilation is not followed; the unchanged
    problem is planned then, so that the cell's seconds still count a plan. The cell's
    seconds are the plan's alone, as in the other columns; the compilation's are recorded
    beside it (``compile_seconds``)."""
    from sgdt.planner.compile import compile_guidance, compiler_llm
    from sgdt.symbolic.guidance import GuidanceRefused, violations

    start = time.perf_counter()
    try:
        compiled = compile_guidance(Problem(spec), guidance, llm=compiler_llm())
    except GuidanceRefused as exc:
        result = plan_with_llm(Problem(spec).pddl, config, llm=llm)
        return result, False, {"compiled": None, "compile_refused": str(exc)}
    compile_s = time.perf_counter() - start
    forget_solutions()  # the compiler's solvability check solved it: the plan's FD runs cold
    result = plan_with_llm(compiled.problem.pddl, config, llm=llm)
    followed = (result.source == "llm" and not violations(result.plan, compiled.edits)
                and line in result.plan.verbs())
    return result, followed, {"compiled": [e.line() for e in compiled.edits],
                              "compile_seconds": round(compile_s, 3)}


def evaluate_planner(tasks: list[str], problems: int, seed: int, decodings: list[str],
                     model: Optional[str] = None, max_replans: int = 5,
                     progress: Optional[Callable[[str], None]] = None,
                     adapter: Optional[str] = None, backend=None,
                     prompts: Optional[str] = None) -> dict:
    """Plan ``problems`` problems per task with each decoding mode and each adapter of the
    comma-separated ``adapter`` ("none" for the base model, "default" for the shipped LoRA),
    the prompts rendered from the ``prompts`` folder (default: the installed one); each problem
    is a job of ``backend`` (default: this process)."""
    from sgdt.planner.prompts import folder_sha256, prompts_folder

    backend = backend or Backend()
    folder = prompts_folder(prompts) if prompts else None
    adapters = [a.strip() for a in (adapter or "default").split(",") if a.strip()]
    names, jobs = {}, []
    # "default" means each family's shipped adapter: check every one the tasks ask for
    families = [problem_for(t, seed).family for t in tasks]
    defaults = dict.fromkeys(f.planner_adapter for f in families)
    defaults_domains = dict.fromkeys(f.domain for f in families)  # whose contexts the hash covers
    for ad in adapters:
        # checks model and adapter before any job starts
        found = [load_llm(model, adapter=ad, default_adapter=d) for d in defaults]
        llm = found[0]
        label = "none" if llm.adapter is None else adapter_label(ad)
        names[label] = "; ".join(dict.fromkeys(f.name for f in found))
        # a user's adapter travels with the jobs (its folder: the GGUF and its training record)
        ship = ad if ad in ("default", "none") or not Path(ad).exists() else Folder.of(
            llm.adapter.path.parent, with_files=backend.kind == "ray")
        jobs += [(ship, label, d, t, seed + k) for d in decodings for t in tasks
                 for k in range(problems)]
    if backend.parallel:
        unload_all()  # the workers load their own; free this process's copy
    done = iter(jobs)
    step = (lambda: progress("{} {} {} seed {}".format(*next(done)[1:]))) if progress else None
    # a prompts folder is read where each job runs: on a cluster, at the same path on every node
    shared = (model, max_replans, 1 if backend.parallel else None, str(folder) if folder else None)
    out = run_jobs(plan_problem, jobs, shared, backend, step)
    groups: dict[tuple, list] = {}  # (adapter, decoding, task) -> its results, in job order
    for item, job in zip(out, jobs):
        groups.setdefault(job[1:4], []).append(item)
    rows = [_row(t, d, label, [r for r, _ in mine], [run["followed"] for _, run in mine])
            for (label, d, t), mine in groups.items()]
    runs = [run for _, run in out]
    seeds = range(seed, seed + problems)
    return {"split": split_label(seed), "content_disjoint": reserved(seeds), "models": names,
            "model_path": str(resolve_model(model)),
            "problems_per_task": problems, "seed": seed, "max_replans": max_replans,
            "prompts": str(folder) if folder else "installed",
            "prompts_sha256": folder_sha256(folder, tuple(defaults_domains)),
            "machine": f"{platform.machine()}, {os.cpu_count() or 1} cores, CPU only",
            "created": time.strftime("%Y-%m-%d %H:%M:%S"), "rows": rows, "runs": runs,
            "paper": {task: dict(row) for task, row in paper.TABLE1.items()}}


def _row(task_name: str, decoding: str, adapter: str, results: list, followed: list) -> dict:
    """One cell's figures. ``followed``: per result, whether its plan follows the operator's
    guidance (None: the problem has none); a plan that ignores the guidance is not accurate,
    however valid and optimal it is for the problem alone."""
    n = len(results)
    llm_ok = [r for r, f in zip(results, followed) if r.source == "llm" and f is not False]
    first = sum(r.first_attempt_correct and f is not False for r, f in zip(results, followed))
    followed = [f for f in followed if f is not None]
    toks = sum(a.completion_tokens for r in results for a in r.attempts)
    secs = sum(a.seconds for r in results for a in r.attempts)
    return {
        "task": task_name, "decoding": decoding, "adapter": adapter, "problems": n,
        "accuracy": 100.0 * len(llm_ok) / n if n else 0.0,
        "first_attempt_accuracy": 100.0 * first / n if n else 0.0,
        # replans over every problem (a fallback counts its max replans) and over successes
        "avg_replans": statistics.fmean(r.replans for r in results) if n else 0.0,
        "avg_replans_when_correct": (statistics.fmean(r.replans for r in llm_ok)
                                     if llm_ok else None),
        "fallback_rate": 100.0 * (n - len(llm_ok)) / n if n else 0.0,
        "final_valid_optimal": 100.0 * sum(r.valid and len(r.plan) == r.optimal_length
                                           for r in results) / n if n else 0.0,
        "guidance_followed": 100.0 * sum(followed) / len(followed) if followed else None,
        "mean_seconds": statistics.fmean(r.seconds for r in results) if n else 0.0,
        "max_seconds": max(r.seconds for r in results) if n else 0.0,
        "tokens_per_second": toks / secs if secs else 0.0,
    }


def to_markdown(report: dict) -> str:
    tasks = list(dict.fromkeys(r["task"] for r in report["rows"]))
    configs = list(dict.fromkeys((r["adapter"], r["decoding"]) for r in report["rows"]))
    by = {(r["task"], r["adapter"], r["decoding"]): r for r in report["rows"]}
    models = "; ".join(f"adapter {k}: **{v}**" for k, v in report["models"].items())
    out = ["# Planner evaluation (Table 1)", "",
           f"{models} (base `{report['model_path']}`); "
           + (f"held-out seeds from {report['seed']}, problems per row in the details"
              if report.get("mixed") else
              f"{report['problems_per_task']} problems per task, seeds {report['seed']}.."
              f"{report['seed'] + report['problems_per_task'] - 1}")
           + f"; up to {report['max_replans']} replans; {report['machine']}; {report['created']}.",
           "",
           "Cells: accuracy (the LLM reached a valid, optimal plan within the replans) / mean "
           "replans (a fallback counts its full budget) / mean seconds per plan. "
           "`sandwich-changed`: 5 or 6 items with 1 to 3 changed; `grocery-guided`: grocery with "
           "a slot named by operator guidance, as a line of the prompt; `grocery-compiled`: the "
           "same guidance compiled into the problem's goal by the guidance compiler "
           "(checkpoints/guidance-lora), then planned.", "",
           "| | " + " | ".join(tasks) + " |", "|---|" + "---|" * len(tasks)]
    theirs = report["paper"]
    out.append("| paper (LLaMA-3.1 8B, A100) | " + " | ".join(
        f"{theirs[t]['accuracy']:.0f}% / {theirs[t]['replans']:.2f}" if t in theirs else "-"
        for t in tasks) + " |")
    for ad, d in configs:
        who = "base model" if ad == "none" else f"adapter {ad}"
        out.append(f"| {who}, {d} | " + " | ".join(
            f"{by[t, ad, d]['accuracy']:.0f}% / {by[t, ad, d]['avg_replans']:.2f} / "
            f"{by[t, ad, d]['mean_seconds']:.1f} s" if (t, ad, d) in by else "-"
            for t in tasks) + " |")
    out += ["", "## Details", "",
            "| adapter | decoding | task | problems | accuracy | first attempt | replans | "
            "fallback | final valid+optimal | guidance followed | s / plan (max) | tokens / s |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for ad, d in configs:
        for t in tasks:
            r = by.get((t, ad, d))
            if r is None:
                continue
            g = r["guidance_followed"]
            out.append(f"| {ad} | {d} | {t} | {r['problems']} | {r['accuracy']:.0f}% | "
                       f"{r['first_attempt_accuracy']:.0f}% | {r['avg_replans']:.2f} | "
                       f"{r['fallback_rate']:.0f}% | {r['final_valid_optimal']:.0f}% | "
                       f"{'-' if g is None else f'{g:.0f}%'} | {r['mean_seconds']:.1f} "
                       f"({r['max_seconds']:.1f}) | {r['tokens_per_second']:.1f} |")
    return "\n".join(out) + "\n"


def merge_reports(old: dict, new: dict) -> dict:
    """``new`` with the rows and runs of ``old`` that it does not redo (same task, decoding and
    adapter), so several evaluate-planner runs into one folder build one Table 1."""
    key = lambda r: (r["task"], r["decoding"], r["adapter"])  # noqa: E731
    redone = {key(r) for r in new["rows"]}
    merged = dict(new)
    merged["rows"] = [r for r in old.get("rows", []) if key(r) not in redone] + new["rows"]
    merged["runs"] = [r for r in old.get("runs", []) if key(r) not in redone] + new["runs"]
    merged["models"] = {**old.get("models", {}), **new["models"]}
    seeds = {old.get("seed"), new["seed"]} - {None}
    counts = {r["problems"] for r in merged["rows"]}
    merged["seed"] = min(seeds)
    merged["problems_per_task"] = max(counts)
    merged["mixed"] = len(seeds) > 1 or len(counts) > 1
    return merged


def write_report(report: dict, out_dir: Path, append: bool = False) -> tuple[Path, Path]:
    if append:
        try:
            old = json.loads((Path(out_dir) / "planner-report.json").read_text())
            if "rows" in old and all("adapter" in r for r in old["rows"]):
                report = merge_reports(old, report)
        except (OSError, ValueError):
            pass
    return write_report_files(out_dir, "planner-report", report, to_markdown(report))
