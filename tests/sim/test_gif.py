"""Episode frames for the GIFs: 640x480 with both arms in view, and a text band naming the
step, the subgoal and what the constraint checker changed."""

from __future__ import annotations

import numpy as np
import pytest

from sgdt.sim.env import CollabEnv
from sgdt.sim.expert import Expert

pytestmark = pytest.mark.sim


def test_episode_frames_show_the_step_the_subgoal_and_what_the_checker_changed():
    """Recorded frames are 640x480 with both arms and the table in view, and carry a text
    band naming the step, the subgoal and any constraint that changed the action."""
    env = CollabEnv(task="sandwich", items=5, render_mode="rgb_array")
    try:
        env.reset(seed=0)
        env.record = True
        expert = Expert(env)
        env.step(expert.act())
        action = expert.act()
        action[0] = np.nan  # the checker replaces it and says so
        *_, info = env.step(action)
        assert any(c.startswith("nonfinite") for c in info["constraints"])
        plain, quiet, changed = env.render(), env.frames[0], env.frames[1]
        assert plain.shape == quiet.shape == changed.shape == (480, 640, 3)
        band = slice(0, 40)
        assert (env.annotated_frame()[45:] == plain[45:]).all()  # only the band is drawn on
        assert not (quiet[band] == plain[band]).all()
        assert quiet[band].max() > 200 and np.median(quiet[band]) < 60  # light text on dark
        # the constraint line appears only where the checker changed something
        assert not (changed[20:40] == quiet[20:40]).all()
        assert (changed[20:40] == env.annotated_frame(info["constraints"])[20:40]).all()
        # both arms are in view: the arm bodies' pixels (grey links) on each side of the board
        greys = (np.abs(plain.astype(int) - plain.mean(2, keepdims=True)).max(2) < 12) & \
            (plain.mean(2) > 70) & (plain.mean(2) < 200)
        rows, cols = np.nonzero(greys[45:])
        assert cols.min() < 320 < cols.max()
    finally:
        env.close()
