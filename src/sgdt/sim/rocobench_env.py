"""The env's view of a RoCoBench scene: ``CollabEnv(..., sim="rocobench")``.

:class:`RoCoEnvScene` gives :class:`~sgdt.sim.env.CollabEnv` what it asks of sgdt's PyBullet
scene, on RoCoBench's MuJoCo scene (:class:`~sgdt.sim.rocobench.RoCoScene`, laid out as RoCo
lays it out): an action's tool targets become joint targets of the arms' servos (MuJoCo's own
Jacobians, :func:`~sgdt.sim.rocobench_expert.solve_turned`, with a held item kept upright), a
control step is 0.1 s of MuJoCo's physics (50 steps of 2 ms) with every arm's servos driving,
a grasp is RoCo's weld, and an episode is judged by RoCo's own check
(:func:`~sgdt.sim.rocobench_expert.success`). Collisions are MuJoCo's contacts, looked at every
10 ms as the RoCoBench expert counts them (:class:`~sgdt.sim.rocobench_expert._Collisions`),
recorded as the PyBullet scene records its own (:class:`~sgdt.sim.contacts.Contacts`).

What h(.) reads here is the scene's own geometry (:class:`~sgdt.sim.encoder.Geometry`): the
grasp points of RoCo's weld bodies, the panels' surfaces, the items' heights, and the arms'
rest poses over their own sides (RoCo's arms stand elsewhere than sgdt's PyBullet ones).

Not here yet (refused by the env with a message): grocery packing (cube sorting and sandwich
making run), the closed loop's perception and disturbances, pose noise and the other
robustness options, and the coal collision rule (its models are the PyBullet arms').
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from sgdt.errors import InputError
from sgdt.sim.backend import EnvSim
from sgdt.sim.contacts import Contacts, leaving
from sgdt.sim.encoder import Geometry
from sgdt.sim.rocobench import RoCoScene
from sgdt.sim.rocobench_expert import (GRASP_GAP, HOME, OPEN, SHARED_OFFSET, _Collisions,
                                       lay_out, nearest_turns, on_panel, solve_turned)
from sgdt.symbolic.problems import TaskSpec

@dataclass(frozen=True)
class Tuning:
    """How the env drives one task on RoCoBench's scene, where it differs from task to task
    (each value found on validation or training seeds; why, in each field's note)."""

    hover: float
    """The height the scripted waypoint expert crosses at (m, world z: the table's surface is
    at 0.15): in sorting a carried cube's bottom clears the tallest cube standing on a panel
    with some 5 cm; in sandwich making a carried food clears the foods waiting on the table
    (the expert also crosses 5 cm above every point under way: over a tall stack, higher)."""
    descend_within: float = 0.10
    """m: how far off its point in xy the scripted expert's tool still goes down onto it (the
    servos move in joint space: a step down bows the tool's path sideways by a few
    centimetres, where sgdt's kinematic arms go straight). Closer over a food: the humanoid's
    fingers, coming down 12 cm off, flipped a bread slice off the table."""
    approach: float = 0.0
    """m over its point where the scripted expert's tool stops before it comes down to grasp
    (RoCo's own expert comes down from 8 cm over an item,
    :data:`~sgdt.sim.rocobench_expert.LIFT`): in one move down from the crossing height the
    humanoid's servos bowed its hand 6 cm aside, and its fingers flung the food off the
    table."""
    grasp_gap: float = GRASP_GAP
    """m between the tool and an item's top when the weld is switched on (the weld pulls the
    item up the rest of the way): for the foods 3 cm, since at 1.5 cm the back of the
    humanoid's hand, reaching over from its side, brushed the food waiting behind the one it
    picked."""
    clearance: float | None = None
    """m: a PICK's grip turn is the one nearest the grip's present turn whose arm, posed at the
    grasp point by IK, keeps this far from every other item (else the turn that keeps the
    farthest; None: the nearest turn): the humanoid's hand turned the nearest way lay 2 cm
    from the bread slice behind the food it picked, and the servos' few centimetres of error
    closed the gap."""
    keep_grasp_yaw: bool = False
    """Whether a grip keeps its held item's yaw as it was when grasped: read from the item as
    it turns in the hand, a soft weld's small twist fed back into the wrist's turn and spun a
    bread slice round and round. (Sorting keeps reading it: with the grasped yaw, 9 of its 10
    validation layouts of any placement sorted, against 10.)"""
    over: float | None = None
    """m: an item hangs over what it is put on when its centre is this close to that one's in
    xy (a stalled arm lets go there); None: the panel nearest its centre (sorting)."""


TUNING = {"sort": Tuning(hover=0.42),
          "sandwich": Tuning(hover=0.36, descend_within=0.05, approach=0.08, grasp_gap=0.03,
                             clearance=0.05, keep_grasp_yaw=True, over=0.03)}
"""Each task the env runs on RoCoBench's scene, and how."""
TASKS = tuple(TUNING)
"""The tasks the env runs on RoCoBench's scene so far."""
REACHED = 0.01  # m: a target IK brings the tool this close to counts as reachable
HELD_MARGIN = 0.03
"""m added to a held item's measured hang below the tool: a weld is a soft constraint, and a
carried item sags and swings (where it comes to rest on its target sooner, the PUT completes
there: CollabEnv._at_point)."""
STALL_STEPS, STALL_MOVE = 8, 0.005  # an arm moved < 5 mm in 8 control steps has stalled
SETTLE = 2  # MuJoCo's 2 ms steps per one of PyBullet's 1/240 s substeps, for settle(n)


def check_task(task: str) -> None:
    """Refuse a task the env does not run on RoCoBench yet."""
    if task not in TASKS:
        raise InputError(f"the env runs {', '.join(TASKS)} on RoCoBench's scene so far, not "
                         f"{task} (issue 31); the scripted expert runs every task there: "
                         f"'sgdt simulate {task} --sim rocobench'")


def rest_poses(task: str) -> np.ndarray:
    """The arms' rest poses (tool xyz each) over their own sides, in the domain's arm order."""
    from sgdt.sim.encoder import arm_names

    return np.array([HOME[task][r] for r in arm_names(task)], float)


def rules_path(task: str):
    """The constraint rules of ``task`` on RoCoBench's scene (RoCo's arms and table)."""
    from sgdt.data import data_dir

    return data_dir("rules") / "rocobench" / f"{task}.toml"


class RoCoSim(EnvSim):
    """What the env asks of RoCoBench's scene beyond the scene object: servo-driven arms that
    take 24-48 control steps a subgoal on validation layouts (h 60), a bowed path down
    (:class:`Tuning`), RoCo's own arms' rest poses and rules, MuJoCo's contacts for
    the collisions, and cubes that settle where the physics leaves them."""

    name, h, descend_within, coal_collisions, settling = \
        "rocobench", 60, Tuning.descend_within, False, True

    def check(self, task: str, *, disturb: bool, robustness: bool, gui: bool,
              parallel: bool, monitor: bool = False) -> None:
        check_task(task)
        if disturb or robustness or gui or parallel:
            raise InputError("on RoCoBench's scene the env runs one step at a time, without "
                             "disturbances, robustness options and the GUI for now (issue 31)")
        if monitor:
            raise InputError("on RoCoBench's scene the closed loop cannot read the scene yet "
                             "(its perception reads sgdt's PyBullet scene; issue 31): run open "
                             "loop (monitor=False, --open-loop)")

    def assets(self, given: str | None) -> str | None:
        """The RoCo checkout: ``given``, else ``$SGDT_ROCOBENCH`` (a ResourceError when
        neither is one)."""
        from sgdt.sim.rocobench import rocobench_dir

        return str(rocobench_dir(given))

    def rest(self, task: str) -> np.ndarray:
        return rest_poses(task)

    def hover(self, task: str) -> float:
        return TUNING[task].hover

    def descend(self, task: str) -> float:
        return TUNING[task].descend_within

    def approach(self, task: str) -> float:
        return TUNING[task].approach

    def rules(self, task: str):
        return rules_path(task)

    def scene(self, spec, *, gui: bool, seed: int, rocobench=None):
        scene = RoCoEnvScene(spec, rocobench)
        return scene, scene.geometry()  # h(.) reads RoCo's own scene

    def report(self, scene) -> dict:
        return {"physics_seconds": round(scene.physics_seconds, 3)}


_HELD: dict[tuple, dict] = {}


def held_offsets(scene: RoCoScene, items) -> dict[tuple[str, str], float]:
    """How far each item's bottom hangs below each arm's tool once RoCo's weld holds it, by
    (item, arm), with :data:`HELD_MARGIN`: measured once per scene file
    (:meth:`~sgdt.sim.rocobench.RoCoScene.hang_when_held`)."""
    key = (scene.model.nbody, scene.spec_task, tuple(items))
    if key not in _HELD:
        _HELD[key] = {(item, robot): scene.hang_when_held(robot, item) + HELD_MARGIN
                      for robot in scene.arms for item in items}
    return _HELD[key]


class RoCoEnvScene:
    """One episode's RoCoBench scene, as the env drives it."""

    def __init__(self, spec: TaskSpec, rocobench: str | os.PathLike | None = None):
        check_task(spec.task)
        self.spec, self.tuning = spec, TUNING[spec.task]
        self.roco = RoCoScene(spec.task, rocobench)
        lay_out(self.roco, spec)
        self.arms = self.roco.arms
        self.contacts = Contacts()
        self.picking: dict[str, str] = {}  # arm -> the item its hand may touch (its PICK)
        # arm -> (the item it let go of, where its tool was then), while the hand leaves it
        self.released: dict[str, tuple[str, np.ndarray]] = {}
        self._collisions = _Collisions(self.roco, spec.positions)
        self._places = self.places()
        self.physics_seconds = 0.0  # of MuJoCo's mj_step itself, this episode
        self._trail: dict[str, list[np.ndarray]] = {}
        self._grasped_yaw: dict[str, float] = {}  # arm -> its item's yaw when grasped
        self._turns: dict[str, tuple[str, tuple[float, ...]]] = {}  # arm -> (item, PICK turns)

    # -- what h(.) reads -----------------------------------------------------------------
    def geometry(self) -> Geometry:
        """The scene's grasp points, place surfaces, item heights and rest poses now."""
        r = self.roco
        tops = {n: self.grasp_point(n) for n in self.spec.objects}
        heights = {n: float(tops[n][2] - (r.position(n)[2] - r.extent(n)[0]))
                   for n in self.spec.objects}
        places = self._places
        by_arm = {(panel, robot): places[panel] + (dx, dy, 0.0)
                  for (panel, robot), (dx, dy) in SHARED_OFFSET.items() if panel in places}
        return Geometry.of(tops, places, heights, rest_poses(self.spec.task), by_arm,
                           held_offsets(self.roco, self.spec.objects))

    def put_point(self, sg) -> np.ndarray | None:
        """Where the tool puts ``sg``'s food down now, as h(.) encodes a PUT (what it goes on,
        plus how far the food hangs below the tool, plus the release gap), from the stack as
        it stands rather than as the plan predicted it, with the tool aimed so that the held
        food's centre (a weld holds it off the tool's point) comes over what it goes on, as
        RoCo's own expert aims; None where the plan's point stands (sorting: the panels)."""
        from sgdt.sim.encoder import RELEASE_GAP

        if self.spec.task != "sandwich":
            return None
        r, robot = self.roco, sg.robot
        # what it goes on: the board's top face, or the food's below (its top face, not the
        # grasp point over it that h(.)'s plan-time prediction chains: 3 cm lower)
        base = self._places[sg.target] if sg.target in self._places \
            else self.roco.top(sg.target)
        below = held_offsets(r, self.spec.objects)[(sg.obj, robot)]
        off = r.position(sg.obj)[:2] - r.tool(robot)[:2] if r.holding(robot) == sg.obj \
            else np.zeros(2)
        return np.array([base[0] - off[0], base[1] - off[1], base[2] + below + RELEASE_GAP])

    def places(self) -> dict[str, np.ndarray]:
        """Where a PUT may set an item down that is not an item: in sandwich making the
        cutting board's top face at its centre; in sorting a coloured panel's top, else the
        table's surface at the panel's middle (on a shared panel each arm puts it aside, where
        RoCo's ``get_target_pos`` does: :data:`~sgdt.sim.rocobench_expert.SHARED_OFFSET`)."""
        r = self.roco
        if self.spec.task == "sandwich":
            return {"cutting_board": r.top("cutting_board")}
        from sgdt.tasks.sort.symbolic import PANEL_XY

        out = {}
        # the table's surface: the top of its collision box (RoCo's table_top site lies 5 cm
        # below it, inside the table)
        box = r.mj.mj_name2id(r.model, r.mj.mjtObj.mjOBJ_GEOM, "table_collision")
        table = float(r.data.geom_xpos[box][2] + r.model.geom_size[box][2])
        for panel, (x, y) in PANEL_XY.items():
            z = r.position(panel)[2] + r.extent(panel)[1] if r.has_body(panel) else table
            out[panel] = np.array([x, y, z])
        return out

    def grasp_point(self, item: str) -> np.ndarray:
        """Where the tool grasps ``item``: :attr:`Tuning.grasp_gap` above the body RoCo's weld
        holds it by (the weld pulls it up the rest of the way, as in RoCo's own expert; lower, a
        gripper's fingers meet the table beside a small cube)."""
        return self.roco.top(item) + (0.0, 0.0, self.tuning.grasp_gap)

    # -- the backend's operations -----------------------------------------------------------
    def position(self, name: str) -> np.ndarray:
        return self.roco.position(name)

    def top(self, name: str) -> np.ndarray:
        """An item's top (the body RoCo's weld holds it by), or a place's surface point."""
        if name in self._places:
            return self._places[name].copy()
        return self.roco.top(name)

    def tool(self, robot: str) -> np.ndarray:
        return self.roco.tool(robot)

    def touching(self, a: str, b: str) -> bool:
        return self.roco.touching(a, b)

    def holding(self, robot: str) -> str | None:
        return self.roco.holding(robot)

    def _yaw(self, robot: str) -> float:
        """The turn a grip keeps: a held item's as it is (with :attr:`Tuning.keep_grasp_yaw`,
        as it was when grasped); for a PICK, its item's (so the weld does not twist it); else
        the grip's own."""
        if self.roco.holding(robot) is not None and robot in self._grasped_yaw:
            return self._grasped_yaw[robot]
        item = self.roco.holding(robot) or self.picking.get(robot)
        if item is not None:
            return self.roco.yaw(self.roco.weld_body(item))
        return self.roco.grip_yaw(robot)

    def solve(self, robot: str, target) -> tuple[list[np.ndarray], bool]:
        """([the servos' joint targets], whether they bring the tool within REACHED of
        ``target``), as the PyBullet scene's IK answers. IK starts from the keyframe's
        posture, so that a target gives the same joints wherever the arm is now (from the
        present joints the servos chased a moving solution); but for an arm without a pull
        to that posture (the humanoid) from its present joints: from the keyframe its
        solutions for two targets a few centimetres apart lay far apart in joint space, and
        the hand swung through the food it came down to."""
        starts = (True, False) if self.roco.arms[robot].posture else (False, True)
        item = self.picking.get(robot)
        turns = self._pick_turns(robot, item, starts[0]) if item is not None \
            and self.tuning.clearance is not None and self.roco.holding(robot) is None else None
        joints, left = solve_turned(self.roco, robot, target, self._yaw(robot), starts=starts,
                                    turns=turns)
        return [joints], left <= REACHED

    def _pick_turns(self, robot: str, item: str, from_rest: bool) -> tuple[float, ...]:
        """The grip turns (from ``item``'s yaw) ``robot``'s PICK of ``item`` tries, in order:
        first the one nearest the grip's present turn among those whose arm, posed by IK at
        the grasp point, keeps :attr:`Tuning.clearance` from every other item (else the one that
        keeps the farthest), then the rest nearest first. Chosen once per PICK."""
        if self._turns.get(robot, (None,))[0] == item:
            return self._turns[robot][1]
        r = self.roco
        yaw = r.yaw(r.weld_body(item))
        order = nearest_turns(r, robot, yaw)
        reached = []
        for turn in order:
            joints, left = r.solve(robot, self.grasp_point(item), yaw=yaw + turn,
                                   from_rest=from_rest)
            if left < 0.005:
                reached.append((turn, self._clearance(robot, joints, item)))
        clear = [t for t, c in reached if c >= self.tuning.clearance]
        first = clear[0] if clear else max(reached, key=lambda tc: tc[1])[0] if reached \
            else order[0]
        turns = (first, *(t for t in order if t != first))
        self._turns[robot] = (item, turns)
        return turns

    def _clearance(self, robot: str, joints: np.ndarray, item: str) -> float:
        """The least distance (m, up to 0.2) between ``robot``'s links posed at ``joints`` and
        every item of the episode but ``item``, on a scratch copy of the state."""
        r = self.roco
        mj, m = r.mj, r.model
        scratch = mj.MjData(m)
        scratch.qpos[:] = r.data.qpos
        scratch.qpos[r._index[robot].qpos] = joints  # noqa: SLF001
        mj.mj_kinematics(m, scratch)
        own = {b for b, arm in self._collisions.owner.items() if arm == robot}
        others = {r.body_id(n) for n in self.spec.objects if n != item}
        arm_geoms = [g for g in range(m.ngeom) if int(m.geom_bodyid[g]) in own]
        item_geoms = [g for g in range(m.ngeom) if int(m.geom_bodyid[g]) in others]
        return min((float(mj.mj_geomDistance(m, scratch, a, b, 0.2, None))
                    for a in arm_geoms for b in item_geoms), default=0.2)

    def drive(self, joints: dict[str, list[np.ndarray]]) -> None:
        """One control step: each arm's servos set to its joint targets, 0.1 s of physics."""
        for robot, path in joints.items():
            self.roco.command(robot, path[-1])
        self.physics_seconds += self.roco.step_arms(list(joints), each=self._look)
        for robot in self.arms:  # the tools' recent positions: has an arm stalled?
            self._trail.setdefault(robot, []).append(self.roco.tool(robot))
            del self._trail[robot][:-STALL_STEPS]
        for robot, (_, at) in list(self.released.items()):
            if not leaving(self.roco.tool(robot) - at):
                del self.released[robot]

    def stalled(self, robot: str) -> bool:
        """Whether ``robot``'s tool has moved less than :data:`STALL_MOVE` over the last
        :data:`STALL_STEPS` control steps."""
        trail = self._trail.get(robot, [])
        return len(trail) == STALL_STEPS and float(np.linalg.norm(trail[-1] - trail[0])) \
            < STALL_MOVE

    def over(self, item: str, place: str) -> bool:
        """Whether ``item`` hangs over ``place``: in sorting the panel nearest its centre; in
        sandwich making its centre within :attr:`Tuning.over` of the board's or the food's
        below."""
        if self.tuning.over is not None:
            return float(np.linalg.norm(self.roco.position(item)[:2]
                                        - self.roco.position(place)[:2])) <= self.tuning.over
        from sgdt.tasks.sort.symbolic import panel_at

        return place in self._places and panel_at(tuple(self.roco.position(item)[:2])) == place

    def resting(self, robot: str) -> bool:
        """Whether the item ``robot`` holds touches something other than that arm (the table,
        a panel, another item): it rests on what it is being put on."""
        item = self.roco.holding(robot)
        if item is None:
            return False
        r = self.roco
        m, d, body = r.model, r.data, r.body_id(item)
        own = {b for b, arm in self._collisions.owner.items() if arm == robot}
        for c in d.contact[:d.ncon]:
            a, b = int(m.geom_bodyid[c.geom1]), int(m.geom_bodyid[c.geom2])
            if body in (a, b) and (b if a == body else a) not in own:
                return True
        return False

    def attach(self, robot: str, item: str) -> None:
        self._turns.pop(robot, None)
        if self.tuning.keep_grasp_yaw:
            self._grasped_yaw[robot] = self.roco.yaw(self.roco.weld_body(item))
        self.roco.attach(robot, item)
        self.picking.pop(robot, None)
        self.released.pop(robot, None)

    def release(self, robot: str, square: bool = False) -> str | None:
        """RoCo's release, and (an arm with a gripper) the arms held still while it opens, as
        RoCo's expert waits :data:`~sgdt.sim.rocobench_expert.OPEN` control steps before it
        lifts: fingers still shut on the item as the tool rises drag it along (seen as a cube
        flung 23 cm off its panel by the Panda's first step away)."""
        item = self.roco.release(robot)
        self._grasped_yaw.pop(robot, None)
        if item is not None:
            self.released[robot] = (item, self.roco.tool(robot))
            if self.roco.arms[robot].gripper is not None:
                self.physics_seconds += self.roco.step_arms(list(self.arms), 50 * OPEN,
                                                            each=self._look)
        return item

    def abandon(self, robot: str, item: str) -> None:
        """The arm gives up the PICK of ``item`` (no grasp was made yet: nothing to undo but
        the grip turn chosen for it)."""
        if self.picking.get(robot) == item:
            del self.picking[robot]
        self._turns.pop(robot, None)

    def _look(self) -> None:
        """Look at the contacts now (every 10 ms): an arm may touch the item it picks, holds
        or has just let go of. Every contact is a collision here; its depth (MuJoCo's
        penetration) is recorded beside it."""
        handling = {r: {i for i in (self.picking.get(r), self.roco.holding(r),
                                    self.released.get(r, (None,))[0]) if i}
                    for r in self.arms}
        for kind, arm, link, other, depth in self._collisions.pairs(handling):
            self.contacts.add(kind, arm, link, other, depth)
        self.contacts.end_substep()

    def settle(self, substeps: int) -> None:
        """Physics without new servo targets, for as long as ``substeps`` of PyBullet's, the
        arms held where their servos are and the contacts looked at as in a control step."""
        self.physics_seconds += self.roco.step_arms(list(self.arms), SETTLE * int(substeps),
                                                    each=self._look)

    def set_pose(self, name: str, xyz, yaw: float = 0.0) -> None:
        self.roco.set_pose(name, xyz, yaw)

    def render(self, width: int = 640, height: int = 480) -> np.ndarray:
        return self.roco.render(width, height)

    def close(self) -> None:
        self.roco.close()

    # -- judging: RoCo's check ------------------------------------------------------------
    def placement_faults(self, spec: TaskSpec) -> list[str]:
        """What keeps the task from done, by RoCo's check (task_sandwich.py: the bottom slice
        on the board and each food touching the next of the recipe; task_sort.py: each cube
        on its target panel)."""
        if spec.task == "sandwich":
            r, order = self.roco, spec.order
            faults = [] if r.touching(order[0], "cutting_board") else [
                f"{order[0]} does not touch cutting_board"]
            return faults + [f"{b} does not touch {a}" for a, b in zip(order, order[1:])
                             if not r.touching(a, b)]
        from sgdt.tasks.sort.symbolic import TARGETS

        return [f"{c} is not on {TARGETS[c]}" for c in spec.order
                if not on_panel(self.roco, c, TARGETS[c])]

    contact_faults = placement_faults  # RoCo's check is its contact check
