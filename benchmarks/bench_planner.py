"""LLM planner speed: plan time and tokens/s per decoding mode, and what llama.cpp's prompt
prefix cache saves on a replan.

    .venv/bin/python benchmarks/bench_planner.py [--model PATH.gguf] [--adapter A] [--problems 2]
        [--raw-only]

First the raw speed of the llama.cpp build (prompt prefill and generation tokens/s of the model,
no adapter, the figure to compare between builds) and the same with the adapter, then plan
times per decoding mode.
Baseline for the cache: the same replan prompt evaluated from an empty cache (llm.reset()).
"""

from __future__ import annotations

import argparse
import statistics
import time


def raw_rates(llm, prompt: str, gen_tokens: int) -> tuple[float, float]:
    """llama.cpp's prefill tokens/s of ``prompt`` from an empty cache and its generation
    tokens/s over ``gen_tokens`` tokens, each the median of 3: the machine's limits."""
    n = llm.count_tokens(prompt)
    prefill, gen = [], []
    for _ in range(3):
        llm.llama.reset()
        t = time.perf_counter()
        llm.complete(prompt, max_tokens=1)
        prefill.append(n / (time.perf_counter() - t))
        out = llm.complete("Count from one to one hundred in words: one, two,",
                           max_tokens=gen_tokens)
        gen.append(out.completion_tokens / out.seconds)
    return statistics.median(prefill), statistics.median(gen)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default=None)
    parser.add_argument("--adapter", default=None, help="default, none or a path")
    parser.add_argument("--problems", type=int, default=2)
    parser.add_argument("--raw-only", action="store_true", help="only the raw tokens/s")
    args = parser.parse_args()

    from sgdt.data import domain_path
    from sgdt.planner.backend import load_llm
    from sgdt.symbolic.pddl import parse_task
    from sgdt.planner.loop import PlannerConfig, plan_with_llm
    from sgdt.planner.prompts import planning_messages, replan_message
    from sgdt.symbolic.problems import generate
    from sgdt.symbolic.solve import forget_solutions

    spec = generate("sandwich", items=8, seed=0)
    task = parse_task(domain_path(spec.domain).read_text(), spec.to_pddl())
    system, first = planning_messages(task)

    raw = load_llm(args.model, adapter="none")
    prompt = raw.render(system, [first])
    prefill, gen = raw_rates(raw, prompt, gen_tokens=96)
    import llama_cpp

    print(f"raw speed of llama-cpp-python {llama_cpp.__version__} ({raw.name}): prefill "
          f"{prefill:.0f} tokens/s ({raw.count_tokens(prompt)}-token prompt), generation "
          f"{gen:.1f} tokens/s (median of 3)")
    # the same with the LoRA adapter applied (llama.cpp adds its low-rank products to every
    # adapted matrix at each token): what the adapter costs beside the limit above
    t0 = time.perf_counter()
    llm = load_llm(args.model, adapter=args.adapter)  # kept by load_llm for the plans below
    load_s = time.perf_counter() - t0
    t_prefill, t_gen = raw_rates(llm, prompt, gen_tokens=96)
    print(f"with the adapter ({llm.name}): prefill {t_prefill:.0f} tokens/s "
          f"({t_prefill / prefill:.2f} of the raw rate), generation {t_gen:.1f} tokens/s "
          f"({t_gen / gen:.2f})")
    if args.raw_only:
        return

    print(f"model {llm.name}: loaded in {load_s:.2f} s")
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
                forget_solutions()  # each mode pays for Fast Downward, as a new process does
                r = plan_with_llm(task, PlannerConfig(decoding=decoding, max_replans=1,
                                                      adapter=args.adapter), llm=llm)
                secs.append(r.seconds)
                tps.append(r.tokens_per_second)
                tries.append(len(r.attempts))
                sources.append(r.source)
            print(f"{decoding:<8} {name:<11} {statistics.fmean(secs):>9.1f} "
                  f"{statistics.fmean(tps):>9.1f} {statistics.fmean(tries):>9.1f} "
                  f"{','.join(sorted(set(sources))):>9}")


if __name__ == "__main__":
    main()
