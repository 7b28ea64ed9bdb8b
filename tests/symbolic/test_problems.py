"""The problem generator: every problem solvable, optimal length 2 x items (sandwich) and 12
(grocery), layouts and orders as RoCoBench and the paper describe them."""

from __future__ import annotations

import math

import pytest

from sgdt.data import domain_path
from sgdt.errors import InputError
from sgdt.symbolic.pddl import parse_task
from sgdt.symbolic.problem import spec_from_layout
from sgdt.symbolic.problems import (FOODS, GROCERY_CELLS, LEFT_PANELS, RECIPES, RIGHT_PANELS,
                                    ROCOBENCH_BASES, UNSEEN_FOODS, canonical_plan, generate)
from sgdt.symbolic.solve import solve
from sgdt.symbolic.validate import validate

SEEDS = range(10)


def task_of(spec):
    return parse_task(domain_path(spec.domain).read_text(), spec.to_pddl())


@pytest.mark.slow
@pytest.mark.parametrize("items", [5, 6, 8])
def test_sandwich_solvable_with_optimal_length_2n(items):
    orders = set()
    for seed in SEEDS:
        spec = generate("sandwich", items=items, seed=seed)
        task = task_of(spec)
        solution = solve(task)
        assert solution.optimal and solution.length == 2 * items == spec.optimal_length
        assert validate(task, canonical_plan(spec).text()).valid
        assert spec.order[0] == "bread_slice1" and spec.order[-1] == "bread_slice2"
        assert sorted(spec.order) == sorted(RECIPES[spec.recipe])
        orders.add(spec.order)
        sides = [spec.owners[f] for f in FOODS]
        assert sides.count("dave") == 4 and sides.count("chad") == 4
        for food in FOODS:
            x, y = spec.positions[food]
            panels = LEFT_PANELS if spec.owners[food] == "dave" else RIGHT_PANELS
            assert min(math.hypot(x - px, y - py) for px, py in panels) <= 0.025 * math.sqrt(2)
        assert spec_from_layout(spec.to_pddl()) == spec
    assert len(orders) > 3  # the middle really is shuffled by the seed


@pytest.mark.slow
@pytest.mark.parametrize("items,change", [(5, 1), (5, 3), (6, 2)])
def test_changed_items_are_outside_the_base_recipe(items, change):
    for seed in range(8):
        spec = generate("sandwich", items=items, change=change, seed=seed)
        base = RECIPES[spec.recipe]
        assert len([f for f in spec.order if f not in base]) == change
        assert len(set(spec.order)) == items
        assert solve(task_of(spec)).length == 2 * items


@pytest.mark.parametrize("items,change", [(5, 3), (6, 3), (6, 1)])
def test_unseen_foods_replace_changed_items_on_the_table_and_in_the_plan(items, change):
    """With ``unseen``, the changed items are foods no training episode has; each lies where
    the food it replaces would have lain, the problem declares exactly the foods on the
    table, and the problem is solvable at 2n and rebuilds the same spec."""
    for seed in range(4):
        known = generate("sandwich", items=items, change=1, seed=seed)
        spec = generate("sandwich", items=items, change=change, seed=seed, unseen=True)
        swapped = [f for f in spec.order if f not in RECIPES[spec.recipe]]
        assert len(swapped) == change and set(swapped) <= set(UNSEEN_FOODS)
        assert spec.unseen == tuple(f for f in UNSEEN_FOODS if f in swapped)
        gone = [f for f in FOODS if f not in spec.objects]
        assert len(gone) == change and not set(gone) & set(spec.order)
        assert len(spec.objects) == 8 and set(spec.positions) == set(spec.objects)
        task = task_of(spec)
        assert sorted(str(o) for o in task.problem.all_objects
                      if o.type.name == "food") == sorted(spec.objects)
        assert solve(task).length == 2 * items
        assert validate(task, canonical_plan(spec).text()).valid
        assert spec_from_layout(spec.to_pddl()) == spec
        assert "u-s" in spec.name and "u-s" not in known.name
    with pytest.raises(InputError, match="4 unseen foods, so at most 4"):
        generate("sandwich", items=8, change=5, seed=0, unseen=True)


@pytest.mark.slow
def test_grocery_alternates_closest_first_and_is_solvable():
    for seed in SEEDS:
        spec = generate("grocery", seed=seed)
        assert solve(task_of(spec)).length == 12
        assert validate(task_of(spec), canonical_plan(spec).text()).valid
        left = dict(spec.positions)
        for turn, item in enumerate(spec.order):
            robot = ("alice", "bob")[turn % 2]
            assert spec.owners[item] == robot
            bx, by, _ = ROCOBENCH_BASES[robot]
            nearest = min(math.hypot(x - bx, y - by) for x, y in left.values())
            assert math.isclose(math.hypot(left[item][0] - bx, left[item][1] - by), nearest)
            del left[item]
        cells = {min(GROCERY_CELLS, key=lambda c: math.hypot(c[0] - p[0], c[1] - p[1]))
                 for p in spec.positions.values()}
        assert len(cells) == 6  # six distinct grid cells


def test_grocery_out_of_turn_pick_is_invalid():
    spec = generate("grocery", seed=1)
    plan = canonical_plan(spec).verbs()
    # Bob takes his first item before Alice has packed hers
    verdict = validate(task_of(spec), "\n".join([plan[2], plan[3]]))
    assert verdict.failed_step == 1 and "exists" in verdict.unsatisfied[0]


def test_seeds_reproduce_and_differ():
    assert generate("sandwich", items=6, seed=3) == generate("sandwich", items=6, seed=3)
    assert generate("grocery", seed=3).positions != generate("grocery", seed=4).positions


@pytest.mark.parametrize("kwargs,message", [
    (dict(items=7), "5, 6 or 8"), (dict(items=5, recipe="ham"), "has 6 items"),
    (dict(items=8, change=1), "at most 0"), (dict(items=5, recipe="pizza"), "unknown recipe"),
])
def test_bad_generator_arguments(kwargs, message):
    with pytest.raises(InputError, match=message):
        generate("sandwich", **kwargs)


@pytest.mark.slow
def test_random_plans_are_valid_optimal_and_varied():
    import numpy as np

    from sgdt.symbolic.problems import random_plan

    interleaved, slots = 0, set()
    for seed in range(15):
        for kwargs in (dict(items=5), dict(items=6), dict(items=8)):
            spec = generate("sandwich", seed=seed, **kwargs)
            plan = random_plan(spec, np.random.default_rng(seed)).verbs()
            verdict = validate(task_of(spec), "\n".join(plan))
            assert verdict.valid and verdict.plan_length == spec.optimal_length, verdict.reason
            interleaved += any(a.startswith("PICK") and b.startswith("PICK")
                               for a, b in zip(plan, plan[1:]))
        spec = generate("grocery", seed=seed)
        plan = random_plan(spec, np.random.default_rng(seed)).verbs()
        assert validate(task_of(spec), "\n".join(plan)).valid and len(plan) == 12
        slots.add(plan[1].split()[-1])
    assert interleaved > 10 and len(slots) > 2  # not only the canonical plan
