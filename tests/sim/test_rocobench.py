"""RoCoBench's own MuJoCo scenes through the second backend (sgdt.sim.rocobench): both scenes
load from the RoCo checkout beside the clone, their items rest on the table, a grasp is RoCo's
weld (the item comes onto the tool and moves with the arm), a release lets it fall, an item
can be set down by hand, and the scene renders headless."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import ROCO
from conftest import need_roco as _need_roco
from sgdt.errors import InputError, ResourceError
from sgdt.sim.backend import SceneBackend, scene_class

pytestmark = pytest.mark.sim


@pytest.fixture(params=["sandwich", "grocery"])
def scene(request):
    _need_roco()
    from sgdt.sim.rocobench import RoCoScene

    s = RoCoScene(request.param, ROCO)
    yield s
    s.close()


def test_both_scenes_load_with_their_items_resting_on_the_table(scene):
    scene.settle(500)  # 1 s
    table = scene.position("table_top")[2]
    for item in scene.task.items:
        z = scene.position(item)[2]
        assert table < z < table + 0.4, (item, z, table)
    before = {i: scene.position(i) for i in scene.task.items}
    scene.settle(500)
    assert all(np.linalg.norm(scene.position(i) - before[i]) < 0.005 for i in before)  # at rest
    sandwich = scene.spec_task == "sandwich"
    assert set(scene.arms) == ({"chad", "dave"} if sandwich else {"alice", "bob"})
    assert scene.model.nu == (24 if sandwich else 17)  # as SOURCE.md counts them
    assert sum(len(scene.actuators(r)) for r in scene.arms) == scene.model.nu
    ik = {r: [scene.mj.mj_id2name(scene.model, scene.mj.mjtObj.mjOBJ_JOINT, j)
              for _, j in scene.joints(r)] for r in scene.arms}
    assert [len(ik[r]) for r in scene.arms] == ([7, 12] if sandwich else [7, 8])
    assert not [j for r in ik for j in ik[r] if "finger" in j or "thumb" in j]  # RoCo's IK set
    heights = ({"bread_slice1": 0.015, "bacon": 0.005} if sandwich
               else {"apple": 0.064, "banana": 0.037, "milk": 0.139})
    for item, h in heights.items():
        assert abs(scene.half_height(item) - h) < 0.004, (item, scene.half_height(item))


def test_a_grasp_is_a_weld_that_carries_the_item_and_a_release_drops_it(scene):
    robot, item = next(iter(scene.arms)), scene.task.items[2]
    scene.settle(200)
    assert scene.holding(robot) is None
    far = np.linalg.norm(scene.position(item)[:2] - scene.tool(robot)[:2])
    gripper = scene.arms[robot].gripper  # RoCo's grasp actuator, where the arm has one
    ctrl = (lambda: float(scene.data.ctrl[scene.model.actuator(gripper[0]).id])) if gripper \
        else None
    if gripper:
        assert ctrl() == gripper[2]  # open at the start
    scene.attach(robot, item)
    scene.settle(400)
    assert scene.holding(robot) == item
    if gripper:
        assert ctrl() == gripper[1]  # closed on the item, as RoCo's grasp does
    near = np.linalg.norm(scene.position(item)[:2] - scene.tool(robot)[:2])
    assert near < far / 2, (far, near)  # pulled onto the tool, as RoCo's weld pulls it
    rail = scene.actuators(robot)[0]
    start_tool, start_item = scene.tool(robot), scene.position(item)
    scene.control(robot, {rail: float(scene.data.ctrl[scene.model.actuator(rail).id]) + 0.3})
    scene.settle(1000)
    moved = scene.tool(robot) - start_tool
    assert np.linalg.norm(moved) > 0.02
    # carried along (a tall carton, welded at its top, swings down a little as it goes)
    assert np.allclose((scene.position(item) - start_item)[:2], moved[:2], atol=0.03)
    with pytest.raises(InputError, match="already holds"):
        scene.attach(robot, scene.task.items[3])
    held_z = scene.position(item)[2]
    assert scene.release(robot) == item and scene.holding(robot) is None
    scene.settle(600)
    assert scene.position(item)[2] <= held_z + 0.005  # it fell, or lay on what was below it
    assert not scene.data.eq_active[scene._weld(robot, item)]  # the weld is off
    if gripper:
        assert ctrl() == gripper[2]  # and the gripper open again


def test_an_item_is_set_down_by_hand_and_stays(scene):
    item = "bread_slice1" if scene.spec_task == "sandwich" else "cereal"  # flat: no rolling
    scene.settle(300)
    x0, y0, z0 = scene.position(item)
    surface = z0 - scene.half_height(item)  # where it rests at load
    to = (x0, y0 - 0.08, surface + scene.half_height(item) + 0.01)  # 8 cm on, free table
    scene.set_pose(item, to, yaw=0.5)
    assert np.allclose(scene.data.xquat[scene.model.body(item).id],
                       (np.cos(0.25), 0.0, 0.0, np.sin(0.25)), atol=1e-6)
    scene.settle(800)
    x, y, z = scene.position(item)
    assert abs(x - to[0]) < 0.02 and abs(y - to[1]) < 0.02
    assert abs(z - scene.half_height(item) - surface) < 0.01  # on the table, not in it
    with pytest.raises(InputError, match="not a free body"):
        scene.set_pose("table_top", (0, 0, 1))


def test_the_scene_renders_headless_and_is_a_backend(scene):
    image = scene.render(160, 120)
    assert image.shape == (120, 160, 3) and image.std() > 10  # a picture, not a blank
    assert isinstance(scene, SceneBackend)


def test_backends_are_named_and_a_bad_checkout_is_said(tmp_path):
    from sgdt.sim.scene import Scene

    assert scene_class("pybullet") is Scene and issubclass(Scene, SceneBackend)
    with pytest.raises(InputError, match="unknown simulator 'gazebo'"):
        scene_class("gazebo")
    pytest.importorskip("mujoco")
    from sgdt.sim.rocobench import RoCoScene

    with pytest.raises(ResourceError, match="is not a RoCo checkout"):
        RoCoScene("sandwich", tmp_path)
    with pytest.raises(InputError, match="no 'stacking' scene"):
        RoCoScene("stacking", ROCO)


def test_ik_holds_a_grip_upright_turned_as_asked_from_roco_s_keyframe(scene):
    """The scene starts from RoCo's keyframe 0 (the arms raised over their sides, not the
    MJCF's zero pose), and IK reaches a point with the grip turned so that a held item stands
    upright at the yaw asked for (its rotation rows), not only the point."""
    key = scene.mj.MjData(scene.model)
    scene.mj.mj_resetDataKeyframe(scene.model, key, 0)
    assert np.allclose(scene.data.qpos, key.qpos)
    for robot, yaw in ((r, y) for r in scene.arms for y in (0.0, np.pi / 2)):
        target = scene.tool(robot) + np.array([0.05, 0.05, -0.05])
        joints, error = scene.solve(robot, target, yaw=yaw)
        assert error < 0.005, (yaw, error)
        probe = scene.mj.MjData(scene.model)
        probe.qpos[:] = scene.data.qpos
        probe.qpos[[scene.model.jnt_qposadr[j] for _, j in scene.joints(robot)]] = joints
        scene.mj.mj_kinematics(scene.model, probe)
        body, relative = scene.grip(robot)
        held = np.zeros(4)  # the orientation a welded item would have: grip * relative^-1
        inverse = np.zeros(4)
        scene.mj.mju_negQuat(inverse, relative)
        scene.mj.mju_mulQuat(held, probe.xquat[body], inverse)
        want = np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])
        assert abs(abs(float(held @ want)) - 1.0) < 1e-3, (robot, yaw, held)


def _spec(task, seed):
    from sgdt.symbolic.problems import generate

    return generate(task, seed=seed, items=5)  # a grocery problem has no size


def test_a_layout_is_laid_out_where_the_problem_puts_it_and_roco_s_check_judges_it(scene):
    from sgdt.sim.rocobench_expert import lay_out, success

    spec = _spec(scene.spec_task, 10003)
    lay_out(scene, spec)
    for item, (x, y) in spec.positions.items():  # RoCo's drop: it lands where it was put
        assert np.linalg.norm(scene.position(item)[:2] - (x, y)) < 0.02, item
    assert not success(scene, spec)  # nothing is stacked or packed yet
    if scene.spec_task == "sandwich":  # a stack laid by hand, bottom up: RoCo's chain
        below = "cutting_board"
        for item in spec.order:
            scene.set_pose(item, scene.top(below) + np.array([0, 0, 0.03]))
            scene.settle(300)
            below = item
        assert success(scene, spec)
        scene.set_pose(spec.order[2], (0.6, 0.7, 0.25))  # the middle taken out: no chain
        scene.settle(300)
        assert not success(scene, spec)
    else:  # every item put into the bin: packed
        for k, item in enumerate(spec.order):
            x, y, _ = scene.data.site(f"bin_{('front', 'back')[k // 3]}_"
                                      f"{('left', 'middle', 'right')[k % 3]}").xpos
            scene.set_pose(item, (x, y, 0.35))
            scene.settle(300)
        assert success(scene, spec)
        scene.set_pose(spec.order[0], (-0.6, 0.4, 0.3))  # one left on the table
        scene.settle(300)
        assert not success(scene, spec)
    with pytest.raises(InputError, match="cannot be laid out"):
        lay_out(scene, _spec("grocery" if scene.spec_task == "sandwich" else "sandwich", 1))


@pytest.mark.slow
def test_the_expert_packs_the_groceries_as_roco_judges_it_without_a_collision():
    """The whole canonical plan by the scripted expert in RoCoBench's packing scene (a test
    seed): every item in the bin by RoCo's check, no contact RoCo forbids."""
    _need_roco()
    from sgdt.sim.rocobench_expert import run_expert

    episode = run_expert(_spec("grocery", 10001), rocobench=ROCO)
    assert episode.success and not episode.failed, episode.to_dict()
    assert episode.collisions == {} and episode.steps > 12
    assert 0 < episode.physics_seconds < episode.seconds


@pytest.mark.slow
def test_sgdt_simulate_stacks_a_sandwich_in_roco_s_scene(tmp_path):
    """`sgdt simulate --sim rocobench` as a user runs it: Chad and the humanoid Dave stack a
    held-out recipe on RoCo's board by RoCo's check, with no collision, and write the GIF."""
    _need_roco()
    import json

    from conftest import run_sgdt

    gif = tmp_path / "roco.gif"
    proc = run_sgdt("simulate", "sandwich", "--items", "5", "--seed", "10000", "--sim",
                    "rocobench", "--rocobench", str(ROCO), "--json", "--gif", str(gif))
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["sim"] == "rocobench" and out["success_rate"] == 1.0, out
    assert out["episodes_with_collisions"] == 0 and gif.stat().st_size > 10_000
    bad = run_sgdt("simulate", "sandwich", "--sim", "rocobench", "--rocobench", str(tmp_path))
    assert bad.returncode != 0 and "is not a RoCo checkout" in bad.stderr
    bad = run_sgdt("simulate", "sandwich", "--sim", "rocobench", "--parallel")
    assert bad.returncode != 0 and "--parallel runs cube sorting's plans" in bad.stderr


@pytest.mark.slow
def test_three_arms_sort_cubes_with_a_handover_in_roco_s_sorting_scene():
    """RoCoBench's sorting scene: RoCo's three robots (alice's UR5e with the Robotiq gripper,
    bob's Panda, chad's UR5e with suction), each sliding on its rail; a layout whose blue square
    must pass from bob to alice through the shared panel 3, carried out by the expert from the
    family's plan and judged by RoCo's check (within 10 cm of the target panel's middle)."""
    _need_roco()
    from sgdt.sim.rocobench import RoCoScene
    from sgdt.sim.rocobench_expert import Expert, lay_out, on_panel, success
    from sgdt.symbolic.problems import canonical_plan
    from sgdt.symbolic.tasks import TaskSpec
    from sgdt.tasks.sort.symbolic import CUBES, PANEL_XY, TARGETS, handovers

    scene = RoCoScene("sort", ROCO)
    try:
        assert set(scene.arms) == {"alice", "bob", "chad"} and scene.model.nu == 25
        start = {"blue_square": "panel5", "pink_polygon": "panel4", "yellow_trapezoid": "panel7"}
        spec = TaskSpec("sort", CUBES, {}, {c: PANEL_XY[p] for c, p in start.items()}, 30000,
                        "any", 0, {c: 0.3 for c in CUBES})
        lay_out(scene, spec)
        for cube, panel in start.items():  # each cube rests where the problem lays it
            assert np.linalg.norm(scene.position(cube)[:2] - PANEL_XY[panel]) < 0.02, cube
        assert on_panel(scene, "pink_polygon", "panel4") and not success(scene, spec)
        plan = canonical_plan(spec)
        assert handovers(plan) == 1 and {s.args[0] for s in plan} == {"alice", "bob", "chad"}
        episode = Expert(scene, spec).run(plan)
        assert episode.success and not episode.failed, episode.to_dict()
        assert all(on_panel(scene, c, TARGETS[c]) for c in CUBES)
        assert episode.collisions == {}, episode.collisions
        assert episode.together == 0  # one arm at a time
    finally:
        scene.close()
    # the same plan with arms at once: chad sorts the yellow cube while bob hands the blue
    # square over, and the episode is shorter for it
    scene = RoCoScene("sort", ROCO)
    try:
        lay_out(scene, spec)
        together = Expert(scene, spec).run(plan, parallel=True)
        assert together.success and not together.failed, together.to_dict()
        assert together.collisions == {}, together.collisions
        assert together.together > 50 and together.steps < 0.8 * episode.steps, (
            together.steps, episode.steps)
        # the episode says its plan's schedule: fewer rounds than steps
        assert together.length == len(plan) and together.rounds < len(plan)
        assert "rounds" not in episode.to_dict() and together.to_dict()["rounds"] > 0
    finally:
        scene.close()


def _contacts_one_by_one(collisions, handling):
    """The collisions of the contacts now, read one contact at a time: the definition that
    :meth:`_Collisions.pairs` computes over arrays."""
    m, d = collisions.scene.model, collisions.scene.data
    out = []
    for c in d.contact[:d.ncon]:
        a, b = int(m.geom_bodyid[c.geom1]), int(m.geom_bodyid[c.geom2])
        depth = max(0.0, -float(c.dist))
        ra, rb = collisions.owner.get(a), collisions.owner.get(b)
        if ra and rb and ra != rb:
            first, second = sorted(((ra, a), (rb, b)))
            out.append(("arm-arm", first[0], m.body(first[1]).name, second[0], depth))
        for arm_body, other in ((a, b), (b, a)):
            arm = collisions.owner.get(arm_body)
            if arm is None or collisions.owner.get(other):
                continue
            held = handling.get(arm)
            held = held if isinstance(held, (set, frozenset)) else {held}
            kind = collisions.fixtures.get(other)
            name = m.body(arm_body).name
            if kind == "table" and arm_body not in collisions.allowed:
                out.append(("arm-fixture", arm, name, "table", depth))
            elif kind is not None and kind != "table":
                out.append(("arm-fixture", arm, name, "bin", depth))
            elif other in collisions.items and collisions.items[other] not in held:
                out.append(("arm-item", arm, name, collisions.items[other], depth))
    return out


@pytest.mark.parametrize("scene", ["sandwich", "grocery", "sort"], indirect=True)
def test_the_collisions_read_from_the_contact_arrays_are_those_of_each_contact(scene):
    """Arms posed at random (into the table, the bin, the panels, each other) with items
    thrust into their tools: the collisions picked out of MuJoCo's contact arrays are, one for
    one, those of each contact read on its own, and a held item is never one."""
    from sgdt.sim.rocobench_expert import _Collisions

    items = [n for n in scene.task.items][:4]
    collisions = _Collisions(scene, items)
    rng = np.random.default_rng(0)
    kinds = set()
    for trial in range(40):
        for robot in scene.arms:
            _, adrs, lo, hi = scene._index[robot]
            lo, hi = np.maximum(lo, -3.0), np.minimum(hi, 3.0)
            scene.data.qpos[adrs] = rng.uniform(lo, hi)
        robots = list(scene.arms)
        if trial % 4 == 3:  # both tools sent to one point between the arms: they meet
            meet = (scene.tool(robots[0]) + scene.tool(robots[1])) / 2
            for robot in robots:
                joints, _ = scene.solve(robot, meet, yaw=None)
                scene.data.qpos[scene._index[robot].qpos] = joints
        for item, robot in zip(items, robots + robots):
            scene.set_pose(item, scene.tool(robot) + rng.normal(0, 0.02, 3), 0.0)
        scene.mj.mj_forward(scene.model, scene.data)
        handling = {robots[0]: items[0]} if trial % 2 else {}
        got = list(collisions.pairs(handling))
        assert got == _contacts_one_by_one(collisions, handling)
        assert not any(k == "arm-item" and arm == robots[0] and other == items[0]
                       for k, arm, _, other, _ in got if handling)
        kinds |= {(k, other if k == "arm-fixture" else "") for k, _, _, other, _ in got}
    want = {("arm-item", ""), ("arm-fixture", "table"), ("arm-arm", "")}
    if scene.spec_task == "grocery":
        want.add(("arm-fixture", "bin"))
    assert want <= kinds, kinds


def test_an_items_extent_is_that_of_its_geoms_box_corners_as_it_lies(scene):
    """extent(): the lowest and highest corners of the item's colliding geoms' boxes, turned
    as the item lies (turned at random), each corner computed on its own."""
    m, d = scene.model, scene.data
    rng = np.random.default_rng(1)
    signs = [np.array([x, y, z]) for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]
    for item in scene.task.items:
        scene.set_pose(item, np.array([0.0, 0.3, 0.5]), float(rng.uniform(0, 6)))
        body = scene.body_id(item)
        d.qpos[m.jnt_qposadr[m.body_jntadr[body]] + 3:][:4] = rng.normal(size=4) / 2
        scene.mj.mj_forward(m, d)
        heights = [(d.geom_xmat[g].reshape(3, 3) @ (m.geom_aabb[g][:3] + s * m.geom_aabb[g][3:])
                    + d.geom_xpos[g])[2] for g in range(m.ngeom) if m.geom_bodyid[g] == body
                   and (m.geom_contype[g] or m.geom_conaffinity[g]) for s in signs]
        below, above = scene.extent(item)
        z = d.xpos[body][2]
        assert below == pytest.approx(z - min(heights), abs=1e-12)
        assert above == pytest.approx(max(heights) - z, abs=1e-12)


def test_an_ik_step_is_the_damped_inverse_plus_the_pull_in_the_null_space():
    """ik_step's one SVD gives what the damped inverse and the pseudo-inverse's null-space
    projector give, for position-only and position-and-turn Jacobians, wide and tall, and a
    Jacobian of lower rank (an arm at a singularity)."""
    from sgdt.sim.rocobench import ik_step

    rng = np.random.default_rng(2)
    for rows, cols in ((3, 7), (6, 7), (6, 6), (6, 4)):
        for rank_drop in (False, True):
            J = rng.normal(size=(rows, cols))
            if rank_drop:
                J[-1] = J[0]
            e, back = rng.normal(size=rows), rng.normal(size=cols)
            damped = J.T @ np.linalg.inv(J @ J.T + 0.05 ** 2 * np.eye(rows))
            want = damped @ e + (np.eye(cols) - np.linalg.pinv(J) @ J) @ back
            assert np.allclose(ik_step(J, e, back, 0.05), want, atol=1e-9)


def test_how_far_a_held_item_hangs_is_the_scene_files_not_the_layouts():
    """hang_when_held is measured from the scene's keyframe: the same on two layouts and after
    the scene has run (the env keeps it per scene file, so an episode must not depend on
    which episode came first in the process)."""
    from sgdt.sim.rocobench import RoCoScene
    from sgdt.sim.rocobench_expert import lay_out

    _need_roco()
    hangs = []
    for seed in (10003, 10004):
        scene = RoCoScene("sandwich", ROCO)
        try:
            lay_out(scene, _spec("sandwich", seed))
            first = {r: scene.hang_when_held(r, "bread_slice1") for r in scene.arms}
            scene.settle(200)
            assert {r: scene.hang_when_held(r, "bread_slice1") for r in scene.arms} == first
            hangs.append(first)
        finally:
            scene.close()
    assert hangs[0] == hangs[1] and all(v > 0 for v in hangs[0].values())
