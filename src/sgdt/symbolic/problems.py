"""Problem generator for the two RoCoBench tasks, as PDDL the shipped domains read.

A :class:`TaskSpec` is the single description of an episode: the simulator builds its
scene from the same spec, so the PDDL problem and the scene always agree. The layout is
also written into the PDDL as ``; sgdt-layout`` comments, so a problem file alone is
enough to rebuild its scene (:func:`sgdt.symbolic.problem.spec_of` reads it back).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sgdt.errors import InputError
from sgdt.symbolic.plan import Plan, Step

FOODS = ("bread_slice1", "bread_slice2", "bacon", "cheese", "tomato", "cucumber", "ham",
         "beef_patty")
RECIPES = {
    "bacon": ("bread_slice1", "bacon", "cheese", "tomato", "bread_slice2"),
    "vegetarian": ("bread_slice1", "cheese", "tomato", "cucumber", "bread_slice2"),
    "beef_patty": ("bread_slice1", "beef_patty", "cheese", "tomato", "bread_slice2"),
    "ham": ("bread_slice1", "ham", "cheese", "tomato", "cucumber", "bread_slice2"),
    "full": ("bread_slice1", "bacon", "cheese", "tomato", "cucumber", "ham", "beef_patty",
             "bread_slice2"),
}
RECIPES_BY_SIZE = {5: ("bacon", "vegetarian", "beef_patty"), 6: ("ham",), 8: ("full",)}
# Foods that no training episode contains (other shapes, sizes and masses: see
# sgdt.sim.layout.SHAPES): ``--change K --unseen`` swaps K recipe items for them.
UNSEEN_FOODS = ("lettuce", "onion_rings", "fried_egg", "avocado")
# RoCoBench panels (z = 0.2): Dave reaches the left (x < 0), Chad the right (x > 0).
LEFT_PANELS = tuple((x, y) for x in (-0.8, -0.6, -0.4) for y in (0.4, 0.6))
RIGHT_PANELS = tuple((x, y) for x in (0.4, 0.6, 0.8, 1.0) for y in (0.4, 0.6))
SANDWICH_ROBOTS = ("chad", "dave")  # chad: right side, dave: left side

GROCERIES = ("apple", "banana", "milk", "soda_can", "bread", "cereal")
GROCERY_CELLS = tuple((x, y) for x in (-0.05, -0.25, -0.5, -0.75) for y in (0.4, 0.6))
GROCERY_ROBOTS = ("alice", "bob")
# RoCoBench's grocery robot bases, which the paper's closest-first packing rule measures
# from. They are RoCo's, not where the arms of sgdt's PyBullet scene stand (sgdt.sim.layout.ARMS):
# the rule, and so every generated packing order, is the paper's.
ROCOBENCH_BASES = {"alice": (-0.2, -0.07, 0.15), "bob": (-0.2, 1.05, 0.1)}
# The bin's slots, in the order the canonical plan fills them: front row first, left to right
# (bin-relative x -0.2, 0, 0.2).
BIN_SLOTS = ("bin_front_left", "bin_front_middle", "bin_front_right", "bin_back_left",
             "bin_back_middle", "bin_back_right")
JITTER = 0.025


@dataclass
class TaskSpec:
    """One episode of a task: which objects, where they lie, who handles what, in what order."""

    task: str  # "sandwich" or "grocery"
    order: tuple[str, ...]  # recipe bottom-to-top, or packing order
    owners: dict[str, str]  # object -> robot that handles it
    positions: dict[str, tuple[float, float]]  # object -> table xy
    seed: int = 0
    recipe: str | None = None
    changed: int = 0
    yaw: dict[str, float] = field(default_factory=dict)

    @property
    def items(self) -> int:
        return len(self.order)

    @property
    def domain(self) -> str:
        return "sandwich-making" if self.task == "sandwich" else "grocery-packing"

    @property
    def robots(self) -> tuple[str, str]:
        return SANDWICH_ROBOTS if self.task == "sandwich" else GROCERY_ROBOTS

    @property
    def objects(self) -> tuple[str, ...]:
        if self.task == "grocery":
            return GROCERIES
        return tuple(f for f in (*FOODS, *UNSEEN_FOODS) if f in self.positions)

    @property
    def unseen(self) -> tuple[str, ...]:
        """The foods of this episode that no training episode contains."""
        return tuple(f for f in self.objects if f in UNSEEN_FOODS)

    @property
    def optimal_length(self) -> int:
        return 2 * len(self.order)

    @property
    def name(self) -> str:
        if self.task == "sandwich":
            unseen = "u" if self.unseen else ""
            return f"sandwich-{self.recipe}-{self.items}-c{self.changed}{unseen}-s{self.seed}"
        return f"grocery-s{self.seed}"

    @property
    def key(self) -> tuple:
        """Everything that makes the episode what it is, hashable: equal keys, equal scenes."""
        return (self.task, self.order, tuple(sorted(self.owners.items())),
                tuple(sorted(self.positions.items())), self.seed, self.recipe, self.changed,
                tuple(sorted(self.yaw.items())))

    def to_pddl(self) -> str:
        return sandwich_pddl(self) if self.task == "sandwich" else grocery_pddl(self)


def _rng(seed: int) -> np.random.Generator:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InputError(f"the seed must be a non-negative integer, not {seed!r}")
    return np.random.default_rng(seed)


def sandwich(items: int = 6, recipe: str | None = None, change: int = 0, seed: int = 0,
             unseen: bool = False) -> TaskSpec:
    """A sandwich episode: recipe of ``items`` foods, middle shuffled, ``change`` of them
    swapped for foods outside the recipe: the other known foods, or with ``unseen`` the
    :data:`UNSEEN_FOODS`, which then lie where the foods they replace would have lain."""
    rng = _rng(seed)
    if recipe is None:
        if items not in RECIPES_BY_SIZE:
            raise InputError(f"sandwich recipes have 5, 6 or 8 items, not {items}")
        choices = RECIPES_BY_SIZE[items]
        recipe = choices[int(rng.integers(len(choices)))]
    if recipe not in RECIPES:
        raise InputError(f"unknown recipe {recipe!r}; known: {', '.join(RECIPES)}")
    base = RECIPES[recipe]
    if len(base) != items:
        raise InputError(f"recipe {recipe!r} has {len(base)} items, not {items}")
    middle = list(base[1:-1])
    outside = list(UNSEEN_FOODS) if unseen else [f for f in FOODS if f not in base]
    kind = "unseen foods" if unseen else "foods outside it"
    if not 0 <= change <= min(len(middle), len(outside)):
        raise InputError(f"--change {change}: recipe {recipe!r} has {len(middle)} middle items "
                         f"and {len(outside)} {kind}, so at most "
                         f"{min(len(middle), len(outside))} can change")
    replaced = {}  # known food -> the unseen food that takes its place
    if change:
        swap_out = rng.choice(len(middle), size=change, replace=False)
        swap_in = rng.choice(len(outside), size=change, replace=False)
        for i, j in zip(swap_out, swap_in):
            if unseen:
                replaced[middle[int(i)]] = outside[int(j)]
            middle[int(i)] = outside[int(j)]
    rng.shuffle(middle)
    order = (base[0], *middle, base[-1])
    # Four foods on each side, each within JITTER of a panel drawn without replacement.
    left = [LEFT_PANELS[int(i)] for i in rng.choice(len(LEFT_PANELS), 4, replace=False)]
    right = [RIGHT_PANELS[int(i)] for i in rng.choice(len(RIGHT_PANELS), 4, replace=False)]
    foods = list(FOODS)
    rng.shuffle(foods)
    positions, owners = {}, {}
    for food, (x, y), side in zip(foods, left + right, ["dave"] * 4 + ["chad"] * 4):
        dx, dy = rng.uniform(-JITTER, JITTER, 2)
        food = replaced.get(food, food)
        positions[food] = (round(x + dx, 4), round(y + dy, 4))
        owners[food] = side
    return TaskSpec("sandwich", order, owners, positions, seed, recipe, change,
                    {f: 0.0 for f in positions})


def grocery(seed: int = 0) -> TaskSpec:
    """A grocery episode: six items on grid cells; alternate turns, closest item first."""
    rng = _rng(seed)
    cells = [GROCERY_CELLS[int(i)] for i in rng.choice(len(GROCERY_CELLS), 6, replace=False)]
    positions, yaw = {}, {}
    for item, (x, y) in zip(GROCERIES, cells):
        dx, dy = rng.uniform(-JITTER, JITTER, 2)
        positions[item] = (round(x + dx, 4), round(y + dy, 4))
        yaw[item] = round(float(rng.uniform(-math.pi, math.pi)), 4)
    order, owners = closest_first(positions)
    return TaskSpec("grocery", order, owners, positions, seed, yaw=yaw)


def closest_first(positions: dict[str, tuple[float, float]], first: str = "alice"
                  ) -> tuple[tuple[str, ...], dict]:
    """The paper's grocery rule: Alice and Bob alternate, Alice first (or ``first``), each
    taking the item closest (in xy) to its own base among those left."""
    left, order, owners = dict(positions), [], {}
    turns = GROCERY_ROBOTS if first == GROCERY_ROBOTS[0] else GROCERY_ROBOTS[::-1]
    for turn in range(len(positions)):
        robot = turns[turn % 2]
        bx, by, _ = ROCOBENCH_BASES[robot]
        item = min(sorted(left), key=lambda k: math.hypot(left[k][0] - bx, left[k][1] - by))
        order.append(item)
        owners[item] = robot
        del left[item]
    return tuple(order), owners


def generate(task: str, **kwargs) -> TaskSpec:
    """``generate("sandwich", items=8, seed=3)`` or ``generate("grocery", seed=3)``."""
    if task == "sandwich":
        return sandwich(**kwargs)
    if kwargs.get("unseen"):
        raise InputError("unseen foods change sandwich recipes; grocery has no recipe")
    if task == "grocery":
        return grocery(**{k: v for k, v in kwargs.items() if k == "seed"})
    raise InputError(f"unknown task {task!r}; expected 'sandwich' or 'grocery'")


def _layout_lines(spec: TaskSpec) -> list[str]:
    head = (f"; sgdt-spec task={spec.task} seed={spec.seed} recipe={spec.recipe} "
            f"changed={spec.changed} order={','.join(spec.order)}")
    lines = [head]
    for obj in spec.objects:
        x, y = spec.positions[obj]
        lines.append(f"; sgdt-layout {obj} {x} {y} {spec.yaw.get(obj, 0.0)}")
    return lines


def sandwich_pddl(spec: TaskSpec) -> str:
    chain = [(spec.order[i], "cutting_board" if i == 0 else spec.order[i - 1])
             for i in range(len(spec.order))]
    init = ["(gripper-free chad)", "(gripper-free dave)", "(top cutting_board)"]
    init += [f"(on-table {f})" for f in spec.objects]
    init += [f"(belongs-to {f} {spec.owners[f]})" for f in spec.objects]
    init += [f"(next-item {f} {s})" for f, s in chain]
    goal = [f"(on {f} {s})" for f, s in chain]
    recipe = " -> ".join(spec.order)
    return "\n".join([
        f"; Sandwich recipe (bottom to top): {recipe}",
        *_layout_lines(spec),
        f"(define (problem {spec.name})",
        "  (:domain sandwich-making)",
        "  (:objects",
        "    chad dave - robot",
        "    cutting_board - location",
        f"    {' '.join(spec.objects)} - food)",
        "  (:init",
        *[f"    {a}" for a in init],
        "  )",
        "  (:goal (and",
        *[f"    {g}" for g in goal],
        "  )))",
        "",
    ])


def grocery_pddl(spec: TaskSpec) -> str:
    init = ["(gripper-free alice)", "(gripper-free bob)", "(packed bin)"]
    init += [f"(slot-free {s})" for s in BIN_SLOTS]
    init += [f"(on-table {i})" for i in GROCERIES]
    init += [f"(belongs-to {i} {spec.owners[i]})" for i in GROCERIES]
    init += [f"(after {i} {'bin' if k == 0 else spec.order[k - 1]})"
             for k, i in enumerate(spec.order)]
    turns = ", ".join(f"{spec.owners[i]}: {i}" for i in spec.order)
    return "\n".join([
        f"; Packing order (alternate turns, closest item first): {turns}",
        *_layout_lines(spec),
        f"(define (problem {spec.name})",
        "  (:domain grocery-packing)",
        "  (:objects",
        "    alice bob - robot",
        "    bin - container",
        f"    {' '.join(BIN_SLOTS)} - slot",
        f"    {' '.join(GROCERIES)} - item)",
        "  (:init",
        *[f"    {a}" for a in init],
        "  )",
        "  (:goal (and",
        *[f"    (packed {i})" for i in spec.order],
        "  )))",
        "",
    ])


def pick(robot: str, obj: str) -> Step:
    return Step("pick", (robot, obj))


def put(robot: str, obj: str, target: str) -> Step:
    return Step("put", (robot, obj, target))


def canonical_plan(spec: TaskSpec) -> Plan:
    """The spec's natural optimal plan: each item in order, picked and put by its owner
    (sandwich: onto the previous item; grocery: into the slots front to back)."""
    steps = []
    for k, obj in enumerate(spec.order):
        robot = spec.owners[obj]
        target = ("cutting_board" if k == 0 else spec.order[k - 1]) if spec.task == "sandwich" \
            else BIN_SLOTS[k]
        steps += [pick(robot, obj), put(robot, obj, target)]
    return Plan(steps)


def random_plan(spec: TaskSpec, rng: np.random.Generator) -> Plan:
    """A random optimal plan of the spec: the demonstrations must cover every plan a planner
    may write, not only :func:`canonical_plan`. Sandwich: an arm may pick the next items of
    the recipe early and hold them while the other arm stacks; grocery: any free slot."""
    steps: list[Step] = []
    if spec.task == "grocery":
        slots = list(BIN_SLOTS)
        rng.shuffle(slots)
        for item, slot in zip(spec.order, slots):
            robot = spec.owners[item]
            steps += [pick(robot, item), put(robot, item, slot)]
        return Plan(steps)
    holding: dict[str, str | None] = {r: None for r in SANDWICH_ROBOTS}
    placed, picked = 0, 0  # items of the recipe put / picked so far, in order
    order = spec.order
    while placed < len(order):
        options = []
        nxt = order[placed]
        owner = spec.owners[nxt]
        if holding[owner] == nxt:
            target = "cutting_board" if placed == 0 else order[placed - 1]
            options.append(("PUT", owner, nxt, target))
        if picked < len(order):
            candidate = order[picked]
            robot = spec.owners[candidate]
            if holding[robot] is None:
                options.append(("PICK", robot, candidate, None))
        verb, robot, item, target = options[int(rng.integers(len(options)))]
        if verb == "PICK":
            holding[robot] = item
            picked += 1
            steps.append(pick(robot, item))
        else:
            holding[robot] = None
            placed += 1
            steps.append(put(robot, item, target))
    return Plan(steps)


def canonical_plan_from(task: str, facts: dict[str, list[tuple[str, ...]]]) -> Plan:
    """The natural optimal plan from a mid-task state (``facts``: predicate -> argument
    tuples, as :meth:`sgdt.symbolic.pddl.Task.initial_facts` gives them), in the form of
    :func:`canonical_plan`: the items not yet in place, in recipe or packing order, each
    picked and put by its owner. An item already held is put (grocery: first, as a put needs no
    turn); an owner holding another food when its next one is due puts that food down first
    and picks it again in its turn (sandwich). The planner's targets from perceived states."""
    held = {i: r for r, i in facts.get("holding", [])}
    owner = {i: r for i, r in facts.get("belongs-to", [])}
    steps: list[Step] = []
    if task == "sandwich":
        nxt = {s: f for f, s in facts.get("next-item", [])}
        on = {f: s for f, s in facts.get("on", [])}
        below, order = "cutting_board", []
        while below in nxt:
            order.append(nxt[below])
            below = nxt[below]
        below = "cutting_board"
        for item in order:
            if on.get(item) == below:  # in place
                below = item
                continue
            if item in held:
                steps.append(put(held.pop(item), item, below))
            else:
                robot = owner[item]
                other = next((i for i, r in held.items() if r == robot), None)
                if other is not None:
                    steps.append(Step("put-down", (robot, other)))
                    del held[other]
                steps += [pick(robot, item), put(robot, item, below)]
            below = item
        return Plan(steps)
    after = {p: i for i, p in facts.get("after", [])}
    packed = {i for (i,) in facts.get("packed", [])}
    free = [s for s in BIN_SLOTS if (s,) in set(facts.get("slot-free", []))]
    for item, robot in sorted(held.items(), key=lambda kv: kv[0]):
        steps.append(put(robot, item, free.pop(0)))
        packed.add(item)
    current = "bin"
    while current in after:
        current = after[current]
        if current not in packed:
            robot = owner[current]
            steps += [pick(robot, current), put(robot, current, free.pop(0))]
    return Plan(steps)
