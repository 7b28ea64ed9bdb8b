"""Perception to symbols, in the real PyBullet scene: hand-built scenes for every predicate of
both domains (items set down, grasped, stacked, packed, knocked off, moved across, blocked,
gone, then left to settle), the problem each state writes and what Fast Downward makes of it,
stability under 5 mm of pose noise, and undisturbed expert episodes, after each of whose
subgoals the scene shows what the plan says that step leaves."""

from __future__ import annotations

import numpy as np
import pytest

from sgdt.data import domain_path
from sgdt.errors import InputError, UnsolvableError
from sgdt.monitor.expect import expected_states
from sgdt.monitor.perceive import _reaches, perceive
from sgdt.sim.constraints import load_rules
from sgdt.sim.env import CollabEnv
from sgdt.sim.expert import Expert
from sgdt.sim.layout import (BIN_CENTER, BIN_HALF, BOARD_CENTER, BOARD_HALF, TABLE_TOP,
                             half_height, slot_position)
from sgdt.sim.scene import Scene
from sgdt.sim.layout import SLOT_TOLERANCE
from sgdt.tasks.sandwich.monitor import HEIGHT_BAND
from sgdt.symbolic.pddl import parse_task
from sgdt.symbolic.problem import Problem
from sgdt.symbolic.problems import BIN_SLOTS, canonical_plan, generate
from sgdt.symbolic.solve import solve

pytestmark = pytest.mark.sim

BOARD_TOP = BOARD_CENTER[2] + BOARD_HALF[2]
BIN_FLOOR = BIN_CENTER[2] + BIN_HALF[2]
SETTLE = 240  # substeps (1 s): a hand-built scene is left to come to rest
# recipe b1, bacon, cheese, tomato, b2: the cheese lies on bacon, the narrowest footprint (3.5 cm)
SANDWICH = generate("sandwich", recipe="bacon", items=5, seed=1)
GROCERY = generate("grocery", seed=0)  # order cereal, banana, bread, apple, milk, soda_can


def _place(scene, name: str, xyz, yaw: float = 0.0) -> None:
    c = scene.client
    c.resetBasePositionAndOrientation(scene.bodies[name], tuple(xyz),
                                      c.getQuaternionFromEuler((0.0, 0.0, yaw)))
    c.resetBaseVelocity(scene.bodies[name], (0, 0, 0), (0, 0, 0))


def _on_table(scene, name: str, x: float, y: float) -> None:
    _place(scene, name, (x, y, TABLE_TOP + half_height(name) + 0.002))


def _stack(scene, items, dx: dict | None = None) -> None:
    """``items`` flat on the board's centre, each on the one before (shifted by ``dx`` in x)."""
    z = BOARD_TOP
    for name in items:
        h = half_height(name)
        _place(scene, name, (BOARD_CENTER[0] + (dx or {}).get(name, 0.0), BOARD_CENTER[1],
                             z + h + 0.001))
        z += 2 * h + 0.001


def _in_slot(scene, name: str, slot: str, dy: float = 0.0) -> None:
    x, y, _ = slot_position(slot)
    _place(scene, name, (x, y + dy, BIN_FLOOR + half_height(name) + 0.002))


def _foreign_box(scene, xyz, half=(0.04, 0.04, 0.04)) -> int:
    """A box that is no item of the task (a ``block``), settled where it is put."""
    c, p = scene.client, scene.p
    shape = c.createCollisionShape(p.GEOM_BOX, halfExtents=half)
    return c.createMultiBody(0.2, shape, -1, tuple(xyz))


def _drop(scene, arm: str) -> str:
    """The held item let go of where it is, as a drop's first moment: the grasp is gone."""
    item, cid, _ = scene.grasps.pop(arm)
    scene.client.removeConstraint(cid)
    return item


@pytest.fixture
def sandwich():
    scene = Scene(SANDWICH)
    yield scene
    scene.close()


@pytest.fixture
def grocery():
    scene = Scene(GROCERY)
    yield scene
    scene.close()


def _problem(spec) -> Problem:
    return Problem.of(spec)


def _plan_from(state, spec):
    """Fast Downward's optimal plan from the state's problem (which must parse as is)."""
    text = state.to_problem(spec)
    domain = domain_path(spec.domain).read_text()
    return solve(parse_task(domain, text, "<domain>", "<perceived>"), timeout=60).plan


# -- the scene as generated -----------------------------------------------------------------------

@pytest.mark.parametrize("spec", [SANDWICH, GROCERY], ids=["sandwich", "grocery"])
def test_the_first_scene_is_the_problems_initial_state(spec):
    scene = Scene(spec)
    try:
        state = perceive(scene)
    finally:
        scene.close()
    assert state.facts == expected_states(_problem(spec).pddl, [])[0]
    assert state.missing == state.unreachable == state.blocked == ()
    assert set(state.positions) == set(spec.objects)


# -- sandwich: holding, gripper-free, on, top, on-table, belongs-to ------------------------------

def test_a_grasped_item_is_held_and_the_other_gripper_is_free(sandwich):
    sandwich.attach("dave", "bread_slice1")
    sandwich.settle(24)
    state = perceive(sandwich)
    assert state.holds("holding", "dave", "bread_slice1")
    assert not state.holds("gripper-free", "dave") and state.holds("gripper-free", "chad")
    assert not state.holds("on-table", "bread_slice1")
    assert state.holds("belongs-to", "bread_slice1", "dave")  # a held item keeps its owner
    assert state.holds("top", "cutting_board")


def test_a_three_item_stack_is_on_on_on_with_its_top(sandwich):
    _stack(sandwich, SANDWICH.order[:3], {"cheese": 0.012})  # the cheese 1.2 cm off the bacon
    sandwich.settle(SETTLE)
    state = perceive(sandwich)
    assert state.of("on") == sorted([("bread_slice1", "cutting_board"),
                                     ("bacon", "bread_slice1"), ("cheese", "bacon")])
    assert state.of("top") == [("cheese",)]
    assert sorted(i for (i,) in state.of("on-table")) == sorted(
        i for i in SANDWICH.objects if i not in SANDWICH.order[:3])
    # from here: the tomato, then the top slice
    assert sorted(s.verb() for s in _plan_from(state, SANDWICH)) == [
        "PICK chad tomato", "PICK dave bread_slice2", "PUT chad tomato cheese",
        "PUT dave bread_slice2 tomato"]


def test_a_completed_stack_reaches_the_goal_as_the_strict_check_passes_it():
    env = CollabEnv(task="sandwich", problem=SANDWICH)
    env.reset(seed=0)
    try:
        _stack(env.scene, SANDWICH.order)
        env.scene.settle(SETTLE)
        state = perceive(env)
        goal = expected_states(_problem(SANDWICH).pddl, canonical_plan(SANDWICH))[-1]
        assert env.physical_success()
        assert state.facts == goal
        assert _plan_from(state, SANDWICH) == ()
    finally:
        env.close()


def test_the_knocked_off_top_lies_loose_where_it_fell_and_the_one_below_is_the_top(sandwich):
    _stack(sandwich, SANDWICH.order[:3])
    _on_table(sandwich, "cheese", 0.6, 0.2)  # knocked onto chad's side
    sandwich.settle(SETTLE)
    state = perceive(sandwich)
    assert state.of("top") == [("bacon",)] and not state.holds("on", "cheese", "bacon")
    assert state.holds("on-table", "cheese")
    assert state.holds("belongs-to", "cheese", "chad")  # the spec gave it to dave
    plan = [s.verb() for s in _plan_from(state, SANDWICH)]
    assert {"PICK chad cheese", "PUT chad cheese bacon"} <= set(plan) and len(plan) == 6


def test_an_item_beside_the_stack_on_the_board_is_loose_and_keeps_its_owner(sandwich):
    """Both arms reach the board: the spec's owner keeps what lies there, even at the other
    arm's end of it. Neither item lying on the board beside the stack is on anything."""
    _stack(sandwich, SANDWICH.order[:2])
    cheese, tomato = (0.0, BOARD_CENTER[1] - 0.16), (0.05, BOARD_CENTER[1] + 0.16)
    rules = load_rules("sandwich", None, ("chad", "dave"))
    for x, y in (cheese, tomato):
        assert all(_reaches(rules, "sandwich", r, np.array([x, y, BOARD_TOP + 0.01]))
                   for r in ("chad", "dave"))
    _place(sandwich, "cheese", (*cheese, BOARD_TOP + 0.006))  # dave's, at chad's end
    _place(sandwich, "tomato", (*tomato, BOARD_TOP + 0.006))  # chad's, at dave's end
    sandwich.settle(SETTLE)
    state = perceive(sandwich)
    assert state.of("top") == [("bacon",)]
    assert state.holds("on-table", "cheese") and state.holds("on-table", "tomato")
    assert state.holds("belongs-to", "cheese", "dave")
    assert state.holds("belongs-to", "tomato", "chad")


def test_a_first_slice_at_the_boards_edge_out_of_one_arms_reach_is_loose(sandwich):
    """A dropped slice that slid to the board's end past dave's workspace is not the
    stack's base (dave could put nothing on it): it is loose, for an arm that reaches it to
    pick and put down again; at the board's centre it is the base."""
    edge = (0.15, BOARD_CENTER[1], BOARD_TOP + half_height("bread_slice1") + 0.001)
    _place(sandwich, "bread_slice1", edge)
    sandwich.settle(SETTLE)
    state = perceive(sandwich)
    assert state.holds("on-table", "bread_slice1") and state.of("top") == [("cutting_board",)]
    assert state.holds("belongs-to", "bread_slice1", "chad")  # dave does not reach it there
    assert "PUT chad bread_slice1 cutting_board" in [
        s.verb() for s in _plan_from(state, SANDWICH)]
    _place(sandwich, "bread_slice1", (0.0, *edge[1:]))
    sandwich.settle(SETTLE)
    assert perceive(sandwich).of("top") == [("bread_slice1",)]


def test_the_next_item_beside_the_stack_at_its_height_is_not_on_it(sandwich):
    """The bacon lies on the board beside the bottom slice, its underside 3 cm below the
    slice's top: within the height band, so the footprint alone says it is not on it."""
    _stack(sandwich, ["bread_slice1"])
    _place(sandwich, "bacon", (0.0, BOARD_CENTER[1] + 0.13, BOARD_TOP + 0.006))
    sandwich.settle(SETTLE)
    gap = sandwich.position("bacon")[2] - half_height("bacon") - sandwich.top("bread_slice1")[2]
    assert abs(gap) < HEIGHT_BAND
    state = perceive(sandwich)
    assert state.of("top") == [("bread_slice1",)] and state.holds("on-table", "bacon")


def test_an_item_out_of_recipe_order_is_not_stacked(sandwich):
    """The cheese lies on the bottom slice where the bacon should: the stack's top is the
    slice, the cheese is loose (to be picked and put again)."""
    _stack(sandwich, ["bread_slice1", "cheese"])
    sandwich.settle(SETTLE)
    state = perceive(sandwich)
    assert state.of("on") == [("bread_slice1", "cutting_board")]
    assert state.of("top") == [("bread_slice1",)] and state.holds("on-table", "cheese")


def test_an_item_the_recipe_no_longer_has_on_the_stack_is_its_top():
    """Guidance left the cheese out after it was put on the bacon: it is on the stack (not on
    the table, which would let a plan put the tomato 'on the bacon', onto the cheese), so no
    plan from here reaches the changed goal."""
    from dataclasses import replace

    spec = replace(SANDWICH, order=tuple(i for i in SANDWICH.order if i != "cheese"))
    scene = Scene(SANDWICH)
    try:
        _stack(scene, ["bread_slice1", "bacon", "cheese"])
        scene.settle(SETTLE)
        state = perceive(scene, spec)
    finally:
        scene.close()
    assert ("cheese", "bacon") in state.of("on") and state.of("top") == [("cheese",)]
    assert not state.holds("on-table", "cheese")
    with pytest.raises(UnsolvableError):
        _plan_from(state, spec)


def test_an_item_in_the_air_over_the_stack_does_not_rest_on_it(sandwich):
    """Over the bacon but farther above it than the height band: caught as it falls."""
    _stack(sandwich, SANDWICH.order[:2])
    sandwich.settle(SETTLE)
    top = sandwich.top("bacon")[2]
    _place(sandwich, "cheese", (BOARD_CENTER[0], BOARD_CENTER[1],
                                top + half_height("cheese") + HEIGHT_BAND + 0.02))
    state = perceive(sandwich)
    assert state.of("top") == [("bacon",)] and state.holds("on-table", "cheese")
    sandwich.settle(SETTLE)  # and once it has landed
    assert perceive(sandwich).of("top") == [("cheese",)]


@pytest.mark.parametrize("item,xy,owner", [("cucumber", (-0.6, 0.8), "dave"),
                                           ("ham", (0.6, 0.2), "chad"),
                                           ("ham", (-0.6, 0.8), "dave")])
def test_ownership_follows_where_an_item_lies_now(sandwich, item, xy, owner):
    _on_table(sandwich, item, *xy)
    sandwich.settle(SETTLE)
    state = perceive(sandwich)
    assert state.of("belongs-to") == sorted(
        (i, owner if i == item else SANDWICH.owners[i]) for i in SANDWICH.objects)


def test_a_dropped_item_lies_loose_where_it_landed_and_the_gripper_is_free(sandwich):
    sandwich.attach("dave", "cheese")
    sandwich.settle(24)
    _drop(sandwich, "dave")
    _on_table(sandwich, "cheese", 0.4, 0.2)  # it fell onto chad's side
    sandwich.settle(SETTLE)
    state = perceive(sandwich)
    assert state.holds("gripper-free", "dave") and state.holds("on-table", "cheese")
    assert state.holds("belongs-to", "cheese", "chad")


def test_an_item_no_arm_reaches_has_no_owner_and_no_plan_needs_it(sandwich):
    _on_table(sandwich, "tomato", 1.5, 0.5)  # past chad's workspace (x <= 1.3)
    _on_table(sandwich, "ham", 0.6, 0.8)  # past chad's (y <= 0.7) and right of dave's
    sandwich.settle(SETTLE)
    state = perceive(sandwich)
    assert state.unreachable == ("tomato", "ham")
    assert [o for i, o in state.of("belongs-to") if i in ("tomato", "ham")] == []
    assert state.holds("on-table", "tomato")
    assert "; perceived: no arm reaches: tomato, ham" in state.to_problem(SANDWICH)
    with pytest.raises(UnsolvableError):
        _plan_from(state, SANDWICH)


def test_an_item_gone_from_the_scene_has_no_fact(sandwich):
    """Removed from the world, or fallen off the table: either way no fact names it."""
    sandwich.client.removeBody(sandwich.bodies.pop("tomato"))
    _place(sandwich, "cheese", (2.0, 0.5, TABLE_TOP))  # off the table's end: it falls
    sandwich.settle(SETTLE)
    state = perceive(sandwich)
    assert state.missing == ("cheese", "tomato")
    assert not any(set(f[1:]) & {"cheese", "tomato"} for f in state.dynamic)
    assert state.of("next-item")  # the recipe still names them: its goal is unreachable
    with pytest.raises(UnsolvableError):
        _plan_from(state, SANDWICH)


# -- grocery: holding, in, packed, slot-free, on-table, belongs-to --------------------------------

def test_packed_items_are_in_their_slots_and_the_held_one_is_held(grocery):
    _in_slot(grocery, "cereal", "bin_front_left")
    _in_slot(grocery, "banana", "bin_back_right", dy=0.02)
    grocery.settle(SETTLE)
    grocery.attach("alice", "bread")
    grocery.settle(24)
    state = perceive(grocery)
    assert state.of("in") == [("banana", "bin_back_right"), ("cereal", "bin_front_left")]
    assert state.of("packed") == [("banana",), ("bin",), ("cereal",)]
    assert state.of("slot-free") == sorted((s,) for s in BIN_SLOTS
                                           if s not in ("bin_front_left", "bin_back_right"))
    assert state.holds("holding", "alice", "bread") and state.holds("gripper-free", "bob")
    assert state.of("on-table") == [("apple",), ("milk",), ("soda_can",)]
    assert state.of("belongs-to") == sorted(GROCERY.owners.items())  # both arms reach it all
    plan = _plan_from(state, GROCERY)  # the bread must be packed before the apple is picked
    assert plan[0].verb().startswith("PUT alice bread") and len(plan) == 7


def test_a_grocery_item_only_one_arm_reaches_is_that_arms(grocery):
    _on_table(grocery, "soda_can", 0.9, 0.2)  # beside the bin, out of bob's reach
    grocery.settle(SETTLE)
    state = perceive(grocery)
    assert state.holds("belongs-to", "soda_can", "alice")
    assert GROCERY.owners["soda_can"] == "bob"
    assert len(_plan_from(state, GROCERY)) == 12


def test_an_item_between_two_slots_or_knocked_out_is_loose_and_frees_its_slot(grocery):
    _in_slot(grocery, "cereal", "bin_front_left", dy=0.085)  # halfway to the back row
    _in_slot(grocery, "banana", "bin_front_middle")
    grocery.settle(SETTLE)
    assert perceive(grocery).holds("in", "banana", "bin_front_middle")
    _on_table(grocery, "banana", -0.5, 0.6)  # knocked back onto the table
    grocery.settle(SETTLE)
    state = perceive(grocery)
    assert state.of("in") == [] and state.of("packed") == [("bin",)]
    assert state.holds("on-table", "cereal") and state.holds("on-table", "banana")
    assert len(state.of("slot-free")) == 6


def test_a_foreign_object_in_a_free_slot_blocks_it(grocery):
    _in_slot(grocery, "cereal", "bin_front_left")
    x, y, _ = slot_position("bin_back_middle")
    _foreign_box(grocery, (x, y, BIN_FLOOR + 0.042))
    _foreign_box(grocery, (-0.5, 0.8, TABLE_TOP + 0.042))  # on the table: in no slot
    grocery.settle(SETTLE)
    state = perceive(grocery)
    assert state.blocked == ("bin_back_middle",)
    assert not state.holds("slot-free", "bin_back_middle")
    assert len(state.of("slot-free")) == 4
    assert "; perceived: a foreign object occupies: bin_back_middle" in \
        state.to_problem(GROCERY)
    with pytest.raises(UnsolvableError):  # six items, five slots
        _plan_from(state, GROCERY)


def test_a_large_foreign_object_over_a_slots_centre_blocks_it(grocery):
    x, y, _ = slot_position("bin_front_right")
    _foreign_box(grocery, (x - 0.07, y, BIN_FLOOR + 0.03), half=(0.09, 0.05, 0.03))
    grocery.settle(SETTLE)
    assert perceive(grocery).blocked == ("bin_front_right",)


# -- the problem a state writes --------------------------------------------------------------------

def test_the_problem_has_the_specs_objects_and_goal_and_the_state_as_init(sandwich):
    _stack(sandwich, SANDWICH.order[:2])
    sandwich.attach("dave", "cheese")
    sandwich.settle(SETTLE)
    state = perceive(sandwich)
    text = state.to_problem(SANDWICH)
    assert "sgdt-layout" not in text and "sgdt-spec" not in text
    task = parse_task(domain_path(SANDWICH.domain).read_text(), text)
    own = _problem(SANDWICH).pddl
    assert task.name == own.name + "-now"
    assert {o.name for o in task.problem.all_objects} == {o.name for o in own.problem.all_objects}
    assert [str(g) for g in task.problem.goals] == [str(g) for g in own.problem.goals]
    facts = {(p, *a) for p, args in task.initial_facts().items() for a in args}
    assert facts == state.facts
    assert "PUT dave cheese bacon" in [s.verb() for s in _plan_from(state, SANDWICH)]
    with pytest.raises(ValueError, match="sandwich state"):
        state.to_problem(GROCERY)


# -- pose noise ------------------------------------------------------------------------------------

def _mid_sandwich(scene) -> None:
    """Three items stacked (the cheese on the narrow bacon), the tomato held, the top slice
    moved to the other side, the cucumber loose on the board."""
    _stack(scene, SANDWICH.order[:3])
    _on_table(scene, "bread_slice2", 0.6, 0.2)
    _place(scene, "cucumber", (0.05, 0.32, BOARD_TOP + 0.006))
    scene.settle(SETTLE)
    scene.attach("chad", "tomato")
    scene.settle(24)


def _mid_grocery(scene) -> None:
    """Three items packed, one held, a foreign object in a slot."""
    for item, slot in zip(GROCERY.order[:3], BIN_SLOTS):
        _in_slot(scene, item, slot)
    x, y, _ = slot_position("bin_back_right")
    _foreign_box(scene, (x, y, BIN_FLOOR + 0.042))
    scene.settle(SETTLE)
    scene.attach("bob", "apple")
    scene.settle(24)


@pytest.mark.parametrize("task", ["sandwich", "grocery"])
def test_no_fact_flickers_at_5_mm_of_pose_noise(task):
    spec = SANDWICH if task == "sandwich" else GROCERY
    scene = Scene(spec)
    try:
        (_mid_sandwich if task == "sandwich" else _mid_grocery)(scene)
        exact = perceive(scene)
        rng = np.random.default_rng(0)
        seen = [perceive(scene, pose_noise=0.005, rng=rng) for _ in range(200)]
    finally:
        scene.close()
    assert exact.of("on-table") and (exact.of("on") or exact.of("in"))  # a mixed scene
    assert [s for s in seen if s != exact] == []
    # the noise was there: no two perceptions put the items in the same place
    assert len({s.positions[spec.order[0]] for s in seen}) == 200


def test_pose_noise_is_drawn_from_the_rng_and_can_overwhelm_the_margins(sandwich):
    _mid_sandwich(sandwich)
    exact = perceive(sandwich)
    assert exact.positions["bacon"] == tuple(sandwich.position("bacon"))
    a = perceive(sandwich, pose_noise=0.005, rng=np.random.default_rng(7))
    b = perceive(sandwich, pose_noise=0.005, rng=np.random.default_rng(7))
    assert a.positions == b.positions != exact.positions
    rng = np.random.default_rng(0)
    wild = {perceive(sandwich, pose_noise=0.05, rng=rng).facts for _ in range(20)}
    assert len(wild) > 1  # 5 cm of noise is past every margin: the stack flickers


# -- hysteresis: a fact the plan expects holds near its threshold ---------------------------------

def _looks(scene, n: int = 100, prior=None, noise: float = 0.005) -> list:
    rng = np.random.default_rng(3)
    return [perceive(scene, pose_noise=noise, rng=rng, prior=prior, hysteresis=3.0)
            for _ in range(n)]


def _at_tolerance(grocery) -> None:
    """The milk stands in its slot with its centre 2 mm inside the slot's tolerance."""
    _in_slot(grocery, "milk", "bin_front_left", dy=SLOT_TOLERANCE - 0.002)
    grocery.settle(SETTLE)


def test_an_item_at_its_slots_tolerance_flickers_without_a_prior(grocery):
    _at_tolerance(grocery)
    assert perceive(grocery).holds("in", "milk", "bin_front_left")
    inside = [s.holds("in", "milk", "bin_front_left") for s in _looks(grocery)]
    assert 5 < sum(inside) < 95  # one threshold on one perception: at its edge it flips


def test_the_slot_the_plan_expects_holds_near_its_tolerance(grocery):
    _at_tolerance(grocery)
    prior = perceive(grocery).facts  # what the plan expects: the milk in its slot
    looks = _looks(grocery, prior=prior)
    assert all(s.holds("in", "milk", "bin_front_left") for s in looks)
    assert all(s.facts == prior for s in looks)


def test_a_slot_the_plan_does_not_expect_is_read_at_its_own_tolerance(grocery):
    """The prior widens only what it holds: the milk expected loose is not kept out of its
    slot, so a disturbance the plan does not foresee is not overlooked."""
    _at_tolerance(grocery)
    exact = perceive(grocery)
    prior = (exact.facts - {("in", "milk", "bin_front_left"), ("packed", "milk")}) \
        | {("on-table", "milk")}
    inside = [s.holds("in", "milk", "bin_front_left") for s in _looks(grocery, prior=prior)]
    assert 5 < sum(inside) < 95


def test_cheese_near_the_bacons_edge_stays_on_it_while_the_plan_expects_it(sandwich):
    # bacon is 35 mm wide each way of its centre: the cheese's centre 31 mm off is 0.6
    # deviations of the difference of two perceptions inside its edge
    _stack(sandwich, SANDWICH.order[:3])
    c = sandwich.client
    (x, y, z), _ = c.getBasePositionAndOrientation(sandwich.bodies["cheese"])
    _place(sandwich, "cheese", (x, y + 0.031, z))
    sandwich.settle(SETTLE)
    exact = perceive(sandwich)
    assert exact.holds("on", "cheese", "bacon") and exact.holds("top", "cheese")
    assert 5 < sum(s.holds("on", "cheese", "bacon") for s in _looks(sandwich)) < 95
    assert all(s.facts == exact.facts for s in _looks(sandwich, prior=exact.facts))


def test_an_owner_the_plan_expects_keeps_an_item_at_its_workspaces_edge(sandwich):
    """The tomato on the board 2 mm inside its owner's box, where the other arm reaches it
    too: past the edge it is the other's."""
    owner = SANDWICH.owners["tomato"]
    box = load_rules("sandwich", None, ("chad", "dave")).workspace[owner]
    edge = box[0][0] + 0.002 if owner == "chad" else box[0][1] - 0.002
    _place(sandwich, "tomato", (edge, 0.35, BOARD_TOP + half_height("tomato") + 0.002))
    sandwich.settle(SETTLE)
    exact = perceive(sandwich)
    assert exact.holds("belongs-to", "tomato", owner) and exact.holds("on-table", "tomato")
    assert 5 < sum(s.holds("belongs-to", "tomato", owner) for s in _looks(sandwich)) < 95
    assert all(s.holds("belongs-to", "tomato", owner)
               for s in _looks(sandwich, prior=exact.facts))


def test_without_noise_the_prior_changes_nothing(grocery):
    _in_slot(grocery, "milk", "bin_front_left", dy=SLOT_TOLERANCE + 0.002)  # just out of it
    grocery.settle(SETTLE)
    out = perceive(grocery)
    assert out.holds("on-table", "milk")
    inside = (out.facts - {("on-table", "milk")}) \
        | {("in", "milk", "bin_front_left"), ("packed", "milk")}
    for prior in (inside, out.facts, frozenset()):
        assert perceive(grocery, prior=prior, hysteresis=3.0) == out
        assert perceive(grocery, pose_noise=0.0, prior=prior, hysteresis=3.0) == out


def test_hysteresis_is_off_by_default(grocery):
    _at_tolerance(grocery)
    prior = perceive(grocery).facts
    rng = np.random.default_rng(3)
    inside = [perceive(grocery, pose_noise=0.005, rng=rng, prior=prior).holds(
        "in", "milk", "bin_front_left") for _ in range(100)]
    assert 5 < sum(inside) < 95


def test_a_steadier_look_averages_the_noise_away(grocery):
    """The milk 4 mm inside its slot's tolerance, no prior: one look puts it out about one
    time in five; the mean of 25 (1 mm of noise) never does."""
    _in_slot(grocery, "milk", "bin_front_left", dy=SLOT_TOLERANCE - 0.004)
    grocery.settle(SETTLE)
    assert perceive(grocery).holds("in", "milk", "bin_front_left")
    rng = np.random.default_rng(5)
    one = [perceive(grocery, pose_noise=0.005, rng=rng) for _ in range(100)]
    steady = [perceive(grocery, pose_noise=0.005, rng=rng, looks=25) for _ in range(100)]
    assert sum(not s.holds("in", "milk", "bin_front_left") for s in one) > 10
    assert all(s.holds("in", "milk", "bin_front_left") for s in steady)
    spread = np.std([s.positions["milk"][0] for s in steady])
    assert 0.0007 < spread < 0.0013  # 5 mm over the square root of 25


@pytest.mark.parametrize("looks,hysteresis,name", [
    (0, 3.0, "looks"), (1.5, 3.0, "looks"), (True, 3.0, "looks"), (1, -1.0, "hysteresis"),
    (1, float("inf"), "hysteresis")])
def test_bad_looks_or_hysteresis_are_refused(sandwich, looks, hysteresis, name):
    with pytest.raises(InputError, match=name):
        perceive(sandwich, pose_noise=0.005, looks=looks, hysteresis=hysteresis)


@pytest.mark.parametrize("prior", ["on cheese bacon", 3, [("on", 1)], [["on", "cheese"]]])
def test_a_prior_that_is_not_facts_is_refused_even_without_noise(sandwich, prior):
    with pytest.raises(InputError, match="prior must be facts"):
        perceive(sandwich, prior=prior)


def test_a_state_serves_as_its_facts_for_a_prior(sandwich):
    exact = perceive(sandwich)
    rng_a, rng_b = np.random.default_rng(1), np.random.default_rng(1)
    assert perceive(sandwich, pose_noise=0.005, rng=rng_a, prior=exact, hysteresis=3.0) == \
        perceive(sandwich, pose_noise=0.005, rng=rng_b, prior=exact.facts, hysteresis=3.0)


@pytest.mark.parametrize("noise", [-0.001, float("nan"), True, "5mm"])
def test_a_bad_noise_level_is_refused(sandwich, noise):
    with pytest.raises(InputError, match="pose_noise"):
        perceive(sandwich, pose_noise=noise)


def test_an_env_before_reset_has_nothing_to_perceive():
    env = CollabEnv(task="sandwich", problem=SANDWICH)
    with pytest.raises(InputError, match="reset"):
        perceive(env)


# -- undisturbed expert episodes -------------------------------------------------------------------

@pytest.mark.parametrize("spec", [SANDWICH, GROCERY], ids=["sandwich", "grocery"])
def test_after_every_subgoal_of_an_expert_episode_the_scene_is_what_the_plan_predicts(spec):
    """The canonical plan, run by the noise-free expert: after each completed subgoal the
    perceived facts are the validator's state after that step, exactly, and so at 5 mm of
    pose noise (ten looks each)."""
    plan = canonical_plan(spec)
    expected = expected_states(_problem(spec).pddl, plan)
    env = CollabEnv(task=spec.task, problem=spec, plan=plan)
    env.reset(seed=0)
    expert, rng = Expert(env), np.random.default_rng(0)
    seen = {0: [perceive(env)]}
    try:
        while env.k < len(plan) and env.t < env.h * len(plan):
            k = env.k
            env.step(expert.act())
            if env.k > k:
                seen[env.k] = [perceive(env)] + [perceive(env, pose_noise=0.005, rng=rng)
                                                 for _ in range(10)]
        report = env.report()
    finally:
        env.close()
    assert report["success"] and sorted(seen) == list(range(len(plan) + 1))
    wrong = {k: [sorted(s.facts ^ expected[k]) for s in looks if s.facts != expected[k]]
             for k, looks in seen.items()}
    assert {k: w for k, w in wrong.items() if w} == {}
