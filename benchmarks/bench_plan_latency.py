"""Plan latency of the LLM planner in process, each part beside its limit on this machine.

    .venv/bin/python benchmarks/bench_plan_latency.py [--task sandwich-8] [--problems 20]
        [--out benchmarks/results/planner/latency]

Held-out test problems (seeds from 10000, Table 1's generator), the shipped adapter, free
decoding: each problem planned twice, with speculative decoding from Fast Downward's plan
(PlannerConfig.speculative, off by default) and without, and the two plans compared token for
token. Also printed: llama.cpp's raw prefill and generation rates here (the limits), Fast
Downward alone, the prompt's tokens beyond the cached shared prefix, and the prefill of those
tokens alone. The goal (issue 35): median 5 s or less for 8 items, plans identical.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_planner import raw_rates  # noqa: E402
from machine import cpu_model  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="sandwich-8")
    parser.add_argument("--problems", type=int, default=20)
    parser.add_argument("--out", default="benchmarks/results/planner/latency")
    args = parser.parse_args()

    import llama_cpp

    from sgdt.data import domain_path
    from sgdt.eval.table1 import problem_for
    from sgdt.io import atomic_write_text
    from sgdt.planner.backend import default_threads, load_llm
    from sgdt.planner.loop import PlannerConfig, _warm_shared_prefix, plan_with_llm
    from sgdt.planner.prompts import planning_messages
    from sgdt.symbolic.pddl import parse_task
    from sgdt.symbolic.solve import forget_solutions, solve

    t = time.perf_counter()
    llm = load_llm()
    load_s = time.perf_counter() - t
    rows = []
    for k in range(args.problems):
        spec = problem_for(args.task, 10000 + k)
        task = parse_task(domain_path(spec.domain).read_text(), spec.to_pddl())
        t = time.perf_counter()
        solve(task, "fast-downward-opt", 60)
        fd_s = time.perf_counter() - t
        system, first = planning_messages(task)
        prompt = llm.render(system, [first])
        _warm_shared_prefix(llm, prompt, task)
        cached = llm.llama.n_tokens
        t = time.perf_counter()
        llm.complete(prompt, max_tokens=1)
        prefill_s = time.perf_counter() - t
        row = {"problem": spec.name, "fd_s": fd_s, "prompt_tokens": llm.count_tokens(prompt),
               "cached_tokens": cached, "prefill_s": prefill_s}
        for name, speculative in (("plain", False), ("speculative", True)):
            before = (llm.draft.proposed, llm.draft.calls) if llm.draft else (0, 0)
            forget_solutions()  # a cold plan: Fast Downward runs inside it, as in a new process
            r = plan_with_llm(task, PlannerConfig(speculative=speculative), llm=llm)
            a = r.attempts[0]
            row[name] = {"seconds": r.seconds, "first_attempt_s": a.seconds,
                         "completion_tokens": a.completion_tokens, "source": r.source,
                         "replans": r.replans, "plan": r.plan.verbs(),
                         "texts": [x.text for x in r.attempts]}
            if llm.draft is not None:
                row[name]["drafted_tokens"] = llm.draft.proposed - before[0]
                row[name]["verify_calls"] = llm.draft.calls - before[1]
        row["identical"] = row["plain"]["texts"] == row["speculative"]["texts"]
        rows.append(row)
        print(f"{spec.name}: FD {fd_s:.2f} s, prefill {prefill_s:.2f} s "
              f"({row['prompt_tokens'] - cached} tokens), plan {row['plain']['seconds']:.2f} s "
              f"-> {row['speculative']['seconds']:.2f} s speculative, identical "
              f"{row['identical']}", flush=True)

    system, first = planning_messages(task)
    raw = load_llm(adapter="none")
    prefill_rate, gen_rate = raw_rates(raw, raw.render(system, [first]), gen_tokens=64)

    def med(key, sub=None):
        return statistics.median(r[sub][key] if sub else r[key] for r in rows)

    summary = {
        "machine": {"cpu": cpu_model(), "threads": default_threads(),
                    "llama_cpp_python": llama_cpp.__version__},
        "task": args.task, "problems": len(rows), "split": "test (seeds from 10000)",
        "model_load_s": load_s,
        "raw_prefill_tokens_per_s": prefill_rate, "raw_generation_tokens_per_s": gen_rate,
        "median_fd_s": med("fd_s"), "median_prefill_s": med("prefill_s"),
        "median_uncached_prompt_tokens": statistics.median(
            r["prompt_tokens"] - r["cached_tokens"] for r in rows),
        "median_plain_s": med("seconds", "plain"),
        "median_speculative_s": med("seconds", "speculative"),
        "all_identical": all(r["identical"] for r in rows),
        "goal_s": 5.0, "rows": rows,
        "command": f"python benchmarks/bench_plan_latency.py --task {args.task} "
                   f"--problems {args.problems}",
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out.with_suffix(".json"), json.dumps(summary, indent=1) + "\n")
    s = summary
    lines = [
        f"# Plan latency, {args.task}, {len(rows)} held-out test problems",
        "",
        f"Machine: {s['machine']['cpu']}, {s['machine']['threads']} threads, llama-cpp-python "
        f"{s['machine']['llama_cpp_python']}. Rerun: `{s['command']}`.",
        "",
        "| part | median | limit on this machine |",
        "|---|---|---|",
        f"| Fast Downward (optimum, yardstick and draft) | {s['median_fd_s']:.2f} s | |",
        f"| prefill of {s['median_uncached_prompt_tokens']:.0f} uncached prompt tokens | "
        f"{s['median_prefill_s']:.2f} s | raw prefill {prefill_rate:.0f} tokens/s (no adapter) |",
        f"| whole plan, plain greedy | {s['median_plain_s']:.2f} s | raw generation "
        f"{gen_rate:.1f} tokens/s |",
        f"| whole plan, speculative from FD's plan | {s['median_speculative_s']:.2f} s | "
        f"goal {s['goal_s']:.0f} s |",
        "",
        f"Plans identical with and without speculative decoding: "
        f"{sum(r['identical'] for r in rows)}/{len(rows)}"
        + ("." if s["all_identical"] else
           f"; differ: {', '.join(r['problem'] for r in rows if not r['identical'])} "
           "(llama.cpp's batched evaluation of drafted tokens rounds differently from "
           "one-token steps, and flips a near tie)."),
    ]
    atomic_write_text(out.with_suffix(".md"), "\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
