"""The LLM planner's commands: ``evaluate-planner`` scores it (Table 1), ``distill-planner``
trains its LoRA adapter on Fast Downward's optimal plans."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Optional

import typer

from sgdt.cli._common import (PLANNER, address_option, backend_of, backend_option, progress,
                              stdout)
from sgdt.cli._options import Config
from sgdt.errors import SgdtError

DISTILL = Config("sgdt.planner.distill.config", "DistillConfig")


def evaluate_planner(
    tasks: str = typer.Option("sandwich-5,sandwich-6,sandwich-8,grocery",
                              help="Comma-separated: sandwich-5, sandwich-6, sandwich-8, "
                              "grocery, sandwich-changed, grocery-guided, grocery-compiled, "
                              "sort, sort-roco, "
                              "sort-far (a cube handed over twice)."),
    problems: int = typer.Option(10, help="Problems per task."),
    seed: int = typer.Option(1000, help="First problem seed (seeds seed..seed+N-1)."),
    decoding: str = typer.Option("free,grammar,state", help="Comma-separated decoding modes."),
    model: Optional[str] = PLANNER.option("model"),
    adapter: Optional[str] = PLANNER.option("adapter"),
    max_replans: int = PLANNER.option("max_replans"),
    prompts: Optional[str] = PLANNER.option("prompts"),
    out: Path = typer.Option(Path("runs/planner"), help="Folder for the report files."),
    append: bool = typer.Option(False, help="Add these rows to the report already in --out "
                                            "(rows of the same task, decoding and adapter are "
                                            "replaced)."),
    workers: int = typer.Option(1, help="Processes or Ray CPUs (0: all cores); with more than "
                                "one, each worker's llama.cpp runs one thread."),
    backend: str = backend_option(),
    address: Optional[str] = address_option(),
) -> None:
    """Table 1: accuracy, replans, fallback rate and speed of the LLM planner per task."""
    from sgdt.eval.table1 import TASKS, evaluate_planner as run, write_report
    from sgdt.planner.loop import DECODINGS

    task_list = [t.strip() for t in tasks.split(",") if t.strip()]
    modes = [d.strip() for d in decoding.split(",") if d.strip()]
    for name in task_list:
        if name not in TASKS:
            raise SgdtError(f"unknown task {name!r}; choose from {', '.join(TASKS)}")
    for mode in modes:
        if mode not in DECODINGS:
            raise SgdtError(f"unknown decoding {mode!r}; choose from {', '.join(DECODINGS)}")
    if problems < 1:
        raise SgdtError("--problems must be at least 1")
    where = backend_of(backend, workers, address)
    total = len(task_list) * len(modes) * problems * max(1, len(
        [a for a in (adapter or "default").split(",") if a.strip()]))
    with progress() as bar:
        job = bar.add_task("planning", total=total)

        def step(message: str) -> None:
            bar.update(job, advance=1, description=message[:60])

        report = run(task_list, problems, seed, modes, model, max_replans, progress=step,
                     adapter=adapter, backend=where, prompts=prompts)
    js, md = write_report(report, out, append=append)
    stdout(f"wrote {js} and {md}")


def distill_planner(
    out: Path = typer.Option(..., "--out", help="Folder for adapter.gguf, training.json and the "
                                                "checkpoint."),
    tasks: str = DISTILL.option("tasks"),
    problems: int = DISTILL.option("problems"),
    seed: int = DISTILL.option("seed"),
    steps: int = DISTILL.option("steps"),
    rank: int = DISTILL.option("rank"),
    alpha: float = DISTILL.option("alpha"),
    lr: float = DISTILL.option("lr"),
    changed_share: float = DISTILL.option("changed_share"),
    guided_share: float = DISTILL.option("guided_share"),
    targets: str = DISTILL.option("targets"),
    model: Optional[str] = DISTILL.option("model"),
    checkpoint_every: int = DISTILL.option("checkpoint_every"),
    init: Optional[Path] = DISTILL.option("init"),
    warmup: int = DISTILL.option("warmup"),
    prompts: Optional[str] = DISTILL.option("prompts"),
    bf16: Optional[bool] = DISTILL.option("bf16"),
    midtask_share: float = DISTILL.option("midtask_share"),
    midtask_held_share: float = DISTILL.option("midtask_held_share"),
    compile_share: float = DISTILL.option("compile_share"),
    retarget_share: float = DISTILL.option("retarget_share"),
    exclude_guidance: str = DISTILL.option("exclude_guidance"),
    resume: bool = typer.Option(False, help="Continue the checkpoint in --out."),
) -> None:
    """Distil Fast Downward's optimal plans into a LoRA adapter (GGUF) for the LLM planner."""
    from sgdt.planner.distill import DistillConfig, distill

    cfg = DistillConfig(tasks=tuple(t.strip() for t in tasks.split(",") if t.strip()),
                        problems=problems, seed=seed, steps=steps, rank=rank, alpha=alpha, lr=lr,
                        changed_share=changed_share, guided_share=guided_share, targets=targets,
                        model=model, checkpoint_every=checkpoint_every, warmup=warmup,
                        init=str(init) if init else None, prompts=prompts, bf16=bf16,
                        midtask_share=midtask_share, midtask_held_share=midtask_held_share,
                        compile_share=compile_share, retarget_share=retarget_share,
                        exclude_guidance=tuple(p.strip() for p in exclude_guidance.split(",")
                                               if p.strip()))
    midtask = None
    if midtask_share:  # perceived states come from the closed loop, in the simulator
        from sgdt.monitor.midtask import perceived_problem as midtask
    with progress(remaining=True) as bar:
        jobs: dict[str, int] = {}

        def show(phase: str, done: int, total: int, info: dict) -> None:
            if phase not in jobs:
                jobs[phase] = bar.add_task(phase, total=total)
            text = f"{phase} loss {info['loss']:.4f}" if "loss" in info else phase
            bar.update(jobs[phase], completed=done, description=text)

        result = distill(cfg, out, resume=resume, progress=show,
                         command="sgdt " + " ".join(sys.argv[1:]), midtask=midtask)
    stdout(f"wrote {result.adapter} ({result.steps} steps, final loss "
           f"{sum(result.losses[-20:]) / max(1, len(result.losses[-20:])):.4f}, "
           f"{result.seconds:.0f} s)")
