"""Guidance while the arms move: from the operator's words to the resumed episode.

    .venv/bin/python benchmarks/bench_live_guidance.py [--episodes 5] [--seed 10000]
        [--at 20] [--out DIR] [--alone]

Per 8-item sandwich episode (``sgdt.plan_and_execute`` with the LLM planner, the closed
loop and the shipped GCDT), the operator says "Leave out the <item>." at step ``--at``,
naming the second-to-last food of the recipe (not yet placed then). The watcher compiles it
with the guidance compiler, replans from the perceived state of the changed problem with
the replan adapter (Fast Downward's fallback behind it) and the episode goes on. Measured:
seconds from the words to the new plan in place (the monitor's guidance event: compilation,
Fast Downward's check, the perceived replan), whether the guidance was obeyed
(sgdt.symbolic.guidance.violations on the plan as executed) and the episode's success.
Written to DIR/live.json and live.md (default benchmarks/results/guidance/live-<split>).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

sys.path.insert(0, str(ROOT / "benchmarks"))
from machine import describe  # noqa: E402
from sgdt.io import atomic_write_text  # noqa: E402


def run_episode(seed: int, at: int, adapter: str | None = None) -> dict:
    from sgdt import plan_and_execute
    from sgdt.symbolic.guidance import Edit, violations
    from sgdt.symbolic.problems import generate

    spec = generate("sandwich", items=8, seed=seed)
    item = spec.order[-2]
    words = f"Leave out the {item.replace('_', ' ')}."
    calls = []

    def source():
        calls.append(1)
        return words if len(calls) == at else None

    result = plan_and_execute(spec, guidance=source, seed=seed, guidance_adapter=adapter)
    said = [e for e in result.monitor.get("events", ()) if e["kind"] == "guidance"]
    event = said[0] if said else {}
    return {"seed": seed, "words": words, "edits": event.get("edits"),
            "refused": event.get("refused"), "seconds": event.get("seconds"),
            "obeyed": not violations(_steps(result.executed_plan), [Edit("OMIT", (item,))]),
            "success": result.success, "stopped": result.stopped,
            "replan_sources": [e.get("source") for e in result.monitor.get("events", ())
                               if e["kind"] == "replan"]}


def _steps(verbs: list[str]):
    from sgdt.symbolic.plan import Step

    return [Step(v.split()[0].lower(), tuple(v.split()[1:])) for v in verbs]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=5)
    parser.add_argument("--seed", type=int, default=10000)
    parser.add_argument("--at", type=int, default=20)
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--adapter", default=None, help="the compiler's adapter (default: "
                        "the shipped one)")
    parser.add_argument("--alone", action="store_true")
    args = parser.parse_args()
    split = "validation" if 20000 <= args.seed < 30000 else "test"
    out = (args.out or ROOT / f"benchmarks/results/guidance/live-{split}").resolve()
    path = out / "live.json"
    done = json.loads(path.read_text()) if path.is_file() else {}
    if done.get("settings") != [args.seed, args.at, args.adapter]:
        done = {"settings": [args.seed, args.at, args.adapter], "rows": []}
    for s in range(args.seed, args.seed + args.episodes):
        if any(r["seed"] == s for r in done["rows"]):
            continue
        row = run_episode(s, args.at, args.adapter)
        print(row, flush=True)
        done["rows"].append(row)
        atomic_write_text(path, json.dumps(done, indent=1))
    rows = done["rows"]
    secs = [r["seconds"] for r in rows if r["seconds"] is not None]
    lines = ["# Guidance during execution (8-item sandwich)", "",
             f"{split} seeds {args.seed}..{args.seed + args.episodes - 1}; the words at step "
             f"{args.at}. {describe()}; "
             + ("alone on the machine." if args.alone else "beside other jobs on the cores."),
             "", f"Rerun: `python benchmarks/bench_live_guidance.py --episodes {args.episodes} "
             f"--seed {args.seed} --at {args.at}" + (" --alone" if args.alone else "") + "`.",
             "", "| seed | words | edits | seconds to the new plan | obeyed | success | "
             "replans by |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['seed']} | {r['words']} | {r['edits'] or r['refused']} | "
                     f"{r['seconds']} | {r['obeyed']} | {r['success']} | "
                     f"{', '.join(str(x) for x in r['replan_sources'])} |")
    if secs:
        lines += ["", f"Seconds from the words to the new plan: median "
                  f"{statistics.median(secs):.2f}, max {max(secs):.2f} (goal 5 s)."]
    atomic_write_text(out / "live.md", "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
