"""How much of state decoding's accuracy is the decoding's own: Table 1's state-decoding cells
with the model replaced by a uniform random choice among the applicable actions (the same
depth-first search, closed states, backtracking and replans; seeded).

    .venv/bin/python benchmarks/state_random_baseline.py [--seed 10000] [--problems 20] \
        [--choosers 5] [--out benchmarks/results/planner/state-random-baseline]

Where a random chooser reaches the optimum as often as the model does, state decoding, not the
model, is what makes the plans right (every applicable step leads to the goal in the fewest
steps); where it falls short, the model's choice carries the figure. Each chooser seed plans
every problem; the figures pool the seeds' plans (problems x choosers), with Wilson 95 %
intervals. Test problems by default, as Table 1's own cells: nothing is chosen on them.
"""

from __future__ import annotations

import argparse
import json
import random
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

TASKS = ("sandwich-5", "sandwich-6", "sandwich-8", "grocery", "sandwich-changed",
         "grocery-guided", "sort", "sort-roco", "sort-far")


class RandomChooser:
    """A stand-in for the model in state decoding: ``choose`` picks one of the options
    uniformly at random (seeded); nothing is generated."""

    name = "uniform random choice"
    adapter = None

    def __init__(self, seed: int):
        self.rng = random.Random(seed)

    def render(self, system: str, turns: list[str], answer_prefix: str = "PLAN:\n") -> str:
        return system + "\n" + "\n".join(turns) + "\n" + answer_prefix

    def choose(self, prompt: str, options: list[str], end: bool = False):
        from sgdt.planner.backend import Completion

        return Completion(self.rng.choice(options), 0, 0, 0.0)

    def complete(self, prompt: str, **kwargs):
        raise RuntimeError("state decoding with a greedy chooser never generates text")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=10000)
    parser.add_argument("--problems", type=int, default=20)
    parser.add_argument("--choosers", type=int, default=5, help="chooser seeds per problem")
    parser.add_argument("--max-replans", type=int, default=5)
    parser.add_argument("--tasks", default=",".join(TASKS))
    parser.add_argument("--out", type=Path, default=None, help="folder for the .json and .md")
    args = parser.parse_args()

    from machine import describe
    from sgdt.eval.table1 import guidance_for, problem_for
    from sgdt.eval.table2 import wilson
    from sgdt.io import atomic_write_text
    from sgdt.planner.loop import PlannerConfig, plan_with_llm
    from sgdt.symbolic.problem import Problem
    from sgdt.symbolic.splits import split_of

    config = PlannerConfig(decoding="state", max_replans=args.max_replans)
    rows = []
    for task in [t.strip() for t in args.tasks.split(",") if t.strip()]:
        plans = first = within = 0
        for seed in range(args.seed, args.seed + args.problems):
            spec = problem_for(task, seed)
            guidance, line = guidance_for(task, spec)
            pddl = Problem(spec).pddl
            for chooser in range(args.choosers):
                result = plan_with_llm(pddl, config, llm=RandomChooser(chooser),
                                       guidance=guidance)
                followed = line is None or line in result.plan.verbs()
                plans += 1
                first += result.first_attempt_correct and followed
                within += result.source == "llm" and followed
        row = {"task": task, "plans": plans, "problems": args.problems,
               "choosers": args.choosers, "first_attempt": first, "within_replans": within}
        for key in ("first_attempt", "within_replans"):
            rate, lo, hi = wilson(row[key], plans)
            row[key + "_rate"] = [round(100 * rate, 1), round(100 * lo, 1), round(100 * hi, 1)]
        rows.append(row)
        print(json.dumps(row), flush=True)
    split = split_of(args.seed)
    report = {"machine": describe(), "split": split, "seed": args.seed,
              "problems": args.problems, "choosers": args.choosers,
              "max_replans": args.max_replans, "rows": rows}
    lines = [f"# State decoding with a random chooser ({split} problems from seed {args.seed})",
             "", f"Machine: {describe()}. Rerun: `python benchmarks/state_random_baseline.py "
             f"--seed {args.seed} --problems {args.problems} --choosers {args.choosers}`.", "",
             "The model replaced by a uniform random choice among the applicable actions, "
             "the same search and replans; valid and optimal plans (in grocery-guided, also "
             "following the guidance), over problems x chooser seeds, Wilson 95 %.", "",
             "| task | plans | first attempt | within the replans |", "|---|---|---|---|"]
    for r in rows:
        f, w = r["first_attempt_rate"], r["within_replans_rate"]
        lines.append(f"| {r['task']} | {r['plans']} | {f[0]} % [{f[1]}, {f[2]}] | "
                     f"{w[0]} % [{w[1]}, {w[2]}] |")
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        atomic_write_text(args.out / f"{split}.json", json.dumps(report, indent=1) + "\n")
        atomic_write_text(args.out / f"{split}.md", text)


if __name__ == "__main__":
    main()
