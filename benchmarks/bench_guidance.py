"""The guidance compiler measured: operator sentences compiled to exactly the intended edits,
refusals of guidance that cannot be followed, compliance of the plans, seconds per compilation.

    .venv/bin/python benchmarks/bench_guidance.py [--seed 20000] [--problems 10]
        [--per-phrase 3] [--adapter PATH] [--out DIR] [--alone]

Three sets on the evaluation problems of sandwich-5, -6, -8 and grocery (seeds from
``--seed``: 20000 validation, 10000 test):

- templates: sentences drawn from the training templates (sgdt.planner.distill.guidance) on
  ``--problems`` problems per family;
- paraphrases: hand-written phrasings (benchmarks/guidance/paraphrases-*-v2.toml), which no
  training sentence has, each on ``--per-phrase`` problems per family it applies to;
- impossible: guidance that must be refused, each with its reason: an object the problem
  lacks (the paraphrases' UNKNOWN ones), an arm given an item it cannot reach (sandwich), a
  slot kept empty when every slot is needed, two items put into one slot.

A sentence counts as compiled when the model's edits equal the intended ones as a set.
Every accepted guidance is then planned by Fast Downward on the changed problem and the plan
checked against the edits by sgdt.symbolic.guidance.violations (compliance). Seconds: the
model's edits alone (the model loaded), and the whole compilation with Fast Downward's check.
Written to DIR/guidance.json and guidance.md (default
benchmarks/results/guidance/<split>), family by family, resuming.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

sys.path.insert(0, str(ROOT / "benchmarks"))
from machine import describe  # noqa: E402
from sgdt.io import atomic_write_text  # noqa: E402

FAMILIES = ("sandwich-5", "sandwich-6", "sandwich-8", "grocery")
GUIDANCE = ROOT / "benchmarks" / "guidance"
# written blind (by someone who had not seen the training frames), one pool split at random:
# the sets every current figure is measured on
PARAPHRASES = GUIDANCE / "paraphrases-validation-v2.toml"  # validation
TEST_PARAPHRASES = GUIDANCE / "paraphrases-test-v2.toml"  # test: reported, never chosen on
# the first sets: validation v1 chose the second adapter's templates, and test v1's misses
# were read before the frames were written, so neither is unbiased now (kept to compare)
HELD_OUT = (PARAPHRASES, TEST_PARAPHRASES, GUIDANCE / "paraphrases.toml",
            GUIDANCE / "paraphrases-test.toml")


def load_paraphrases(path: Path = PARAPHRASES) -> list[dict]:
    return tomllib.loads(path.read_text())["paraphrase"]


def fill(entry: dict, spec, rng) -> tuple[str, list[str]] | None:
    """(sentence, intended edit lines) of a paraphrase on a problem, or None where it does
    not apply (REPLACE with no food outside the recipe)."""
    from sgdt.symbolic.problems import BIN_SLOTS

    order = list(spec.order)
    i, j = (str(x) for x in rng.choice(order, 2, replace=False))
    if any(e.startswith("REPLACE") for e in entry["edits"]):
        outside = [f for f in spec.objects if f not in order]
        if not outside:
            return None
        j = str(rng.choice(outside))
    r = str(rng.choice(spec.robots))
    s = str(rng.choice(BIN_SLOTS))
    row, col = s.split("_")[1:]
    names = {"i": i, "j": j, "r": r, "s": s}
    spoken = {"i": i.replace("_", " "), "j": j.replace("_", " "), "r": r.capitalize(),
              "s": s, "row": row, "col": col}
    return entry["text"].format(**spoken), [e.format(**names) for e in entry["edits"]]


def impossible_cases(spec, rng) -> list[tuple[str, str]]:
    """(sentence, what makes it impossible) for one problem."""
    from sgdt.symbolic.problems import BIN_SLOTS

    cases = []
    if spec.task == "sandwich":
        other = {f: r for f, r in spec.owners.items()}
        item = str(rng.choice(list(spec.order)))
        robot = next(r for r in spec.robots if r != other[item])
        cases.append((f"{robot.capitalize()} takes the {item.replace('_', ' ')}.",
                      "unreachable"))
    else:
        s = str(rng.choice(BIN_SLOTS))
        cases.append((f"Keep {s} empty.", "no free slot"))
        i, j = (str(x) for x in rng.choice(list(spec.order), 2, replace=False))
        cases.append((f"Put the {i} in {s} and the {j} in {s}.", "one slot, two items"))
    return cases


def run_family(family: str, args, llm, paraphrases: list[dict]) -> dict:
    import numpy as np

    from sgdt.planner.compile import compile_guidance, write_edits
    from sgdt.planner.distill.data import spec_for
    from sgdt.planner.distill.guidance import guidance_example
    from sgdt.sim.reach import item_reach
    from sgdt.symbolic.guidance import GuidanceRefused, Vocabulary, parse_edits, violations
    from sgdt.symbolic.problem import Problem
    from sgdt.symbolic.solve import solve

    task = family.split("-")[0]

    def one(spec, text: str, intended: list[str] | None, kind: str, why: str = "") -> dict:
        vocabulary = Vocabulary.of(spec)
        start = time.perf_counter()
        raw, _ = write_edits(vocabulary, text, llm)
        model_s = time.perf_counter() - start
        try:
            got = sorted({e.line() for e in parse_edits(raw, vocabulary)})  # a repeat: the same
        except Exception as exc:  # noqa: BLE001 (recorded, not raised)
            got = [f"(unreadable: {exc})"]
        row = {"seed": spec.seed, "set": kind, "text": text, "intended": intended,
               "edits": got, "model_seconds": round(model_s, 3)}
        if intended is not None:
            row["exact"] = got == sorted(set(intended))
        problem = Problem(spec)
        start = time.perf_counter()
        try:
            compiled = compile_guidance(problem, text, llm=llm, reaches=item_reach)
        except GuidanceRefused as exc:
            row.update(refused=True, reason=str(exc))
        else:
            plan = solve(compiled.problem.pddl).plan
            row.update(refused=False, violations=violations(plan, compiled.edits))
        row["compile_seconds"] = round(time.perf_counter() - start, 3)
        if why:
            row["impossible"] = why
        return row

    rows = []
    for k in range(args.problems):
        s = args.seed + k
        spec = spec_for(family, s, 0)
        text, edits = guidance_example(spec, np.random.default_rng([s, 13]))
        rows.append(one(spec, text, [e.line() for e in edits], "templates"))
        for text, why in impossible_cases(spec, np.random.default_rng([s, 17])):
            rows.append(one(spec, text, None, "impossible", why))
    for p, entry in enumerate(paraphrases):
        if entry["task"] not in ("any", task):
            continue
        for k in range(args.per_phrase):
            s = args.seed + k
            spec = spec_for(family, s, 0)
            filled = fill(entry, spec, np.random.default_rng([s, 19, p]))
            if filled is None:
                continue
            text, intended = filled
            unknown = all(e.startswith("UNKNOWN") for e in intended)
            rows.append(one(spec, text, intended, "paraphrases", "unknown object" if unknown
                            else ""))
    return {"rows": rows}


def to_markdown(done: dict, args) -> str:
    from sgdt.eval.table2 import wilson

    split = "validation" if 20000 <= args.seed < 30000 else "test"
    who = args.adapter or "checkpoints/guidance-lora (the shipped compiler adapter)"
    all_rows = [r for fam in done["families"].values() for r in fam["rows"]]

    def rate(rows, key) -> str:
        n, k = len(rows), sum(bool(r.get(key)) for r in rows)
        if not n:
            return "-"
        _, lo, hi = wilson(k, n)
        return f"{k}/{n} ({100 * k / n:.0f} %) [{100 * lo:.0f}, {100 * hi:.0f}]"

    lines = ["# The guidance compiler", "",
             f"Adapter {who}; {split} problems, seeds {args.seed}.."
             f"{args.seed + max(args.problems, args.per_phrase) - 1} of "
             f"{', '.join(done['families'])}; paraphrases from "
             f"benchmarks/guidance/{args.phrases.name}; greedy, under the problem's edit "
             "grammar. "
             f"{describe()}; seconds measured "
             + ("alone on the machine." if args.alone else "beside other jobs on the same cores."),
             "", f"Rerun: `python benchmarks/bench_guidance.py --seed {args.seed} --problems "
             f"{args.problems} --per-phrase {args.per_phrase}"
             + (f" --adapter {args.adapter}" if args.adapter else "")
             + f" --phrases benchmarks/guidance/{args.phrases.name}"
             + f" --out {_shown(args.out)}" + (" --alone" if args.alone else "")
             + "`. Compiled: the model's edits equal the intended ones (Wilson 95 %). Wrong "
             "edits accepted: a paraphrase compiled to other edits than meant and not refused "
             "(what would reach the robots unless the operator, shown the edits, says no); "
             "refused as a guess: edits naming what the words do not (sgdt.planner.compile."
             "unnamed), right or wrong.", "",
             "| family | templates compiled | paraphrases compiled | impossible refused | "
             "wrong edits accepted | refused as a guess | accepted plans that disobey |",
             "|---|---|---|---|---|---|---|"]
    for family, fam in list(done["families"].items()) + [("all", {"rows": all_rows})]:
        rows = fam["rows"]
        t = [r for r in rows if r["set"] == "templates"]
        p = [r for r in rows if r["set"] == "paraphrases"]
        imp = [r for r in rows if r.get("impossible")]
        accepted = [r for r in rows if r.get("refused") is False]
        bad = sum(bool(r.get("violations")) for r in accepted)
        meant = [r for r in t + p if not r.get("impossible")]
        wrong = sum(r.get("exact") is False and r.get("refused") is False for r in meant)
        guess = [r for r in meant if "does not say which" in r.get("reason", "")]
        right = sum(bool(r.get("exact")) for r in guess)
        lines.append(f"| {family} | {rate(t, 'exact')} | {rate(p, 'exact')} | "
                     f"{rate(imp, 'refused')} | {wrong} of {len(meant)} | {len(guess)} "
                     f"({right} right) | {bad} of {len(accepted)} |")
    lines += ["", "By kind of edit (paraphrases):", "", "| kind | compiled |", "|---|---|"]
    kinds = sorted({e.split()[0] for r in all_rows if r["set"] == "paraphrases"
                    for e in r["intended"]})
    for kind in kinds:
        rows = [r for r in all_rows if r["set"] == "paraphrases"
                and any(e.startswith(kind) for e in r["intended"])]
        lines.append(f"| {kind} | {rate(rows, 'exact')} |")
    secs = [r["model_seconds"] for r in all_rows]
    whole = [r["compile_seconds"] for r in all_rows]
    if secs:
        lines += ["", f"Seconds per compilation: the model's edits {statistics.median(secs):.2f} "
                  f"median ({max(secs):.2f} max); with the edits applied and Fast Downward's "
                  f"check {statistics.median(whole):.2f} median ({max(whole):.2f} max)."]
    misses = [r for r in all_rows if r.get("exact") is False][:12]
    if split != "validation" or "test" in args.phrases.name:  # a test set's sentences stay
        # unread, so that it stays held out
        lines += ["", f"Misses: {sum(r.get('exact') is False for r in all_rows)}, not listed "
                  "(test sentences are kept unread; rerun with --list-misses to see them)."]
        misses = misses if args.list_misses else []
    if misses:
        lines += ["", "Misses (first 12):", ""]
        lines += [f"- {r['set']}, seed {r['seed']}: \"{r['text']}\" -> {r['edits']} "
                  f"(meant {r['intended']})" for r in misses]
    return "\n".join(lines) + "\n"


def _shown(path: Path) -> str:
    try:
        return str(path.relative_to(ROOT))
    except ValueError:
        return str(path)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seed", type=int, default=20000)
    parser.add_argument("--problems", type=int, default=10)
    parser.add_argument("--per-phrase", type=int, default=3)
    parser.add_argument("--families", default=",".join(FAMILIES))
    parser.add_argument("--adapter", default=None,
                        help="LoRA adapter GGUF or folder (default: the shipped compiler one)")
    parser.add_argument("--phrases", type=Path, default=None,
                        help="paraphrases file (default: the validation one for validation "
                             "seeds, the test one for test seeds)")
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--list-misses", action="store_true",
                        help="list misses in a test report too (its sentences are then read)")
    parser.add_argument("--alone", action="store_true",
                        help="say that nothing else ran on the machine (the seconds' context)")
    args = parser.parse_args()
    test = 10000 <= args.seed < 20000
    args.phrases = (args.phrases or (TEST_PARAPHRASES if test else PARAPHRASES)).resolve()
    from sgdt.planner.compile import compiler_llm
    from sgdt.planner.loop import PlannerConfig

    split = "validation" if 20000 <= args.seed < 30000 else "test"
    args.out = (args.out or ROOT / f"benchmarks/results/guidance/{split}").resolve()
    path = args.out / "guidance.json"
    done = json.loads(path.read_text()) if path.is_file() else {}
    settings = {"seed": args.seed, "problems": args.problems, "per_phrase": args.per_phrase,
                "adapter": args.adapter, "phrases": args.phrases.name}
    if done.get("settings") != settings:
        done = {"settings": settings, "families": {}}
    llm = compiler_llm(PlannerConfig(guidance_adapter=args.adapter))
    paraphrases = load_paraphrases(args.phrases)
    for family in args.families.split(","):
        if family in done["families"]:
            continue
        done["families"][family] = run_family(family, args, llm, paraphrases)
        rows = done["families"][family]["rows"]
        print(family, sum(bool(r.get("exact")) for r in rows), "/",
              sum("exact" in r for r in rows), "compiled", flush=True)
        atomic_write_text(path, json.dumps(done, indent=1))
        atomic_write_text(args.out / "guidance.md", to_markdown(done, args))
    if done["families"]:
        atomic_write_text(args.out / "guidance.md", to_markdown(done, args))


if __name__ == "__main__":
    main()
