"""The problem object: one episode's :class:`~sgdt.symbolic.problems.TaskSpec` (the scene's
objects, where they lie, who handles what, in what order) and its parsed PDDL task, together.

A :class:`Problem` is made once, at the edge (from a generated spec, or from a PDDL file or
text), and then flows through the planner, the validator, the reachability check and the env
as it is: nothing inside sgdt renders a spec to PDDL and reads it back. :func:`spec_of` is the
one reader from PDDL to a spec, used at that edge.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING, Optional, Union

from sgdt.data import domain_path
from sgdt.errors import InputError
from sgdt.symbolic.pddl import TextOrPath, load_task, parse_task, problem_domain_name, read_text
from sgdt.symbolic.tasks import TaskSpec, family, family_of_domain, loaded

if TYPE_CHECKING:
    from sgdt.symbolic.pddl import Task
    from sgdt.symbolic.tasks import TaskFamily


@dataclass(frozen=True, eq=False)
class Problem:
    """A spec and its PDDL task; ``pddl`` is parsed on first use (the shipped domain of the
    spec's task family unless ``domain`` is given) and kept. A problem changed by guidance
    (:func:`sgdt.symbolic.guidance.apply`) carries its fact edits."""

    spec: TaskSpec
    domain: Optional[TextOrPath] = None
    _parsed: Optional["Task"] = None
    edits: tuple = ()
    """Operator guidance's fact edits (:mod:`sgdt.symbolic.guidance`), in the PDDL beside the
    spec's own facts; the order, owner and recipe edits are in the spec already."""

    @classmethod
    def of(cls, problem: Union["Problem", TaskSpec, TextOrPath],
           domain: Optional[TextOrPath] = None) -> "Problem":
        """A Problem from a Problem (as is), a TaskSpec, or a PDDL path or text."""
        if isinstance(problem, Problem):
            return problem
        if isinstance(problem, TaskSpec):
            return cls(problem, domain)
        return cls.load(problem, domain)

    @classmethod
    def load(cls, problem: TextOrPath, domain: Optional[TextOrPath] = None) -> "Problem":
        """Read a PDDL problem (path, ``-`` or text) and its domain (default: the shipped one
        its ``(:domain ...)`` names), and the spec of its scene (:func:`spec_of`)."""

        pddl = load_task(domain, problem)
        return cls(spec_of(pddl), domain, pddl)

    @cached_property
    def pddl(self) -> "Task":
        """The parsed PDDL task (unified-planning's problem and the texts it came from)."""
        if self._parsed is not None:
            return self._parsed

        domain_text, domain_src = read_text(self.domain or domain_path(self.spec.domain),
                                            "domain")
        text = self.spec.to_pddl()
        for edit in self.edits:  # (guidance's Edit objects; that module imports this one)
            text = edit.constrain(text)
        return parse_task(domain_text, text, domain_src, f"<{self.spec.name}>")

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def family(self) -> str:
        """The task family's name (``sandwich``, ``grocery``, ``sort``, ...)."""
        return self.spec.task


_SPEC = re.compile(r"^;\s*sgdt-spec\s+(.*)$", re.MULTILINE)
_LAYOUT = re.compile(r"^;\s*sgdt-layout\s+(\S+)\s+(\S+)\s+(\S+)(?:\s+(\S+))?\s*$", re.MULTILINE)


def has_layout(text: str) -> bool:
    """Whether a problem text carries the ``; sgdt-spec`` line of a generated problem."""
    return bool(_SPEC.search(text))


def spec_of(pddl: "Task") -> TaskSpec:
    """The TaskSpec of a parsed problem: from its ``sgdt-`` layout comments when it has them
    (a generated problem: the exact scene), else built from its facts (recipe chain or packing
    order, and ownership), with each item laid on its owner's side in order."""
    if has_layout(pddl.problem_text):
        return spec_from_layout(pddl.problem_text, pddl.problem_source)
    return _spec_from_facts(pddl)


def spec_from_layout(text: str, source: str = "<problem>") -> TaskSpec:
    """The TaskSpec of a generated problem text, from its ``sgdt-`` comments alone."""
    head = _SPEC.search(text)
    if not head:
        raise InputError("the problem carries no '; sgdt-spec' layout line, so its scene is "
                         "unknown; generate it with 'sgdt problem'", source=source)
    fields = dict(kv.split("=", 1) for kv in head.group(1).split())
    positions, yaw = {}, {}
    for name, x, y, w in _LAYOUT.findall(text):
        positions[name] = (float(x), float(y))
        yaw[name] = float(w or 0.0)
    return family_named(fields.get("task", ""), source).from_layout(fields, positions, yaw,
                                                                     source)


def family_named(name: str, source: str) -> "TaskFamily":
    """The family a ``; sgdt-spec`` line names; InputError with the problem's source."""
    try:
        return family(name)
    except InputError as exc:
        raise InputError(f"sgdt-spec: {exc.message}", source=source) from None


def _spec_from_facts(pddl: "Task") -> TaskSpec:
    name = problem_domain_name(pddl.problem_text) or ""
    try:
        fam = family_of_domain(name)
    except InputError:
        known = ", ".join(f.domain for f in loaded())  # (a broken plug-in passed over)
        raise InputError(f"no scene is known for domain {name!r}; sgdt simulates {known}",
                         source=pddl.problem_source) from None
    return fam.from_facts(pddl.initial_facts(), pddl.problem_source)


def strip_layout(problem_text: str) -> str:
    """The problem without its ``sgdt-`` layout comments (what a hand-written problem looks
    like; the LLM prompt leaves them out too: they only cost tokens)."""
    return "\n".join(line for line in problem_text.splitlines()
                     if not re.match(r"^\s*;\s*sgdt-", line))
