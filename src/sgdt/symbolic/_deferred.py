"""ConfigSpace, loaded when something uses it rather than whenever unified-planning's engines are.

``unified_planning.engines.engine`` imports ``ConfigSpace.ConfigurationSpace`` for one return
annotation and the default of ``Engine.get_configuration_space``, which only hyper-parameter
tuning calls. ConfigSpace imports SciPy's statistics, which is most of a second of every process
that validates or solves a plan (1.6 s on a 2.0 GHz Xeon), and sgdt never tunes an engine.

``defer_configspace`` puts a module in ``sys.modules`` whose ``ConfigurationSpace`` builds the
real class's instances and whose every other attribute loads the real package (after which the
module mirrors it, and ``import ConfigSpace`` gives the real one). Nothing is deferred when
ConfigSpace is already imported or not installed (then unified-planning fails as it would).
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
import types

NAME = "ConfigSpace"


class _Deferred(types.ModuleType):
    def __getattr__(self, name: str):
        if name.startswith("__"):  # the import system's probes (__path__, __file__...)
            raise AttributeError(name)
        return getattr(load(), name)


class _ConfigurationSpace:
    """Stands in for ``ConfigSpace.ConfigurationSpace``: constructing one loads the package and
    returns the real class's instance."""

    def __new__(cls, *args, **kwargs):
        return load().ConfigurationSpace(*args, **kwargs)


def defer_configspace() -> bool:
    """Install the deferred module; True when it was installed by this call."""
    if NAME in sys.modules or importlib.util.find_spec(NAME) is None:
        return False
    module = _Deferred(NAME, __doc__)
    module.ConfigurationSpace = _ConfigurationSpace
    sys.modules[NAME] = module
    return True


def load() -> types.ModuleType:
    """The real ConfigSpace package (imported now if only the deferred module is there)."""
    current = sys.modules.get(NAME)
    if not isinstance(current, _Deferred):
        return current if current is not None else importlib.import_module(NAME)
    del sys.modules[NAME]
    try:
        real = importlib.import_module(NAME)
    except BaseException:
        sys.modules[NAME] = current
        raise
    vars(current).update(vars(real))  # who holds the deferred module sees the real one
    return real
