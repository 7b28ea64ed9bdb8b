"""The PyBullet scene: every arm link with a shape has a collision shape, the arms are
kinematic, and a hand may rise out of the item it let go of but not drag or push it."""

from __future__ import annotations

import numpy as np
import pytest

from sgdt.symbolic.problems import generate
from sgdt.sim.scene import Scene

pytestmark = pytest.mark.sim


@pytest.mark.parametrize("task", ["sandwich", "grocery"])
def test_every_arm_link_with_a_visual_has_a_collision_shape(task):
    """The URDF that PyBullet and Pinocchio share gives each arm link that has a shape a
    collision shape too (the arms stay kinematic: their collision filters are off)."""
    from sgdt.sim.scene import Scene

    spec = generate(task, **({"items": 5} if task == "sandwich" else {}))
    scene = Scene(spec)
    try:
        c = scene.client
        for name, arm in scene.arms.items():
            shaped = {v[1] for v in c.getVisualShapeData(arm.body) if v[1] >= 0}
            assert len(shaped) >= 8, (name, shaped)  # carriage, base, six links and more
            for link in shaped:
                assert c.getCollisionShapeData(arm.body, link), (name, link)
    finally:
        scene.close()


def _pressed(item_depth: float = 0.005):
    """A sandwich scene whose first item's owner holds it with its tool ``item_depth`` into
    the item's top (as a grasp within the acting tolerance can)."""
    scene = Scene(generate("sandwich", items=5, seed=0))
    item = scene.spec.order[0]
    owner = scene.spec.owners[item]
    scene.picking = {owner: item}
    path, ok = scene.solve(owner, scene.top(item) - np.array([0, 0, item_depth]))
    assert ok
    scene.drive({owner: path})
    scene.attach(owner, item)
    scene.picking = {}
    return scene, owner, item


@pytest.mark.parametrize("move,collides", [((0, 0, 0.1), False), ((0.04, 0, 0), True),
                                           ((0, 0, -0.015), True)])
def test_a_hand_may_rise_out_of_the_item_it_let_go_of_but_not_drag_or_push(move, collides):
    """The tool 2 cm inside the item's top when it lets go: rising straight out is leaving it
    (the overlap lasts beyond RELEASE_CLEARANCE of the way); sideways or down is a collision."""
    scene, owner, item = _pressed(0.02)
    try:
        scene.release(owner)
        path, ok = scene.solve(owner, scene.tool(owner) + np.array(move))
        assert ok
        scene.drive({owner: path})
        scene.settle(4)
        hits = [e for e in scene.contacts.events if e["other"] == item]
        assert bool(hits) == collides, scene.contacts.events
    finally:
        scene.close()


def test_arms_are_kinematic_neither_gravity_nor_a_pressed_grasp_moves_them():
    """Only commands move an arm: an item held and pressed into the table, then many substeps
    of settling, leave every joint where it was commanded; so does a Panda squaring the item
    it lets go of in the bin (its grasp turns the item to the bin's axes)."""
    grocery = Scene(generate("grocery", seed=2))
    try:
        item = next(i for i in grocery.spec.order if grocery.spec.owners[i] == "bob"
                    and abs(grocery.spec.yaw.get(i, 0.0)) > 0.5)
        path, ok = grocery.solve("bob", grocery.top(item) - np.array([0, 0, 0.005]))
        assert ok
        grocery.drive({"bob": path})
        grocery.attach("bob", item)
        path, ok = grocery.solve("bob", grocery.tool("bob") + np.array([0, 0, 0.1]))
        grocery.drive({"bob": path})
        grocery.release("bob", square=True)
        grocery.settle(60)
        for a in grocery.arms.values():
            q = np.array([s[0] for s in grocery.client.getJointStates(a.body, a.pb_joints)])
            assert np.abs(q - a.q).max() < 1e-9, (a.spec.name, np.abs(q - a.q).max())
    finally:
        grocery.close()
    scene, owner, _ = _pressed()
    try:
        path, ok = scene.solve(owner, scene.tool(owner) - np.array([0, 0, 0.03]))
        assert ok
        scene.drive({owner: path})
        scene.settle(120)
        for a in scene.arms.values():
            q = np.array([s[0] for s in scene.client.getJointStates(a.body, a.pb_joints)])
            assert np.abs(q - a.q).max() < 1e-9, (a.spec.name, np.abs(q - a.q).max())
        assert scene.holding(owner)
    finally:
        scene.close()
