"""ConfigSpace is loaded when used, not whenever unified-planning's engines are imported."""

from __future__ import annotations

import subprocess
import sys


def _run(code: str) -> str:
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


def test_engines_load_without_scipy_and_configspace_works_when_asked():
    out = _run(
        "import sys\nimport sgdt.symbolic\nimport unified_planning.engines as e\n"
        "print('before', 'scipy' in sys.modules)\n"
        "space = e.engine.Engine.get_configuration_space()\n"  # the one use in UP
        "import ConfigSpace\n"
        "print('after', 'scipy' in sys.modules, type(space).__module__,\n"
        "      isinstance(space, ConfigSpace.ConfigurationSpace),\n"
        "      sys.modules['ConfigSpace'].__file__ == ConfigSpace.__file__)\n")
    assert "before False" in out
    assert "after True ConfigSpace.configuration_space True True" in out


def test_any_other_name_loads_the_real_package_for_whoever_holds_the_module():
    out = _run(
        "import sys\nimport sgdt.symbolic\nimport ConfigSpace as cs\n"
        "print('deferred', 'scipy' in sys.modules, type(cs).__name__)\n"
        "f = cs.Float('x', (0.0, 1.0))\n"  # a name the stand-in does not define
        "import ConfigSpace\n"
        "print('real', type(ConfigSpace).__name__, cs.ConfigurationSpace is "
        "ConfigSpace.ConfigurationSpace, type(f).__name__)\n")
    assert "deferred False _Deferred" in out
    assert "real module True UniformFloatHyperparameter" in out


def test_nothing_is_deferred_once_the_real_package_is_imported():
    out = _run("import ConfigSpace\nfrom sgdt.symbolic._deferred import defer_configspace\n"
               "import sys\nprint(defer_configspace(), type(sys.modules['ConfigSpace']).__name__)")
    assert out.split() == ["False", "module"]
