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


def _spoken_actions(pddl: "Task", spell: Spelling) -> list[tuple[str, list[list[str]]]]:
    """Each action as the plan writes it: (its verb, the objects each argument may be, in
    ``spell``'s order, those declared of a compatible type)."""
    out = []
    for action in pddl.problem.actions:
        out.append((action.name.upper(), [
            [o.name for o in pddl.problem.all_objects if param.type.is_compatible(o.type)]
            for param in spell.spoken(action.name, action.parameters)]))
    return out


def plan_grammar(pddl: "Task", max_steps: int, spell: Spelling = PLAIN) -> str:
    """Only the domain's actions, with the right arity, over declared objects of the right
    types, arguments in ``spell``'s order (default: the domain's); at most ``max_steps``
    lines."""
    rules, type_rules = [], {}
    for (verb, objects), action in zip(_spoken_actions(pddl, spell), pddl.problem.actions):
        parts = [_literal(verb)]
        for param, objs in zip(spell.spoken(action.name, action.parameters), objects):
            tname = f"t-{_rule(str(param.type))}"
            if tname not in type_rules:
                type_rules[tname] = " | ".join(_literal(o) for o in objs) or '"none"'
            parts += ['" "', tname]
        rules.append((f"a-{_rule(action.name)}", " ".join(parts)))
    lines = [f"root ::= step (\"\\n\" step){{0,{max(0, max_steps - 1)}}} \"\\n\"?",
             "step ::= " + " | ".join(name for name, _ in rules)]
    lines += [f"{name} ::= {body}" for name, body in rules]
    lines += [f"{name} ::= {body}" for name, body in type_rules.items()]
    return "\n".join(lines) + "\n"


def plan_lines(pddl: "Task", spell: Spelling = PLAIN, limit: int = 20000) -> list[str] | None:
    """Every line :func:`plan_grammar` lets a step be (an action over objects of the right
    types, written as the grammar spells it), or None when there are more than ``limit`` (or
    none: the grammar's placeholder for an argument without objects is no object)."""
    import itertools
    import math

    actions = _spoken_actions(pddl, spell)
    if sum(math.prod(len(objs) for objs in objects) for _, objects in actions) > limit:
        return None
    return [" ".join((verb, *args)) for verb, objects in actions
            for args in itertools.product(*objects)] or None


def choice_grammar(options: Iterable[str], end: bool = False,
                   end_after: bool | None = None) -> str:
    """Exactly one of ``options``, then a newline; with ``end``, also nothing; with
    ``end_after`` (default ``end``), also an option without its newline (the text may end
    there)."""
    end_after = end if end_after is None else end_after
    body = " | ".join(_literal(o) for o in options)
    line = f'({body}) "\\n"' + ("?" if end_after else "")
    return f"root ::= ({line})?\n" if end else f"root ::= {line}\n"
