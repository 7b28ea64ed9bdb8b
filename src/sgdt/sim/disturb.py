"""Disturbances of an episode's world, seeded and named, applied physically in PyBullet.

What the closed loop (:mod:`sgdt.monitor.watch`) must survive, each a change of the scene,
never an edit of facts; the monitor finds out by looking:

- ``drop``: the held item falls during transport (the grasp lets go while a PUT carries it);
- ``knock``: the item placed last (the stack's top, or the last item packed into the bin) is
  pushed back onto the table, to a free spot on either arm's side;
- ``move``: an item still on the table that the goal needs is moved to a free spot, possibly
  on the other arm's side (where the other arm owns it);
- ``block`` (grocery): a foreign box occupies a free slot of the bin. The bin has six slots
  for six items, so the goal becomes unreachable: the monitor must say so;
- ``remove``: an item the goal needs and no arm holds disappears (it is taken off the table,
  out of every arm's reach and every collision): the goal becomes unreachable.

A free spot is one of the generator's panels (sandwich) or grid cells (grocery) that no item
lies within 12 cm of, jittered as the generator jitters it: where a task's items can lie.

Each kind fires once, at a random point of the episode: a subgoal index drawn uniformly from
the middle of the plan (:attr:`Disturb.window`), and then at the first step from there on at
which the kind applies (an item in transport, an item placed, ...). The draws come from the
scene's seed, so ``reset(seed=...)`` reproduces a disturbed episode; with no disturbance
nothing is drawn and the episode is the undisturbed one, draw for draw.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sgdt.errors import InputError
from sgdt.sim.layout import TABLE_TOP, half_height
from sgdt.sim.tasks import scene_task
from sgdt.symbolic.problems import JITTER

KINDS = ("drop", "knock", "move", "block", "remove")
FOREIGN_HALF = (0.035, 0.035, 0.035)  # m: the foreign box that blocks a slot
GONE = (1.5, 1.5, -1.5)  # where a removed item is kept: below the floor, far off the table


@dataclass(frozen=True)
class Disturb:
    """The disturbances an episode meets (none by default)."""

    kinds: tuple[str, ...] = ()
    """Named disturbances, each once per episode: drop, knock, move, block (grocery) or
    remove; a kind named twice happens twice."""
    window: tuple[float, float] = (0.2, 0.8)
    """The part of the plan (fractions of its subgoals) within which each disturbance's
    subgoal is drawn."""

    def __post_init__(self) -> None:
        bad = [k for k in self.kinds if k not in KINDS]
        if bad:
            raise InputError(f"unknown disturbance {bad[0]!r}; choose from {', '.join(KINDS)}")
        lo, hi = self.window
        if not 0 <= lo <= hi <= 1:
            raise InputError(f"the disturbance window must be fractions 0 <= lo <= hi <= 1, "
                             f"not {self.window!r}")

    @classmethod
    def parse(cls, spec: "str | Disturb | None") -> "Disturb":
        """``"knock"``, ``"knock,drop"`` (both, each once), ``"none"`` or ``""``."""
        if spec is None or isinstance(spec, Disturb):
            return spec or cls()
        if not isinstance(spec, str):
            raise InputError(f"a disturbance is named by text (e.g. 'knock,drop'), not {spec!r}")
        names = [n.strip().lower() for n in spec.replace("+", ",").split(",") if n.strip()]
        return cls(tuple(n for n in names if n != "none"))

    @property
    def active(self) -> bool:
        return bool(self.kinds)

    def check_task(self, task: str) -> None:
        """Refuse a kind the task has no such thing for, and a task without a PyBullet scene
        (where every disturbance is applied)."""
        scene = scene_task(task)
        for kind in self.kinds:
            if kind in scene.refused_disturbances:
                raise InputError(scene.refused_disturbances[kind])
            if kind == "block" and not scene.block_slots():
                raise InputError(f"block puts a foreign object into a slot: the {task} task "
                                 "has none")

    def to_dict(self) -> dict:
        return {"kinds": list(self.kinds), "window": list(self.window)}

    def describe(self) -> str:
        return ", ".join(self.kinds) or "none"


class Disturber:
    """One episode's disturbances: when each fires and what it does to the scene."""

    def __init__(self, config: Disturb, seed: int, plan_length: int):
        self.config = config
        self.rng = np.random.default_rng(np.random.SeedSequence([seed, 0xD157]))
        lo, hi = config.window
        last = max(plan_length - 1, 0)
        # (kind, the subgoal index from which it may fire), in the order named
        self.pending = [(kind, int(round(self.rng.uniform(lo, hi) * last)))
                        for kind in config.kinds]
        self.events: list[dict] = []

    def step(self, env) -> list[dict]:
        """Apply every pending disturbance that is due and applies now; return their events."""
        fired = []
        for entry in list(self.pending):
            kind, at = entry
            if env.completed_count() < at:
                continue
            event = self.fire(env, kind)
            if event is not None:
                self.pending.remove(entry)
                fired.append(event)
        return fired

    def fire(self, env, kind: str) -> dict | None:
        """Apply ``kind`` now if it applies (an item in transport to drop, one placed to knock,
        ...): its event, also kept in :attr:`events`; None when there is nothing to do it to."""
        Disturb((kind,)).check_task(env.task)  # an unknown kind is refused by Disturb itself
        event = getattr(self, f"_{kind}")(env)
        if event is None:
            return None
        event = {"kind": kind, "step": env.t, "subgoal": env.completed_count(), **event}
        self.events.append(event)
        return event

    # -- the kinds ----------------------------------------------------------------------------
    def _drop(self, env) -> dict | None:
        scene = env.scene
        for k in env.under_way():  # (in parallel execution: the first such PUT in plan order)
            sg = env.subgoals[k]
            if sg.verb != "PUT" or scene.holding(sg.robot) != sg.obj \
                    or env.t - env.step_started(k) < 2:
                continue  # in transport: held, and carried for two steps already
            item = scene.lose_grasp(sg.robot)  # its hand touching it as it falls: no collision
            return {"item": item, "robot": sg.robot, "from": _xyz(scene.position(item))}
        return None

    def _knock(self, env) -> dict | None:
        scene = env.scene
        placed = _completed(env, "PUT")
        held = {g[0] for g in scene.grasps.values()}
        leaving = {r[0] for r in scene.released.values()}
        for item in reversed(placed):
            if item in held:
                continue
            if item in leaving:
                return None  # the hand that put it is still leaving it: wait
            return self._to_free_spot(env, item)
        return None

    def _move(self, env) -> dict | None:
        scene = env.scene
        picked = set(_completed(env, "PICK"))
        held = {g[0] for g in scene.grasps.values()}
        loose = [i for i in env.task_spec.order if i not in picked | held
                 and not _gone(scene, i)]
        if not loose:
            return None
        return self._to_free_spot(env, loose[int(self.rng.integers(len(loose)))])

    def _block(self, env) -> dict | None:
        scene, slots = env.scene, env.scene_task.block_slots()
        filled = {s for s, at in slots.items()
                  if any(np.linalg.norm(scene.position(i)[:2] - np.array(at[:2])) < 0.06
                         for i in env.task_spec.objects)}
        free = [s for s in slots if s not in filled]
        if not free:
            return None
        slot = free[int(self.rng.integers(len(free)))]
        x, y, z = slots[slot]
        centre = (x, y, z + FOREIGN_HALF[2] + 0.002)
        c, p = scene.client, scene.p
        col = c.createCollisionShape(p.GEOM_BOX, halfExtents=FOREIGN_HALF)
        vis = c.createVisualShape(p.GEOM_BOX, halfExtents=FOREIGN_HALF,
                                  rgbaColor=(0.3, 0.3, 0.3, 1))
        body = c.createMultiBody(0.1, col, vis, centre)
        c.changeDynamics(body, -1, lateralFriction=0.9, restitution=0.0)
        scene.foreign.append(body)
        return {"slot": slot, "to": _xyz(centre)}

    def _remove(self, env) -> dict | None:
        scene = env.scene
        placed = set(_completed(env, "PUT"))
        held = {g[0] for g in scene.grasps.values()}
        leaving = {r[0] for r in scene.released.values()}
        left = [i for i in env.task_spec.order if i not in placed | held | leaving
                and not _gone(scene, i)]
        if not left:
            return None
        item = left[int(self.rng.integers(len(left)))]
        body, c = scene.bodies[item], scene.client
        start = _xyz(scene.position(item))
        c.resetBasePositionAndOrientation(body, GONE, (0, 0, 0, 1))
        c.resetBaseVelocity(body, (0, 0, 0), (0, 0, 0))
        c.changeDynamics(body, -1, mass=0)  # held there, out of the physics
        c.setCollisionFilterGroupMask(body, -1, 0, 0)
        return {"item": item, "from": start}

    def _to_free_spot(self, env, item: str) -> dict | None:
        """Put ``item`` on a free spot of the table, on a side drawn at random."""
        scene, spec = env.scene, env.task_spec
        others = [scene.position(i)[:2] for i in spec.objects if i != item]
        # by the arm whose side it is (the grocery arms share theirs: one side)
        task = env.scene_task
        sides = dict(sorted({spots: robot for robot, spots in task.table_spots.items()
                             }.items(), key=lambda kv: kv[1]))
        free = {robot: task.free_spots(robot, others) for robot in sides.values()}
        free = {robot: spots for robot, spots in free.items() if spots}
        if not free:
            return None
        side = sorted(free)[int(self.rng.integers(len(free)))]
        x, y = free[side][int(self.rng.integers(len(free[side])))]
        dx, dy = self.rng.uniform(-JITTER, JITTER, 2)
        yaw = float(self.rng.uniform(-np.pi, np.pi)) if task.turn_moved else 0.0
        to = (x + dx, y + dy, TABLE_TOP + half_height(item) + 0.002)
        start = _xyz(scene.position(item))
        scene.set_pose(item, to, yaw)
        return {"item": item, "from": start, "to": _xyz(to), "side": side}  # whose side


def _completed(env, verb: str) -> list[str]:
    """The items of the episode's completed steps of ``verb``, in the order they completed."""
    return [env.subgoals[k].obj for k in env.completed_steps() if env.subgoals[k].verb == verb]


def _gone(scene, item: str) -> bool:
    return scene.position(item)[2] < 0


def _xyz(p) -> list[float]:
    return [round(float(v), 4) for v in p]
