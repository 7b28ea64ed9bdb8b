"""State decoding's choice: ``LLM.choose`` (a walk over the options' own tokens) against its
baseline, the choice grammar (llama.cpp masks the whole vocabulary at every token), on the
first states of fixed sorting problems with the shipped sorting adapter.

    .venv/bin/python benchmarks/bench_choice.py [--seed 20000] [--problems 3] [--out FILE.json]

For each problem: the applicable actions at the first few states of its canonical plan are
offered both ways; the benchmark prints the seconds per choice of each, their ratio, and
whether the two chose the same line. Validation seeds by default (the figures are speed, not
accuracy).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path


def states(pddl, plan, depth: int):
    """(lines so far, options) at the first ``depth`` states along ``plan``."""
    from sgdt.planner.spelling import spelling
    from sgdt.symbolic.plan import Step
    from sgdt.symbolic.validate import simulator

    spell = spelling(pddl)
    sim = simulator(pddl)
    state, lines, out = sim.get_initial_state(), [], []
    for step in list(plan)[:depth]:
        moves = {Step(a.name, tuple(str(p) for p in params)): (a, params)
                 for a, params in sim.get_applicable_actions(state)}
        out.append((list(lines), sorted(spell.write(s) for s in moves)))
        state = sim.apply(state, *moves[step])
        lines.append(spell.write(step))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=20000)
    parser.add_argument("--problems", type=int, default=3)
    parser.add_argument("--depth", type=int, default=4, help="states per problem")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()

    from machine import describe
    from sgdt.eval.table1 import problem_for
    from sgdt.planner.backend import load_llm
    from sgdt.planner.grammar import choice_grammar
    from sgdt.planner.prompts import planning_messages
    from sgdt.symbolic.problem import Problem
    from sgdt.symbolic.problems import canonical_plan

    rows = []
    for k in range(args.problems):
        spec = problem_for("sort", args.seed + k)
        pddl = Problem(spec).pddl
        llm = load_llm(None, default_adapter=spec.family.planner_adapter)
        system, first = planning_messages(pddl, None, None)
        prompt = llm.render(system, [first])
        for lines, options in states(pddl, canonical_plan(spec), args.depth):
            if len(options) < 2:
                continue
            text = prompt + "".join(line + "\n" for line in lines)
            llm.complete(text, max_tokens=1)  # the same cache for both: the text evaluated
            t = time.perf_counter()
            walked = llm.choose(text, options).text
            t_walk = time.perf_counter() - t
            llm.complete(text, max_tokens=1)
            t = time.perf_counter()
            masked = llm.complete(text, max_tokens=32, grammar=choice_grammar(options))
            t_grammar = time.perf_counter() - t
            rows.append({"seed": args.seed + k, "depth": len(lines), "options": len(options),
                         "choose_s": round(t_walk, 4), "grammar_s": round(t_grammar, 4),
                         "same": walked == masked.text.strip()})
    walk = statistics.median(r["choose_s"] for r in rows)
    grammar = statistics.median(r["grammar_s"] for r in rows)
    report = {"machine": describe(), "choices": len(rows), "median_choose_s": walk,
              "median_grammar_s": grammar, "ratio": round(grammar / walk, 1),
              "same": sum(r["same"] for r in rows), "rows": rows}
    print(f"{describe()}: {len(rows)} choices (sorting, seeds {args.seed}+, 2-17 options)")
    print(f"  choice grammar (baseline): {grammar:.3f} s a choice (median)")
    print(f"  LLM.choose:                {walk:.3f} s a choice, {grammar / walk:.1f}x sooner")
    print(f"  the same line: {report['same']} of {len(rows)}")
    if args.out:
        from sgdt.io import atomic_write_text

        atomic_write_text(args.out, json.dumps(report, indent=1) + "\n")


if __name__ == "__main__":
    main()
