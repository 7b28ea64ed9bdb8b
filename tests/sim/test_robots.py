"""The arms and their IK: Pinocchio and PyBullet read the same URDF, the IK reaches every panel
and the board, and the UR5e stays elbow up and out of the table."""

from __future__ import annotations

import numpy as np
import pytest

from sgdt.symbolic.problems import generate
from sgdt.sim.robots import ik_for
from sgdt.sim.layout import ARMS
from sgdt.sim.scene import Scene

pytestmark = pytest.mark.sim


@pytest.mark.parametrize("kind", ["ur5e", "panda"])
def test_pinocchio_and_pybullet_read_the_same_urdf(kind):
    arm = next(a for task in ARMS.values() for a in task if a.kind == kind)
    ik = ik_for(arm)
    scene = Scene(generate("sandwich" if arm in ARMS["sandwich"] else "grocery"))
    handle = scene.arms[arm.name]
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = rng.uniform(np.maximum(ik.lo, -2), np.minimum(ik.hi, 2))
        scene._set_q(handle, q)
        assert np.allclose(scene.tool(arm.name), ik.fk(q), atol=1e-5)
    scene.close()


def test_ik_reaches_every_panel_and_the_board():
    from sgdt.symbolic.problems import LEFT_PANELS, RIGHT_PANELS

    chad, dave = ARMS["sandwich"]
    for arm, panels in ((chad, RIGHT_PANELS), (dave, LEFT_PANELS)):
        for x, y in (*panels, (0.0, 0.5)):
            for z in (0.16, 0.2, 0.3):
                q, ok, err = ik_for(arm).solve(np.array([x, y, z]), None, restarts=6)
                assert ok, (arm.name, x, y, z, err)
                assert np.allclose(ik_for(arm).fk(q), (x, y, z), atol=3e-3)


@pytest.mark.parametrize("task", ["sandwich", "grocery"])
def test_ur_arms_stay_elbow_up_and_above_the_table(task):
    """The UR5e stands level with the table top: an elbow-down solution sweeps its upper arm
    and forearm through the table (up to 17 cm deep before). Every solution the IK gives,
    from the rest pose or warm-started along a move, keeps the elbow up and every link of the
    arm out of the table (PyBullet's closest points)."""
    from sgdt.sim.layout import TABLE_TOP

    scene = Scene(generate(task, **({"items": 5} if task == "sandwich" else {})))
    rng = np.random.default_rng(1)
    try:
        for spec in ARMS[task]:
            if spec.kind != "ur5e":
                continue
            ik, handle = ik_for(spec), scene.arms[spec.name]
            solved = 0
            (x0, x1), (y0, y1), _ = spec.workspace
            for _ in range(25):
                target = np.array([rng.uniform(max(x0, -0.7), min(x1, 0.9)),
                                   rng.uniform(max(y0, 0.15), min(y1, 0.85)),
                                   rng.uniform(TABLE_TOP + 0.02, 0.6)])
                q, ok, _ = ik.solve(target, None, restarts=6)
                if not ok:
                    continue
                solved += 1
                assert ik.elbow_clearance(q) >= 0.02
                scene._set_q(handle, q)
                into = [(p[3], p[8]) for p in scene.client.getClosestPoints(
                    handle.body, scene.statics["table"], 0.0) if p[8] < -1e-3]
                assert into == [], (spec.name, target, q)
            assert solved >= 15, solved
    finally:
        scene.close()
