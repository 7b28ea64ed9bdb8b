"""The symbolic-to-numeric encoder h(·), used by the env, the expert, data collection and
the model alike.

A plan step (a :class:`~sgdt.symbolic.plan.Step`) becomes a subgoal g (3 numbers per arm: 6
for two arms): the expected tool xyz of every arm, the acting arm at the grasp point (PICK: the
item's top) or the place point (PUT: on top of the target, one item-height up), the others at
their rest poses. The scene becomes the numeric state s, in one of two observations: the
paper's (the default, 31 numbers with two arms: the tools, every object in a fixed slot, the
subgoal-completed flag) or the subgoal observation (13 with two arms: the tools, the subgoal's
object, its target (for PICK the object itself) and the flag). Both sizes are fixed for every
task and recipe length of a number of arms, so one model serves 5, 6 and 8 items and both
two-arm tasks; a three-arm task (cube sorting) has its own sizes (:func:`obs_dim`).
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from dataclasses import dataclass, replace

import numpy as np

from sgdt.errors import InputError
from sgdt.sim.layout import FREE_RADIUS, TABLE_TOP, half_height
from sgdt.sim.tasks import scene_task
from sgdt.symbolic.plan import Plan
from sgdt.symbolic.problems import TaskSpec

# The paper's state instead (``obs="paper"``): the tools, every object's position in fixed
# slots (the scene's objects in order, zero-padded to MAX_OBJECTS) and the flag; nothing in it
# comes from the subgoal, which reaches the model only through g_t.
MAX_OBJECTS = 8
OBSERVATIONS = ("subgoal", "paper")


def obs_dim(obs: str, arms: int = 2) -> int:
    """Numbers in the observation ``obs`` of a scene with ``arms`` arms: 3 per tool, then the
    subgoal's object and target and the flag (subgoal), or every object's slot and the flag
    (paper)."""
    return 3 * arms + (7 if obs == "subgoal" else 3 * MAX_OBJECTS + 1)


def goal_dim(arms: int = 2) -> int:
    """Numbers in a subgoal g (and in an action): every arm's tool xyz."""
    return 3 * arms


# the sizes of the two-arm tasks, which every shipped checkpoint and dataset has
STATE_DIM = obs_dim("subgoal")
GOAL_DIM = goal_dim()
OBS_DIMS = {o: obs_dim(o) for o in OBSERVATIONS}
# The paper's state is the default: with goal tokens it does as well as "subgoal" in every
# cell of Table 2 and of the unseen foods, in fewer steps (sgdt reproduce's rule).
DEFAULT_OBS = "paper"
# What a dataset or checkpoint that names no observation holds: it predates the choice
LEGACY_OBS = "subgoal"
ACTION_DIM = goal_dim()
RELEASE_GAP = 0.008  # the item is let go this far above its resting place


@dataclass(frozen=True)
class Subgoal:
    """One symbolic subgoal and its numbers."""

    index: int
    verb: str  # "PICK" or "PUT", the step's action
    robot: str
    obj: str
    target: str | None
    g: np.ndarray  # (3 * arms,) expected tools of arm 0, arm 1, ...
    point: np.ndarray  # (3,) the acting arm's grasp or place point
    arm_index: int
    source: str | None = None  # where a PICK that names it takes the item from (sorting's panel)

    def at(self, point) -> "Subgoal":
        """This subgoal with its acting arm's point moved to ``point`` (and g with it), as h(.)
        encodes it from another look at its item; read-only, as the encoder's own are."""
        point = np.array(point, float)
        g = np.array(self.g)
        g[3 * self.arm_index:3 * self.arm_index + 3] = point
        g.flags.writeable = point.flags.writeable = False
        return replace(self, g=g, point=point)

    @property
    def text(self) -> str:
        """The step as the plan writes it."""
        return " ".join(x for x in (self.verb, self.robot, self.obj, self.source, self.target)
                        if x)


def arm_names(task: str) -> tuple[str, ...]:
    """The task's arms, in the order of the action's and the subgoal's blocks."""
    return scene_task(task).robots


def rest_poses(task: str) -> np.ndarray:
    """The task's arms' rest poses (tool xyz each), shape (arms, 3)."""
    return scene_task(task).rest


_ENCODED: "OrderedDict[tuple, tuple[Subgoal, ...]]" = OrderedDict()
_ENCODED_MAX = 64  # plans kept encoded: the reachability check and the env share one encoding
_ENCODED_LOCK = threading.Lock()


@dataclass(frozen=True)
class Geometry:
    """What h(.) reads of a scene when it is not sgdt's PyBullet re-creation (RoCoBench's
    MuJoCo scene): each item's grasp point as it lies (``tops``), each place's surface point a
    PUT sets an item on (``places``: the board, the bin's slots, the panels), each item's
    height from its bottom to its grasp point (``heights``), the arms' rest poses (``rest``,
    in the order of the action's blocks) and, where an arm sets an item down elsewhere on a
    place than its middle, that point by (place, arm) (``place_by_arm``: RoCo's shared
    sorting panels), and where an arm holds an item lower than its grasp point (RoCo's welds
    pull it onto the tool each their own way), how far its bottom hangs below the tool by
    (item, arm) (``held_by_arm``). Plain tuples, so that it keys the encoding's cache."""

    tops: tuple[tuple[str, tuple[float, ...]], ...]
    places: tuple[tuple[str, tuple[float, ...]], ...]
    heights: tuple[tuple[str, float], ...]
    rest: tuple[tuple[float, ...], ...]
    place_by_arm: tuple[tuple[tuple[str, str], tuple[float, ...]], ...] = ()
    held_by_arm: tuple[tuple[tuple[str, str], float], ...] = ()

    @classmethod
    def of(cls, tops: dict, places: dict, heights: dict, rest,
           place_by_arm: dict | None = None, held_by_arm: dict | None = None) -> "Geometry":
        def point(v) -> tuple[float, ...]:
            return tuple(round(float(x), 6) for x in v)

        return cls(tuple(sorted((n, point(v)) for n, v in tops.items())),
                   tuple(sorted((n, point(v)) for n, v in places.items())),
                   tuple(sorted((n, round(float(h), 6)) for n, h in heights.items())),
                   tuple(point(r) for r in rest),
                   tuple(sorted((k, point(v)) for k, v in (place_by_arm or {}).items())),
                   tuple(sorted((k, round(float(h), 6))
                                for k, h in (held_by_arm or {}).items())))


def encode_plan(spec: TaskSpec, plan: Plan, tops: dict | None = None,
                start: int = 0, geometry: Geometry | None = None) -> tuple[Subgoal, ...]:
    """h(·) over a whole plan: numeric subgoals predicted from the symbolic state, which
    is rolled forward along the plan (stack heights grow as items are put).

    ``tops``: the top-face centre (xyz) of items where they lie now, for a plan that starts
    mid-episode from a perceived scene (the closed loop's replans); by default every item lies
    on the table where the spec put it. ``start``: the index of the plan's first subgoal in the
    episode. ``geometry``: the scene's own points, heights and rest poses (:class:`Geometry`;
    default: sgdt's PyBullet scene, from the spec); ``tops``, if given too, stands for its
    items' points (a perceived scene's, every item that is still there). Computed once per
    spec, plan, tops and geometry (the reachability check and the env ask for the same one);
    the subgoals' arrays are read-only, as they are shared."""
    frozen = None if tops is None else tuple(sorted(
        (name, tuple(round(float(v), 6) for v in xyz)) for name, xyz in tops.items()))
    key = (spec.key, plan, frozen, start, geometry)
    with _ENCODED_LOCK:
        subgoals = _ENCODED.get(key)
        if subgoals is not None:
            _ENCODED.move_to_end(key)
            return subgoals
    # outside the lock: a bad plan raises, nothing is kept
    subgoals = _encode(spec, plan, tops, start, geometry)
    with _ENCODED_LOCK:
        _ENCODED[key] = subgoals
        if len(_ENCODED) > _ENCODED_MAX:
            _ENCODED.popitem(last=False)
    return subgoals


def _encode(spec: TaskSpec, plan: Plan, now: dict | None = None,
            start: int = 0, geometry: Geometry | None = None) -> tuple[Subgoal, ...]:
    task = scene_task(spec.task)
    arms = task.robots
    if geometry is not None:
        rest = np.array(geometry.rest, float)
        places, heights = dict(geometry.places), dict(geometry.heights)
        by_arm = {k: np.array(v, float) for k, v in geometry.place_by_arm}
        held = dict(geometry.held_by_arm)
        now = dict(geometry.tops) if now is None else now
    else:
        rest, places, by_arm, held = task.rest, task.places(), {}, {}
        heights = {n: 2 * half_height(n) for n in spec.objects}
    # predicted top-face centre of every surface, updated as the plan stacks things
    tops: dict[str, np.ndarray] = {}
    for name in spec.objects:
        if now is not None:
            if name in now:  # an item gone from the scene has no top: no step may name it
                tops[name] = np.array(now[name], float)
            continue
        x, y = spec.positions[name]
        tops[name] = np.array([x, y, TABLE_TOP + heights[name]])
    for name, top in places.items():  # the board, the bin's slots: what a PUT may name
        tops[name] = np.array(top, float)
    out = []
    for k, step in enumerate(plan):
        verb, args = step.action.upper(), step.args
        # a PICK may name where the item lies (cube sorting's 'PICK robot obj panel'): the
        # numbers come from where the plan has put it, so that argument adds nothing
        if not (verb == "PICK" and len(args) in (2, 3) or verb == "PUT-DOWN" and len(args) == 2
                or verb == "PUT" and len(args) == 3):
            raise InputError(f"cannot encode step {k + 1} ({step.verb()}): expected "
                             "'PICK robot obj [place]', 'PUT robot obj target' or "
                             "'PUT-DOWN robot obj'")
        robot, obj = args[0].lower(), args[1].lower()
        target = args[2].lower() if verb == "PUT" else None
        if robot not in arms:
            raise InputError(f"step {k + 1} ({step.verb()}): robot {robot!r} is not in this "
                             f"scene (robots: {', '.join(arms)})")
        if obj not in tops or obj in places:
            raise InputError(f"step {k + 1} ({step.verb()}): {obj!r} is not an item of this "
                             "scene")
        if target is not None and target not in tops:
            raise InputError(f"step {k + 1} ({step.verb()}): target {target!r} is not in this "
                             "scene")
        i = arms.index(robot)
        if verb == "PICK":
            point = tops[obj].copy()
        elif verb == "PUT-DOWN":  # on the table, on the arm's own side: see _table_spot
            if geometry is not None:
                raise InputError(f"step {k + 1} ({step.verb()}): a put-down on the table is "
                                 "encoded for sgdt's PyBullet scene only")
            x, y = _table_spot(spec, robot, obj, tops)
            tops[obj] = np.array([x, y, TABLE_TOP + 2 * half_height(obj)])
            point = tops[obj] + np.array([0.0, 0.0, RELEASE_GAP])
        else:
            base = by_arm.get((target, robot), tops[target])
            below = held.get((obj, robot), heights[obj])  # the tool above the item's bottom
            point = np.array([base[0], base[1], base[2] + below + RELEASE_GAP])
            tops[obj] = np.array([base[0], base[1], base[2] + heights[obj]])
        g = rest.copy()
        g[i] = point
        g = g.reshape(-1)
        g.flags.writeable = point.flags.writeable = False
        source = args[2].lower() if verb == "PICK" and len(args) == 3 else None
        out.append(Subgoal(start + k, verb, robot, obj, target, g, point, i, source))
    return tuple(out)


def _table_spot(spec: TaskSpec, robot: str, obj: str, tops: dict) -> tuple[float, float]:
    """Where a put-down sets ``obj``: where the spec laid it, if that is free and on
    ``robot``'s side, else the first free spot of that side (the generator's panels or grid
    cells: the family's ``table_spots``)."""
    occupied = [t for name, t in tops.items() if name != obj and name in spec.objects]
    home = spec.positions.get(obj)
    spots = scene_task(spec.task).free_spots(robot, occupied)
    if home is not None and spots and min(
            float(np.hypot(home[0] - x, home[1] - y)) for x, y in spots) < FREE_RADIUS:
        return tuple(home)
    if not spots:
        raise InputError(f"no free spot on {robot}'s side of the table to put {obj} down")
    return spots[0]


def numeric_state(tools: np.ndarray, subgoal: Subgoal | None, positions: dict,
                  done: bool) -> np.ndarray:
    """s_t: tools (3 per arm), the subgoal's object (3), its target (3), completed flag (1)."""
    tools = np.asarray(tools, np.float32).reshape(-1)
    n = tools.size
    s = np.zeros(n + 7, np.float32)
    s[:n] = tools
    if subgoal is not None:
        s[n:n + 3] = positions[subgoal.obj]
        s[n + 3:n + 6] = positions[subgoal.target] if subgoal.target else positions[subgoal.obj]
    s[-1] = 1.0 if done else 0.0
    return s


def paper_state(tools: np.ndarray, objects: tuple[str, ...], positions: dict,
                done: bool) -> np.ndarray:
    """The paper's s_t: tools (3 per arm), each object of ``objects`` at its slot (3 each,
    zero-padded to MAX_OBJECTS), completed flag (1)."""
    if len(objects) > MAX_OBJECTS:
        raise InputError(f"the paper's state holds {MAX_OBJECTS} objects, not {len(objects)}")
    tools = np.asarray(tools, np.float32).reshape(-1)
    n = tools.size
    s = np.zeros(n + 3 * MAX_OBJECTS + 1, np.float32)
    s[:n] = tools
    for k, name in enumerate(objects):
        s[n + 3 * k:n + 3 + 3 * k] = positions[name]
    s[-1] = 1.0 if done else 0.0
    return s


def distance(tools: np.ndarray, subgoal: Subgoal) -> float:
    """d_t = || s^r_t - g_t ||: every arm's tool against the numeric subgoal."""
    return float(np.linalg.norm(np.asarray(tools).reshape(-1) - subgoal.g))
