"""LLM planner speed: plan time and tokens/s per decoding mode, and what llama.cpp's prompt
prefix cache saves on a replan.

    .venv/bin/python benchmarks/bench_planner.py [--model PATH.gguf] [--problems 2]

Baseline for the cache: the same replan prompt evaluated from an empty cache (llm.reset()).
"""

from __future__ import annotations

import argparse
import statistics
import time


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default=None)
    parser.add_argument("--problems", type=int, default=2)
    args = parser.parse_args()

    from sgdt.data import domain_path
    from sgdt.llm.backend import load_llm
    from sgdt.pddl import parse_task
    from sgdt.planner import PlannerConfig, plan_with_llm
    from sgdt.prompts import planning_messages, replan_message
    from sgdt.problems import generate

    t0 = time.perf_counter()
    llm = load_llm(args.model)
    print(f"model {llm.name}: loaded in {time.perf_counter() - t0:.2f} s")
    spec = generate("sandwich", items=8, seed=0)
    task = parse_task(domain_path(spec.domain).read_text(), spec.to_pddl())

    system, first = planning_messages(task)
    base = llm.render(system, [first])
    llm.complete(base, max_tokens=1)
    draft = "PICK dave bread_slice1\nPUT dave bread_slice1 cutting_board"
    replan = llm.render(system, [first, draft, replan_message("step 3 is not applicable")])
    t = time.perf_counter()
    llm.complete(replan, max_tokens=1)
    warm = time.perf_counter() - t
    llm.llama.reset()
    t = time.perf_counter()
    llm.complete(replan, max_tokens=1)
    cold = time.perf_counter() - t
    print(f"replan prompt ({llm.count_tokens(replan)} tokens): {warm:.2f} s with the prefix "
          f"cache, {cold:.2f} s from an empty cache ({cold / warm:.1f} x)")

    print(f"\n{'decoding':<8} {'task':<11} {'s / plan':>9} {'tokens/s':>9} {'attempts':>9} "
          f"{'source':>9}")
    for decoding in ("free", "grammar", "state"):
        for name, kwargs in (("sandwich-8", {"items": 8}), ("grocery", {})):
            secs, tps, tries, sources = [], [], [], []
            for k in range(args.problems):
                spec = generate(name.split("-")[0], seed=100 + k, **kwargs)
                task = parse_task(domain_path(spec.domain).read_text(), spec.to_pddl())
                r = plan_with_llm(task, PlannerConfig(decoding=decoding, max_replans=1), llm=llm)
                secs.append(r.seconds)
                tps.append(r.tokens_per_second)
                tries.append(len(r.attempts))
                sources.append(r.source)
            print(f"{decoding:<8} {name:<11} {statistics.fmean(secs):>9.1f} "
                  f"{statistics.fmean(tps):>9.1f} {statistics.fmean(tries):>9.1f} "
                  f"{','.join(sorted(set(sources))):>9}")


if __name__ == "__main__":
    main()
