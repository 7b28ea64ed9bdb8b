"""unified-planning's engines come in without ConfigSpace (and SciPy); ConfigSpace itself is
the real package for anyone who imports it, before or after."""

from __future__ import annotations

import subprocess
import sys

from sgdt.data import domain_path

SANDWICH = (str(domain_path("sandwich-making")), "examples/sandwich-6.pddl",
            "examples/sandwich-6.plan")


def _run(code: str) -> str:
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, cwd=root)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


VALIDATE_AND_SOLVE = (
    "import sys\nfrom sgdt.symbolic.pddl import load_task\n"
    "from sgdt.symbolic.validate import validate\nfrom sgdt.symbolic.solve import solve\n"
    f"task = load_task({SANDWICH[0]!r}, {SANDWICH[1]!r})\n"
    f"assert validate(task, open({SANDWICH[2]!r}).read()).valid\n"
    "assert solve(task).length == 12\n"
    "print('loaded', 'scipy' in sys.modules, 'ConfigSpace' in sys.modules)\n")


def test_validate_and_solve_load_neither_configspace_nor_scipy():
    assert "loaded False False" in _run(VALIDATE_AND_SOLVE)


def test_configspace_is_the_real_package_afterwards_and_the_engines_get_its_class():
    out = _run(
        VALIDATE_AND_SOLVE +
        "import importlib.util\nimport ConfigSpace\nimport ConfigSpace.hyperparameters as CSH\n"
        "assert importlib.util.find_spec('ConfigSpace') is not None and ConfigSpace.__version__\n"
        "from ConfigSpace import *  # noqa\nFloat('x', (0.0, 1.0))\n"
        "import unified_planning.engines.engine as e\n"
        "space = e.Engine.get_configuration_space()\n"  # the one use in unified-planning
        "print('real', type(space) is ConfigSpace.ConfigurationSpace,\n"
        "      e.ConfigurationSpace is ConfigSpace.ConfigurationSpace,\n"
        "      CSH.UniformFloatHyperparameter.__module__.startswith('ConfigSpace'))\n")
    assert "real True True True" in out


def test_the_engines_default_space_is_real_before_anyone_imports_configspace():
    out = _run(
        VALIDATE_AND_SOLVE +
        "import unified_planning.engines.engine as e\n"
        "space = e.Engine.get_configuration_space()\n"
        "import ConfigSpace\n"
        "print('real', isinstance(space, ConfigSpace.ConfigurationSpace),\n"
        "      e.ConfigurationSpace is ConfigSpace.ConfigurationSpace)\n")
    assert "real True True" in out


def test_nothing_is_deferred_once_the_real_package_is_imported():
    out = _run("import ConfigSpace, sys\nreal = sys.modules['ConfigSpace']\n"
               "from sgdt.symbolic._deferred import import_engines\nimport_engines()\n"
               "import unified_planning.engines.engine as e\n"
               "print(sys.modules['ConfigSpace'] is real,\n"
               "      e.ConfigurationSpace is real.ConfigurationSpace)")
    assert out.split() == ["True", "True"]


def test_threads_importing_the_engines_at_once_all_get_them():
    out = _run(
        "import sys, threading\nfrom sgdt.symbolic._deferred import import_engines\n"
        "got = []\n"
        "def work():\n"
        "    got.append(import_engines().PlanGenerationResultStatus.SOLVED_OPTIMALLY)\n"
        "threads = [threading.Thread(target=work) for _ in range(4)]\n"
        "[t.start() for t in threads]; [t.join() for t in threads]\n"
        "print(len(got), 'ConfigSpace' in sys.modules, 'scipy' in sys.modules)")
    assert out.split() == ["4", "False", "False"]
