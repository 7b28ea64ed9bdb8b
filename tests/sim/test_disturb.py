"""Disturbances in the real PyBullet scene: each kind changes the world as it says (the scene
as perception then reads it), fires once at a reproducible step, and is refused where the
task has no such thing."""

from __future__ import annotations

import numpy as np
import pytest

from sgdt.errors import InputError
from sgdt.monitor.perceive import perceive
from sgdt.sim.disturb import Disturb
from sgdt.sim.env import CollabEnv
from sgdt.sim.expert import Expert
from sgdt.sim.layout import FREE_RADIUS
from sgdt.sim.tasks import scene_task

pytestmark = pytest.mark.sim


def _until_fired(env, seed: int, limit: int = 400):
    """Run the expert until the disturbance fires; return its event and the env after it."""
    env.reset(seed=seed)
    expert = Expert(env)
    for _ in range(limit):
        *_, terminated, truncated, info = env.step(expert.act())
        if info.get("disturbances"):
            return info["disturbances"][0]
        if terminated or truncated:
            break
    raise AssertionError("the disturbance never fired")


def _settle(env, steps: int = 120) -> None:
    env.scene.settle(steps)


def test_parse_names_kinds_and_refuses_unknown_ones():
    assert Disturb.parse("knock, drop").kinds == ("knock", "drop")
    assert Disturb.parse("knock+drop").kinds == ("knock", "drop")
    assert not Disturb.parse("none").active and not Disturb.parse("").active
    with pytest.raises(InputError, match="unknown disturbance 'shake'"):
        Disturb.parse("knock,shake")
    with pytest.raises(InputError, match="grocery disturbance"):
        CollabEnv(task="sandwich", disturb="block")
    with pytest.raises(InputError, match="window"):
        Disturb(("knock",), window=(0.8, 0.2))


@pytest.mark.parametrize("task,items", [("sandwich", 6), ("grocery", 6)])
def test_knock_puts_the_last_placed_item_back_on_a_free_spot(task, items):
    env = CollabEnv(task=task, items=items, disturb="knock")
    try:
        event = _until_fired(env, 20003)
        _settle(env)
        item = event["item"]
        placed = [s.obj for s in env.subgoals[:env.k] if s.verb == "PUT"]
        assert item in placed
        state = perceive(env)
        assert state.holds("on-table", item)
        at = env.scene.position(item)[:2]
        spots = scene_task(task).table_spots[event["side"]]
        assert min(np.hypot(*(at - s)) for s in spots) < 0.05  # on a spot of that side
        others = [env.scene.position(o)[:2] for o in env.task_spec.objects if o != item]
        assert min(np.hypot(*(at - o)) for o in others) > FREE_RADIUS - 0.05
        if task == "sandwich":  # whose side it lies on, that arm owns it now
            assert state.holds("belongs-to", item, event["side"])
    finally:
        env.close()


def test_drop_lets_the_carried_item_fall_and_the_grasp_is_gone():
    env = CollabEnv(task="sandwich", items=5, disturb="drop")
    try:
        event = _until_fired(env, 20001)
        assert env.subgoal.verb == "PUT" and env.subgoal.obj == event["item"]
        assert env.scene.holding(event["robot"]) is None
        _settle(env)
        state = perceive(env)
        assert state.holds("gripper-free", event["robot"])
        assert state.holds("on-table", event["item"])
        assert env.scene.position(event["item"])[2] < event["from"][2] - 0.05  # it fell
    finally:
        env.close()


def test_an_item_dropped_while_lifted_bounces_off_the_still_hand_uncounted(monkeypatch):
    """Grocery seed 14: the banana's grasp lets go while alice lifts it; thrown upward, it
    rises into her hand, which holds still, and bounces off: the drop, not the arm running
    into it, so no collision. Once it lies on the table, her hand pressing into it is one."""
    from sgdt.sim.contacts import CONTACT_DEPTH
    from sgdt.sim.scene import FALL_SUBSTEPS, Scene

    touched, falling = [], []
    substep = Scene._substep

    def watched(scene):  # the hand's deepest overlap with the item it lost, every substep
        substep(scene)
        falling.append(bool(scene.falling))
        for arm, (item, *_) in scene.falling.items():
            touched.extend(-p[8] for p in scene.client.getClosestPoints(
                scene.arms[arm].body, scene.bodies[item], 0.0) if p[3] in scene._hand_links[arm])

    monkeypatch.setattr(Scene, "_substep", watched)
    env = CollabEnv(task="grocery", disturb="drop")
    try:
        event = _until_fired(env, 14)
        arm, item = event["robot"], event["item"]
        expert = Expert(env)
        for _ in range(6):  # it falls; the hand holds still (its PUT has nothing to put)
            env.step(expert.act())
        assert touched and max(touched) > CONTACT_DEPTH, "it never rose into the hand"
        assert not [e for e in env.scene.contacts.events if e["other"] == item]
        assert 0 < env.scene.contacts.excused  # said in the report, not silently dropped
        # the exemption ended as the item fell, well before its 0.5 s limit
        assert 0 < sum(falling) < FALL_SUBSTEPS / 2 and not env.scene.falling
        _settle(env)
        scene = env.scene
        path, ok = scene.solve(arm, scene.top(item) - np.array([0.0, 0.0, 0.015]))
        assert ok
        scene.drive({arm: path})
        assert [e for e in scene.contacts.events if e["other"] == item and e["arm"] == arm]
    finally:
        env.close()


def test_a_hand_that_moves_into_the_item_it_lost_collides():
    """The exemption holds only while the hand stays where it lost the item: lost 5 mm above
    the table (it never falls the 1 cm that would end the exemption too), the hand rising
    and coming back down onto it is a collision."""
    from sgdt.sim.scene import Scene
    from sgdt.symbolic.problems import generate

    scene = Scene(generate("sandwich", items=5, seed=0))
    try:
        item = scene.spec.order[0]
        arm = scene.spec.owners[item]
        scene.picking = {arm: item}
        for lift in (0.0, 0.005):  # onto its top, grasp, then 5 mm up
            path, ok = scene.solve(arm, scene.top(item) + np.array([0.0, 0.0, lift]))
            assert ok
            scene.drive({arm: path})
            if not lift:
                scene.attach(arm, item)
                scene.picking = {}
        before = len(scene.contacts.events)
        assert scene.lose_grasp(arm) == item and scene.falling
        for dz in (0.05, -0.07):
            path, ok = scene.solve(arm, scene.tool(arm) + np.array([0.0, 0.0, dz]))
            assert ok
            scene.drive({arm: path})
        hand = scene._hand_links[arm]
        names = {scene._link_names[arm][j] for j in hand}
        assert [e for e in scene.contacts.events[before:] if e["other"] == item
                and e["arm"] == arm and e["link"] in names]
    finally:
        scene.close()


def test_move_and_remove_and_block_change_the_scene_as_named():
    env = CollabEnv(task="sandwich", items=6, disturb="move")
    try:
        event = _until_fired(env, 20002)
        assert np.allclose(env.scene.position(event["item"]), event["to"], atol=0.01)
        assert perceive(env).holds("on-table", event["item"])
    finally:
        env.close()
    env = CollabEnv(task="sandwich", items=6, disturb="remove")
    try:
        event = _until_fired(env, 20002)
        _settle(env)
        state = perceive(env)
        assert event["item"] in state.missing and event["item"] in env.task_spec.order
    finally:
        env.close()
    env = CollabEnv(task="grocery", disturb="block")
    try:
        event = _until_fired(env, 20002)
        _settle(env)
        assert perceive(env).blocked == (event["slot"],)
    finally:
        env.close()


def test_a_disturbed_episode_is_reproducible_and_each_kind_fires_once():
    env = CollabEnv(task="sandwich", items=6, disturb="knock,move")
    try:
        runs = []
        for _ in range(2):
            env.reset(seed=20004)
            expert = Expert(env)
            while True:
                *_, terminated, truncated, info = env.step(expert.act())
                if terminated or truncated:
                    break
            runs.append(env.report()["disturbances"])
        assert runs[0] == runs[1]
        assert sorted(e["kind"] for e in runs[0]) == ["knock", "move"]
    finally:
        env.close()
