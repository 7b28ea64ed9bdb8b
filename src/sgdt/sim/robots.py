"""The arms: one URDF each, the single source of truth for PyBullet and Pinocchio.

- ``ur5e``: written from the UR5e's published kinematic parameters (d1 0.1625, a2 -0.425,
  a3 -0.3922, d4 0.1333, d5 0.0997, d6 0.0996) with simple cylinder links (each its own
  collision shape) and a 10 cm suction tool, long enough for the wrist to pass over the
  18 cm grocery items beside the one it places.
- ``panda`` and ``iiwa``: pybullet_data's Franka Panda and KUKA iiwa, wrapped.

Every arm stands on a linear rail along the table's x axis, as RoCo's arms do, so it can
serve its whole side of the table. URDFs are generated into sgdt's cache (mesh paths made
absolute), written atomically, named by a hash of their content.

Inverse kinematics (Pinocchio): damped least squares on tool position plus "tool z axis
points down", joint limits enforced by clipping, warm start then several seeded restarts.
A UR5e stands level with the table top, so only elbow-up solutions are accepted (an
elbow-down one sweeps the upper arm and forearm through the table); its rest pose also has
the wrist offset pointing away from the base, the branch that reaches the bin's back row.
Warm starts keep both choices along a motion.
"""

from __future__ import annotations

import hashlib
import math
import re
import threading
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sgdt.data import cache_dir
from sgdt.io import atomic_write_text

UR5E = dict(d1=0.1625, a2=-0.425, a3=-0.3922, d4=0.1333, d5=0.0997, d6=0.0996)
TOOL_LINK = "sgdt_tool"
# arms whose IK must stay on the elbow-up branch (their joints: see IK._ur_points)
ELBOW_JOINTS = {"ur5e"}
ELBOW_MARGIN = 0.02  # m above the shoulder-wrist line
HOME_STARTS = 24


def _ur5e_body(tool_length: float) -> str:
    k = UR5E
    pi = math.pi

    def link(name, length=0.0, radius=0.05, axis_rpy="0 0 0", xyz="0 0 0", color="0.6 0.6 0.65"):
        shape = (f'<origin xyz="{xyz}" rpy="{axis_rpy}"/><geometry><cylinder '
                 f'radius="{radius}" length="{max(length, 0.02)}"/></geometry>')
        geo = (f'<visual>{shape}<material name="m_{name}"><color rgba="{color} 1"/></material>'
               f'</visual><collision>{shape}</collision>')  # the collision shape is the visual
        return (f'<link name="{name}">{geo}<inertial><mass value="1.0"/><inertia ixx="0.01" '
                f'iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>')

    def joint(name, parent, child, xyz, rpy="0 0 0", lo=-2 * pi, hi=2 * pi):
        return (f'<joint name="{name}" type="revolute"><parent link="{parent}"/><child '
                f'link="{child}"/><origin xyz="{xyz}" rpy="{rpy}"/><axis xyz="0 0 1"/>'
                f'<limit lower="{lo}" upper="{hi}" effort="150" velocity="3.14"/></joint>')

    return "".join([
        link("ur_base", 0.1, 0.075, xyz="0 0 0.05"),
        link("shoulder", 0.13, 0.06),
        link("upper_arm", abs(k["a2"]), 0.054, "0 1.5708 0", f"{k['a2'] / 2} 0 0.13"),
        link("forearm", abs(k["a3"]), 0.045, "0 1.5708 0", f"{k['a3'] / 2} 0 0.01"),
        link("wrist1", 0.1, 0.04), link("wrist2", 0.1, 0.04), link("wrist3", 0.04, 0.04),
        joint("shoulder_pan", "ur_base", "shoulder", f"0 0 {k['d1']}"),
        joint("shoulder_lift", "shoulder", "upper_arm", "0 0 0", f"{pi / 2} 0 0"),
        joint("elbow", "upper_arm", "forearm", f"{k['a2']} 0 0", lo=-pi, hi=pi),
        joint("wrist_1", "forearm", "wrist1", f"{k['a3']} 0 {k['d4']}"),
        joint("wrist_2", "wrist1", "wrist2", f"0 {-k['d5']} 0", f"{pi / 2} 0 0"),
        joint("wrist_3", "wrist2", "wrist3", f"0 {k['d6']} 0", f"{pi / 2} {pi} {pi}"),
        link(TOOL_LINK, tool_length, 0.015, xyz=f"0 0 {-tool_length / 2}", color="0.2 0.2 0.2"),
        f'<joint name="tool_fixed" type="fixed"><parent link="wrist3"/><child '
        f'link="{TOOL_LINK}"/><origin xyz="0 0 {tool_length}"/></joint>',
    ]), "ur_base"


def _wrapped_body(relpath: str, tool_parent: str, tool_xyz: str) -> tuple[str, str]:
    import pybullet_data

    root = Path(pybullet_data.getDataPath())
    path = root / relpath
    text = path.read_text()
    body = re.sub(r"^.*?<robot[^>]*>", "", text, flags=re.S).rsplit("</robot>", 1)[0]
    body = re.sub(r"<!--.*?-->", "", body, flags=re.S)

    def absolute(match):
        name = match.group(1).replace("package://", "")
        return f'filename="{(path.parent / name).resolve()}"'

    body = re.sub(r'filename="([^"]+)"', absolute, body)
    first_link = re.search(r'<link name="([^"]+)"', body).group(1)
    tool = (f'<link name="{TOOL_LINK}"><inertial><mass value="0.01"/><inertia ixx="1e-5" '
            f'iyy="1e-5" izz="1e-5" ixy="0" ixz="0" iyz="0"/></inertial></link>'
            f'<joint name="tool_fixed" type="fixed"><parent '
            f'link="{tool_parent}"/><child link="{TOOL_LINK}"/><origin xyz="{tool_xyz}"/></joint>')
    return body + tool, first_link


BODIES = {
    "ur5e": lambda: _ur5e_body(0.10),
    "panda": lambda: _wrapped_body("franka_panda/panda.urdf", "panda_hand", "0 0 0.105"),
    "iiwa": lambda: _wrapped_body("kuka_iiwa/model.urdf", "lbr_iiwa_link_7", "0 0 0.09"),
}


def urdf_text(kind: str, rail: tuple[float, float]) -> str:
    """The URDF of ``kind`` on a prismatic rail (local x, limits ``rail``)."""
    body, first = BODIES[kind]()
    lo, hi = rail
    return (f'<?xml version="1.0"?><robot name="sgdt_{kind}"><link name="rail_base"><inertial>'
            f'<mass value="0"/><inertia ixx="0" iyy="0" izz="0" ixy="0" ixz="0" iyz="0"/>'
            f'</inertial></link><link name="carriage"><visual><geometry><box size="0.16 0.16 '
            f'0.04"/></geometry></visual><collision><geometry><box size="0.16 0.16 0.04"/>'
            f'</geometry></collision><inertial><mass value="2"/><inertia ixx="0.01" '
            f'iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>'
            f'<joint name="rail" type="prismatic"><parent link="rail_base"/><child '
            f'link="carriage"/><axis xyz="1 0 0"/><limit lower="{lo}" upper="{hi}" effort="500"'
            f' velocity="1"/></joint><joint name="mount" type="fixed"><parent link="carriage"/>'
            f'<child link="{first}"/><origin xyz="0 0 0.02"/></joint>{body}</robot>\n')


def urdf_path(kind: str, rail: tuple[float, float]) -> Path:
    """Write (once) and return the URDF file of ``kind`` on ``rail``."""

    text = urdf_text(kind, rail)
    digest = hashlib.sha256(text.encode()).hexdigest()[:12]
    path = cache_dir() / "robots" / f"{kind}-{digest}.urdf"
    if not path.is_file():
        atomic_write_text(path, text)
    return path


@dataclass(frozen=True)
class ArmSpec:
    """Where an arm stands and what it may reach."""

    name: str
    kind: str
    base: tuple[float, float, float]  # world position of the rail's zero
    yaw: float  # the rail frame's yaw in the world (0: facing +y ... see FACING)
    rail: tuple[float, float]  # rail travel in the rail frame's x
    rest: tuple[float, float, float]  # world xyz of the tool when idle
    workspace: tuple[tuple[float, float], ...] = field(default=((-2, 2), (-2, 2), (0, 2)))


class IK:
    """Damped-least-squares IK of one arm's tool point (world frame), Pinocchio."""

    def __init__(self, arm: ArmSpec, seed: int = 0):
        import pinocchio as pin

        self.pin, self.arm = pin, arm
        self.model = pin.buildModelFromUrdf(str(urdf_path(arm.kind, arm.rail)))
        self.data = self.model.createData()
        self.fid = self.model.getFrameId(TOOL_LINK)
        self.lo = self.model.lowerPositionLimit.copy()
        self.hi = self.model.upperPositionLimit.copy()
        names = list(self.model.names)[1:]
        # fingers are not part of the task: their columns stay out of the solve
        self.active = np.array([not n.startswith("panda_finger") for n in names], float)
        self.joint_names = names
        c, s = math.cos(arm.yaw), math.sin(arm.yaw)
        self.R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
        self.p0 = np.array(arm.base, float)
        self.seed = seed
        self._damping = 1e-4 * np.eye(6)
        if arm.kind in ELBOW_JOINTS:  # the joints of IK._ur_points
            self._ur_joints = [self.model.getJointId(j) for j in
                               ("shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3")]
        self.q_home = self._home()

    def _home(self) -> np.ndarray:
        """The rest pose: of the solutions found from seeded starts, the one whose elbow
        stands highest above its shoulder-wrist line (warm starts then keep that branch)."""
        self.q_home = q = np.clip(np.zeros(self.model.nq), self.lo, self.hi)
        if self.arm.kind not in ELBOW_JOINTS:
            q0, ok, _ = self.solve(np.array(self.arm.rest), q, restarts=8)
            return q0 if ok else q
        rng = np.random.default_rng(self.seed)
        best, clearance = q, -math.inf
        for start in [q] + [rng.uniform(self.lo, self.hi) for _ in range(HOME_STARTS)]:
            q0, ok, _ = self.solve(np.array(self.arm.rest), start, restarts=0, iters=100)
            # the wrist's offset pointing away from the base: 0.1 m more reach than the other
            # wrist branch (which cannot reach the bin's back row at hover height)
            if ok and self._ur_points(q0)[4] > 0 and self.elbow_clearance(q0) > clearance:
                best, clearance = q0, self.elbow_clearance(q0)
        return best

    def _ur_points(self, q: np.ndarray, posed: bool = False) -> tuple:
        """(shoulder, elbow, wrist 1 centre, wrist 3 centre, wrist lead) of a UR arm in the
        rail frame (whose z is the world's); the lead (m) is how far wrist 2 sits beyond
        wrist 1, horizontally, in the direction from the shoulder to the tool. ``posed``:
        the forward kinematics of ``q`` has just run."""
        if not posed:
            self.pin.forwardKinematics(self.model, self.data, q)
        s, e, w1, w2, w3 = (self.data.oMi[j].translation for j in self._ur_joints)
        out = (w3 - s) * np.array([1.0, 1.0, 0.0])
        lead = float((w2 - w1) @ out / (np.linalg.norm(out) + 1e-9))
        return s, e, w1, w3, lead

    def elbow_clearance(self, q: np.ndarray, posed: bool = False) -> float:
        """How far (m) the elbow stands above the straight line from the shoulder to the
        wrist: positive on the elbow-up branch, which keeps a UR arm's links above the table
        its base is level with; +inf for arms without such an elbow (Panda, iiwa)."""
        if self.arm.kind not in ELBOW_JOINTS:
            return math.inf
        s, e, w, _, _ = self._ur_points(q, posed)
        d = w - s
        t = min(1.0, max(0.0, float((e - s) @ d / (d @ d))))
        return float((e - (s + t * d))[2])

    def fk(self, q: np.ndarray) -> np.ndarray:
        """World position of the tool point at ``q``."""
        self.pin.framesForwardKinematics(self.model, self.data, q)
        return self.R @ self.data.oMf[self.fid].translation + self.p0

    def solve(self, target_world: np.ndarray, q0: np.ndarray | None = None, restarts: int = 3,
              iters: int = 60, tol: float = 2e-3) -> tuple[np.ndarray, bool, float]:
        """(q, success, position error): tool at ``target_world``, its z axis pointing down."""
        pin = self.pin
        target = self.R.T @ (np.asarray(target_world, float) - self.p0)
        down = np.array([0.0, 0.0, -1.0])
        starts = [q0 if q0 is not None else self.q_home]
        if q0 is not None:
            starts.append(self.q_home)  # a warm start that fails: from the rest pose next
        best = (starts[0], math.inf)
        rng = None
        for attempt in range(restarts + 1):
            if attempt >= len(starts):
                # restarts drawn afresh per call: a solve does not depend on the solves before
                rng = rng or np.random.default_rng(self.seed)
                starts.append(rng.uniform(self.lo, self.hi))
            q = np.minimum(np.maximum(np.array(starts[attempt], float), self.lo), self.hi)
            A, e = np.empty((6, self.model.nq)), np.empty(6)
            # secondary task in the null space: keep the carriage under the target
            carriage = min(max(target[0], self.lo[0]), self.hi[0])
            for _ in range(iters):
                # the pose alone first: most solves from a warm start end at the first or
                # second check, and the Jacobian costs more than the pose
                pin.forwardKinematics(self.model, self.data, q)
                pin.updateFramePlacement(self.model, self.data, self.fid)
                placement = self.data.oMf[self.fid]
                ep = placement.translation - target
                z = placement.rotation[:, 2]
                ez = z - down
                err = math.sqrt(ep @ ep)
                if err < tol and ez @ ez < 0.05 ** 2:
                    if self.elbow_clearance(q, posed=True) >= ELBOW_MARGIN:
                        return q, True, err
                    break  # reached on the elbow-down branch: the next start
                pin.computeJointJacobians(self.model, self.data, q)
                J = pin.getFrameJacobian(self.model, self.data, self.fid,
                                         pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
                w = J[3:]  # how the tool's z axis turns: d z = w x z, rows of -skew(z) w
                A[:3] = J[:3]
                A[3] = 0.3 * (w[1] * z[2] - w[2] * z[1])
                A[4] = 0.3 * (w[2] * z[0] - w[0] * z[2])
                A[5] = 0.3 * (w[0] * z[1] - w[1] * z[0])
                A *= self.active
                e[:3], e[3:] = ep, 0.3 * ez
                null = np.zeros(self.model.nq)
                null[0] = 0.5 * (q[0] - carriage)
                # dq = P e + (I - P A) z with P = A^T (A A^T + D)^-1, as one 6x6 solve
                dq = null + A.T @ np.linalg.solve(A @ A.T + self._damping, e - A @ null)
                q = np.minimum(np.maximum(q - dq, self.lo), self.hi)
            if err < best[1]:
                best = (q, err)
        return best[0], False, best[1]


_PER_THREAD = threading.local()


def ik_for(arm: ArmSpec) -> IK:
    """The IK of ``arm``, built once per thread (Pinocchio's Data is scratch space that two
    threads must not share)."""
    cache = _PER_THREAD.__dict__.setdefault("ik", {})
    if arm not in cache:
        cache[arm] = IK(arm)
    return cache[arm]
