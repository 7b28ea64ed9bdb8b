"""The tests are laid out like the package: a folder per subpackage of src/sgdt (tests/sim/ for
sgdt.sim, ...), the top-level modules' tests at tests/ itself (tests/test_io.py for sgdt.io),
and the suites that cut across layers in tests/system/. Without __init__.py files pytest
imports each test file by its bare name, so no two may share one."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

TESTS = Path(__file__).resolve().parents[1]
SRC = TESTS.parent / "src" / "sgdt"
CROSS_CUTTING = "system"


def _test_files() -> list[Path]:
    return sorted(p for p in TESTS.rglob("test_*.py") if "__pycache__" not in p.parts)


def subpackages() -> set[str]:
    """Every package under src/sgdt, as a path relative to it (``planner``, ``planner/distill``)."""
    return {p.parent.relative_to(SRC).as_posix() for p in SRC.rglob("__init__.py")} - {"."}


def test_every_test_file_lives_where_the_code_it_covers_lives():
    top_level = {p.stem for p in SRC.glob("*.py") if not p.name.startswith("_")}
    packages = subpackages()
    misplaced = []
    for path in _test_files():
        folder = path.parent.relative_to(TESTS).as_posix()
        if folder == ".":
            ok = path.stem.removeprefix("test_") in top_level
        else:
            ok = folder == CROSS_CUTTING or folder in packages
        if not ok:
            misplaced.append(path.relative_to(TESTS).as_posix())
    assert misplaced == [], (
        f"test files belong in tests/<subpackage>/ (one of {sorted(packages)}), in "
        f"tests/{CROSS_CUTTING}/ when they cut across layers, or at tests/ as "
        f"test_<module>.py for a top-level module (one of {sorted(top_level)}): {misplaced}")


def test_every_subpackage_has_a_tests_folder():
    top = {p.split("/")[0] for p in subpackages()}
    missing = sorted(name for name in top if not any((TESTS / name).glob("test_*.py")))
    assert missing == [], f"no tests/<name>/test_*.py for these subpackages of sgdt: {missing}"


def test_test_file_names_are_unique_and_there_is_no_init():
    counts = Counter(p.name for p in _test_files())
    shared = sorted(name for name, n in counts.items() if n > 1)
    assert shared == [], f"two test files share a name (pytest imports them by it): {shared}"
    assert list(TESTS.rglob("__init__.py")) == []
