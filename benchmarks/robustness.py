"""How the shipped GCDT holds up under what a deployment meets: pose noise on what the policy
and the encoder see, the arms' tracking error, action latency and randomised item physics,
each cell a `sgdt evaluate` run (sgdt.eval.table2.evaluate), the same seeds in every cell:
validation seeds by default (20000 up, for any choice such as training with randomisation),
`--seed 10000` for the test split that reports.

    .venv/bin/python benchmarks/robustness.py [--episodes 100] [--seed 20000]
        [--cells pose-5mm-track-2mm,...] [--out DIR]

Writes DIR/robustness.json and DIR/robustness.md (default benchmarks/results/gcdt/robustness)
after every cell, and resumes from them: a cell already there with the same checkpoint, task,
episodes and seeds is not run again. Goal: 95 % or more physical success at 5 mm of pose noise
with 2 mm of tracking error (cell pose-5mm-track-2mm).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# cell name -> the Robustness fields it sets (the rest stay 0)
GRID = {
    "none": {},
    "pose-2mm": {"pose_noise": 0.002},
    "pose-5mm": {"pose_noise": 0.005},
    "pose-10mm": {"pose_noise": 0.01},
    "pose-5mm-track-2mm": {"pose_noise": 0.005, "tracking_noise": 0.002},
    "pose-5mm-track-5mm": {"pose_noise": 0.005, "tracking_noise": 0.005},
    "latency-1": {"latency": 1},
    "latency-2": {"latency": 2},
    "physics-30pct": {"randomize_physics": 0.3},
}
GOAL_CELL, GOAL = "pose-5mm-track-2mm", 95.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=100, help="episodes per cell")
    ap.add_argument("--seed", type=int, default=20000, help="first seed (validation: 20000 up)")
    ap.add_argument("--task", default="sandwich", choices=("sandwich", "grocery"))
    ap.add_argument("--items", type=int, default=5, help="sandwich size")
    ap.add_argument("--cells", default=",".join(GRID), help="comma-separated cells to run, of: "
                    + ", ".join(GRID))
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--checkpoint", default=str(ROOT / "checkpoints" / "default"))
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/gcdt/robustness")
    args = ap.parse_args()
    cells = [c for c in args.cells.split(",") if c]
    unknown = sorted(set(cells) - set(GRID))
    if unknown:
        ap.error(f"unknown cell(s) {', '.join(unknown)}; known: {', '.join(GRID)}")

    from sgdt.eval.table2 import evaluate
    from sgdt.io import sha256_file, write_report_files
    from sgdt.sim.noise import Robustness
    from sgdt.symbolic.splits import split_label

    shown = Path(args.checkpoint).resolve()
    shown = str(shown.relative_to(ROOT)) if shown.is_relative_to(ROOT) else str(shown)
    n_items = args.items if args.task == "sandwich" else 6
    setting = {"checkpoint": shown, "split": split_label(args.seed),
               "checkpoint_sha256": sha256_file(Path(args.checkpoint) / "model.safetensors"),
               "task": args.task, "items": n_items, "episodes": args.episodes,
               "seeds": [args.seed, args.seed + args.episodes - 1]}
    path = args.out / "robustness.json"
    report = json.loads(path.read_text()) if path.is_file() else {"cells": {}}
    if report["cells"] and report.get("setting") != setting:
        ap.error(f"{path} holds cells measured under another setting ({report.get('setting')});"
                 " choose another --out")
    report["setting"] = setting
    for name in cells:
        noise = Robustness(**GRID[name])
        if name in report["cells"] and report["cells"][name]["robustness"] == noise.to_dict():
            print(f"{name}: kept from {path}", flush=True)
            continue
        t0 = time.perf_counter()
        rep = evaluate([args.checkpoint], args.task, n_items, args.episodes, args.seed,
                       workers=args.workers, robustness=noise)
        col = rep["columns"][0]
        report["cells"][name] = {
            "robustness": rep["robustness"], "rtg_rules": rep["rtg_rules"],
            "successes": sum(e["success"] for e in col["episodes"]),
            "success_rate": col["success_rate"], "success_ci95": col["success_ci95"],
            "placement_success_rate": col["placement_success_rate"],
            "subgoal_rate": col["subgoal_rate"], "mean_steps": col["mean_steps"],
            "mean_steps_ci95": col["mean_steps_ci95"],
            "episodes_with_collisions": col["episodes_with_collisions"],
            "seconds": round(time.perf_counter() - t0, 1), "episodes": col["episodes"]}
        lo, hi = col["success_ci95"]
        print(f"{name}: {col['success_rate']:.0f} % physical success [{lo:.0f}, {hi:.0f}], "
              f"{col['mean_steps']:.1f} steps ({time.perf_counter() - t0:.0f} s)", flush=True)
        write_report_files(args.out, "robustness", report, to_markdown(report))
    print(json.dumps({"json": str(path), "cells": len(report["cells"])}))


def to_markdown(report: dict) -> str:
    from sgdt.sim.noise import Robustness

    s = report["setting"]
    lines = ["# Robustness of the GCDT", "",
             f"`{s['checkpoint']}` on {s['episodes']} {s['task']} episodes"
             + (f" of {s['items']} items" if s["task"] == "sandwich" else "")
             + f" per cell ({s['split']} seeds {s['seeds'][0]}..{s['seeds'][1]}, the same in "
             "every cell), with the paper's return-to-go rules. Physical success: every item "
             "placed by the strict check (each sandwich item resting on the one below it, each "
             "grocery item in a slot) and no arm in collision, with its 95 % Wilson interval. "
             f"Goal: {GOAL:g} % or more in `{GOAL_CELL}`. Rerun: `.venv/bin/python "
             f"benchmarks/robustness.py --checkpoint {s['checkpoint']} --task {s['task']}"
             + (f" --items {s['items']}" if s["task"] == "sandwich" else "")
             + f" --seed {s['seeds'][0]} --episodes {s['episodes']} --cells "
             + ",".join(c for c in GRID if c in report["cells"]) + " --out DIR`.",
             "", "| cell | disturbances | physical success | placement alone | paper's metric "
             "| mean steps |", "|---|---|---|---|---|---|"]
    for name in GRID:
        c = report["cells"].get(name)
        if c is None:
            continue
        lo, hi = c["success_ci95"]
        goal = ""
        if name == GOAL_CELL:
            goal = " (goal met)" if c["success_rate"] >= GOAL else " (below the goal)"
        lines.append(f"| `{name}` | {Robustness(**c['robustness']).describe()} | "
                     f"{c['success_rate']:.1f} % [{lo:.1f}, {hi:.1f}]{goal} | "
                     f"{c['placement_success_rate']:.1f} % | {c['subgoal_rate']:.2f} % | "
                     f"{c['mean_steps']:.1f} ± {c['mean_steps_ci95']:.1f} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
