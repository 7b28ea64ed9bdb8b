"""RoCoBench's own scenes in MuJoCo: the second simulator backend (:mod:`sgdt.sim.backend`).

The MJCF files come from a RoCo checkout (``rocobench/envs/task_sandwich.xml``,
``task_pack.xml``, ``task_sort.xml``; the folder is given, or ``$SGDT_ROCOBENCH``), loaded with
``mujoco.MjModel.from_xml_path``; RoCo's Python package is not imported (it pins MuJoCo 2.3
and loads LLM clients). The robots are RoCo's: sandwich making with the UR5e with suction
(chad) and the humanoid (dave), grocery packing with the UR5e with a Robotiq gripper (alice)
and the Panda (bob), cube sorting with all three of those UR5e and Panda arms (alice, bob, chad)
on their rails along the table. A grasp is RoCo's: the scene's weld equality between the item
and the tool (``bacon_suction``, ``bacon_rpalm``, ``apple_top_robotiq``, ``apple_top_panda``)
switched on, so the item is pulled onto the tool and moves with it; a release switches it off
and the item falls under MuJoCo's physics.

What this backend has: the scene from RoCo's keyframe 0 (where RoCo starts an episode), the
items' poses, grasps and releases, settling, setting an item's pose, the arms' rail and joint
actuators by name, the tools' positions, IK (damped least squares on MuJoCo's own site
Jacobians over RoCo's own IK joints: the tool's position and the grip's orientation, so that
a held item stays upright, with a pull back to the keyframe's posture in the null space) and
driving the arms' position servos (the arms' weight held off them while driven), contacts,
rendering (headless through EGL: Debian's libegl1 and libgl1-mesa-dri, which scripts/setup
installs). The scripted expert and RoCo's success check on it: :mod:`sgdt.sim.rocobench_expert`.
The env on this backend (the GCDT's waypoints through these servos):
:mod:`sgdt.sim.rocobench_env`, cube sorting so far (issue 31).
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

from sgdt.errors import InputError, ResourceError

ENVS = Path("rocobench") / "envs"
# headless: no display, software EGL (before mujoco is first imported: it reads it then)
os.environ.setdefault("MUJOCO_GL", "egl")


@dataclass(frozen=True)
class RoCoArm:
    """One of RoCo's robots, by the names its MJCF gives it."""

    robot: str  # the domain's name: chad, dave, alice, bob
    model: str  # RoCo's: ur5e_suction, humanoid, ur5e_robotiq, panda (its root body)
    tool_site: str  # where the tool is
    weld: str  # the weld equalities' names: item + this suffix
    actuator_prefix: tuple[str, ...]  # the actuators that move it
    ik_joints: tuple[str, ...] = ()  # the joints IK moves: RoCo's own ik_joint_names
    # RoCo's grasp actuator and its targets closed (grasping) and open (released), as its
    # SimRobot.get_grasp_ctrl_val has them; none for the suction cup and the hand (disabled)
    gripper: tuple[str, float, float] | None = None
    # IK's pull back to the keyframe's posture (kept the UR5e's forearm off the table; the
    # humanoid, whose joints sit near their limits there, then stopped short of its targets)
    posture: float = 0.1


class _ArmIndex(NamedTuple):
    """Where an arm's IK joints sit in MuJoCo's arrays, and their ranges (read once at load:
    IK and every control step use them)."""

    dof: np.ndarray  # in qvel, qfrc_* (ints)
    qpos: np.ndarray  # in qpos (ints)
    low: np.ndarray  # the joints' ranges (-inf, inf where unlimited)
    high: np.ndarray


def ik_step(J: np.ndarray, e: np.ndarray, back: np.ndarray, damping: float) -> np.ndarray:
    """One damped-least-squares step of IK: ``J' (J J' + d^2 I)^-1 e``, plus the posture's
    pull ``back`` projected on the Jacobian's exact null space, ``(I - pinv(J) J) back`` (the
    damped inverse's projector would leak it into the task: the humanoid then stopped 2 cm
    short). One SVD ``J = U S V'`` gives both: the damped inverse is ``V S/(S^2 + d^2) U'``
    and the projector ``I - V_r V_r'`` over the singular values pinv keeps."""
    u, sv, vt = np.linalg.svd(J, full_matrices=False)
    step = vt.T @ ((sv / (sv ** 2 + damping ** 2)) * (u.T @ e))
    kept = vt[sv > 1e-15 * sv.max()] if sv.size else vt[:0]
    return step + back - kept.T @ (kept @ back)


@dataclass(frozen=True)
class RoCoTask:
    xml: str
    items: tuple[str, ...]
    arms: tuple[RoCoArm, ...]
    weld_body: str = ""  # the item's body the weld holds ("{item}_top" in packing)
    # keep each arm's rail this far (m) from the room's end walls (table_left, table_right):
    # sorting's arms reach the table's ends, where IK slid a base into the wall
    rail_clearance: float | None = None


def _ur5e(k: int) -> tuple[str, ...]:
    return tuple(f"ur5e_{k}_{j}_joint" for j in ("shoulder_pan", "shoulder_lift", "elbow",
                                                 "wrist_1", "wrist_2", "wrist_3", "base"))


TASKS = {
    "sandwich": RoCoTask(
        "task_sandwich.xml",
        ("bread_slice1", "bread_slice2", "bacon", "beef_patty", "cheese", "tomato", "cucumber",
         "ham"),
        (RoCoArm("chad", "ur5e_suction", "suction_ee", "_suction", ("ur5e_1_", "adhere_gripper"),
                 _ur5e(1)),
         RoCoArm("dave", "humanoid", "right_hand_site", "_rpalm",
                 ("human_base", "thorax", "rclavicle", "rhumerus", "rradius", "rwrist", "rhand",
                  "rfingers", "rthumb", "adhere_hand"),
                 ("human_base_joint", "thoraxry", "thoraxrx", "rclaviclery", "rclaviclerz",
                  "rhumerusrx", "rhumerusry", "rhumerusrz", "rradiusrx", "rwristry", "rhandrx",
                  "rhandrz"), posture=0.0))),
    "grocery": RoCoTask(
        "task_pack.xml", ("apple", "banana", "milk", "bread", "cereal", "soda_can"),
        (RoCoArm("alice", "ur5e_robotiq", "robotiq_ee", "_top_robotiq",
                 ("ur5e_0_", "robotiq_fingers_actuator"), _ur5e(0),
                 ("robotiq_fingers_actuator", 255.0, 0.0)),
         RoCoArm("bob", "panda", "panda_ee", "_top_panda", ("panda_",),
                 tuple(f"panda_joint{i}" for i in range(1, 8)) + ("panda_base_joint",),
                 ("panda_gripper_actuator", 0.0, 255.0))),
        weld_body="{item}_top"),
    "sort": RoCoTask(
        "task_sort.xml", ("blue_square", "pink_polygon", "yellow_trapezoid"),
        (RoCoArm("alice", "ur5e_robotiq", "robotiq_ee", "_top_robotiq",
                 ("ur5e_0_", "robotiq_fingers_actuator"), _ur5e(0),
                 ("robotiq_fingers_actuator", 255.0, 0.0)),
         RoCoArm("bob", "panda", "panda_ee", "_top_panda", ("panda_",),
                 tuple(f"panda_joint{i}" for i in range(1, 8)) + ("panda_base_joint",),
                 ("panda_gripper_actuator", 0.0, 255.0)),
         RoCoArm("chad", "ur5e_suction", "suction_ee", "_top_suction",
                 ("ur5e_1_", "adhere_gripper"), _ur5e(1))),
        weld_body="{item}_weld", rail_clearance=0.3),
}


def _yaw(quat) -> float:
    """The rotation about z of a quaternion (w, x, y, z), for a frame whose z points up or
    down: atan2 of its x axis in the world's xy."""
    w, x, y, z = (float(v) for v in quat)
    return float(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


def rocobench_dir(folder: str | os.PathLike | None = None) -> Path:
    """A RoCo checkout: ``folder``, else ``$SGDT_ROCOBENCH``; it must hold rocobench/envs."""
    given = folder or os.environ.get("SGDT_ROCOBENCH")
    if not given:
        raise ResourceError("no RoCoBench checkout: pass --rocobench DIR or set "
                            "SGDT_ROCOBENCH (a clone of the RoCo repository, MIT licence)")
    path = Path(given).expanduser()
    if not (path / ENVS / "task_sandwich.xml").is_file():
        raise ResourceError(f"{path} is not a RoCo checkout (no {ENVS / 'task_sandwich.xml'})",
                            source=str(path))
    return path


class RoCoScene:
    """One RoCoBench scene of ``task`` (sandwich, grocery or sort), loaded from a RoCo
    checkout."""

    def __init__(self, task: str, rocobench: str | os.PathLike | None = None):
        import mujoco

        if task not in TASKS:
            raise InputError(f"RoCoBench has no {task!r} scene here; choose from "
                             f"{', '.join(TASKS)}")
        self.mj, self.task, self.spec_task = mujoco, TASKS[task], task
        path = rocobench_dir(rocobench) / ENVS / self.task.xml
        try:
            self.model = mujoco.MjModel.from_xml_path(str(path))
        except ValueError as exc:  # MuJoCo's parse errors
            raise ResourceError(f"MuJoCo cannot load {path}: {exc}", source=str(path)) from None
        self.arms = {a.robot: a for a in self.task.arms}
        servo = {int(self.model.actuator_trnid[i][0]): i for i in range(self.model.nu)
                 if self.model.actuator_trntype[i] == mujoco.mjtTrn.mjTRN_JOINT}
        self._joints = {a.robot: [(servo[j], j) for j in (
            self._id(mujoco.mjtObj.mjOBJ_JOINT, name) for name in a.ik_joints)]
            for a in self.task.arms}  # (actuator, joint) of RoCo's IK joints, by arm
        self._grip = {a.robot: self._grip_of(a) for a in self.task.arms}
        self._index = {a.robot: self._index_of(self._joints[a.robot]) for a in self.task.arms}
        self.data = mujoco.MjData(self.model)
        self._box_cache: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._ik_scratch = None  # the MjData solve() poses arms on
        if self.model.nkey:  # RoCo starts every episode from the scene's keyframe 0
            mujoco.mj_resetDataKeyframe(self.model, self.data, 0)
        mujoco.mj_forward(self.model, self.data)
        self._rest = {a.robot: self.data.qpos[self._index[a.robot].qpos].copy()
                      for a in self.task.arms}  # the arms' posture there
        for arm in self.task.arms:  # the servos hold the arms where they were loaded
            for actuator, joint in self.joints(arm.robot):
                self.data.ctrl[actuator] = self.data.qpos[self.model.jnt_qposadr[joint]]
            self._grasp_ctrl(arm.robot, closed=False)  # grippers open
        self.grasps: dict[str, str] = {}  # robot -> item
        self._renderer = None

    # -- names ----------------------------------------------------------------------------
    def _id(self, kind, name: str) -> int:
        i = self.mj.mj_name2id(self.model, kind, name)
        if i < 0:
            raise InputError(f"the RoCoBench scene has no {kind.name[6:].lower()} {name!r}")
        return i

    def _grip_of(self, arm: RoCoArm) -> tuple[int, np.ndarray]:
        m = self.model
        welds = [i for i in range(m.neq) if m.eq_type[i] == self.mj.mjtEq.mjEQ_WELD
                 and self.mj.mj_id2name(m, self.mj.mjtObj.mjOBJ_EQUALITY, i).endswith(arm.weld)]
        if not welds:
            raise InputError(f"the RoCoBench scene has no weld of {arm.robot} (*{arm.weld})")
        # eq_data of a weld: anchor (3), relative position (3), relative quaternion (4), ...
        return int(m.eq_obj2id[welds[0]]), m.eq_data[welds[0]][6:10].copy()

    def _index_of(self, pairs: list[tuple[int, int]]) -> "_ArmIndex":
        m = self.model
        low = np.array([m.jnt_range[j][0] if m.jnt_limited[j] else -np.inf for _, j in pairs])
        high = np.array([m.jnt_range[j][1] if m.jnt_limited[j] else np.inf for _, j in pairs])
        if self.task.rail_clearance is not None:
            zero = self.mj.MjData(m)  # every joint at 0: where each rail's 0 puts its base
            self.mj.mj_kinematics(m, zero)
            walls = [float(zero.geom_xpos[g][0]) for g in range(m.ngeom) if m.geom(g).name in
                     ("table_left", "table_right")]
            if len(walls) != 2:
                raise ResourceError(f"RoCoBench's {self.task.xml} has no table_left and "
                                    "table_right walls to keep the rails from")
            for k, (_, j) in enumerate(pairs):
                if m.jnt_type[j] == self.mj.mjtJoint.mjJNT_SLIDE and m.jnt_axis[j][0] == 1.0:
                    x0 = float(zero.xpos[m.jnt_bodyid[j]][0])
                    low[k] = max(low[k], min(walls) + self.task.rail_clearance - x0)
                    high[k] = min(high[k], max(walls) - self.task.rail_clearance - x0)
        return _ArmIndex(np.array([int(m.jnt_dofadr[j]) for _, j in pairs], dtype=int),
                         np.array([int(m.jnt_qposadr[j]) for _, j in pairs], dtype=int),
                         low, high)

    def _weld(self, robot: str, item: str) -> int:
        return self._id(self.mj.mjtObj.mjOBJ_EQUALITY, item + self.arms[robot].weld)

    def actuators(self, robot: str) -> list[str]:
        """The names of the actuators that move ``robot`` (its rail first)."""
        prefixes = self.arms[robot].actuator_prefix
        names = [self.mj.mj_id2name(self.model, self.mj.mjtObj.mjOBJ_ACTUATOR, i)
                 for i in range(self.model.nu)]
        return [n for n in names if n.startswith(prefixes)]

    # -- the backend's operations -----------------------------------------------------------
    def position(self, name: str) -> np.ndarray:
        return self.data.xpos[self.body_id(name)].copy()

    def has_body(self, name: str) -> bool:
        """Whether the scene has a body ``name`` (sorting's panels 2, 4, 6 are bodies; 1, 3, 5,
        7 only marks on the table)."""
        return self.mj.mj_name2id(self.model, self.mj.mjtObj.mjOBJ_BODY, name) >= 0

    def body_id(self, name: str) -> int:
        """The id of the scene's body ``name`` (an InputError names a missing one)."""
        return self._id(self.mj.mjtObj.mjOBJ_BODY, name)

    def hang_when_held(self, robot: str, item: str) -> float:
        """How far ``item``'s bottom hangs below ``robot``'s tool once RoCo's weld holds it,
        measured on a scratch state from the scene's keyframe (the item put at the tool, the
        weld switched on and the gripper closing, 0.5 s of physics with the arms' servos at
        the keyframe's targets, their gravity compensated), down to the item's lowest corner
        as the weld holds it (tilted, it may hang lower than it lay): a property of the
        scene file, the same whatever the episode's layout or what ran before (it is kept
        per scene file); the scene's own state is untouched."""
        mj, m = self.mj, self.model
        scratch = mj.MjData(m)
        if m.nkey:
            mj.mj_resetDataKeyframe(m, scratch, 0)
        mj.mj_forward(m, scratch)
        site = self.arms[robot].tool_site
        tool = scratch.site(site).xpos.copy()
        adr = m.jnt_qposadr[m.body_jntadr[self.body_id(item)]]
        _, high = self.extent(item, scratch)
        scratch.qpos[adr:adr + 3] = tool - (0.0, 0.0, high)
        scratch.eq_active[self._weld(robot, item)] = 1
        gripper = self.arms[robot].gripper
        if gripper is not None:  # closing on it, as a grasp does
            scratch.ctrl[self._id(mj.mjtObj.mjOBJ_ACTUATOR, gripper[0])] = gripper[1]
        dofs = self._index[robot].dof
        for _ in range(50):
            scratch.qfrc_applied[dofs] = scratch.qfrc_bias[dofs]
            mj.mj_step(m, scratch, nstep=5)
        low, _ = self.extent(item, scratch)  # as the weld holds it: it may hang tilted
        bottom = scratch.xpos[self.body_id(item)][2] - low
        return float(scratch.site(site).xpos[2] - bottom)

    def extent(self, name: str, data=None) -> tuple[float, float]:
        """(how far the item reaches below its body's origin, how far above): the lowest and
        highest corners of its colliding geoms' bounding boxes, turned as they lie now (in
        ``data``, default the scene's own state)."""
        d = self.data if data is None else data
        body = self.body_id(name)
        geoms, corners = self._boxes(body)
        z = d.xpos[body][2]
        if not len(geoms):
            return 0.0, 0.0
        # each corner's height: the third row of its geom's rotation times the corner, plus
        # the geom's height
        heights = (np.einsum("kcj,kj->kc", corners, d.geom_xmat[geoms][:, 6:9])
                   + d.geom_xpos[geoms][:, 2:3])
        return float(z - heights.min()), float(heights.max() - z)

    def _boxes(self, body: int) -> tuple[np.ndarray, np.ndarray]:
        """(the colliding geoms of ``body``, the 8 corners of each one's bounding box in the
        geom's own frame: (geoms, 8, 3)), kept: the model does not change."""
        if body not in self._box_cache:
            m = self.model
            geoms = np.array([g for g in range(m.ngeom) if m.geom_bodyid[g] == body
                              and (m.geom_contype[g] or m.geom_conaffinity[g])], dtype=int)
            signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)])
            aabb = m.geom_aabb[geoms].reshape(-1, 6)
            corners = aabb[:, None, :3] + signs[None] * aabb[:, None, 3:]
            self._box_cache[body] = (geoms, corners)
        return self._box_cache[body]

    def half_height(self, name: str) -> float:
        """How far the item reaches above its body's origin (:meth:`extent`'s second)."""
        return self.extent(name)[1]

    def weld_body(self, item: str) -> str:
        """The body of ``item`` that RoCo's welds hold it by (``{item}_top`` in packing)."""
        return self.task.weld_body.format(item=item) if self.task.weld_body else item

    def yaw(self, body: str) -> float:
        """The turn of body ``body`` about z (for a body standing upright)."""
        return _yaw(self.data.xquat[self.body_id(body)])

    def grip_yaw(self, robot: str) -> float:
        """The turn about z a welded item would have now (the grip's orientation times the
        weld's relative orientation inverted)."""
        body, relative = self.grip(robot)
        inverse, held = np.zeros(4), np.zeros(4)
        self.mj.mju_negQuat(inverse, relative)
        self.mj.mju_mulQuat(held, self.data.xquat[body], inverse)
        return _yaw(held)

    def top(self, name: str) -> np.ndarray:
        weld = self.weld_body(name)
        if weld != name:
            return self.position(weld)  # packing: the body RoCo's weld holds the item by
        return self.position(name) + np.array([0.0, 0.0, self.half_height(name)])

    def touching(self, a: str, b: str) -> bool:
        """Whether a geom of body ``a`` is in contact with one of body ``b`` (RoCo's success
        checks are made of such contacts)."""
        ia, ib = (self._id(self.mj.mjtObj.mjOBJ_BODY, n) for n in (a, b))
        bodies = self.model.geom_bodyid
        for c in self.data.contact[:self.data.ncon]:
            pair = {int(bodies[c.geom1]), int(bodies[c.geom2])}
            if pair == {ia, ib}:
                return True
        return False

    def tool(self, robot: str) -> np.ndarray:
        if robot not in self.arms:
            raise InputError(f"the RoCoBench scene has no arm {robot!r}; it has "
                             f"{', '.join(self.arms)}")
        return self.data.site(self.arms[robot].tool_site).xpos.copy()

    def holding(self, robot: str) -> str | None:
        return self.grasps.get(robot)

    def _grasp_ctrl(self, robot: str, closed: bool) -> None:
        gripper = self.arms[robot].gripper
        if gripper is not None:
            name, shut, open_ = gripper
            self.data.ctrl[self._id(self.mj.mjtObj.mjOBJ_ACTUATOR, name)] = shut if closed \
                else open_

    def attach(self, robot: str, item: str) -> None:
        """RoCo's grasp: the weld on, the gripper (if any) closing."""
        if robot in self.grasps:
            raise InputError(f"{robot} already holds {self.grasps[robot]}")
        self.data.eq_active[self._weld(robot, item)] = 1
        self._grasp_ctrl(robot, closed=True)
        self.grasps[robot] = item

    def release(self, robot: str, square: bool = False) -> str | None:
        """RoCo's release: the weld off, the gripper (if any) opening."""
        item = self.grasps.pop(robot, None)
        if item is not None:
            self.data.eq_active[self._weld(robot, item)] = 0
        self._grasp_ctrl(robot, closed=False)
        return item

    def set_pose(self, name: str, xyz, yaw: float = 0.0) -> None:
        joint = self.model.body_jntadr[self._id(self.mj.mjtObj.mjOBJ_BODY, name)]
        if joint < 0 or self.model.jnt_type[joint] != self.mj.mjtJoint.mjJNT_FREE:
            raise InputError(f"{name} is not a free body of the RoCoBench scene")
        adr, vel = self.model.jnt_qposadr[joint], self.model.jnt_dofadr[joint]
        self.data.qpos[adr:adr + 3] = xyz
        self.data.qpos[adr + 3:adr + 7] = (np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2))
        self.data.qvel[vel:vel + 6] = 0.0
        self.mj.mj_forward(self.model, self.data)

    def control(self, robot: str, targets: dict[str, float]) -> None:
        """Set actuator targets of ``robot`` by actuator name (its rail, its joints)."""
        own = set(self.actuators(robot))
        for name, value in targets.items():
            if name not in own:
                raise InputError(f"{robot} has no actuator {name!r}")
            self.data.ctrl[self._id(self.mj.mjtObj.mjOBJ_ACTUATOR, name)] = value

    def joints(self, robot: str) -> list[tuple[int, int]]:
        """(actuator id, joint id) of each joint IK moves, RoCo's ``ik_joint_names`` (the
        rail and the arm's joints; never the fingers, the gripper or the suction)."""
        return self._joints[robot]

    def grip(self, robot: str) -> tuple[int, np.ndarray]:
        """(the body ``robot``'s welds hold items to, the weld's relative orientation): a held
        item turns as that body turns, by that quaternion (w, x, y, z)."""
        return self._grip[robot]

    def grip_quat(self, robot: str, yaw: float = 0.0) -> np.ndarray:
        """The orientation of ``robot``'s grip body under which a held item stands upright,
        turned by ``yaw`` about z (the weld's body2 pose is body1's times the relative pose)."""
        upright = np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])
        out = np.zeros(4)
        self.mj.mju_mulQuat(out, upright, self.grip(robot)[1])
        return out

    def solve(self, robot: str, target, yaw: float | None = 0.0, iterations: int = 300,
              tolerance: float = 0.002, damping: float = 0.05, turn_weight: float = 0.5,
              posture: float | None = None, from_rest: bool = False
              ) -> tuple[np.ndarray, float]:
        """(joint targets of the arm's servos, the tool's remaining distance in metres) for
        the tool at ``target`` with a held item upright and turned by ``yaw`` (None: the
        position alone): damped least squares on MuJoCo's own site Jacobians
        (``mj_jacSite``, position and rotation rows, the rotation weighted by
        ``turn_weight`` so that near the edge of the reach the position wins), from the
        arm's present joints, within the joints' ranges, at most 0.2 rad per iteration
        (ended early once 25 iterations bring the error no closer by 1 %, then the best
        iterate is returned with the distance measured there); in
        the Jacobian's null space each iteration also moves ``posture`` (default: the arm's
        own, :attr:`RoCoArm.posture`) of the way back to the arm's posture in RoCo's keyframe
        (elbow up, the forearm off the table). On a
        scratch copy of the state, so nothing moves. ``from_rest``: start from the keyframe's
        posture instead of the present joints (out of a local minimum the present one is in)."""
        mj, m = self.mj, self.model
        if self._ik_scratch is None:  # kept: kinematics reads qpos alone
            self._ik_scratch = mj.MjData(m)
        scratch = self._ik_scratch
        scratch.qpos[:] = self.data.qpos
        dofs, adrs, lo, hi = self._index[robot]
        if from_rest:
            scratch.qpos[adrs] = self._rest[robot]
        site = self._id(mj.mjtObj.mjOBJ_SITE, self.arms[robot].tool_site)
        body = self.grip(robot)[0]
        want = None if yaw is None else self.grip_quat(robot, yaw)
        posture = self.arms[robot].posture if posture is None else posture
        jacp, jacr, turn = np.zeros((3, m.nv)), np.zeros((3, m.nv)), np.zeros(3)
        rest = self._rest[robot]
        J6, e6 = np.empty((6, len(dofs))), np.empty(6)  # position rows, then the turn's
        target = np.asarray(target, float)
        best, since = np.inf, 0
        kept = (scratch.qpos[adrs].copy(), np.inf)  # the best iterate: (joints, distance)
        for _ in range(iterations):
            mj.mj_kinematics(m, scratch)
            mj.mj_comPos(m, scratch)
            delta = target - scratch.site_xpos[site]
            error = math.sqrt(delta @ delta)
            mj.mj_jacSite(m, scratch, jacp, jacr, site)
            if want is None:
                if error < tolerance:
                    return scratch.qpos[adrs].copy(), error
                J, e = jacp[:, dofs], delta
            else:  # the rotation from the grip body to the wanted one, in world axes
                mj.mju_subQuat(turn, want, scratch.xquat[body])
                turn = scratch.xmat[body].reshape(3, 3) @ turn
                if error < tolerance and turn @ turn < 0.02 ** 2:
                    return scratch.qpos[adrs].copy(), error
                J, e = J6, e6
                J[:3], J[3:] = jacp[:, dofs], turn_weight * jacr[:, dofs]
                e[:3], e[3:] = delta, turn_weight * turn
            # stalled (out of reach at this turn, or at a joint's limit): no better in 25
            size = math.sqrt(e @ e)
            if size < best:
                kept = (scratch.qpos[adrs].copy(), error)
            best, since = (size, 0) if size < 0.99 * best else (min(best, size), since + 1)
            if since > 25:
                return kept
            now = scratch.qpos[adrs]
            step = ik_step(J, e, posture * (rest - now), damping)
            size = math.sqrt(step @ step)
            if size > 0.2:
                step *= 0.2 / size
            scratch.qpos[adrs] = np.minimum(np.maximum(now + step, lo), hi)
        return kept  # out of iterations: the best iterate, with the distance measured there

    def command(self, robot: str, joints: np.ndarray) -> None:
        """Set the arm's servos to ``joints`` (as :meth:`solve` gives them); nothing moves
        until :meth:`step_arms`."""
        for (actuator, _), value in zip(self.joints(robot), joints):
            self.data.ctrl[actuator] = value

    def step_arms(self, robots, substeps: int = 50, each=None) -> float:
        """Let the physics run ``substeps`` (0.1 s: one control step; in fives) with the
        gravity and Coriolis forces of the arms in ``robots`` (those moving now, one or
        several at once) compensated (the servos are proportional only, as RoCo's MJCF has
        them). Not compensated: a held item's weight, the arms not named, and the arms in
        :meth:`settle`. (MuJoCo's body_gravcomp instead lifted a resting UR5e by 2.7 cm: not
        understood yet.) ``each()`` is called after every five (a look at the contacts). The
        seconds spent in ``mj_step`` itself."""
        dofs = [d for r in robots for d in self._index[r].dof]
        physics = 0.0
        for _ in range(0, int(substeps), 5):  # gravity and Coriolis held off the servos
            self.data.qfrc_applied[dofs] = self.data.qfrc_bias[dofs]
            start = time.perf_counter()
            self.mj.mj_step(self.model, self.data, nstep=5)
            physics += time.perf_counter() - start
            if each is not None:
                each()
        self.data.qfrc_applied[dofs] = 0.0
        return physics

    def settle(self, substeps: int) -> None:
        self.mj.mj_step(self.model, self.data, nstep=int(substeps))

    def render(self, width: int = 640, height: int = 480, camera: str = "teaser") -> np.ndarray:
        if self._renderer is None or (self._renderer.width, self._renderer.height) != (
                width, height):
            try:
                self._renderer = self.mj.Renderer(self.model, height, width)
            except Exception as exc:  # no OpenGL context on this machine
                raise ResourceError(f"MuJoCo cannot render here ({exc}); set MUJOCO_GL=egl "
                                    "or osmesa where one of them is installed") from None
        try:
            self._renderer.update_scene(self.data, camera=camera)
            flags = self._renderer.scene.flags  # on a CPU's software GL, 4 times faster without
            flags[self.mj.mjtRndFlag.mjRND_SHADOW] = 0
            flags[self.mj.mjtRndFlag.mjRND_REFLECTION] = 0
            return self._renderer.render()
        except ValueError as exc:  # an unknown camera
            raise InputError(f"the RoCoBench scene cannot render camera {camera!r}: {exc}"
                             ) from None
        except Exception as exc:  # the GL context failed mid-way
            raise ResourceError(f"MuJoCo cannot render here ({exc})") from None

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
