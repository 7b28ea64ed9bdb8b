"""The settings of ``sgdt distill-planner``: which problems to learn from, the LoRA's shape and
the optimiser's schedule."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

from sgdt.errors import InputError
from sgdt.symbolic.splits import TRAIN

TRAIN_SEED_LIMIT = TRAIN.stop  # seeds from here on are held out for evaluation
# sandwich by recipe length, and every other family by its name
TASK_CHOICES = ("sandwich-5", "sandwich-6", "sandwich-8", "grocery", "sort")


def cpu_has_bf16() -> bool:
    """Whether this CPU multiplies bfloat16 natively (AVX-512 BF16 or AMX, from Linux's CPU
    flags; False where they cannot be read)."""
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as f:
            flags = set(f.read().split())
    except OSError:
        return False
    return bool(flags & {"avx512_bf16", "amx_bf16"})


@dataclass
class DistillConfig:
    """Settings of ``sgdt distill-planner``; each field's docstring is its help text."""

    tasks: tuple[str, ...] = ("sandwich-5", "sandwich-6", "grocery")
    """Problem families to train on (sandwich-8 is left out for a zero-shot column; sort is
    cube sorting's any-placement layouts, RoCo's own being held out)."""
    problems: int = 1200
    """Training problems, spread over the tasks in turn."""
    seed: int = 0
    """First problem seed; each next problem takes the next seed, passing over problems that an
    evaluation set has (all below 10000)."""
    steps: int = 1200
    """Optimiser steps of one problem each (the data repeats once exhausted)."""
    rank: int = 16
    """LoRA rank."""
    alpha: float = 32.0
    """LoRA alpha (the update is scaled by alpha / rank)."""
    lr: float = 3e-4
    """Peak learning rate (AdamW, linear warm-up, cosine decay to 10 %)."""
    warmup: int = 30
    """Warm-up steps."""
    weight_decay: float = 0.0
    """AdamW weight decay on the LoRA weights."""
    changed_share: float = 0.5
    """Share of sandwich problems with 1 to 3 changed items."""
    guided_share: float = 0.3
    """Share of grocery problems with slot guidance."""
    targets: str = "canonical"
    """canonical (an optimal plan in stack/packing order) or fd (Fast Downward's plan)."""
    model: Optional[str] = None
    """Base GGUF; default the embedded Gemma 3 270M."""
    checkpoint_every: int = 100
    """Steps between checkpoints."""
    threads: int = 0
    """Torch threads (0: torch's default, all cores or $OMP_NUM_THREADS)."""
    bf16: Optional[bool] = None
    """bfloat16 autocast for the matrix products: about 2x faster on CPUs with AVX-512 BF16 or
    AMX, about 5x slower on CPUs without (emulated); default: on exactly where the CPU has it."""
    init: Optional[str] = None
    """Start from the LoRA weights of an earlier distill-planner --out folder or of an adapter
    GGUF such as checkpoints/planner-lora (fine-tuning; same rank)."""
    prompts: Optional[str] = None
    """Prompts folder the training prompts are rendered from (default: the installed prompts/);
    the planner must then be run with the same --prompts."""
    midtask_share: float = 0.0
    """Share of problems posed from a perceived mid-task state instead of their initial one:
    the scene after the expert met a disturbance (knock, drop or move, in turn), as the closed
    loop replans from it; the target is the natural optimal plan from there."""
    midtask_held_share: float = 0.0
    """Share of those mid-task problems posed from a state in which an arm holds an item,
    where the expert's episode reaches one (else from the first state it replans from)."""
    retarget_share: float = 0.0
    """Share of the problems of a family with goal variants (sort) posed with another goal:
    the same table with other target panels, so the model learns to read the goal and sees
    plans of every length (RoCo's goal has long plans only on RoCo's held-out layouts)."""

    compile_share: float = 0.0
    """Share of problems that teach the guidance compiler instead of the planner: an
    operator's sentence about the problem and the edits it means (sgdt.symbolic.guidance);
    1 trains the compiler's own adapter (checkpoints/guidance-lora)."""
    exclude_guidance: tuple[str, ...] = ()
    """Held-out paraphrase files (TOML, as benchmarks/guidance/) whose sentences the compile
    examples never say: an instruction that reads as one of them, any names filled in, is
    drawn again."""

    def check(self) -> None:
        """InputError (exit 2) for a setting that cannot be trained on."""
        bad = [t for t in self.tasks if t not in TASK_CHOICES]
        if bad:
            raise InputError(f"unknown task {bad[0]!r}; choose from {', '.join(TASK_CHOICES)}")
        if not self.tasks:
            raise InputError("no task to train on")
        if "sort" in self.tasks and (self.compile_share or self.midtask_share):
            raise InputError("--compile-share and --midtask-share are not available for sort "
                             "yet (no guidance language and no PyBullet scene of it)")
        if self.problems < 1 or self.steps < 1 or self.rank < 1:
            raise InputError("--problems, --steps and --rank must be positive")
        if self.seed < 0 or self.seed + self.problems > TRAIN_SEED_LIMIT:
            # (held-out problems passed over take more seeds: training_problems checks those)
            raise InputError(f"training seeds must stay below {TRAIN_SEED_LIMIT} "
                             f"(seed {self.seed} + {self.problems} problems)")
        if self.prompts:
            from sgdt.planner.prompts import prompts_folder

            prompts_folder(self.prompts)
        for name in ("midtask_share", "midtask_held_share", "compile_share", "retarget_share"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise InputError(f"--{name.replace('_', '-')} must be a fraction in [0, 1]")
        if self.retarget_share:
            from sgdt.symbolic.tasks import family

            if not any(family(t.split("-")[0]).offers_goal_variants for t in self.tasks):
                raise InputError("--retarget-share poses problems with another goal, which no "
                                 "family of --tasks offers (sort does)")
        for path in self.exclude_guidance:
            from sgdt.planner.distill.guidance import held_out_patterns

            held_out_patterns((path,))  # InputError for a missing or malformed file
        if self.targets not in ("canonical", "fd"):
            raise InputError("--targets must be canonical or fd")
