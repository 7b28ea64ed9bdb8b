"""What one ``sgdt plan`` process pays for, part by part, as a user's shell sees it.

    .venv/bin/python benchmarks/bench_cli.py [--problems 5] [--task sandwich-8]
        [--out benchmarks/results/planner/cli]

Each part is a fresh process (the wall time a user waits, and its peak memory): Python with
sgdt's CLI imported; unified-planning's engines imported (ConfigSpace and SciPy come with
them), alone and as sgdt imports them (ConfigSpace deferred: sgdt.symbolic._deferred);
``sgdt validate`` of Fast Downward's plan; ``sgdt plan`` with Fast Downward;
``sgdt plan --planner llm`` with the shipped adapter, with and without ``--speculative``. Problems
are held-out test problems (seeds from 10000) written to PDDL files. The goal (issue 35): the
LLM plan of an 8-item problem in 7 s or less of wall time.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_plan_latency import cpu_model  # noqa: E402


def run(cmd: list[str]) -> tuple[float, float, int, str]:
    """(wall seconds, peak RSS in MB, exit code, stdout) of one process, measured by
    wait4 on exactly that child."""
    t = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    out = proc.stdout.read()
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t
    proc.returncode = os.waitstatus_to_exitcode(status)
    return wall, usage.ru_maxrss / 1024, proc.returncode, out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problems", type=int, default=5)
    parser.add_argument("--task", default="sandwich-8")
    parser.add_argument("--out", default="benchmarks/results/planner/cli")
    args = parser.parse_args()

    from sgdt.data import domain_path
    from sgdt.eval.table1 import problem_for
    from sgdt.io import atomic_write_text
    from sgdt.planner.backend import default_threads

    py = sys.executable
    sgdt = [py, "-m", "sgdt"]
    parts: dict[str, list[tuple[float, float]]] = {}

    def add(name, cmd):
        wall, rss, code, out = run(cmd)
        if code != 0:
            raise SystemExit(f"{name}: exit {code}: {' '.join(cmd)}")
        parts.setdefault(name, []).append((wall, rss))
        return out

    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.problems):
            spec = problem_for(args.task, 10000 + k)
            problem = Path(tmp) / f"{spec.name}.pddl"
            problem.write_text(spec.to_pddl())
            domain = str(domain_path(spec.domain))
            add("python, import sgdt.cli", [py, "-c", "import sgdt.cli"])
            add("python, import unified_planning.engines",
                [py, "-c", "import unified_planning.engines"])
            add("python, unified_planning.engines as sgdt imports them",
                [py, "-c", "from sgdt.symbolic._deferred import import_engines; "
                           "import_engines()"])
            plan = add("sgdt plan (Fast Downward)", sgdt + ["plan", domain, str(problem)])
            plan_file = Path(tmp) / "plan.txt"
            plan_file.write_text(plan)
            add("sgdt validate", sgdt + ["validate", domain, str(problem), str(plan_file)])
            add("sgdt plan --planner llm", sgdt + ["plan", domain, str(problem),
                                                   "--planner", "llm"])
            add("sgdt plan --planner llm --speculative",
                sgdt + ["plan", domain, str(problem), "--planner", "llm", "--speculative"])
            print(f"{spec.name}: " + ", ".join(f"{n} {v[-1][0]:.2f} s" for n, v in parts.items()),
                  flush=True)

    rows = {name: {"median_s": statistics.median(w for w, _ in v),
                   "peak_rss_mb": max(r for _, r in v)} for name, v in parts.items()}
    report = {"machine": {"cpu": cpu_model(), "threads": default_threads()},
              "task": args.task, "problems": args.problems, "split": "test (seeds from 10000)",
              "goal_llm_plan_s": 7.0, "parts": rows,
              "command": f"python benchmarks/bench_cli.py --problems {args.problems} "
                         f"--task {args.task}"}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out.with_suffix(".json"), json.dumps(report, indent=1) + "\n")
    lines = [f"# One `sgdt` process, {args.task}, {args.problems} held-out test problems", "",
             f"Machine: {report['machine']['cpu']}, {report['machine']['threads']} threads. "
             f"Rerun: `{report['command']}`. Goal: the LLM plan in 7 s or less.", "",
             "| process | median wall | peak RSS |", "|---|---|---|"]
    lines += [f"| {n} | {r['median_s']:.2f} s | {r['peak_rss_mb']:.0f} MB |"
              for n, r in rows.items()]
    atomic_write_text(out.with_suffix(".md"), "\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
