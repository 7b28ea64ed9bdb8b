"""The three seed splits, and the content keys that keep them apart by what a problem *is*.

Seeds below 10000 train, 10000-19999 are the test split (touched only to report) and
20000-29999 the validation split (every choice: defaults, recipes, checkpoint selection). A seed
number alone does not keep a problem out of training: there are only 1,260 distinct 5-item
sandwich problems and 720 grocery ones, so a training seed and a test seed often draw the same
problem. Two keys say when two episodes are the same:

- :func:`problem_key`: what the planner's prompt says (the task, the order the items must go
  in, who each object belongs to, the operator's guidance); the problem's name and its layout
  do not reach the prompt. A family may key a problem up to renaming (cube sorting: a layout
  and its mirror image). The planner's training problems exclude the evaluation problems'
  keys.
- :func:`layout_key`: what the GCDT sees of an episode beyond that: which grid cell each object
  was drawn near (the jitter within a cell is continuous and never repeats). Every GCDT
  training set excludes the evaluation episodes' layout keys.

The evaluation sets are the first :data:`RESERVED` seeds of the test and the validation split
in every family an evaluation draws from (:func:`evaluation_families`); a study that evaluates
more episodes than that still runs, and its report says which of them are not reserved.
"""

from __future__ import annotations

from functools import lru_cache

from sgdt.errors import InputError
from sgdt.symbolic.problems import BIN_SLOTS, TaskSpec, generate
from sgdt.symbolic.tasks import loaded, names

TRAIN = range(0, 10000)
TEST = range(10000, 20000)
VALIDATION = range(20000, 30000)
SPLITS = {"train": TRAIN, "test": TEST, "validation": VALIDATION}

RESERVED = 100
"""Evaluation problems per family and split whose content training never draws: the first
``RESERVED`` seeds of the test and of the validation split (a Table 2 cell's 100 episodes)."""



def evaluation_families() -> tuple[dict, ...]:
    """Every generator call an evaluation makes, as ``generate`` keywords, from every registered
    family's :attr:`~sgdt.symbolic.tasks.TaskFamily.evaluations` (for the two-arm families: the
    planner's Table 1 families and the GCDT's Table 2, zero-shot and changed-item cells)."""
    return tuple({"task": fam.name, **options} for fam in loaded()
                 for options in fam.evaluations)


def split_of(seed: int) -> str:
    """``train``, ``test`` or ``validation``; InputError for a seed beyond them."""
    for name, seeds in SPLITS.items():
        if seed in seeds:
            return name
    raise InputError(f"seed {seed} is in no split (train below {TEST.start}, test "
                     f"{TEST.start}-{TEST.stop - 1}, validation {VALIDATION.start}-"
                     f"{VALIDATION.stop - 1})")


def split_label(seed: int) -> str:
    """:func:`split_of` for a report: ``none`` for a seed beyond the splits."""
    try:
        return split_of(seed)
    except InputError:
        return "none"


def problem_key(spec: TaskSpec, guidance: str | None = None) -> tuple:
    """What the planner's prompt says about ``spec`` (its family's
    :meth:`~sgdt.symbolic.tasks.TaskFamily.prompt_key`) and the operator's guidance: equal keys,
    prompts equal but for the problem's name (or, where the family says so, the same problem
    with its objects renamed)."""
    return (*spec.family.prompt_key(spec), " ".join(guidance.split()) if guidance else None)


def layout_key(spec: TaskSpec) -> tuple:
    """What an episode is beyond its prompt: the cell each object lies in (its family's
    :meth:`~sgdt.symbolic.tasks.TaskFamily.layout_key`)."""
    return spec.family.layout_key(spec)


def _family_specs(options: dict, seeds: range):
    kwargs = dict(options)
    task = kwargs.pop("task")
    for seed in seeds:
        try:
            yield generate(task, seed=seed, **kwargs)
        except InputError:  # a change the recipe cannot take (6 items have two foods outside)
            return


def evaluation_seeds(split: str) -> range:
    """The reserved seeds of ``test`` or ``validation``."""
    start = SPLITS[split].start
    return range(start, start + RESERVED)


def reserved(seeds: range) -> bool:
    """Whether every seed of an evaluation is reserved (:func:`evaluation_seeds`), so that no
    training set has the content of any of its problems."""
    try:
        split = split_of(seeds.start)
    except InputError:
        return False
    if split == "train":
        return False
    kept = evaluation_seeds(split)
    return kept.start <= seeds.start and seeds.stop <= kept.stop


def reserved_keys() -> tuple[frozenset, frozenset]:
    """(problem keys, layout keys) of every reserved evaluation problem of both splits,
    guided grocery problems' keys with their guidance and without it (of the families
    registered now)."""
    return _reserved_keys(names())


@lru_cache(maxsize=4)
def _reserved_keys(_families: tuple[str, ...]) -> tuple[frozenset, frozenset]:
    problems, layouts = set(), set()
    for split in ("test", "validation"):
        for options in evaluation_families():
            for spec in _family_specs(options, evaluation_seeds(split)):
                problems.add(problem_key(spec))
                layouts.add(layout_key(spec))
                if spec.task == "grocery":
                    problems.add(problem_key(spec, slot_guidance_of(spec)[0]))
    return frozenset(problems), frozenset(layouts)


def slot_guidance_of(spec: TaskSpec) -> tuple[str, str]:
    """(the guidance sentence, its slot's PUT line) Table 1's guided grocery column gives a
    grocery problem: an item and a slot drawn from the problem's seed."""
    import numpy as np

    rng = np.random.default_rng([spec.seed, 11])
    item = spec.order[int(rng.integers(len(spec.order)))]
    slot = BIN_SLOTS[int(rng.integers(len(BIN_SLOTS)))]
    return f"Put the {item} in {slot}.", f"PUT {spec.owners[item]} {item} {slot}"


def held_out_problem(spec: TaskSpec, guidance: str | None = None) -> bool:
    """Whether a training problem shares its content with an evaluation problem (it must not
    be trained on): its key with its guidance, or without it, is reserved."""
    problems, _ = reserved_keys()
    return problem_key(spec) in problems or problem_key(spec, guidance) in problems


def held_out_layout(spec: TaskSpec) -> bool:
    """Whether a training episode lays out the scene as an evaluation episode does."""
    return layout_key(spec) in reserved_keys()[1]


def training_seeds(task: str, episodes: int, seed: int, **kwargs) -> tuple[list[int], list[int]]:
    """(the first ``episodes`` training seeds from ``seed`` whose episode layout no evaluation
    episode has, the seeds passed over): ``generate(task, seed=s, **kwargs)`` draws each.
    InputError when they would run past the training split."""
    if seed < 0 or seed >= TRAIN.stop:
        raise InputError(f"training episodes come from seeds below {TRAIN.stop}, not {seed} "
                         f"(test {TEST.start}-{TEST.stop - 1} and validation "
                         f"{VALIDATION.start}-{VALIDATION.stop - 1} are held out)")
    used, skipped = [], []
    s = seed
    while len(used) < episodes:
        if s >= TRAIN.stop:
            raise InputError(f"{episodes} training episodes from seed {seed} run past seed "
                             f"{TRAIN.stop - 1}, the last of the training split")
        (skipped if held_out_layout(generate(task, seed=s, **kwargs)) else used).append(s)
        s += 1
    return used, skipped
