"""Collisions of the arms in expert episodes: what the scene records every physics
substep (an arm link overlapping the other arm, a fixture, or an item it does not hold, by more
than 1 mm), how often the constraint checker's collision rule had to change an action, and
what the rule costs per action.

    .venv/bin/python benchmarks/arm_contacts.py [--episodes 100] [--seed 10000]

Writes benchmarks/results/arm-contacts.json. Goal: the expert at 99 % physical success or
better (placement right and no collision) with zero collisions on 100 held-out episodes per
task; the collision check at 1 ms or less per action.
"""

from __future__ import annotations

import argparse
import collections
import json
import platform
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
from machine import cpu_model  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=10_000)
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/arm-contacts.json")
    parser.add_argument("--resolution", type=float, default=None,
                        help="collision_resolution (m) for the rule (default: the rule file's)")
    args = parser.parse_args()

    from sgdt.io import atomic_write_text
    from sgdt.sim.env import CollabEnv
    from sgdt.sim.expert import Expert

    rows = []
    for task, items in (("sandwich", 5), ("sandwich", 6), ("sandwich", 8), ("grocery", 6)):
        env = CollabEnv(task=task, items=items)
        if args.resolution is not None:
            env.rules.collision_resolution = args.resolution
        check = env._collision_check
        spent: list[float] = []

        def timed(target, check=check, spent=spent):
            t = time.perf_counter()
            out = check(target)
            spent.append(time.perf_counter() - t)
            return out

        env.checker.collision_check = timed
        start = time.perf_counter()
        success = placed = with_collisions = rule_steps = 0
        kinds: collections.Counter = collections.Counter()
        deepest: dict = {}
        failed = []
        for seed in range(args.seed, args.seed + args.episodes):
            env.reset(seed=seed)
            expert = Expert(env)
            while True:
                _, _, terminated, truncated, info = env.step(expert.act())
                rule_steps += any(c.startswith("collision") for c in info["constraints"])
                if terminated or truncated:
                    break
            report = env.report()
            success += report["success"]
            placed += report["placement_success"]
            with_collisions += any(report["collisions"].values())
            kinds.update(report["collisions"])
            for e in report["collision_events"]:
                where = f"{e['kind']}: {e['arm']}.{e['link']} / {e['other']}"
                deepest[where] = max(deepest.get(where, 0.0), e["depth"])
            if not report["success"]:
                failed.append(seed)
        seconds = time.perf_counter() - start
        env.close()
        first = spent[:1]
        steady = spent[1:] or first  # the first check also builds the coal model
        row = {"task": f"{task}-{items}", "episodes": args.episodes,
               "physical_success": success, "placement_success": placed,
               "episodes_with_collisions": with_collisions, "collisions": dict(kinds),
               "deepest_m_by_pair": deepest, "failed_seeds": failed,
               "steps_changed_by_collision_rule": rule_steps,
               "collision_check_ms": {"mean": round(1000 * statistics.fmean(steady), 3),
                                      "p95": round(1000 * sorted(steady)[int(0.95 * len(steady))],
                                                   3),
                                      "first": round(1000 * first[0], 1) if first else None},
               "seconds": round(seconds, 1)}
        rows.append(row)
        print(f"{task}-{items}: physical success {success}/{args.episodes} (placement "
              f"{placed}), episodes with collisions {with_collisions}, rule changed "
              f"{rule_steps} steps, check {row['collision_check_ms']['mean']:.3f} ms per action "
              f"(p95 {row['collision_check_ms']['p95']:.3f}), {seconds:.0f} s", flush=True)
    atomic_write_text(args.out, json.dumps({"held_out_seeds_from": args.seed,
                                            "machine": platform.machine(),
                                            "cpu": cpu_model(),
                                            "resolution": env.rules.collision_resolution,
                                            "rows": rows}, indent=1) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
