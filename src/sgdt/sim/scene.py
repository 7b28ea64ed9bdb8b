"""PyBullet scenes of the two tasks, built from a TaskSpec so scene and PDDL always agree.

Geometry from RoCoBench (shared/roco-facts.md), metres. Each scene owns its own
BulletClient (several can run in one process), headless by default. The arms are moved
kinematically (IK, then joint positions interpolated over the physics substeps) and never
push anything: their collision filters are off. What their links overlap (the other arm,
a fixture, an item they do not hold) is detected every physics substep and recorded in
``Scene.contacts``; the constraint checker's collision rule keeps it from happening (RoCo
plans collision-free motions with RRT). Items collide with the table, the board, the bin
and each other, and rest physically where they are released. A grasp is a JOINT_FIXED
constraint between the tool and the item.
"""

from __future__ import annotations

import math
import re
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np

from sgdt.symbolic.problems import TaskSpec
from sgdt.sim.robots import TOOL_LINK, ArmSpec, ik_for, urdf_path

TABLE_TOP = 0.15
BOARD_CENTER = (0.0, 0.5, 0.16)
BOARD_HALF = (0.17, 0.25, 0.02)
BIN_CENTER = (0.45, 0.5, 0.16)
BIN_HALF = (0.35, 0.2, 0.02)
BIN_WALL = 0.12
SLOT_OFFSETS = {"bin_front_left": (-0.2, -0.085), "bin_front_middle": (0.0, -0.085),
                "bin_front_right": (0.2, -0.085), "bin_back_left": (-0.2, 0.085),
                "bin_back_middle": (0.0, 0.085), "bin_back_right": (0.2, 0.085)}

# half extents (x, y, z) of boxes; ("sphere", r) and ("cylinder", r, half height) otherwise
SHAPES = {
    "bread_slice1": (0.07, 0.07, 0.015), "bread_slice2": (0.07, 0.07, 0.015),
    "cheese": (0.07, 0.07, 0.005), "bacon": (0.06, 0.035, 0.005),
    "tomato": (0.06, 0.06, 0.005), "cucumber": (0.06, 0.06, 0.005),
    "ham": (0.06, 0.06, 0.005), "beef_patty": (0.06, 0.06, 0.005),
    "apple": ("sphere", 0.04), "banana": (0.07, 0.02, 0.02), "milk": (0.035, 0.035, 0.09),
    "soda_can": ("cylinder", 0.037, 0.06), "bread": (0.044, 0.058, 0.042),
    "cereal": (0.06, 0.022, 0.09),
    # foods no training episode contains (sgdt.symbolic.problems.UNSEEN_FOODS): thicker,
    # rounder and lighter than the known ones
    "lettuce": (0.075, 0.065, 0.012), "onion_rings": ("cylinder", 0.045, 0.012),
    "fried_egg": ("cylinder", 0.055, 0.006), "avocado": (0.05, 0.035, 0.014),
}
MASSES = {"lettuce": 0.03, "onion_rings": 0.05, "fried_egg": 0.04, "avocado": 0.06}  # else 0.1
COLORS = {
    "bread_slice1": (0.87, 0.72, 0.45), "bread_slice2": (0.80, 0.62, 0.35),
    "cheese": (1.0, 0.85, 0.1), "bacon": (0.8, 0.25, 0.2), "tomato": (0.95, 0.1, 0.1),
    "cucumber": (0.2, 0.7, 0.2), "ham": (1.0, 0.6, 0.7), "beef_patty": (0.4, 0.2, 0.1),
    "lettuce": (0.45, 0.85, 0.3), "onion_rings": (0.95, 0.85, 0.6),
    "fried_egg": (1.0, 0.98, 0.9), "avocado": (0.55, 0.7, 0.2),
    "apple": (0.85, 0.1, 0.1), "banana": (1.0, 0.9, 0.2), "milk": (0.95, 0.95, 0.95),
    "soda_can": (0.2, 0.4, 0.9), "bread": (0.75, 0.55, 0.3), "cereal": (0.9, 0.5, 0.1),
}

ARMS = {
    "sandwich": (
        ArmSpec("chad", "ur5e", (0.0, -0.12, TABLE_TOP), 0.0, (-0.2, 1.0), (0.45, 0.12, 0.45),
                ((-0.1, 1.3), (-0.2, 0.7), (0.155, 1.0))),
        ArmSpec("dave", "ur5e", (0.0, 1.12, TABLE_TOP), math.pi, (-0.2, 1.0),
                (-0.45, 0.88, 0.45), ((-1.4, 0.1), (0.3, 1.5), (0.155, 1.0))),
    ),
    "grocery": (
        ArmSpec("alice", "ur5e", (0.0, -0.07, TABLE_TOP), 0.0, (-0.9, 0.9), (-0.1, 0.15, 0.55),
                ((-1.0, 1.0), (-0.2, 1.2), (0.155, 1.0))),
        ArmSpec("bob", "panda", (0.0, 1.05, TABLE_TOP), math.pi, (-0.9, 0.9), (-0.1, 0.85, 0.55),
                ((-1.0, 1.0), (-0.2, 1.2), (0.155, 1.0))),
    ),
}


def _bounding_radius(shape: tuple) -> float:
    """Radius of a sphere about an item's centre that holds it."""
    if shape[0] == "sphere":
        return float(shape[1])
    if shape[0] == "cylinder":
        return float(math.hypot(shape[1], shape[2]))
    return float(np.linalg.norm(shape))


def half_height(name: str) -> float:
    shape = SHAPES[name]
    if shape[0] == "sphere":
        return shape[1]
    if shape[0] == "cylinder":
        return shape[2]
    return shape[2]


def slot_position(slot: str) -> tuple[float, float, float]:
    dx, dy = SLOT_OFFSETS[slot]
    return (BIN_CENTER[0] + dx, BIN_CENTER[1] + dy, BIN_CENTER[2] + BIN_HALF[2])


@contextmanager
def quiet_native_output():
    """Silence what PyBullet's C++ prints straight to the file descriptors (argv[0]=, b3Warning)."""
    import os
    import sys

    if os.environ.get("SGDT_DEBUG"):
        yield
        return
    sys.stdout.flush()
    sys.stderr.flush()
    saved = os.dup(1), os.dup(2)
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 1)
        os.dup2(null, 2)
        yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, null):
            os.close(fd)


# overlaps up to 1 mm are touching, within PyBullet's contact margin, not a collision
CONTACT_DEPTH = 0.001
# m: until its tool has moved this far, a hand still rests on the item it put down (which may
# still settle against it: a stack pushes its top item back up by a few millimetres)
RELEASE_CLEARANCE = 0.01
# m: a hand rising straight up from the item it let go of is leaving it (the fingers, which do
# not open, can sit inside a wide item's top) until it has risen this far, its fingers' length
RELEASE_RISE = 0.15


def leaving(drift: np.ndarray) -> bool:
    """Whether a hand whose tool has moved by ``drift`` since it let go of an item is still
    leaving that item: within RELEASE_CLEARANCE of where it let go, or rising straight up
    from there (sideways by no more than RELEASE_CLEARANCE) up to RELEASE_RISE. Touching the
    item then is not a collision; pushing down into it or dragging sideways through it is."""
    if float(np.linalg.norm(drift)) <= RELEASE_CLEARANCE:
        return True
    return float(np.hypot(drift[0], drift[1])) <= RELEASE_CLEARANCE and \
        0.0 <= drift[2] <= RELEASE_RISE
HAND_LINK = re.compile(rf"^({TOOL_LINK}|panda_hand|panda_leftfinger|panda_rightfinger|"
                       r"panda_grasptarget)$")


class Contacts:
    """Overlaps of arm links with the other arm, the fixtures and the items an arm does not
    hold, seen every physics substep. A collision is one stretch of consecutive substeps in
    which a pair (arm link, other body) overlaps; its depth is the deepest overlap seen."""

    KINDS = ("arm-arm", "arm-fixture", "arm-item")

    def __init__(self) -> None:
        self.events: list[dict] = []  # one per collision, in the order they began
        self._open: dict[tuple, dict] = {}  # pair -> its event, while it lasts
        self._seen: set[tuple] = set()
        self.step = 0  # the control step under way (the env sets it)

    def add(self, kind: str, arm: str, link: str, other: str, depth: float) -> None:
        pair = (kind, arm, link, other)
        self._seen.add(pair)
        event = self._open.get(pair)
        if event is None:
            event = {"kind": kind, "arm": arm, "link": link, "other": other, "depth": 0.0,
                     "step": self.step, "substeps": 0}
            self._open[pair] = event
            self.events.append(event)
        event["depth"] = round(max(event["depth"], float(depth)), 4)
        event["substeps"] += 1

    def end_substep(self) -> None:
        for pair in [p for p in self._open if p not in self._seen]:
            del self._open[pair]
        self._seen = set()

    def counts(self) -> dict[str, int]:
        out = {k: 0 for k in self.KINDS}
        for event in self.events:
            out[event["kind"]] += 1
        return out


@dataclass
class Arm:
    spec: ArmSpec
    body: int
    pb_joints: list  # pybullet joint index for each Pinocchio joint, in q order
    tool: int  # pybullet link index of the tool
    q: np.ndarray


# PyBullet functions called every substep, bound once per client (see Scene.__init__)
BOUND = ("stepSimulation", "getClosestPoints", "resetJointStatesMultiDof", "getLinkState",
         "getLinkStates", "getBasePositionAndOrientation", "getBaseVelocity",
         "getMatrixFromQuaternion")


class Scene:
    """One episode's physical world."""

    substeps = 24  # physics steps (240 Hz) per control step: 0.1 s, so tools move <= 2.5 m/s

    def __init__(self, spec: TaskSpec, gui: bool = False, seed: int = 0):
        import os

        from sgdt.errors import InputError

        if gui and not os.environ.get("DISPLAY"):
            raise InputError("the PyBullet GUI needs a display (DISPLAY is not set); use "
                             "render_mode='rgb_array' or --gif on a headless machine")
        with quiet_native_output():  # pybullet prints its build time on import
            import pybullet as p
            from pybullet_utils.bullet_client import BulletClient

        self.p = p
        self.spec = spec
        with quiet_native_output():
            self.client = BulletClient(connection_mode=p.GUI if gui else p.DIRECT)
        c = self.client
        # BulletClient finds each function through __getattr__ and a new functools.partial at
        # every call; the per-substep ones are bound once (about 4 % of an env step)
        for name in BOUND:
            setattr(c, name, getattr(c, name))
        c.setGravity(0, 0, -9.81)
        c.setPhysicsEngineParameter(numSolverIterations=50)
        self.rng = np.random.default_rng(seed)
        self.bodies: dict[str, int] = {}
        self.statics: dict[str, int] = {}
        self.boxes: dict[str, tuple] = {}  # fixture -> (centre, half extents), axis-aligned
        self._box("table", (0.0, 0.5, 0.1), (1.6, 0.4, 0.05), (0.55, 0.42, 0.3), static=True)
        if spec.task == "sandwich":
            self._box("cutting_board", BOARD_CENTER, BOARD_HALF, (0.6, 0.45, 0.3), static=True)
        else:
            self._bin()
        for name in spec.objects:
            x, y = spec.positions[name]
            z = TABLE_TOP + half_height(name) + 0.002
            self._item(name, (x, y, z), spec.yaw.get(name, 0.0))
        with quiet_native_output():
            self.arms: dict[str, Arm] = {a.name: self._arm(a) for a in ARMS[spec.task]}
        self.grasps: dict[str, tuple[str, int]] = {}  # arm -> (item, constraint id)
        for _ in range(60):  # let the dropped items settle
            c.stepSimulation()
        self.contacts = Contacts()
        self.picking: dict[str, str] = {}  # arm -> the item its hand may touch (its PICK)
        # arm -> (the item it let go of, where its tool was then), until the tool moves away
        self.released: dict[str, tuple[str, np.ndarray]] = {}
        self._hand_links = {name: {j for j in range(c.getNumJoints(a.body))
                                   if HAND_LINK.search(c.getJointInfo(a.body, j)[12].decode())}
                            for name, a in self.arms.items()}
        self._link_names = {name: {j: c.getJointInfo(a.body, j)[12].decode()
                                   for j in range(c.getNumJoints(a.body))}
                            for name, a in self.arms.items()}
        self._spheres = {name: self._link_spheres(a) for name, a in self.arms.items()}
        self._item_radius = {n: _bounding_radius(SHAPES[n]) for n in self.bodies}
        self._box_names = list(self.boxes)
        self._box_centers = np.array([self.boxes[n][0] for n in self._box_names], float)
        self._box_halves = np.array([self.boxes[n][1] for n in self._box_names], float)
        self._chains = {name: self._chain(a, *self._spheres[name])
                        for name, a in self.arms.items()}

    # -- building -------------------------------------------------------------------------
    def _box(self, name, center, half, rgb, static=False, yaw=0.0, mass=0.1):
        c = self.client
        col = c.createCollisionShape(self.p.GEOM_BOX, halfExtents=half)
        vis = c.createVisualShape(self.p.GEOM_BOX, halfExtents=half, rgbaColor=(*rgb, 1))
        body = c.createMultiBody(0 if static else mass, col, vis, center,
                                 c.getQuaternionFromEuler((0, 0, yaw)))
        (self.statics if static else self.bodies)[name] = body
        if static:
            self.boxes[name] = (tuple(center), tuple(half))
        c.changeDynamics(body, -1, lateralFriction=0.9, restitution=0.0, spinningFriction=0.01)
        return body

    def _item(self, name, center, yaw):
        shape = SHAPES[name]
        c, p = self.client, self.p
        rgba = (*COLORS[name], 1)
        if shape[0] == "sphere":
            col = c.createCollisionShape(p.GEOM_SPHERE, radius=shape[1])
            vis = c.createVisualShape(p.GEOM_SPHERE, radius=shape[1], rgbaColor=rgba)
        elif shape[0] == "cylinder":
            col = c.createCollisionShape(p.GEOM_CYLINDER, radius=shape[1], height=2 * shape[2])
            vis = c.createVisualShape(p.GEOM_CYLINDER, radius=shape[1], length=2 * shape[2],
                                      rgbaColor=rgba)
        else:
            return self._box(name, center, shape, COLORS[name], yaw=yaw,
                             mass=MASSES.get(name, 0.1))
        body = c.createMultiBody(MASSES.get(name, 0.1), col, vis, center,
                                 c.getQuaternionFromEuler((0, 0, yaw)))
        c.changeDynamics(body, -1, lateralFriction=0.9, rollingFriction=0.01,
                         spinningFriction=0.01, restitution=0.0)
        self.bodies[name] = body
        return body

    def _bin(self):
        cx, cy, cz = BIN_CENTER
        hx, hy, hz = BIN_HALF
        grey = (0.35, 0.35, 0.4)
        self._box("bin", BIN_CENTER, BIN_HALF, grey, static=True)
        top = cz + hz
        wall_z = top + BIN_WALL / 2
        t = 0.01
        self._box("bin_wall_front", (cx, cy - hy - t, wall_z), (hx + 2 * t, t, BIN_WALL / 2), grey,
                  static=True)
        self._box("bin_wall_back", (cx, cy + hy + t, wall_z), (hx + 2 * t, t, BIN_WALL / 2), grey,
                  static=True)
        self._box("bin_wall_left", (cx - hx - t, cy, wall_z), (t, hy, BIN_WALL / 2), grey,
                  static=True)
        self._box("bin_wall_right", (cx + hx + t, cy, wall_z), (t, hy, BIN_WALL / 2), grey,
                  static=True)

    def _arm(self, spec: ArmSpec) -> Arm:
        c = self.client
        body = c.loadURDF(str(urdf_path(spec.kind, spec.rail)), spec.base,
                          c.getQuaternionFromEuler((0, 0, spec.yaw)), useFixedBase=True)
        by_name, tool = {}, -1
        for j in range(c.getNumJoints(body)):
            info = c.getJointInfo(body, j)
            by_name[info[1].decode()] = j
            if info[12].decode() == TOOL_LINK:
                tool = j
            c.setCollisionFilterGroupMask(body, j, 0, 0)
        c.setCollisionFilterGroupMask(body, -1, 0, 0)
        # kinematic: massless links follow the commanded joints exactly; neither gravity nor a
        # grasp's constraint (an item pressed into the bin, turned while held) can move them
        for j in range(-1, c.getNumJoints(body)):
            c.changeDynamics(body, j, mass=0.0)
        ik = ik_for(spec)
        arm = Arm(spec, body, [by_name[n] for n in ik.joint_names], tool, ik.q_home.copy())
        self._set_q(arm, arm.q)
        return arm

    # -- state ----------------------------------------------------------------------------
    def _set_q(self, arm: Arm, q: np.ndarray) -> None:
        self.client.resetJointStatesMultiDof(arm.body, arm.pb_joints,
                                             [[float(v)] for v in q])
        arm.q = q

    def tool(self, arm: str) -> np.ndarray:
        a = self.arms[arm]
        return np.array(self.client.getLinkState(a.body, a.tool, computeForwardKinematics=True)[4])

    def position(self, name: str) -> np.ndarray:
        body = self.bodies.get(name, self.statics.get(name))
        return np.array(self.client.getBasePositionAndOrientation(body)[0])

    def top(self, name: str) -> np.ndarray:
        """The centre of the top face of an item, the board or a bin slot."""
        if name in SLOT_OFFSETS:
            return np.array(slot_position(name))
        if name == "cutting_board":
            return np.array([BOARD_CENTER[0], BOARD_CENTER[1], BOARD_CENTER[2] + BOARD_HALF[2]])
        return self.position(name) + np.array([0, 0, half_height(name)])

    def touching(self, a: str, b: str) -> bool:
        ia = self.bodies.get(a, self.statics.get(a))
        ib = self.bodies.get(b, self.statics.get(b))
        return len(self.client.getContactPoints(ia, ib)) > 0 or \
            len(self.client.getClosestPoints(ia, ib, 0.002)) > 0

    # -- acting ---------------------------------------------------------------------------
    pieces = 4  # Cartesian sub-waypoints per control step

    def solve(self, arm: str, target) -> tuple[list[np.ndarray], bool]:
        """Joint waypoints that carry ``arm``'s tool along the straight segment to ``target``.

        IK runs at ``pieces`` points of the segment, each warm-started from the previous
        one, so every solution stays on the arm's current branch: the tool (and whatever
        it holds) follows the segment instead of sweeping through joint space. On failure,
        the waypoints stop at the last reachable point and ``ok`` is False.
        """
        a = self.arms[arm]
        ik = ik_for(a.spec)
        start = self.tool(arm)
        goal = np.asarray(target, float)
        if np.linalg.norm(goal - start) < 1e-4:  # staying put (an idle arm at rest)
            return [a.q.copy()], True
        q, out = a.q, []
        for j in range(1, self.pieces + 1):
            point = start + (goal - start) * (j / self.pieces)
            q_next, ok, _ = ik.solve(point, q, restarts=0, iters=40)
            if not ok:  # slow to converge (the rail at its end): longer, from the same start
                q_next, ok, _ = ik.solve(point, q, restarts=0, iters=150)
            if not ok:
                return out or [a.q.copy()], False
            out.append(q_next)
            q = q_next
        return out, True

    def drive(self, joints: dict[str, list[np.ndarray]]) -> None:
        """Follow each arm's joint waypoints over the substeps of one control step."""
        per = self.substeps // self.pieces
        paths = {}
        for name, waypoints in joints.items():
            seq = [self.arms[name].q.copy(), *waypoints]
            seq += [seq[-1]] * (self.pieces + 1 - len(seq))
            paths[name] = seq
        self._clear = {}  # clearances carry over between the pieces of one call only
        for piece in range(self.pieces):
            watch = self._due(self._watch({name: (seq[piece], seq[piece + 1])
                                           for name, seq in paths.items()}, per))
            for k in range(1, per + 1):
                w = k / per
                for name, seq in paths.items():
                    self._set_q(self.arms[name], (1 - w) * seq[piece] + w * seq[piece + 1])
                self._substep(watch)

    def settle(self, steps: int = 8) -> None:
        """Let the items move for ``steps`` substeps while the arms hold still."""
        per = self.substeps // self.pieces
        self._clear = {}
        for start in range(0, steps, per):
            n = min(per, steps - start)
            watch = self._due(self._watch({}, n))
            for _ in range(n):
                self._substep(watch)

    # -- watching contacts ----------------------------------------------------------------
    # The exact query (PyBullet's closest points, every substep) is cheap; deciding in Python
    # which pairs to ask about is not. So once per piece (Scene.substeps // Scene.pieces
    # substeps) a conservative prefilter picks the pairs that could overlap at any substep of
    # it, from bounding spheres grown by how far each body can move meanwhile; only those
    # pairs are queried, at every substep.
    # Assumed: an unheld item at rest gains at most ITEM_MIN_SPEED within a piece (25 ms)
    # unless an item in a hand pushes it (then it moves no farther than that item does).
    prefilter = True  # False: query every pair at every substep (the reference it must match)
    ITEM_MIN_SPEED = 0.5  # m/s

    def _link_spheres(self, arm: Arm) -> tuple[list[int], np.ndarray]:
        """(links with a collision shape, the radius about each link's frame that holds it)."""
        c = self.client
        links = [j for j in range(c.getNumJoints(arm.body)) if c.getCollisionShapeData(arm.body, j)]
        radii = []
        for j in links:
            lo, hi = (np.array(v) for v in c.getAABB(arm.body, j))
            origin = np.array(c.getLinkState(arm.body, j, computeForwardKinematics=True)[4])
            corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                                for z in (lo[2], hi[2])])
            radii.append(float(np.linalg.norm(corners - origin, axis=1).max()))
        return links, np.array(radii)

    def _chain(self, arm: Arm, links: list[int], radii: np.ndarray) -> tuple[float, np.ndarray]:
        """(a bound, at least 1 m, on how far any point of the collision shapes ``links``
        (bounding ``radii`` about their frames) lies from the axis of a revolute joint that
        moves it; which revolute joints (columns in q order) turn each link, (L, J) of 0/1)."""
        c = self.client
        n = c.getNumJoints(arm.body)
        frame = {j: np.array(c.getLinkState(arm.body, j, computeForwardKinematics=True)[4])
                 for j in range(n)}
        parent = {j: c.getJointInfo(arm.body, j)[16] for j in range(n)}
        # prismatic joints (the rail at the root; the fingers, which never move) turn nothing
        column = {joint: i for i, joint in enumerate(arm.pb_joints)
                  if c.getJointInfo(arm.body, joint)[2] != self.p.JOINT_PRISMATIC}
        moved_by = np.zeros((len(links), len(arm.pb_joints)))
        reach = 1.0
        for row, (link, radius) in enumerate(zip(links, radii)):
            # a link's frame sits at a fixed distance from its parent's across a revolute or
            # fixed joint (the URDF's joint origin), so the sum of those distances from a
            # joint's frame down to the link bounds how far any of its points lies from that
            # joint's axis, whatever the configuration
            path, k = float(radius), link
            while k != -1:
                if k in column:
                    moved_by[row, column[k]] = 1.0
                    reach = max(reach, path)
                if parent[k] != -1:
                    path += float(np.linalg.norm(frame[k] - frame[parent[k]]))
                k = parent[k]
        return reach, moved_by

    def _swept(self, name: str, move: tuple[np.ndarray, np.ndarray] | None) -> dict:
        """How ``name``'s links can move while its joints go linearly from ``move[0]`` to
        ``move[1]``: bounding spheres that hold them throughout (``at`` (L, 3), ``radii``
        (L,)), the tool frame's ends (``tool`` (2, 3)), ``bend`` (how far a frame can stray
        from the chord between its ends), ``turn`` (a bound on any link's rotation, rad) and
        ``motion`` (how far any point of a link can move).

        A frame's path strays from its chord by at most max|p''| / 8, and |p''| <=
        (sum |dq|)^2 * reach (see :meth:`_chain`); a link turns by at most the sum of its
        revolute joints' |dq|."""
        c, arm = self.client, self.arms[name]
        links, radii = self._spheres[name]
        watched = [*links, arm.tool]
        start = np.array([s[4] for s in c.getLinkStates(arm.body, watched,
                                                        computeForwardKinematics=True)])
        if move is None or not np.any(move[1] != move[0]):
            return {"at": start[:-1], "radii": radii + 0.005, "tool": start[[-1, -1]],
                    "bend": 0.0, "turn": 0.0, "motion": 0.0}
        self._set_q(arm, move[1])
        end = np.array([s[4] for s in c.getLinkStates(arm.body, watched,
                                                      computeForwardKinematics=True)])
        self._set_q(arm, move[0])
        reach, moved_by = self._chains[name]
        dq = np.abs(move[1] - move[0])
        bend = float(dq.sum()) ** 2 * reach / 8
        turn = float((moved_by @ dq).max())
        chord = np.linalg.norm(end - start, axis=1)[:-1]
        return {"at": (start[:-1] + end[:-1]) / 2, "radii": radii + chord / 2 + bend + 0.005,
                "tool": np.stack([start[-1], end[-1]]), "bend": bend, "turn": turn,
                "motion": float((chord + bend + radii * (moved_by @ dq)).max())}

    def _watch(self, moves: dict[str, tuple[np.ndarray, np.ndarray]], substeps: int
               ) -> list[tuple]:
        """The pairs (kind, arm, other, body, motion) that could overlap during the next
        ``substeps`` substeps, while each arm in ``moves`` goes linearly from one joint
        configuration to another (the others stay where they are); ``motion`` bounds how
        much closer the pair can get meanwhile."""
        c = self.client
        names = list(self.arms)
        pairs = []
        if not self.prefilter:
            for i, name in enumerate(names):
                held = self.holding(name)
                pairs += [("arm-arm", name, n, self.arms[n].body, np.inf) for n in names[i + 1:]]
                pairs += [("arm-fixture", name, n, b, np.inf) for n, b in self.statics.items()]
                pairs += [("arm-item", name, n, b, np.inf) for n, b in self.bodies.items()
                          if n != held]
            return pairs
        horizon = substeps / 240.0
        swept = {name: self._swept(name, moves.get(name)) for name in names}
        holder = {grasp[0]: (arm, grasp[2]) for arm, grasp in self.grasps.items()}
        item_names = list(self.bodies)
        item_at = np.empty((len(item_names), 3))
        item_r = np.empty(len(item_names))
        item_move = np.zeros(len(item_names))
        for k, item in enumerate(item_names):
            if item in holder:
                # the grasp keeps it within |offset| + r of its holder's tool frame (1 cm more
                # for the constraint's lag), but it may turn about that point (squared before
                # release): any of its points may cross that sphere within a piece
                arm, offset = holder[item]
                s = swept[arm]
                reach = float(np.linalg.norm(offset)) + self._item_radius[item] + 0.01
                chord = float(np.linalg.norm(s["tool"][1] - s["tool"][0]))
                item_at[k] = s["tool"].mean(0)
                item_r[k] = reach + chord / 2 + s["bend"]
                item_move[k] = chord + s["bend"] + 2 * reach
        # an unheld item falls, turns, or is pushed by an item in a hand (arms pass through)
        pushed = float(item_move.max(initial=0.0))
        for k, item in enumerate(item_names):
            if item in holder:
                continue
            body, radius = self.bodies[item], self._item_radius[item]
            item_at[k] = c.getBasePositionAndOrientation(body)[0]
            v, w = c.getBaseVelocity(body)
            speed = float(np.linalg.norm(v)) + float(np.linalg.norm(w)) * radius
            item_move[k] = max(speed, self.ITEM_MIN_SPEED) * horizon + pushed \
                + 4.9 * horizon ** 2
            item_r[k] = radius + item_move[k]
        for i, name in enumerate(names):
            s = swept[name]
            at, r = s["at"], s["radii"]
            for other in names[i + 1:]:
                o = swept[other]
                d2 = ((at[:, None] - o["at"][None]) ** 2).sum(-1)
                if (d2 <= (r[:, None] + o["radii"][None]) ** 2).any():
                    pairs.append(("arm-arm", name, other, self.arms[other].body,
                                  s["motion"] + o["motion"]))
            gap = np.maximum(np.abs(at[:, None] - self._box_centers[None])
                             - self._box_halves[None], 0.0)  # (links, fixtures, 3)
            for f in np.flatnonzero(((gap ** 2).sum(-1) <= r[:, None] ** 2).any(0)):
                fixture = self._box_names[f]
                pairs.append(("arm-fixture", name, fixture, self.statics[fixture], s["motion"]))
            d2 = ((at[:, None] - item_at[None]) ** 2).sum(-1)  # (links, items)
            held = self.holding(name)
            for k in np.flatnonzero((d2 <= (r[:, None] + item_r[None]) ** 2).any(0)):
                if item_names[k] != held:
                    pairs.append(("arm-item", name, item_names[k], self.bodies[item_names[k]],
                                  s["motion"] + item_move[k]))
        return pairs

    def _due(self, watch: list[tuple]) -> list[tuple]:
        """Of the ``watch`` pairs, those to query at every substep of the coming piece: a
        pair whose last queried distance exceeds how much closer it can get is skipped (its
        known clearance shrinks by that much instead)."""
        due, clear = [], {}
        for pair in watch:
            key, motion = pair[:3], pair[4]
            left = self._clear.get(key, -1.0) - motion
            if left > CONTACT_DEPTH:
                clear[key] = left
            else:
                due.append(pair)
        self._clear = clear
        return due

    def _substep(self, watch: list[tuple] | None = None) -> None:
        """One physics step, then what the arms overlap (of the ``watch`` pairs, by default
        all that could), recorded in ``self.contacts``; each queried pair's distance is kept
        in ``self._clear``."""
        c = self.client
        if watch is None:
            self._clear = {}
            watch = self._watch({}, 1)
        c.stepSimulation()
        drift = {}
        for name, (item, at) in list(self.released.items()):
            arm = self.arms[name]
            drift[name] = np.array(c.getLinkState(arm.body, arm.tool)[4]) - at
            if not leaving(drift[name]):
                del self.released[name]  # the hand has left it: touching it again is a collision
        touching = set()  # arms whose hand overlaps the item it is leaving
        for kind, name, other, body, motion in watch:
            if kind == "arm-item" and other == self.holding(name):
                continue  # grasped since the watch list was made
            exempt = other == self.picking.get(name) or \
                other == self.released.get(name, (None,))[0]
            # ask a little beyond contact, so that a clear pair can be skipped for a while
            reach = min(2 * motion + 0.01, 0.1)
            nearest = reach
            for point in c.getClosestPoints(self.arms[name].body, body, reach):
                nearest = min(nearest, point[8])
                if -point[8] <= CONTACT_DEPTH:
                    continue
                link = point[3]
                if exempt and link in self._hand_links[name]:
                    if other != self.picking.get(name):
                        touching.add(name)
                    continue  # the hand on the item it picks, or on the one it has put down
                self.contacts.add(kind, name, self._link_names[name].get(link, "base"),
                                  other, -point[8])
            self._clear[(kind, name, other)] = nearest
        for name in drift:  # once clear of it, touching the item again is a collision
            if name in self.released and name not in touching and \
                    float(np.linalg.norm(drift[name])) > RELEASE_CLEARANCE:
                del self.released[name]
        self.contacts.end_substep()

    def attach(self, arm: str, item: str) -> None:
        """Grasp: a fixed constraint from the tool to ``item`` at their current relative pose."""
        c, a = self.client, self.arms[arm]
        body = self.bodies[item]
        ls = c.getLinkState(a.body, a.tool, computeForwardKinematics=True)
        pos, orn = c.getBasePositionAndOrientation(body)
        inv_p, inv_o = c.invertTransform(ls[4], ls[5])
        rel_p, rel_o = c.multiplyTransforms(inv_p, inv_o, pos, orn)
        cid = c.createConstraint(a.body, a.tool, body, -1, self.p.JOINT_FIXED, (0, 0, 0), rel_p,
                                 (0, 0, 0), rel_o)
        c.changeConstraint(cid, maxForce=5000)
        self.grasps[arm] = (item, cid, rel_p)

    def release(self, arm: str, square: bool = False) -> str | None:
        """Let go of the held item. First hold still for a few substeps so the item catches
        up with the tool; with ``square`` the wrist also turns the item to yaw 0 (the bin's
        axes) while it is still held."""
        if arm not in self.grasps:
            return None
        c, a = self.client, self.arms[arm]
        item, cid, rel_p = self.grasps[arm]
        if square:
            tool_orn = c.getLinkState(a.body, a.tool, computeForwardKinematics=True)[5]
            _, inv_o = c.invertTransform((0, 0, 0), tool_orn)
            _, orn = c.multiplyTransforms((0, 0, 0), inv_o, (0, 0, 0), (0, 0, 0, 1))
            c.removeConstraint(cid)
            cid = c.createConstraint(a.body, a.tool, self.bodies[item], -1, self.p.JOINT_FIXED,
                                     (0, 0, 0), rel_p, (0, 0, 0), orn)
            c.changeConstraint(cid, maxForce=5000)
        self.settle(12)
        self.grasps.pop(arm)
        self.released[arm] = (item, self.tool(arm))
        self.client.removeConstraint(cid)
        body = self.bodies[item]
        self.client.resetBaseVelocity(body, (0, 0, 0), (0, 0, 0))
        return item

    def holding(self, arm: str) -> str | None:
        grasp = self.grasps.get(arm)
        return grasp[0] if grasp else None

    def render(self, width: int = 640, height: int = 480) -> np.ndarray:
        """An RGB image (height, width, 3) with both arms and the whole table in view."""
        c = self.client
        view = c.computeViewMatrixFromYawPitchRoll((0.0, 0.45, 0.28), 2.8, 0, -45, 0, 2)
        proj = c.computeProjectionMatrixFOV(50, width / height, 0.05, 8)
        img = c.getCameraImage(width, height, view, proj, renderer=self.p.ER_TINY_RENDERER)
        return np.reshape(np.asarray(img[2], dtype=np.uint8), (height, width, 4))[:, :, :3]

    def close(self) -> None:
        if getattr(self, "client", None) is not None:
            try:
                self.client.disconnect()
            except Exception:
                pass
            for name in BOUND:  # a reference kept elsewhere must not drive a reused client id
                self.client.__dict__.pop(name, None)
            self.client = None

    def __del__(self):
        self.close()
