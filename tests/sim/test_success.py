"""The strict placement check that ``success`` means, against RoCo's contact check kept beside
it: hand-built scenes in the real PyBullet scene of the env (items set down, then left to
settle) that the contact check passes and the strict one fails (a sandwich item leaning on the
side of the one before it, one lying under it; a grocery item between two slots, two items in
one slot), a footprint that follows an item's turn and tilt, and expert episodes that still
succeed."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sgdt.sim.env import CollabEnv, collision_summary
from sgdt.sim.expert import run_episode
from sgdt.sim.layout import BOARD_CENTER, BOARD_HALF, SHAPES, half_height, slot_position
from sgdt.sim.geometry import over
from sgdt.sim.layout import SLOT_TOLERANCE
from sgdt.symbolic.problems import BIN_SLOTS, generate

pytestmark = pytest.mark.sim

BOARD_TOP = BOARD_CENTER[2] + BOARD_HALF[2]
SETTLE = 240  # substeps (1 s): the hand-built scenes are left to come to rest


def _place(scene, name: str, xyz, rpy=(0.0, 0.0, 0.0)) -> None:
    c = scene.client
    c.resetBasePositionAndOrientation(scene.bodies[name], tuple(xyz),
                                      c.getQuaternionFromEuler(rpy))
    c.resetBaseVelocity(scene.bodies[name], (0, 0, 0), (0, 0, 0))


def _stack(scene, items, dy: dict | None = None) -> float:
    """``items`` flat on the board's centre, each on the one before (shifted by ``dy`` in y);
    the height of the top."""
    z = BOARD_TOP
    for name in items:
        h = half_height(name)
        _place(scene, name, (BOARD_CENTER[0], BOARD_CENTER[1] + (dy or {}).get(name, 0.0), z + h))
        z += 2 * h
    return z


def _judged(env) -> dict:
    env.scene.settle(SETTLE)
    report = env.report()
    assert report["placement_success"] == (not report["placement_faults"])
    return report


@pytest.fixture(scope="module")
def sandwich():
    env = CollabEnv(task="sandwich", items=5)
    env.reset(seed=0)
    # the recipe these scenes are built for: a wide cheese under the top slice
    assert env.task_spec.order == ("bread_slice1", "tomato", "beef_patty", "cheese",
                                   "bread_slice2")
    yield env
    env.close()


@pytest.fixture(scope="module")
def grocery():
    env = CollabEnv(task="grocery")
    yield env
    env.close()


def test_a_stack_in_recipe_order_passes_both_checks(sandwich):
    sandwich.reset(seed=0)
    _stack(sandwich.scene, sandwich.task_spec.order, {"cheese": 0.015})
    report = _judged(sandwich)
    assert report["placement_success"] and report["contact_success"], report["placement_faults"]


def test_an_item_leaning_on_the_side_of_the_one_before_it_is_not_stacked(sandwich):
    """The top slice stands on the board, 30 degrees from it, its underside on the cheese's
    edge: it touches the cheese, so the contact check passes, but its centre is beside it."""
    sandwich.reset(seed=0)
    scene, order = sandwich.scene, sandwich.task_spec.order
    top = _stack(scene, order[:-1], {"cheese": 0.015})  # the cheese stands out 1.5 cm
    edge = BOARD_CENTER[1] + 0.015 + SHAPES["cheese"][1]
    tilt = math.radians(30)
    reach = (top - BOARD_TOP) / math.sin(tilt)  # along the underside, from the board to the edge
    low = np.array([0.0, edge + reach * math.cos(tilt), BOARD_TOP])  # its corner on the board
    along, up = np.array([0, -math.cos(tilt), math.sin(tilt)]), np.array([0, math.sin(tilt),
                                                                           math.cos(tilt)])
    half = SHAPES["bread_slice2"]
    _place(scene, "bread_slice2", low + half[1] * along + half[2] * up, (-tilt, 0, 0))
    report = _judged(sandwich)
    assert scene.touching("bread_slice2", "cheese")
    assert report["contact_success"]
    assert not report["placement_success"] and not report["success"]
    assert "bread_slice2: its centre is not over cheese" in report["placement_faults"]
    summary = collision_summary([report])
    assert summary["placement_success_rate"] == 0.0 and summary["contact_success_rate"] == 1.0


def test_an_item_under_the_one_before_it_is_not_stacked(sandwich):
    """The top slice lies on the board beside the stack and the cheese bridges from the beef
    patty down onto it: each touches the one before it, but the slice lies under the cheese."""
    sandwich.reset(seed=0)
    scene, order = sandwich.scene, sandwich.task_spec.order
    top = _stack(scene, order[:-2])
    edge = BOARD_CENTER[1] + SHAPES["beef_patty"][1]
    _place(scene, "bread_slice2", (0.0, edge + 0.005 + SHAPES["bread_slice2"][1],
                                   BOARD_TOP + half_height("bread_slice2")))
    _place(scene, "cheese", (0.0, edge + 0.03, top + half_height("cheese") + 0.001))
    report = _judged(sandwich)
    assert scene.touching("cheese", "beef_patty") and scene.touching("bread_slice2", "cheese")
    assert scene.position("bread_slice2")[2] < scene.position("cheese")[2]
    assert report["contact_success"] and not report["placement_success"]
    assert "bread_slice2: not above cheese" in report["placement_faults"]


def _slot(slot: str, dy: float = 0.0) -> tuple[float, float]:
    x, y, _ = slot_position(slot)
    return x, y + dy


def _pack(env, where: dict) -> dict:
    """Every grocery item set down upright in the bin at its xy of ``where``; the report."""
    env.reset(seed=0)
    floor = slot_position(BIN_SLOTS[0])[2]
    for name, (x, y) in where.items():
        _place(env.scene, name, (x, y, floor + half_height(name) + 0.001))
    return _judged(env)


def test_every_item_in_a_slot_of_its_own_passes_both_checks(grocery):
    report = _pack(grocery, {name: _slot(slot) for name, slot in
                             zip(generate("grocery", seed=0).order, BIN_SLOTS)})
    assert report["placement_success"] and report["contact_success"], report["placement_faults"]


def test_an_item_between_two_slots_is_in_none(grocery):
    """The cereal box halfway between the front-left slot and the back-left one: in the bin,
    so the contact check passes, but in no slot."""
    left, back = _slot("bin_front_left"), _slot("bin_back_left")
    report = _pack(grocery, {"cereal": (left[0], (left[1] + back[1]) / 2), "milk": back,
                             "banana": _slot("bin_front_middle"),
                             "apple": _slot("bin_back_middle"), "bread": _slot("bin_front_right"),
                             "soda_can": _slot("bin_back_right")})
    assert report["contact_success"] and not report["placement_success"]
    assert [f for f in report["placement_faults"] if f.startswith("cereal: in no slot")]
    assert math.dist(left, back) / 2 > SLOT_TOLERANCE


def test_two_items_in_one_slot_are_not_packed(grocery):
    """The banana and the cereal box side by side in the front-left slot (the back-right one
    left empty): each lies in a slot, but the same one."""
    report = _pack(grocery, {"banana": _slot("bin_front_left", -0.021),
                             "cereal": _slot("bin_front_left", 0.023),
                             "milk": _slot("bin_back_left"), "apple": _slot("bin_front_middle"),
                             "bread": _slot("bin_back_middle"),
                             "soda_can": _slot("bin_front_right")})
    assert report["contact_success"] and not report["placement_success"]
    assert report["placement_faults"] == ["bin_front_left holds banana, cereal"]


def test_the_footprint_follows_the_items_turn_and_tilt():
    """A point beside the centre is over a flat item and not over the same item turned (the
    bacon strip, 12 by 7 cm) or stood up on its edge (a slice of bread; the onion rings, a
    cylinder), as their shapes in the scene say."""
    env = CollabEnv(task="sandwich", items=5, change=3, unseen=True)
    for seed in range(20):
        env.reset(seed=seed)
        if "onion_rings" in env.task_spec.objects and "bacon" in env.task_spec.objects:
            break
    else:
        pytest.fail("no seed with the bacon and the onion rings")
    scene = env.scene
    try:
        for name, offset, turn in (("bacon", (0.05, 0.0), (0, 0, math.pi / 2)),
                                   ("bread_slice1", (0.0, 0.05), (math.radians(80), 0, 0)),
                                   ("onion_rings", (0.0, 0.04), (math.radians(80), 0, 0))):
            centre = np.array([0.0, 0.5, 0.5])  # in the air: only the pose matters here
            point = centre + np.array([*offset, 0.0])
            _place(scene, name, centre)
            assert over(scene, name, point), name
            _place(scene, name, centre, turn)
            assert not over(scene, name, point), name
            assert over(scene, name, centre), name
    finally:
        env.close()


@pytest.mark.parametrize("task,items,seed", [("sandwich", 5, 3), ("grocery", 6, 0)])
def test_an_expert_episode_still_succeeds(task, items, seed):
    env = CollabEnv(task=task, items=items)
    report = run_episode(env, seed=seed)
    env.close()
    assert report["success"] and report["placement_success"] and report["contact_success"]
    assert report["placement_faults"] == []
    summary = collision_summary([report])
    assert summary["placement_success_rate"] == summary["contact_success_rate"] == 1.0


def test_an_item_that_guidance_leaves_out_must_stay_out_of_the_bin():
    """With the cereal left out of the packing (operator guidance), the other five in their
    slots pass, wherever the cereal lies outside the bin; the cereal in the sixth slot fails
    both checks."""
    from sgdt.symbolic.guidance import Edit, apply
    from sgdt.symbolic.problem import Problem

    spec = generate("grocery", seed=0)
    guided = apply(Problem(spec), [Edit("OMIT", ("cereal",))])
    env = CollabEnv(task="grocery", problem=guided)
    try:
        five = {n: _slot(s) for n, s in zip(guided.spec.order, BIN_SLOTS)}
        report = _pack(env, five)
        assert report["placement_success"] and report["contact_success"], \
            report["placement_faults"]
        report = _pack(env, {**five, "cereal": _slot(BIN_SLOTS[5])})
        assert report["placement_faults"] == ["cereal (left out of the packing) is in the bin"]
        assert not report["contact_success"]
    finally:
        env.close()
