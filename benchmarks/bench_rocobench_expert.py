"""The scripted expert in RoCoBench's own MuJoCo scenes (issue 31): success by RoCo's check,
collisions as sgdt.sim.rocobench_expert counts them, and what an episode costs against
MuJoCo's raw physics.

    python benchmarks/bench_rocobench_expert.py --seed 20000 --episodes 10   # validation
    python benchmarks/bench_rocobench_expert.py --seed 10000 --episodes 20   # test: report
    python benchmarks/bench_rocobench_expert.py --cells sort-roco,sort-any --seed 20000 ...

Cube sorting's cells (three arms, handovers) are kept in expert-sort-<split>.json beside them;
with ``--parallel`` (sorting only) the expert runs steps of different arms at once where the
plan's schedule allows, kept in expert-sort-parallel-<split>.json, and the report sets each
episode's control steps beside the same seed's one-step-at-a-time episode (the ratio is the
makespan's: the issue's goal is 0.75 or less) and the plan's rounds beside its length.

Writes benchmarks/results/rocobench/expert-<split>.json and .md (each episode is kept, so an
interrupted run resumes where it stopped). The expert's settings were chosen on validation
seeds (20000 and above); the test seeds report (a first test run exposed the Panda's fingers
carrying the bread away; the fix was checked on validation before the test seeds ran again:
benchmarks/results/rocobench/expert-*-v1-open-gripper). ``--rocobench DIR`` (or $SGDT_ROCOBENCH;
default ../shared/rocobench beside the checkout) names the RoCo checkout.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
# cell name -> (task, generator options)
CELLS = {"sandwich-5": ("sandwich", {"items": 5}), "sandwich-6": ("sandwich", {"items": 6}),
         "sandwich-8": ("sandwich", {"items": 8}), "grocery-6": ("grocery", {}),
         "sort-roco": ("sort", {"layout": "roco"}), "sort-any": ("sort", {"layout": "any"})}
TWO_ARM = "sandwich-5,sandwich-6,sandwich-8,grocery-6"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=10000, help="first seed (10000 test, 20000 "
                    "validation)")
    ap.add_argument("--episodes", type=int, default=20, help="episodes per cell")
    ap.add_argument("--rocobench", default=os.environ.get(
        "SGDT_ROCOBENCH", str(ROOT.parent / "shared" / "rocobench")))
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "rocobench")
    ap.add_argument("--cells", default=TWO_ARM, help=f"comma-separated: {', '.join(CELLS)}")
    ap.add_argument("--parallel", action="store_true", help="steps of different arms at once "
                    "(sorting's cells only)")
    ap.add_argument("--waypoints", action="store_true", help="sgdt's waypoint expert through "
                    "the env (CollabEnv(sim='rocobench'), the GCDT's way) instead of "
                    "RoCoBench's own expert (sorting's and sandwich making's cells, one step "
                    "at a time)")
    args = ap.parse_args()
    cells = [c.strip() for c in args.cells.split(",") if c.strip()]
    unknown = [c for c in cells if c not in CELLS]
    if unknown:
        sys.exit(f"unknown cell {unknown[0]!r}; known: {', '.join(CELLS)}")

    from machine import describe
    from sgdt.eval.table2 import wilson
    from sgdt.io import atomic_write_text
    from sgdt.sim.rocobench_expert import run_expert
    from sgdt.symbolic.problems import generate
    from sgdt.symbolic.splits import split_of

    split = split_of(args.seed)
    sorting = all(CELLS[c][0] == "sort" for c in cells)
    if not sorting and any(CELLS[c][0] == "sort" for c in cells):
        sys.exit("run the sorting cells apart from the two-arm ones (they keep their own file)")
    if args.parallel and not sorting:
        sys.exit("--parallel runs the sorting cells only")
    if args.waypoints and (args.parallel or any(CELLS[c][0] == "grocery" for c in cells)):
        sys.exit("--waypoints runs the sorting and sandwich cells, one step at a time (the env "
                 "does not run grocery packing on RoCoBench's scene yet)")
    path = args.out / (f"expert-sort-{split}.json" if sorting else f"expert-{split}.json")
    sequential = json.loads(path.read_text()).get("episodes", {}) if args.parallel \
        and path.is_file() else {}
    if args.parallel:
        path = args.out / f"expert-sort-parallel-{split}.json"
    if args.waypoints:
        path = args.out / (f"env-sort-{split}.json" if sorting else f"env-{split}.json")
    record = json.loads(path.read_text()) if path.is_file() else {}
    if record.get("first_seed", args.seed) != args.seed:
        sys.exit(f"{path} holds a run from seed {record['first_seed']}; move it away first")
    record.update(first_seed=args.seed, split=split, machine=describe())
    runs = record.setdefault("episodes", {})
    for cell in cells:
        task, options = CELLS[cell]
        for seed in range(args.seed, args.seed + args.episodes):
            key = f"{cell}-{seed}"
            if key in runs:
                continue
            spec = generate(task, seed=seed, **options)
            # (with --parallel the episode also gives the plan's length and rounds)
            runs[key] = (env_episode(spec, args.rocobench) if args.waypoints else run_expert(
                spec, rocobench=args.rocobench, parallel=args.parallel).to_dict())
            print(key, runs[key], flush=True)
            atomic_write_text(path, json.dumps(record, indent=1) + "\n")
    lines = [(f"# sgdt's waypoint expert through the env in RoCoBench's MuJoCo scene ({split} "
              f"seeds from {args.seed})" if args.waypoints else
              f"# The scripted expert in RoCoBench's MuJoCo scenes ({split} seeds from "
              f"{args.seed})"), "",
             f"Machine: {describe()}. Rerun: `python benchmarks/bench_rocobench_expert.py "
             f"--seed {args.seed} --episodes {args.episodes}"
             + (f" --cells {args.cells}" if args.cells != TWO_ARM else "")
             + (" --parallel`." if args.parallel else " --waypoints`." if args.waypoints
                else "`."), "",
             "Success by RoCo's check (contacts: the recipe's chain on the board; every item "
             "touching the bin's inside or within 6 cm of its centre; every cube touching its "
             "target panel or within 10 cm of its middle); a collision: an arm "
             "touching the other arm, the table (but for the parts RoCo lets touch it), the "
             "bin, or an item it is not handling, looked for every 10 ms. Seconds per episode: the "
             "whole episode after its layout, and MuJoCo's mj_step alone in it (the rest: IK, "
             "contact checks); the ratio is the first over the second.",
             "", "| cell | success [95 % CI] | episodes with a collision | mean control steps "
             "| s / episode | of which mj_step | ratio |"
             + (" steps / one at a time (same seeds) | rounds / plan length |"
                if args.parallel else ""),
             "|---|---|---|---|---|---|---|" + ("---|---|" if args.parallel else "")]
    if args.parallel:
        lines[-2:-2] = ["With --parallel: steps of different arms run at once where the plan's "
                      "schedule (sgdt validate --rounds) allows; the step ratio is the mean of "
                      "this episode's control steps over the same seed's episode with one step "
                      "at a time (expert-sort-<split>.json), over the seeds both have.", ""]
    summary = {}
    asked = {f"{cell}-{seed}" for cell in cells
             for seed in range(args.seed, args.seed + args.episodes)}
    for cell in cells:
        of_cell = {k: r for k, r in runs.items() if k in asked and k.rsplit("-", 1)[0] == cell}
        rows = list(of_cell.values())
        if not rows:
            continue
        n, ok = len(rows), sum(r["success"] for r in rows)
        rate, lo, hi = wilson(ok, n)
        seconds = sum(r["seconds"] for r in rows) / n
        physics = sum(r["physics_seconds"] for r in rows) / n
        summary[cell] = {"episodes": n, "success": ok, "ci95": [lo, hi],
                         "with_collisions": sum(bool(r["collisions"]) for r in rows),
                         "failed": {k: r["failed"] for k, r in of_cell.items()
                                    if not r["success"]},
                         "seconds": seconds, "physics_seconds": physics}
        lines.append(f"| {cell} | {ok}/{n} = {rate:.0%} [{lo:.0%}, {hi:.0%}] | "
                     f"{summary[cell]['with_collisions']} | "
                     f"{sum(r['steps'] for r in rows) / n:.0f} | {seconds:.1f} | "
                     f"{physics:.1f} | {seconds / physics:.2f} |" + (parallel_cells(
                         of_cell, sequential, summary[cell]) if args.parallel else ""))
    failed = [f"- {k}: {r['failed'] or 'no single step failed'}"
              + (f" (collisions: {r['collisions']})" if r["collisions"] else "")
              for k, r in runs.items() if k in asked and not r["success"]]
    lines += ["", "Failed episodes (the first step whose item did not end where it was put):",
              *(failed or ["- none"]), ""]
    record["summary"] = summary
    atomic_write_text(path, json.dumps(record, indent=1) + "\n")
    atomic_write_text(path.with_suffix(".md"), "\n".join(lines))
    print("\n".join(lines))


def env_episode(spec, rocobench: str) -> dict:
    """One episode of sgdt's waypoint expert (sgdt.sim.expert) through CollabEnv on
    RoCoBench's scene, in the form of RoCoEpisode.to_dict()."""
    from sgdt.sim.env import CollabEnv
    from sgdt.sim.expert import run_episode

    env = CollabEnv(task=spec.task, problem=spec, sim="rocobench", rocobench=rocobench)
    try:
        report = run_episode(env)
    finally:
        env.close()
    pairs: dict[str, int] = {}
    for event in report["collision_events"]:
        pair = f"{event['arm']}/{event['other']}"
        pairs[pair] = pairs.get(pair, 0) + 1
    undone = [o["subgoal"] for o in report["outcomes"] if not o["completed"]]
    return {"success": report["success"], "steps": report["steps"], "collisions": pairs,
            "seconds": round(report["seconds"], 3),
            "physics_seconds": report["physics_seconds"],
            "failed": "; ".join(report["placement_faults"])
            + (f" (first step not completed: {undone[0]})" if undone else "")}


def parallel_cells(of_cell: dict, sequential: dict, summary: dict) -> str:
    """The two parallel columns of a cell's row (and their figures into ``summary``)."""
    both = [k for k in of_cell if k in sequential]
    steps = {k: of_cell[k]["steps"] / sequential[k]["steps"] for k in both}
    # the plans with independent steps: their schedule has fewer rounds than steps
    overlap = [s for k, s in steps.items() if of_cell[k]["rounds"] < of_cell[k]["length"]]
    rounds = [r["rounds"] / r["length"] for r in of_cell.values()]
    mean = lambda xs: sum(xs) / len(xs) if xs else None  # noqa: E731
    summary.update(step_ratio=mean(list(steps.values())), paired=len(both),
                   step_ratio_max=max(steps.values(), default=None),
                   step_ratio_overlapping=mean(overlap), overlapping=len(overlap),
                   round_ratio=mean(rounds))
    if not both:
        return " no one-at-a-time run of these seeds |" + f" {summary['round_ratio']:.2f} |"
    text = (f" {summary['step_ratio']:.3f} (worst {summary['step_ratio_max']:.2f}; "
            f"{len(both)} seeds; " + (f"{mean(overlap):.3f} on the {len(overlap)} plans with "
                                      "steps that can overlap) |" if overlap
                                      else "no plan with steps that can overlap) |"))
    return text + f" {summary['round_ratio']:.2f} |"


if __name__ == "__main__":
    main()
