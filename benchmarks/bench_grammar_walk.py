"""Greedy grammar decoding two ways on the same problems: the plan grammar applied by llama.cpp
(GBNF: every token of the 262k-word vocabulary checked against the grammar at each step) and
one ``LLM.choose`` a line over the lines the grammar allows (``Drafter._draft_lines``, the
default for greedy decoding). Both plan with the same model, adapter, prompt and replans; the
benchmark prints each plan's seconds both ways and whether every attempt's text is the same.

    .venv/bin/python benchmarks/bench_grammar_walk.py [--tasks sandwich-5,grocery] \
        [--seed 20000] [--problems 3] [--adapter default|none] [--max-replans 5] \
        [--threads N] [--out F.json]

Validation seeds by default: the figures are speed and agreement, not accuracy.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", default="sandwich-5,sandwich-8,grocery,grocery-guided,sort")
    parser.add_argument("--seed", type=int, default=20000)
    parser.add_argument("--problems", type=int, default=3)
    parser.add_argument("--adapter", default="default", help="default (the family's shipped "
                        "adapter) or none (the base model)")
    parser.add_argument("--max-replans", type=int, default=5)
    parser.add_argument("--threads", type=int, default=None, help="llama.cpp's threads "
                        "(default: the planner's own choice for this machine)")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()

    from machine import describe
    from sgdt.eval.table1 import guidance_for, problem_for
    from sgdt.io import atomic_write_text
    from sgdt.planner.backend import WithoutChoose, load_llm
    from sgdt.planner.loop import PlannerConfig, plan_with_llm
    from sgdt.symbolic.problem import Problem
    from sgdt.symbolic.solve import forget_solutions

    rows = []
    for task in [t.strip() for t in args.tasks.split(",") if t.strip()]:
        for seed in range(args.seed, args.seed + args.problems):
            spec = problem_for(task, seed)
            llm = load_llm(None, adapter=args.adapter, n_threads=args.threads,
                           default_adapter=spec.family.planner_adapter)
            config = PlannerConfig(decoding="grammar", adapter=args.adapter,
                                   max_replans=args.max_replans)
            guidance, _ = guidance_for(task, spec)
            if seed == args.seed:  # the task's shared prefix cached before either is timed
                plan_with_llm(Problem(spec).pddl, replace(config, max_replans=0), llm=llm,
                              guidance=guidance)
            runs = {}
            ways = [("gbnf", WithoutChoose(llm)), ("walk", llm)]
            for way, model in ways if seed % 2 == 0 else ways[::-1]:  # each first in turn
                forget_solutions()
                runs[way] = plan_with_llm(Problem(spec).pddl, config, llm=model,
                                          guidance=guidance)
            texts = {w: [a.text.strip() for a in r.attempts] for w, r in runs.items()}
            row = {"task": task, "seed": seed, "same": texts["gbnf"] == texts["walk"],
                   "attempts": {w: len(t) for w, t in texts.items()},
                   "source": {w: r.source for w, r in runs.items()},
                   "seconds": {w: round(r.seconds, 2) for w, r in runs.items()}}
            if not row["same"]:
                row["texts"] = texts
            rows.append(row)
            print(json.dumps({k: v for k, v in row.items() if k != "texts"}), flush=True)
    gbnf = [r["seconds"]["gbnf"] for r in rows]
    walk = [r["seconds"]["walk"] for r in rows]
    report = {"machine": describe(), "adapter": args.adapter, "seed": args.seed,
              "threads": args.threads,
              "max_replans": args.max_replans, "plans": len(rows),
              "same": sum(r["same"] for r in rows),
              "median_gbnf_s": statistics.median(gbnf), "median_walk_s": statistics.median(walk),
              "total_gbnf_s": round(sum(gbnf), 1), "total_walk_s": round(sum(walk), 1),
              "rows": rows}
    print(f"{report['same']}/{len(rows)} plans the same attempt for attempt; median "
          f"{report['median_gbnf_s']:.1f} s (GBNF) against {report['median_walk_s']:.1f} s "
          f"(walk); in all {report['total_gbnf_s']} s against {report['total_walk_s']} s")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(args.out, json.dumps(report, indent=1) + "\n")


if __name__ == "__main__":
    main()
