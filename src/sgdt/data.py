"""Where sgdt's files live: the shipped data folders (``domains/``, ``prompts/``, ``rules/``,
``checkpoints/``) and the per-user cache (assembled models, generated URDFs, probe verdicts).

A wheel carries them inside the package as ``sgdt/_data/<name>`` (see pyproject.toml);
a source checkout or editable install keeps them at the repository root. Both work.
"""

from __future__ import annotations

import os
from functools import lru_cache
from pathlib import Path

from sgdt.errors import ResourceError

CACHE_ENV = "SGDT_CACHE"
_PACKAGE = Path(__file__).resolve().parent
FOLDERS = ("domains", "prompts", "rules", "checkpoints")


@lru_cache(maxsize=None)
def data_dir(name: str) -> Path:
    """The folder ``name`` (one of FOLDERS), from the installed package or the checkout."""
    if name not in FOLDERS:
        raise ValueError(f"unknown data folder {name!r}; expected one of {FOLDERS}")
    for candidate in (_PACKAGE / "_data" / name, _PACKAGE.parent.parent / name):
        if candidate.is_dir():
            return candidate
    raise ResourceError(f"data folder {name!r} is missing from the sgdt installation ({_PACKAGE})")


def domain_path(name: str) -> Path:
    """Path of a shipped PDDL domain by its name (``sandwich-making``, ``grocery-packing``)."""
    path = data_dir("domains") / f"{name}.pddl"
    if not path.is_file():
        known = sorted(p.stem for p in data_dir("domains").glob("*.pddl"))
        raise ResourceError(f"no shipped domain named {name!r}; shipped: {', '.join(known)}")
    return path


def cache_dir() -> Path:
    """sgdt's cache folder: ``$SGDT_CACHE``, else ``~/.cache/sgdt``."""
    return Path(os.environ.get(CACHE_ENV) or Path.home() / ".cache" / "sgdt")
