"""unified-planning's engines, imported without loading ConfigSpace until something uses it.

``unified_planning.engines.engine`` imports ``ConfigSpace.ConfigurationSpace`` for one return
annotation and the default of ``Engine.get_configuration_space``, which only hyper-parameter
tuning calls. ConfigSpace imports SciPy's statistics: 1.2 s of the 1.6 s that importing the
engines takes on a 2-core AMD EPYC (benchmarks/results/planner/cli-epyc.md), paid by every
process that validates or solves a plan, and sgdt never tunes an engine.

:func:`import_engines` (called by :func:`sgdt.symbolic.pddl.quiet_up`, which every parse and
solve calls first) imports the engines with a stand-in ConfigSpace module in
``sys.modules`` and removes it again as soon as they are in, so anyone who imports ConfigSpace
afterwards (a user, ray.tune) gets the real package. The engines keep the stand-in's
``ConfigurationSpace``, whose construction imports the real package, returns the real class's
instance and puts the real class back into the engines' module. Nothing is deferred when
ConfigSpace is already imported or not installed (then unified-planning fails as it would).
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
import threading
import types

NAME = "ConfigSpace"
ENGINES = "unified_planning.engines"
_LOCK = threading.RLock()


class _ConfigurationSpace:
    """Stands in for ``ConfigSpace.ConfigurationSpace`` in unified-planning's engine module."""

    def __new__(cls, *args, **kwargs):
        return load().ConfigurationSpace(*args, **kwargs)


class _Deferred(types.ModuleType):
    """The stand-in module, in ``sys.modules`` only while the engines are imported."""

    def __getattr__(self, name: str):
        if name.startswith("__"):  # the import system's probes (__path__, __file__...)
            raise AttributeError(name)
        return getattr(load(), name)


def import_engines() -> types.ModuleType:
    """``unified_planning.engines``, imported (once) with ConfigSpace deferred. Under the lock
    always: a thread must not take the module while another is still importing it."""
    with _LOCK:
        if ENGINES in sys.modules:
            return importlib.import_module(ENGINES)  # waits for an import under way
        stand_in = None
        try:
            if NAME not in sys.modules and importlib.util.find_spec(NAME) is not None:
                stand_in = _Deferred(NAME, "A stand-in: see sgdt.symbolic._deferred")
                stand_in.ConfigurationSpace = _ConfigurationSpace
                sys.modules[NAME] = stand_in
            return importlib.import_module(ENGINES)
        finally:
            if stand_in is not None and sys.modules.get(NAME) is stand_in:
                del sys.modules[NAME]


def load() -> types.ModuleType:
    """The real ConfigSpace package, imported now if need be; unified-planning's engine module
    gets the real ``ConfigurationSpace`` back."""
    with _LOCK:
        if isinstance(sys.modules.get(NAME), _Deferred):
            del sys.modules[NAME]  # asked for while the engines are being imported
        real = importlib.import_module(NAME)
        engine = sys.modules.get(ENGINES + ".engine")
        if engine is not None and getattr(engine, "ConfigurationSpace", None) is \
                _ConfigurationSpace:
            engine.ConfigurationSpace = real.ConfigurationSpace
        return real
