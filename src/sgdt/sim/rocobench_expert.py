"""A plan carried out by a scripted expert in RoCoBench's own MuJoCo scene, judged as RoCo
judges it.

The layout is a :class:`~sgdt.symbolic.problems.TaskSpec`'s (the problem generator already
draws RoCo's layouts, in RoCo's world coordinates); each PICK and PUT is carried out as
waypoints of the tool reached through the arm's servos (:meth:`RoCoScene.solve`,
:meth:`RoCoScene.command` and :meth:`RoCoScene.step_arms`), a grasp as RoCo's weld, MuJoCo's
physics for the rest.

Success is RoCo's check (``get_reward_done`` of ``task_sandwich.py``, ``task_pack.py`` and
``task_sort.py``), made once the plan is done: a sandwich when the bottom slice touches the
cutting board and every item touches the next one of the recipe; a packing when every item
touches the bin's inside or lies within 6 cm (RoCo's ``align_threshold``) of the bin's centre;
a sorting when every cube touches its target panel or lies within 10 cm of its middle. A cube
handed over is put on the shared panel where RoCo's ``get_target_pos`` puts it for that arm.
(RoCo also ends a sandwich episode as failed the moment the board touches something before the
bottom slice; the plans here put the bottom slice first.) A collision, looked for every 5
physics steps (10 ms) and counted once per control step (0.1 s) in which it was seen: an arm
touching another arm, the table or sorting's coloured panels (but for the suction
cup, the humanoid's palm and its resting left arm, which RoCo lets touch it), the bin, or an
item other than the one it is handling (RoCo's sorting lets every link touch the table and the
panels; sgdt counts it as in the other tasks).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Generator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sgdt.errors import InputError
from sgdt.sim.rocobench import RoCoScene
from sgdt.symbolic.plan import Plan
from sgdt.symbolic.problems import BIN_SLOTS, TaskSpec

HOME = {"sandwich": {"chad": (0.6, 0.3, 0.4), "dave": (-0.6, 0.8, 0.4)},
        "grocery": {"alice": (0.0, 0.15, 0.45), "bob": (0.0, 0.85, 0.45)},
        "sort": {"alice": (-0.75, 0.85, 0.45), "bob": (0.0, 0.15, 0.5),
                 "chad": (0.75, 0.85, 0.45)}}
"""Where each arm's tool waits, over its own side, between its steps (and goes first)."""
LIFT = 0.08  # m above an item or a target: the approach and the retreat
GRASP_GAP = 0.015  # m between the tool and the item's top when the weld is switched on (it
# pulls the item up the rest of the way, as RoCo's does; lower, the humanoid's hand met the table)
CLEAR = 0.05  # m between a carried item's bottom and the tops of the items it passes over
DROP = 0.015  # m between a held item's bottom and what it is let go over
HOLD = 5  # control steps held still over the target before letting go
OPEN = 12  # control steps a gripper is given to open before the arm lifts
FRAME_EVERY = 8  # control steps between a recorded episode's frames (0.8 s)
TURNS = {"sandwich": (0.0, np.pi / 2, np.pi, -np.pi / 2), "grocery": (0.0, np.pi),
         "sort": (0.0, np.pi / 2, np.pi, -np.pi / 2)}
"""Turns of the grip tried at every waypoint (a flat food lies as well turned by any quarter;
a gripper closes the same way turned by a half), from the item's own yaw."""
ALLOWED_ON_TABLE = ("suction", "rpalm", "lclavicle", "lhumerus", "lradius", "lwrist", "lhand",
                    "lfingers", "lthumb")
"""Arm bodies (by name prefix) that RoCo lets touch the table."""
BIN_REACH = 0.06  # m: RoCo's align_threshold for a packed item (task_pack.py)
BIN_FLOOR = 0.02  # m from the bin's origin up to its floor (its bottom geom's half height)
PANEL_REACH = 0.1  # m: RoCo's align_threshold for a sorted cube (task_sort.py)
ACROSS = 0.15  # m: the longest leg of a cube carried along sorting's line
Moves = Generator[None, None, Any]
"""An arm's motion: each ``next`` sets its servos for one control step (then the physics runs
it); what it returns when done."""
# RoCo's place targets on the shared panels differ by arm (get_target_pos): the Panda puts a
# cube down on panel 3's left and panel 5's right, the UR5es on the other sides
SHARED_OFFSET = {("panel3", "bob"): (-0.12, -0.1), ("panel3", "alice"): (0.12, 0.1),
                 ("panel5", "bob"): (0.12, -0.1), ("panel5", "chad"): (-0.12, 0.1)}


@dataclass
class RoCoEpisode:
    """What an expert episode in RoCoBench's scene did."""

    success: bool
    steps: int  # control steps of 0.1 s (50 physics steps of 2 ms each)
    collisions: dict[str, int] = field(default_factory=dict)  # "a/b" -> steps in contact
    seconds: float = 0.0
    physics_seconds: float = 0.0  # of which mj_step itself
    frames: list = field(default_factory=list)
    failed: str = ""  # the first step whose item did not end where the step puts it, or
    # that moved an item put before it off where it was put (with ``parallel``: the step that
    # ended first after the item was moved, whichever arm moved it)
    together: int = 0  # control steps in which two or more arms moved (``parallel``)
    length: int | None = None  # with ``parallel``: the plan's steps, and the rounds of its
    rounds: int | None = None  # schedule (sgdt.symbolic.schedule)

    def to_dict(self) -> dict:
        out = {"success": self.success, "steps": self.steps, "collisions": self.collisions,
               "seconds": round(self.seconds, 3),
               "physics_seconds": round(self.physics_seconds, 3), "failed": self.failed,
               "together": self.together}
        if self.rounds is not None:
            out.update(length=self.length, rounds=self.rounds)
        return out


def nearest_turns(scene: RoCoScene, robot: str, yaw: float) -> tuple[float, ...]:
    """The grip turns of :data:`TURNS` from ``yaw``, the one nearest the grip's present turn
    first (the least motion of the wrist)."""
    now = scene.grip_yaw(robot)
    return tuple(sorted(TURNS[scene.spec_task],
                        key=lambda t: abs(np.angle(np.exp(1j * (yaw + t - now))))))


def solve_turned(scene: RoCoScene, robot: str, target, yaw: float,
                 starts: tuple[bool, ...] = (False,), turns: tuple[float, ...] | None = None
                 ) -> tuple[np.ndarray, float]:
    """(joint targets, the distance left) for the tool at ``target`` with a held item upright:
    the first grip turn of :data:`TURNS` from ``yaw`` that reaches it, nearest the grip's
    present turn first (the least motion of the wrist; ``turns``: these, in this order), from
    each of ``starts`` in turn (False: the present joints; True: the keyframe's posture, which
    gives the same joints for the same target wherever the arm is now); else, out of reach
    upright, the grip leans (the posture's pull halved) to get there, the best of those."""
    s, target = scene, np.asarray(target, float)
    if turns is None:
        turns = nearest_turns(s, robot, yaw)
    options = []
    for start in starts:
        for turn in turns:
            options.append(s.solve(robot, target, yaw=yaw + turn, from_rest=start))
            if options[-1][1] < 0.005:
                return options[-1]
    posture = s.arms[robot].posture / 2
    options += [s.solve(robot, target, yaw=yaw, turn_weight=0.1, posture=posture),
                s.solve(robot, target, yaw=None, posture=posture)]
    return min(options, key=lambda o: o[1])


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
        z = 0.2 if spec.task == "sandwich" else 0.3 if spec.task == "sort" \
            else float(scene.position(item)[2])
        scene.set_pose(item, (x, y, z), spec.yaw.get(item, 0.0))
    scene.settle(500)


def success(scene: RoCoScene, spec: TaskSpec) -> bool:
    """RoCo's own success check for the spec's recipe or packing."""
    if spec.task == "sandwich":
        return scene.touching(spec.order[0], "cutting_board") and all(
            scene.touching(a, b) for a, b in zip(spec.order, spec.order[1:]))
    if spec.task == "sort":
        from sgdt.tasks.sort.symbolic import TARGETS

        return all(on_panel(scene, cube, TARGETS[cube]) for cube in spec.order)
    return all(packed(scene, item) for item in spec.order)


def on_panel(scene: RoCoScene, cube: str, panel: str) -> bool:
    """Whether ``cube`` lies on ``panel``: for the coloured panels 2, 4, 6, RoCo's check
    (touching it, or within :data:`PANEL_REACH` of its middle); for the unmarked panels 1, 3,
    5, 7 (handovers), that panel being the nearest and the cube within 20 cm of its centre
    (a handover is put down off the centre, at RoCo's place point for the arm)."""
    from sgdt.tasks.sort.symbolic import PANEL_XY, panel_at

    at = scene.position(cube)[:2]
    if scene.has_body(panel):
        return scene.touching(cube, panel) or float(np.linalg.norm(
            at - scene.data.site(f"{panel}_middle").xpos[:2])) <= PANEL_REACH
    return panel_at(tuple(at)) == panel and float(np.linalg.norm(
        at - np.array(PANEL_XY[panel]))) <= 0.2


def packed(scene: RoCoScene, item: str) -> bool:
    """RoCo's check of one grocery item: touching the bin's inside, or within
    :data:`BIN_REACH` of the bin's centre."""
    return scene.touching(item, "bin_inside") or float(np.linalg.norm(
        scene.position(item)[:2] - scene.position("bin")[:2])) <= BIN_REACH


class _Collisions:
    """The contacts counted as collisions, per control step (see the module's docstring)."""

    def __init__(self, scene: RoCoScene, items):
        m = scene.model
        self.scene, self.owner = scene, {}
        roots = {scene.body_id(a.model): a.robot for a in scene.task.arms}
        for body in range(m.nbody):
            b = body
            while b and b not in roots:
                b = int(m.body_parentid[b])
            if b in roots:
                self.owner[body] = roots[b]
        names = {b: m.body(b).name for b in range(m.nbody)}
        self.fixtures = {scene.body_id(n): n for n in ("table", "bin", "bin_inside")
                         if n in names.values()}
        # sorting's coloured panels are part of the table's surface
        self.fixtures.update({scene.body_id(n): "table" for n in ("panel2", "panel4", "panel6")
                              if n in names.values()})
        self.items = {scene.body_id(n): n for n in items}
        self.allowed = {b for b in self.owner if names[b].startswith(ALLOWED_ON_TABLE)}
        self.count: dict[str, int] = {}
        self._now: set[str] = set()  # the pairs seen in contact in this control step
        # each body's arm as a number (-1: none), for picking out the contacts an arm is in
        arms = sorted(set(self.owner.values()))
        self._arm_of = np.full(m.nbody, -1, dtype=np.int64)
        for body, robot in self.owner.items():
            self._arm_of[body] = arms.index(robot)

    def pairs(self, handling: dict):
        """The collisions in the contacts now, each as (kind, arm, its body's name, what it
        touches: the other arm, ``table``, ``bin`` or an item, and how deep the geoms overlap
        in m: MuJoCo's penetration, 0 for a contact within the margin), kinds as
        :class:`sgdt.sim.contacts.Contacts` counts them; ``handling``: arm -> the item it
        picks or holds (or the items: a set), which its links may touch."""
        m, d = self.scene.model, self.scene.data
        if not d.ncon:
            return
        # only a contact between bodies of different arms, or of an arm and something else,
        # can be a collision: the rest (items on the table, an arm's own links) are passed
        # over in one array operation (this looks at the contacts every 10 ms)
        bodies = m.geom_bodyid[d.contact.geom[:d.ncon]]
        arm = self._arm_of[bodies]
        dist = d.contact.dist[:d.ncon]
        for i in np.flatnonzero(arm[:, 0] != arm[:, 1]):
            a, b = int(bodies[i, 0]), int(bodies[i, 1])
            depth = max(0.0, -float(dist[i]))
            ra, rb = self.owner.get(a), self.owner.get(b)
            if ra and rb:
                first, second = sorted(((ra, a), (rb, b)))
                yield "arm-arm", first[0], m.body(first[1]).name, second[0], depth
                continue
            arm_body, other = (a, b) if ra else (b, a)
            robot = ra or rb
            held = handling.get(robot)
            held = held if isinstance(held, (set, frozenset)) else {held}
            if self.fixtures.get(other) == "table" and arm_body not in self.allowed:
                yield "arm-fixture", robot, m.body(arm_body).name, "table", depth
            elif self.fixtures.get(other, "table") != "table":
                yield "arm-fixture", robot, m.body(arm_body).name, "bin", depth
            elif other in self.items and self.items[other] not in held:
                yield "arm-item", robot, m.body(arm_body).name, self.items[other], depth

    def look(self, handling: dict[str, str]) -> None:
        """Look at the contacts now (every 5 physics steps, 10 ms, within a control step);
        ``handling``: arm -> the item it picks or holds."""
        for kind, arm, _, other, _ in self.pairs(handling):
            self._now.add("/".join(sorted((arm, other))) if kind == "arm-arm"
                          else f"{arm}/{other}")

    def end_step(self) -> None:
        """Count the control step for every pair seen in contact at one of its looks."""
        for pair in self._now:
            self.count[pair] = self.count.get(pair, 0) + 1
        self._now = set()


class Expert:
    """Carries out PICK and PUT steps in a RoCo scene, one waypoint after another."""

    def __init__(self, scene: RoCoScene, spec: TaskSpec, record: bool = False,
                 seconds_per_waypoint: float = 6.0):
        self.scene, self.spec, self.record = scene, spec, record
        self.limit = int(seconds_per_waypoint / 0.1)
        self.steps, self.frames, self.physics, self.together = 0, [], 0.0, 0
        self.collisions = _Collisions(scene, spec.positions)
        self.handling: dict[str, str] = {}  # arm -> the item it picks or holds now

    def _item_yaw(self, item: str) -> float:
        """The turn about z of the body RoCo's weld holds ``item`` by (a bread's is its own
        turned by a quarter): the grip keeps it, so the item is not twisted in the hand."""
        return self.scene.yaw(self.scene.weld_body(item))

    def _solve(self, robot: str, target: np.ndarray, yaw: float):
        return solve_turned(self.scene, robot, target, yaw)[0]

    def reach(self, robot: str, target, yaw: float = 0.0, within: float = 0.01,
              limit: int | None = None) -> Moves:
        """Drive the tool to ``target``: each control step sets the arm's servos and yields
        (the physics then runs the step for every arm moving, see :meth:`run`), until the
        tool is within ``within`` of it or out of time; returns the distance left."""
        s, target = self.scene, np.asarray(target, float)
        joints = self._solve(robot, target, yaw)
        for _ in range(limit or self.limit):
            s.command(robot, joints)
            yield
            if np.linalg.norm(s.tool(robot) - target) < within:
                break
        return float(np.linalg.norm(s.tool(robot) - target))

    def home(self, robot: str) -> Moves:
        yield from self.reach(robot, HOME[self.scene.spec_task][robot], yaw=0.0, within=0.03,
                              limit=30)

    def pick(self, robot: str, item: str) -> Moves:
        s = self.scene
        self.handling[robot] = item
        yaw = self._item_yaw(item)
        top = s.top(item)
        yield from self.reach(robot, top + (0.0, 0.0, LIFT), yaw)
        yield from self.reach(robot, top + (0.0, 0.0, GRASP_GAP), yaw)
        s.attach(robot, item)
        yield from self.reach(robot, s.tool(robot) + (0.0, 0.0, LIFT), yaw)

    def put(self, robot: str, item: str, target: str) -> Moves:
        s = self.scene
        yaw = self._item_yaw(item)
        # how far the held item's bottom hangs below the tool
        below_tool = s.tool(robot)[2] - (s.position(item)[2] - s.extent(item)[0])
        if target in BIN_SLOTS:  # into the bin: over the slot, onto the bin's floor
            goal = s.data.site(target).xpos.copy()
            goal[2] = s.position("bin_inside")[2] + BIN_FLOOR
        elif target.startswith("panel"):  # sorting: onto the panel, or the table where it is
            goal = self._panel_goal(robot, target)
        else:  # onto the board or the stack: its top face
            goal = s.top(target)
        low = goal + (0.0, 0.0, DROP + below_tool)
        # high enough that the held item clears the bin's walls and every item standing
        # there already (the back row is reached over the front row's cartons), and in
        # sorting every other cube along the line (a cube carried from panel 7 to panel 5
        # passes over panel 6)
        tops = [s.position(n)[2] + s.extent(n)[1] for n in self.spec.positions
                if n != item and (s.spec_task == "grocery" and packed(s, n)
                                  or s.spec_task == "sort")]
        travel = max(s.tool(robot)[2], low[2] + LIFT, s.data.site(target).xpos[2] + below_tool
                     if target in BIN_SLOTS else 0.0, max(tops, default=0.0) + below_tool
                     + CLEAR)
        # up, across at that height (a tall carton clears the bin's walls), then down; the
        # tool aimed so that the item's centre, which the weld holds off the tool's own
        # point, comes over the goal
        yield from self.reach(robot, (*s.tool(robot)[:2], travel), yaw)
        if s.spec_task == "sort":  # along the line in short legs: the servos move in joint
            # space, and one long move dipped a carried cube into the cubes it passed over
            start, end = s.tool(robot)[:2], goal[:2] - self._held_offset(robot, item)
            legs = int(np.ceil(np.linalg.norm(end - start) / ACROSS))
            for k in range(1, legs):
                yield from self.reach(robot, (*(start + (end - start) * k / legs), travel),
                                      yaw, within=0.03)
        yield from self.reach(robot, (*(goal[:2] - self._held_offset(robot, item)), travel),
                              yaw)
        for _ in range(2):  # the offset measured again where the item hangs over the goal
            yield from self.reach(robot, (*(goal[:2] - self._held_offset(robot, item)),
                                          low[2]), yaw)
        # a swing comes to rest
        yield from self.reach(robot, s.tool(robot), yaw, within=0.0, limit=HOLD)
        s.release(robot)
        if s.arms[robot].gripper:  # the fingers open (the Panda's take a second)
            yield from self.reach(robot, s.tool(robot), yaw, within=0.0, limit=OPEN)
        yield from self.reach(robot, s.tool(robot) + (0.0, 0.0, LIFT), yaw, limit=15)
        # the item comes to rest; then home, leaving it (the hand may still brush it)
        yield from self.reach(robot, s.tool(robot), yaw, within=0.0, limit=4)
        yield from self.home(robot)
        self.handling.pop(robot, None)

    def _panel_goal(self, robot: str, panel: str) -> np.ndarray:
        """Where a cube is put down on ``panel``: the coloured panels' top, the table's surface
        at the others (RoCo's place point, moved aside on a shared panel by arm)."""
        from sgdt.tasks.sort.symbolic import PANEL_XY

        s = self.scene
        if s.has_body(panel):
            goal = s.position(panel)
            goal[2] += s.extent(panel)[1]
            return goal
        dx, dy = SHARED_OFFSET.get((panel, robot), (0.0, 0.0))
        x, y = PANEL_XY[panel]
        return np.array([x + dx, y + dy, float(s.data.site("table_top").xpos[2])])

    def _held_offset(self, robot: str, item: str) -> np.ndarray:
        """Where the held item's centre lies from the tool's point, in xy."""
        return self.scene.position(item)[:2] - self.scene.tool(robot)[:2]

    def _tick(self, robots: list[str]) -> None:
        """One control step of the physics for the arms moving now (their servos set)."""
        self.physics += self.scene.step_arms(robots,
                                             each=lambda: self.collisions.look(self.handling))
        self.steps += 1
        self.together += len(robots) > 1
        self.collisions.end_step()
        if self.record and self.steps % FRAME_EVERY == 0:
            self.frames.append(self.scene.render(320, 240))

    def _execute(self, moves: list[tuple[str, Callable[[], Moves]]],
                 waits_for: list[tuple[int, ...]], started: Callable[[int], None],
                 done: Callable[[int], None]) -> None:
        """Run each arm's moves (robot, a generator's maker) as soon as the moves it waits for
        are done and its arm is free (an arm's moves in their order), every arm that has
        one moving in the same control steps; ``started(k)`` and ``done(k)`` when move k
        starts and ends."""
        finished: set[int] = set()
        active: dict[str, tuple[int, Moves]] = {}
        waiting = list(range(len(moves)))
        while waiting or active:
            for k in list(waiting):  # start what may start, in order
                robot = moves[k][0]
                if robot in active or any(j not in finished for j in waits_for[k]) or any(
                        moves[j][0] == robot for j in waiting if j < k):
                    continue
                waiting.remove(k)
                started(k)
                gen = moves[k][1]()
                try:
                    next(gen)  # its servos set for the first control step
                    active[robot] = (k, gen)
                except StopIteration:
                    finished.add(k)
                    done(k)
            if not active:
                if waiting:
                    raise InputError("the schedule's moves wait for each other in a cycle")
                return
            self._tick(list(active))
            for robot, (k, gen) in list(active.items()):
                try:
                    next(gen)
                except StopIteration:
                    del active[robot]
                    finished.add(k)
                    done(k)

    def run(self, plan: Plan, parallel: bool = False) -> RoCoEpisode:
        """Carry out ``plan``: one step after another, or with ``parallel`` each step as
        soon as the steps its schedule (:func:`sgdt.symbolic.schedule.schedule`) makes it
        wait for are done, steps of different arms moving in the same control steps (each
        arm first goes home, all at once; an arm's first step follows its own home)."""
        start = time.perf_counter()
        steps = list(plan)
        for step in steps:
            if not (step.action == "pick" and len(step.args) in (2, 3)
                    or step.action == "put" and len(step.args) == 3):
                raise InputError(f"the RoCoBench expert carries out PICK and PUT steps, not "
                                 f"{step.verb()!r}")
        homes = [(robot, lambda r=robot: self.home(r)) for robot in self.scene.arms]
        n = len(homes)
        if parallel:
            from sgdt.symbolic.problem import Problem
            from sgdt.symbolic.schedule import schedule

            sched = schedule(Plan(steps), Problem(self.spec).pddl)
            waits = [()] * n + [tuple(n + j for j in w)  # an arm's first step after its home
                                for w in sched.waits_for]
        else:  # each move after the one before it
            sched = None
            waits = [(k - 1,) if k else () for k in range(n + len(steps))]
        moves = homes + [(s.args[0], (lambda s=s: self.pick(*s.args[:2])) if s.action == "pick"
                          else (lambda s=s: self.put(*s.args))) for s in steps]
        # (sorting's pick has a third argument: the panel the cube lies on now)
        failed = ""
        put: dict[str, str] = {}  # item -> where its last put left it

        def started(k: int) -> None:
            if k >= n and steps[k - n].action == "pick":  # the cube leaves where it was put
                put.pop(steps[k - n].args[1], None)

        def done(k: int) -> None:
            nonlocal failed
            if k < n:
                return
            step = steps[k - n]
            item = step.args[1]
            if step.action == "put":
                if not failed and not self._put_held(item, step.args[2]):
                    failed = step.verb()
                put[item] = step.args[2]
            moved = [i for i, t in put.items() if i != item and not self._put_held(i, t)]
            if not failed and moved:  # an item put before was moved meanwhile
                failed = f"{step.verb()} (moved {moved[0]} off {put[moved[0]]})"

        self._execute(moves, waits, started, done)
        return RoCoEpisode(success(self.scene, self.spec), self.steps,
                           dict(self.collisions.count), time.perf_counter() - start,
                           self.physics, self.frames, failed, self.together,
                           length=len(steps) if sched else None,
                           rounds=sched.makespan if sched else None)

    def _put_held(self, item: str, target: str) -> bool:
        s = self.scene
        if target.startswith("panel"):
            return on_panel(s, item, target)
        return packed(s, item) if target in BIN_SLOTS else s.touching(item, target)


def run_expert(spec: TaskSpec, plan: Plan | None = None, rocobench=None,
               record: bool = False, parallel: bool = False) -> RoCoEpisode:
    """One episode of ``spec`` in RoCoBench's scene: its layout, then ``plan`` (the spec's
    canonical plan if none) by the scripted expert (with ``parallel``, steps of different
    arms at once where the plan's schedule allows), judged by RoCo's check."""
    from sgdt.symbolic.problems import canonical_plan

    scene = RoCoScene(spec.task, rocobench)
    try:
        if record:  # a machine that cannot render says so before the episode, not after
            scene.render(320, 240)
        lay_out(scene, spec)
        return Expert(scene, spec, record=record).run(
            canonical_plan(spec) if plan is None else plan, parallel=parallel)
    finally:
        scene.close()
