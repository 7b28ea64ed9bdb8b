"""Tolerant reading of an LLM's plan text, and the grammar generated from a problem."""

from __future__ import annotations

import re

import pytest

from sgdt.data import domain_path
from sgdt.planner.grammar import choice_grammar, plan_grammar
from sgdt.planner.parse import parse_llm_plan
from sgdt.symbolic.pddl import parse_task
from sgdt.symbolic.problems import generate


@pytest.fixture(scope="module")
def task():
    spec = generate("sandwich", items=5, seed=0)
    return parse_task(domain_path(spec.domain).read_text(), spec.to_pddl())


def test_numbering_bullets_case_and_stray_words(task):
    text = """Here is the plan:
```
1. PICK Dave bread_slice1
2) put dave bread_slice1 cutting_board.
- Pick(chad, bacon)
* Step 4: PUT chad bacon bread_slice1 -- done
```
That's all!"""
    parsed = parse_llm_plan(text, task)
    assert parsed.ok, parsed.problems
    assert [s.verb() for s in parsed.steps] == [
        "PICK dave bread_slice1", "PUT dave bread_slice1 cutting_board", "PICK chad bacon",
        "PUT chad bacon bread_slice1"]


@pytest.mark.parametrize("text,needle", [
    ("", "no action"), ("asdf qwer zxcv\n!!!", "no action"),
    ("PICK dave pickle", "unknown object 'pickle'"), ("PUT dave ham", "needs 3 argument"),
    ("PICK cutting_board ham", "is a location"),
])
def test_unreadable_output_gives_a_reason(task, text, needle):
    parsed = parse_llm_plan(text, task)
    assert not parsed.ok and needle in parsed.reason()


def test_plan_grammar_lists_typed_objects(task):
    g = plan_grammar(task, 10)
    assert 'a-pick ::= "PICK" " " t-robot " " t-food' in g
    assert 't-robot ::= "chad" | "dave"' in g
    assert '"cutting_board"' in g.split("t-surface ::=")[1]
    assert "{0,9}" in g
    assert choice_grammar(["PICK a b", 'X "q"']) == 'root ::= ("PICK a b" | "X \\"q\\"") "\\n"\n'


def test_draft_monitor_stops_a_draft_once_it_cannot_parse(task):
    from sgdt.planner.parse import draft_monitor

    keep = draft_monitor(task, max_steps=4)
    assert keep("PICK dave ham\nPUT dave ha")  # the unfinished last line is not judged yet
    assert keep("1. PICK dave ham\n")
    assert not keep("1. Pick the food on the cutting_board.\n")  # unknown object 'the'
    assert not keep("PICK dave ham\nPUT dave\n")  # too few arguments
    assert not keep("PICK dave ham\n" * 5)  # more actions than the cap
    assert keep("Here is the plan:\n\nPICK dave ham\n")
    assert not keep("Sure.\nHere it comes.\nPlan:\n")  # three lines without an action


def test_draft_monitor_stops_a_line_that_runs_on_without_an_action(task):
    """The base model's failure on 8-item sandwiches: two lines, then one that never ends."""
    from sgdt.planner.parse import _longest_step, draft_monitor

    keep = draft_monitor(task, max_steps=10)
    window = 2 * _longest_step(task) + 16
    run_on = "(on-table " * (3 * window // 10 + 2)
    assert not keep("PICK dave ham\n" + run_on)  # three windows without an action
    assert keep("PICK dave ham\n" + run_on[:2 * window])  # two: not yet
    assert not keep("(define (plan)\n  (:goals\n" + run_on[:window + 10])  # 2 lines + 1
    # a long line that keeps writing actions goes on, and a plan's own lines are never long
    assert keep("PICK dave ham then PUT dave ham cutting_board then " * 8)
    assert keep("1. PUT chad bread_slice1 cutting_board")
    assert len("12. PUT chad bread_slice2 bread_slice1") < window


@pytest.mark.parametrize("family,options", [("sandwich", {"items": 8}), ("grocery", {}),
                                            ("sort", {})])
def test_plan_lines_are_every_line_the_plan_grammar_allows(family, options):
    """plan_lines: each line one of the grammar's steps (its verb, then objects of each
    argument's type in the spelling's order), each readable by the plan parser, as many as the
    types allow, and the plan's own lines among them."""
    import math

    from sgdt.planner.grammar import plan_grammar, plan_lines
    from sgdt.planner.spelling import spelling
    from sgdt.symbolic.problem import Problem
    from sgdt.symbolic.problems import canonical_plan

    spec = generate(family, seed=20001, **options)
    pddl = Problem(spec).pddl
    spell = spelling(pddl)
    lines = plan_lines(pddl, spell)
    grammar = plan_grammar(pddl, 10, spell)
    rules = dict(line.split(" ::= ", 1) for line in grammar.splitlines())
    objects = {name: re.findall(r'"([^"]+)"', body) for name, body in rules.items()
               if name.startswith("t-")}
    want = 0
    for action in pddl.problem.actions:
        body = rules[f"a-{action.name.lower()}"]
        verb, *types = [part for part in re.findall(r'"[^"]*"|[\w-]+', body) if part != '" "']
        want += math.prod(len(objects[t]) for t in types)
        mine = [line.split(" ") for line in lines if line.split(" ")[0] == verb.strip('"')]
        assert mine and all(len(words) == 1 + len(types) for words in mine)
        assert all(word in objects[t] for words in mine for word, t in zip(words[1:], types))
    assert len(lines) == len(set(lines)) == want
    assert not parse_llm_plan("\n".join(lines), pddl, spell).problems
    assert set(spell.lines(canonical_plan(spec))) <= set(lines)
