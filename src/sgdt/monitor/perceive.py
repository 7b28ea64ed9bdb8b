"""Perception to symbols: every predicate of a task's domain, grounded from the scene now.

:func:`perceive` reads the items' poses (with Gaussian pose noise if asked, as
:class:`sgdt.sim.noise.Draws` draws it: on each axis of every item's position; the fixtures'
poses are known), the grasps, the stack on the cutting board and the bin's slots, and returns
the :class:`~sgdt.monitor.state.State` the domain describes:

- ``holding ?r ?i`` / ``gripper-free ?r``: the arm's grasp (its suction) holds the item;
- ``on-table ?i``: the item lies loose, neither held nor placed: on the table, on the board
  beside the stack, anywhere an arm may pick it from. It is the only place the domains name
  for an item that is not where the plan put it, and all the planner needs: pick it again;
- sandwich ``on ?f ?s`` and ``top ?s``: the stack read from the board up, in recipe order:
  the next item of the recipe is ``on`` the current top when it *rests on* it (below), and
  the stack's ``top`` is the last item so read (the board if none); an item that is not so
  stacked, knocked off or never put, is loose, and so is a first item lying on the board
  where not every arm reaches it (a dropped slice that slid to one edge); an item the recipe
  no longer has (guidance left it out) resting on the top is on it, and the stack's top;
- grocery ``in ?i ?s`` and ``packed ?i``: the item lies in the slot (its centre within
  :data:`sgdt.sim.layout.SLOT_TOLERANCE` of the slot's, as the strict success check has
  it, and inside the bin); ``slot-free ?s``: neither an item nor a foreign object is in it;
- ``belongs-to ?i ?r``: for a loose item, the arm that reaches its grasp point (its top)
  where it lies now, by the same workspace box and Pinocchio IK the reachability check asks
  of a plan's subgoals; if both do, the spec's owner; if neither, no arm (the item is listed
  in ``State.unreachable``, and a goal that needs it has no plan). A held or placed item
  keeps the spec's owner;
- ``next-item`` / ``after``: the recipe and the packing order, static, from the spec (and
  the grocery bin's ``packed``, true from the start).

An item that is no longer in the scene (gone from it, or fallen off the table) has no fact at
all (``State.missing``). Every disturbance the closed loop meets (a held item dropped on the
table, the stack's top or a packed item knocked back onto it, a loose item moved, to either
side, a foreign object in a free slot, an item gone) so maps to a state the domains, as they
are, express; whether a plan still reaches the goal from it is the planner's to say. What
they cannot say is read as the nearest thing they can: a food lying loose on the stack's top
is loose (a plan may put the next item on it), a grocery item between two slots is loose and
frees both, a foreign object over no slot's centre blocks none, and the sandwich table's
foreign objects are not seen at all.

Resting on: f rests on s when the vertical line through f's perceived centre, shifted by
the offset of s's perceived centre from its own, passes through s's body (the strict success
check's footprint test, :func:`sgdt.sim.geometry.over`), and the gap from s's top face to f's
underside is within :data:`sgdt.tasks.sandwich.monitor.HEIGHT_BAND` either way. With no
noise the stack so read is the one the strict success check judges (contact aside). The
stack's and the bin's facts are the families' (``sgdt.tasks.sandwich.monitor``,
``sgdt.tasks.grocery.monitor``: :mod:`sgdt.monitor.tasks`); the rest is read here.

Stable under noise: each fact is one threshold on one perception, and every threshold lies far
from where the expert puts things, in standard deviations of 5 mm of noise (7.1 mm for the
difference of two perceived items). The expert stacks each item within 3 mm of the centre of
the one below (and every gap within a millimetre), so at least 32 mm inside the narrowest
footprint (bacon's 35 mm half width: 4.5 deviations), while an item beside the stack lies 7 cm
or more outside it; the height band is 4.9 deviations wide; a packed item lies within 3 mm of
its slot's centre, 40 mm inside :data:`sgdt.sim.layout.SLOT_TOLERANCE` (the slots are fixtures,
known exactly: 8 deviations); "fallen off the table" is 10 deviations below the lowest item on
it. Ownership: the spec lays items 7.5 cm or more inside the edges of the workspace boxes (15
deviations), and the grasp point's height is projected into the box, not tested.
The GCDT's placements are not all the expert's: at 5 mm of noise a cheese it set near the
edge of the bacon, and a tall grocery item it stood at a slot's tolerance, flipped from look to
look in a few of 100 test episodes, and the monitor replanned back and forth
(docs/closed-loop.md). Two remedies. A steadier look (``looks``): each position's error
drawn with the noise of the mean of several perceptions, the noise over their square root;
the monitor confirms a difference with one before it acts. Hysteresis, given the ``prior``
facts (those the plan expects now), off by default (:data:`HYSTERESIS`): a threshold moves
``hysteresis`` deviations of the noise (times the square root of two for a difference of two
perceived items) in favour of a prior fact. A slot's tolerance, the footprint and height band
of resting on, and the workspace boxes of the arm the prior gives a
loose item (that arm keeps it while it reaches it) and of every arm for the stack's first item
all widen for the facts the prior holds, and only for them: a fact the plan does not expect is
read at its own threshold, so the monitor overlooks no disturbance; if that one flickers, the
replan that follows expects it, and from then on it holds. Without a prior, or a band, no
threshold moves; without noise perception is exact.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

from sgdt.errors import InputError
from sgdt.monitor.state import State
from sgdt.monitor.tasks import grounding
from sgdt.sim.constraints import Rules, load_rules
from sgdt.sim.encoder import arm_names
from sgdt.sim.layout import TABLE_TOP, half_height
from sgdt.sim.robots import ik_for
from sgdt.sim.tasks import scene_task
from sgdt.symbolic.problems import TaskSpec

# m: an item whose centre is this far below the table top has fallen off it (the table's
# items lie at least 5 mm above it): 10 deviations of 5 mm noise
OFF_TABLE = TABLE_TOP - 0.05
IK_RESTARTS = 6  # as sgdt.sim.reach.check_reach
# deviations of the pose noise by which a threshold moves in favour of a prior fact, by
# default: none. On validation episodes (grocery drop at 5 mm of noise) 3 deviations hid real
# misplacements the loop would have mended (89 % success against 92 % without, both with an
# 8-look confirming look), so steadier looks, not a bias, keep the facts from flickering
HYSTERESIS = 0.0


def perceive(source, spec: TaskSpec | None = None, *, pose_noise: float = 0.0,
             rng: np.random.Generator | None = None,
             prior: Iterable[tuple[str, ...]] | None = None, looks: int = 1,
             hysteresis: float | None = None) -> State:
    """The :class:`State` of ``source`` (a :class:`~sgdt.sim.scene.Scene`, or a
    :class:`~sgdt.sim.env.CollabEnv` after reset, whose constraint rules then give the
    workspaces), ``spec`` its episode (default: the scene's own). ``pose_noise`` (m): the
    standard deviation of the error on each axis of every item position perceived, drawn
    from ``rng``; ``looks``: perceptions averaged (each position's error is drawn with the
    noise of the mean of that many: a steadier look, the noise over its square root).
    ``prior``: the facts (or a :class:`State`) the plan expects now, which perception keeps
    to near a threshold under noise, by ``hysteresis`` deviations (default
    :data:`HYSTERESIS`; module docstring). Read a settled scene: an item in mid-fall is
    wherever it is then."""
    scene = getattr(source, "scene", source)
    if scene is None:
        raise InputError("the env has no scene yet: call reset() before perceiving it")
    spec = spec or getattr(source, "task_spec", None) or scene.spec
    family = grounding(spec.task)  # InputError for a family perception cannot read
    if isinstance(pose_noise, bool) or not isinstance(pose_noise, (int, float)) \
            or not math.isfinite(pose_noise) or pose_noise < 0:
        raise InputError(f"pose_noise must be a number of 0 or more, not {pose_noise!r}")
    if isinstance(looks, bool) or not isinstance(looks, int) or looks < 1:
        raise InputError(f"looks must be a whole number of 1 or more, not {looks!r}")
    if isinstance(prior, State):
        prior = prior.facts
    if prior is not None:
        if isinstance(prior, (str, bytes)) or not isinstance(prior, Iterable):
            raise InputError(f"prior must be facts (tuples of names), not {prior!r:.60}")
        prior = list(prior)
        bad = next((f for f in prior if not isinstance(f, tuple)
                    or not all(isinstance(x, str) for x in f)), None)
        if bad is not None:
            raise InputError(f"prior must be facts (tuples of names), not {bad!r:.60}")
        prior = frozenset(prior)
    hysteresis = HYSTERESIS if hysteresis is None else hysteresis
    if isinstance(hysteresis, bool) or not isinstance(hysteresis, (int, float)) \
            or not math.isfinite(hysteresis) or hysteresis < 0:
        raise InputError(f"hysteresis must be a number of 0 or more, not {hysteresis!r}")
    robots = arm_names(spec.task)
    rules = getattr(source, "rules", None) or load_rules(spec.task, None, robots)
    look = Look(scene, spec, float(pose_noise) / math.sqrt(looks),
                 rng or np.random.default_rng(), prior, float(hysteresis))
    facts: set[tuple[str, ...]] = set()
    held = {}
    for robot in robots:
        item = look.held(robot)
        if item is None:
            facts.add(("gripper-free", robot))
        else:
            facts.add(("holding", robot, item))
            held[item] = robot
    loose = [i for i in spec.objects if i in look.at and i not in held]
    loose, blocked = family.places(
        look, spec, loose, facts,
        lambda robot, point, margin=0.0: _reaches(rules, spec.task, robot, point, margin),
        robots)
    facts |= {("on-table", i) for i in loose}
    owned = "belongs-to" in family.predicates  # (cube sorting's domain has no owners)
    unreachable = []
    for item in spec.objects:
        if item not in look.at:
            continue
        owner = spec.owners.get(item)
        if item in loose:
            point = look.at[item] + np.array([0.0, 0.0, half_height(item)])
            kept = look.prior_owner(item)
            if kept and _reaches(rules, spec.task, kept, point, look.band):
                owner = kept
            else:
                reach = [r for r in robots if _reaches(rules, spec.task, r, point)]
                owner = owner if owner in reach else (reach[0] if reach else None)
        if owner is None:  # a loose item no arm reaches (a placed one the spec gives none)
            if item in loose:
                unreachable.append(item)
        elif owned:
            facts.add(("belongs-to", item, owner))
    facts |= family.static_facts(spec)
    return State(spec.task, frozenset(facts), tuple(i for i in spec.objects if i not in look.at),
                 tuple(unreachable), tuple(blocked),
                 {n: tuple(float(v) for v in p) for n, p in look.at.items()})


class Look:
    """One perception of the scene: each present item's centre (and each foreign object's
    centre and box), off by a fresh draw of the pose noise; the prior facts and the band by
    which a threshold moves in their favour (none without noise)."""

    def __init__(self, scene, spec: TaskSpec, noise: float, rng: np.random.Generator,
                 prior: Iterable[tuple[str, ...]] | None = None, hysteresis: float = 0.0):
        self.scene, c = scene, scene.client
        self.prior = frozenset(prior) if prior is not None and noise else frozenset()
        self.band = hysteresis * noise if self.prior else 0.0  # one perceived position
        self.band2 = math.sqrt(2.0) * self.band  # the difference of two
        self.live = {c.getBodyUniqueId(k) for k in range(c.getNumBodies())}
        self.true: dict[str, np.ndarray] = {}
        self.at: dict[str, np.ndarray] = {}  # perceived centres of the items still on the table

        def seen(body: int) -> tuple[np.ndarray, np.ndarray]:
            true = np.array(c.getBasePositionAndOrientation(body)[0])
            return true, true + (rng.normal(0.0, noise, 3) if noise else 0.0)

        for name in spec.objects:  # in the spec's order: the same draws for the same scene
            body = scene.bodies.get(name)
            if body is None or body not in self.live:
                continue
            true, at = seen(body)
            if at[2] >= OFF_TABLE:
                self.true[name], self.at[name] = true, at
        own = {scene.bodies.get(n) for n in spec.objects} | set(scene.statics.values()) \
            | {a.body for a in scene.arms.values()}
        self.foreign: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # centre, box lo, hi
        for body in sorted(self.live - own):
            true, at = seen(body)
            lo, hi = (np.array(v) for v in c.getAABB(body))
            self.foreign.append((at, lo + at - true, hi + at - true))

    def prior_owner(self, item: str) -> str | None:
        """The arm the prior gives ``item``, if a band lets it keep the item."""
        if self.band:
            return next((f[2] for f in self.prior if f[0] == "belongs-to" and f[1] == item),
                        None)
        return None

    def held(self, robot: str) -> str | None:
        """The item ``robot``'s grasp holds (its constraint still in place), if it is there."""
        grasp = self.scene.grasps.get(robot)
        if not grasp:
            return None
        c = self.scene.client
        live = {c.getConstraintUniqueId(k) for k in range(c.getNumConstraints())}
        return grasp[0] if grasp[1] in live and grasp[0] in self.at else None


def _reaches(rules: Rules, task: str, robot: str, point: np.ndarray,
             margin: float = 0.0) -> bool:
    """Whether ``robot`` reaches ``point``: inside its workspace box (widened by ``margin`` in
    x and y) and with an IK solution (tool down, within joint limits), the two checks a plan's
    subgoals pass (:func:`sgdt.sim.reach.check_reach`). The box is asked of x and y alone, and
    the height projected into it, as the constraint checker projects a target: a thin item's
    top lies 5 mm above the lowest the tool may go, which pose noise would cross at every other
    look. A point in the margin is solved at the box's edge."""
    box = rules.workspace[robot]
    if not all(lo - margin <= v <= hi + margin for v, (lo, hi) in zip(point[:2], box[:2])):
        return False
    z = min(max(float(point[2]), box[2][0]), box[2][1])
    arm = next(a for a in scene_task(task).arms if a.name == robot)
    x, y = (min(max(float(point[k]), box[k][0]), box[k][1]) for k in (0, 1))
    target = np.array([x, y, z], float)
    return bool(ik_for(arm).solve(target, None, restarts=IK_RESTARTS)[1])
