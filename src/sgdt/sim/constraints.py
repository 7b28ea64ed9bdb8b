"""The rule-based constraint checker: every action passes it before the simulator runs it.

Rules live in ``rules/<task>.toml`` (one readable file per task; a family's scene may name
another: :meth:`sgdt.sim.tasks.SceneTask.rules_file`). Each rule that changes
an action says so; the env reports the list in ``info["constraints"]``. Order: finite
numbers, workspace box, minimum height, maximum step, minimum distance between the arms (each
pair of them), IK feasibility, collisions of the arms' joint waypoints
(:mod:`sgdt.sim.collision`).
"""

from __future__ import annotations

import itertools
import math
import numbers
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from sgdt.errors import InputError
from sgdt.sim.tasks import scene_task

RULE_KEYS = {"max_step": float, "min_height": float, "min_arm_distance": float, "ik": bool}
# optional rules and their defaults (rule files written before them stay valid)
OPTIONAL_KEYS = {"collision": (bool, False), "collision_margin": (float, 0.003),
                 "collision_lift": (float, 0.05), "collision_resolution": (float, 0.0)}


@dataclass
class Rules:
    task: str
    max_step: float
    min_height: float
    min_arm_distance: float
    ik: bool
    workspace: dict[str, np.ndarray]  # robot -> (3, 2) lows and highs
    source: str = ""
    collision: bool = False
    collision_margin: float = 0.003
    collision_lift: float = 0.05
    # metres: 0 checks the IK waypoints alone; r > 0 checks the joint path from where each arm
    # is through its waypoints, at configurations close enough that no point of an arm moves
    # more than about r from one to the next (sgdt.sim.collision.CollisionWorld.check_path)
    collision_resolution: float = 0.0


def rules_path(task: str) -> Path:
    """The constraint rules a task's scene names (the shipped ``rules/<task>.toml``)."""
    return scene_task(task).rules_file()


def load_rules(task: str, path: str | Path | None = None, robots: tuple[str, ...] = ()) -> Rules:
    """Read and check a rule file; any problem is an InputError naming the file and key."""
    path = Path(path) if path else rules_path(task)
    src = str(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError("constraint rule file not found", source=src) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read the rule file: {exc}", source=src) from None
    except tomllib.TOMLDecodeError as exc:
        # Python 3.11's TOMLDecodeError has no lineno yet; its message ends "(at line N, ...)"
        found = re.search(r"at line (\d+)", str(exc))
        line = getattr(exc, "lineno", None) or (int(found.group(1)) if found else None)
        raise InputError(f"not valid TOML: {exc}", source=src, line=line) from None
    if data.get("task") != task:
        raise InputError(f"task = {data.get('task')!r}, expected {task!r}", source=src)
    rules = data.get("rules")
    if not isinstance(rules, dict):
        raise InputError("missing [rules] table", source=src)
    unknown = set(rules) - set(RULE_KEYS) - set(OPTIONAL_KEYS)
    if unknown:
        raise InputError(f"unknown rule(s) {', '.join(sorted(unknown))}; known: "
                         f"{', '.join([*RULE_KEYS, *OPTIONAL_KEYS])}", source=src)
    values = {}
    kinds = {**RULE_KEYS, **{k: kind for k, (kind, _) in OPTIONAL_KEYS.items()}}
    for key, kind in kinds.items():
        if key not in rules:
            if key in OPTIONAL_KEYS:
                values[key] = OPTIONAL_KEYS[key][1]
                continue
            raise InputError(f"rule {key!r} is missing from [rules]", source=src)
        value = rules[key]
        if kind is float and (isinstance(value, bool) or not isinstance(value, (int, float))
                              or not math.isfinite(value) or value < 0):
            raise InputError(f"rule {key!r} must be a non-negative number, got {value!r}",
                             source=src)
        if kind is bool and not isinstance(value, bool):
            raise InputError(f"rule {key!r} must be true or false, got {value!r}", source=src)
        if kind is int and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
            raise InputError(f"rule {key!r} must be a whole number of 1 or more, got {value!r}",
                             source=src)
        values[key] = float(value) if kind is float else value
    boxes = {}
    spaces = data.get("workspace", {})
    for robot in robots or tuple(spaces):
        box = spaces.get(robot)
        if not isinstance(box, dict):
            raise InputError(f"missing [workspace.{robot}]", source=src)
        rows = []
        for axis in "xyz":
            pair = box.get(axis)
            if (not isinstance(pair, list) or len(pair) != 2
                    or not all(isinstance(v, (int, float)) for v in pair) or pair[0] >= pair[1]):
                raise InputError(f"workspace.{robot}.{axis} must be [low, high] with low < high,"
                                 f" got {pair!r}", source=src)
            rows.append(pair)
        boxes[robot] = np.array(rows, float)
    return Rules(task, values["max_step"], values["min_height"], values["min_arm_distance"],
                 values["ik"], boxes, src, values["collision"], values["collision_margin"],
                 values["collision_lift"], values["collision_resolution"])


def close(a: np.ndarray, b: np.ndarray) -> bool:
    """``np.allclose(a, b)`` for finite arrays, without its overhead (several per step)."""
    return bool((np.abs(a - b) <= 1e-8 + 1e-5 * np.abs(b)).all())


IKCheck = Callable[[int, np.ndarray], bool]
# targets (arms, 3) -> what the arms' joint waypoints towards them would hit: (kind, arm index,
# link, other) for each pair closer than the margin; for an arm-arm pair, ``other`` is
# "<other arm>.<link>"
CollisionCheck = Callable[[np.ndarray], list]
_COUNT = {1: "one", 2: "two", 3: "three", 4: "four"}


def yielder_of(i: int, j: int, acting) -> int:
    """Of two arms too close, the one that gives way: the one that is not acting, or the later
    one when neither acts. ``acting``: the acting arm's index, or the acting arms' indices in
    order of priority (parallel execution: of two acting arms the later in it yields)."""
    order = [] if acting is None else [acting] if isinstance(acting, numbers.Integral) \
        else list(acting)
    if i in order and j in order:
        return i if order.index(i) > order.index(j) else j
    return j if i in order else i if j in order else max(i, j)


class ConstraintChecker:
    """Vets an action (every tool's next target, 3 numbers per arm) given where the tools are."""

    def __init__(self, rules: Rules, robots: tuple[str, ...],
                 ik_check: Optional[IKCheck] = None,
                 collision_check: Optional[CollisionCheck] = None):
        self.rules, self.robots, self.ik_check = rules, tuple(robots), ik_check
        self.collision_check = collision_check

    def check(self, action, tools: np.ndarray, acting=None) -> tuple[np.ndarray, list[str]]:
        """The action made safe, and what each rule changed. ``acting``: the acting arm's
        index (the others yield to it), or the acting arms' indices in order of priority."""
        r = self.rules
        n = len(self.robots)
        size = f"{3 * n} numbers ({_COUNT.get(n, n)} tools' xyz)"
        current = np.asarray(tools, float).reshape(n, 3)
        try:
            raw = np.asarray(action, float).reshape(-1)
        except (TypeError, ValueError):
            raise InputError(f"an action is {size}, not "
                             f"{type(action).__name__} {str(action)[:40]!r}") from None
        changes: list[str] = []
        if raw.shape != (3 * n,):
            raise InputError(f"an action has {size}, got {raw.size}")
        target = raw.reshape(n, 3).copy()
        bad = ~np.isfinite(target)
        if bad.any():
            target[bad] = current[bad]
            changes.append(f"nonfinite: {int(bad.sum())} value(s) replaced by the current "
                           "position")
        for i, robot in enumerate(self.robots):
            box = r.workspace[robot]
            clipped = np.clip(target[i], box[:, 0], box[:, 1])
            if not close(clipped, target[i]):
                changes.append(f"workspace: {robot} target projected into its box")
                target[i] = clipped
            if target[i, 2] < r.min_height:
                changes.append(f"min_height: {robot} raised to {r.min_height}")
                target[i, 2] = r.min_height
            step = target[i] - current[i]
            length = float(np.linalg.norm(step))
            if length > r.max_step:
                target[i] = current[i] + step * (r.max_step / length)
                changes.append(f"max_step: {robot} step {length:.3f} cut to {r.max_step}")
        for a, b in itertools.combinations(range(n), 2):  # every pair of arms, in order
            self._keep_apart(target, current, a, b, acting, changes)
        if r.ik and self.ik_check is not None:
            for i, robot in enumerate(self.robots):
                if not self.ik_check(i, target[i]):
                    target[i] = current[i]
                    changes.append(f"ik: no joint solution for {robot}; it holds its position")
        if r.collision and self.collision_check is not None:
            self._collisions(target, current, acting, changes)
        return target.reshape(-1), changes

    def _keep_apart(self, target: np.ndarray, current: np.ndarray, a: int, b: int,
                    acting, changes: list[str]) -> None:
        """The minimum distance between arms ``a`` and ``b``: the one that yields holds, or
        makes way when it stands where the other must go (then the other holds while the way
        is not clear yet). Changes ``target`` in place."""
        r = self.rules
        if np.linalg.norm(target[a] - target[b]) >= r.min_arm_distance:
            return
        yielder = yielder_of(a, b, acting)
        mover = b if yielder == a else a
        target[yielder] = current[yielder]
        changes.append(f"min_arm_distance: {self.robots[yielder]} holds its position")
        if (np.linalg.norm(target[mover] - target[yielder]) < r.min_arm_distance
                and np.linalg.norm(current[mover] - current[yielder]) >= r.min_arm_distance):
            # the idle arm stands where the acting one must go: it makes way (both holding
            # would hold for ever, as nothing else moves either), and the acting arm
            # waits while the way is not clear yet
            way = self._make_way(current[yielder], target[mover], yielder)
            if way is not None:
                target[yielder] = way
                changes.append(f"min_arm_distance: {self.robots[yielder]} makes way")
            if np.linalg.norm(target[mover] - target[yielder]) < r.min_arm_distance:
                target[mover] = current[mover]
                changes.append(f"min_arm_distance: {self.robots[mover]} holds too")

    def _make_way(self, at: np.ndarray, other: np.ndarray, i: int) -> np.ndarray | None:
        """Where arm ``i`` at ``at`` steps to, away from ``other`` (the acting arm's target)
        and upwards, by up to max_step, staying in its workspace; ``None`` if that gains no
        distance."""
        r = self.rules
        away = at - other
        away[2] = max(away[2], 0.0) + 0.5 * float(np.linalg.norm(away[:2]))  # rise as it goes
        length = float(np.linalg.norm(away))
        if length < 1e-9:
            away, length = np.array([0.0, 0.0, 1.0]), 1.0
        need = r.min_arm_distance - float(np.linalg.norm(at - other)) + 0.01
        way = at + away * (min(r.max_step, max(need, 0.0)) / length)
        box = r.workspace[self.robots[i]]
        way = np.clip(way, box[:, 0], box[:, 1])
        way[2] = max(way[2], r.min_height)
        return way if np.linalg.norm(way - other) > np.linalg.norm(at - other) + 1e-6 else None

    def _collisions(self, target: np.ndarray, current: np.ndarray, acting,
                    changes: list[str]) -> None:
        """Change ``target`` in place until the waypoints towards it hit nothing: against the
        other arm, the arm that is not acting holds (then the other too); against a fixture
        or an item, the arm's tool rises by ``collision_lift`` from where it is instead (then
        it holds). An arm already touching something when it holds stays as it is."""
        lift = np.array([0.0, 0.0, self.rules.collision_lift])
        held = [False] * len(self.robots)

        def partner(hit) -> int:  # the other arm of an arm-arm hit
            return self.robots.index(hit[3].split(".", 1)[0])

        for _ in range(2 * len(self.robots)):
            hits = self.collision_check(target)
            hits = [h for h in hits if not held[h[1]] or h[0] == "arm-arm"
                    and not held[partner(h)]]
            if not hits:
                return
            kind, i, link, other = hits[0]
            robot = self.robots[i]
            if kind == "arm-arm":
                j = partner(hits[0])
                yielder = yielder_of(i, j, acting)
                if held[yielder]:
                    yielder = j if yielder == i else i
                target[yielder], held[yielder] = current[yielder], True
                changes.append(f"collision: {robot}'s {link} would hit {other}; "
                               f"{self.robots[yielder]} holds its position")
            elif not close(target[i], current[i] + lift):
                target[i] = current[i] + lift
                changes.append(f"collision: {robot}'s {link} would hit {other}; its tool "
                               f"lifts {self.rules.collision_lift:g} m")
            else:
                target[i], held[i] = current[i], True
                changes.append(f"collision: {robot}'s {link} would hit {other} even lifted; "
                               "it holds its position")
