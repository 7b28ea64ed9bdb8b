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
