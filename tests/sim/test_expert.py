"""The scripted expert that writes the training data: it finishes every episode, with noise
too, and recovers from missed landings."""

from __future__ import annotations

import numpy as np
import pytest

from sgdt.sim.env import CollabEnv
from sgdt.sim.expert import Expert, run_episode

pytestmark = pytest.mark.sim


@pytest.mark.slow
@pytest.mark.parametrize("task,items", [("sandwich", 5), ("sandwich", 6), ("sandwich", 8),
                                        ("grocery", 6)])
def test_expert_succeeds_physically_on_every_seed(task, items):
    """The expert that writes the training data finishes every episode. Six seeds per size
    here; `sgdt collect` records the expert's success rate over every episode it writes."""
    env = CollabEnv(task=task, items=items)
    results = [run_episode(env, seed=seed) for seed in range(6)]
    env.close()
    failed = [k for k, r in enumerate(results) if not r["success"]]
    assert failed == []
    assert all(r["subgoal_rate"] == 1.0 for r in results)


def test_noisy_expert_still_reaches_subgoals():
    env = CollabEnv(task="sandwich", items=5)
    for seed in range(3):
        report = run_episode(env, Expert(env, noise=0.01, detour=0.5, seed=seed), seed=4 + seed)
        assert report["subgoal_rate"] == 1.0
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert terminated and reward == 0.0  # a finished episode stays finished
    env.close()


def test_expert_misses_its_landing_and_recovers():
    """miss=1: every subgoal's landing step lands off the point, the next steps correct it."""
    env = CollabEnv(task="sandwich", items=5)
    clean = run_episode(env, Expert(env), seed=3)
    expert = Expert(env, miss=1.0, seed=0)
    near_misses = []
    obs, info = env.reset(seed=3)
    expert.new_episode()
    while True:
        k = env.k
        obs, _, terminated, truncated, info = env.step(expert.act())
        error = np.linalg.norm(env.tools()[env.subgoals[k].arm_index] - env.subgoals[k].point)
        if env.k == k and error < 0.055:
            near_misses.append(k)
        if terminated or truncated:
            break
    report = env.report()
    env.close()
    assert report["success"] and report["subgoal_rate"] == 1.0
    assert len(set(near_misses)) >= len(env.subgoals) - 2  # close but not on it, then recovered
    assert report["steps"] > clean["steps"]


def test_with_an_approach_the_tool_stops_over_a_grasp_then_goes_down_in_short_moves():
    """Where the env asks for an approach (RoCoBench's servo-driven arms), the expert's tool
    crosses at hover height, stops that high over a PICK's point until within a centimetre in
    xy (or it has waited there long enough), then comes down in moves of at most 3 cm; a PUT
    and the PyBullet env (no approach) go straight down."""
    from types import SimpleNamespace

    from sgdt.sim.expert import APPROACH_STEP, APPROACH_WAIT, APPROACH_XY

    point = np.array([0.5, 0.4, 0.2])
    sg = SimpleNamespace(verb="PICK", point=point, index=0)
    tool = np.array([0.52, 0.4, 0.36])  # 2 cm off in xy, at the hover height

    class Env:  # what the expert reads of an env: one arm, one subgoal
        approach, descend_within, hover = 0.08, 0.05, 0.36
        rules = SimpleNamespace(max_step=0.25)
        rest = np.array([[0.0, 0.0, 0.4]])

        def __init__(self):
            self.tool = tool.copy()

        def goals(self):
            return {0: sg}

        def tools(self):
            return self.tool[None]

    env = Env()
    ex = Expert(env)
    stop = point + (0.0, 0.0, 0.08)
    # high over it, or at the stop but still 2 cm off: to the stop, not down
    assert np.allclose(ex.act(), stop)
    env.tool = stop + (0.02, 0.0, 0.0)
    assert np.allclose(ex.act(), stop)
    # within a centimetre at the stop: down, one short move at a time
    env.tool = stop + (0.5 * APPROACH_XY, 0.0, 0.0)
    move = ex.act() - env.tool
    assert move[2] < 0 and np.linalg.norm(move) == pytest.approx(APPROACH_STEP)
    # below the stop on the way down, bowed 2 cm aside: on down, not back up
    env.tool = point + (0.02, 0.0, 0.04)
    assert ex.act()[2] < env.tool[2]
    # a grip that does not settle within a centimetre goes down once it has waited its steps
    ex.new_episode()
    env.tool = stop + (0.02, 0.0, 0.0)
    acts = [ex.act() for _ in range(APPROACH_WAIT + 1)]
    assert all(np.allclose(a, stop) for a in acts[:APPROACH_WAIT - 1])
    assert acts[-1][2] < stop[2]
    # a PUT, or no approach: straight onto the point (one long move)
    sg.verb = "PUT"
    env.tool = stop + (0.02, 0.0, 0.0)
    assert np.allclose(ex.act(), point)
    sg.verb, env.approach = "PICK", 0.0
    assert np.allclose(ex.act(), point)
