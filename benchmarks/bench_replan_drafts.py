"""The replan adapter's first draft from the state of an episode's first execution replan:
valid and optimal or not, and why not.

    .venv/bin/python benchmarks/bench_replan_drafts.py [--episodes 15] [--seed 20000]
        [--cells sandwich-5:knock,...] [--adapter PATH] [--decoding free|grammar|state]
        [--out DIR] [--alone]

Faster than ``bench_replan.py`` (which lets the LLM answer every replan of an episode): per
episode, the scripted expert meets the disturbance with Fast Downward replanning
(:func:`sgdt.monitor.midtask.perceived_problem`); the state of its first execution replan is
the one any replanner meets first. The LLM (the shipped replan adapter or ``--adapter``,
``--decoding`` free by default; state: only actions that apply in the state reached so far)
writes one draft from it; the validator and the optimal length judge it, as an
execution replan's first attempt is judged, but for the reachability check (it needs the
scene where the items lie; it refuses few drafts). Seconds: the draft and Fast Downward's
yardstick, the model already loaded. Written to DIR/drafts.json and drafts.md
(default benchmarks/results/planner/replan-drafts-<split>), cell by cell, resuming.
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

CELLS = ("sandwich-5:knock,sandwich-8:knock,sandwich-8:drop,grocery:knock,grocery:drop,"
         "sandwich-6:move")


def run_cell(family: str, kind: str, episodes: int, seed: int, adapter: str | None,
             decoding: str = "free") -> list:
    from sgdt.data import domain_path
    from sgdt.monitor.midtask import perceived_problem
    from sgdt.monitor.watch import replan_adapter
    from sgdt.planner.backend import load_llm
    from sgdt.planner.distill.data import spec_for
    from sgdt.planner.loop import PlannerConfig, plan_with_llm
    from sgdt.symbolic.pddl import parse_task

    config = PlannerConfig(replan_adapter=adapter, max_replans=0, decoding=decoding)
    name, default = replan_adapter(config)
    llm = load_llm(adapter=name, default_adapter=default)
    rows = []
    for s in range(seed, seed + episodes):
        spec = spec_for(family, s, 0)
        text = perceived_problem(spec, kind, s)
        if text is None:  # no replan in this episode (a move regrounded, say)
            continue
        task = parse_task(domain_path(spec.domain).read_text(), text)
        start = time.perf_counter()
        result = plan_with_llm(task, config, llm=llm)
        first = result.attempts[0]
        rows.append({"seed": s, "valid_optimal": first.valid, "reason": first.reason,
                     "seconds": round(time.perf_counter() - start, 2),
                     "optimal_length": result.optimal_length, "draft": first.text})
    return rows


def to_markdown(done: dict, args) -> str:
    from sgdt.eval.table2 import wilson

    split = "validation" if 20000 <= args.seed < 30000 else "test"
    who = args.adapter or "checkpoints/planner-lora-midtask (the shipped replan adapter)"
    lines = ["# The replan adapter's first draft at an episode's first execution replan", "",
             f"Adapter {who}; {split} seeds {args.seed}..{args.seed + args.episodes - 1} "
             f"(episodes without a replan left out); {args.decoding} decoding, greedy. "
             f"{describe()}; seconds measured "
             + ("alone on the machine." if args.alone else "beside other jobs on the same cores.")
             + "", "",
             f"Rerun: `python benchmarks/bench_replan_drafts.py --episodes {args.episodes} "
             f"--seed {args.seed}" + (f" --cells {args.cells}" if args.cells != CELLS else "")
             + (f" --adapter {args.adapter}" if args.adapter else "")
             + (f" --decoding {args.decoding}" if args.decoding != "free" else "")
             + f" --out {args.out.relative_to(ROOT)}" + (" --alone" if args.alone else "")
             + "`.", "",
             "| family | disturbance | first drafts valid and optimal | Wilson 95 % | "
             "misses: a PICK by an arm that holds an item | median s (max) |",
             "|---|---|---|---|---|---|"]
    total = wins = 0
    for key, rows in done["cells"].items():
        if not rows:
            continue
        family, kind = key.split(":")
        n, k = len(rows), sum(r["valid_optimal"] for r in rows)
        total, wins = total + n, wins + k
        _, lo, hi = wilson(k, n)
        held = sum("(gripper-free" in r["reason"] for r in rows if not r["valid_optimal"])
        secs = [r["seconds"] for r in rows]
        lines.append(f"| {family} | {kind} | {k}/{n} ({100 * k / n:.0f} %) | "
                     f"[{100 * lo:.0f}, {100 * hi:.0f}] | {held}/{n - k} | "
                     f"{statistics.median(secs):.1f} ({max(secs):.1f}) |")
    if total:
        _, lo, hi = wilson(wins, total)
        lines.append(f"| all | | {wins}/{total} ({100 * wins / total:.0f} %) | "
                     f"[{100 * lo:.0f}, {100 * hi:.0f}] | | |")
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=15)
    parser.add_argument("--seed", type=int, default=20000)
    parser.add_argument("--cells", default=CELLS)
    parser.add_argument("--adapter", default=None,
                        help="LoRA adapter GGUF or folder (default: the shipped replan one)")
    parser.add_argument("--decoding", default="free", choices=("free", "grammar", "state"))
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--alone", action="store_true",
                        help="say that nothing else ran on the machine (the seconds' context)")
    args = parser.parse_args()
    split = "validation" if 20000 <= args.seed < 30000 else "test"
    args.out = (args.out or ROOT / f"benchmarks/results/planner/replan-drafts-{split}").resolve()
    path = args.out / "drafts.json"
    done = json.loads(path.read_text()) if path.is_file() else {}
    if (done.get("episodes"), done.get("seed"), done.get("adapter"),
            done.get("decoding", "free")) != (args.episodes, args.seed, args.adapter,
                                              args.decoding):
        done = {"episodes": args.episodes, "seed": args.seed, "adapter": args.adapter,
                "decoding": args.decoding, "cells": {}}
    for cell in args.cells.split(","):
        if cell in done["cells"]:
            continue
        family, kind = cell.split(":")
        done["cells"][cell] = run_cell(family, kind, args.episodes, args.seed, args.adapter,
                                       args.decoding)
        rows = done["cells"][cell]
        print(cell, sum(r["valid_optimal"] for r in rows), "/", len(rows), flush=True)
        atomic_write_text(path, json.dumps(done, indent=1))
        atomic_write_text(args.out / "drafts.md", to_markdown(done, args))
    if done["cells"]:  # the table again, for a rerun whose cells were all done
        atomic_write_text(args.out / "drafts.md", to_markdown(done, args))


if __name__ == "__main__":
    main()
