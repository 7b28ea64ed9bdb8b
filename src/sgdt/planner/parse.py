"""Reading plans out of an LLM's text, tolerantly: any case, numbering, bullets, markdown,
parentheses, commas and stray words around the actions. What cannot be read becomes a
reason (which triggers a replan), never an exception."""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from sgdt.planner.spelling import PLAIN, Spelling
from sgdt.symbolic.plan import Plan, Step

if TYPE_CHECKING:
    from sgdt.symbolic.pddl import Task

_PREFIX = re.compile(r"^\s*(?:(?:step\s*)?\d+\s*[\.\):\-]|[-*•>]|#+)\s*", re.IGNORECASE)
_TOKEN = re.compile(r"[A-Za-z_][\w\-]*")


@dataclass
class ParsedPlan:
    steps: list[Step] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)

    @property
    def plan(self) -> Plan:
        """The steps read, as a plan."""
        return Plan(self.steps)

    @property
    def ok(self) -> bool:
        return bool(self.steps) and not self.problems

    def reason(self) -> str:
        if not self.steps and not self.problems:
            return "the output contains no action of the domain"
        shown = "; ".join(self.problems[:3])
        more = f" (and {len(self.problems) - 3} more)" if len(self.problems) > 3 else ""
        return f"cannot read the plan: {shown}{more}"


def parse_llm_plan(text: str, pddl: "Task", spell: Spelling = PLAIN) -> ParsedPlan:
    """Every action found in ``text``, in order, with the problems met on the way; arguments
    written in ``spell``'s order, steps in the domain's."""
    out = ParsedPlan()
    for lineno, raw in enumerate(text.splitlines(), 1):
        line = _PREFIX.sub("", raw.replace("`", " "))
        tokens = _TOKEN.findall(line)
        i = 0
        while i < len(tokens):
            action = pddl.action(tokens[i])
            if action is None:
                i += 1
                continue
            arity = len(action.parameters)
            args = tokens[i + 1:i + 1 + arity]
            objects = [pddl.object(a) for a in args]
            if len(args) < arity:
                out.problems.append(f"line {lineno}: {action.name.upper()} needs {arity} "
                                    f"argument(s), found {len(args)} in {raw.strip()!r}")
                break
            unknown = [a for a, o in zip(args, objects) if o is None]
            if unknown:
                out.problems.append(f"line {lineno}: unknown object {unknown[0]!r} in "
                                    f"{raw.strip()!r}")
                break
            wrong = [(a, o, p) for a, o, p in zip(args, objects,
                                                  spell.spoken(action.name, action.parameters))
                     if not p.type.is_compatible(o.type)]
            if wrong:
                a, o, p = wrong[0]
                out.problems.append(f"line {lineno}: {a!r} is a {o.type}, but "
                                    f"{action.name.upper()} needs a {p.type} there")
                break
            out.steps.append(Step(action.name, spell.domain(action.name,
                                                            [o.name for o in objects]), lineno))
            i += 1 + arity
    return out


def draft_monitor(pddl: "Task", max_steps: int, idle_lines: int = 3, spell: Spelling = PLAIN):
    """A check for a draft being generated: False as soon as it can no longer become a readable
    plan (a finished line with an unreadable action, more than ``max_steps`` actions, or
    ``idle_lines`` lines in a row without any action), so a failing draft stops at once
    instead of running to its token cap. The line still being written counts one line
    without an action for every ``stall_chars`` characters at its end that hold none (twice
    the longest step the problem can spell, with room for numbering): a line that runs on
    without a newline, such as the base model's ``(on-table (on-table (on-table ...``, would
    otherwise take every token up to the cap. (A draft that writes more than three such
    stretches without an action and only then its plan, on the same line, is cut too.)"""
    stall_chars = 2 * _longest_step(pddl) + 16

    def keep_going(text: str) -> bool:
        lines = text.split("\n")
        finished, writing = lines[:-1], lines[-1]  # the last piece is still being written
        parsed = parse_llm_plan("\n".join(finished), pddl, spell)
        if parsed.problems or len(parsed.steps) > max_steps:
            return False
        idle = 0
        while idle < idle_lines and len(writing) > (idle + 1) * stall_chars and \
                not parse_llm_plan(writing[-(idle + 1) * stall_chars:], pddl, spell).steps:
            idle += 1
        if parse_llm_plan(writing, pddl, spell).steps:  # an action earlier on this line
            return idle < idle_lines
        for line in reversed(finished):
            if not line.strip():
                continue
            if parse_llm_plan(line, pddl, spell).steps:
                break
            idle += 1
        return idle < idle_lines

    return keep_going


def _longest_step(pddl: "Task") -> int:
    """Characters of the longest step this problem's actions and objects can spell."""
    objects = max((len(o.name) for o in pddl.problem.all_objects), default=0)
    return max((len(a.name) + len(a.parameters) * (objects + 1)
                for a in pddl.problem.actions), default=0)
