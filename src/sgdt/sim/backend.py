"""The simulator behind one small interface: what the env, the monitor's perception and the
disturbances ask of a scene, whichever physics engine holds it.

Two implementations: :class:`sgdt.sim.scene.Scene` (PyBullet: the re-created tables, kinematic
arms on rails, grasps as fixed constraints) and :class:`sgdt.sim.rocobench.RoCoScene`
(MuJoCo: RoCoBench's own MJCF scenes and robots, grasps as RoCo makes them, with weld
equalities). Names are the task's: items and fixtures as the PDDL problem names them, arms as
the domain's robots (chad, dave, alice, bob); positions are world metres, z up.

A backend is chosen by name (:func:`scene_class`), imported when asked for, so a machine
without MuJoCo runs the PyBullet scene as before. What the env asks of a backend beyond its
scene (defaults, what it does not run yet, how its items behave) is an :class:`EnvSim`
(:func:`env_sim`): :class:`PyBulletSim` here, ``RoCoSim`` in :mod:`sgdt.sim.rocobench_env`.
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
        """The centre of an item's top face (or of a place's surface)."""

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


ENV_SIMS = {"pybullet": ("sgdt.sim.backend", "PyBulletSim"),
            "rocobench": ("sgdt.sim.rocobench_env", "RoCoSim")}


class EnvSim:
    """What :class:`~sgdt.sim.env.CollabEnv` asks of a simulator beyond its scene object: its
    defaults, what it does not run yet, and how its items behave."""

    name: str
    h: int
    """Control steps per subgoal in the step budget."""
    descend_within: float
    """m: how far off its point in xy the scripted expert's tool still goes down onto it
    (:meth:`descend`'s default)."""
    coal_collisions: bool
    """Whether the coal collision rule applies (its models are sgdt's PyBullet arms)."""
    settling: bool
    """Whether items come to rest where the physics leaves them rather than where the plan set
    them down: then a PICK's point is read from where its item lies when the step begins (and
    again if it moves), a PUT's from the scene's ``put_point(subgoal)`` where it gives one
    (None: the plan's point stands), and a PUT completes when its item rests on its target."""

    def check(self, task: str, *, disturb: bool, robustness: bool, gui: bool,
              parallel: bool, monitor: bool = False) -> None:
        """Refuse, with an InputError, what the env does not run on this backend (``monitor``:
        the closed loop's perception, which reads the scene)."""

    def rest(self, task: str) -> np.ndarray:
        """The arms' rest poses (tool xyz each, in the domain's arm order)."""
        raise NotImplementedError

    def hover(self, task: str) -> float:
        """The height the scripted waypoint expert crosses at (m)."""
        raise NotImplementedError

    def descend(self, task: str) -> float:
        """m: how far off its point in xy the scripted expert's tool goes down onto it in
        ``task``."""
        return self.descend_within

    def approach(self, task: str) -> float:
        """m: the height over its point at which the scripted expert's tool stops before it
        goes down onto it (0: straight down)."""
        return 0.0

    def rules(self, task: str):
        """The default constraint rules' path (None: the task's own)."""
        return None

    def assets(self, given: str | None) -> str | None:
        """The folder of the backend's scene files, resolved from what the user gave (the
        folder every worker process loads); None for a backend whose scenes are installed."""
        return None

    def scene(self, spec, *, gui: bool, seed: int, rocobench=None):
        """(the episode's scene, the geometry h(.) reads: None for the family's own). The
        scene also tells the env where h(.) puts a PICK's point for an item now
        (``grasp_point(name)``)."""
        raise NotImplementedError

    def report(self, scene) -> dict:
        """The backend's own figures in an episode's report."""
        return {}


class PyBulletSim(EnvSim):
    """sgdt's PyBullet scene: kinematic arms that take two or three control steps a subgoal,
    and items that stay exactly where they are put."""

    name, h, descend_within, coal_collisions, settling = "pybullet", 20, 0.03, True, False

    def rest(self, task: str) -> np.ndarray:
        from sgdt.sim.encoder import rest_poses

        return rest_poses(task)

    def hover(self, task: str) -> float:
        from sgdt.sim.tasks import scene_task

        return scene_task(task).hover

    def scene(self, spec, *, gui: bool, seed: int, rocobench=None):
        from sgdt.sim.scene import Scene

        return Scene(spec, gui=gui, seed=seed), None


def env_sim(name: str) -> EnvSim:
    """The :class:`EnvSim` of the simulator ``name`` (pybullet or rocobench)."""
    from importlib import import_module

    from sgdt.errors import InputError

    if name not in ENV_SIMS:
        raise InputError(f"sim must be {' or '.join(ENV_SIMS)}, not {name!r}")
    module, cls = ENV_SIMS[name]
    return getattr(import_module(module), cls)()
