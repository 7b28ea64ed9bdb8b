"""The symbolic-to-numeric encoder h(·), used by the env, the expert, data collection and
the model alike.

A symbolic subgoal becomes g (6 numbers): the expected tool xyz of both arms, the acting
arm at the grasp point (PICK: the item's top) or the place point (PUT: on top of the
target, one item-height up), the other at its rest pose. The symbolic state becomes the
numeric state s (13 numbers): both tools, the subgoal's object, its target (for PICK the
object itself) and the subgoal-completed flag. Both sizes are fixed for every task and
recipe length, so one model serves 5, 6 and 8 items and both tasks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sgdt.errors import InputError
from sgdt.symbolic.problems import TaskSpec
from sgdt.sim.scene import (ARMS, BOARD_CENTER, BOARD_HALF, SLOT_OFFSETS, TABLE_TOP, half_height,
                        slot_position)

STATE_DIM = 13
GOAL_DIM = 6
# The paper's state instead (``obs="paper"``): both tools, every object's position in fixed
# slots (the scene's objects in order, zero-padded to MAX_OBJECTS) and the flag; nothing in it
# comes from the subgoal, which reaches the model only through g_t.
MAX_OBJECTS = 8
OBS_DIMS = {"subgoal": STATE_DIM, "paper": 6 + 3 * MAX_OBJECTS + 1}
# The paper's state is the default: with goal tokens it does as well as "subgoal" in every
# cell of Table 2 and of the unseen foods, in fewer steps (sgdt reproduce's rule).
DEFAULT_OBS = "paper"
# What a dataset or checkpoint that names no observation holds: it predates the choice
LEGACY_OBS = "subgoal"
ACTION_DIM = 6
RELEASE_GAP = 0.008  # the item is let go this far above its resting place


@dataclass(frozen=True)
class Subgoal:
    """One symbolic subgoal and its numbers."""

    index: int
    verb: str  # "PICK" or "PUT"
    robot: str
    obj: str
    target: str | None
    g: np.ndarray  # (6,) expected tools of arm 0 and arm 1
    point: np.ndarray  # (3,) the acting arm's grasp or place point
    arm_index: int

    @property
    def text(self) -> str:
        return " ".join(x for x in (self.verb, self.robot, self.obj, self.target) if x)


def arm_names(task: str) -> tuple[str, str]:
    return tuple(a.name for a in ARMS[task])


def rest_poses(task: str) -> np.ndarray:
    return np.array([a.rest for a in ARMS[task]], float)


def parse_step(line: str) -> tuple[str, str, str, str | None]:
    parts = line.split()
    if not parts:
        raise InputError("empty plan step")
    verb = parts[0].upper()
    if verb == "PICK" and len(parts) == 3:
        return verb, parts[1].lower(), parts[2].lower(), None
    if verb == "PUT" and len(parts) == 4:
        return verb, parts[1].lower(), parts[2].lower(), parts[3].lower()
    raise InputError(f"cannot encode step {line!r}: expected 'PICK robot obj' or "
                     "'PUT robot obj target'")


def encode_plan(spec: TaskSpec, plan: list[str]) -> list[Subgoal]:
    """h(·) over a whole plan: numeric subgoals predicted from the symbolic state, which
    is rolled forward along the plan (stack heights grow as items are put)."""
    arms = arm_names(spec.task)
    rest = rest_poses(spec.task)
    # predicted top-face centre of every surface, updated as the plan stacks things
    tops: dict[str, np.ndarray] = {}
    for name in spec.objects:
        x, y = spec.positions[name]
        tops[name] = np.array([x, y, TABLE_TOP + 2 * half_height(name)])
    tops["cutting_board"] = np.array([BOARD_CENTER[0], BOARD_CENTER[1],
                                      BOARD_CENTER[2] + BOARD_HALF[2]])
    for slot in SLOT_OFFSETS:
        tops[slot] = np.array(slot_position(slot))
    out = []
    for k, line in enumerate(plan):
        verb, robot, obj, target = parse_step(line)
        if robot not in arms:
            raise InputError(f"step {k + 1} ({line}): robot {robot!r} is not in this scene "
                             f"(robots: {', '.join(arms)})")
        if obj not in tops or obj in SLOT_OFFSETS or obj == "cutting_board":
            raise InputError(f"step {k + 1} ({line}): {obj!r} is not an item of this scene")
        if target is not None and target not in tops:
            raise InputError(f"step {k + 1} ({line}): target {target!r} is not in this scene")
        i = arms.index(robot)
        if verb == "PICK":
            point = tops[obj].copy()
        else:
            base = tops[target]
            point = np.array([base[0], base[1], base[2] + 2 * half_height(obj) + RELEASE_GAP])
            tops[obj] = np.array([base[0], base[1], base[2] + 2 * half_height(obj)])
        g = rest.copy()
        g[i] = point
        out.append(Subgoal(k, verb, robot, obj, target, g.reshape(-1), point, i))
    return out


def numeric_state(tools: np.ndarray, subgoal: Subgoal | None, positions: dict,
                  done: bool) -> np.ndarray:
    """s_t: tools (6), the subgoal's object (3), its target (3), completed flag (1)."""
    s = np.zeros(STATE_DIM, np.float32)
    s[:6] = np.asarray(tools, np.float32).reshape(-1)
    if subgoal is not None:
        s[6:9] = positions[subgoal.obj]
        s[9:12] = positions[subgoal.target] if subgoal.target else positions[subgoal.obj]
    s[12] = 1.0 if done else 0.0
    return s


def paper_state(tools: np.ndarray, objects: tuple[str, ...], positions: dict,
                done: bool) -> np.ndarray:
    """The paper's s_t: tools (6), each object of ``objects`` at its slot (3 each, zero-padded
    to MAX_OBJECTS), completed flag (1)."""
    if len(objects) > MAX_OBJECTS:
        raise InputError(f"the paper's state holds {MAX_OBJECTS} objects, not {len(objects)}")
    s = np.zeros(OBS_DIMS["paper"], np.float32)
    s[:6] = np.asarray(tools, np.float32).reshape(-1)
    for k, name in enumerate(objects):
        s[6 + 3 * k:9 + 3 * k] = positions[name]
    s[-1] = 1.0 if done else 0.0
    return s


def distance(tools: np.ndarray, subgoal: Subgoal) -> float:
    """d_t = || s^r_t - g_t ||: both arms' tools against the numeric subgoal."""
    return float(np.linalg.norm(np.asarray(tools).reshape(-1) - subgoal.g))
