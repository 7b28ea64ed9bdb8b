"""Cube sorting, symbolically: RoCoBench's sorting task (three arms on a line of seven panels)
as a problem generator, PDDL problems in ``domains/cube-sorting.pddl``'s terms and exact
optimal plans (the shortest, and among them the one whose arms can work at once the most).

RoCo's facts (``rocobench/envs/task_sort.py`` and ``task_sort.xml``): panels 1-7 at
x = -1.12, -0.8, -0.4, 0, 0.4, 0.8, 1.2 (y = 0.5); Alice (UR5e, Robotiq) reaches panels 1-3,
Bob (Panda) 3-5, Chad (UR5e, suction) 5-7; the blue square goes on panel 2, the pink polygon on
panel 4, the yellow trapezoid on panel 6. RoCo starts each cube at a panel's centre, turned at
random, on a panel far from its target (:data:`ROCO_START`), so every RoCo episode needs three
handovers or more.

Content-disjoint splits by construction: there are only 18 RoCo layouts and 209 unsorted
layouts in all, so a seed's split (:mod:`sgdt.symbolic.splits`) decides which layouts it may
draw. RoCo's layouts are never trained on (a third of them validate, two thirds test); every
other layout belongs to one split by a hash of its content (3 : 1 : 1 train : validation :
test). Seeds outside the three splits draw from every layout.
"""

from __future__ import annotations

import hashlib
import itertools
import math
from collections import deque
from functools import lru_cache


from sgdt.errors import InputError
from sgdt.symbolic.plan import Plan, Step
from sgdt.symbolic.tasks import TaskFamily, TaskSpec, from_fields, layout_lines, seeded

PANELS = tuple(f"panel{i}" for i in range(1, 8))
PANEL_XY = dict(zip(PANELS, ((-1.12, 0.5), (-0.8, 0.5), (-0.4, 0.5), (0.0, 0.5), (0.4, 0.5),
                             (0.8, 0.5), (1.2, 0.5))))
SORT_ROBOTS = ("alice", "bob", "chad")
REACH = {"alice": PANELS[0:3], "bob": PANELS[2:5], "chad": PANELS[4:7]}
CUBES = ("blue_square", "pink_polygon", "yellow_trapezoid")
TARGETS = {"blue_square": "panel2", "pink_polygon": "panel4", "yellow_trapezoid": "panel6"}
GOAL = tuple(TARGETS[c] for c in CUBES)  # RoCo's goal state, in CUBES order
# RoCo's sample_initial_scene: the panels each cube may start on (x > 0.15; x < -0.7 or
# x > 0.9; x < -0.15), drawn in this order without sharing a panel.
ROCO_START = {"blue_square": ("panel5", "panel6", "panel7"),
              "pink_polygon": ("panel1", "panel2", "panel7"),
              "yellow_trapezoid": ("panel1", "panel2", "panel3")}
# the layout rules: RoCo's draws; any placement; far (any placement in which some cube starts
# where only the arm at the other end reaches, so it is handed over twice)
LAYOUTS = ("roco", "any", "far")


def roco_layout(start: dict[str, str]) -> bool:
    """Whether the cubes' start panels are one RoCo's rule draws."""
    return all(start[c] in ROCO_START[c] for c in CUBES) and len(set(start.values())) == 3


def layout_split(start: dict[str, str]) -> str:
    """The split a layout (cube -> start panel) belongs to, by its content alone."""
    digest = hashlib.sha256(",".join(as_state(start)).encode()).digest()[0]
    if roco_layout(start):
        return "validation" if digest % 3 == 0 else "test"
    return ("train", "train", "train", "validation", "test")[digest % 5]


def as_state(start: dict[str, str]) -> "State":
    """A layout (cube -> panel) as the searches' state: each cube's panel, in CUBES order."""
    return tuple(start[c] for c in CUBES)


def mirrored(start: dict[str, str]) -> dict[str, str]:
    """The layout seen from the table's other end: panel i for 8 - i, alice for chad, and the
    square and the trapezoid swapped (their targets, panels 2 and 6, swap too), so its
    problem is this one with every name changed and its plans this one's, renamed."""
    flip = {p: PANELS[len(PANELS) - 1 - k] for k, p in enumerate(PANELS)}
    return {"blue_square": flip[start["yellow_trapezoid"]],
            "pink_polygon": flip[start["pink_polygon"]],
            "yellow_trapezoid": flip[start["blue_square"]]}


def content_key(start: dict[str, str]) -> tuple[str, ...]:
    """A layout's planning problem up to renaming: the same for a layout and its mirror
    (:func:`mirrored`)."""
    return min(as_state(start), as_state(mirrored(start)))


def far_cubes(start: dict[str, str]) -> list[str]:
    """The cubes that need two handovers whatever the plan: no arm that shares a panel with an
    arm reaching the cube's target reaches where it starts (the square on panel 6 or 7, the
    trapezoid on panel 1 or 2)."""
    return [c for c in CUBES
            if not any(start[c] in REACH[r] for r in SORT_ROBOTS
                       if set(REACH[r]) & _neighbour_reach(TARGETS[c]))]


def _neighbour_reach(panel: str) -> set[str]:
    """The panels of the arms that reach ``panel``."""
    return {p for r in SORT_ROBOTS if panel in REACH[r] for p in REACH[r]}


def all_layouts(rule: str) -> list[dict[str, str]]:
    """Every layout the rule draws (``any``: every placement with at least one cube to move;
    ``far``: those with a cube handed over twice, :func:`far_cubes`)."""
    if rule not in LAYOUTS:
        raise InputError(f"unknown sorting layout {rule!r}; known: {', '.join(LAYOUTS)}")
    found = []
    for panels in itertools.permutations(PANELS, len(CUBES)):
        start = dict(zip(CUBES, panels))
        if rule == "roco" and not roco_layout(start) or rule == "far" and not far_cubes(start):
            continue
        if all(start[c] == TARGETS[c] for c in CUBES):
            continue  # nothing to sort
        found.append(start)
    return found


def _seed_split(seed: int) -> str | None:
    from sgdt.symbolic.splits import SPLITS  # the splits module reads the families' keys

    return next((name for name, seeds in SPLITS.items() if seed in seeds), None)


def sort(seed: int = 0, layout: str = "any") -> TaskSpec:
    """A sorting episode: the cubes' start panels drawn by ``layout`` (``roco``: RoCo's rule;
    ``any``: any placement with a cube to move; ``far``: a cube handed over twice) among the
    layouts of the seed's split, each cube at its panel's centre, turned at random as RoCo
    turns it."""
    rng = seeded(seed)
    split = _seed_split(seed)
    choices = [s for s in all_layouts(layout) if split is None or layout_split(s) == split]
    if not choices:
        raise InputError(f"no {layout!r} sorting layout belongs to the {split} split: RoCo's "
                         "layouts are held out for validation and test; training seeds draw "
                         "--layout any")
    start = choices[int(rng.integers(len(choices)))]
    positions = {c: PANEL_XY[start[c]] for c in CUBES}
    yaw = {c: round(float(rng.uniform(-math.pi, math.pi)), 4) for c in CUBES}
    return TaskSpec("sort", CUBES, {}, positions, seed, layout, 0, yaw)


def panel_at(xy: tuple[float, float]) -> str:
    """The panel nearest a table point."""
    return min(PANELS, key=lambda p: math.dist(PANEL_XY[p], xy))


def start_panels(spec: TaskSpec) -> dict[str, str]:
    return {c: panel_at(spec.positions[c]) for c in CUBES}


def sort_pddl(spec: TaskSpec, targets: dict[str, str] | None = None) -> str:
    """The episode's problem; ``targets`` (cube -> panel) replaces RoCo's goal (the planner's
    training problems that teach it to read the goal, :meth:`Sort.goal_variant`)."""
    targets = targets or TARGETS
    start = start_panels(spec)
    init = [f"(gripper-free {r})" for r in SORT_ROBOTS]
    init += [f"(reaches {r} {p})" for r in SORT_ROBOTS for p in REACH[r]]
    init += [f"(on {c} {start[c]})" for c in CUBES]
    init += [f"(clear {p})" for p in PANELS if p not in start.values()]
    moves = ", ".join(f"{c} {start[c]} -> {targets[c]}" for c in CUBES)
    return "\n".join([
        f"; Cube sorting (start -> target): {moves}",
        *layout_lines(spec),
        f"(define (problem {spec.name})",
        "  (:domain cube-sorting)",
        "  (:objects",
        f"    {' '.join(SORT_ROBOTS)} - robot",
        f"    {' '.join(PANELS)} - panel",
        f"    {' '.join(CUBES)} - cube)",
        "  (:init",
        *[f"    {a}" for a in init],
        "  )",
        "  (:goal (and",
        *[f"    (on {c} {targets[c]})" for c in CUBES],
        "  )))",
        "",
    ])


# A state: for each cube of CUBES, its panel or ("held", robot)
State = tuple


def _moves(state: State):
    """(step, next state) for every applicable action, in a fixed order (cube, robot, panel)."""
    where = dict(zip(CUBES, state))
    busy = {w[1] for w in state if isinstance(w, tuple)}
    taken = {w for w in state if isinstance(w, str)}
    for k, cube in enumerate(CUBES):
        at = where[cube]
        for robot in SORT_ROBOTS:
            if isinstance(at, str):
                if robot not in busy and at in REACH[robot]:
                    yield (Step("pick", (robot, cube, at)),
                           state[:k] + (("held", robot),) + state[k + 1:])
            elif at[1] == robot:
                for panel in REACH[robot]:
                    if panel not in taken:
                        yield (Step("put", (robot, cube, panel)),
                               state[:k] + (panel,) + state[k + 1:])


@lru_cache(maxsize=1)
def _predecessors() -> dict:
    """Every state's predecessors (the states one action before it)."""
    locations = [*PANELS, *(("held", r) for r in SORT_ROBOTS)]
    before: dict = {}
    for state in itertools.product(locations, repeat=len(CUBES)):
        panels = [w for w in state if isinstance(w, str)]
        holders = [w[1] for w in state if not isinstance(w, str)]
        if len(set(panels)) == len(panels) and len(set(holders)) == len(holders):
            for _, after in _moves(state):
                before.setdefault(after, []).append(state)
    return before


@lru_cache(maxsize=16)
def _to_goal(goal: State) -> dict:
    """Every state's distance (in actions) to ``goal`` (each cube's panel): a backward search
    over the whole state space (a cube on one of 7 panels or in one of 3 grippers: under a
    thousand states)."""
    before = _predecessors()
    dist, queue = {goal: 0}, deque([goal])
    while queue:
        state = queue.popleft()
        for prior in before.get(state, ()):
            if prior not in dist:
                dist[prior] = dist[state] + 1
                queue.append(prior)
    return dist


_ROBOT = {r: i for i, r in enumerate(SORT_ROBOTS)}
_PANEL = {p: len(SORT_ROBOTS) + i for i, p in enumerate(PANELS)}


@lru_cache(maxsize=200_000)
def _fastest(state: State, ready: tuple[int, ...], last: str | None,
             goal: State) -> tuple:
    """(makespan, switches, steps) of the best shortest plan from ``state``: ``ready`` is the
    round from which each robot and each panel is free again (relative to the earliest), as
    :func:`sgdt.symbolic.schedule.schedule` starts a step once the steps before it that share
    its arm or its panel are done (what unified-planning's deordering keeps ordered here)."""
    dist = _to_goal(goal)
    if dist[state] == 0:
        return max(ready), 0, ()
    best = None
    for step, after in _moves(state):
        if dist.get(after) != dist[state] - 1:
            continue  # only steps on a shortest plan: length first, as Fast Downward's optimum
        robot, cube, panel = step.args
        i, j = _ROBOT[robot], _PANEL[panel]
        begin = max(ready[i], ready[j])
        nxt = list(ready)
        nxt[i] = nxt[j] = begin + 1
        low = min(nxt)
        span, switches, rest = _fastest(after, tuple(r - low for r in nxt), cube, goal)
        found = (span + low, switches + int(last is not None and cube != last), (step, *rest))
        if best is None or found[:2] < best[:2]:
            best = found
    return best


def fastest_plan(state: State, goal: State = GOAL) -> Plan:
    """A shortest plan from ``state`` to ``goal`` (default RoCo's) whose steps of different
    arms overlap the most: the least makespan among the shortest plans, then the fewest
    switches between cubes, then the first in action order. InputError when no plan exists."""
    if state not in _to_goal(goal):
        raise InputError("no plan sorts these cubes from this state")
    return Plan(_fastest(state, (0,) * (len(SORT_ROBOTS) + len(PANELS)), None, goal)[2])


def state_of(facts: dict[str, list[tuple[str, ...]]]) -> State:
    """The search state of a PDDL state's facts (``on`` and ``holding``)."""
    on = {c: p for c, p in facts.get("on", [])}
    held = {c: r for r, c in facts.get("holding", [])}
    missing = [c for c in CUBES if c not in on and c not in held]
    if missing:
        raise InputError(f"the state does not say where {', '.join(missing)} "
                         f"{'is' if len(missing) == 1 else 'are'}")
    return tuple(on[c] if c in on else ("held", held[c]) for c in CUBES)


def handovers(plan: Plan) -> int:
    """The plan's handovers: puts of a cube on a panel other than its target."""
    return sum(1 for s in plan if s.action == "put" and s.args[2] != TARGETS.get(s.args[1]))


class Sort(TaskFamily):
    name = "sort"
    domain = "cube-sorting"
    robots = SORT_ROBOTS
    options = ("layout",)
    gcdt_checkpoint = "sort:retrain-sort.sh"
    scene = "sgdt.tasks.sort.sim:SortScene"
    perception = "sgdt.tasks.sort.monitor:SortGrounding"
    planner_adapter = "planner-lora-sort"  # scripts/retrain/retrain-planner-sort.sh
    # chosen on validation (benchmarks/results/planner/sort-adapter-v5b-state): the shipped
    # adapter's first attempt 90 / 35 / 40 % (any, RoCo's, far layouts) against free's 30 / 10 / 25
    planner_decoding = "state"
    replan_adapter = "planner-lora-sort"  # its context reads mid-task states too ($placement)
    # every layout rule an evaluation draws (Table 1's three columns), whose problems' content
    # (up to renaming) training passes over; Table 2's rows are the first two
    evaluations = ({"layout": "roco"}, {"layout": "any"}, {"layout": "far"})
    table2_layouts = ("roco", "any")

    def generate(self, seed: int = 0, layout: str = "any", **options) -> TaskSpec:
        unknown = sorted(options)
        if unknown:
            raise InputError(f"sorting takes no {', '.join(unknown)} option (it has --layout "
                             f"{', '.join(LAYOUTS[:-1])} or {LAYOUTS[-1]})")
        return sort(seed=seed, layout=layout)

    def objects(self, spec: TaskSpec) -> tuple[str, ...]:
        return CUBES

    def problem_name(self, spec: TaskSpec) -> str:
        return f"sort-{spec.recipe or 'any'}-s{spec.seed}"

    def to_pddl(self, spec: TaskSpec) -> str:
        return sort_pddl(spec)

    def canonical_plan(self, spec: TaskSpec) -> Plan:
        """The shortest plan whose arms overlap the most (:func:`fastest_plan`)."""
        return fastest_plan(as_state(start_panels(spec)))

    def random_plan(self, spec: TaskSpec, rng) -> Plan:
        """A shortest plan drawn step by step: each step uniformly among the applicable ones
        that keep the plan shortest (the demonstrations see orders a planner may write)."""
        dist = _to_goal(GOAL)
        state: State = as_state(start_panels(spec))
        steps: list[Step] = []
        while dist[state]:
            moves = [(step, after) for step, after in _moves(state)
                     if dist.get(after) == dist[state] - 1]
            step, state = moves[int(rng.integers(len(moves)))]
            steps.append(step)
        return Plan(steps)

    def plan_from(self, facts: dict[str, list[tuple[str, ...]]]) -> Plan:
        return fastest_plan(state_of(facts))

    def goal_variant(self, spec: TaskSpec, rng) -> tuple[str, Plan]:
        """The episode's table with three other target panels, drawn uniformly among the
        distinct triples whose panels are not RoCo's (2, 4 and 6 in any order) and not the
        start itself, and its fastest plan: the same reach table and rules, but plans of
        every length, so a planner learns to read the goal where every training layout of
        RoCo's goal is short (its long ones are RoCo's own, held out). RoCo's panels in
        another order would pose an evaluation problem with the cubes renamed (or mirrored,
        alice for chad and panel i for 8 - i), which the content-disjoint splits forbid."""
        state = as_state(start_panels(spec))
        triples = [t for t in itertools.permutations(PANELS, len(CUBES))
                   if set(t) != set(GOAL) and t != state]
        goal = triples[int(rng.integers(len(triples)))]
        return sort_pddl(spec, dict(zip(CUBES, goal))), fastest_plan(state, goal)

    def from_layout(self, fields, positions, yaw, source) -> TaskSpec:
        missing = [c for c in CUBES if c not in positions]
        if missing:
            raise InputError(f"the sorting layout places no {', '.join(missing)}", source=source)
        spec = from_fields(self.name, fields, {}, positions, yaw)
        spec.order = CUBES
        return spec

    def from_facts(self, facts, source) -> TaskSpec:
        """A hand-written problem of RoCo's sorting: its cubes, panels, reach table and targets
        (anything else is refused: the scene and the plans are of that table)."""
        reach = sorted(tuple(f) for f in facts.get("reaches", []))
        if reach != sorted((r, p) for r in SORT_ROBOTS for p in REACH[r]):
            raise InputError("the problem's reaches facts are not RoCo's reach table (alice "
                             "panels 1-3, bob 3-5, chad 5-7), the one sgdt's sorting scene "
                             "has", source=source)
        unknown = sorted({p for _, p in facts.get("on", []) if p not in PANEL_XY})
        if unknown:
            raise InputError(f"no panel named {unknown[0]!r} on RoCo's sorting table "
                             f"(panel1 to panel7)", source=source)
        try:
            start = state_of(facts)
        except InputError as exc:
            raise InputError(exc.message, source=source) from None
        if any(not isinstance(p, str) for p in start):
            raise InputError("a sorting problem starts with every cube on a panel", source=source)
        if len(set(start)) != len(start):
            raise InputError("two cubes start on one panel", source=source)
        positions = {c: PANEL_XY[p] for c, p in zip(CUBES, start)}
        return TaskSpec("sort", CUBES, {}, positions, 0, None, 0, {c: 0.0 for c in CUBES})

    def prompt_key(self, spec: TaskSpec) -> tuple:
        """The planning problem up to renaming (:func:`content_key`): a training problem whose
        mirror image is an evaluation problem is passed over as that problem itself is."""
        return (spec.task, content_key(start_panels(spec)))

    def layout_key(self, spec: TaskSpec) -> tuple:
        """The scene itself: each cube lies at its panel's centre (only its yaw varies). A
        mirror image is another scene for the GCDT (other arms, other cubes, other places)."""
        return (spec.task, as_state(start_panels(spec)))
