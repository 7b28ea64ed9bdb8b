"""Mutation score of the modules where a silent bug hurts most (pyproject's [tool.mutmut]):
mutmut changes one operator, constant or call at a time and runs the fast unit tests that reach
it; a mutant the tests do not notice survives. Killed share = (killed + timeout) / all mutants,
per module (a mutant that no test reaches counts as not killed).

    .venv/bin/python benchmarks/mutation.py [--repo DIR] [--label after] [--children 2]

``--repo`` scores another checkout of sgdt (for a before/after comparison; the current
[tool.mutmut] section is used there). Writes benchmarks/results/mutation/<label>.json and .md.
Takes tens of minutes on 2 cores; mutmut's cache in DIR/mutants/ makes a rerun incremental.
"""

from __future__ import annotations

import argparse
import collections
import json
import os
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
    start = time.perf_counter()
    run = subprocess.run(mutmut + ["run", "--max-children", str(args.children)] + args.mutants,
                         cwd=repo,
                         env=env, stdout=subprocess.DEVNULL)
    seconds = time.perf_counter() - start
    if run.returncode != 0:
        raise SystemExit(f"mutmut run failed (exit {run.returncode}); no report written")
    listing = subprocess.run(mutmut + ["results", "--all", "true"], cwd=repo, env=env,
                             capture_output=True, text=True, check=True).stdout
    counts: dict = collections.defaultdict(collections.Counter)
    import fnmatch

    for line in listing.splitlines():
        name, _, status = line.strip().rpartition(": ")
        if not name or (args.mutants and not any(fnmatch.fnmatch(name, m)
                                                 for m in args.mutants)):
            continue
        # mutmut names a mutant <module>.x_<function>__mutmut_N or <module>.xǁ<Class>ǁ<method>...
        module = re.split(r"\.x[_ǁ]", name, maxsplit=1)[0]
        counts[module][status] += 1
    rows = []
    for module in sorted(counts):
        c = counts[module]
        total = sum(c.values())
        killed = c["killed"] + c["timeout"]
        rows.append({"module": module, "mutants": total, "killed": killed,
                     "survived": c["survived"], "no_tests": c["no tests"],
                     "other": total - killed - c["survived"] - c["no tests"],
                     "killed_share": round(100 * killed / total, 1) if total else 0.0})
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=repo,
                            capture_output=True, text=True).stdout.strip()
    report = {"label": args.label, "commit": commit, "exit_code": run.returncode,
              "mutants": args.mutants or ["*"],
              "seconds": round(seconds), "rows": rows}
    lines = [f"# Mutation score: {args.label} (commit {commit})", "",
             f"mutmut over the fast unit tests ([tool.mutmut] in pyproject.toml), {seconds / 60:.0f} "
             "min. Killed share = (killed + timeout) / mutants.", "",
             "| module | mutants | killed | survived | no test reaches it | killed share |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| `{r['module']}` | {r['mutants']} | {r['killed']} | {r['survived']} | "
                     f"{r['no_tests']} | {r['killed_share']:.1f} % |")
    from sgdt.io import write_report_files

    js, md = write_report_files(args.out, args.label, report, "\n".join(lines) + "\n")
    print("\n".join(lines))
    print(f"wrote {js} and {md}")
    if repo != ROOT:
        shutil.rmtree(repo / "mutants", ignore_errors=True)


if __name__ == "__main__":
    main()
