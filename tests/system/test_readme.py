"""The README stays true to the tree: its Layout block is what scripts/layout.py prints, its
first screen has the set-up, the test command and plan_and_execute, its docs/ links resolve,
and the section `sgdt reproduce --readme` rewrites is there exactly once."""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "README.md"
RESULTS_BEGIN = "<!-- sgdt reproduce --readme: begin (generated from report.json; do not edit) -->"
RESULTS_END = "<!-- sgdt reproduce --readme: end -->"
LINK = re.compile(r"\]\(([^)\s]+)\)")


def load_layout():
    spec = importlib.util.spec_from_file_location("layout", ROOT / "scripts" / "layout.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


layout = load_layout()


def slug(heading: str) -> str:
    """GitHub's anchor for a Markdown heading."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower().replace("`", ""))
    return text.replace(" ", "-")


def anchors(path: Path) -> set[str]:
    text = re.sub(r"```.*?```", "", path.read_text(encoding="utf-8"), flags=re.DOTALL)
    return {slug(m) for m in re.findall(r"^#+\s+(.*)$", text, re.MULTILINE)}


def test_layout_block_is_what_the_script_prints():
    block = layout.block(README.read_text(encoding="utf-8"))
    assert block == layout.generate(ROOT), (
        "README.md's Layout is stale: run python scripts/layout.py --readme README.md")


def test_layout_lists_every_module_and_package():
    block = layout.generate(ROOT)
    src = ROOT / "src" / "sgdt"
    for path in src.rglob("*.py"):
        if "__pycache__" in path.parts or path.name == "__main__.py":
            continue
        rel = path.relative_to(ROOT)
        name = (f"`{rel.parent.as_posix()}/`" if path.name == "__init__.py"
                else f"`{rel.as_posix()}`")
        assert name in block, name
    assert "__main__" not in block and "__pycache__" not in block


def test_first_screen_has_the_commands_and_the_api():
    head = "\n".join(README.read_text(encoding="utf-8").splitlines()[:40])
    for needed in ("bash scripts/setup", ".venv/bin/python -m pytest", "plan_and_execute"):
        assert needed in head, f"{needed!r} is not in the README's first 40 lines"


def test_docs_links_resolve():
    readme = README.read_text(encoding="utf-8")
    docs = [t for t in LINK.findall(readme) if t.split("#")[0].startswith("docs/")]
    assert docs, "the README links no docs/ page"
    pages = sorted((ROOT / "docs").glob("*.md"))
    for source, target in [(README, t) for t in docs] + [
            (p, t) for p in pages for t in LINK.findall(p.read_text(encoding="utf-8"))]:
        if re.match(r"[a-z]+://", target):
            continue
        file, _, anchor = target.partition("#")
        path = (source.parent / file).resolve() if file else source
        assert path.is_file(), f"{source.name}: link to {target} points at no file"
        if anchor and path.suffix == ".md":
            assert anchor in anchors(path), f"{source.name}: no heading for #{anchor} in {file}"


def test_every_docs_page_is_linked_from_the_readme():
    linked = {t.split("#")[0] for t in LINK.findall(README.read_text(encoding="utf-8"))}
    for page in (ROOT / "docs").glob("*.md"):
        assert f"docs/{page.name}" in linked, f"docs/{page.name} is not linked from the README"


def test_generated_results_markers_once_each():
    text = README.read_text(encoding="utf-8")
    assert text.count(RESULTS_BEGIN) == 1 and text.count(RESULTS_END) == 1
    assert text.index(RESULTS_BEGIN) < text.index(RESULTS_END)
    from sgdt.eval.reproduce import README_BEGIN, README_END

    assert (README_BEGIN, README_END) == (RESULTS_BEGIN, RESULTS_END)


def write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)


def test_script_walks_any_tree(tmp_path):
    src = tmp_path / "src" / "sgdt"
    write(src / "__init__.py", '"""The package. More."""\n')
    write(src / "__main__.py", '"""Not listed."""\n')
    write(src / "cli" / "__init__.py", '"""The command line: ``sgdt``.\n\nDetails."""\n')
    write(src / "cli" / "run.py", '"""Runs :func:`main` | pipes escaped.\nSecond line."""\n')
    write(src / "cli" / "__pycache__" / "x.py", "")
    write(src / "zeta.py", "x = 1\n")
    write(src / "symbolic" / "problem.py", '"""A problem? Yes."""\n')
    (tmp_path / "docs").mkdir()
    out = layout.generate(tmp_path)
    rows = [line for line in out.splitlines() if line.startswith("| `")]
    assert rows == [
        "| `src/sgdt/` | The package. |",
        "| `src/sgdt/symbolic/` | *(namespace package)* |",
        "| `src/sgdt/symbolic/problem.py` | A problem? |",
        "| `src/sgdt/cli/` | The command line: `sgdt`. |",
        "| `src/sgdt/cli/run.py` | Runs `main` \\| pipes escaped. |",
        "| `src/sgdt/zeta.py` | *(no docstring)* |",
        f"| `docs/` | {layout.FOLDERS['docs/']} |",
    ]


def test_rewrite_replaces_only_the_block(tmp_path):
    write(tmp_path / "src" / "sgdt" / "__init__.py", '"""Pkg."""\n')
    readme = tmp_path / "README.md"
    readme.write_text(f"# T\n\nbefore\n{layout.BEGIN}\nstale\n{layout.END}\nafter\n")
    assert layout.rewrite(readme, tmp_path)
    text = readme.read_text()
    assert text.startswith("# T\n\nbefore\n" + layout.BEGIN + "\n| module |")
    assert text.endswith(layout.END + "\nafter\n") and "stale" not in text
    assert not layout.rewrite(readme, tmp_path)  # already current
    assert [p.name for p in tmp_path.iterdir() if p.name.endswith(".tmp")] == []
    readme.write_text("# no markers\n")
    with pytest.raises(ValueError, match="layout: begin"):
        layout.rewrite(readme, tmp_path)
    assert readme.read_text() == "# no markers\n"
