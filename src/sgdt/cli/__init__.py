"""The ``sgdt`` command line, a module per stage of the data flow:

    symbolic   problem, plan, validate      a PDDL problem -> a plan, judged
    planner    evaluate-planner,            the LLM planner scored (Table 1) and its LoRA
               distill-planner              adapter trained on Fast Downward's plans
    sim        check-reach, simulate,       plan -> reachable subgoals; the scripted expert
               collect                      and its trajectories as training data
    gcdt       train, evaluate              trajectories -> the policy; scored (Table 2)
    run        run, demo                    problem -> plan -> actions in the simulator
    console    serve                        the operator's console: a web page of the episode
    reproduce  reproduce                    every study of the paper, one report

``_options`` reads options off the config dataclasses (TrainConfig, PlannerConfig, ...), so a
default and its help text are written once, in the config; ``_common`` holds what the commands
share (output, choices, the progress bar, the backend). Each command imports what it needs when
it runs, so ``sgdt --help`` and ``sgdt validate`` never pay for torch, pybullet or llama.cpp.
"""

from __future__ import annotations

import errno
import os
from typing import List

import typer

from sgdt.cli import console, gcdt, planner, reproduce, run, sim, symbolic
from sgdt.cli._common import stderr
from sgdt.errors import EXIT_OK, EXIT_RESOURCE, SgdtError

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                  help="sgdt: a symbolically-guided decision transformer for two-arm tasks.")

# In the order `sgdt --help` lists them.
for _command in (symbolic.problem, symbolic.validate, symbolic.plan, run.demo,
                 planner.evaluate_planner, planner.distill_planner, sim.check_reach,
                 sim.simulate, sim.collect, gcdt.train, gcdt.evaluate, reproduce.reproduce,
                 run.run, console.serve):
    app.command()(_command)


def main(argv: List[str] | None = None) -> int:
    """Entry point: run the app, turn every error into one line and an exit status."""
    try:
        code = app(args=argv, prog_name="sgdt", standalone_mode=False)
        return code if isinstance(code, int) else EXIT_OK
    except typer.Exit as stop:
        return stop.exit_code
    except SgdtError as exc:
        stderr(str(exc))
        return exc.exit_code
    except KeyboardInterrupt:
        stderr("interrupted")
        return 130
    except OSError as exc:  # a full disk, a read-only folder, a vanished file
        if os.environ.get("SGDT_DEBUG"):
            raise
        where = f"{exc.filename}: " if exc.filename else ""
        what = {errno.ENOSPC: "no space left on the device", errno.EDQUOT: "disk quota exceeded",
                errno.EFBIG: "file too large for this file system"}.get(exc.errno)
        kept = " (nothing half-written was kept)" if what else ""
        stderr(f"{where}{what or exc.strerror or exc}{kept}")
        return EXIT_RESOURCE
    except typer.Abort:
        return 130
    except Exception as exc:  # click's usage errors (typer vendors click) and the unexpected
        if hasattr(exc, "show") and isinstance(getattr(exc, "exit_code", None), int):
            exc.show()
            return exc.exit_code
        if os.environ.get("SGDT_DEBUG"):
            raise
        stderr(f"internal error: {type(exc).__name__}: {exc} (set SGDT_DEBUG=1 for details)")
        return 70
