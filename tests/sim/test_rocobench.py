"""RoCoBench's own MuJoCo scenes through the second backend (sgdt.sim.rocobench): both scenes
load from the RoCo checkout beside the clone, their items rest on the table, a grasp is RoCo's
weld (the item comes onto the tool and moves with the arm), a release lets it fall, an item
can be set down by hand, and the scene renders headless."""

from __future__ import annotations

import os

import numpy as np
import pytest

from conftest import ROOT
from sgdt.errors import InputError, ResourceError
from sgdt.sim.backend import SceneBackend, scene_class

pytestmark = pytest.mark.sim
os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco's first import, as the module does
ROCO = ROOT.parent / "shared" / "rocobench"
if not ROCO.is_dir():
    ROCO = __import__("pathlib").Path(os.environ.get("SGDT_ROCOBENCH", ROCO))


@pytest.fixture(params=["sandwich", "grocery"])
def scene(request):
    if not ROCO.is_dir():
        if os.environ.get("CI"):
            pytest.fail(f"shared/rocobench not found at {ROCO}")
        pytest.skip("shared/rocobench not found beside the checkout")
    pytest.importorskip("mujoco")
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
    scene.attach(robot, item)
    scene.settle(400)
    assert scene.holding(robot) == item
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
    with pytest.raises(InputError, match="no 'sort' scene"):
        RoCoScene("sort", ROCO)


def reach(scene, robot, target, seconds: float = 10.0, within: float = 0.01) -> float:
    """Drive ``robot``'s tool to ``target`` through its servos; the distance left."""
    joints, _ = scene.solve(robot, target)
    for _ in range(int(seconds / 0.1)):
        scene.drive(robot, joints)
        if np.linalg.norm(scene.tool(robot) - target) < within:
            break
    return float(np.linalg.norm(scene.tool(robot) - target))


def test_an_arm_driven_by_its_servos_picks_an_item_and_puts_it_down_elsewhere(scene):
    """One PICK and one PUT by hand-written waypoints: IK on the MJCF arm, the servos, RoCo's
    weld, MuJoCo's physics. Sandwich: Chad puts the bottom slice on the cutting board;
    grocery: Alice puts the banana into the bin's front-left slot."""
    if scene.spec_task == "sandwich":  # let go over the board
        robot, item = "chad", "bread_slice1"
        goal = scene.top("cutting_board")
        drop = 0.08
    else:  # over the slot, into the bin
        robot, item = "alice", "banana"
        goal, drop = scene.data.site("bin_front_left").xpos.copy(), 0.08
    scene.settle(200)
    up = np.array([0.0, 0.0, 0.12])
    assert reach(scene, robot, scene.top(item) + up) < 0.01
    assert reach(scene, robot, scene.top(item) + np.array([0.0, 0.0, 0.05])) < 0.02
    scene.attach(robot, item)
    assert reach(scene, robot, scene.tool(robot) + up) < 0.02
    assert reach(scene, robot, goal + up + np.array([0.0, 0.0, 0.08])) < 0.02
    assert reach(scene, robot, goal + np.array([0.0, 0.0, drop])) < 0.03
    released = scene.position(item)[2]
    scene.release(robot)
    reach(scene, robot, scene.tool(robot) + up, seconds=2)
    scene.settle(500)
    at = scene.position(item)
    assert at[2] < released - 0.02  # let go in the air: it fell
    if scene.spec_task == "sandwich":  # on the board, as RoCo's check has it: touching it
        assert scene.touching(item, "cutting_board") and not scene.touching(item, "table")
        assert np.linalg.norm(at[:2] - goal[:2]) < 0.1, (at, goal)
    else:  # in the bin, in the slot it was put into: the nearest slot, under its site
        slots = {n: scene.data.site(n).xpos for n in ("bin_front_left", "bin_front_middle",
                                                       "bin_front_right", "bin_back_left",
                                                       "bin_back_middle", "bin_back_right")}
        nearest = min(slots, key=lambda n: np.linalg.norm(at[:2] - slots[n][:2]))
        assert nearest == "bin_front_left" and at[2] < goal[2], (at, goal)
        assert scene.touching(item, "bin_inside") and not scene.touching(item, "table")
