"""PyBullet scenes of the task families, built from a TaskSpec so scene and PDDL always agree.

Geometry from RoCoBench (shared/roco-facts.md), metres. Each scene owns its own
BulletClient (several can run in one process), headless by default. The arms are moved
kinematically (IK, then joint positions interpolated over the physics substeps): nothing
can push them, but their links are Bullet collision objects, so an arm that runs into an
item pushes it. What their links overlap (the other arm, a fixture, an item they do not
hold) is read from Bullet's own contacts every physics substep and recorded in
``Scene.contacts``; the constraint checker's collision rule keeps it from happening (RoCo
plans collision-free motions with RRT). The hand's contact with the item it picks, holds or
is leaving is the grasp, not a collision: those pairs are filtered out of Bullet's collision
detection while it lasts. Items collide with the table, the board, the bin and each other,
and rest physically where they are released. A grasp is a JOINT_FIXED constraint between
the tool and the item.

One idea, one file (the only sim module over 400 lines): :class:`Scene` is one PyBullet world
whose building, arm drive, grasp, release and contact recording share its bodies and client;
the fixtures it builds are the task family's (:class:`sgdt.sim.tasks.SceneTask`), their
geometry in :mod:`sgdt.sim.layout`, what counts as a collision in :mod:`sgdt.sim.contacts`.
"""

from __future__ import annotations

import os
import sys
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np

from sgdt.errors import InputError
from sgdt.sim.contacts import CONTACT_DEPTH, HAND_LINK, RELEASE_CLEARANCE, Contacts, leaving
from sgdt.sim.layout import COLORS, MASSES, SHAPES, TABLE_TOP, half_height
from sgdt.sim.robots import TOOL_LINK, ArmSpec, ik_for, urdf_path
from sgdt.sim.tasks import scene_task
from sgdt.symbolic.problems import TaskSpec


@contextmanager
def quiet_native_output():
    """Silence what PyBullet's C++ prints straight to the file descriptors (argv[0]=, b3Warning)."""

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


@dataclass
class Arm:
    spec: ArmSpec
    body: int
    pb_joints: list  # pybullet joint index for each Pinocchio joint, in q order
    tool: int  # pybullet link index of the tool
    q: np.ndarray


FALL_SUBSTEPS = 120  # 0.5 s at 240 Hz: the longest a dropped item may bounce off the still
# hand that lost it uncounted (see Scene._clear_of_dropped)

# PyBullet functions called every substep, bound once per client (see Scene.__init__)
BOUND = ("stepSimulation", "getContactPoints", "getClosestPoints", "resetJointStatesMultiDof",
         "getLinkState", "getBasePositionAndOrientation")


class Scene:
    """One episode's physical world."""

    substeps = 24  # physics steps (240 Hz) per control step: 0.1 s, so tools move <= 2.5 m/s

    def __init__(self, spec: TaskSpec, gui: bool = False, seed: int = 0):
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
        self._coal_items: dict | None = None  # see coal_items()
        self._box("table", (0.0, 0.5, 0.1), (1.6, 0.4, 0.05), (0.55, 0.42, 0.3), static=True)
        task = scene_task(spec.task)
        task.build(self)  # the family's fixtures: the cutting board, the bin, ...
        self.places = {name: np.array(top, float) for name, top in task.places().items()}
        for name in spec.objects:
            x, y = spec.positions[name]
            z = TABLE_TOP + half_height(name) + 0.002
            self._item(name, (x, y, z), spec.yaw.get(name, 0.0))
        with quiet_native_output():
            self.arms: dict[str, Arm] = {a.name: self._arm(a) for a in task.arms}
        self.grasps: dict[str, tuple[str, int]] = {}  # arm -> (item, constraint id)
        self.foreign: list[int] = []  # bodies a disturbance brought in (sgdt.sim.disturb)
        # arm -> the item its grasp lost (a disturbance's drop), kept out of the hand's
        # collisions until it is clear of the hand; and while it falls away from the hand
        # that holds still (see _clear_of_dropped): (the item, the height it was lost at,
        # where the tool was then, substeps left)
        self.dropped: dict[str, str] = {}
        self.falling: dict[str, tuple[str, float, np.ndarray, int]] = {}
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
        self._links = {name: range(-1, c.getNumJoints(a.body)) for name, a in self.arms.items()}
        # body id -> (kind of an arm's contact with it, its name)
        self._other = {**{b: ("arm-item", n) for n, b in self.bodies.items()},
                       **{b: ("arm-fixture", n) for n, b in self.statics.items()},
                       **{a.body: ("arm-arm", n) for n, a in self.arms.items()}}
        # the joints a motion moves (columns of q, their PyBullet indices): not the fingers
        self._moving = {}
        for n, a in self.arms.items():
            columns = [i for i, j in enumerate(ik_for(a.spec).joint_names)
                       if not j.startswith("panda_finger")]
            self._moving[n] = (columns, [a.pb_joints[i] for i in columns])
        self._first_arm = next(iter(self.arms))  # an arm-arm contact is the first arm's
        self._filtered: set[tuple[str, int, str]] = set()  # (arm, link, item) kept apart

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

    def add_fixture(self, name: str, center, half, rgb) -> int:
        """A static box of the task's furniture (a family's :meth:`SceneTask.build` adds its
        own): part of ``boxes``, of the collision model and of what an arm may not touch."""
        return self._box(name, center, half, rgb, static=True)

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
        # the links keep Bullet's default collision filter: they meet the items, the fixtures
        # and the other arm (never their own arm: Bullet skips a multibody's self-collision)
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
        """The centre of the top face of an item or of a place a PUT may name (the board, a
        bin slot: the family's ``places``)."""
        if name in self.places:
            return self.places[name].copy()
        return self.position(name) + np.array([0, 0, half_height(name)])

    def grasp_point(self, name: str) -> np.ndarray:
        """Where h(.) puts a PICK's point for the item: its top (a grasp here is a constraint)."""
        return self.top(name)

    def set_pose(self, name: str, xyz, yaw: float = 0.0) -> None:
        """Put an item there, at rest, turned by ``yaw`` about z."""
        c = self.client
        c.resetBasePositionAndOrientation(self.bodies[name], tuple(float(v) for v in xyz),
                                          c.getQuaternionFromEuler((0.0, 0.0, yaw)))
        c.resetBaseVelocity(self.bodies[name], (0, 0, 0), (0, 0, 0))

    def touching(self, a: str, b: str) -> bool:
        ia = self.bodies.get(a, self.statics.get(a))
        ib = self.bodies.get(b, self.statics.get(b))
        return len(self.client.getContactPoints(ia, ib)) > 0 or \
            len(self.client.getClosestPoints(ia, ib, 0.002)) > 0

    def coal_items(self) -> dict:
        """Each item's coal collision shape and its bounding radius, {name: (shape, radius)},
        built on the first call (the collision rule's view of the items)."""
        if self._coal_items is None:
            from sgdt.sim.collision import CollisionWorld

            self._coal_items = {}
            for name in self.bodies:
                shape = CollisionWorld.item_shape(SHAPES[name])
                shape.computeLocalAABB()
                self._coal_items[name] = (shape, float(shape.aabb_radius))
        return self._coal_items

    # -- acting ---------------------------------------------------------------------------
    pieces = 2  # Cartesian sub-waypoints per control step

    def solve(self, arm: str, target) -> tuple[list[np.ndarray], bool]:
        """Joint waypoints that carry ``arm``'s tool along the straight segment to ``target``.

        IK runs at ``pieces`` points of the segment, each warm-started from the previous
        one (extrapolated along the last piece's joint motion, which the evenly spaced points
        make a close guess), so every solution stays on the arm's current branch: the tool
        (and whatever it holds) follows the segment instead of sweeping through joint space.
        On failure, the waypoints stop at the last reachable point and ``ok`` is False.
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
            ok = False
            if out:
                q_next, ok, _ = ik.solve(point, 2 * q - (out[-2] if len(out) > 1 else a.q),
                                         restarts=0, iters=40)
            if not ok:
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
        self._keep_apart()  # the env has just said which item each hand may pick
        w = (np.arange(1, per + 1) / per)[:, None]  # (per, 1)
        reset = self.client.resetJointStatesMultiDof
        for piece in range(self.pieces):
            # each arm's joints at every substep of the piece: (per, nq), and as PyBullet's
            # nested lists, made in one go
            qs = []
            for name, seq in paths.items():
                q = (1 - w) * seq[piece] + w * seq[piece + 1]
                columns, joints = self._moving[name]
                qs.append((self.arms[name], q, q[:, columns, None].tolist(), joints))
            for k in range(per):
                for arm, q, rows, joints in qs:
                    reset(arm.body, joints, rows[k])
                    arm.q = q[k]
                self._substep()

    def settle(self, steps: int = 8) -> None:
        """Let the items move for ``steps`` substeps while the arms hold still."""
        self._keep_apart()
        for _ in range(steps):
            self._substep()

    # -- contacts -------------------------------------------------------------------------
    def _kept_apart(self) -> set[tuple[str, int, str]]:
        """The (arm, link, item) pairs that are not collisions: the whole arm and the item it
        holds, its hand and the item it picks, its hand and the item it is leaving."""
        out = set()
        for name in self.arms:
            held = self.holding(name)
            if held:
                out |= {(name, j, held) for j in self._links[name]}
            for item in (self.picking.get(name), self.released.get(name, (None,))[0],
                         self.dropped.get(name)):
                if item is not None and item != held:
                    out |= {(name, j, item) for j in self._hand_links[name]}
        return out

    def _keep_apart(self) -> None:
        """Keep Bullet's collision detection (and so its contact forces) off the pairs of
        :meth:`_kept_apart`, and on again for the pairs that no longer are."""
        want = self._kept_apart()
        if want == self._filtered:
            return
        c = self.client
        # in a fixed order: the order of Bullet's pair updates reaches its solver, and a set's
        # order changes from process to process with the strings' hashes
        for name, link, item in sorted(want - self._filtered):
            c.setCollisionFilterPair(self.arms[name].body, self.bodies[item], link, -1, 0)
        for name, link, item in sorted(self._filtered - want):
            c.setCollisionFilterPair(self.arms[name].body, self.bodies[item], link, -1, 1)
        self._filtered = want

    def _substep(self) -> None:
        """One physics step, then what the arms overlap, recorded in ``self.contacts``.

        Bullet's contacts say which bodies each arm is near (its manifolds hold every pair
        within its contact threshold, overlapping or not, as the step began); those pairs
        are then asked for their closest points. A pair that closes in faster than that
        threshold (a few millimetres) within one step, such as an item an arm has flung, is
        seen one substep late. The manifolds' own depths are not used: a point kept from an
        earlier step is re-measured along its old normal, which overstates a sliding overlap
        several times over."""
        c = self.client
        c.stepSimulation()
        excused = False
        for name, arm in self.arms.items():
            for body in {point[2] for point in c.getContactPoints(bodyA=arm.body)}:
                kind, other = self._other[body]
                if kind == "arm-arm" and name != self._first_arm:
                    continue  # the same pair, seen from the other arm
                for point in c.getClosestPoints(arm.body, body, 0.0):
                    if -point[8] <= CONTACT_DEPTH or (name, point[3], other) in self._filtered:
                        continue  # touching, or the grasp (closest points ignore filters)
                    if self.falling.get(name, (None,))[0] == other and \
                            point[3] in self._hand_links[name]:
                        excused = True  # the item this hand lost, falling away from it
                        continue
                    self.contacts.add(kind, name, self._link_names[name].get(point[3], "base"),
                                      other, -point[8])
        if self.released:
            self._leave()
        self.contacts.excused += excused
        if self.dropped or self.falling:
            self._clear_of_dropped()
        self.contacts.end_substep()

    def lose_grasp(self, arm: str) -> str:
        """The grasp lets go of its item mid-air (a disturbance's drop): the item falls, with
        the motion it had. The hand that held it touching it as it falls away is no collision
        (:meth:`_clear_of_dropped`). The item."""
        item, cid, _ = self.grasps.pop(arm)
        self.client.removeConstraint(cid)
        self.dropped[arm] = item
        self.falling[arm] = (item, float(self.position(item)[2]), self.tool(arm),
                             FALL_SUBSTEPS)
        return item

    def _clear_of_dropped(self) -> None:
        """The item a hand lost falls away from it. While it is within 1 cm of the hand when
        lost, the pair is kept out of the physics (the grasp held it there); after, they touch
        as bodies do. Carried upward when the grasp let go, the item may rise on into the
        hand, which holds still, and bounce off it: that is the drop, not the arm running into
        anything, and it is not counted (``contacts.excused`` counts those substeps) while the
        hand's tool stays within RELEASE_CLEARANCE of where it was when the grasp let go, the
        item has not fallen RELEASE_CLEARANCE below the height it was lost at, no arm holds
        it, and for FALL_SUBSTEPS (0.5 s) at most. Touching it after any of those ends is a
        collision (also an item that came to rest pressed into the still hand when the 0.5 s
        run out: a rest state no drop has shown)."""
        c = self.client
        for name, item in list(self.dropped.items()):
            near = c.getClosestPoints(self.arms[name].body, self.bodies[item], 0.01)
            if not any(p[3] in self._hand_links[name] for p in near):
                del self.dropped[name]
                self._keep_apart()
        held = {g[0] for g in self.grasps.values()}
        for name, (item, z, at, left) in list(self.falling.items()):
            moved = float(np.linalg.norm(self.tool(name) - at)) > RELEASE_CLEARANCE
            fallen = float(self.position(item)[2]) < z - RELEASE_CLEARANCE
            if moved or fallen or item in held or left <= 1:
                del self.falling[name]
            else:
                self.falling[name] = (item, z, at, left - 1)

    def _leave(self) -> None:
        """End a hand's leave of the item it let go of once it strays (see :func:`leaving`)
        or is clear of it; from then on, touching that item again is a collision."""
        c, changed = self.client, False
        for name, (item, at) in list(self.released.items()):
            arm = self.arms[name]
            drift = np.array(c.getLinkState(arm.body, arm.tool)[4]) - at
            if leaving(drift):
                if float(np.linalg.norm(drift)) <= RELEASE_CLEARANCE:
                    continue
                # the hand's pair is kept out of Bullet while it leaves: asked directly
                touching = any(-p[8] > CONTACT_DEPTH and p[3] in self._hand_links[name]
                               for p in c.getClosestPoints(arm.body, self.bodies[item], 0.0))
                if touching:
                    continue
            del self.released[name]
            changed = True
        if changed:
            self._keep_apart()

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

    def abandon(self, arm: str, item: str) -> None:
        """The hand about to grasp ``item`` leaves it instead (its subgoal was replanned away):
        its fingers may be around the item, so it gets the same leave as after a release."""
        if arm not in self.grasps:
            self.released[arm] = (item, self.tool(arm))
            self._keep_apart()

    def holding(self, arm: str) -> str | None:
        grasp = self.grasps.get(arm)
        return grasp[0] if grasp else None

    def _camera(self, width: int, height: int) -> tuple:
        c = self.client
        view = c.computeViewMatrixFromYawPitchRoll((0.0, 0.45, 0.28), 2.8, 0, -45, 0, 2)
        return view, c.computeProjectionMatrixFOV(50, width / height, 0.05, 8)

    def project(self, point, width: int = 640, height: int = 480) -> tuple[float, float]:
        """The pixel (x, y) of world ``point`` in :meth:`render`'s image of that size."""
        view, proj = (np.asarray(m, float).reshape(4, 4).T for m in self._camera(width, height))
        clip = proj @ view @ np.array([*point, 1.0])
        x, y = clip[:2] / clip[3]
        return (x + 1) / 2 * width, (1 - y) / 2 * height

    def render(self, width: int = 640, height: int = 480) -> np.ndarray:
        """An RGB image (height, width, 3) with both arms and the whole table in view."""
        view, proj = self._camera(width, height)
        img = self.client.getCameraImage(width, height, view, proj,
                                         renderer=self.p.ER_TINY_RENDERER)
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
