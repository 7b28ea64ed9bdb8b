"""A plan carried out by a scripted expert in RoCoBench's own MuJoCo scene, judged as RoCo
judges it.

The layout is a :class:`~sgdt.symbolic.problems.TaskSpec`'s (the problem generator already
draws RoCo's layouts, in RoCo's world coordinates); each PICK and PUT is carried out as
waypoints of the tool reached through the arm's servos (:meth:`RoCoScene.solve` and
:meth:`RoCoScene.drive`), a grasp as RoCo's weld, MuJoCo's physics for the rest.

Success is RoCo's check (``task_sandwich.py``, ``task_pack.py``): a sandwich when the bottom
slice touches the cutting board and every item touches the next one of the recipe; a packing
when every item touches the bin's inside or lies within 15 cm of the bin's centre. A collision
is a contact RoCo does not allow: between the two arms, or between an arm and the table (the
suction cup, the humanoid's palm and its resting left arm may touch it, as RoCo allows).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from sgdt.errors import InputError
from sgdt.sim.rocobench import RoCoScene
from sgdt.symbolic.plan import Plan
from sgdt.symbolic.problems import BIN_SLOTS, TaskSpec

HOME = {"chad": (0.6, 0.3, 0.4), "dave": (-0.6, 0.8, 0.4),
        "alice": (0.0, 0.15, 0.45), "bob": (0.0, 0.85, 0.45)}
"""Where each arm's tool waits, over its own side, between its steps (and goes first)."""
LIFT = 0.08  # m above an item or a target: the approach and the retreat
DROP = 0.015  # m between a held item's bottom and what it is let go over
HOLD = 5  # control steps held still over the target before letting go
FRAME_EVERY = 8  # control steps between a recorded episode's frames (0.8 s)
TURNS = {"sandwich": (0.0, np.pi / 2, np.pi, -np.pi / 2), "grocery": (0.0, np.pi)}
"""Turns of the grip tried at every waypoint (a flat food lies as well turned by any quarter;
a gripper closes the same way turned by a half), from the item's own yaw."""
ALLOWED_ON_TABLE = ("suction", "rpalm", "lclavicle", "lhumerus", "lradius", "lwrist", "lhand",
                    "lfingers", "lthumb")
"""Arm bodies (by name prefix) that RoCo lets touch the table."""
BIN_REACH = 0.15  # RoCo's align_threshold for a packed item
BIN_FLOOR = 0.02  # m from the bin's origin up to its floor (its bottom geom's half height)


@dataclass
class RoCoEpisode:
    """What an expert episode in RoCoBench's scene did."""

    success: bool
    steps: int  # control steps of 0.1 s (50 physics steps of 2 ms each)
    collisions: dict[str, int] = field(default_factory=dict)  # "a/b" -> steps in contact
    seconds: float = 0.0
    physics_seconds: float = 0.0  # of which mj_step itself
    frames: list = field(default_factory=list)
    failed: str = ""  # the first step whose item did not end where the step puts it

    def to_dict(self) -> dict:
        return {"success": self.success, "steps": self.steps, "collisions": self.collisions,
                "seconds": round(self.seconds, 3),
                "physics_seconds": round(self.physics_seconds, 3), "failed": self.failed}


def lay_out(scene: RoCoScene, spec: TaskSpec) -> None:
    """Put the spec's items where it says and let them fall and rest, as RoCo's
    ``sample_initial_scene`` does: foods dropped from 20 cm, groceries at their own height
    turned by their yaw."""
    if spec.task != scene.spec_task:
        raise InputError(f"a {spec.task} problem cannot be laid out in RoCoBench's "
                         f"{scene.spec_task} scene")
    for item, (x, y) in spec.positions.items():
        if item not in scene.task.items:
            raise InputError(f"RoCoBench's {scene.spec_task} scene has no {item!r}")
        z = 0.2 if spec.task == "sandwich" else float(scene.position(item)[2])
        scene.set_pose(item, (x, y, z), spec.yaw.get(item, 0.0))
    scene.settle(500)


def success(scene: RoCoScene, spec: TaskSpec) -> bool:
    """RoCo's own success check for the spec's recipe or packing."""
    if spec.task == "sandwich":
        return scene.touching(spec.order[0], "cutting_board") and all(
            scene.touching(a, b) for a, b in zip(spec.order, spec.order[1:]))
    return all(packed(scene, item) for item in spec.order)


def packed(scene: RoCoScene, item: str) -> bool:
    """RoCo's check of one grocery item: touching the bin's inside, or within 15 cm of the
    bin's centre."""
    return scene.touching(item, "bin_inside") or float(np.linalg.norm(
        scene.position(item)[:2] - scene.position("bin")[:2])) <= BIN_REACH


class _Collisions:
    """The contacts RoCo does not allow, counted per control step."""

    def __init__(self, scene: RoCoScene):
        m, mj = scene.model, scene.mj
        self.scene, self.owner = scene, {}
        roots = {mj.mj_name2id(m, mj.mjtObj.mjOBJ_BODY, a.model): a.robot
                 for a in scene.task.arms}
        for body in range(m.nbody):
            b = body
            while b and b not in roots:
                b = int(m.body_parentid[b])
            if b in roots:
                self.owner[body] = roots[b]
        self.table = mj.mj_name2id(m, mj.mjtObj.mjOBJ_BODY, "table")
        self.allowed = {b for b in self.owner
                        if mj.mj_id2name(m, mj.mjtObj.mjOBJ_BODY, b).startswith(ALLOWED_ON_TABLE)}
        self.count: dict[str, int] = {}

    def look(self) -> None:
        d, bodies = self.scene.data, self.scene.model.geom_bodyid
        now = set()
        for c in d.contact[:d.ncon]:
            a, b = int(bodies[c.geom1]), int(bodies[c.geom2])
            ra, rb = self.owner.get(a), self.owner.get(b)
            if ra and rb and ra != rb:
                now.add("/".join(sorted((ra, rb))))
            for arm_body, other in ((a, b), (b, a)):
                if other == self.table and arm_body in self.owner \
                        and arm_body not in self.allowed:
                    now.add(f"{self.owner[arm_body]}/table")
        for pair in now:
            self.count[pair] = self.count.get(pair, 0) + 1


class Expert:
    """Carries out PICK and PUT steps in a RoCo scene, one waypoint after another."""

    def __init__(self, scene: RoCoScene, spec: TaskSpec, record: bool = False,
                 seconds_per_waypoint: float = 6.0):
        self.scene, self.spec, self.record = scene, spec, record
        self.limit = int(seconds_per_waypoint / 0.1)
        self.steps, self.frames, self.physics = 0, [], 0.0
        self.collisions = _Collisions(scene)

    def _grip_yaw(self, robot: str, item: str) -> float:
        s = self.scene
        q = s.data.xquat[s._id(s.mj.mjtObj.mjOBJ_BODY, item)]
        return float(2 * np.arctan2(q[3], q[0]))  # about z: the items stand upright

    def _solve(self, robot: str, target: np.ndarray, yaw: float):
        """Joint targets for the tool at ``target``: the first grip turn that reaches it,
        nearest the grip's present turn first (the least motion of the wrist); else, out of
        reach upright, the grip leans (the posture's pull halved) to get there."""
        s = self.scene
        q = s.data.xquat[s.grip(robot)[0]]
        now = float(2 * np.arctan2(q[3], q[0]))  # the grip's yaw, near enough when upright
        turns = sorted(TURNS[s.spec_task],
                       key=lambda t: abs(np.angle(np.exp(1j * (yaw + t - now)))))
        options = []
        for turn in turns:
            options.append(s.solve(robot, target, yaw=yaw + turn))
            if options[-1][1] < 0.005:
                return options[-1][0]
        options += [s.solve(robot, target, yaw=yaw, turn_weight=0.1, posture=0.05),
                    s.solve(robot, target, yaw=None, posture=0.05)]
        return min(options, key=lambda o: o[1])[0]

    def reach(self, robot: str, target, yaw: float = 0.0, within: float = 0.01,
              limit: int | None = None) -> float:
        """Drive the tool to ``target``; the distance left when there or out of time."""
        s, target = self.scene, np.asarray(target, float)
        joints = self._solve(robot, target, yaw)
        for _ in range(limit or self.limit):
            start = time.perf_counter()
            s.drive(robot, joints)
            self.physics += time.perf_counter() - start
            self.steps += 1
            self.collisions.look()
            if self.record and self.steps % FRAME_EVERY == 0:
                self.frames.append(s.render(320, 240))
            if np.linalg.norm(s.tool(robot) - target) < within:
                break
        return float(np.linalg.norm(s.tool(robot) - target))

    def home(self, robot: str) -> None:
        self.reach(robot, HOME[robot], yaw=0.0, within=0.03, limit=30)

    def pick(self, robot: str, item: str) -> None:
        s = self.scene
        yaw = self._grip_yaw(robot, item)
        top = s.top(item)
        self.reach(robot, top + (0.0, 0.0, LIFT), yaw)
        self.reach(robot, top + (0.0, 0.0, 0.005), yaw)
        s.attach(robot, item)
        self.reach(robot, s.tool(robot) + (0.0, 0.0, LIFT), yaw)

    def put(self, robot: str, item: str, target: str) -> None:
        s = self.scene
        yaw = self._grip_yaw(robot, item)
        # how far the held item hangs below the tool
        below_tool = s.tool(robot)[2] - (s.position(item)[2] - s.half_height(item))
        if target in BIN_SLOTS:  # into the bin: over the slot, onto the bin's floor
            goal = s.data.site(target).xpos.copy()
            goal[2] = s.position("bin_inside")[2] + BIN_FLOOR
        else:  # onto the board or the stack: its top face
            goal = s.top(target)
        low = goal + (0.0, 0.0, DROP + below_tool)
        travel = max(s.tool(robot)[2], low[2] + LIFT, s.data.site(target).xpos[2] + below_tool
                     if target in BIN_SLOTS else 0.0)
        # up, across at that height (a tall carton clears the bin's walls), then down; the
        # tool aimed so that the item's centre, which the weld holds off the tool's own
        # point, comes over the goal
        self.reach(robot, (*s.tool(robot)[:2], travel), yaw)
        self.reach(robot, (*(goal[:2] - self._held_offset(robot, item)), travel), yaw)
        for _ in range(2):  # the offset measured again where the item hangs over the goal
            self.reach(robot, (*(goal[:2] - self._held_offset(robot, item)), low[2]), yaw)
        self.reach(robot, s.tool(robot), yaw, within=0.0, limit=HOLD)  # a swing comes to rest
        s.release(robot)
        self.reach(robot, s.tool(robot), yaw, within=0.0, limit=HOLD)  # the fingers open
        self.reach(robot, s.tool(robot) + (0.0, 0.0, LIFT), yaw, limit=15)
        s.settle(200)
        self.home(robot)

    def _held_offset(self, robot: str, item: str) -> np.ndarray:
        """Where the held item's centre lies from the tool's point, in xy."""
        return self.scene.position(item)[:2] - self.scene.tool(robot)[:2]

    def run(self, plan: Plan) -> RoCoEpisode:
        start = time.perf_counter()
        for robot in self.scene.arms:
            self.home(robot)
        failed = ""
        for step in plan:
            if step.action.startswith("pick"):
                robot, item = step.args[0], step.args[1]
                self.pick(robot, item)
            else:
                robot, item, target = step.args[0], step.args[1], step.args[2]
                self.put(robot, item, target)
                if not failed and not self._put_held(item, target):
                    failed = step.verb()
        return RoCoEpisode(success(self.scene, self.spec), self.steps,
                           dict(self.collisions.count), time.perf_counter() - start,
                           self.physics, self.frames, failed)

    def _put_held(self, item: str, target: str) -> bool:
        s = self.scene
        return packed(s, item) if target in BIN_SLOTS else s.touching(item, target)


def run_expert(spec: TaskSpec, plan: Plan | None = None, rocobench=None,
               record: bool = False) -> RoCoEpisode:
    """One episode of ``spec`` in RoCoBench's scene: its layout, then ``plan`` (the spec's
    canonical plan if none) by the scripted expert, judged by RoCo's check."""
    from sgdt.symbolic.problems import canonical_plan

    scene = RoCoScene(spec.task, rocobench)
    try:
        lay_out(scene, spec)
        return Expert(scene, spec, record=record).run(plan or canonical_plan(spec))
    finally:
        scene.close()
