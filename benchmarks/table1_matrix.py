"""Table 1's recorded cells as one Markdown matrix (variant and decoding by task): first
attempt valid and optimal / within the replans, from the paper profile's job records.

    .venv/bin/python benchmarks/table1_matrix.py [--work benchmarks/results/reproduce/work]

A cell not recorded yet is ``to run``; a task no variant has is left out. docs/planner.md
quotes its output.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ORDER = ("sandwich-5", "sandwich-6", "sandwich-8", "grocery", "sandwich-changed",
         "grocery-guided", "grocery-compiled", "sort", "sort-roco", "sort-far")


def matrix(work: Path) -> str:
    from sgdt.eval.reproduce.profiles import PROFILES
    from sgdt.eval.table1 import SORT_TASKS

    cells = {}
    for path in sorted(work.glob("planner-*.json")):
        row = json.loads(path.read_text())["row"]
        cells[row["variant"], row["decoding"], row["task"]] = row
    p = PROFILES["paper"]
    lines = []
    tasks = [t for t in ORDER if t in p.planner_tasks or t in SORT_TASKS]
    lines.append("| variant, decoding | " + " | ".join(tasks) + " |")
    lines.append("|---" * (len(tasks) + 1) + "|")
    for variant, decodings in p.table1.items():
        for decoding in decodings:
            out = []
            for task in tasks:
                if task in SORT_TASKS and variant not in p.table1_sort:
                    out.append("-")
                    continue
                row = cells.get((variant, decoding, task))
                out.append("to run" if row is None else
                           f"{row['first_attempt_accuracy']:.0f} / {row['accuracy']:.0f} %")
            lines.append(f"| {variant}, {decoding} | " + " | ".join(out) + " |")
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--work", type=Path, default=ROOT / "benchmarks/results/reproduce/work")
    print(matrix(parser.parse_args().work), end="")


if __name__ == "__main__":
    main()
