"""The gymnasium env: check_env on the registered ids, one observation size for every task, a
seeded reset that builds the problem's scene, wild and NaN actions, plans that do not fit the
scene, and the episode report."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

from sgdt.sim.encoder import DEFAULT_OBS, OBS_DIMS
from sgdt.sim.env import CollabEnv
from sgdt.errors import InputError
from sgdt.sim.expert import run_episode
from sgdt.symbolic.problems import canonical_plan, generate

pytestmark = pytest.mark.sim


@pytest.mark.parametrize("env_id,kwargs", [("sgdt/SandwichMaking-v0", {"items": 5}),
                                           ("sgdt/GroceryPacking-v0", {})])
def test_check_env(env_id, kwargs):
    from gymnasium.utils.env_checker import check_env

    env = gym.make(env_id, **kwargs)
    check_env(env.unwrapped)
    obs, info = env.reset(seed=3)
    assert obs.shape == (OBS_DIMS[DEFAULT_OBS],) and obs.dtype == np.float32
    assert set(info) >= {"subgoal_index", "g", "d", "constraints"}
    env.close()


def test_one_observation_size_for_every_task():
    shapes = set()
    for task, items in (("sandwich", 5), ("sandwich", 6), ("sandwich", 8), ("grocery", 6)):
        env = CollabEnv(task=task, items=items)
        obs, _ = env.reset(seed=1)
        shapes.add((obs.shape, env.action_space.shape))
        env.close()
    assert shapes == {((OBS_DIMS[DEFAULT_OBS],), (6,))}


def test_scene_matches_problem_and_reset_is_seeded():
    env = CollabEnv(task="sandwich", items=6)
    env.reset(seed=5)
    spec = env.task_spec
    assert spec == generate("sandwich", items=6, seed=5)
    for food in spec.objects:
        x, y, _ = env.scene.position(food)
        assert math.hypot(x - spec.positions[food][0], y - spec.positions[food][1]) < 0.02
        assert (x < 0) == (spec.owners[food] == "dave")  # ownership by side of the table
    env.reset(seed=6)
    assert env.task_spec.positions != spec.positions
    env.close()


def test_env_survives_nan_and_wild_actions_and_truncates():
    env = CollabEnv(task="grocery", h=3)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for t in range(200):
        action = rng.normal(0, 50, 6).astype(np.float32)
        if t % 3 == 0:
            action[rng.integers(6)] = np.nan
        obs, reward, terminated, truncated, info = env.step(action)
        assert np.all(np.isfinite(obs)) and np.all(np.abs(obs) < 3)
        assert info["constraints"]
        if terminated or truncated:
            break
    assert truncated and env.t == 3 * len(env.subgoals)
    env.close()


def test_plan_that_does_not_fit_the_scene_is_refused():
    spec = generate("sandwich", items=5, seed=1)
    plan = canonical_plan(spec)
    with pytest.raises(InputError, match="does not fit"):
        CollabEnv(task="sandwich", problem=spec, plan=plan[2:]).reset()
    with pytest.raises(InputError):
        CollabEnv(task="sandwich", problem=spec, plan=["PICK chad pickle"]).reset()


def test_report_success_requires_no_collision():
    env = CollabEnv(task="sandwich", items=5)
    report = run_episode(env, seed=3)
    assert report["success"] and report["placement_success"]
    assert report["collisions"] == {"arm-arm": 0, "arm-fixture": 0, "arm-item": 0}
    env.scene.contacts.add("arm-arm", "chad", "forearm", "dave", 0.02)
    after = env.report()
    assert not after["success"] and after["placement_success"]
    assert after["collisions"]["arm-arm"] == 1
    assert after["collision_events"][0]["other"] == "dave"
    env.close()


def test_a_pick_replanned_away_leaves_its_item_as_after_a_release():
    """The hand about to grasp an item whose pick a replan takes away gets the leave of a
    hand that let go: its fingers may be round the item as it withdraws. A replan that keeps
    the pick gives none."""
    from sgdt.sim.expert import Expert

    env = CollabEnv(task="sandwich", items=5)
    env.reset(seed=20003)
    expert = Expert(env)
    first = env.subgoal
    assert first.verb == "PICK"
    for _ in range(2):  # on its way down to the item, not there yet
        env.step(expert.act())
    assert env.k == 0 and env.subgoal == first
    rest = list(env.plan)
    env.replace_plan(rest, why={"kind": "replan"})  # the same pick first: nothing changes
    assert first.robot not in env.scene.released
    env.replace_plan(rest[2:] + rest[:2], why={"kind": "replan"})
    item, at = env.scene.released[first.robot]
    assert item == first.obj and np.allclose(at, env.tools()[first.arm_index])
    env.close()


def test_an_arm_that_lost_its_item_holds_still_instead_of_putting_nothing():
    """A drop takes the item from the hand on its way: the arm does not go on to put
    nothing down where the item may have fallen; it holds until the plan changes."""
    from sgdt.sim.expert import Expert

    env = CollabEnv(task="sandwich", items=6, disturb="drop")
    env.reset(seed=20000)
    expert = Expert(env)
    for _ in range(200):
        *_, info = env.step(expert.act())
        if info.get("disturbances"):
            break
    sg = env.subgoal
    assert sg.verb == "PUT" and env.scene.holding(sg.robot) is None
    for _ in range(3):
        before = env.tools()[sg.arm_index].copy()
        *_, info = env.step(expert.act())
        assert f"grasp lost: {sg.robot} holds its position" in info["constraints"]
        assert np.allclose(env.tools()[sg.arm_index], before, atol=2e-3)
    env.close()
