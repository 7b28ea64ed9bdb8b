"""The splits are disjoint by content, not only by seed number: the planner's training problems
and the GCDT's training episodes, regenerated from the shipped recipes, share no content key with
any evaluation problem or episode (regenerated here the way the evaluations draw them)."""

from __future__ import annotations

import pytest

from sgdt.errors import InputError
from sgdt.eval.table1 import TASKS, guidance_for, problem_for
from sgdt.planner.distill import DistillConfig, training_problems
from sgdt.symbolic.problems import generate
from sgdt.symbolic.splits import (RESERVED, TEST, VALIDATION, evaluation_seeds, layout_key,
                                  problem_key, split_of, training_seeds)

# the shipped adapter's two stages (scripts/retrain/retrain-planner.sh) and the execution
# replans' stages 3a and 3b (scripts/retrain/retrain-planner-midtask.sh)
PLANNER_STAGES = (
    DistillConfig(tasks=("sandwich-5", "sandwich-6", "grocery"), problems=450, seed=0,
                  changed_share=0.5, guided_share=0.3),
    DistillConfig(tasks=("grocery", "grocery", "sandwich-5", "sandwich-6"), problems=100,
                  seed=600, changed_share=0.5, guided_share=0.8),
    DistillConfig(tasks=("sandwich-5", "sandwich-6", "grocery"), problems=150, seed=1000,
                  changed_share=0.3, guided_share=0.3, midtask_share=0.6),
    DistillConfig(tasks=("sandwich-5", "sandwich-6", "sandwich-8", "grocery"), problems=320,
                  seed=2000, changed_share=0.3, guided_share=0.3, midtask_share=0.8),
    # cube sorting's (scripts/retrain/retrain-planner-sort.sh): a problem is its layout up to
    # renaming, so a training layout whose mirror image is evaluated is passed over too
    DistillConfig(tasks=("sort",), problems=450, seed=0, retarget_share=0.5),
)
# every GCDT training set of scripts/retrain/ and the reproduction's recipes:
# (task, items, episodes, first seed)
GCDT_SETS = (("sandwich", 5, 150, 0), ("sandwich", 6, 150, 1000), ("sandwich", 8, 150, 2000),
             ("grocery", 6, 300, 3000), ("grocery", 6, 450, 4000), ("sandwich", 5, 200, 5000))


def evaluation_problems() -> set:
    """Table 1's problems of every family on both splits' reserved seeds, with guidance."""
    keys = set()
    for split in ("test", "validation"):
        for family in TASKS:
            for seed in evaluation_seeds(split):
                spec = problem_for(family, seed)
                keys.add(problem_key(spec, guidance_for(family, spec)[0]))
    return keys


def evaluation_layouts() -> set:
    """The GCDT evaluations' episodes (Table 2, zero-shot, changed items, few-shot)."""
    keys = set()
    for split in ("test", "validation"):
        for seed in evaluation_seeds(split):
            keys.add(layout_key(generate("grocery", seed=seed)))
            for n in (5, 6, 8):
                for change in (0, 1, 2, 3):
                    for unseen in (False, True) if change else (False,):
                        try:
                            spec = generate("sandwich", items=n, change=change, seed=seed,
                                            unseen=unseen)
                        except InputError:
                            continue
                        keys.add(layout_key(spec))
    return keys


def test_seed_splits():
    assert split_of(0) == split_of(9999) == "train"
    assert split_of(10000) == split_of(19999) == "test"
    assert split_of(20000) == split_of(29999) == "validation"
    with pytest.raises(InputError):
        split_of(30000)
    assert evaluation_seeds("test") == range(TEST.start, TEST.start + RESERVED)
    assert evaluation_seeds("validation") == range(VALIDATION.start, VALIDATION.start + RESERVED)


def test_planner_training_problems_share_no_content_with_evaluation():
    held_out = evaluation_problems()
    for cfg in PLANNER_STAGES:
        kept, skipped = training_problems(cfg)
        assert len(kept) == cfg.problems and skipped  # the seed range alone would overlap
        for p in kept:
            spec = p.spec()
            guidance = p.guidance(spec)
            assert problem_key(spec) not in held_out, (p, "its problem is evaluated")
            assert problem_key(spec, guidance and guidance[0]) not in held_out, p
        # what was passed over was passed over for a reason
        for p in skipped:
            spec = p.spec()
            guidance = p.guidance(spec)
            assert (problem_key(spec) in held_out
                    or problem_key(spec, guidance and guidance[0]) in held_out
                    or _in_gcdt_only_families(spec)), p
    # the two stages train on different problems
    seeds = [{p.seed for p in training_problems(cfg)[0]} for cfg in PLANNER_STAGES]
    assert not seeds[0] & seeds[1]


def _in_gcdt_only_families(spec) -> bool:
    """Whether a problem is held out for the GCDT's evaluation families (changed counts Table 1
    does not draw) rather than Table 1's."""
    from sgdt.symbolic.splits import reserved_keys

    return problem_key(spec) in reserved_keys()[0]


def test_gcdt_training_episodes_share_no_layout_with_evaluation():
    held_out = evaluation_layouts()
    passed_over = 0
    for task, items, episodes, seed in GCDT_SETS:
        kwargs = {"items": items} if task == "sandwich" else {}
        seeds, skipped = training_seeds(task, episodes, seed, **kwargs)
        assert len(seeds) == episodes and seeds[0] >= seed and max(seeds) < TEST.start
        assert not {layout_key(generate(task, seed=s, **kwargs)) for s in seeds} & held_out
        assert all(layout_key(generate(task, seed=s, **kwargs)) in held_out for s in skipped)
        passed_over += len(skipped)
    assert passed_over  # grocery layouts repeat: 450 episodes meet some evaluation layouts


def test_training_seeds_stay_in_the_training_split():
    with pytest.raises(InputError, match="below 10000"):
        training_seeds("grocery", 1, 10000)
    with pytest.raises(InputError, match="run past"):
        training_seeds("grocery", 10, 9995)
    with pytest.raises(InputError, match="below 10000"):
        DistillConfig(seed=10000).check()
