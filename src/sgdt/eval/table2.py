"""The GCDT evaluation (Table 2): the paper's metric, physical success and trajectory length
with 95 % confidence intervals, one column per checkpoint."""

from __future__ import annotations

import math
import statistics
from pathlib import Path

# Table 2 and the text of the paper: success with and without subgoals, mean trajectory length.
PAPER = {5: {"with": 95.33, "without": 43.08, "length": 54},
         6: {"with": 92.77, "without": 28.33, "length": 66},
         8: {"with": 80.70, "without": 29.55, "length": 89}}


def mean_ci(values: list[float]) -> tuple[float, float]:
    """Mean and half-width of a normal 95 % interval."""
    m = statistics.fmean(values)
    if len(values) < 2:
        return m, float("nan")
    return m, 1.96 * statistics.stdev(values) / math.sqrt(len(values))


def wilson(successes: int, n: int) -> tuple[float, float, float]:
    """Rate and Wilson 95 % interval."""
    if n == 0:
        return 0.0, 0.0, 0.0
    z, p = 1.96, successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return p, max(0.0, centre - half), min(1.0, centre + half)


_worker: dict = {}


def _start_worker(checkpoint: str, task: str, items: int) -> None:
    import torch

    from sgdt.sim.env import CollabEnv
    from sgdt.gcdt.train import load_model

    torch.set_num_threads(1)  # one core per worker process
    _worker.update(model=load_model(checkpoint), env=CollabEnv(task=task, items=items))


def _episode(seed: int) -> dict:
    from sgdt.gcdt.rollout import run_gcdt

    return run_gcdt(_worker["env"], _worker["model"], seed=seed)


def _episodes(checkpoint: str, model, task: str, items: int, seeds: list[int], workers: int):
    """Yield run_gcdt reports in seed order, from this process or from worker processes."""
    if workers > 1:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        # spawn, not fork: a forked child of a process whose OpenMP pool has run can hang
        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"),
                                 initializer=_start_worker,
                                 initargs=(checkpoint, task, items)) as pool:
            yield from pool.map(_episode, seeds)
        return
    from sgdt.sim.env import CollabEnv
    from sgdt.gcdt.rollout import run_gcdt

    env = CollabEnv(task=task, items=items)
    try:
        for s in seeds:
            yield run_gcdt(env, model, seed=s)
    finally:
        env.close()


def evaluate(checkpoints: list[str], task: str, items: int, episodes: int, seed: int,
             progress=None, workers: int = 1) -> dict:
    """Run ``episodes`` held-out episodes per checkpoint (seeds seed..seed+E-1). With
    ``workers`` > 1 the episodes are spread over processes of one torch thread each."""
    from sgdt.gcdt.train import load_model

    columns = []
    seeds = [seed + k for k in range(episodes)]
    for ck in checkpoints:
        model = load_model(ck)  # also checks the checkpoint before any worker starts
        runs = []
        for run in _episodes(str(ck), model, task, items, seeds, workers):
            runs.append(run)
            if progress:
                progress()
        rate, rate_ci = mean_ci([100 * r["subgoal_rate"] for r in runs])
        wins = sum(r["success"] for r in runs)
        p, lo, hi = wilson(wins, episodes)
        length, length_ci = mean_ci([r["steps"] for r in runs])
        columns.append({"checkpoint": str(ck), "use_goals": model.cfg.use_goals,
                        "subgoal_rate": rate, "subgoal_rate_ci95": rate_ci,
                        "success_rate": 100 * p, "success_ci95": [100 * lo, 100 * hi],
                        "mean_steps": length, "mean_steps_ci95": length_ci,
                        "inference_ms_per_step": statistics.fmean(
                            r["inference_ms_per_step"] for r in runs)})
    return {"task": task, "items": items, "episodes": episodes, "seeds": [seed, seed + episodes - 1],
            "columns": columns, "paper": PAPER.get(items) if task == "sandwich" else None}


def to_markdown(report: dict) -> str:
    head = f"# GCDT evaluation: {report['task']}, {report['items']} items"
    lines = [head, "", f"{report['episodes']} episodes, seeds {report['seeds'][0]}.."
             f"{report['seeds'][1]} (held out: training uses seeds below 10000). Task success rate "
             "(the paper's metric) = subgoals reached within 0.1 of the numeric subgoal / "
             "subgoals in the plan; physical success as RoCo judges it. 95 % intervals.", "",
             "| checkpoint | subgoals | success rate (paper's metric) | physical success | mean "
             "steps |", "|---|---|---|---|---|"]
    paper = report.get("paper")
    if paper:
        lines.append(f"| paper, with subgoals | yes | {paper['with']:.2f} % | - | {paper['length']} |")
        lines.append(f"| paper, without subgoals | no | {paper['without']:.2f} % | - | - |")
    for c in report["columns"]:
        lo, hi = c["success_ci95"]
        lines.append(f"| `{c['checkpoint']}` | {'yes' if c['use_goals'] else 'no'} | "
                     f"{c['subgoal_rate']:.2f} ± {c['subgoal_rate_ci95']:.2f} % | "
                     f"{c['success_rate']:.1f} % [{lo:.1f}, {hi:.1f}] | "
                     f"{c['mean_steps']:.1f} ± {c['mean_steps_ci95']:.1f} |")
    return "\n".join(lines) + "\n"


def write(report: dict, out: Path) -> tuple[Path, Path]:
    from sgdt.io import write_report_files

    return write_report_files(out, f"gcdt-{report['task']}-{report['items']}", report,
                              to_markdown(report))
