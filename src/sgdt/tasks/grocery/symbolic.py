"""Grocery packing, symbolically: the items, the problem generator (RoCoBench's layouts and
the paper's closest-first turns), the PDDL problem in ``domains/grocery-packing.pddl``'s terms
and the canonical plans."""

from __future__ import annotations

import math

import numpy as np

from sgdt.errors import InputError
from sgdt.symbolic.plan import Plan, Step
from sgdt.symbolic.tasks import (TaskFamily, TaskSpec, follow_chain, from_fields, layout_lines,
                                 seeded)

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


def grocery(seed: int = 0) -> TaskSpec:
    """A grocery episode: six items on grid cells; alternate turns, closest item first."""
    rng = seeded(seed)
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
        *layout_lines(spec),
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


class Grocery(TaskFamily):
    name = "grocery"
    domain = "grocery-packing"
    robots = GROCERY_ROBOTS
    gcdt_checkpoint = "grocery:retrain-grocery.sh"
    scene = "sgdt.tasks.grocery.sim:GroceryScene"
    perception = "sgdt.tasks.grocery.monitor:GroceryGrounding"

    def generate(self, seed: int = 0, **options) -> TaskSpec:
        """A grocery episode; the sandwich's recipe options are passed over (callers that
        draw both families give them alike), but unseen foods are refused."""
        unknown = sorted(set(options) - {"items", "recipe", "change", "unseen"})
        if unknown:
            raise InputError(f"grocery packing takes no {', '.join(unknown)} option")
        if options.get("unseen"):
            raise InputError("unseen foods change sandwich recipes; grocery has no recipe")
        return grocery(seed=seed)

    def objects(self, spec: TaskSpec) -> tuple[str, ...]:
        return GROCERIES

    def problem_name(self, spec: TaskSpec) -> str:
        return f"grocery-s{spec.seed}"

    def to_pddl(self, spec: TaskSpec) -> str:
        return grocery_pddl(spec)

    def optimal_length(self, spec: TaskSpec) -> int:
        return 2 * len(spec.order)

    def canonical_plan(self, spec: TaskSpec) -> Plan:
        """Each item in packing order, picked and put by its owner into the slots front row
        first."""
        steps = []
        for k, obj in enumerate(spec.order):
            robot = spec.owners[obj]
            steps += [Step("pick", (robot, obj)), Step("put", (robot, obj, BIN_SLOTS[k]))]
        return Plan(steps)

    def random_plan(self, spec: TaskSpec, rng: np.random.Generator) -> Plan:
        """The packing order into any free slots."""
        steps: list[Step] = []
        slots = list(BIN_SLOTS)
        rng.shuffle(slots)
        for item, slot in zip(spec.order, slots):
            robot = spec.owners[item]
            steps += [Step("pick", (robot, item)), Step("put", (robot, item, slot))]
        return Plan(steps)

    def plan_from(self, facts: dict[str, list[tuple[str, ...]]]) -> Plan:
        """A held item is put first (a put needs no turn), then the items not yet packed in
        packing order, into the free slots front row first."""
        held = {i: r for r, i in facts.get("holding", [])}
        owner = {i: r for i, r in facts.get("belongs-to", [])}
        steps: list[Step] = []
        after = {p: i for i, p in facts.get("after", [])}
        packed = {i for (i,) in facts.get("packed", [])}
        free = [s for s in BIN_SLOTS if (s,) in set(facts.get("slot-free", []))]
        for item, robot in sorted(held.items(), key=lambda kv: kv[0]):
            steps.append(Step("put", (robot, item, free.pop(0))))
            packed.add(item)
        current = "bin"
        while current in after:
            current = after[current]
            if current not in packed:
                robot = owner[current]
                steps += [Step("pick", (robot, current)),
                          Step("put", (robot, current, free.pop(0)))]
        return Plan(steps)

    def from_layout(self, fields, positions, yaw, source) -> TaskSpec:
        _, owners = closest_first(positions)
        return from_fields(self.name, fields, owners, positions, yaw)

    def from_facts(self, facts, source) -> TaskSpec:
        owners = {obj: robot for obj, robot in facts.get("belongs-to", [])}
        after = {i: p for i, p in facts.get("after", [])}  # each item's one predecessor
        order = follow_chain({p: i for i, p in after.items()}, "bin", len(GROCERIES))
        xs = {"alice": [-0.25, -0.05, -0.5, -0.75], "bob": [-0.25, -0.05, -0.5, -0.75]}
        rows = {"alice": 0.4, "bob": 0.6}
        positions = {}
        for item in order + [g for g in GROCERIES if g not in order]:
            robot = owners.get(item, "alice")
            positions[item] = (xs[robot].pop(0), rows[robot])
        return TaskSpec("grocery", tuple(order), {g: owners.get(g, "alice") for g in GROCERIES},
                        positions, 0, None, 0, {g: 0.0 for g in GROCERIES})

    def layout_key(self, spec: TaskSpec) -> tuple:
        """The prompt's content and the grid cell each object was drawn near (the jitter
        within a cell is continuous and never repeats)."""
        cells = GROCERY_CELLS
        near = tuple(sorted((obj, min(range(len(cells)), key=lambda i: math.dist(cells[i], xy)))
                            for obj, xy in spec.positions.items()))
        return (*self.prompt_key(spec), near)
