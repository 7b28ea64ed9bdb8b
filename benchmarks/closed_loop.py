"""The closed loop under disturbances: physical success of the shipped GCDTs with the
execution monitor (replanning with Fast Downward from the perceived state) beside the open-loop
figure on the same episodes, per task family and disturbance.

    .venv/bin/python benchmarks/closed_loop.py [--episodes 30] [--seed 10000]
        [--cells sandwich-5:knock,grocery:drop,...] [--workers 1] [--out DIR]
        [--loops closed,open]

Each cell (family, disturbances, closed or open) is one call of ``sgdt.eval.table2.evaluate``
on test seeds seed..seed+E-1, written to DIR/cells/<cell>.json (default
benchmarks/results/closed-loop) and skipped when it is there with the same settings, so a
rerun resumes. ``none`` is the undisturbed cell: it counts the episodes the monitor replanned
in (a false alarm, unless the difference was real). Then DIR/closed-loop.json and .md:
success with its Wilson 95 % interval, execution replans, episodes ended as unreachable and
the median replan seconds.
The monitor's settings (look every 5 steps) were chosen on validation seeds (20000 and up).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

sys.path.insert(0, str(ROOT / "benchmarks"))
from machine import describe  # noqa: E402
from sgdt.io import atomic_write_text  # noqa: E402

OUT = ROOT / "benchmarks/results/closed-loop"
FAMILIES = {"sandwich-5": ("sandwich", 5), "sandwich-6": ("sandwich", 6),
            "sandwich-8": ("sandwich", 8), "grocery": ("grocery", 6)}
KINDS = ("none", "drop", "knock", "move", "remove", "knock+drop")
# family:disturbances[:pose noise in metres]; the noisy ones check perception under 5 mm
DEFAULT_CELLS = ([f"{f}:{k}" for f in FAMILIES for k in KINDS] + ["grocery:block"]
                 + [f"{f}:{k}:0.005" for f in ("sandwich-5", "grocery")
                    for k in ("none", "knock", "drop")])


def cell_name(family: str, kinds: str, closed: bool, noise: float) -> str:
    return (f"{family}-{kinds.replace('+', '-')}" + (f"-pose-{noise:g}" if noise else "")
            + f"-{'closed' if closed else 'open'}")


def run_cell(family: str, kinds: str, closed: bool, episodes: int, seed: int, workers: int,
             out: Path, noise: float = 0.0) -> dict:
    from sgdt.eval.table2 import evaluate
    from sgdt.parallel import Backend
    from sgdt.pipeline import default_checkpoint
    from sgdt.sim.noise import Robustness

    task, items = FAMILIES[family]
    checkpoint = str(default_checkpoint(task).relative_to(ROOT))
    path = out / "cells" / f"{cell_name(family, kinds, closed, noise)}.json"
    settings = {"family": family, "kinds": kinds, "closed": closed, "episodes": episodes,
                "seed": seed, "checkpoint": checkpoint, "pose_noise": noise}
    if path.is_file():
        done = json.loads(path.read_text())
        if done.get("settings") == settings:
            return done
    start = time.perf_counter()
    report = evaluate([checkpoint], task, items, episodes, seed,
                      backend=Backend(workers=workers),
                      disturb="" if kinds == "none" else kinds.replace("+", ","),
                      monitor=closed, robustness=Robustness(pose_noise=noise))
    report["settings"] = settings
    report["code"] = code_version()
    report["seconds"] = round(time.perf_counter() - start, 1)
    atomic_write_text(path, json.dumps(report, indent=1))
    return report


def code_version() -> str:
    """The commit the cell was measured at (``+`` if the tree had changes outside
    benchmarks/results, which this script's own summaries change between cells)."""
    import subprocess

    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, text=True,
                              capture_output=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--",
                                ".", ":!benchmarks/results"],
                               cwd=ROOT, text=True, capture_output=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head + ("+" if dirty else "")


def summary(report: dict) -> dict:
    from sgdt.eval.table2 import wilson

    column = report["columns"][0]
    rows = column["episodes"]
    n = len(rows)
    wins = sum(r["success"] for r in rows)
    p, lo, hi = wilson(wins, n)
    return {"episodes": n, "success": round(100 * p, 1),
            "success_ci95": [round(100 * lo, 1), round(100 * hi, 1)],
            "placement": round(100 * sum(r["placement_success"] for r in rows) / n, 1),
            "with_collisions": sum(any(r["collisions"].values()) for r in rows),
            # episodes where a dropped item bounced off the still hand that lost it, which is
            # not a collision (sgdt.sim.scene.Scene._clear_of_dropped; not recorded before)
            "drop_bounces": sum(bool(r.get("drop_bounce_substeps")) for r in rows),
            "disturbed": sum(bool(r["disturbances"]) for r in rows),
            "execution_replans": sum(r["execution_replans"] or 0 for r in rows),
            # undisturbed episodes the monitor replanned in: without pose noise every
            # difference it acts on is real (a tall grocery item toppled in its slot)
            "undisturbed_replanned": sum(bool(r["execution_replans"]) for r in rows
                                         if not r["disturbances"]),
            "stopped": sum(bool(r["stopped"]) for r in rows),
            "code": report.get("code", "<= f77f1fc"),
            # control steps (0.1 s) from the last disturbance to the end of a stopped episode
            "stopped_within_steps": max((r["steps"] - r["disturbances"][-1]["step"]
                                         for r in rows if r["stopped"] and r["disturbances"]),
                                        default=None),
            "median_replan_seconds": column.get("median_replan_seconds"),
            "mean_steps": round(column["mean_steps"], 1)}


def _rate(o: dict) -> str:
    if o["success"] is None:
        return "not run"
    return f"{o['success']:.0f} % [{o['success_ci95'][0]:.0f}, {o['success_ci95'][1]:.0f}]"


def to_markdown(table: dict, args) -> str:
    lines = ["# The closed loop under disturbances", "",
             f"Shipped GCDTs (checkpoints/default for sandwiches, checkpoints/grocery), "
             f"{args.episodes} test episodes per cell (seeds {args.seed}.."
             f"{args.seed + args.episodes - 1}, content-disjoint from training), each "
             "disturbance once per episode at a random step (sgdt.sim.disturb). Closed: the "
             "execution monitor watches and replans with Fast Downward from the perceived "
             "state (no pose noise unless the row names it); open: the plan runs as planned. "
             "Success: the strict placement check and no collision; Wilson 95 % intervals. "
             "Undisturbed replanned: undisturbed episodes with an execution replan; without "
             "pose noise perception is exact, so each is a real deviation (a tall grocery "
             "item toppled as it was put down), not a false alarm. `remove` (and grocery "
             "`block`: six items, six slots) make the goal unreachable: the figure there is "
             "the share of episodes the monitor ended with that reason. A dropped item that "
             "bounces off the still hand that lost it is not a collision (docs/simulator.md); "
             "the cells measured since that rule (2026-12-23) say in how many episodes it "
             "happened (\"drop bounces uncounted\"); before it, such a bounce failed the "
             "episode.", "",
             f"Rerun: `python benchmarks/closed_loop.py --episodes {args.episodes} --seed "
             f"{args.seed}`. Measured on {describe()}.", "",
             "| family | disturbance | closed: success | open: success | closed: placement, "
             "collisions | execution replans | undisturbed replanned | ended unreachable | median "
             "replan s | steps closed / open | commit closed / open |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for key, cell in table.items():
        c, o = cell.get("closed"), cell.get("open")
        if c is None:
            continue
        o = o or {"success": None, "mean_steps": "not run", "code": "-"}
        family, kinds, *noise = key.split(":")
        if noise:
            kinds += f", pose noise {1000 * float(noise[0]):g} mm"
        lines.append(
            f"| {family} | {kinds} | {c['success']:.0f} % [{c['success_ci95'][0]:.0f}, "
            f"{c['success_ci95'][1]:.0f}] | " + _rate(o)
            + f" | {c['placement']:.0f} %, {c['with_collisions']}"
            + (f" ({c['drop_bounces']} drop bounces uncounted)" if c.get("drop_bounces") else "")
            + " | "
            f"{c['execution_replans']} | {c['undisturbed_replanned']} | {c['stopped']}"
            + (f" (within {c['stopped_within_steps'] / 10:g} s)" if c.get("stopped_within_steps")
               is not None else "") + " | "
            f"{'-' if c['median_replan_seconds'] is None else c['median_replan_seconds']} | "
            f"{c['mean_steps']} / {o['mean_steps']} | {c['code']} / {o['code']} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=30)
    parser.add_argument("--seed", type=int, default=10000)
    parser.add_argument("--cells", default=",".join(DEFAULT_CELLS))
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--out", type=Path, default=OUT)
    parser.add_argument("--loops", default="closed,open",
                        help="which of closed and open to run (comma-separated)")
    args = parser.parse_args()
    loops = [loop.strip() for loop in args.loops.split(",") if loop.strip()]
    if not loops or set(loops) - {"closed", "open"}:
        parser.error(f"--loops takes closed, open or both, not {args.loops!r}")

    cells = [c.strip() for c in args.cells.split(",") if c.strip()]
    for cell in cells:  # every cell's form checked before the first one runs
        parts = cell.split(":")
        if len(parts) not in (2, 3) or parts[0] not in FAMILIES:
            parser.error(f"a cell is FAMILY:KINDS[:POSE_NOISE] (FAMILY one of "
                         f"{', '.join(FAMILIES)}), not {cell!r}")
    for cell in cells:
        family, kinds, *noise = cell.split(":")
        for closed in [loop == "closed" for loop in loops]:
            report = run_cell(family, kinds, closed, args.episodes, args.seed, args.workers,
                              args.out, float(noise[0]) if noise else 0.0)
            print(cell, "closed" if closed else "open", summary(report), flush=True)
            write_summary(args)


def write_summary(args) -> None:
    """closed-loop.json and .md from every cell on disk measured with these episodes (so
    several runs over parts of the cells, one after another or side by side, add up)."""
    table: dict = {}
    for cell in DEFAULT_CELLS + [c for c in args.cells.split(",") if c not in DEFAULT_CELLS]:
        family, kinds, *noise = cell.split(":")
        for closed in (True, False):
            path = args.out / "cells" / (cell_name(family, kinds, closed,
                                                   float(noise[0]) if noise else 0.0) + ".json")
            if not path.is_file():
                continue
            report = json.loads(path.read_text())
            if (report["settings"]["episodes"], report["settings"]["seed"]) != (args.episodes,
                                                                               args.seed):
                continue
            table.setdefault(cell, {})["closed" if closed else "open"] = summary(report)
    atomic_write_text(args.out / "closed-loop.json", json.dumps(
        {"episodes": args.episodes, "seed": args.seed, "cells": table}, indent=1))
    atomic_write_text(args.out / "closed-loop.md", to_markdown(table, args))


if __name__ == "__main__":
    main()
