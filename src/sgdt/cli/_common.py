"""What the commands share: output on stdout and stderr, the choices and options several
commands take, the progress bar and the backend that runs a command's jobs."""

from __future__ import annotations

import os
import sys
from enum import Enum
from typing import TYPE_CHECKING, Any, Optional

import typer

from sgdt.cli._options import Config
from sgdt.errors import SgdtError

if TYPE_CHECKING:
    from sgdt.parallel import Backend

BACKEND = Config("sgdt.parallel", "Backend")
PLANNER = Config("sgdt.planner.loop", "PlannerConfig")  # the LLM planner's options
NOISE = Config("sgdt.sim.noise", "Robustness")  # the disturbances an execution meets
RTG_RULES = Config("sgdt.gcdt.rollout", "InferenceReward")  # the return-to-go rules' constants
DISTURB = Config("sgdt.sim.disturb", "Disturb")  # the named disturbances of an episode
MONITOR = Config("sgdt.monitor.watch", "MonitorConfig")  # how the closed loop watches


class Family(str, Enum):
    """A task family with a simulator scene (the TASK argument of the commands that run one)."""

    sandwich = "sandwich"
    grocery = "grocery"
    sort = "sort"


def _task_enum() -> type[Enum]:
    from sgdt.symbolic.tasks import names

    return Enum("Task", {name: name for name in names()}, type=str)


Task = _task_enum()
"""Every registered task family (the TASK argument of the symbolic commands)."""


class Decoding(str, Enum):  # sgdt.planner.loop.DECODINGS (a test keeps them equal)
    free = "free"
    grammar = "grammar"
    state = "state"


def stdout(text: str) -> None:
    """``text`` as the command's output, on stdout, ending in a newline."""
    sys.stdout.write(text if text.endswith("\n") else text + "\n")


def stderr(text: str) -> None:
    """``text`` as a message on stderr, after the program's name."""
    sys.stderr.write(f"sgdt: {text}\n")


# Arguments and options several commands take: a new one per command (typer reads each once).
def task_argument(choices: type[Enum] = Family) -> Any:
    return typer.Argument(..., help=" or ".join(c.value for c in choices))


def json_option() -> Any:
    return typer.Option(False, "--json", help="Print one JSON object.")


def backend_option() -> Any:
    return BACKEND.option("kind", "--backend")


def address_option() -> Any:
    return BACKEND.option("address")


# The disturbance and return-to-go options of `sgdt evaluate` and `sgdt run`, in this order
def pose_noise_option() -> Any:
    return NOISE.option("pose_noise")


def tracking_noise_option() -> Any:
    return NOISE.option("tracking_noise")


def latency_option() -> Any:
    return NOISE.option("latency")


def randomize_physics_option() -> Any:
    return NOISE.option("randomize_physics")


def rtg_alpha_option() -> Any:
    return RTG_RULES.option("alpha", "--rtg-alpha")


def rtg_beta_option() -> Any:
    return RTG_RULES.option("beta", "--rtg-beta")


def rtg_n_option() -> Any:
    return RTG_RULES.option("n", "--rtg-n")


# The closed loop's options of `sgdt run`, `sgdt evaluate` and `sgdt simulate`
def disturb_option() -> Any:
    return DISTURB.option("kinds", "--disturb")


def open_loop_option() -> Any:
    return typer.Option(False, "--open-loop", help="Do not watch the scene: execute the plan "
                        "as planned, never replanning mid-episode (the paper's setting).")


def look_every_option() -> Any:
    return MONITOR.option("look_every")


class Sim(str, Enum):  # sgdt.sim.backend.ENV_SIMS (a test keeps them equal)
    pybullet = "pybullet"
    rocobench = "rocobench"


def sim_option() -> Any:
    return typer.Option(Sim.pybullet, help="The simulator: sgdt's PyBullet scene, or "
                        "RoCoBench's own MuJoCo scene (from --rocobench DIR).")


def rocobench_option() -> Any:
    return typer.Option(None, help="A RoCo checkout (the RoCoBench MJCF scenes); default "
                        "$SGDT_ROCOBENCH.")


def rocobench_refusals(sim: "Sim", disturb: str, robustness: Any,
                       open_loop: Optional[bool] = None) -> None:
    """Refuse, before anything runs, what an episode cannot do on RoCoBench's scene yet:
    disturbances, the robustness options and (where ``open_loop`` is given) the closed loop,
    whose perception reads the PyBullet scene."""
    if sim != Sim.rocobench:
        return
    from sgdt.sim.disturb import Disturb

    if Disturb.parse(disturb).active:
        raise SgdtError("--disturb is not available on --sim rocobench yet (issue 31)")
    if robustness.active:
        raise SgdtError("--pose-noise, --tracking-noise, --latency and --randomize-physics "
                        "are not available on --sim rocobench yet (issue 31)")
    if open_loop is False:
        raise SgdtError("on --sim rocobench the closed loop cannot read the scene yet (its "
                        "perception reads sgdt's PyBullet scene; issue 31): add --open-loop")


def closed_loop_of(disturb: str, open_loop: bool, look_every: int, task: str):
    """The Disturb and the MonitorConfig (None: open loop) those options give; a bad value is
    an InputError (exit 2), raised before anything runs."""
    from sgdt.monitor.watch import MonitorConfig
    from sgdt.sim.disturb import Disturb

    kinds = Disturb.parse(disturb)
    kinds.check_task(task)
    return kinds, None if open_loop else MonitorConfig(look_every=look_every)


def execution_of(pose_noise: float, tracking_noise: float, latency: int,
                 randomize_physics: float, rtg_alpha: float, rtg_beta: float, rtg_n: int):
    """The Robustness and InferenceReward those options give; a bad value is an InputError
    (exit 2), raised before anything runs."""
    from sgdt.gcdt.rollout import InferenceReward  # here: both load numpy
    from sgdt.sim.noise import Robustness

    return (Robustness(pose_noise=pose_noise, tracking_noise=tracking_noise, latency=latency,
                       randomize_physics=randomize_physics),
            InferenceReward(alpha=rtg_alpha, beta=rtg_beta, n=rtg_n))


def backend_of(kind: str, workers: int, address: Optional[str]) -> Backend:
    """The Backend of the --backend, --workers (0: all cores) and --address options."""
    from sgdt.parallel import Backend  # here, not on top: it loads hashlib, which --help needn't

    if workers < 0:
        raise SgdtError("--workers must be 0 (all cores) or more")
    return Backend(kind=kind.lower(), workers=workers or os.cpu_count() or 1, address=address)


def collisions_text(per_kind: dict) -> str:
    if not any(per_kind.values()):
        return "no collisions"
    return "collisions per episode: " + ", ".join(f"{k} {v:g}" for k, v in per_kind.items())


def progress(*, count: bool = True, fields: str = "", remaining: bool = False, log: bool = True):
    """rich's progress bar, on stderr (stdout keeps the command's output, JSON included): the
    task's description, the bar, done/total (``count``), ``fields`` (a rich format of the
    task's fields, e.g. ``"loss {task.fields[loss]:.5f}"``), the time taken and, with
    ``remaining``, the time left. In a log (a batch job, a pipe), where no bar is drawn, a
    plain line per tenth of the work: the task's description, done/total and its numeric
    fields (``log=False``: the caller writes its own with ``line``)."""
    from rich.console import Console
    from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn,
                               TimeElapsedColumn, TimeRemainingColumn)

    class LogProgress(Progress):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            self.logged: dict = {}  # task id -> the completed count last written

        def line(self, text: str) -> None:
            """``text`` as a line of the log; nothing on a terminal, where the bar shows."""
            if not self.console.is_terminal:
                self.console.print(text, soft_wrap=True, highlight=False)

        def _log(self, task_id) -> None:
            if not log or self.console.is_terminal:
                return
            task = self._tasks[task_id]
            done, total = int(task.completed), int(task.total or 0)
            every = max(1, total // 10)
            last = self.logged.get(task_id)
            if last == done or (last is not None and done // every == last // every
                                and done != total):
                return
            self.logged[task_id] = done
            extra = "".join(f" {k} {v:.4g}" for k, v in task.fields.items()
                            if isinstance(v, float))
            self.console.print(f"{task.description}: {done}/{total}{extra}", soft_wrap=True,
                               highlight=False)

        def advance(self, task_id, advance: float = 1) -> None:
            super().advance(task_id, advance)
            self._log(task_id)

        def update(self, task_id, **kwargs) -> None:
            super().update(task_id, **kwargs)
            self._log(task_id)

    columns = [TextColumn("{task.description}"), BarColumn()]
    columns += [MofNCompleteColumn()] if count else []
    columns += [TextColumn(fields)] if fields else []
    columns += [TimeElapsedColumn()] + ([TimeRemainingColumn()] if remaining else [])
    console = Console(stderr=True)
    # no terminal: no bar at all (rich would still print its last frame when it stops)
    return LogProgress(*columns, console=console, disable=not console.is_terminal)
