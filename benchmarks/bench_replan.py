"""The LLM planner on execution replans: does the replan adapter plan from a perceived,
disturbed mid-task state, and how fast?

    .venv/bin/python benchmarks/bench_replan.py [--episodes 10] [--seed 10000]
        [--cells sandwich-5:knock,...] [--adapter PATH] [--out DIR]

Each episode runs the scripted expert under one disturbance with the execution monitor, whose
replanner is the LLM planner with the shipped replan adapter (checkpoints/planner-lora-midtask)
or ``--adapter`` (``checkpoints/planner-lora`` for the first plans' one; free decoding;
validator, replans with the reason, Fast Downward's fallback, as for a first plan). Every
execution replan is one row: whether the LLM's first draft was valid and optimal, whether
the plan came from the LLM or the fallback, its seconds. Written to DIR/replans.json and
replans.md (default benchmarks/results/planner/replans), cell by cell, resuming finished
cells.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

sys.path.insert(0, str(ROOT / "benchmarks"))
from machine import describe  # noqa: E402
from sgdt.io import atomic_write_text  # noqa: E402

OUT = ROOT / "benchmarks/results/planner/replans"
FAMILIES = {"sandwich-5": ("sandwich", 5), "sandwich-6": ("sandwich", 6),
            "sandwich-8": ("sandwich", 8), "grocery": ("grocery", 6)}
CELLS = ("sandwich-5:knock,sandwich-5:drop,sandwich-8:knock,sandwich-8:drop,grocery:knock,"
         "grocery:drop")


def run_cell(family: str, kind: str, episodes: int, seed: int,
             adapter: str | None = None) -> list[dict]:
    from sgdt.monitor.watch import Watcher, llm_replanner, replan_adapter
    from sgdt.planner.backend import load_llm
    from sgdt.planner.loop import PlannerConfig
    from sgdt.sim.env import CollabEnv
    from sgdt.sim.expert import run_episode

    task, items = FAMILIES[family]
    rows = []
    env = CollabEnv(task=task, items=items, disturb=kind)
    config = PlannerConfig(replan_adapter=adapter)
    replan = llm_replanner(config)
    name, default = replan_adapter(config)
    load_llm(adapter=name, default_adapter=default)  # loaded before, as the pipeline preloads it
    try:
        for s in range(seed, seed + episodes):
            report = run_episode(env, seed=s, watch=Watcher(replan, seed=s))
            for e in report["monitor"]["events"]:
                if e["kind"] == "replan" and "source" in e:
                    rows.append({"seed": s, "trigger": e["trigger"], "source": e["source"],
                                 "first_attempt": e["first_attempt"],
                                 "attempts": e["attempts"], "seconds": e["seconds"],
                                 "plan_length": len(e["plan"]),
                                 "optimal_length": e["optimal_length"],
                                 "success": report["success"]})
    finally:
        env.close()
    return rows


def to_markdown(cells: dict, args) -> str:
    from sgdt.monitor.watch import EXECUTION_REPLANS

    who = (f"The adapter {args.adapter}" if args.adapter else
           "The shipped replan adapter (checkpoints/planner-lora-midtask)")
    split = "validation" if 20000 <= args.seed < 30000 else "test"
    lines = ["# The LLM planner on execution replans", "",
             f"{who} planning from the "
             f"perceived state after a disturbance, in expert episodes on {split} seeds "
             f"{args.seed}..{args.seed + args.episodes - 1}; free decoding, up to "
             f"{EXECUTION_REPLANS} replan (the arms wait meanwhile), then Fast Downward's "
             f"fallback. {describe()}; "
             "seconds measured beside other jobs on the same cores.", "",
             f"Rerun: `python benchmarks/bench_replan.py --episodes {args.episodes} --seed "
             f"{args.seed}" + (f" --adapter {args.adapter}" if args.adapter else "")
             + (f" --out {args.out.relative_to(ROOT)}" if args.out != OUT else "") + "`.", "",
             "| family | disturbance | execution replans | LLM first attempt valid and optimal "
             "| from the LLM (any attempt) | median s (max) |", "|---|---|---|---|---|---|"]
    for key, rows in cells.items():
        if not rows:
            continue
        family, kind = key.split(":")
        n = len(rows)
        first = sum(r["first_attempt"] for r in rows)
        llm = sum(r["source"] == "llm" for r in rows)
        secs = [r["seconds"] for r in rows]
        lines.append(f"| {family} | {kind} | {n} | {first}/{n} ({100 * first / n:.0f} %) | "
                     f"{llm}/{n} | {statistics.median(secs):.1f} ({max(secs):.1f}) |")
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--seed", type=int, default=10000)
    parser.add_argument("--cells", default=CELLS)
    parser.add_argument("--adapter", default=None,
                        help="LoRA adapter GGUF or folder (default: the shipped one)")
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args()
    args.out = args.out.resolve()
    path = args.out / "replans.json"
    done = json.loads(path.read_text()) if path.is_file() else {}
    if (done.get("episodes"), done.get("seed"), done.get("adapter")) != (
            args.episodes, args.seed, args.adapter):
        done = {"episodes": args.episodes, "seed": args.seed, "adapter": args.adapter,
                "cells": {}}
    for cell in args.cells.split(","):
        if cell in done["cells"]:
            continue
        family, kind = cell.split(":")
        start = time.perf_counter()
        done["cells"][cell] = run_cell(family, kind, args.episodes, args.seed, args.adapter)
        print(cell, len(done["cells"][cell]), f"{time.perf_counter() - start:.0f} s", flush=True)
        atomic_write_text(path, json.dumps(done, indent=1))
        atomic_write_text(args.out / "replans.md", to_markdown(done["cells"], args))


if __name__ == "__main__":
    main()
