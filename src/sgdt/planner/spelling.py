"""How the planner spells a step for the LLM: per action, the order in which the LLM writes the
domain's parameters. The :class:`~sgdt.symbolic.plan.Step` inside sgdt always keeps the
domain's order; only the text the model reads and writes is permuted.

Why: a small model writes a step left to right, one token at a time. In cube sorting the
domain's ``pick ?r ?c ?p`` makes it choose the robot first, before it has written the cube or
the panel the robot is decided by (three look-ups in one token); written ``PICK <cube>
<panel> <robot>``, the robot follows from the panel just written and the reach facts. The
order of a domain comes from ``formats/<domain>.txt`` in the prompts folder, one line per
action naming its parameters as the domain does (``PICK ?c ?p ?r``); a domain without that
file is spelled in its own order.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Sequence

from sgdt.data import data_dir
from sgdt.errors import InputError
from sgdt.symbolic.pddl import problem_domain_name
from sgdt.symbolic.plan import Step

if TYPE_CHECKING:
    from sgdt.symbolic.pddl import Task

FORMATS = "formats"  # the prompts folder's sub-folder of per-domain argument orders


@dataclass(frozen=True)
class Spelling:
    """Per action name, the domain index of each argument in the order the LLM writes them
    (an action not listed is written in the domain's order)."""

    orders: dict[str, tuple[int, ...]] = field(default_factory=dict)

    def spoken(self, action: str, items: Sequence):
        """``items`` in the domain's order (parameters or arguments), in the written order."""
        order = self.orders.get(action.lower())
        return list(items) if order is None else [items[i] for i in order]

    def domain(self, action: str, written: Sequence[str]) -> tuple[str, ...]:
        """Arguments as the LLM wrote them, back in the domain's order."""
        order = self.orders.get(action.lower())
        if order is None:
            return tuple(written)
        out = [""] * len(order)
        for k, i in enumerate(order):
            out[i] = written[k]
        return tuple(out)

    def write(self, step: Step) -> str:
        """The step as the LLM writes it: ``PICK blue_square panel5 chad``."""
        return " ".join((step.action.upper(), *self.spoken(step.action, step.args)))

    def lines(self, steps: Sequence[Step]) -> list[str]:
        return [self.write(s) for s in steps]

    def reword(self, reason: str, steps: Sequence[Step]) -> str:
        """A validator's reason with every step it quotes in the domain's spelling rewritten
        in the LLM's, so a replan reads its own words back."""
        table = {s.verb(): spoken for s in steps if (spoken := self.write(s)) != s.verb()}
        if not table:
            return reason
        # one pass, longest first, whole steps only: a step written as another's domain
        # spelling (two arguments of one type swapped) is not rewritten back
        pattern = "|".join(re.escape(v) for v in sorted(table, key=len, reverse=True))
        return re.sub(rf"(?<![\w\-])({pattern})(?![\w\-])", lambda m: table[m[1]], reason)


PLAIN = Spelling()


def spelling(pddl: "Task", folder: Path | None = None) -> Spelling:
    """The spelling of ``pddl``'s domain from the prompts folder (default: the shipped one);
    :data:`PLAIN` when the folder has no format file for it. A format file that does not fit
    the domain is an :class:`InputError` naming the file and the line."""
    name = (problem_domain_name(pddl.problem_text) or "").lower()
    path = (folder or data_dir("prompts")) / FORMATS / f"{name}.txt"
    if not name or not path.is_file():
        return PLAIN
    orders: dict[str, tuple[int, ...]] = {}
    for lineno, raw in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        words = raw.split(";", 1)[0].split()
        if not words:
            continue
        action = pddl.action(words[0])
        if action is None:
            raise InputError(f"{words[0]!r} is not an action of the domain {name}",
                             source=str(path), line=lineno)
        params = [p.name.lower().lstrip("?") for p in action.parameters]
        given = [w.lower().lstrip("?") for w in words[1:]]
        if sorted(given) != sorted(params):
            raise InputError(f"{action.name.upper()} must name each of its parameters once "
                             f"({' '.join('?' + p for p in params)}), not {' '.join(words[1:])}",
                             source=str(path), line=lineno)
        orders[action.name.lower()] = tuple(params.index(g) for g in given)
    return Spelling({a: o for a, o in orders.items() if o != tuple(range(len(o)))})
