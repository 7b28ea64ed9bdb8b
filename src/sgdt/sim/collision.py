"""Collision checking of arm configurations before they run: Pinocchio's collision module (coal).

Each arm's collision geometry comes from the same URDF as its kinematics and its PyBullet body
(``pin.buildGeomFromUrdf``); the fixtures (table, board, bin and its walls) and the items are
coal primitives at their current poses. A query takes both arms' joint configurations and
returns the pairs closer than a margin: arm against the other arm, against a fixture, and
against an item that the arm does not hold. Bounding spheres prune the pairs before coal's
narrow phase, so a query over a handful of waypoints stays well under a millisecond.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sgdt.sim.robots import ArmSpec, urdf_path


@dataclass(frozen=True)
class Hit:
    kind: str  # arm-arm, arm-fixture or arm-item
    arm: str
    link: str
    other: str  # the other arm's "name.link", a fixture or an item


class _ArmGeometry:
    def __init__(self, spec: ArmSpec):
        import coal
        import pinocchio as pin

        self.pin, self.spec = pin, spec
        path = str(urdf_path(spec.kind, spec.rail))
        self.model = pin.buildModelFromUrdf(path)
        self.data = self.model.createData()
        self.geom = pin.buildGeomFromUrdf(self.model, path, pin.GeometryType.COLLISION)
        self.gdata = pin.GeometryData(self.geom)
        self.objects = list(self.geom.geometryObjects)
        self.links = [o.name.rsplit("_", 1)[0] for o in self.objects]
        self.hand = np.array([link in HAND_LINKS for link in self.links])  # (G,)
        self.shapes = [o.geometry for o in self.objects]
        for shape in self.shapes:
            shape.computeLocalAABB()
        self.centers = np.array([np.array(s.aabb_center) for s in self.shapes])  # (G, 3) local
        self.radii = np.array([float(s.aabb_radius) for s in self.shapes])  # (G,)
        c, s = np.cos(spec.yaw), np.sin(spec.yaw)
        self.R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
        self.p0 = np.array(spec.base, float)
        self.coal = coal
        self._recent: dict[bytes, _Placed] = {}

    def place(self, q: np.ndarray) -> "_Placed":
        """Where every geometry is at ``q`` (world frame); the last few are remembered, as an
        idle arm's configuration repeats step after step."""
        key = np.asarray(q, float).tobytes()
        placed = self._recent.get(key)
        if placed is None:
            self.pin.updateGeometryPlacements(self.model, self.data, self.geom, self.gdata, q)
            frames = np.array([m.homogeneous for m in self.gdata.oMg])  # (G, 4, 4)
            rots = self.R @ frames[:, :3, :3]  # (G, 3, 3)
            pos = frames[:, :3, 3] @ self.R.T + self.p0
            placed = _Placed(rots, pos, (rots @ self.centers[:, :, None])[:, :, 0] + pos)
            if len(self._recent) > 8:
                self._recent.pop(next(iter(self._recent)))
            self._recent[key] = placed
        return placed

    def tf(self, placed: "_Placed", g: int):
        return self.coal.Transform3s(placed.rots[g], placed.pos[g])


@dataclass
class _Placed:
    rots: np.ndarray  # (G, 3, 3) world rotation of each geometry
    pos: np.ndarray  # (G, 3) world position of each geometry's frame
    centers: np.ndarray  # (G, 3) world centre of each bounding sphere


class CollisionWorld:
    """One scene's arms and fixtures, ready for :meth:`check`."""

    def __init__(self, arms: tuple[ArmSpec, ...], fixtures: dict[str, tuple]):
        """``fixtures``: name -> (centre, half extents) of axis-aligned boxes in the world."""
        import coal

        self.coal = coal
        self.arms = {a.name: _ArmGeometry(a) for a in arms}
        self.fixtures = []
        for name, (center, half) in fixtures.items():
            center, half = np.asarray(center, float), np.asarray(half, float)
            self.fixtures.append((name, coal.Box(*(2 * half)),
                                  coal.Transform3s(np.eye(3), center)))
        self.fixture_centers = np.array([c for c, _ in fixtures.values()], float)  # (F, 3)
        self.fixture_halves = np.array([h for _, h in fixtures.values()], float)  # (F, 3)
        self.request = coal.CollisionRequest()

    def _near_fixtures(self, centers: np.ndarray, radii: np.ndarray) -> np.ndarray:
        """Which spheres (centres (..., 3), radii (...)) meet which fixture boxes: (..., F)."""
        gap = np.maximum(np.abs(centers[..., None, :] - self.fixture_centers)
                         - self.fixture_halves, 0.0)  # (..., F, 3)
        return (gap ** 2).sum(-1) <= radii[..., None] ** 2

    def _densify(self, poses: list[dict], placed: list[dict], hands: list[dict] | None,
                 resolution: float, items: dict[str, tuple] | None, skip: dict[str, set] | None,
                 margin: float, prune: bool = True) -> tuple[list, list, list | None]:
        """``poses`` (with their placements and hands) and the configurations in between that
        :meth:`check_path`'s ``resolution`` asks for. A segment gets them only for the
        geometries that move and whose swept sphere (around the chord of their centre, with a
        quarter more for the arc) meets a fixture, an item or the other arm's swept spheres:
        in free space an action costs no more than its waypoints."""
        names = list(poses[0])
        out_poses, out_placed = [poses[0]], [placed[0]]
        out_hands = [hands[0]] if hands else None
        loose = {}  # arm -> (item names, centres (I, 3), radii (I,)): what it is checked against
        for n in names:
            ignored = (skip or {}).get(n, set())
            names_i = [name for name in (items or {}) if name not in ignored]
            loose[n] = (names_i, np.array([items[i][2] for i in names_i]).reshape(-1, 3),
                        np.array([items[i][1] for i in names_i]))
        for k in range(1, len(poses)):
            a, b = poses[k - 1], poses[k]
            swept = {}
            for n in names:
                if np.array_equal(a[n], b[n]):  # an arm holding still sweeps nothing
                    here = placed[k][n]
                    swept[n] = (here.centers, self.arms[n].radii + margin,
                                np.zeros(len(here.centers)))
                else:
                    swept[n] = _swept(placed[k - 1][n], placed[k][n], self.arms[n].radii + margin)
            shift = 0.0
            for n in names:
                mid, radius, moved = swept[n]
                g = np.flatnonzero(moved > 0.25 * resolution)  # the geometries that move
                if not len(g):
                    continue
                if not prune:
                    shift = max(shift, float(moved.max()))
                    continue
                mid, radius, moved = mid[g], radius[g], moved[g]
                near_f = self._near_fixtures(mid, radius)  # (R, F)
                if near_f.any():
                    # a geometry sliding along x or y without turning (a carriage on its
                    # rail) keeps its distance to a box that spans the slide: the ends decide
                    d = (placed[k][n].centers - placed[k - 1][n].centers)[g]  # (R, 3)
                    along = np.abs(d) > 1e-9
                    slides = (along.sum(1) <= 1) & ~along[:, 2] & (
                        moved - np.abs(d).sum(1) < 1e-6)
                    extent = np.abs(mid[:, None, :2] - self.fixture_centers[None, :, :2]) \
                        + (np.abs(d[:, :2]) / 2 + (self.arms[n].radii[g] + margin)[:, None]
                           )[:, None]
                    spans = ((extent <= self.fixture_halves[None, :, :2])  # (R, F)
                             | ~along[:, None, :2]).all(-1)
                    near_f &= ~(slides[:, None] & spans)
                near = near_f.any(1)  # (R,)
                names_i, where, item_r = loose[n]
                if len(names_i):
                    meets = ((mid[:, None] - where[None]) ** 2).sum(-1) \
                        <= (radius[:, None] + item_r[None]) ** 2  # (R, I)
                    if hands and meets.any():
                        # the hand may touch the item it picks or is leaving: no need to
                        # look closer there
                        allowed = hands[k - 1].get(n, set()) | hands[k].get(n, set())
                        meets &= ~(self.arms[n].hand[g][:, None]
                                   & np.array([i in allowed for i in names_i])[None])
                    near |= meets.any(1)
                for o in names:
                    if o != n:
                        o_mid, o_radius, _ = swept[o]
                        d2 = ((mid[:, None] - o_mid[None]) ** 2).sum(-1)  # (R, H)
                        near |= (d2 <= (radius[:, None] + o_radius[None]) ** 2).any(1)
                if near.any():
                    shift = max(shift, float(moved[near].max()))
            steps = int(np.ceil(shift / resolution))
            for j in range(1, steps):
                t = j / steps
                pose = {n: a[n] + t * (b[n] - a[n]) for n in a}
                out_poses.append(pose)
                out_placed.append({n: self.arms[n].place(q) for n, q in pose.items()})
                if hands:
                    out_hands.append({n: hands[k - 1].get(n, set()) | hands[k].get(n, set())
                                      for n in {*hands[k - 1], *hands[k]}})
            out_poses.append(b)
            out_placed.append(placed[k])
            if hands:
                out_hands.append(hands[k])
        return out_poses, out_placed, out_hands

    @staticmethod
    def item_shape(shape: tuple):
        """The coal shape of an item of :data:`sgdt.sim.layout.SHAPES`."""
        import coal

        if shape[0] == "sphere":
            return coal.Sphere(shape[1])
        if shape[0] == "cylinder":
            return coal.Cylinder(shape[1], 2 * shape[2])
        return coal.Box(*(2 * np.asarray(shape, float)))

    def check(self, configs: dict[str, np.ndarray], items: dict[str, tuple] | None = None,
              skip: dict[str, set] | None = None, hand: dict[str, set] | None = None,
              margin: float = 0.0) -> list[Hit]:
        """Pairs within ``margin`` (m) at the joint configurations ``configs`` (arm -> q).

        ``items``: name -> (coal shape, bounding radius, position, quaternion x y z w);
        ``skip``: arm -> items it is not checked against at all (the one it holds);
        ``hand``: arm -> items its hand may touch (the one it picks, or is leaving).
        """
        return self.check_path([configs], items, skip, [hand or {}], margin)[1]

    def check_path(self, poses: list[dict[str, np.ndarray]], items: dict[str, tuple] | None = None,
                   skip: dict[str, set] | None = None, hands: list[dict[str, set]] | None = None,
                   margin: float = 0.0, resolution: float = 0.0, check_first: bool = True,
                   prune: bool = True) -> tuple[int | None, list[Hit]]:
        """(index, hits) of the first pose checked (each arm -> q) with any pair within
        ``margin``, or (None, []); ``hands[k]`` is :meth:`check`'s ``hand`` for ``poses[k]``.

        ``resolution`` > 0: the joint path through ``poses`` is checked, not only its poses:
        between two consecutive ones, evenly interpolated configurations are added until no
        geometry moves more than ``resolution`` (m) from one to the next (its centre's shift
        plus its bounding radius times its rotation angle, a bound on any of its points' shift
        for a straight move), with the hands of both ends allowed. ``check_first=False``: the
        first pose is where the arms are now; only the path from it is checked. ``prune``:
        leave out the configurations in between where the swept spheres show nothing near
        (``False`` checks every moving segment, for tests).

        The bounding spheres of every pose are tested in one pass; coal's narrow phase then
        runs, pose by pose, only on the pairs whose spheres meet."""
        coal = self.coal
        self.request.security_margin = margin
        names = list(poses[0])
        placed = [{n: self.arms[n].place(pose[n]) for n in names} for pose in poses]
        if resolution > 0:
            poses, placed, hands = self._densify(poses, placed, hands, resolution, items, skip,
                                                 margin, prune)
        if not check_first:
            poses, placed, hands = poses[1:], placed[1:], hands[1:] if hands else hands
            if not poses:
                return None, []
        centers = {n: np.stack([pl[n].centers for pl in placed]) for n in names}  # (W, G, 3)
        radii = {n: self.arms[n].radii + margin for n in names}
        near_fixture, near_arm, near_item = {}, {}, {}
        for i, name in enumerate(names):
            at, r = centers[name], radii[name]
            near_fixture[name] = self._near_fixtures(at, np.broadcast_to(r, at.shape[:-1]))
            for other in names[i + 1:]:
                d2 = ((at[:, :, None] - centers[other][:, None]) ** 2).sum(-1)  # (W, G, H)
                near_arm[name, other] = d2 <= (r[:, None] + radii[other][None]) ** 2
            ignored = (skip or {}).get(name, set())
            names_i = [n for n in (items or {}) if n not in ignored]
            if names_i:
                where = np.array([items[n][2] for n in names_i])  # (I, 3)
                reach = r[:, None] + np.array([items[n][1] for n in names_i])[None]  # (G, I)
                close = ((at[:, :, None] - where[None, None]) ** 2).sum(-1) <= reach[None] ** 2
                near_item[name] = (names_i, close)  # close: (W, G, I)
        for w, here in enumerate(placed):
            if not (any(m[w].any() for m in near_fixture.values())
                    or any(m[w].any() for m in near_arm.values())
                    or any(m[1][w].any() for m in near_item.values())):
                continue
            hand = hands[w] if hands else {}
            hits: list[Hit] = []
            for i, name in enumerate(names):
                arm, mine = self.arms[name], here[name]
                for g, f in zip(*np.nonzero(near_fixture[name][w])):
                    fname, box, tf = self.fixtures[f]
                    if coal.collide(arm.shapes[g], arm.tf(mine, g), box, tf, self.request,
                                    coal.CollisionResult()):
                        hits.append(Hit("arm-fixture", name, arm.links[g], fname))
                for other in names[i + 1:]:
                    o_arm, there = self.arms[other], here[other]
                    for g, h in zip(*np.nonzero(near_arm[name, other][w])):
                        if coal.collide(arm.shapes[g], arm.tf(mine, g), o_arm.shapes[h],
                                        o_arm.tf(there, h), self.request, coal.CollisionResult()):
                            hits.append(Hit("arm-arm", name, arm.links[g],
                                            f"{other}.{o_arm.links[h]}"))
                if name not in near_item:
                    continue
                names_i, close = near_item[name]
                close = close[w]
                allowed = hand.get(name, set())
                for j in np.flatnonzero(close.any(0)):
                    item = names_i[j]
                    shape, _, pos, (qx, qy, qz, qw) = items[item]
                    tf = coal.Transform3s(coal.Quaternion(qw, qx, qy, qz), pos)
                    for g in np.flatnonzero(close[:, j]):
                        if item in allowed and arm.links[g] in HAND_LINKS:
                            continue
                        if coal.collide(arm.shapes[g], arm.tf(mine, g), shape, tf, self.request,
                                        coal.CollisionResult()):
                            hits.append(Hit("arm-item", name, arm.links[g], item))
            if hits:
                return w, hits
        return None, []


def _swept(a: "_Placed", b: "_Placed", radii: np.ndarray) -> tuple[np.ndarray, ...]:
    """Each geometry's move from placement ``a`` to ``b``: (centre of its swept sphere (G, 3),
    that sphere's radius (G,), its shift (G,)): the shift is its centre's plus its bounding
    radius times the angle it turns through, a bound on any of its points' for a straight move."""
    chord = np.linalg.norm(b.centers - a.centers, axis=1)  # (G,)
    cos = (np.einsum("gij,gij->g", a.rots, b.rots) - 1.0) / 2.0  # trace(Ra^T Rb) = 1 + 2 cos
    turn = radii * np.arccos(np.clip(cos, -1.0, 1.0))
    return (a.centers + b.centers) / 2, radii + turn + 0.75 * chord, chord + turn


HAND_LINKS = {"sgdt_tool", "panda_hand", "panda_leftfinger", "panda_rightfinger",
              "panda_grasptarget"}
