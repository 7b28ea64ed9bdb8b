"""The coal collision model and the collision rule the env applies with it: coal and PyBullet
agree on what an arm overlaps, a tool heading into an item is lifted, and the item a hand let
go of or puts the held one on is judged as the scene judges it."""

from __future__ import annotations

import numpy as np
import pytest

from sgdt.sim.env import CollabEnv
from sgdt.sim.expert import Expert
from sgdt.symbolic.problems import generate
from sgdt.sim.robots import ik_for
from sgdt.sim.layout import ARMS, half_height
from sgdt.sim.scene import Scene

pytestmark = pytest.mark.sim


@pytest.mark.parametrize("task", ["sandwich", "grocery"])
def test_coal_and_pybullet_agree_on_what_an_arm_overlaps(task):
    """Two engines, one URDF: at random joint configurations, what coal finds an arm in (the
    fixtures, the other arm) PyBullet finds too, and the other way round, away from a few
    millimetres where the two may round differently."""
    from sgdt.sim.collision import CollisionWorld

    scene = Scene(generate(task, **({"items": 5} if task == "sandwich" else {})))
    world = CollisionWorld(ARMS[task], scene.boxes)
    rng = np.random.default_rng(2)
    c = scene.client
    agreed = seen = 0
    try:
        names = list(scene.arms)
        for _ in range(60):
            qs = {}
            for name in names:
                ik = ik_for(scene.arms[name].spec)
                qs[name] = rng.uniform(np.maximum(ik.lo, -3), np.minimum(ik.hi, 3))
                scene._set_q(scene.arms[name], qs[name])
            coal_pairs = {(h.arm, h.other.split(".")[0]) for h in world.check(qs)}
            deep, near = set(), set()
            for i, name in enumerate(names):
                body = scene.arms[name].body
                others = {**scene.statics, **{n: scene.arms[n].body for n in names[i + 1:]}}
                for other, ob in others.items():
                    d = min((p[8] for p in c.getClosestPoints(body, ob, 0.005)), default=None)
                    if d is not None and d < -0.005:
                        deep.add((name, other))
                    if d is not None:
                        near.add((name, other))
            assert deep <= coal_pairs <= near, (qs, deep, coal_pairs, near)
            agreed += bool(deep)
            seen += bool(coal_pairs)
        assert agreed >= 10 and seen >= 10  # the configurations did collide, often
    finally:
        scene.close()


def test_collision_rule_lifts_a_tool_heading_into_an_item_and_says_so():
    """The rule at work in the env: the acting tool sent 2 cm into an item that is not its
    subgoal's rises instead, the change is in info["constraints"], and nothing collides."""
    env = CollabEnv(task="sandwich", items=5)
    env.reset(seed=3)
    sg = env.subgoal
    box = env.rules.workspace[sg.robot]
    other = next(n for n in env.task_spec.objects if n not in (sg.obj, sg.target)
                 and np.all((box[:2, 0] < env.scene.top(n)[:2]) & (env.scene.top(n)[:2] <
                                                                  box[:2, 1])))
    i = sg.arm_index
    changes, lifted = [], 0
    top = env.scene.top(other)
    for k in range(16):  # over the item at hover height, then down into it
        tools = env.tools()
        action = np.concatenate([tools[0], tools[1]])
        goal = top + np.array([0, 0, 0.2]) if k < 10 else top - np.array([0, 0, 0.02])
        step = goal - tools[i]
        action[3 * i:3 * i + 3] = tools[i] + step * min(1.0, 0.2 / max(np.linalg.norm(step),
                                                                        1e-9))
        _, _, _, _, info = env.step(action.astype(np.float32))
        if k >= 10:
            changes += [c for c in info["constraints"] if c.startswith("collision")]
            lifted += any("lifts" in c for c in info["constraints"])
    assert lifted >= 1 and any(other in c for c in changes), changes
    assert env.report()["collisions"]["arm-item"] == 0
    env.close()


def test_collision_rule_judges_a_released_item_as_the_scene_does():
    """The rule's hand exemption for the item just let go of follows the scene's: a waypoint
    straight above it is leaving it, one beside it at the same height drags through it."""
    env = CollabEnv(task="sandwich", items=5)
    try:
        env.reset(seed=0)
        scene = env.scene
        # a thick item that is not the first subgoal's (whose hand may touch that one anyway)
        item = next(n for n in scene.spec.order[1:] if half_height(n) >= 0.015)
        owner = scene.spec.owners[item]
        path, ok = scene.solve(owner, scene.top(item) - np.array([0, 0, 0.02]))
        assert ok
        scene.picking = {owner: item}
        scene.drive({owner: path})
        scene.attach(owner, item)
        scene.release(owner)
        assert scene.released[owner][0] == item
        i = env.robots.index(owner)
        for move, hit in (((0, 0, 0.1), False), ((0.04, 0, 0), True)):
            target = env.tools().copy()
            target[i] += move
            env._joints, env._joint_targets = {}, {}
            hits = [h for h in env._collision_check(target) if h[3] == item]
            assert bool(hits) == hit, (move, hits)
    finally:
        env.close()


def test_collision_rule_does_not_let_a_hand_into_the_item_it_puts_on():
    """At a PUT onto an item, the hand carrying the held item may not enter the item below
    (the scene counts that as a collision, so the rule must see it too)."""
    env = CollabEnv(task="sandwich", items=5)
    try:
        env.reset(seed=0)
        expert = Expert(env)
        while not (env.subgoal.verb == "PUT" and env.subgoal.target in env.task_spec.objects):
            env.step(expert.act())
        sg = env.subgoal
        target = env.tools().copy()
        target[sg.arm_index] = env.scene.top(sg.target) - np.array([0, 0, 0.01])
        env._joints, env._joint_targets = {}, {}
        hits = env._collision_check(target)
        assert any(h[3] == sg.target for h in hits), hits
    finally:
        env.close()


def test_resolution_checks_the_joint_path_between_waypoints_too():
    """With collision_resolution r, the rule also checks the joint path from where the arms
    are through the IK waypoints: where the waypoints alone show a hit it finds one (at the
    first colliding configuration, which may lie before that waypoint), and on sweeps low
    across the table it finds some that they miss."""
    env = CollabEnv(task="sandwich", items=8)
    env.reset(seed=20005)
    rng = np.random.default_rng(3)
    scene = env.scene
    coarse_hits = fine_hits = missed = 0
    for _ in range(60):
        tools = env.tools()
        target = tools.copy()
        for i in range(2):  # a long, low sweep towards a random item: 20-25 cm per step
            goal = scene.top(env.task_spec.objects[rng.integers(8)]) + (0, 0, 0.01)
            step = goal - tools[i]
            target[i] = tools[i] + step * min(1.0, 0.25 / max(np.linalg.norm(step), 1e-9))
        env.rules.collision_resolution = 0.0
        env._joints, env._joint_targets = {}, {}
        coarse = set(env._collision_check(target))
        env.rules.collision_resolution = 0.01
        env._joints, env._joint_targets = {}, {}
        fine = set(env._collision_check(target))
        assert bool(fine) >= bool(coarse)
        coarse_hits += bool(coarse)
        fine_hits += bool(fine)
        missed += bool(fine) and not coarse
        env.rules.collision_resolution = 0.0
        env.step(target.reshape(-1).astype(np.float32))  # move on, the rule as shipped
    env.close()
    assert missed > 0 and fine_hits > coarse_hits


def test_resolution_prunes_only_where_nothing_is_near():
    """Leaving out the configurations in between where the swept spheres meet nothing finds
    every hit that checking every moving segment finds, on the same low sweeps."""
    import functools

    env = CollabEnv(task="grocery", items=6)
    env.reset(seed=20011)
    env.rules.collision_resolution = 0.01
    rng = np.random.default_rng(5)
    hits = 0
    for _ in range(60):
        tools = env.tools()
        target = tools.copy()
        for i in range(2):
            goal = env.scene.top(env.task_spec.objects[rng.integers(6)]) + (0, 0, 0.01)
            step = goal - tools[i]
            target[i] = tools[i] + step * min(1.0, 0.25 / max(np.linalg.norm(step), 1e-9))
        env._joints, env._joint_targets = {}, {}
        pruned = set(env._collision_check(target))
        world = env._world
        check = world.check_path
        world.check_path = functools.partial(check, prune=False)
        env._joints, env._joint_targets = {}, {}
        every = set(env._collision_check(target))
        world.check_path = check
        assert bool(pruned) == bool(every), (pruned, every)
        hits += bool(every)
        env.step(target.reshape(-1).astype(np.float32))
    env.close()
    assert hits > 0
