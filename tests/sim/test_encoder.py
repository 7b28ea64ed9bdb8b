"""The plan encoder and the observations: each subgoal puts the acting arm on its point and the
other at rest, and the paper's state holds the tools, every object and the flag."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sgdt.sim.encoder import encode_plan
from sgdt.sim.env import CollabEnv
from sgdt.errors import InputError
from sgdt.symbolic.plan import Plan, Step
from sgdt.symbolic.problems import canonical_plan, generate
from sgdt.sim.layout import ARMS, half_height

pytestmark = pytest.mark.sim


def test_encoder_puts_acting_arm_on_the_point_and_the_other_at_rest():
    spec = generate("sandwich", items=5, seed=2)
    subgoals = encode_plan(spec, canonical_plan(spec))
    rest = np.array([a.rest for a in ARMS["sandwich"]])
    board_top = 0.18
    first_put = subgoals[1]
    assert first_put.verb == "PUT" and first_put.target == "cutting_board"
    assert math.isclose(first_put.point[2], board_top + 2 * half_height("bread_slice1") + 0.008)
    for sg in subgoals:
        g = sg.g.reshape(2, 3)
        assert np.allclose(g[sg.arm_index], sg.point)
        assert np.allclose(g[1 - sg.arm_index], rest[1 - sg.arm_index])
    with pytest.raises(InputError, match="not an item"):
        encode_plan(spec, Plan([Step("pick", ("chad", "pickle"))]))
    with pytest.raises(InputError, match="robot 'alice' is not in this scene"):
        encode_plan(spec, Plan([Step("pick", ("alice", "ham"))]))


@pytest.mark.parametrize("task,items", [("sandwich", 5), ("grocery", 6)])
def test_paper_state_holds_tools_every_object_and_the_flag_and_nothing_of_the_subgoal(task,
                                                                                      items):
    from gymnasium.utils.env_checker import check_env

    from sgdt.sim.encoder import MAX_OBJECTS, OBS_DIMS

    env = CollabEnv(task=task, items=items, obs="paper")
    check_env(env)
    obs, _ = env.reset(seed=4)
    assert obs.shape == (OBS_DIMS["paper"],) == (6 + 3 * MAX_OBJECTS + 1,)
    objects = env.task_spec.objects
    assert np.allclose(obs[:6], env.tools().reshape(-1), atol=1e-6)
    for k, name in enumerate(objects):
        assert np.allclose(obs[6 + 3 * k:9 + 3 * k], env.scene.top(name), atol=1e-6)
    assert not obs[6 + 3 * len(objects):-1].any() and obs[-1] == 0.0  # padding, no flag
    # the same world under another subgoal gives the same state: the subgoal is only in g
    env.k = 3
    assert np.array_equal(env._obs(), obs)
    assert CollabEnv(task=task, items=items).obs == "paper"  # the default
    subgoal = CollabEnv(task=task, items=items, obs="subgoal")
    first, _ = subgoal.reset(seed=4)
    subgoal.k = 3
    assert not np.array_equal(subgoal._obs(), first)  # the subgoal observation does carry it
    env.close()
    subgoal.close()


def test_a_plan_from_a_perceived_scene_is_encoded_where_the_items_lie_now():
    from sgdt.symbolic.problems import pick, put

    spec = generate("sandwich", items=5, seed=3)
    first, second = spec.order[0], spec.order[1]
    owner = spec.owners[first]
    tops = {name: np.array([*spec.positions[name], 0.17]) for name in spec.objects}
    tops[first] = np.array([0.9, 0.61, 0.2])  # moved, and lying on something 3 cm high
    steps = [pick(owner, first), put(owner, first, "cutting_board"), pick(owner, second)]
    encoded = encode_plan(spec, Plan(steps), tops, start=4)
    assert [sg.index for sg in encoded] == [4, 5, 6]
    assert np.allclose(encoded[0].point, tops[first])
    assert np.allclose(encoded[2].point, tops[second])


def test_put_down_sets_a_food_back_where_it_lay_or_on_a_free_spot_of_its_side():
    from sgdt.sim.tasks import scene_task
    from sgdt.symbolic.problems import pick

    spec = generate("sandwich", items=5, seed=3)
    food = spec.order[1]
    owner = spec.owners[food]
    down = Step("put-down", (owner, food))
    (_, back) = encode_plan(spec, Plan([pick(owner, food), down]))
    assert back.verb == "PUT-DOWN" and back.target is None
    assert np.allclose(back.point[:2], spec.positions[food])  # home: where it was picked
    # home taken by another food: the first free spot of the arm's own side instead
    tops = {n: np.array([*spec.positions[n], 0.17]) for n in spec.objects}
    other = next(n for n in spec.objects if n != food)
    tops[other] = np.array([*spec.positions[food], 0.17])
    tops[food] = np.array([0.0, 0.5, 0.25])  # held above the board
    (_, elsewhere) = encode_plan(spec, Plan([pick(owner, food), down]), tops)
    spots = scene_task("sandwich").table_spots[owner]
    assert tuple(elsewhere.point[:2]) in {tuple(s) for s in spots}
    assert np.hypot(*(elsewhere.point[:2] - np.array(spec.positions[food]))) > 0.1
