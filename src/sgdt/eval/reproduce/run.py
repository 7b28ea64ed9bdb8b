"""A whole reproduction run: the studies in turn, then the report; and the first estimate of
its time, before any job has run."""

from __future__ import annotations

import json
import time
from dataclasses import asdict
from pathlib import Path
from typing import Optional

from sgdt.errors import InputError
from sgdt.symbolic.splits import RESERVED
from sgdt.eval.reproduce.profiles import PROFILES, finetune_steps
from sgdt.eval.reproduce.report import write
from sgdt.eval.reproduce.runner import COST, JUDGED_BY, Runner
from sgdt.eval.reproduce.studies import RUNNERS, STUDIES


def reproduce(out: Path, profile: str = "smoke", only: Optional[list[str]] = None,
              backend=None, progress=None, prune: bool = False) -> dict:
    """Run the studies (all, or ``only``) and write DIR/report.json, report.md and
    cross-task.png; returns the report. With ``prune`` (a run of every study only, by the
    profile that wrote DIR/report.json), then move DIR/work's superseded results into
    DIR/superseded (:meth:`Runner.prune`); the returned report lists them under ``pruned``
    (report.json does not)."""
    if profile not in PROFILES:
        raise InputError(f"unknown profile {profile!r}; choose {' or '.join(PROFILES)}")
    studies = list(only or STUDIES)
    unknown = [s for s in studies if s not in RUNNERS]
    if unknown:
        raise InputError(f"unknown stud{'ies' if len(unknown) > 1 else 'y'} "
                         f"{', '.join(unknown)}; known: {', '.join(STUDIES)}")
    if prune and set(studies) != set(STUDIES):
        raise InputError("--prune moves out every result this run does not name, so it needs a "
                         "run of every study (without --only)")
    out = Path(out).resolve()  # results name absolute paths: a resume may start elsewhere
    runner = Runner(out, PROFILES[profile], backend, progress)
    t0 = time.perf_counter()
    report: dict = {"profile": asdict(PROFILES[profile]), "judged_by": JUDGED_BY,
                    "held_out": f"content keys of the first {RESERVED} test and validation "
                                "seeds per family"}
    previous = out / "report.json"
    before = 0.0
    if previous.is_file():  # studies run before (another --only) stay in the report
        old = json.loads(previous.read_text())
        written_by = old.get("profile", {}).get("name")
        if prune and written_by != profile:
            raise InputError(f"--prune with --profile {profile}: {previous} was written by the "
                             f"{written_by} profile, whose results it would move out; choose "
                             "that profile or another --out")
        # studies judged by another success check, or drawn before the content exclusion, are
        # not mixed in: they run again
        if written_by == profile and \
                old.get("judged_by") == JUDGED_BY and old.get("held_out") == report["held_out"]:
            before = float(old.get("seconds", 0.0))
            # a Table 2 without `default_obs` has another layout of columns: it runs again
            report.update({k: v for k, v in old.items() if k in STUDIES
                           and (k != "table2" or "default_obs" in v)})
    for study in studies:
        report[study] = RUNNERS[study](runner)
    # the runs that wrote this report, added up (a resumed or --readme run adds its own)
    report["seconds"] = round(before + time.perf_counter() - t0, 1)
    write(out, report)
    if prune:
        if report.get("table1", {}).get("missing"):  # its records would look superseded
            raise InputError("--prune is refused while a Table 1 variant cannot run here ("
                             + "; ".join(f"{g['variant']}: {g['reason']}"
                                         for g in report["table1"]["missing"])
                             + "): its results would be moved out; the report is written")
        return {**report, "pruned": [str(p) for p in runner.prune()]}
    return report


def plan_jobs(profile: str, only: Optional[list[str]] = None) -> float:
    """A first estimate (s) of the whole run, before any job has run."""
    p = PROFILES[profile]
    studies = set(only or STUDIES)
    train, collect, evals, planner = 0.0, 0.0, 0.0, 0.0
    if studies & {"table2", "zero_shot", "changed_items", "cross_task"}:
        collect += 3 * p.collect
        train += p.steps
    if "table2" in studies:
        collect += 3 * p.collect
        train += 3 * p.steps
        # 4 models on 5, 6 and 8 items; the two with goal tokens also on validation
        # episodes and on 3 unseen foods in both splits (5 and 6 items)
        evals += (4 * 3 + 2 * (3 + 2 * 2)) * p.episodes
    if "zero_shot" in studies:
        train += p.steps
        evals += p.episodes
    if "changed_items" in studies:
        evals += 11 * p.episodes
    if "cross_task" in studies:
        collect += 3 * p.collect + 2 * (1 + p.replay) * sum(p.samples)
        train += p.steps + 2 * len(p.finetune_seeds) * sum(finetune_steps(p, n)
                                                            for n in p.samples)
        evals += 2 * (1 + len(p.samples) * len(p.finetune_seeds)) * p.episodes
    if "table1" in studies:
        from sgdt.eval.table1 import variant_missing

        planner += len(p.planner_tasks) * sum(n for variant, cells in p.table1.items()
                                              if not variant_missing(variant)
                                              for n in cells.values())
    return (collect * COST["collect"] + train * COST["train"] + evals * COST["evaluate"]
            + planner * COST["planner"])
