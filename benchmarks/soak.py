"""Soak: many plan_and_execute calls in one process on random problems, as a long-running
service would make them. Reports resident memory after the first call, after a warm-up of
20 calls (the baseline: models loaded, once-filled caches full) and at the end, failures, and
the time per call.

    .venv/bin/python benchmarks/soak.py [--calls 200] [--seed 30000] [--out FILE]

Writes benchmarks/results/soak.json by default. Goal: memory growth of a few MB at most after
the warm-up, no failure.
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FAMILIES = [("sandwich", 5), ("sandwich", 6), ("sandwich", 8), ("grocery", 6)]


def rss_mb() -> float:
    """Current resident set size (not the peak), from /proc."""
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * resource.getpagesize() / 2**20


WARMUP = 20
"""Calls before the memory baseline: every family has been planned and run a few times, so
the caches that fill once (unified-planning's expressions, the IK models) are full."""


def memory_summary(rss: list[float]) -> dict:
    """RSS after the first call and after the warm-up, at the end, the growth since the
    warm-up, and the slope over the second half in MB per 100 calls (a leak grows steadily)."""
    import numpy as np

    base = rss[min(WARMUP, len(rss)) - 1]
    tail = rss[len(rss) // 2:]
    slope = 100 * float(np.polyfit(range(len(tail)), tail, 1)[0]) if len(tail) > 2 else None
    return {"after_first_call": rss[0], f"after_call_{WARMUP}": base, "end": rss[-1],
            "peak": max(rss), "growth_since_warmup": round(rss[-1] - base, 1),
            "growth_since_first_call": round(rss[-1] - rss[0], 1),
            "slope_second_half_per_100_calls": None if slope is None else round(slope, 2)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=200)
    ap.add_argument("--seed", type=int, default=30000)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/soak.json")
    args = ap.parse_args()

    import numpy as np

    from sgdt.io import atomic_write_text
    from sgdt.pipeline import plan_and_execute
    from sgdt.symbolic.problems import generate

    rng = np.random.default_rng(args.seed)
    times, failures, sources, rss = [], [], {}, []
    baseline = None
    start = time.perf_counter()
    for k in range(args.calls):
        task, items = FAMILIES[int(rng.integers(len(FAMILIES)))]
        seed = args.seed + k
        change = int(rng.integers(0, 3)) if task == "sandwich" and items < 8 else 0
        spec = generate(task, seed=seed, **({"items": items, "change": change}
                                            if task == "sandwich" else {}))
        t0 = time.perf_counter()
        try:
            out = plan_and_execute(spec, seed=seed)
            if not out.success:
                failures.append({"call": k, "task": task, "items": items, "seed": seed,
                                 "why": f"episode failed ({out.subgoal_rate:.2f} of subgoals)"})
            sources[out.source] = sources.get(out.source, 0) + 1
        except Exception as exc:  # a soak records every failure and goes on
            failures.append({"call": k, "task": task, "items": items, "seed": seed,
                             "why": f"{type(exc).__name__}: {exc}"})
        times.append(time.perf_counter() - t0)
        rss.append(round(rss_mb(), 1))
        if k == 0:
            baseline = rss[-1]
        if (k + 1) % 20 == 0:
            print(f"{k + 1}/{args.calls} calls, {statistics.fmean(times):.2f} s per call, "
                  f"RSS {rss[-1]:.1f} MB (after call 1: {baseline:.1f} MB), "
                  f"{len(failures)} failure(s)", flush=True)
    report = {"calls": args.calls, "seed": args.seed, "failures": failures,
              "plan_sources": sources,
              "seconds_per_call": {"mean": round(statistics.fmean(times), 3),
                                   "median": round(statistics.median(times), 3),
                                   "max": round(max(times), 3)},
              "rss_mb": memory_summary(rss), "rss_trace_mb": rss,
              "wall_seconds": round(time.perf_counter() - start, 1)}
    atomic_write_text(args.out, json.dumps(report, indent=2) + "\n")
    print(json.dumps({k: v for k, v in report.items() if k != "rss_trace_mb"}, indent=2))


if __name__ == "__main__":
    main()
