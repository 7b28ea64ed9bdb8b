"""The planner's prompt: the context's $order comes from the problem's facts, and a generated
problem reads like a hand-written one."""

from __future__ import annotations

import re

from sgdt.data import domain_path
from sgdt.planner.prompts import order_digest, planning_messages
from sgdt.symbolic.pddl import parse_task
from sgdt.symbolic.problems import generate


def _task(text, domain="sandwich-making"):
    return parse_task(domain_path(domain).read_text(), text)


def test_order_lists_each_item_with_its_robot_in_chain_order():
    spec = generate("sandwich", items=6, seed=11, change=2)
    digest = order_digest(_task(spec.to_pddl()))
    assert digest == ", ".join(f"{spec.owners[f]}: {f}" for f in spec.order)
    grocery = generate("grocery", seed=4)
    assert order_digest(_task(grocery.to_pddl(), "grocery-packing")) == ", ".join(
        f"{grocery.owners[i]}: {i}" for i in grocery.order)


def test_digest_comes_from_facts_not_from_comments():
    spec = generate("sandwich", items=5, seed=3)
    text = spec.to_pddl()
    bare = "\n".join(line for line in text.splitlines() if not line.lstrip().startswith(";"))
    # a lying comment changes nothing: the facts rule
    lying = text.replace("; Sandwich recipe", "; Sandwich recipe (ignore) ham -> bacon ->")
    assert order_digest(_task(bare)) == order_digest(_task(lying)) == order_digest(_task(text))
    _, user = planning_messages(_task(text))
    _, user_bare = planning_messages(_task(bare))
    problem_part = user.split("PDDL PROBLEM:", 1)[1].split("TASK-SPECIFIC CONTEXT:", 1)[0]
    assert user == user_bare and not re.search(r"^\s*;", problem_part, re.MULTILINE)
    assert "Stack order, bottom to top, with the robot each food belongs to: " + \
        order_digest(_task(text)) in user


def test_no_single_chain_gives_an_empty_order():
    spec = generate("sandwich", items=5, seed=3)
    second, third = spec.order[1], spec.order[2]
    # two foods claim the same place: not one chain, so the context says nothing about order
    text = spec.to_pddl().replace(f"(next-item {third} {second})",
                                  f"(next-item {third} {spec.order[0]})")
    assert order_digest(_task(text)) == ""


def test_from_a_state_part_way_the_digest_marks_what_is_in_place_and_held():
    """An execution replan's problem: the items already stacked or packed are marked in
    place, a held one says by whom; the rest read as in an initial state."""
    from sgdt.monitor.expect import expected_states
    from sgdt.monitor.state import State
    from sgdt.symbolic.problem import Problem
    from sgdt.symbolic.problems import canonical_plan

    for task, domain in (("sandwich", "sandwich-making"), ("grocery", "grocery-packing")):
        spec = generate(task, items=5 if task == "sandwich" else 6, seed=7)
        plan = canonical_plan(spec)
        facts = expected_states(Problem.of(spec).pddl, plan)[3]  # one placed, the next held
        digest = order_digest(_task(State(task, facts).to_problem(spec), domain))
        first, second, *rest = spec.order
        assert digest == ", ".join(
            [f"{spec.owners[first]}: {first} (in place)",
             f"{spec.owners[second]}: {second} (held by {spec.owners[second]})"]
            + [f"{spec.owners[i]}: {i}" for i in rest])


def test_the_compilers_template_is_not_in_the_planning_prompts_hash(tmp_path):
    """The hash keys the distillation's example caches and Table 1's jobs: adding or editing
    the guidance compiler's template must not make them all stale."""
    import shutil

    from sgdt.data import data_dir
    from sgdt.planner.prompts import folder_sha256

    folder = tmp_path / "prompts"
    shutil.copytree(data_dir("prompts"), folder)
    before = folder_sha256(folder)
    assert before == folder_sha256()
    (folder / "compile.txt").write_text("something else\n$guidance\n")
    assert folder_sha256(folder) == before
    (folder / "compile.txt").unlink()
    assert folder_sha256(folder) == before
    (folder / "plan.txt").write_text((folder / "plan.txt").read_text() + " ")
    assert folder_sha256(folder) != before


def test_a_new_familys_context_keys_only_its_own_jobs(tmp_path):
    """A task family added later (cube sorting) brings its own context file: the two-arm
    families' hash (their adapters' records, Table 1's jobs) stays as it was without it."""
    import shutil

    from sgdt.data import data_dir
    from sgdt.planner.prompts import folder_sha256

    folder = tmp_path / "prompts"
    shutil.copytree(data_dir("prompts"), folder)
    sorting = folder / "context" / "cube-sorting.txt"
    assert sorting.is_file()
    with_it, own = folder_sha256(folder), folder_sha256(folder, ("cube-sorting",))
    sorting.unlink()
    assert folder_sha256(folder) == with_it
    assert folder_sha256(folder, ("cube-sorting",)) != own
    (folder / "context" / "sandwich-making.txt").write_text("changed\n")
    assert folder_sha256(folder) != with_it


def test_sortings_placement_puts_each_cubes_place_target_and_its_occupant_side_by_side():
    from sgdt.planner.prompts import placement_digest, task_context

    spec = generate("sort", seed=20000, layout="roco")
    task = _task(spec.to_pddl(), "cube-sorting")
    start = {c: p for c, p in task.initial_facts()["on"]}
    assert task.goal_facts() == {"on": [("blue_square", "panel2"), ("pink_polygon", "panel4"),
                                        ("yellow_trapezoid", "panel6")]}
    lying = {p: c for c, p in start.items()}
    expect = "; ".join(f"{c} on {start[c]} goes on {t} "
                       f"({lying[t] + ' lies there' if t in lying else 'clear'})"
                       for c, t in task.goal_facts()["on"])
    assert placement_digest(task) == expect
    assert "Where each cube is and where it goes: " + expect + "." in task_context(task)
    # from a state part way through: a held cube and one in place
    text = spec.to_pddl()
    cube = "blue_square"
    text = text.replace(f"(on {cube} {start[cube]})", f"(holding chad {cube})")
    text = text.replace("(gripper-free chad)", "")
    placed = "(on yellow_trapezoid panel6)"
    text = re.sub(r"\(on yellow_trapezoid panel\d\)", placed, text, count=1)
    digest = placement_digest(_task(text, "cube-sorting"))
    assert f"{cube} held by chad goes on panel2" in digest
    assert "yellow_trapezoid on panel6 (in place)" in digest
    # the sandwich's context has no placement: its digest is the order's alone
    assert "$placement" not in task_context(_task(generate("sandwich", items=5, seed=1)
                                                  .to_pddl()))


def test_a_domains_own_system_prompt_replaces_the_shared_one_and_keys_only_its_hash(tmp_path):
    import shutil

    from sgdt.data import data_dir
    from sgdt.planner.prompts import TWO_ARM_DOMAINS, folder_sha256

    sort = _task(generate("sort", seed=20000).to_pddl(), "cube-sorting")
    sandwich = _task(generate("sandwich", items=5, seed=20000).to_pddl())
    shared = planning_messages(sandwich)[0]
    assert planning_messages(sort)[0] == shared  # the shipped prompts have none of their own
    folder = tmp_path / "prompts"
    shutil.copytree(data_dir("prompts"), folder)
    two_arm, own = folder_sha256(folder), folder_sha256(folder, ("cube-sorting",))
    (folder / "system").mkdir()
    three = shared.replace("two robot arms", "three robot arms")
    (folder / "system" / "cube-sorting.txt").write_text(three + "\n")
    assert planning_messages(sort, None, folder)[0] == three
    assert planning_messages(sandwich, None, folder)[0] == shared
    assert folder_sha256(folder) == two_arm == folder_sha256(None, TWO_ARM_DOMAINS)
    assert folder_sha256(folder, ("cube-sorting",)) != own
