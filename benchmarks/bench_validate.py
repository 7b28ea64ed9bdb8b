"""Start-up cost of `sgdt validate` against a bare `import unified_planning.shortcuts`, and
Fast Downward's optimal solve time per task.

    .venv/bin/python benchmarks/bench_validate.py [--runs 7]

Goal: validate end to end <= 1.3 x the bare import. Runs alternate between the
two commands so machine noise hits both alike; the ratio uses the medians.
"""

from __future__ import annotations

import argparse
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent


def timed(cmd: list[str]) -> tuple[float, float]:
    """Wall seconds and CPU seconds (user + sys) of one run of ``cmd``."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    elapsed = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({proc.returncode}): {proc.stderr}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return elapsed, cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=7)
    args = parser.parse_args()

    from sgdt.data import domain_path
    from sgdt.symbolic.pddl import parse_task
    from sgdt.symbolic.problems import generate
    from sgdt.symbolic.solve import forget_solutions, solve

    tmp = Path(tempfile.mkdtemp())
    spec = generate("sandwich", items=8, seed=0)
    (tmp / "p.pddl").write_text(spec.to_pddl())
    domain = domain_path(spec.domain)
    task = parse_task(domain.read_text(), spec.to_pddl())
    (tmp / "plan.txt").write_text("\n".join(s.verb() for s in solve(task).plan))

    bare = [sys.executable, "-c", "import unified_planning.shortcuts"]
    validate = [str(BIN / "sgdt"), "validate", str(domain), str(tmp / "p.pddl"),
                str(tmp / "plan.txt")]
    timed(bare), timed(validate)  # warm the file cache and .pyc files
    a, b = [], []
    for _ in range(args.runs):
        a.append(timed(bare))
        b.append(timed(validate))
    for label, idx in (("wall", 0), ("cpu", 1)):
        xa = [r[idx] for r in a]
        xb = [r[idx] for r in b]
        ma, mb = statistics.median(xa), statistics.median(xb)
        print(f"[{label}] bare import unified_planning.shortcuts  median {ma:.3f} s  "
              f"min {min(xa):.3f} s")
        print(f"[{label}] sgdt validate (8-item sandwich plan)    median {mb:.3f} s  "
              f"min {min(xb):.3f} s")
        print(f"[{label}] ratio validate / bare import            {mb / ma:.2f} x "
              f"(goal <= 1.30)")

    print("\nFast Downward optimal solve (fast-downward-opt, in process, plan-length metric)")
    cases = [("sandwich-5", dict(items=5)), ("sandwich-6", dict(items=6)),
             ("sandwich-8", dict(items=8)), ("grocery", {})]
    for name, kwargs in cases:
        times, length = [], 0
        for seed in range(3):
            spec = generate(name.split("-")[0], seed=seed, **kwargs)
            task = parse_task(domain_path(spec.domain).read_text(), spec.to_pddl())
            forget_solutions()  # Fast Downward's own time, not a kept solution's lookup
            sol = solve(task)
            times.append(sol.seconds)
            length = sol.length
        print(f"  {name:<11} optimal length {length:>2}  median {statistics.median(times):.3f} s"
              f"  max {max(times):.3f} s  (3 seeds)")


if __name__ == "__main__":
    main()
