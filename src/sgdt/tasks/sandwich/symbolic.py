"""Sandwich making, symbolically: the recipes, the problem generator (RoCoBench's layouts),
the PDDL problem in ``domains/sandwich-making.pddl``'s terms and the canonical plans."""

from __future__ import annotations

import math

import numpy as np

from sgdt.errors import InputError
from sgdt.symbolic.plan import Plan, Step
from sgdt.symbolic.tasks import (TaskFamily, TaskSpec, follow_chain, from_fields, layout_lines,
                                 seeded)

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
JITTER = 0.025


def sandwich(items: int = 6, recipe: str | None = None, change: int = 0, seed: int = 0,
             unseen: bool = False) -> TaskSpec:
    """A sandwich episode: recipe of ``items`` foods, middle shuffled, ``change`` of them
    swapped for foods outside the recipe: the other known foods, or with ``unseen`` the
    :data:`UNSEEN_FOODS`, which then lie where the foods they replace would have lain."""
    rng = seeded(seed)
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
        *layout_lines(spec),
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


class Sandwich(TaskFamily):
    name = "sandwich"
    domain = "sandwich-making"
    robots = SANDWICH_ROBOTS
    options = ("items", "recipe", "change", "unseen")
    gcdt_checkpoint = "default:retrain.sh"
    scene = "sgdt.tasks.sandwich.sim:SandwichScene"
    perception = "sgdt.tasks.sandwich.monitor:SandwichGrounding"
    # the Table 2, zero-shot and changed-item cells (known and unseen foods)
    evaluations = tuple({"items": n, "change": k, "unseen": unseen}
                        for n in (5, 6, 8) for k in (0, 1, 2, 3) for unseen in (False, True)
                        if not (k == 0 and unseen))

    def generate(self, seed: int = 0, **options) -> TaskSpec:
        unknown = sorted(set(options) - {"items", "recipe", "change", "unseen"})
        if unknown:
            raise InputError(f"sandwich making takes no {', '.join(unknown)} option")
        return sandwich(seed=seed, **options)

    def objects(self, spec: TaskSpec) -> tuple[str, ...]:
        return tuple(f for f in (*FOODS, *UNSEEN_FOODS) if f in spec.positions)

    def unseen(self, spec: TaskSpec) -> tuple[str, ...]:
        return tuple(f for f in self.objects(spec) if f in UNSEEN_FOODS)

    def problem_name(self, spec: TaskSpec) -> str:
        unseen = "u" if self.unseen(spec) else ""
        return f"sandwich-{spec.recipe}-{spec.items}-c{spec.changed}{unseen}-s{spec.seed}"

    def to_pddl(self, spec: TaskSpec) -> str:
        return sandwich_pddl(spec)

    def optimal_length(self, spec: TaskSpec) -> int:
        return 2 * len(spec.order)

    def canonical_plan(self, spec: TaskSpec) -> Plan:
        """Each food in recipe order, picked and put onto the one before by its owner."""
        steps = []
        for k, obj in enumerate(spec.order):
            robot = spec.owners[obj]
            target = "cutting_board" if k == 0 else spec.order[k - 1]
            steps += [Step("pick", (robot, obj)), Step("put", (robot, obj, target))]
        return Plan(steps)

    def random_plan(self, spec: TaskSpec, rng: np.random.Generator) -> Plan:
        """An arm may pick the next foods of the recipe early and hold them while the other
        arm stacks."""
        steps: list[Step] = []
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
                steps.append(Step("pick", (robot, item)))
            else:
                holding[robot] = None
                placed += 1
                steps.append(Step("put", (robot, item, target)))
        return Plan(steps)

    def plan_from(self, facts: dict[str, list[tuple[str, ...]]]) -> Plan:
        """The foods not yet in place in recipe order; a held one is put; an owner holding
        another food when its next one is due puts that food down first."""
        held = {i: r for r, i in facts.get("holding", [])}
        owner = {i: r for i, r in facts.get("belongs-to", [])}
        steps: list[Step] = []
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
                steps.append(Step("put", (held.pop(item), item, below)))
            else:
                robot = owner[item]
                other = next((i for i, r in held.items() if r == robot), None)
                if other is not None:
                    steps.append(Step("put-down", (robot, other)))
                    del held[other]
                steps += [Step("pick", (robot, item)), Step("put", (robot, item, below))]
            below = item
        return Plan(steps)

    def from_layout(self, fields, positions, yaw, source) -> TaskSpec:
        owners = {f: ("dave" if positions[f][0] < 0 else "chad") for f in positions}
        return from_fields(self.name, fields, owners, positions, yaw)

    def from_facts(self, facts, source) -> TaskSpec:
        owners = {obj: robot for obj, robot in facts.get("belongs-to", [])}
        after = {f: s for f, s in facts.get("next-item", [])}  # each item's one predecessor
        order = follow_chain({s: f for f, s in after.items()}, "cutting_board", len(FOODS))
        sides = {"dave": list(LEFT_PANELS), "chad": list(RIGHT_PANELS)}
        positions = {}
        # the foods the problem declares an owner for (all of them, in generated problems)
        foods = [f for f in (*FOODS, *UNSEEN_FOODS) if f in owners] or list(FOODS)
        for food in foods:
            robot = owners.get(food, "chad")
            if not sides[robot]:
                raise InputError(f"too many foods on {robot}'s side of the table", source=source)
            positions[food] = sides[robot].pop(0)
        return TaskSpec("sandwich", tuple(order), {f: owners.get(f, "chad") for f in foods},
                        positions, 0, None, 0, {f: 0.0 for f in foods})

    def layout_key(self, spec: TaskSpec) -> tuple:
        """The prompt's content and the grid cell each object was drawn near (the jitter
        within a cell is continuous and never repeats)."""
        cells = LEFT_PANELS + RIGHT_PANELS
        near = tuple(sorted((obj, min(range(len(cells)), key=lambda i: math.dist(cells[i], xy)))
                            for obj, xy in spec.positions.items()))
        return (*self.prompt_key(spec), near)
