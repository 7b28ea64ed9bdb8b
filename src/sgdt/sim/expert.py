"""The scripted expert: turns the env's current subgoal into waypoint actions.

The acting tool rises to a hover height, crosses over, then descends onto the grasp or
place point; the other tools rise too and go to their rest poses. Each action stays within the
constraint checker's maximum step, so the expert's own actions pass unchanged. With
``noise`` (fading out on the final approach), ``detour`` and ``hesitate`` (shorter steps,
so subgoals take between n and h steps) and ``miss`` (the step that would land on the
grasp or place point lands a few centimetres off, and the next step corrects it) it also
produces the perturbed, non-optimal demonstrations that data collection wants. Misses
matter: without them the data never shows a tool close to its point but not on it, so a
learned policy that lands slightly off has never seen how to recover.
"""

from __future__ import annotations

import time

import numpy as np


APPROACH_XY = 0.01
"""m: how close over its point in xy the tool comes at the env's approach height before it
goes down (RoCo's own expert: within a centimetre of each waypoint)."""
APPROACH_WAIT = 20
"""Control steps at the approach stop after which the tool goes down whatever xy is left (a
grip that leans where no upright one reaches may not settle within APPROACH_XY)."""
APPROACH_STEP = 0.03
"""m: the longest move down from the approach height (servo-driven joints move apart in one
long move, and the humanoid's hand bowed 4-5 cm aside into the bread behind its food)."""


class Expert:
    def __init__(self, env, noise: float = 0.0, detour: float = 0.0, seed: int = 0,
                 hesitate: float = 0.0, miss: float = 0.0):
        self.env, self.noise, self.detour, self.hesitate = env, noise, detour, hesitate
        self.miss = miss
        self.rng = np.random.default_rng(seed)
        self.new_episode()

    def new_episode(self) -> None:
        self._detour_for: dict[int, np.ndarray] = {}
        self._detour_steps: dict[int, int] = {}
        self._missed: set[int] = set()  # subgoals whose landing was already perturbed (or not)
        self._at_stop: dict[int, int] = {}  # PICK subgoal -> steps its tool spent at the stop

    def waypoint(self, tool: np.ndarray, point: np.ndarray, hover: float,
                 approach: float = 0.0, waited: bool = False) -> np.ndarray:
        flat = np.linalg.norm(tool[:2] - point[:2])
        within = getattr(self.env, "descend_within", 0.03)
        if flat <= within:
            # down (or up) onto the point, correcting what xy is left; with ``approach``, first
            # to a stop that high over it (servo-driven arms bow aside on a long move); once
            # ``waited`` there, down whatever xy is left
            over = point + np.array([0.0, 0.0, approach])
            if over[2] > point[2] and tool[2] > over[2] - 0.01 \
                    and (tool[2] > over[2] + 0.02 or flat > APPROACH_XY and not waited):
                return over  # (below the stop, on the way down: on down)
            return point.copy()
        if tool[2] < hover - 0.02 and flat > within:
            return np.array([tool[0], tool[1], hover])  # rise first
        return np.array([point[0], point[1], hover])  # cross over at hover height

    def act(self) -> np.ndarray:
        env = self.env
        goals = env.goals()  # arm index -> the subgoal it carries out (one, or in parallel more)
        tools = env.tools()
        step = env.rules.max_step * 0.98
        action = np.empty(tools.size)
        for i in range(len(tools)):
            sg = goals.get(i)
            hover = max(env.hover, *(g.point[2] + 0.05 for g in goals.values())) \
                if goals else env.hover
            # a grasp is come down to from the env's approach height (a PUT's own item hangs
            # over the point: it lands as it comes)
            approach = getattr(env, "approach", 0.0) if sg is not None and sg.verb == "PICK" \
                else 0.0
            if sg is not None:
                if approach and abs(tools[i][2] - sg.point[2] - approach) <= 0.02:
                    self._at_stop[sg.index] = self._at_stop.get(sg.index, 0) + 1
                goal = self.waypoint(tools[i], sg.point, hover, approach,
                                     self._at_stop.get(sg.index, 0) >= APPROACH_WAIT)
                if self.detour and sg.index not in self._detour_for:
                    self._detour_for[sg.index] = (self.rng.normal(0, 0.08, 3) if
                                                  self.rng.random() < self.detour else np.zeros(3))
                bump = self._detour_for.get(sg.index)
                # a detour lasts at most three steps, only while crossing far from the point
                # (a lasting one could pin the tool to its workspace box)
                if (bump is not None and bump.any()
                        and np.linalg.norm(tools[i][:2] - sg.point[:2]) > 0.2):
                    goal = goal + bump * np.array([1, 1, 0.5])
                    self._detour_steps[sg.index] = self._detour_steps.get(sg.index, 0) + 1
                    if self._detour_steps[sg.index] >= 3:
                        self._detour_for[sg.index] = np.zeros(3)
            else:  # to rest, also rising first: straight back, it could clip a tall item
                goal = self.waypoint(tools[i], env.rest[i], hover)
            limit = step
            if approach and np.array_equal(goal, sg.point):
                limit = min(step, APPROACH_STEP)  # from the stop down, in short moves
            delta = goal - tools[i]
            length = np.linalg.norm(delta)
            if length > limit:
                delta *= limit / length
            if self.hesitate and sg is not None and self.rng.random() < self.hesitate:
                delta = delta * self.rng.uniform(0.2, 0.6)  # a shorter step: more steps
            target = tools[i] + delta
            if (self.miss and sg is not None and sg.index not in self._missed
                    and np.allclose(goal, sg.point) and length <= limit):
                self._missed.add(sg.index)  # one draw per subgoal, at its landing step
                if self.rng.random() < self.miss:
                    # 2.5-5 cm in a uniformly random direction: beyond the env's tolerance,
                    # and zero-mean, so imitation learns no bias at the landing step itself
                    u = self.rng.normal(size=3)
                    target = target + u / np.linalg.norm(u) * self.rng.uniform(0.025, 0.05)
            if self.noise:
                # full noise far away, none on the final approach, so the episode completes
                near = np.linalg.norm(tools[i] - (sg.point if sg is not None else env.rest[i]))
                target = target + self.rng.normal(0, self.noise, 3) * min(1.0, near / 0.3)
            action[3 * i:3 * i + 3] = target
        return action.astype(np.float32)


def run_episode(env, expert: Expert | None = None, seed: int | None = None,
                record: bool = False, watch=None) -> dict:
    """Run one episode with the expert; return the env's report plus timings. ``watch``: the
    closed loop's monitor, as :func:`sgdt.gcdt.rollout.run_gcdt` takes it."""

    start = time.perf_counter()
    env.record = record
    obs, info = env.reset(seed=seed)
    expert = expert or Expert(env)
    expert.env = env
    expert.new_episode()
    frames = [env.annotated_frame()] if record else []
    if watch is not None:
        watch.start(env)
    while True:
        obs, reward, terminated, truncated, info = env.step(expert.act())
        if watch is not None:
            verdict = watch(env, info, terminated or truncated)
            if verdict == "stop":
                break
            if verdict == "replanned":
                terminated = env.k >= len(env.subgoals)
                truncated = not terminated and env.t >= env.h * len(env.subgoals)
        if terminated or truncated:
            break
    report = env.report()
    if watch is not None:
        report["monitor"] = watch.report()
    report.update(seconds=time.perf_counter() - start, spec=env.task_spec.name,
                  frames=env.frames if record else [])
    if record:
        report["frames"] = frames + env.frames
    return report
