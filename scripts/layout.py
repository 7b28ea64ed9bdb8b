"""Print the README's Layout section: every package and module under src/sgdt with the first
sentence of its docstring, then the top-level folders with one line each.

    python scripts/layout.py                     # print the block
    python scripts/layout.py --readme README.md  # rewrite the block between the markers
    python scripts/layout.py --check README.md   # exit 1 if the block is stale

The tree is read with ``ast`` (nothing is imported), so the script runs with any Python 3.10+
and without the project's dependencies. tests/system/test_readme.py fails when the README's block is
not what this script prints for the current tree.
"""

from __future__ import annotations

import argparse
import ast
import os
import re
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = Path("src") / "sgdt"
BEGIN = "<!-- layout: begin (python scripts/layout.py --readme README.md) -->"
END = "<!-- layout: end -->"
SKIP = {"__pycache__", "__main__.py"}
# The top-level modules and packages in the order data flows: helpers, then the layers of
# tests/system/test_layers.py. Names not listed follow, alphabetically.
ORDER = ("errors", "io", "data", "parallel", "symbolic", "planner", "sim", "gcdt", "monitor",
         "eval", "pipeline", "cli")
FOLDERS = {
    "domains/": "the PDDL domains of the two tasks (sandwich-making, grocery-packing)",
    "prompts/": "the LLM planner's prompt templates, editable; `context/<domain>.txt` per task",
    "rules/": "the constraint rules of each task (`<task>.toml`)",
    "checkpoints/": "the shipped GCDT checkpoints and planner LoRA adapter, each with a README, "
                    "and the `retrain*.sh` scripts that rebuild them",
    "benchmarks/": "benchmark scripts; their committed results in `benchmarks/results/`",
    "examples/": "example problems and plans, one of them broken",
    "scripts/": "set-up (`setup`, `build_llama.py`, `cpu_probe.c`) and `layout.py`, which "
                "writes this section",
    "docs/": "the deep dives linked from this README",
    "tests/": ("the pytest suite: a folder per subpackage (symbolic/, planner/, sim/, gcdt/, "
               "monitor/, eval/, cli/), the top-level modules' tests at tests/, system/ for the "
               "suites that cut across layers"),
    ".ci/": "`run`: what CI runs on a fresh clone",
}


def first_sentence(doc: str | None) -> str:
    """The docstring's first sentence as one Markdown line (reST roles and ``code`` become
    `code`; a pipe is escaped for the table)."""
    if not doc:
        return "*(no docstring)*"
    paragraph = " ".join(doc.strip().split("\n\n", 1)[0].split())
    sentence = re.split(r"(?<=[.?!])\s+", paragraph, maxsplit=1)[0]
    sentence = re.sub(r":\w+:`([^`]+)`", r"`\1`", sentence).replace("``", "`")
    return sentence.replace("|", "\\|")


def docstring(path: Path) -> str | None:
    return ast.get_docstring(ast.parse(path.read_text(encoding="utf-8"), str(path)))


def is_package(path: Path) -> bool:
    """A folder with Python in it, at any depth (a namespace package counts too)."""
    return path.is_dir() and path.name not in SKIP and any(path.rglob("*.py"))


def sort_key(path: Path, top: bool) -> tuple:
    name = path.stem if path.is_file() else path.name
    rank = ORDER.index(name) if top and name in ORDER else len(ORDER)
    return (rank, name)


def modules(package: Path, root: Path) -> list[tuple[str, str]]:
    """(path relative to ``root``, first sentence) for ``package`` and everything in it, depth
    first: the package, its modules, then its subpackages."""
    init = package / "__init__.py"
    rows = [(package.relative_to(root).as_posix() + "/",
             first_sentence(docstring(init)) if init.is_file() else "*(namespace package)*")]
    top = package.relative_to(root) == PACKAGE
    children = sorted((p for p in package.iterdir()
                       if (p.suffix == ".py" and p.is_file() and p.name not in SKIP
                           and p.name != "__init__.py") or is_package(p)),
                      key=lambda p: sort_key(p, top))
    for child in children:
        if child.is_dir():
            rows += modules(child, root)
        else:
            rows.append((child.relative_to(root).as_posix(), first_sentence(docstring(child))))
    return rows


def generate(root: Path = ROOT) -> str:
    """The Markdown between the markers, for the tree under ``root``."""
    lines = ["| module | what it is |", "| --- | --- |"]
    lines += [f"| `{path}` | {text} |" for path, text in modules(root / PACKAGE, root)]
    lines += ["", "| folder | what it holds |", "| --- | --- |"]
    lines += [f"| `{name}` | {text} |" for name, text in FOLDERS.items() if (root / name).is_dir()]
    return "\n".join(lines)


def block(text: str, source: str = "README") -> str:
    """What ``text`` holds between the markers (without them)."""
    if text.count(BEGIN) != 1 or text.count(END) != 1 or text.index(BEGIN) > text.index(END):
        raise ValueError(f"{source} needs the lines {BEGIN!r} and {END!r}, once each, in order")
    return text.split(BEGIN, 1)[1].split(END, 1)[0].strip("\n")


def rewrite(readme: Path, root: Path = ROOT) -> bool:
    """Replace the block in ``readme`` with :func:`generate`'s, atomically (a temporary file in
    the same folder, then os.replace). True if the file changed."""
    text = readme.read_text(encoding="utf-8")
    block(text, str(readme))
    head, rest = text.split(BEGIN, 1)
    tail = rest.split(END, 1)[1]
    new = f"{head}{BEGIN}\n{generate(root)}\n{END}{tail}"
    if new == text:
        return False
    fd, tmp = tempfile.mkstemp(dir=readme.parent, prefix=f".{readme.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(new)
        os.chmod(tmp, readme.stat().st_mode & 0o777)
        os.replace(tmp, readme)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return True


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--readme", type=Path, help="rewrite the block in this README")
    group.add_argument("--check", type=Path, help="exit 1 if this README's block is stale")
    args = parser.parse_args(argv)
    try:
        if args.readme:
            changed = rewrite(args.readme)
            print(f"{args.readme}: layout {'rewritten' if changed else 'already current'}")
        elif args.check:
            if block(args.check.read_text(encoding="utf-8"), str(args.check)) != generate():
                print(f"{args.check}: the layout block is stale; run "
                      f"python scripts/layout.py --readme {args.check}", file=sys.stderr)
                return 1
        else:
            print(generate())
    except (OSError, ValueError, SyntaxError) as exc:
        print(f"layout: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
