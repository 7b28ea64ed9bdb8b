"""The record of arm collisions: seen every substep, counted once per collision, and the same
as asking PyBullet about every pair."""

from __future__ import annotations

import numpy as np
import pytest

from sgdt.sim.env import CollabEnv
from sgdt.sim.expert import Expert
from sgdt.symbolic.problems import generate
from sgdt.sim.scene import Scene

pytestmark = pytest.mark.sim


def test_arm_contacts_are_seen_every_substep_and_counted_per_collision():
    """A link in the table is one arm-fixture collision however many substeps it lasts, and
    a second one once it has left and comes back; the hand pressed on the item it picks is
    the grasp, not a collision; reports count collisions and success requires none."""
    scene = Scene(generate("sandwich", items=5, seed=0))
    try:
        c, arm = scene.client, scene.arms["chad"]
        home = arm.q.copy()
        table = scene.statics["table"]
        into = None
        for delta in np.linspace(0.2, 2.0, 19):  # swing the upper arm down into the table
            q = home.copy()
            q[2] += delta
            scene._set_q(arm, q)
            if any(p[8] < -0.01 for p in c.getClosestPoints(arm.body, table, 0.0)):
                into = q
                break
        assert into is not None
        scene._set_q(arm, home)
        scene.settle(2)
        assert scene.contacts.counts() == {"arm-arm": 0, "arm-fixture": 0, "arm-item": 0}
        scene._set_q(arm, into)
        scene.settle(3)
        scene._set_q(arm, home)
        scene.settle(2)
        events = scene.contacts.events
        assert scene.contacts.counts()["arm-fixture"] >= 1
        table_hits = [e for e in events if e["other"] == "table"]
        assert len(table_hits) == 1 and table_hits[0]["substeps"] == 3
        assert table_hits[0]["depth"] > 0.01 and table_hits[0]["arm"] == "chad"
        scene._set_q(arm, into)
        scene.settle(1)
        assert len([e for e in scene.contacts.events if e["other"] == "table"]) == 2

        # the tool 5 mm into an item: a collision, unless it is the item this arm picks
        item = scene.spec.order[0]
        owner = scene.spec.owners[item]
        for picking, expected in (({owner: item}, 0), ({}, 1)):
            fresh = Scene(generate("sandwich", items=5, seed=0))
            try:
                fresh.picking = picking
                path, ok = fresh.solve(owner, fresh.top(item) - np.array([0, 0, 0.005]))
                assert ok
                fresh.drive({owner: path})
                hits = [e for e in fresh.contacts.events if e["other"] == item]
                assert len(hits) == expected, hits
            finally:
                fresh.close()
    finally:
        scene.close()


@pytest.mark.parametrize("task,items,seed", [("sandwich", 5, 1), ("grocery", 6, 1)])
def test_bullet_contacts_are_what_asking_every_pair_finds(task, items, seed):
    """The arms' collisions are found from Bullet's own contacts, with the grasp's pairs
    filtered out of its collision detection. Asking PyBullet for the closest points of every
    (arm link, other body) pair after each physics step, with the grasp's pairs left out by
    hand (the whole arm and the item it holds; the hand and the item it picks or is
    leaving), finds the same overlaps, at the same depths, in episodes pushed into
    collisions (rule off; stretches of the expert, which picks, carries and lets go,
    between stretches of moves into items, the table and across the other arm's side).
    Only an overlap that began within one substep from farther than Bullet's contact
    threshold (an item the arm has flung at it) may be seen one substep late."""
    import dataclasses

    from sgdt.sim.contacts import CONTACT_DEPTH
    from sgdt.sim.layout import TABLE_TOP

    env = CollabEnv(task=task, items=items)
    env.checker.rules = dataclasses.replace(env.checker.rules, collision=False)
    env.reset(seed=seed)
    scene = env.scene
    c, first = scene.client, next(iter(scene.arms))
    asked, seen = [], [{}]
    raw_step, raw_add, raw_end = c.stepSimulation, scene.contacts.add, scene.contacts.end_substep

    def step():
        raw_step()
        found = {}
        for name, arm in scene.arms.items():
            grasp = {scene.picking.get(name), scene.released.get(name, (None,))[0]}
            others = {**scene.bodies, **scene.statics,
                      **{n: a.body for n, a in scene.arms.items() if n != name}}
            for other, body in others.items():
                if other == scene.holding(name) or (other in scene.arms and name != first):
                    continue
                for point in c.getClosestPoints(arm.body, body, 0.0):
                    if other in grasp and point[3] in scene._hand_links[name]:
                        continue
                    key = (name, scene._link_names[name].get(point[3], "base"), other)
                    found[key] = max(found.get(key, 0.0), -point[8])
        asked.append({k: d for k, d in found.items() if d > CONTACT_DEPTH})

    def add(kind, arm, link, other, depth):
        seen[-1][(arm, link, other)] = max(seen[-1].get((arm, link, other), 0.0), depth)
        raw_add(kind, arm, link, other, depth)

    def end():
        seen.append({})
        raw_end()

    c.stepSimulation, scene.contacts.add, scene.contacts.end_substep = step, add, end
    expert, rng, items = Expert(env), np.random.default_rng(seed), list(scene.bodies)
    for t in range(120):
        if t and t % 16 == 0:  # back to the expert: the plan's points from where items lie now
            env.replace_plan(list(env.plan)[env.k:], {n: scene.top(n) for n in items},
                             why={"kind": "reground"})  # (one may have been flung away)
        action = expert.act()
        if (t // 8) % 2:  # each tool towards a point 2 cm inside an item, or low anywhere
            tools = env.tools()
            # not the item the plan picks next: a grasp needs its item at the tool, and
            # this test wants grasps to come and go
            pokable = [n for n in items if n != env.subgoal.obj] or items
            for i in range(2):
                goal = scene.top(pokable[rng.integers(len(pokable))]) - (0, 0, 0.02) \
                    if rng.random() < 0.6 else np.array(
                        [rng.uniform(-0.6, 0.6), rng.uniform(0.2, 0.8),
                         TABLE_TOP + rng.uniform(-0.03, 0.1)])
                move = goal - tools[i]
                action[3 * i:3 * i + 3] = tools[i] + move * min(
                    1.0, 0.2 / max(float(np.linalg.norm(move)), 1e-9))
        *_, terminated, truncated, info = env.step(action.astype(np.float32))
        if terminated or truncated:
            break
    assert info["subgoal_index"] >= 4  # the grasp's pairs came and went
    assert len(asked) == len(seen) - 1 > 1000
    seen.pop()  # the substep under way
    late = 0
    for t, (found, got) in enumerate(zip(asked, seen)):
        assert got.items() <= found.items()  # every one recorded is there, as deep
        missed = found.keys() - got.keys()
        before = asked[t - 1].keys() if t else set()
        after = seen[t + 1].keys() if t + 1 < len(seen) else missed
        assert not missed & before and missed <= after, (t, missed)
        late += len(missed)
    overlaps = sum(map(len, asked))
    assert late <= 0.01 * overlaps, (late, overlaps)
    kinds = {e["kind"] for e in scene.contacts.events}
    assert overlaps > 100 and kinds >= {"arm-fixture", "arm-item"}, kinds
    assert all(np.isfinite(scene.position(n)).all() for n in scene.bodies)
    env.close()
