"""The plan object and plans as text.

:class:`Plan` is the one form a plan takes inside sgdt, from the planner through the
validator, the reachability check and the env to the reports: an immutable sequence of
grounded :class:`Step` s. Text exists only at the edges: reading IPC-style ``(action arg ...)``
lines and the planner's verb style (``PICK dave bread_slice1``), and writing them back.

Reading is strict (for ``sgdt validate``): every non-blank, non-comment line must be one
step, naming a known action and objects of the right number and types. Each problem is
reported with its line. The tolerant reader for LLM output lives in :mod:`sgdt.planner.parse`.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Iterable

from sgdt.errors import InputError

if TYPE_CHECKING:
    from sgdt.symbolic.pddl import Task


@dataclass(frozen=True)
class Step:
    """One grounded plan step: action name and object names as the domain spells them."""

    action: str
    args: tuple[str, ...]
    line: int = field(default=0, compare=False)  # where a plan text had it (0: not from text)

    def __post_init__(self) -> None:
        object.__setattr__(self, "args", tuple(self.args))  # hashable, whatever was given

    def verb(self) -> str:
        """Verb style, as the planner prints it: ``PICK dave bread_slice1``."""
        return " ".join((self.action.upper(), *self.args))

    def pddl(self) -> str:
        """IPC style: ``(pick dave bread_slice1)``."""
        return "(" + " ".join((self.action, *self.args)) + ")"


class Plan(tuple):
    """An immutable sequence of :class:`Step` s; slices and sums are plans too."""

    __slots__ = ()

    def __new__(cls, steps: Iterable[Step] = ()) -> "Plan":
        steps = tuple(steps)
        for step in steps:
            if not isinstance(step, Step):
                raise TypeError(f"a Plan holds Steps, not {type(step).__name__} ({step!r}); "
                                "read plan text with parse_plan")
        return super().__new__(cls, steps)

    def __getitem__(self, index):
        item = super().__getitem__(index)
        return Plan(item) if isinstance(index, slice) else item

    def __add__(self, other) -> "Plan":
        return Plan(tuple(self) + tuple(other))

    def __repr__(self) -> str:
        return f"Plan({list(self.verbs())!r})"

    def verbs(self) -> list[str]:
        """The steps in verb style, as the planner and the reports print them."""
        return [s.verb() for s in self]

    def text(self, style: str = "verbs") -> str:
        """Plan text in ``verbs`` or ``pddl`` style, one step a line."""
        return format_plan(self, style)


_IPC = re.compile(r"^\(\s*([^\s()]+)((?:\s+[^\s()]+)*)\s*\)$")


def split_line(line: str) -> list[str] | None:
    """Tokens of one plan line in either style, or None for a blank or comment line."""
    code = line.split(";", 1)[0].strip()
    if not code:
        return None
    match = _IPC.match(code)
    if match:
        return [match.group(1), *match.group(2).split()]
    if "(" in code or ")" in code:
        return []  # malformed: caller reports it
    return code.split()


def parse_plan(text: str, pddl: "Task", source: str = "<plan>") -> Plan:
    """Read a whole plan text; raise :class:`InputError` naming the line of the first bad step."""
    steps = []
    for lineno, line in enumerate(text.splitlines(), 1):
        tokens = split_line(line)
        if tokens is None:
            continue
        if not tokens:
            raise InputError(f"cannot read step {line.strip()!r}: expected '(action arg ...)' "
                             "or 'ACTION arg ...'", source=source, line=lineno)
        steps.append(ground_step(tokens, pddl, source, lineno))
    return Plan(steps)


def ground_step(tokens: list[str], pddl: "Task", source: str = "<plan>", line: int = 0) -> Step:
    """Check one step's action, arity and objects against the task; return it as a Step."""
    name, args = tokens[0], tokens[1:]
    action = pddl.action(name)
    if action is None:
        known = ", ".join(sorted(a.name for a in pddl.problem.actions))
        raise InputError(f"unknown action {name!r} (the domain has: {known})", source=source,
                         line=line)
    params = action.parameters
    if len(args) != len(params):
        signature = " ".join(f"{p.name} - {p.type}" for p in params)
        raise InputError(f"action {action.name!r} takes {len(params)} argument(s) ({signature}),"
                         f" given {len(args)}", source=source, line=line)
    names = []
    for arg, param in zip(args, params):
        obj = pddl.object(arg)
        if obj is None:
            raise InputError(f"unknown object {arg!r} in step {' '.join(tokens)!r}",
                             source=source, line=line)
        if not param.type.is_compatible(obj.type):
            raise InputError(f"object {obj.name!r} has type {obj.type}, but {action.name!r} "
                             f"expects {param.type} for {param.name}", source=source, line=line)
        names.append(obj.name)
    return Step(action.name, tuple(names), line)


def to_up_plan(steps: Iterable[Step], pddl: "Task"):
    """The steps as a unified-planning SequentialPlan. Each step is grounded first (known
    action and objects, right arity and types), so a Plan built in code and not read from
    text gets the same clear refusal as a plan file."""
    from unified_planning.plans import ActionInstance, SequentialPlan

    em = pddl.problem.environment.expression_manager
    grounded = [ground_step([s.action, *s.args], pddl, "<plan>", s.line or k)
                for k, s in enumerate(steps, 1)]
    return SequentialPlan([
        ActionInstance(pddl.action(s.action), [em.ObjectExp(pddl.object(a)) for a in s.args])
        for s in grounded
    ])


def from_up_plan(plan) -> Plan:
    """The Plan of a unified-planning SequentialPlan."""
    return Plan(Step(ai.action.name, tuple(str(p) for p in ai.actual_parameters))
                for ai in plan.actions)


def format_plan(steps: Iterable[Step], style: str = "verbs") -> str:
    """Plan text in ``verbs`` or ``pddl`` style, one step a line."""
    if style not in ("verbs", "pddl"):
        raise ValueError(f"unknown plan format {style!r}")
    return "\n".join(s.verb() if style == "verbs" else s.pddl() for s in steps)
