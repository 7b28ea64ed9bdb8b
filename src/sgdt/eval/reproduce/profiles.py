"""What a reproduction run is sized by (``Profile``, the named ``PROFILES``) and the recipe
constants every profile shares: the expert's perturbations and the first held-out seed."""

from __future__ import annotations

from dataclasses import dataclass, field

from sgdt.symbolic.splits import TEST

HELD_OUT = TEST.start
"""First seed of the test split, where every reported evaluation starts (training seeds are
below it; the validation split, for choices, starts at 20000: sgdt.symbolic.splits)."""

PERTURB = dict(noise=0.005, detour=0.15, hesitate=0.08, miss=0.3)
"""The expert's perturbations in every recipe: the shipped checkpoints' (scripts/retrain/*.sh
pass them to ``sgdt collect`` through :func:`perturb_flags`) and the jobs' own, so that their
data hashes agree."""


def perturb_flags() -> str:
    """``PERTURB`` as ``sgdt collect`` options, for the retrain scripts."""
    return " ".join(f"--{name} {value}" for name, value in PERTURB.items())


@dataclass(frozen=True)
class Profile:
    """A run's sizes: the episodes, steps and samples of every study (``report.json`` records
    them)."""

    name: str
    """The profile's name in ``PROFILES`` (``--profile``)."""
    episodes: int
    """Held-out episodes per evaluation cell."""
    collect: int
    """Expert episodes per task and size for a pre-training recipe (the default's: 150)."""
    steps: int
    """Pre-training steps (the default's recipe: 6000)."""
    finetune_steps: int
    """Fine-tuning steps per few-shot point at most, lr 3e-4 from the pre-trained model."""
    samples: tuple[int, ...]
    """Few-shot fine-tuning sample counts (episodes of the new task)."""
    finetune_seeds: tuple[int, ...]
    """Fine-tuning seeds per few-shot point."""
    steps_per_sample: int = 0
    """Fine-tuning steps per new-task episode, up to ``finetune_steps`` (0: always
    ``finetune_steps``), so that every point makes as many passes over its episodes: a long
    fine-tune overfits a few episodes. The paper profile's value was chosen on validation
    episodes (seeds 20000 and above), not the held-out ones (see
    benchmarks/results/reproduce/README.md)."""
    replay: int = 1
    """Episodes of the pre-training task replayed per new-task episode in a few-shot
    fine-tune (0: the new task's alone): without them the fine-tuned tool reaches its
    subgoal but does not land, and runs out of steps (the measurements are in
    benchmarks/results/reproduce/README.md)."""
    table1: dict = field(default_factory=dict)
    """Table 1's cells: planner variant (a name of ``sgdt.eval.table1.VARIANTS``) -> decoding
    -> problems per task."""
    planner_tasks: tuple[str, ...] = ("sandwich-5", "sandwich-6", "sandwich-8", "grocery",
                                      "sandwich-changed", "grocery-guided",
                                      "grocery-compiled")
    """Table 1's tasks."""
    sort_collect: int = 900
    """Table 2's sorting row: expert episodes of its data (scripts/retrain/retrain-sort.sh)."""
    sort_steps: int = 8000
    """Table 2's sorting row: training steps of its GCDT (the same script's)."""
    table1_sort: tuple[str, ...] = ()
    """Table 1's variants that also plan sorting (sort, sort-roco): those whose adapter is
    each family's own (the no-digest ones change the two-arm families' prompts only)."""
    shipped: bool = False
    """Reuse a shipped checkpoint whose recorded data and config match the job's."""
    horizon: int = 20
    """Control steps per subgoal before an evaluation episode is cut short (the env's h)."""


PROFILES = {
    "smoke": Profile("smoke", episodes=2, collect=2, steps=20, finetune_steps=10,
                     samples=(1, 2), finetune_seeds=(0,), steps_per_sample=6,
                     table1={"default": {"free": 1}}, horizon=1,
                     planner_tasks=("sandwich-5",), sort_collect=2, sort_steps=20),
    "paper": Profile("paper", episodes=100, collect=150, steps=6000, finetune_steps=3000,
                     samples=(1, 5, 10, 20, 30, 40, 50, 60, 70, 80, 90, 100),
                     finetune_seeds=(0, 1), steps_per_sample=25,
                     table1={"default": {"free": 20, "grammar": 20, "state": 20},
                             "none": {"free": 20, "grammar": 20, "state": 20},
                             "default-no-digest": {"free": 20},
                             "no-digest": {"free": 20}},
                     table1_sort=("default", "none"), shipped=True),
}
"""``smoke`` runs every study's path on tiny sizes (its numbers mean nothing; Table 1 is one
cell: the shipped adapter, free decoding, one problem); ``paper`` uses the
shipped recipes and 100 held-out episodes per cell, and wrote the committed results."""


def finetune_steps(p: Profile, n: int) -> int:
    """A few-shot point's fine-tuning steps for ``n`` new-task episodes."""
    return min(p.finetune_steps, p.steps_per_sample * n) if p.steps_per_sample \
        else p.finetune_steps
