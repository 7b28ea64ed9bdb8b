"""Mutation score of the modules where a silent bug hurts most (pyproject's [tool.mutmut]):
mutmut changes one operator, constant or call at a time and runs the fast unit tests that reach
it; a mutant the tests do not notice survives. Killed share = (killed + timeout) / mutants
scored, per module (a mutant that no test reaches counts as not killed). ``--sample
MODULE=K`` scores a seeded random sample of K of a module's mutants, with a 95 % interval.

    .venv/bin/python benchmarks/mutation.py [--repo DIR] [--label after] [--children 2]
        [--sample MODULE=K ...] [--seed S] [patterns ...]

``--repo`` scores another checkout of sgdt (for a before/after comparison; the current
[tool.mutmut] section is used there). Writes benchmarks/results/mutation/<label>.json and .md.
Takes tens of minutes on 2 cores; mutmut's cache in DIR/mutants/ makes a rerun incremental.
"""

from __future__ import annotations

import argparse
import collections
import fnmatch
import json
import math
import os
import random
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))


def mutmut_section(pyproject: str) -> str:
    m = re.search(r"^\[tool\.mutmut\]\n(?:(?!^\[).*\n?)*", pyproject, re.M)
    if not m:
        raise SystemExit("pyproject.toml has no [tool.mutmut] section")
    return m.group(0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repo", type=Path, default=ROOT)
    ap.add_argument("--label", default="after")
    ap.add_argument("--children", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/mutation")
    ap.add_argument("--sample", action="append", default=[], metavar="MODULE=K",
                    help="score a seeded random sample of K of MODULE's mutants instead of all "
                    "of them (repeatable), e.g. sgdt.planner.loop=60; its 95 %% interval is given")
    ap.add_argument("--seed", type=int, default=0, help="seed of the sample")
    ap.add_argument("--keep", action="store_true", help="keep the other checkout's mutants/ "
                    "folder (to read the survivors with `mutmut results` and `mutmut show`)")
    ap.add_argument("mutants", nargs="*", help="mutmut name patterns (default: every mutant), "
                    "e.g. 'sgdt.gcdt.rollout.*' 'sgdt.gcdt.train.x__windows*'")
    args = ap.parse_args()

    repo = args.repo.resolve()
    here = (ROOT / "pyproject.toml").read_text()
    original = (repo / "pyproject.toml").read_text()
    try:
        score(args, repo, here, original)
    finally:
        if repo != ROOT:  # give the other checkout its own settings back
            (repo / "pyproject.toml").write_text(original)


def score(args, repo: Path, here: str, original: str) -> None:
    if repo != ROOT:  # score another checkout with this checkout's mutmut settings
        theirs = original
        if "[tool.mutmut]" in theirs:
            theirs = theirs.replace(mutmut_section(theirs), "")
        section = mutmut_section(here)
        import tomllib

        chosen = tomllib.loads(section)["tool"]["mutmut"]["pytest_add_cli_args_test_selection"]
        kept = [t for t in chosen if (repo / t).exists()]  # test files that checkout has
        section = re.sub(r"pytest_add_cli_args_test_selection = \[[^\]]*\]",
                         "pytest_add_cli_args_test_selection = " + json.dumps(kept), section)
        (repo / "pyproject.toml").write_text(theirs.rstrip() + "\n\n" + section)
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    env.setdefault("SGDT_PDDL_BENCHMARKS", str(ROOT.parent / "shared" / "pddl-benchmarks"))
    mutmut = [str(Path(sys.executable).with_name("mutmut"))]

    def listing() -> dict[str, str]:
        out = subprocess.run(mutmut + ["results", "--all", "true"], cwd=repo, env=env,
                             capture_output=True, text=True, check=True).stdout
        pairs = (line.strip().rpartition(": ") for line in out.splitlines())
        return {name: status for name, _, status in pairs if name}

    def run(names: list[str], check: bool = True) -> None:
        done = subprocess.run(mutmut + ["run", "--max-children", str(args.children)] + names,
                              cwd=repo, env=env, stdout=subprocess.DEVNULL,
                              stderr=None if check else subprocess.DEVNULL)
        if check and done.returncode != 0:
            raise SystemExit(f"mutmut run failed (exit {done.returncode}); no report written")

    def wanted(name: str) -> bool:
        return not args.mutants or any(fnmatch.fnmatch(name, m) for m in args.mutants)

    sample = {}
    for item in args.sample:
        module, _, k = item.partition("=")
        if not k.isdecimal() or int(k) < 1:
            raise SystemExit(f"--sample {item!r}: expected MODULE=K with K a count of at least 1")
        sample[module] = int(k)
    start = time.perf_counter()
    chosen: set[str] | None = None
    if sample:
        # generate the mutants and the test map, test none (mutmut then stops: no such name)
        run(["sgdt.no_such_module.x_none__mutmut_1"], check=False)
        status = listing()
        if not status:
            raise SystemExit("mutmut generated no mutants; no report written")
        by_module: dict = collections.defaultdict(list)
        for name in status:
            if wanted(name):
                by_module[module_of(name)].append(name)
        chosen = set()
        for module, names in by_module.items():
            names = sorted(names)
            k = sample.get(module, len(names))
            # one generator per module: the same seed picks the same mutants whatever else runs
            chosen.update(random.Random(f"{args.seed}:{module}").sample(names, min(k, len(names))))
        todo = sorted(n for n in chosen if status[n] == "not checked")
        for k in range(0, len(todo), 200):  # mutmut retests named mutants: only the new ones
            run(todo[k:k + 200])
    else:
        run(args.mutants)
    seconds = time.perf_counter() - start
    counts: dict = collections.defaultdict(collections.Counter)
    totals: collections.Counter = collections.Counter()
    for name, status in listing().items():
        if wanted(name):
            totals[module_of(name)] += 1
            if chosen is None or name in chosen:
                counts[module_of(name)][status] += 1
    rows = []
    for module in sorted(counts):
        c = counts[module]
        total = sum(c.values())
        killed = c["killed"] + c["timeout"]
        lo, hi = wilson(killed, total) if total < totals[module] else (killed / total,) * 2
        rows.append({"module": module, "mutants": total, "of": totals[module], "killed": killed,
                     "survived": c["survived"], "no_tests": c["no tests"],
                     "other": total - killed - c["survived"] - c["no tests"],
                     "killed_share": round(100 * killed / total, 1) if total else 0.0,
                     "ci95": [round(100 * lo, 1), round(100 * hi, 1)]})
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=repo,
                            capture_output=True, text=True).stdout.strip()
    report = {"label": args.label, "commit": commit, "mutants": args.mutants or ["*"],
              "sampled": sample or None, "sample_seed": args.seed,
              "seconds": round(seconds), "rows": rows}
    lines = [f"# Mutation score: {args.label} (commit {commit})", "",
             "mutmut over the fast unit tests ([tool.mutmut] in pyproject.toml), "
             f"{seconds / 60:.0f} "
             "min. Killed share = (killed + timeout) / mutants scored"
             + (f"; sampled modules: a seeded random sample (seed {args.seed}), with the 95 % "
                "Wilson interval of the share among all of that module's mutants" if sample
                else "") + ".", "",
             "| module | mutants scored | of | killed | survived | no test reaches it | "
             "killed share | 95 % interval |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| `{r['module']}` | {r['mutants']} | {r['of']} | {r['killed']} | "
                     f"{r['survived']} | {r['no_tests']} | {r['killed_share']:.1f} % | "
                     + (f"{r['ci95'][0]:.0f}-{r['ci95'][1]:.0f} % |" if r["mutants"] < r["of"]
                        else "all scored |"))
    from sgdt.io import write_report_files

    js, md = write_report_files(args.out, args.label, report, "\n".join(lines) + "\n")
    print("\n".join(lines))
    print(f"wrote {js} and {md}")
    if repo != ROOT and not args.keep:
        shutil.rmtree(repo / "mutants", ignore_errors=True)


def module_of(name: str) -> str:
    # mutmut names a mutant <module>.x_<function>__mutmut_N or <module>.xǁ<Class>ǁ<method>...
    return re.split(r"\.x[_ǁ]", name, maxsplit=1)[0]


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson score interval of a proportion k / n."""
    if n == 0:
        return 0.0, 1.0
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


if __name__ == "__main__":
    main()
