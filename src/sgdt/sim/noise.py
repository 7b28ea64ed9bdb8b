"""What a deployment meets and the ideal simulator leaves out: noisy item poses, the arms'
tracking error, action latency, and items whose friction and mass are not the nominal ones.

:class:`Robustness` says how much of each (all zero, the default: none, and
:class:`~sgdt.sim.env.CollabEnv` runs as without it, draw for draw); :class:`Draws` makes one
episode's random draws from a seed the env takes from its own ``np_random``, so
``reset(seed=...)`` reproduces an episode; :class:`Delay` holds the actions still on their way.
Pose noise reaches only what the policy and the encoder are told, tracking noise only where the
arms end up: the items are never moved by it, and physical success is judged on the real scene.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import asdict, dataclass

import numpy as np

from sgdt.errors import InputError
from sgdt.sim.encoder import Subgoal


@dataclass(frozen=True)
class Robustness:
    """How far an episode departs from the ideal robot (every field 0: not at all)."""

    pose_noise: float = 0.0
    """Pose noise, metres: the standard deviation, on each axis, of a Gaussian error on every
    item position the observation shows (drawn at each observation) and on the point the
    subgoal encoder reads for a subgoal's item (drawn when the subgoal begins). The items
    themselves stay where they are."""
    tracking_noise: float = 0.0
    """Tracking error of the arms, metres: the standard deviation, on each axis, of a Gaussian
    error on each tool's commanded target (after the constraint checker, before IK): the tool
    ends that far off the point it was sent to."""
    latency: int = 0
    """Action latency, control steps: the action the policy outputs at step t is executed at
    step t+K (until then the arms hold still); observations are not delayed."""
    randomize_physics: float = 0.0
    """Physics randomisation, a fraction F in [0, 1): every item's lateral friction and mass
    are each scaled by a factor drawn uniformly from [1-F, 1+F] at reset."""

    def __post_init__(self) -> None:
        for name in ("pose_noise", "tracking_noise", "randomize_physics"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value) or value < 0:
                raise InputError(f"{_name(name)} must be a number of 0 or more, not {value!r}")
        if self.randomize_physics >= 1:
            raise InputError(f"{_name('randomize_physics')} is a fraction in [0, 1), not "
                             f"{self.randomize_physics!r} (1 would allow items of no mass)")
        if isinstance(self.latency, bool) or not isinstance(self.latency, (int, np.integer)) \
                or self.latency < 0:
            raise InputError(f"{_name('latency')} is a whole number of steps, 0 or more, not "
                             f"{self.latency!r}")

    @property
    def active(self) -> bool:
        """Whether anything departs from the ideal robot."""
        return any(self.to_dict().values())

    def to_dict(self) -> dict:
        """The settings as plain numbers (a report's record of what it was measured under)."""
        return {k: (int(v) if k == "latency" else float(v)) for k, v in asdict(self).items()}

    def describe(self) -> str:
        """One line naming what is on, e.g. 'pose noise 5 mm, latency 1 step'; 'none'."""
        parts = []
        if self.pose_noise:
            parts.append(f"pose noise {1000 * self.pose_noise:g} mm")
        if self.tracking_noise:
            parts.append(f"tracking error {1000 * self.tracking_noise:g} mm")
        if self.latency:
            parts.append(f"latency {self.latency} step{'s' if self.latency > 1 else ''}")
        if self.randomize_physics:
            parts.append(f"friction and mass ±{100 * self.randomize_physics:g} %")
        return ", ".join(parts) or "none"


def _name(field: str) -> str:
    """A field as the API and the command line name it: ``pose_noise (--pose-noise)``."""
    return f"{field} (--{field.replace('_', '-')})"


class Draws:
    """One episode's random draws under ``config``, from ``seed``. Each disturbance has a
    generator of its own (children of one seed sequence), so switching one on leaves the
    draws of the others as they were."""

    def __init__(self, config: Robustness, seed: int):
        self.config = config
        pose, track, physics = np.random.SeedSequence(seed).spawn(3)
        self._pose = np.random.default_rng(pose)
        self._track = np.random.default_rng(track)
        self._physics = np.random.default_rng(physics)

    def perceived(self, point: np.ndarray) -> np.ndarray:
        """``point`` (..., 3) as perception reports it: off by the pose noise."""
        point = np.asarray(point, float)
        return point + self._pose.normal(0.0, self.config.pose_noise, point.shape)

    def subgoal(self, sg: Subgoal) -> Subgoal:
        """``sg`` as h(.) encodes it from a perception of its item: the point it reads (the
        item's top for a PICK, its place on the target for a PUT) off by a fresh draw of the
        pose noise, and g with it (the acting arm's part of g is that point)."""
        return sg.at(self.perceived(sg.point))

    def tracked(self, target: np.ndarray) -> np.ndarray:
        """Where the tools end up when sent to ``target`` (6,): off by the tracking error."""
        target = np.asarray(target, float)
        return target + self._track.normal(0.0, self.config.tracking_noise, target.shape)

    def randomize(self, scene) -> None:
        """Scale each item's lateral friction and mass in ``scene`` (a
        :class:`~sgdt.sim.scene.Scene`) by factors drawn from [1-F, 1+F]."""
        f, c = self.config.randomize_physics, scene.client
        for body in scene.bodies.values():  # the spec's order: the same draws every time
            friction, mass = self._physics.uniform(1 - f, 1 + f, 2)
            info = c.getDynamicsInfo(body, -1)
            c.changeDynamics(body, -1, mass=info[0] * mass, lateralFriction=info[1] * friction)


class Delay:
    """Actions on their way to the arms: what goes in at step t comes out at step t+K; until
    the first one arrives, the caller's hold action is executed."""

    def __init__(self, steps: int):
        self.steps = int(steps)
        self._queue: deque = deque()

    def __call__(self, action, hold):
        """The action to execute now, given the policy's ``action`` and the ``hold`` one."""
        self._queue.append(np.array(action, copy=True))
        return self._queue.popleft() if len(self._queue) > self.steps else hold
