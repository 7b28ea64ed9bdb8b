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
