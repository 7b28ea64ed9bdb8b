"""Prompt templates from ``prompts/``: files a user can edit. ``$name`` placeholders
(string.Template), so PDDL's parentheses and braces need no escaping."""

from __future__ import annotations

from pathlib import Path
from string import Template
from typing import TYPE_CHECKING

from sgdt.data import data_dir
from sgdt.errors import ResourceError

if TYPE_CHECKING:
    from sgdt.symbolic.pddl import Task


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


def action_formats(task: "Task") -> str:
    """``PICK <robot> <food>`` lines, one per action of the domain."""
    lines = []
    for action in task.problem.actions:
        args = " ".join(f"<{p.type}>" for p in action.parameters)
        lines.append(f"{action.name.upper()} {args}".strip())
    return "\n".join(lines)


def task_context(task: "Task", folder: Path | None = None) -> str:
    """The task-specific context for the task's domain, or the default one."""
    root = (folder or data_dir("prompts")) / "context"
    path = root / f"{_domain_name(task)}.txt"
    return (path if path.is_file() else root / "default.txt").read_text(encoding="utf-8").strip()


def _domain_name(task: "Task") -> str:
    from sgdt.symbolic.pddl import problem_domain_name

    return problem_domain_name(task.problem_text) or ""


def planning_messages(task: "Task", guidance: str | None = None, folder: Path | None = None
                      ) -> tuple[str, str]:
    """(system, user) texts of the first planning prompt."""
    from sgdt.symbolic.problems import strip_layout

    user = render("plan.txt", folder, domain=task.domain_text.strip(),
                  problem=strip_layout(task.problem_text).strip(), context=task_context(task, folder),
                  formats=action_formats(task),
                  guidance=f"OPERATOR GUIDANCE: {guidance}\n" if guidance else "")
    return template("system.txt", folder).strip(), user.rstrip() + "\n"


def replan_message(reason: str, guidance: str | None = None, folder: Path | None = None) -> str:
    return render("replan.txt", folder, reason=reason,
                  guidance=f"OPERATOR GUIDANCE: {guidance}" if guidance else "").rstrip() + "\n"
