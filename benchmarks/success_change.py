"""Which GCDT episodes the strict placement check judges otherwise than RoCo's contact check:
the shipped checkpoint's episodes, run as Table 2 runs them (sgdt.eval.table2.gcdt_episode),
each judged by both checks, and the ones they disagree on listed with the strict check's faults.

    .venv/bin/python benchmarks/success_change.py --task sandwich --items 8 --episodes 20 \
        --seed 20000 --out benchmarks/results/success-change-sandwich-8.json

Seeds from 20000 are validation episodes (training uses seeds below 10000, Table 2 10000 and
up). One process, one torch thread. Writes the JSON at --out and prints the counts.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = {"sandwich": ROOT / "checkpoints" / "default",
           "grocery": ROOT / "checkpoints" / "grocery"}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", choices=sorted(SHIPPED), default="sandwich")
    ap.add_argument("--checkpoint", type=Path, default=None,
                    help="checkpoint folder (default: the task's shipped one)")
    ap.add_argument("--items", type=int, default=5, help="sandwich size: 5, 6 or 8")
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--seed", type=int, default=20000, help="first seed (validation: 20000..)")
    ap.add_argument("--out", type=Path, required=True, help="the JSON to write")
    args = ap.parse_args()
    if args.episodes < 1:
        ap.error("--episodes must be at least 1")

    from sgdt.eval.table2 import Column, close_worker, gcdt_episode
    from sgdt.io import atomic_write_text
    from sgdt.parallel import Backend, Folder, run_jobs

    checkpoint = args.checkpoint or SHIPPED[args.task]
    items = args.items if args.task == "sandwich" else 6
    seeds = list(range(args.seed, args.seed + args.episodes))
    # Table 2's own column: the rules' return-to-go, no change, h 20, no disturbance, open loop
    shared = Column(Folder.of(checkpoint, with_files=False), args.task, items)
    start = time.perf_counter()
    try:
        runs = run_jobs(gcdt_episode, seeds, shared, Backend(workers=1))
    finally:
        close_worker()
    episodes = [{"seed": seed, "strict": bool(r["placement_success"]),
                 "contact": bool(r["contact_success"]), "success": bool(r["success"]),
                 "collisions": sum(r["collisions"].values()),
                 "subgoal_rate": float(r["subgoal_rate"]), "steps": int(r["steps"]),
                 "placement_faults": r["placement_faults"]}
                for seed, r in zip(seeds, runs)]
    changed = [e for e in episodes if e["strict"] != e["contact"]]
    contact_wins = sum(e["contact"] for e in episodes)
    strict_wins = sum(e["strict"] for e in episodes)
    # physical success as it was: the contact check and no collision
    before = sum(e["contact"] and not e["collisions"] for e in episodes)
    shown = checkpoint.resolve()
    shown = shown.relative_to(ROOT) if shown.is_relative_to(ROOT) else shown
    result = {"task": args.task, "items": items, "checkpoint": str(shown),
              "seeds": [seeds[0], seeds[-1]], "episodes": len(episodes),
              "placement": {"strict": strict_wins, "contact": contact_wins},
              "success": {"strict": sum(e["success"] for e in episodes), "contact": before},
              "changed": len(changed),
              "passed_contact_only": [e["seed"] for e in changed if e["contact"]],
              "passed_strict_only": [e["seed"] for e in changed if e["strict"]],
              "changed_episodes": changed, "all_episodes": episodes,
              "seconds": round(time.perf_counter() - start, 1), "machine": platform.machine()}
    atomic_write_text(args.out, json.dumps(result, indent=1) + "\n")
    print(f"{args.task}-{items}, seeds {seeds[0]}..{seeds[-1]}: placement strict "
          f"{strict_wins}/{len(episodes)}, contact {contact_wins}/{len(episodes)}; physical "
          f"success strict {result['success']['strict']}, contact {before}; "
          f"{len(changed)} episode(s) judged otherwise: "
          + (", ".join(f"{e['seed']} ({'; '.join(e['placement_faults'])})" for e in changed)
             or "none") + f"; {result['seconds']:.0f} s")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
