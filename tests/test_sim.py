"""The simulator: scenes, envs (check_env), encoder, IK, constraint checker, expert."""

from __future__ import annotations

import json
import math
import re

import gymnasium as gym
import numpy as np
import pytest

from conftest import run_sgdt
from sgdt.sim.constraints import ConstraintChecker, load_rules
from sgdt.sim.encoder import DEFAULT_OBS, OBS_DIMS, encode_plan
from sgdt.sim.env import CollabEnv
from sgdt.errors import InputError
from sgdt.sim.expert import Expert, run_episode
from sgdt.symbolic.plan import Plan, Step
from sgdt.symbolic.problems import canonical_plan, generate
from sgdt.sim.robots import ik_for
from sgdt.sim.layout import ARMS, half_height
from sgdt.sim.scene import Scene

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


def test_constraint_rules_change_bad_actions_and_say_so():
    rules = load_rules("sandwich", robots=("chad", "dave"))
    checker = ConstraintChecker(rules, ("chad", "dave"))
    tools = np.array([[0.5, 0.2, 0.4], [-0.5, 0.8, 0.4]])
    safe, changes = checker.check([np.nan, 0.2, 0.4, -0.5, 0.8, np.inf], tools, 0)
    assert np.all(np.isfinite(safe)) and any(c.startswith("nonfinite") for c in changes)
    safe, changes = checker.check([50, 50, -9, -0.5, 0.8, 0.4], tools, 0)
    assert any(c.startswith("workspace: chad") for c in changes)
    assert np.linalg.norm(safe[:3] - tools[0]) <= rules.max_step + 1e-9
    assert safe[2] >= rules.min_height
    safe, changes = checker.check([0.0, 0.5, 0.4, 0.0, 0.55, 0.4],
                                  np.array([[0.1, 0.5, 0.4], [-0.1, 0.6, 0.4]]), 0)
    assert any(c.startswith("min_arm_distance: dave holds") for c in changes)
    assert np.allclose(safe[3:], [-0.1, 0.6, 0.4])
    with pytest.raises(InputError, match="6 numbers"):
        checker.check([1, 2, 3], tools, 0)


@pytest.mark.parametrize("text,message", [
    ('task = "sandwich"\n[rules]\nmax_step = 0.2\n', "missing from [rules]"),
    ('task = "sandwich"\n[rules]\nmax_step = "far"\nmin_height = 0.1\nmin_arm_distance = 0.2\n'
     'ik = true\n', "non-negative number"),
    ('task = "sandwich"\n[rules\n', "not valid TOML"),
    ('task = "grocery"\n', "expected 'sandwich'"),
    ('task = "sandwich"\n[rules]\nmax_step = 0.2\nmin_height = 0.1\nmin_arm_distance = 0.2\n'
     'ik = true\nteleport = 1\n', "unknown rule"),
    ('task = "sandwich"\n[rules]\nmax_step = 0.2\nmin_height = 0.1\nmin_arm_distance = 0.2\n'
     'ik = true\n[workspace.chad]\nx = [1, 0]\ny = [0, 1]\nz = [0, 1]\n', "low < high"),
])
def test_bad_rule_files_get_clear_errors(tmp_path, text, message):
    path = tmp_path / "rules.toml"
    path.write_text(text)
    with pytest.raises(InputError, match=re.escape(message)) as err:
        load_rules("sandwich", path, ("chad", "dave"))
    assert str(path) in str(err.value)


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


@pytest.mark.slow
@pytest.mark.parametrize("task,items", [("sandwich", 5), ("sandwich", 6), ("sandwich", 8),
                                        ("grocery", 6)])
def test_expert_succeeds_physically_on_every_seed(task, items):
    """The expert that writes the training data finishes every episode. Twelve seeds per size
    here; `sgdt collect` records the expert's success rate over every episode it writes."""
    env = CollabEnv(task=task, items=items)
    results = [run_episode(env, seed=seed) for seed in range(12)]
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


def test_cli_simulate_json_and_gif(tmp_path):
    gif = tmp_path / "ep.gif"
    proc = run_sgdt("simulate", "grocery", "--episodes", "2", "--seed", "7", "--json", "--gif",
                    str(gif))
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert set(out) >= {"episodes", "success_rate", "subgoal_rate", "mean_steps", "seconds",
                        "placement_success_rate", "collisions_per_episode",
                        "episodes_with_collisions"}
    assert out["episodes"] == 2 and out["success_rate"] == 1.0
    assert out["placement_success_rate"] == 1.0 and out["episodes_with_collisions"] == 0
    assert out["collisions_per_episode"] == {"arm-arm": 0, "arm-fixture": 0, "arm-item": 0}
    from PIL import Image

    with Image.open(gif) as im:
        assert im.n_frames > 20 and im.size == (640, 480)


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


def test_cli_check_reach(tmp_path):
    problem = tmp_path / "p.pddl"
    run_sgdt("problem", "sandwich", "--items", "5", "--seed", "4", "-o", str(problem))
    from sgdt.data import domain_path

    plan = run_sgdt("plan", str(domain_path("sandwich-making")), str(problem)).stdout
    ok = run_sgdt("check-reach", str(problem), "-", stdin=plan)
    assert ok.returncode == 0 and "all 10 subgoals reachable" in ok.stdout
    spec = generate("sandwich", items=5, seed=4)
    first = spec.order[0]
    other = "chad" if spec.owners[first] == "dave" else "dave"
    text = problem.read_text().replace(f"(belongs-to {first} {spec.owners[first]})",
                                       f"(belongs-to {first} {other})")
    problem.write_text(text)
    bad_plan = plan.replace(f"PICK {spec.owners[first]} {first}", f"PICK {other} {first}", 1)
    bad_plan = bad_plan.replace(f"PUT {spec.owners[first]} {first}", f"PUT {other} {first}", 1)
    proc = run_sgdt("check-reach", str(problem), "-", "--json", stdin=bad_plan)
    assert proc.returncode == 1, proc.stderr
    out = json.loads(proc.stdout)
    assert not out["reachable"] and out["unreachable"][0]["robot"] == other
    assert "outside its workspace" in out["unreachable"][0]["reason"]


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
        action = expert.act()
        if (t // 8) % 2:  # each tool towards a point 2 cm inside an item, or low anywhere
            tools = env.tools()
            for i in range(2):
                goal = scene.top(items[rng.integers(len(items))]) - (0, 0, 0.02) \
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


def test_paper_state_data_train_a_model_that_reads_it_and_refuse_to_mix(tmp_path):
    from sgdt.errors import InputError
    from sgdt.gcdt.dataset import collect, load
    from sgdt.gcdt.model import GCDTConfig
    from sgdt.gcdt.train import TrainConfig, load_model, train

    collect("sandwich", 5, 2, 0, 0.005, tmp_path / "paper", workers=1, obs="paper")
    collect("sandwich", 5, 2, 0, 0.005, tmp_path / "subgoal", workers=1, obs="subgoal")
    data = load(tmp_path / "paper")
    assert data.meta["obs"] == "paper" and data.states[0].shape[1] == 31
    # the same episodes: both kinds share the tools and the flag, step by step
    other = load(tmp_path / "subgoal")
    assert np.array_equal(data.states[0][:, :6], other.states[0][:, :6])
    assert np.array_equal(data.states[0][:, -1], other.states[0][:, -1])
    cfg = TrainConfig(steps=3, checkpoint_every=3)
    train([str(tmp_path / "paper")], tmp_path / "m", cfg, GCDTConfig(use_goals=False))
    model = load_model(tmp_path / "m")
    assert model.cfg.obs == "paper" and model.embed_state.in_features == 31
    with pytest.raises(InputError, match="different observations"):
        train([str(tmp_path / "paper"), str(tmp_path / "subgoal")], tmp_path / "x", cfg)
    with pytest.raises(InputError, match="reads the 'paper' observation"):
        train([str(tmp_path / "subgoal")], tmp_path / "y", cfg, init=str(tmp_path / "m"))
    # a checkpoint written before config.json named its observation read the subgoal one
    legacy = tmp_path / "legacy"
    train([str(tmp_path / "subgoal")], legacy, cfg)
    config = json.loads((legacy / "config.json").read_text())
    del config["obs"]
    (legacy / "config.json").write_text(json.dumps(config))
    assert load_model(legacy).cfg.obs == "subgoal"


def test_collect_records_the_default_observation_on_the_command_line_too():
    from sgdt.cli.sim import Obs

    assert Obs.paper.value == DEFAULT_OBS  # the CLI's default does not import the encoder
    result = run_sgdt("collect", "--help")
    assert "[default: paper]" in re.sub(r"\s+", " ", re.sub(r"[│╭╮╰╯─]", " ", result.stdout))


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
