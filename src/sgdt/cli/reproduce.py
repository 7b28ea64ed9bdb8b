"""``sgdt reproduce``: every study of the paper (collect, train, evaluate, plan), resumable,
into one report beside the paper's numbers."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Optional

import typer

from sgdt.cli._common import (address_option, backend_of, backend_option, progress, stderr,
                              stdout)


def reproduce(
    profile: str = typer.Option("smoke", help="smoke: every path on tiny sizes (minutes; the "
                                "numbers mean nothing); paper: the shipped recipes and 100 "
                                "held-out episodes per cell (hours)."),
    only: Optional[str] = typer.Option(None, help="Comma-separated studies: table1, table2, "
                                       "zero_shot, changed_items, cross_task (default: all)."),
    out: Path = typer.Option(Path("runs/reproduce"), help="Folder for report.md, report.json, "
                             "cross-task.png and the work it resumes from."),
    workers: int = typer.Option(2, help="Processes or Ray CPUs for data and evaluation "
                                "(0: all cores)."),
    backend: str = backend_option(),
    address: Optional[str] = address_option(),
    readme: Optional[Path] = typer.Option(None, help="Then rewrite this README's generated "
                                          "results section from report.json."),
    prune: bool = typer.Option(False, help="Then move the results in OUT/work that no job "
                               "of this run names (superseded by another recipe, success "
                               "check or split) into OUT/superseded, for you to delete; only "
                               "with every study (no --only) and the profile that wrote "
                               "OUT/report.json."),
) -> None:
    """Every table and figure of the paper, ours beside the paper's; a rerun resumes."""
    from sgdt.eval.reproduce import plan_jobs, reproduce as run_all

    studies = [s.strip() for s in only.split(",") if s.strip()] if only else None
    where = backend_of(backend, workers, address)
    total = plan_jobs(profile, studies) if profile in ("smoke", "paper") else 1.0
    done = {"estimate": 0.0, "estimated": 0.0, "actual": 0.0}
    with progress(count=False, fields="{task.fields[left]}", log=False) as bar:
        job_bar = bar.add_task("reproducing", total=total, left="")

        def step(job, seconds):
            done["estimate"] += job.estimate
            if seconds is not None:  # run now, not read back from an earlier run
                done["estimated"] += job.estimate
                done["actual"] += seconds
            pace = done["actual"] / done["estimated"] if done["estimated"] else 1.0
            left = max(0.0, total - done["estimate"]) * pace
            bar.update(job_bar, completed=min(total, done["estimate"]),
                       description=f"{job.key[:48]:<48}", left=f"~{left / 60:.0f} min left")
            how = "done before" if seconds is None else f"took {seconds:.0f} s"
            bar.line(f"{job.key}: {how}; ~{left / 60:.0f} min left")  # one per job in a log

        report = run_all(out, profile, studies, where, step, prune=prune)
    for gap in report.get("table1", {}).get("missing", []):  # the rest of the run stands
        stderr(f"Table 1: variant {gap['variant']} not run: {gap['reason']}")
    if prune:
        moved = report["pruned"]
        stdout(f"moved {len(moved)} superseded results out of {out / 'work'}"
               + (f" into {Path(moved[0]).parent}" if moved else ""))
    if readme is not None:
        from sgdt.eval.reproduce import update_readme

        figure = os.path.relpath(out / "cross-task.png", readme.resolve().parent)
        update_readme(readme, report, figure)
        stdout(f"rewrote the generated results section of {readme}")
    stdout(f"wrote {out / 'report.md'}, {out / 'report.json'}"
           + (f" and {out / 'cross-task.png'}" if "cross_task" in report else "")
           + f" ({report['seconds']:.0f} s)")
