"""The package's layering holds: every import of every module (function-level ones included)
points at its own layer, a layer below it, or the top-level helpers."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parent.parent / "src" / "sgdt"
HELPERS = {"sgdt.errors", "sgdt.io", "sgdt.data", "sgdt.parallel"}
# What each layer may import besides itself and the helpers.
ALLOWED = {
    "helpers": set(),
    "symbolic": set(),
    "planner": {"symbolic"},
    "sim": {"symbolic"},
    "gcdt": {"sim", "symbolic"},
    "eval": {"gcdt", "sim", "planner", "symbolic", "pipeline"},
    "pipeline": {"gcdt", "sim", "planner", "symbolic"},
    "cli": {"gcdt", "sim", "planner", "symbolic", "pipeline", "eval"},
}


def layer_of(module: str) -> str:
    if module in HELPERS:
        return "helpers"
    parts = module.split(".")
    if len(parts) < 2:
        return "facade"  # `sgdt` itself: the public API, which may reach anything
    if parts[1] == "__main__":
        return "cli"  # `python -m sgdt` is the CLI's second entry point
    return parts[1]


def module_name(path: Path) -> str:
    rel = path.relative_to(SRC.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imported_modules(path: Path) -> list[tuple[int, str]]:
    """(line, sgdt module) for every import in the file, at any depth."""
    name = module_name(path)
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names if a.name.split(".")[0] == "sgdt"]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            if base.split(".")[0] != "sgdt":
                continue
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                # `from sgdt.x import y`: y may be a submodule or a name; either way x is imported,
                # and a submodule y is what matters for layering.
                is_module = (SRC.parent / Path(*sub.split("."))).with_suffix(".py").exists() or \
                    (SRC.parent / Path(*sub.split("."))).is_dir()
                found.append((node.lineno, sub if is_module else base))
    return found


MODULES = sorted(p for p in SRC.rglob("*.py") if "_data" not in p.parts)


def test_layers_cover_the_package():
    layers = {layer_of(module_name(p)) for p in MODULES}
    assert layers <= set(ALLOWED) | {"facade"}, layers - set(ALLOWED)
    assert {"symbolic", "planner", "sim", "gcdt", "eval"} <= layers


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(SRC)))
def test_imports_follow_the_layers(path: Path):
    own = layer_of(module_name(path))
    if own == "facade":
        return
    bad = []
    for line, target in imported_modules(path):
        to = layer_of(target)
        if to == "helpers" or to == own or to in ALLOWED[own]:
            continue
        bad.append(f"{path.relative_to(SRC)}:{line} imports {target} ({own} -> {to})")
    assert not bad, "imports against the layering:\n" + "\n".join(bad)


def test_checker_sees_function_level_and_relative_imports(tmp_path: Path):
    # The walker itself: an import inside a function body and a relative import are both found.
    fake = SRC / "symbolic" / "_layer_probe.py"
    fake.write_text("def f():\n    from sgdt.sim.env import CollabEnv\n    from ..gcdt import model\n")
    try:
        found = [t for _, t in imported_modules(fake)]
    finally:
        fake.unlink()
    assert "sgdt.sim.env" in found and "sgdt.gcdt.model" in found
