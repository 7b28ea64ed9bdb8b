"""The GCDT's commands: ``train`` it on collected datasets (Algorithm 1), ``evaluate`` its
checkpoints on held-out episodes (Table 2)."""

from __future__ import annotations

from enum import Enum
from pathlib import Path
from typing import List, Optional

import typer

from sgdt.cli._common import (Family, Sim, address_option, backend_of, backend_option,
                              closed_loop_of, disturb_option, execution_of, look_every_option,
                              latency_option, open_loop_option, pose_noise_option, progress,
                              randomize_physics_option, rocobench_option, rocobench_refusals,
                              rtg_alpha_option, rtg_beta_option, rtg_n_option, sim_option,
                              stdout, task_argument, tracking_noise_option)
from sgdt.cli._options import Config
from sgdt.errors import SgdtError
from sgdt.symbolic.tasks import family

TRAIN = Config("sgdt.gcdt.train", "TrainConfig")


class Rtg(str, Enum):
    rules = "rules"
    constant = "constant"
    zero = "zero"
    inverted = "inverted"
    paper = "paper"  # the old name of rules, still accepted


def train(
    data: List[Path] = typer.Argument(..., help="Dataset folders written by 'sgdt collect'."),
    out: Path = typer.Option(..., help="Checkpoint folder."),
    steps: int = TRAIN.option("steps"),
    batch_size: int = TRAIN.option("batch_size"),
    lr: float = TRAIN.option("lr"),
    seed: int = TRAIN.option("seed"),
    no_subgoals: bool = typer.Option(False, "--no-subgoals", help="The ablation without "
                                                                  "subgoal tokens."),
    resume: bool = typer.Option(False, help="Continue the run in --out."),
    init: Optional[Path] = typer.Option(None, help="Fine-tune from this checkpoint."),
    context: Optional[int] = typer.Option(None, help="Context length K (default 8; with --init, "
                                          "the checkpoint's)."),
    checkpoint_every: int = TRAIN.option("checkpoint_every"),
) -> None:
    """Train the GCDT (Algorithm 1); safetensors checkpoints, resumable."""
    from sgdt.gcdt.model import GCDTConfig
    from sgdt.gcdt.train import TrainConfig, train as run

    if checkpoint_every < 1:
        raise SgdtError("--checkpoint-every must be at least 1")
    cfg = TrainConfig(steps=steps, batch_size=batch_size, lr=lr, seed=seed,
                      checkpoint_every=checkpoint_every)
    # with --init the checkpoint's architecture rules; only flags given explicitly are checked
    model_cfg = None if init and not no_subgoals and context is None else GCDTConfig(
        use_goals=not no_subgoals, **({"context": context} if context else {}))
    with progress(fields="loss {task.fields[loss]:.5f}") as bar:
        job = bar.add_task("training", total=steps, loss=float("nan"))
        record = run([str(d) for d in data], out, cfg, model_cfg, str(init) if init else None,
                     resume, progress=lambda k, loss: bar.update(job, completed=k, loss=loss))
    stdout(f"trained {record['step']} steps in {record['seconds']:.1f} s, final loss "
           f"{record['final_loss']:.5f}; checkpoint in {out}")


def evaluate(
    task: Family = task_argument(),
    checkpoint: List[Path] = typer.Option(..., help="Checkpoint folder (repeat to compare)."),
    items: int = typer.Option(5, help="Sandwich size."),
    layout: Optional[str] = typer.Option(None, help="Sorting's layouts: any (the default), "
                                         "roco or far (see 'sgdt problem')."),
    episodes: int = typer.Option(100, help="Episodes per checkpoint."),
    parallel: bool = typer.Option(False, "--parallel", help="Steps of different arms at once "
                                  "where the plan's schedule allows (cube sorting), "
                                  "watched by the closed loop unless --open-loop."),
    seed: int = typer.Option(10000, help="First seed (held out: training uses lower seeds)."),
    out: Path = typer.Option(Path("runs/eval"), help="Folder for the report."),
    workers: int = typer.Option(1, help="Processes or Ray CPUs (0: all cores). Every episode "
                                "runs with one torch thread, so the figures do not depend on "
                                "the backend or the number of workers."),
    backend: str = backend_option(),
    address: Optional[str] = address_option(),
    rtg: Rtg = typer.Option(Rtg.rules, help="What the return-to-go token carries: rules (lowered "
                            "by the paper's inference-stage rules; 'paper' is its old name), "
                            "constant (never lowered), zero, or inverted (α·L minus the rules' "
                            "token: from 0 up, asking for the return a failing episode has): "
                            "the ablations."),
    change: int = typer.Option(0, help="Swap this many recipe items for foods outside the "
                               "recipe (as `sgdt problem --change`; sandwiches only)."),
    unseen: bool = typer.Option(False, help="With --change: swap in foods no training episode "
                                "contains."),
    pose_noise: float = pose_noise_option(),
    tracking_noise: float = tracking_noise_option(),
    latency: int = latency_option(),
    randomize_physics: float = randomize_physics_option(),
    rtg_alpha: float = rtg_alpha_option(),
    rtg_beta: float = rtg_beta_option(),
    rtg_n: int = rtg_n_option(),
    disturb: str = disturb_option(),
    open_loop: bool = open_loop_option(),
    look_every: int = look_every_option(),
    sim: Sim = sim_option(),
    rocobench: Optional[Path] = rocobench_option(),
) -> None:
    """Table 2: the paper's metric, physical success, trajectory length, 95 % intervals; with
    --disturb, under disturbances, watched by the closed loop (replanning with Fast
    Downward) unless --open-loop. With --sim rocobench: in RoCoBench's MuJoCo scene (cube
    sorting and sandwich making, open loop)."""
    from sgdt.eval.table2 import evaluate as run, to_markdown, write

    fam = family(task.value)
    n_items = fam.items_of(items)
    if episodes < 1:
        raise SgdtError("--episodes must be at least 1")
    if (change or unseen) and "change" not in fam.options:
        raise SgdtError(f"--change and --unseen swap sandwich recipe items; {task.value} has no "
                        "recipe")
    if unseen and not change:
        raise SgdtError("--unseen needs --change K: the number of items to swap")
    if layout is not None and "layout" not in fam.options:
        raise SgdtError("--layout draws sorting layouts; this task has none")
    robustness, reward = execution_of(pose_noise, tracking_noise, latency, randomize_physics,
                                      rtg_alpha, rtg_beta, rtg_n)
    rocobench_refusals(sim, disturb, robustness, open_loop)
    kinds, watching = closed_loop_of(disturb, open_loop, look_every, task.value)
    if parallel and task.value != "sort":
        raise SgdtError("--parallel runs cube sorting's plans (three arms); the two-arm tasks' "
                        "plans run one step at a time")
    where = backend_of(backend, workers, address)
    with progress() as bar:
        job = bar.add_task("evaluating", total=episodes * len(checkpoint))
        report = run([str(c) for c in checkpoint], task.value, n_items, episodes, seed,
                     progress=lambda: bar.advance(job), backend=where, rtg=rtg.value,
                     change=change, unseen=unseen, robustness=robustness, reward=reward,
                     disturb=kinds, monitor=watching is not None, monitor_config=watching,
                     layout=layout, parallel=parallel, sim=sim.value,
                     rocobench=str(rocobench) if rocobench else None)
    js, md = write(report, out)
    stdout(to_markdown(report))
    stdout(f"wrote {js} and {md}")
