"""Gymnasium ids of sgdt's environments, registered without importing pybullet or torch.

``import sgdt`` calls :func:`register_when_imported`: if Gymnasium is loaded, the ids are
registered at once; if not, they are registered the moment it is imported (a one-shot import
hook), so ``import sgdt`` never pays for Gymnasium itself and ``sgdt --help`` stays fast. The
entry points are strings: the simulator loads only when an environment is made.
"""

from __future__ import annotations

import importlib.abc
import importlib.util
import sys

ENV_IDS = {
    "sgdt/SandwichMaking-v0": "sgdt.sim.env:SandwichMakingEnv",
    "sgdt/GroceryPacking-v0": "sgdt.sim.env:GroceryPackingEnv",
    "sgdt/CubeSorting-v0": "sgdt.sim.env:CollabEnv",  # with ENV_KWARGS' task
}
ENV_KWARGS = {"sgdt/CubeSorting-v0": {"task": "sort"}}


def register_envs() -> None:
    """Register the environments with Gymnasium (idempotent)."""
    import gymnasium as gym

    for env_id, entry in ENV_IDS.items():
        if env_id not in gym.registry:
            gym.register(env_id, entry_point=entry, kwargs=ENV_KWARGS.get(env_id, {}))


class _AfterGymnasiumImport(importlib.abc.MetaPathFinder):
    """Finds nothing itself; wraps Gymnasium's own loader so registration follows its import."""

    def find_spec(self, name, path, target=None):
        if name != "gymnasium":
            return None
        sys.meta_path.remove(self)  # one shot, and lets the real finders answer below
        spec = importlib.util.find_spec(name)
        if spec is None or spec.loader is None:
            return spec
        load = spec.loader.exec_module

        def exec_module(module):
            load(module)
            register_envs()

        spec.loader.exec_module = exec_module
        return spec


def register_when_imported() -> None:
    if "gymnasium" in sys.modules:
        register_envs()
    elif not any(isinstance(f, _AfterGymnasiumImport) for f in sys.meta_path):
        sys.meta_path.insert(0, _AfterGymnasiumImport())
