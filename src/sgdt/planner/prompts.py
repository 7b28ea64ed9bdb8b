"""Prompt templates from ``prompts/``: files a user can edit. ``$name`` placeholders
(string.Template), so PDDL's parentheses and braces need no escaping."""

from __future__ import annotations

from pathlib import Path
from string import Template
from typing import TYPE_CHECKING

from sgdt.data import data_dir
from sgdt.errors import InputError, ResourceError
from sgdt.symbolic.pddl import problem_domain_name

if TYPE_CHECKING:
    from sgdt.symbolic.pddl import Task


TEMPLATES = ("system.txt", "plan.txt", "replan.txt", "context/default.txt")


def prompts_folder(path: str | Path) -> Path:
    """A user's prompts folder, checked before anything is asked of the model: it must hold
    every template the planner reads (InputError naming the first one missing)."""
    folder = Path(path)
    if not folder.is_dir():
        raise InputError("prompts folder not found (copy the shipped prompts/ folder and edit "
                         "the copy)", source=str(folder))
    for name in TEMPLATES:
        if not (folder / name).is_file():
            raise InputError(f"the prompts folder has no {name} (the planner reads "
                             f"{', '.join(TEMPLATES)})", source=str(folder))
    return folder


# the guidance compiler's template: no planning prompt reads it, so it is not in their hash
# (which keys the distillation's example caches and Table 1's jobs)
COMPILER_TEMPLATE = "compile.txt"


# the families whose context files every planning hash covers: the shipped adapters' training
# records and Table 1's jobs were keyed with both; another family's context keys only its own
TWO_ARM_DOMAINS = ("grocery-packing", "sandwich-making")
# the sub-folders of per-domain files: the task context, the argument order and the system
# prompt (a domain without its own file reads the shared one; :mod:`sgdt.planner.spelling`)
PER_DOMAIN = ("context", "formats", "system")


def folder_sha256(folder: Path | None = None, domains: tuple[str, ...] = TWO_ARM_DOMAINS) -> str:
    """sha256 over the planning templates of a prompts folder (default: the installed one) that
    prompts for ``domains`` read, names and contents: the shared templates, the default context
    and each of those domains' own context and format files. Another family's files (a new
    task's) do not change it, nor does the guidance compiler's template."""
    import hashlib

    root = folder or data_dir("prompts")
    own = {f"{kind}/{d}.txt" for kind in PER_DOMAIN for d in (*TWO_ARM_DOMAINS, *domains)}
    digest = hashlib.sha256()
    for path in sorted(root.rglob("*.txt")):
        name = path.relative_to(root).as_posix()
        if name == COMPILER_TEMPLATE or (name.split("/")[0] in PER_DOMAIN and name not in own
                                         and name != "context/default.txt"):
            continue
        digest.update(name.encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()


def template(name: str, folder: Path | None = None) -> str:
    path = (folder or data_dir("prompts")) / name
    try:
        return path.read_text(encoding="utf-8")
    except OSError:
        raise ResourceError("prompt template missing or unreadable", source=str(path)) from None


def render(name: str, folder: Path | None = None, **values: str) -> str:
    try:
        return Template(template(name, folder)).substitute(values)
    except (KeyError, ValueError) as exc:
        raise ResourceError(f"prompt template {name}: bad placeholder {exc}") from None


def action_formats(pddl: "Task", folder: Path | None = None) -> str:
    """``PICK <robot> <food>`` lines, one per action of the domain, each in the order the
    LLM writes its arguments (:func:`sgdt.planner.spelling.spelling`)."""
    from sgdt.planner.spelling import spelling

    spell = spelling(pddl, folder)
    lines = []
    for action in pddl.problem.actions:
        args = " ".join(f"<{p.type}>" for p in spell.spoken(action.name, action.parameters))
        lines.append(f"{action.name.upper()} {args}".strip())
    return "\n".join(lines)


def task_context(pddl: "Task", folder: Path | None = None) -> str:
    """The task-specific context for the task's domain, or the default one, with ``$order``
    and ``$placement`` filled from the problem's facts (:data:`DIGESTS`)."""
    root = (folder or data_dir("prompts")) / "context"
    path = root / f"{_domain_name(pddl)}.txt"
    text = (path if path.is_file() else root / "default.txt").read_text(encoding="utf-8").strip()
    values = {key: digest(pddl) for key, digest in DIGESTS.items() if f"${key}" in text}
    return Template(text).safe_substitute(values) if values else text


def placement_digest(pddl: "Task") -> str:
    """For each goal ``(on ITEM PLACE)``, in the goal's order: where the item is now, where it
    goes, and what lies there now, e.g. ``blue_square on panel7 goes on panel2 (pink_polygon
    lies there)``; ``... (in place)`` where it already is, ``held by ROBOT`` for a held item.
    Facts of the problem's initial state and goal side by side (the joins a small model fails
    at within one token), never a step of the plan."""
    facts, goals = pddl.initial_facts(), pddl.goal_facts().get("on", [])
    where = {item: place for item, place in facts.get("on", [])}
    lying = {place: item for item, place in facts.get("on", [])}
    held = {item: robot for robot, item in facts.get("holding", [])}
    parts = []
    for item, place in goals:
        if where.get(item) == place:
            parts.append(f"{item} on {place} (in place)")
            continue
        now = f"held by {held[item]}" if item in held else f"on {where.get(item, 'nowhere')}"
        there = f"{lying[place]} lies there" if place in lying else "clear"
        parts.append(f"{item} {now} goes on {place} ({there})")
    return "; ".join(parts)


# The ordering predicate of each domain: (item, predecessor) pairs that chain from a start
# object (the board, the bin) through every item. A 270M model fails when one token needs two
# look-ups (which item is next, and whose it is), so the context spells the chain out with the
# owner of each item; the facts stay in the problem, and the validator still checks the plan.
ORDER_PREDICATES = {"sandwich-making": "next-item", "grocery-packing": "after"}


def order_digest(pddl: "Task") -> str:
    """``robot: item`` pairs in the order the problem's chain facts give, e.g.
    ``dave: bread_slice1, chad: cheese, ...``; empty when the problem has no such chain.

    From a state part way through the task (an execution replan) an item already where the
    goal wants it is marked ``(in place)`` and a held one ``(held by ROBOT)``, read from the
    problem's own facts (stacked ``on``, ``packed``, ``holding``), so the one look-up per item
    stays one; an initial state has neither, and its digest is as it always was."""
    facts = pddl.initial_facts()
    pairs = facts.get(ORDER_PREDICATES.get(_domain_name(pddl).lower(), ""), [])
    owner = {item: robot for item, robot in facts.get("belongs-to", [])}
    placed = {a[0] for a in facts.get("on", [])} | {a[0] for a in facts.get("packed", [])}
    held = {item: robot for robot, item in facts.get("holding", [])}
    successor = {before: item for item, before in pairs}
    starts = set(successor) - {item for item, _ in pairs}
    if len(starts) != 1 or len(successor) != len(pairs):
        return ""  # not one simple chain: say nothing rather than something wrong
    order, current = [], starts.pop()
    while current in successor and len(order) <= len(pairs):
        current = successor[current]
        entry = f"{owner[current]}: {current}" if current in owner else current
        if current in held:
            entry += f" (held by {held[current]})"
        elif current in placed:
            entry += " (in place)"
        order.append(entry)
    return ", ".join(order)


def _domain_name(pddl: "Task") -> str:
    return problem_domain_name(pddl.problem_text) or ""


def prompt_problem(pddl: "Task") -> str:
    """The problem as the prompt shows it: without comment lines (the generator's layout and
    recipe notes), so a generated problem reads like a hand-written one; the context carries
    what the model needs from them."""
    lines = [line for line in pddl.problem_text.splitlines() if not line.lstrip().startswith(";")]
    return "\n".join(lines).strip()


def planning_messages(pddl: "Task", guidance: str | None = None, folder: Path | None = None
                      ) -> tuple[str, str]:
    """(system, user) texts of the first planning prompt."""
    user = render("plan.txt", folder, domain=pddl.domain_text.strip(),
                  problem=prompt_problem(pddl), context=task_context(pddl, folder),
                  formats=action_formats(pddl, folder),
                  guidance=f"OPERATOR GUIDANCE: {guidance}\n" if guidance else "")
    return system_text(pddl, folder), user.rstrip() + "\n"


def system_text(pddl: "Task", folder: Path | None = None) -> str:
    """The system prompt: the domain's own (``system/<domain>.txt``) where the folder has
    one, else the shared ``system.txt``."""
    own = (folder or data_dir("prompts")) / "system" / f"{_domain_name(pddl)}.txt"
    return template(f"system/{own.name}" if own.is_file() else "system.txt", folder).strip()


def replan_message(reason: str, guidance: str | None = None, folder: Path | None = None) -> str:
    return render("replan.txt", folder, reason=reason,
                  guidance=f"OPERATOR GUIDANCE: {guidance}" if guidance else "").rstrip() + "\n"


# the context's placeholders, each filled from the problem's facts where the context holds it
DIGESTS = {"order": order_digest, "placement": placement_digest}
