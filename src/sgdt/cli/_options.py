"""Typer options read off a config dataclass, so each default and help text is written once, in
the config: an option's default is the field's default and its help the field's docstring (the
string literal right after the field, as in ``TrainConfig``).

Both are read from the class's source with ``ast``, without importing its module: a config's
module may load more than ``sgdt --help`` should (numpy, hashlib, the whole planner), and the
command imports the config itself when it runs. A test checks that what is read here equals
the dataclass's own defaults."""

from __future__ import annotations

import ast
import re
from functools import lru_cache
from pathlib import Path
from typing import Any

import typer

SGDT = Path(__file__).resolve().parent.parent  # the sgdt package's folder


class Config:
    """The fields of the dataclass ``name`` defined in ``module``: name -> (default, help)."""

    def __init__(self, module: str, name: str):
        self.module, self.name = module, name
        self.fields = read_fields(module, name)

    def option(self, field: str, *param_decls: str, **overrides: Any) -> Any:
        """A ``typer.Option`` for ``field``: its default and docstring; a tuple default becomes
        a comma-separated string (the command splits it). ``param_decls`` (e.g.
        ``"--backend"``) and ``overrides`` (``default=``, ``help=``, any other argument of
        ``typer.Option``) as for ``typer.Option``."""
        if field not in self.fields:
            raise AttributeError(f"{self.name} has no documented field {field!r}")
        default, text = self.fields[field]
        if isinstance(default, tuple):
            default, text = ",".join(default), f"{text} Comma-separated."
        return typer.Option(overrides.pop("default", default), *param_decls,
                            help=overrides.pop("help", text), **overrides)


def _source(module: str) -> str:
    """The source of an sgdt module, found from sgdt's own folder: importlib would import the
    module's parent packages first (``sgdt.planner.distill`` loads the whole distillation)."""
    parts = module.split(".")
    if parts[0] != "sgdt":
        raise ImportError(f"{module} is not an sgdt module")
    base = SGDT.joinpath(*parts[1:])
    for path in (base.with_suffix(".py"), base / "__init__.py"):
        if path.is_file():
            return path.read_text()
    raise ImportError(f"no module {module}")


@lru_cache(maxsize=None)
def read_fields(module: str, name: str) -> dict[str, tuple[Any, str]]:
    """Field name -> (default, docstring on one line) of the class ``name`` in ``module``, for
    every field with a literal default and a docstring. Only the class's fields are parsed."""
    source = _source(module)
    head = re.search(rf"^class {name}\b", source, re.M)
    if head is None:
        raise ImportError(f"no class {name} in {module}")
    lines = source[head.start():].split("\n")
    end = next((k for k, line in enumerate(lines[1:], 1)
                if line[:1] not in ("", " ", "#") or line.lstrip().startswith(("def ", "@"))),
               len(lines))  # the class's end or its first method: a dataclass's fields come first
    body = ast.parse("\n".join(lines[:end])).body[0].body
    fields = {}
    for field, doc in zip(body, body[1:]):
        if isinstance(field, ast.AnnAssign) and isinstance(field.target, ast.Name) \
                and field.value is not None and isinstance(doc, ast.Expr) \
                and isinstance(doc.value, ast.Constant) and isinstance(doc.value.value, str):
            try:
                default = ast.literal_eval(field.value)
            except ValueError:  # a computed default (a name, a call): not an option's
                continue
            text = " ".join(doc.value.value.split()).replace("``", "'")
            fields[field.target.id] = (default, text)
    return fields
