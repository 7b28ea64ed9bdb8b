"""The package's layering holds: every import of every module (function-level ones included)
points at its own layer, a layer below it, or the top-level helpers."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[2] / "src" / "sgdt"
HELPERS = {"sgdt.errors", "sgdt.io", "sgdt.data", "sgdt.parallel"}
# What each layer may import besides itself and the helpers.
ALLOWED = {
    "helpers": set(),
    "symbolic": set(),
    "planner": {"symbolic"},
    "sim": {"symbolic"},
    "gcdt": {"sim", "symbolic"},
    # the closed loop's symbolic side: the scene as facts, the plan's expected states, replanning
    "monitor": {"sim", "planner", "symbolic"},
    "eval": {"gcdt", "sim", "planner", "symbolic", "monitor", "pipeline"},
    "pipeline": {"gcdt", "sim", "planner", "symbolic", "monitor"},
    # the operator's console, beside the CLI at the top
    "console": {"gcdt", "sim", "planner", "symbolic", "monitor", "pipeline"},
    "cli": {"gcdt", "sim", "planner", "symbolic", "monitor", "pipeline", "eval", "console"},
}


def layer_of(module: str) -> str:
    if module in HELPERS:
        return "helpers"
    parts = module.split(".")
    if len(parts) < 2:
        return "facade"  # `sgdt` itself: the public API, which may reach anything
    if parts[1] == "__main__":
        return "cli"  # `python -m sgdt` is the CLI's second entry point
    if parts[1] == "tasks":
        # a task plug-in's module sits in the layer it is named after (sgdt.tasks.sort.symbolic:
        # symbolic); the packages themselves hold only docstrings
        return parts[3] if len(parts) > 3 else "symbolic"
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


def test_task_plugins_sit_in_their_layers():
    assert layer_of("sgdt.tasks.sort.symbolic") == "symbolic"
    assert layer_of("sgdt.tasks.sort.sim") == "sim"
    assert layer_of("sgdt.tasks.sandwich.monitor") == "monitor"
    plugin_modules = [module_name(p) for p in MODULES if "tasks" in p.relative_to(SRC).parts[:1]]
    assert "sgdt.tasks.sandwich.symbolic" in plugin_modules
    assert all(layer_of(m) in ALLOWED for m in plugin_modules), plugin_modules


def test_checker_sees_function_level_and_relative_imports(tmp_path: Path):
    # The walker itself: an import inside a function body and a relative import are both found.
    fake = SRC / "symbolic" / "_layer_probe.py"
    fake.write_text("def f():\n    from sgdt.sim.env import CollabEnv\n"
                    "    from ..gcdt import model\n")
    try:
        found = [t for _, t in imported_modules(fake)]
    finally:
        fake.unlink()
    assert "sgdt.sim.env" in found and "sgdt.gcdt.model" in found


def import_graph() -> dict[str, set[str]]:
    """{sgdt module: the sgdt modules it imports}, module-level and function-level imports alike.
    An import of a name from a package (``from sgdt.planner import loop``) is an edge to the
    submodule when there is one, else to the package itself."""
    known = {module_name(p) for p in MODULES}
    graph: dict[str, set[str]] = {}
    for path in MODULES:
        name = module_name(path)
        graph[name] = {t for _, t in imported_modules(path) if t in known and t != name}
    return graph


def import_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for nxt in sorted(graph.get(node, ())):
            if nxt not in index:
                visit(nxt)
                low[node] = min(low[node], low[nxt])
            elif nxt in on_stack:
                low[node] = min(low[node], index[nxt])
        if low[node] == index[node]:
            component = []
            while True:
                top = stack.pop()
                on_stack.discard(top)
                component.append(top)
                if top == node:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return found


def test_no_import_cycles():
    # A cycle, even through imports inside functions, means two modules are one idea split in
    # two or a helper lives in the wrong one; either way neither can be read (or loaded) alone.
    cycles = import_cycles(import_graph())
    assert not cycles, "modules that import each other:\n" + "\n".join(
        " <-> ".join(c) for c in cycles)


def test_cycle_finder_sees_a_cycle():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert import_cycles(graph) == [["a", "b", "c"]]
    assert import_cycles({"a": {"b"}, "b": set()}) == []
