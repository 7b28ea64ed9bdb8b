"""GBNF grammars for constrained decoding, generated from the grounded problem."""

from __future__ import annotations

import re
from typing import TYPE_CHECKING, Iterable

from sgdt.planner.spelling import PLAIN, Spelling

if TYPE_CHECKING:
    from sgdt.symbolic.pddl import Task


def _literal(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _rule(name: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", name.lower()).strip("-") or "x"


def plan_grammar(pddl: "Task", max_steps: int, spell: Spelling = PLAIN) -> str:
    """Only the domain's actions, with the right arity, over declared objects of the right
    types, arguments in ``spell``'s order (default: the domain's); at most ``max_steps``
    lines."""
    rules, type_rules = [], {}
    for action in pddl.problem.actions:
        parts = [_literal(action.name.upper())]
        for param in spell.spoken(action.name, action.parameters):
            tname = f"t-{_rule(str(param.type))}"
            if tname not in type_rules:
                objs = [o.name for o in pddl.problem.all_objects
                        if param.type.is_compatible(o.type)]
                type_rules[tname] = " | ".join(_literal(o) for o in objs) or '"none"'
            parts += ['" "', tname]
        rules.append((f"a-{_rule(action.name)}", " ".join(parts)))
    lines = [f"root ::= step (\"\\n\" step){{0,{max(0, max_steps - 1)}}} \"\\n\"?",
             "step ::= " + " | ".join(name for name, _ in rules)]
    lines += [f"{name} ::= {body}" for name, body in rules]
    lines += [f"{name} ::= {body}" for name, body in type_rules.items()]
    return "\n".join(lines) + "\n"


def choice_grammar(options: Iterable[str]) -> str:
    """Exactly one of ``options``, then a newline."""
    body = " | ".join(_literal(o) for o in options)
    return f"root ::= ({body}) \"\\n\"\n"
