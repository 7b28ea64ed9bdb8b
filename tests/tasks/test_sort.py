"""Cube sorting as a task plug-in (sgdt.tasks.sort): the family's registry entry, its generator
(RoCo's layouts and any layout, split by content), its exact optimal plans against Fast
Downward's, problems read back, and the planner loop on it; and a family registered from
outside the package."""

from __future__ import annotations

import numpy as np
import pytest

from sgdt.errors import InputError
from sgdt.symbolic.plan import Plan, Step
from sgdt.symbolic.problem import Problem, spec_from_layout
from sgdt.symbolic.problems import canonical_plan, canonical_plan_from, generate
from sgdt.symbolic.splits import (held_out_problem, layout_key, problem_key, reserved_keys,
                                  split_of)
from sgdt.symbolic.tasks import TaskFamily, TaskSpec, family, family_of_domain, names, register
from sgdt.symbolic.validate import validate
from sgdt.tasks.sort.symbolic import (CUBES, PANEL_XY, REACH, ROCO_START, TARGETS, Sort,
                                      all_layouts, handovers, layout_split, mirrored,
                                      start_panels)
from conftest import ScriptedLLM, run_sgdt


def spec_at(start: dict[str, str], seed: int = 30000) -> TaskSpec:
    return TaskSpec("sort", CUBES, {}, {c: PANEL_XY[p] for c, p in start.items()}, seed, "any")


def test_the_family_is_registered_by_name_and_by_domain():
    assert "sort" in names() and isinstance(family("sort"), Sort)
    assert family_of_domain("cube-sorting") is family("sort")
    assert family("sort").robots == ("alice", "bob", "chad")
    with pytest.raises(InputError, match="unknown task 'stack'; known: sandwich, grocery, sort"):
        family("stack")


def test_roco_layouts_are_roco_rule_and_need_handovers():
    layouts = all_layouts("roco")
    assert len(layouts) == 18
    for start in layouts:
        assert all(start[c] in ROCO_START[c] for c in CUBES) and len(set(start.values())) == 3
        plan = canonical_plan(spec_at(start))
        # every cube's target is out of reach of the arms at its start: a handover at least each
        # (more where a cube waits on a shared panel another cube must pass)
        assert handovers(plan) >= 3, (start, plan.verbs())


def test_exact_plans_are_valid_and_as_short_as_fast_downwards():
    """The family's own search against the yardstick: all 18 RoCo layouts and a spread of the
    others, each plan valid in unified-planning and of Fast Downward's optimal length."""
    from sgdt.symbolic.solve import optimal_length

    every = all_layouts("any")
    sample = all_layouts("roco") + every[:: len(every) // 3]
    for start in sample:
        problem = Problem(spec_at(start))
        plan = canonical_plan(problem.spec)
        verdict = validate(problem.pddl, plan.text())
        assert verdict.valid, (start, verdict.explain())
        assert len(plan) == optimal_length(problem.pddl, 60) == problem.spec.optimal_length


def test_a_blocked_shared_panel_is_planned_around():
    # the pink polygon waits on panel3, the blue square must pass through it to reach panel2:
    # the plan clears panel3 first, and no put ever lands on a taken panel (the validator says so)
    start = {"blue_square": "panel5", "pink_polygon": "panel3", "yellow_trapezoid": "panel6"}
    problem = Problem(spec_at(start))
    plan = canonical_plan(problem.spec)
    assert validate(problem.pddl, plan.text()).valid
    first_pink = plan.verbs().index("PICK bob pink_polygon panel3")
    assert first_pink < plan.verbs().index("PUT bob blue_square panel3")


def test_the_split_decides_the_layouts_a_seed_draws():
    seen = {"train": set(), "validation": set(), "test": set()}
    for split, seeds in (("train", range(0, 400)), ("validation", range(20000, 20400)),
                         ("test", range(10000, 10400))):
        for seed in seeds:
            spec = generate("sort", seed=seed)
            start = start_panels(spec)
            assert layout_split(start) == split_of(seed)
            seen[split].add(layout_key(spec))
    assert not (seen["train"] & seen["validation"] or seen["train"] & seen["test"]
                or seen["validation"] & seen["test"])
    # training never draws a RoCo layout; asking for one is refused by name
    with pytest.raises(InputError, match="held out for validation and test"):
        generate("sort", seed=5, layout="roco")
    roco = {tuple(generate("sort", seed=s, layout="roco").positions.items())
            for s in range(10000, 10100)}
    assert len(roco) > 5
    # the splits module sees the same: a training problem shares a reserved key only as the
    # mirror image of an evaluation problem (the same problem renamed), and is passed over
    problems, _ = reserved_keys()
    assert any(k[0] == "sort" for k in problems)
    # (the evaluated layouts drawn here directly, as Table 1's three columns draw them)
    evaluated = {tuple(start_panels(generate("sort", seed=s, layout=rule)).values())
                 for rule in ("any", "roco", "far") for first in (10000, 20000)
                 for s in range(first, first + 100)}
    passed_over = 0
    for s in range(0, 300):
        spec = generate("sort", seed=s)
        start = start_panels(spec)
        mirror = tuple(mirrored(start)[c] for c in CUBES)
        assert tuple(start.values()) not in evaluated
        assert held_out_problem(spec) == (mirror in evaluated), s
        passed_over += held_out_problem(spec)
    assert 0 < passed_over < 300


def test_a_layouts_mirror_image_is_the_same_problem_renamed():
    """Seen from the table's other end (panel i for 8 - i, alice for chad, the square for the
    trapezoid), a layout's optimal plans are its mirror image's, renamed: one content key."""
    flip = {f"panel{i}": f"panel{8 - i}" for i in range(1, 8)}
    flip.update(alice="chad", chad="alice", bob="bob", blue_square="yellow_trapezoid",
                yellow_trapezoid="blue_square", pink_polygon="pink_polygon")
    family_ = Sort()
    for k, start in enumerate(all_layouts("any")):
        other = mirrored(start)
        assert mirrored(other) == start
        a, b = spec_at(start), spec_at(other)
        assert family_.prompt_key(a) == family_.prompt_key(b)
        assert (family_.layout_key(a) == family_.layout_key(b)) == (other == start)
        renamed = Plan([Step(s.action, tuple(flip[x] for x in s.args))
                        for s in canonical_plan(a)])
        assert len(renamed) == len(canonical_plan(b))
        if k % 5 == 0:  # (unified-planning's validator on every fifth layout: its cost)
            assert validate(Problem(b).pddl, renamed.text()).valid


def test_generated_problems_read_back_to_the_same_episode(tmp_path):
    spec = generate("sort", seed=10003, layout="roco")
    text = spec.to_pddl()
    assert spec_from_layout(text).key == spec.key
    back = Problem.load(text)
    assert back.spec.key == spec.key and back.family == "sort"
    # a hand-written problem (no layout lines) lays each cube on its panel
    bare = "\n".join(line for line in text.splitlines() if "sgdt-" not in line)
    assert start_panels(Problem.load(bare).spec) == start_panels(spec)
    with pytest.raises(InputError, match="takes no items option"):
        generate("sort", seed=1, items=8)
    with pytest.raises(InputError, match="takes no change option"):
        generate("sort", seed=1, change=0)
    # a hand-written problem off RoCo's table is refused by name, never a traceback
    with pytest.raises(InputError, match="no panel named 'panel8'"):
        Problem.load(bare.replace("(on blue_square panel5)", "(on blue_square panel8)")
                     .replace("panel7 - panel", "panel7 panel8 - panel"))
    with pytest.raises(InputError, match="not RoCo's reach table"):
        Problem.load(bare.replace("(reaches chad panel5)", ""))
    with pytest.raises(InputError, match="unknown sorting layout 'nice'"):
        generate("sort", seed=1, layout="nice")


def test_plans_from_a_mid_task_state_put_the_held_cube_first():
    spec = spec_at({"blue_square": "panel6", "pink_polygon": "panel1",
                    "yellow_trapezoid": "panel2"})
    full = canonical_plan(spec)
    problem = Problem(spec)
    facts = problem.pddl.initial_facts()
    # after the first pick, the cube is held: the plan from there is the rest of an optimal plan
    step = full[0]
    robot, cube, panel = step.args
    facts["on"] = [f for f in facts["on"] if f[0] != cube]
    facts["gripper-free"] = [f for f in facts["gripper-free"] if f[0] != robot]
    facts["holding"] = [(robot, cube)]
    facts["clear"] = facts["clear"] + [(panel,)]
    rest = canonical_plan_from("sort", facts)
    assert len(rest) == len(full) - 1
    assert rest[0].action == "put" and rest[0].args[:2] == (robot, cube)
    with pytest.raises(InputError, match="does not say where blue_square, pink_polygon, "
                                         "yellow_trapezoid are"):
        canonical_plan_from("sort", {"on": [], "holding": []})


def test_the_planner_loop_sends_a_reach_violation_back_and_accepts_the_repair():
    from sgdt.planner.loop import PlannerConfig, plan_with_llm
    from sgdt.planner.prompts import planning_messages

    problem = Problem(generate("sort", seed=10003, layout="roco"))
    plan = canonical_plan(problem.spec)
    # the LLM writes cube, panel, robot (prompts/formats/cube-sorting.txt); steps keep the
    # domain's robot, cube, panel
    good = [f"{s.action.upper()} {s.args[1]} {s.args[2]} {s.args[0]}" for s in plan]
    # the square lies on panel5, and alice cannot reach it: the draft is sent back
    bad = ["PICK blue_square panel5 alice", "PUT blue_square panel3 alice"]
    llm = ScriptedLLM(["\n".join(bad), "\n".join(good)])
    result = plan_with_llm(problem.pddl, PlannerConfig(decoding="free"), llm=llm)
    assert result.source == "llm" and result.replans == 1 and result.plan == plan
    # the reason quotes the step as the model wrote it
    assert result.attempts[0].reason.startswith(
        "step 1 (PICK blue_square panel5 alice) is not applicable: 1 precondition(s) false: "
        "(reaches alice panel5) is false")
    system, user = planning_messages(problem.pddl)
    assert "panel3 and panel5 are shared" in user and "(reaches bob panel3)" in user
    assert "$order" not in user and "PICK <cube> <panel> <robot>" in user
    # the context states the reach table, never a plan
    assert not any(line in user for line in good + plan.verbs())


def test_sgdt_problem_and_plan_on_sorting(tmp_path):
    out = tmp_path / "sort.pddl"
    proc = run_sgdt("problem", "sort", "--seed", "10003", "--layout", "roco", "-o", str(out))
    assert proc.returncode == 0, proc.stderr
    from sgdt.data import domain_path

    proc = run_sgdt("plan", str(domain_path("cube-sorting")), str(out))
    assert proc.returncode == 0, proc.stderr
    from sgdt.symbolic.plan import parse_plan

    problem = Problem.load(out)
    plan = parse_plan(proc.stdout, problem.pddl)
    assert validate(problem.pddl, proc.stdout).valid
    assert len(plan) == problem.spec.optimal_length and handovers(plan) >= 3
    plan_file = tmp_path / "sort.plan"
    plan_file.write_text(proc.stdout)
    proc = run_sgdt("validate", str(domain_path("cube-sorting")), str(out), str(plan_file),
                    "--rounds", "--json")
    assert proc.returncode == 0, proc.stderr
    import json

    sched = json.loads(proc.stdout)["schedule"]
    assert sched["length"] == len(plan) and sched["makespan"] < len(plan)
    assert sum(len(r) for r in sched["rounds"]) == len(plan)
    proc = run_sgdt("problem", "sort", "--seed", "3", "--layout", "roco")
    assert proc.returncode == 2 and "held out for validation and test" in proc.stderr
    proc = run_sgdt("problem", "grocery", "--layout", "roco")
    assert proc.returncode == 2 and "grocery packing takes no layout option" in proc.stderr
    proc = run_sgdt("simulate", "sort", "--seed", "3", "--layout", "any", "--open-loop")
    assert proc.returncode == 0 and "physical success 100%" in proc.stdout, proc.stderr
    proc = run_sgdt("simulate", "grocery", "--layout", "roco")
    assert proc.returncode == 2 and "--layout draws sorting layouts" in proc.stderr


class Shelve(TaskFamily):
    """A family from outside sgdt: one arm puts boxes on a shelf. It has no domain file, so it
    goes as far as the generator, its plans and the splits' keys: what the core asks of a
    family there, and nothing more."""

    name = "shelve"
    domain = "shelving"
    robots = ("dave",)

    def generate(self, seed=0, **options):
        rng = np.random.default_rng(seed)
        boxes = ("box_a", "box_b")
        return TaskSpec("shelve", tuple(rng.permutation(boxes)), {b: "dave" for b in boxes},
                        {b: (float(i), 0.5) for i, b in enumerate(boxes)}, seed)

    def to_pddl(self, spec):
        return f"(define (problem shelve-s{spec.seed}) (:domain shelving))"

    def canonical_plan(self, spec):
        return Plan(Step("put", ("dave", b, "shelf")) for b in spec.order)


def test_a_family_registered_from_outside_reaches_the_generator_plans_and_splits():
    from sgdt.symbolic.tasks import unregister

    register("shelve", f"{__name__}:Shelve")
    try:
        spec = generate("shelve", seed=2)
        assert spec.family.name == "shelve" and spec.name == "shelve-s2"
        assert spec.optimal_length == 2 and canonical_plan(spec)[0].args[2] == "shelf"
        assert problem_key(spec)[0] == "shelve"
        assert family_of_domain("shelving") is family("shelve")
        # its evaluation problems join the reserved keys once it is registered
        assert any(k[0] == "shelve" for k in reserved_keys()[0])
    finally:
        unregister("shelve")
    assert not any(k[0] == "shelve" for k in reserved_keys()[0])
    with pytest.raises(InputError, match="expected 'module:Class'"):
        register("broken", "no_colon_here")
    with pytest.raises(InputError, match="is a built-in task family"):
        register("sort", f"{__name__}:Shelve")
    register("missing", "sgdt.tasks.nowhere:Nothing")
    try:
        with pytest.raises(InputError, match="cannot be loaded: ModuleNotFoundError"):
            family("missing")
        # listing every family passes a broken one over, with a warning, and goes on
        with pytest.warns(RuntimeWarning, match="cannot be loaded"):
            assert family_of_domain("cube-sorting") is family("sort")
    finally:
        unregister("missing")


def test_reach_table_matches_the_domain_problem():
    problem = Problem(generate("sort", seed=7))
    reaches = problem.pddl.initial_facts()["reaches"]
    assert sorted(reaches) == sorted((r, p) for r, ps in REACH.items() for p in ps)
    goal = {c: TARGETS[c] for c in CUBES}
    assert f"(on blue_square {goal['blue_square']})" in problem.spec.to_pddl()


def test_sorting_plans_with_its_own_adapter_and_table1_draws_it():
    from sgdt.eval.table1 import TASKS, problem_for
    from sgdt.planner.adapter import DEFAULT_ADAPTER, family_adapter

    assert family_adapter(generate("sort", seed=4).to_pddl()) == "planner-lora-sort"
    assert family_adapter(generate("grocery", seed=4).to_pddl()) == DEFAULT_ADAPTER
    assert family_adapter("(define (problem p) (:domain elsewhere))") == DEFAULT_ADAPTER
    from sgdt.planner.adapter import DEFAULT_REPLAN_ADAPTER, family_replan_adapter

    assert family_replan_adapter(generate("sort", seed=4).to_pddl()) == "planner-lora-sort"
    assert family_replan_adapter(generate("grocery", seed=4).to_pddl()) == DEFAULT_REPLAN_ADAPTER
    assert {"sort", "sort-roco"} <= set(TASKS)
    roco = problem_for("sort-roco", 10001)
    assert roco.recipe == "roco" and handovers(canonical_plan(roco)) >= 3
    assert problem_for("sort", 20001).recipe == "any"
    assert problem_for("sort-far", 20001).recipe == "far" and "sort-far" in TASKS


def test_the_far_layouts_are_those_with_a_cube_that_needs_two_handovers():
    from collections import Counter

    from sgdt.tasks.sort.symbolic import CUBES, TARGETS, all_layouts, far_cubes, fastest_plan

    far = all_layouts("far")
    assert far and all(s in all_layouts("any") for s in far)
    for start in all_layouts("any"):
        plan = fastest_plan(tuple(start[c] for c in CUBES))
        passed = Counter(s.args[1] for s in plan
                         if s.action == "put" and s.args[2] != TARGETS[s.args[1]])
        assert all(passed[c] >= 2 for c in far_cubes(start))
        assert (start in far) == bool(far_cubes(start))
    assert far_cubes({"blue_square": "panel7", "pink_polygon": "panel1",
                      "yellow_trapezoid": "panel3"}) == ["blue_square"]
    # a validation seed draws a validation layout
    from sgdt.tasks.sort.symbolic import layout_split, start_panels

    assert layout_split(start_panels(generate("sort", seed=20001, layout="far"))) == "validation"


def test_distillation_takes_sorting_but_not_the_options_it_lacks():
    from sgdt.planner.distill import DistillConfig
    from sgdt.planner.distill.data import spec_for

    DistillConfig(tasks=("sort",), problems=10, steps=10).check()
    assert spec_for("sort", 3).task == "sort"
    for share in ({"midtask_share": 0.5}, {"compile_share": 0.5}):
        with pytest.raises(InputError, match="not available for sort"):
            DistillConfig(tasks=("sort", "grocery"), **share).check()
