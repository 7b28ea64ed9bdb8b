"""The simulator behind one small interface: what the env, the monitor's perception and the
disturbances ask of a scene, whichever physics engine holds it.

Two implementations: :class:`sgdt.sim.scene.Scene` (PyBullet: the re-created tables, kinematic
arms on rails, grasps as fixed constraints) and :class:`sgdt.sim.rocobench.RoCoScene`
(MuJoCo: RoCoBench's own MJCF scenes and robots, grasps as RoCo makes them, with weld
equalities). Names are the task's: items and fixtures as the PDDL problem names them, arms as
the domain's robots (chad, dave, alice, bob); positions are world metres, z up.

A backend is chosen by name (:func:`scene_class`), imported when asked for, so a machine
without MuJoCo runs the PyBullet scene as before.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

BACKENDS = {"pybullet": ("sgdt.sim.scene", "Scene"),
            "rocobench": ("sgdt.sim.rocobench", "RoCoScene")}


@runtime_checkable
class SceneBackend(Protocol):
    """The operations every scene offers."""

    def position(self, name: str) -> np.ndarray:
        """An item's centre (x, y, z)."""

    def top(self, name: str) -> np.ndarray:
        """The centre of an item's top face: where a grasp point of h(.) lies."""

    def holding(self, robot: str) -> str | None:
        """The item the arm holds, if any."""

    def attach(self, robot: str, item: str) -> None:
        """Grasp: the item moves with the arm's tool from now on."""

    def release(self, robot: str, square: bool = False) -> None:
        """Let go of the held item where it is."""

    def set_pose(self, name: str, xyz, yaw: float = 0.0) -> None:
        """Put an item there, at rest (a disturbance, or a scene laid out by hand)."""

    def settle(self, substeps: int) -> None:
        """Let the physics run for ``substeps`` without moving the arms' targets."""

    def render(self, width: int = 640, height: int = 480) -> np.ndarray:
        """An RGB image (height, width, 3) with the arms and the table in view."""

    def close(self) -> None:
        """Free the engine's resources."""


def scene_class(name: str):
    """The scene class of the backend ``name`` (pybullet or rocobench)."""
    from importlib import import_module

    from sgdt.errors import InputError

    if name not in BACKENDS:
        raise InputError(f"unknown simulator {name!r}; choose from {', '.join(BACKENDS)}")
    module, cls = BACKENDS[name]
    return getattr(import_module(module), cls)
