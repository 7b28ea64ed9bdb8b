"""Cube sorting's steps of different arms at once in sgdt's PyBullet scene (issue 32, item 3):
each seed's episode one step at a time and with ``parallel=True``, the same plan, the same
scene, by the scripted expert or a GCDT; the ratio of their control steps is the makespan's
(the issue's goal: 0.75 or less, with the same success).

    python benchmarks/sort_parallel.py --seed 20000 --episodes 50    # validation: choices
    python benchmarks/sort_parallel.py --seed 10000 --episodes 50    # test: report only
    python benchmarks/sort_parallel.py --checkpoint checkpoints/sort ...   # a GCDT drives

Writes benchmarks/results/gcdt/sort/parallel-<driver>-<split>.json and .md.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))


def episode(env, seed: int, model) -> dict:
    if model is None:
        from sgdt.sim.expert import run_episode

        report = run_episode(env, seed=seed)
    else:
        from sgdt.gcdt.rollout import run_gcdt

        report = run_gcdt(env, model, seed=seed)
    out = {"success": bool(report["success"]), "steps": int(report["steps"]),
           "collisions": sum(report["collisions"].values()), "plan": len(env.subgoals)}
    if "parallel" in report:
        out.update(rounds=report["parallel"]["rounds"],
                   together=report["parallel"]["steps_with_arms_together"])
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=20000)
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--checkpoint", default=None, help="a GCDT drives (default: the expert)")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/gcdt/sort")
    args = ap.parse_args()
    from machine import describe

    from sgdt.sim.env import CollabEnv
    from sgdt.symbolic.splits import split_label

    model = None
    if args.checkpoint:
        import torch

        from sgdt.gcdt.train import load_model

        torch.set_num_threads(1)
        model = load_model(args.checkpoint)
    cells = {}
    for layout in ("any", "roco"):
        rows = []
        envs = [CollabEnv(task="sort", recipe=layout, parallel=p) for p in (False, True)]
        for seed in range(args.seed, args.seed + args.episodes):
            one, many = (episode(env, seed, model) for env in envs)
            rows.append({"seed": seed, "one_at_a_time": one, "parallel": many})
        for env in envs:
            env.close()
        both = [r for r in rows if r["one_at_a_time"]["success"] and r["parallel"]["success"]]
        cells[layout] = {
            "episodes": rows,
            "success_one_at_a_time": sum(r["one_at_a_time"]["success"] for r in rows),
            "success_parallel": sum(r["parallel"]["success"] for r in rows),
            "collisions_parallel": sum(r["parallel"]["collisions"] for r in rows),
            "mean_steps_one_at_a_time": statistics.fmean(r["one_at_a_time"]["steps"]
                                                         for r in rows),
            "mean_steps_parallel": statistics.fmean(r["parallel"]["steps"] for r in rows),
            # per seed, over the seeds both succeed on
            "mean_ratio": statistics.fmean(r["parallel"]["steps"] / r["one_at_a_time"]["steps"]
                                           for r in both) if both else None,
            "mean_rounds_over_length": statistics.fmean(r["parallel"]["rounds"]
                                                        / r["parallel"]["plan"] for r in rows)}
    driver = Path(args.checkpoint).name if args.checkpoint else "expert"
    split = split_label(args.seed)
    report = {"driver": args.checkpoint or "the scripted expert", "split": split,
              "seeds": [args.seed, args.seed + args.episodes - 1], "machine": describe(),
              "command": "python benchmarks/sort_parallel.py " + " ".join(sys.argv[1:]),
              "cells": cells}
    args.out.mkdir(parents=True, exist_ok=True)
    from sgdt.io import atomic_write_text

    name = f"parallel-{driver}-{split}"
    atomic_write_text(args.out / f"{name}.json", json.dumps(report, indent=1) + "\n")
    lines = [f"# Cube sorting, steps at once in PyBullet: {report['driver']}, {split} seeds "
             f"{args.seed}-{args.seed + args.episodes - 1}", "",
             f"`{report['command']}`", "",
             "| layouts | success one at a time | success at once | collisions at once | "
             "control steps: one at a time / at once | ratio (per seed) | plan rounds / "
             "length |", "|---|---|---|---|---|---|---|"]
    for layout, c in cells.items():
        n = len(c["episodes"])
        ratio = "-" if c["mean_ratio"] is None else f"{c['mean_ratio']:.2f}"
        lines.append(f"| {layout} | {c['success_one_at_a_time']}/{n} | {c['success_parallel']}/"
                     f"{n} | {c['collisions_parallel']} | {c['mean_steps_one_at_a_time']:.1f} / "
                     f"{c['mean_steps_parallel']:.1f} | {ratio} | "
                     f"{c['mean_rounds_over_length']:.2f} |")
    atomic_write_text(args.out / f"{name}.md", "\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
