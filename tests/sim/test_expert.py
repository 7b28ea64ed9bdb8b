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
