"""Does the GCDT use its return-to-go token? The shipped checkpoint on held-out sandwich episodes
with the token as the paper's inference-stage rules set it, held constant at α·L, and zeroed;
the same seeds in every column, so the columns compare episode by episode.

    .venv/bin/python benchmarks/rtg_ablation.py [--episodes 100] [--workers 1] [--out DIR]

Writes DIR/rtg-ablation.json and DIR/rtg-ablation.md (default benchmarks/results/gcdt/rtg-ablation).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MODES = ("rules", "constant", "zero")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=10000)
    ap.add_argument("--sizes", default="5,6,8")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--checkpoint", default=str(ROOT / "checkpoints" / "default"))
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/gcdt/rtg-ablation")
    args = ap.parse_args()

    from sgdt.eval.table2 import evaluate, mean_ci
    from sgdt.io import write_report_files

    start, rows = time.perf_counter(), []
    for items in [int(x) for x in args.sizes.split(",")]:
        cols = {}
        for mode in MODES:
            t0 = time.perf_counter()
            rep = evaluate([args.checkpoint], "sandwich", items, args.episodes, args.seed,
                           workers=args.workers, rtg=mode)
            cols[mode] = rep["columns"][0]
            print(f"{items} items, rtg {mode}: {cols[mode]['success_rate']:.0f} % physical "
                  f"success, {cols[mode]['mean_steps']:.1f} steps "
                  f"({time.perf_counter() - t0:.0f} s)", flush=True)
        base = cols["rules"]["episodes"]
        for mode in MODES:
            eps = cols[mode]["episodes"]
            diff, ddiff = mean_ci([e["steps"] - b["steps"] for e, b in zip(eps, base)])
            rows.append({"items": items, "rtg": mode,
                         "success_rate": cols[mode]["success_rate"],
                         "success_ci95": cols[mode]["success_ci95"],
                         "subgoal_rate": cols[mode]["subgoal_rate"],
                         "mean_steps": cols[mode]["mean_steps"],
                         "mean_steps_ci95": cols[mode]["mean_steps_ci95"],
                         "steps_minus_paper": diff, "steps_minus_paper_ci95": ddiff,
                         "outcome_differs": sum(e["success"] != b["success"]
                                                for e, b in zip(eps, base)),
                         "episodes": eps})
    shown = Path(args.checkpoint).resolve()
    shown = str(shown.relative_to(ROOT)) if shown.is_relative_to(ROOT) else str(shown)
    report = {"checkpoint": shown, "episodes": args.episodes,
              "seeds": [args.seed, args.seed + args.episodes - 1], "rows": rows,
              "seconds": round(time.perf_counter() - start, 1)}
    lines = ["# Return-to-go ablation", "",
             f"`{Path(args.checkpoint).name}` on {args.episodes} held-out sandwich episodes per "
             f"size (seeds {args.seed}..{args.seed + args.episodes - 1}, the same in every row). "
             "rtg: rules = α·L lowered by the paper's inference-stage rules; constant = α·L "
             "throughout; "
             "zero = 0 throughout. Steps vs paper: the mean per-episode difference in trajectory "
             "length against the paper's rules, 95 % interval. Written by "
             "`benchmarks/rtg_ablation.py` in " f"{report['seconds']:.0f} s.", "",
             "| items | rtg | physical success | paper's metric | mean steps | steps vs paper "
             "| outcome differs |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        lo, hi = r["success_ci95"]
        lines.append(f"| {r['items']} | {r['rtg']} | {r['success_rate']:.0f} % [{lo:.0f}, {hi:.0f}]"
                     f" | {r['subgoal_rate']:.2f} % | {r['mean_steps']:.1f} ± "
                     f"{r['mean_steps_ci95']:.1f} | {r['steps_minus_paper']:+.1f} ± "
                     f"{r['steps_minus_paper_ci95']:.1f} | {r['outcome_differs']} |")
    js, md = write_report_files(args.out, "rtg-ablation", report, "\n".join(lines) + "\n")
    print(json.dumps({"json": str(js), "md": str(md), "seconds": report["seconds"]}))


if __name__ == "__main__":
    main()
