"""Gymnasium environments ``sgdt/SandwichMaking-v0``, ``sgdt/GroceryPacking-v0`` and
``sgdt/CubeSorting-v0`` (three arms).

An episode executes one symbolic plan. Observation: the numeric state s_t of
:mod:`sgdt.sim.encoder`, by default the paper's (the tools, every object, the flag: 31 float32
with two arms; ``obs="subgoal"``: the tools, the subgoal's object and target, the flag).
Action: every tool's next target xyz (3 float32 per arm: 6 in the two-arm tasks), vetted by the
constraint checker. A subgoal completes when the
acting tool is within ``tol`` of its grasp or place point and d_t (all arms against g_t) is
within the paper's 0.1; a PICK then grasps, a PUT releases. The episode ends after the last
subgoal or at h·L steps. With ``robustness`` (:mod:`sgdt.sim.noise`), what the policy is told
and what the arms do depart from the ideal robot: noisy poses, tracking error, latency, physics;
with ``disturb`` (:mod:`sgdt.sim.disturb`) the world itself is disturbed mid-episode. The closed
loop (:mod:`sgdt.monitor.watch`) reaches in through :meth:`CollabEnv.replace_plan`,
:meth:`CollabEnv.stop` and :attr:`CollabEnv.guard`.
"""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path
from typing import Any, Optional, Sequence

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sgdt.errors import InputError
from sgdt.sim.collision import CollisionWorld
from sgdt.sim.constraints import ConstraintChecker, close, load_rules
from sgdt.sim.backend import env_sim
from sgdt.sim.contacts import Contacts, leaving
from sgdt.sim.disturb import Disturb, Disturber
from sgdt.sim.encoder import (DEFAULT_OBS, OBSERVATIONS, arm_names, distance, encode_plan, goal_dim,
                              numeric_state, obs_dim, paper_state)
from sgdt.sim.gif import annotate
from sgdt.sim.noise import Delay, Draws, Robustness
from sgdt.sim.robots import ik_for
from sgdt.sim.success import contact_faults, placement_faults
from sgdt.sim.tasks import scene_task
from sgdt.symbolic.plan import Plan, Step, parse_plan
from sgdt.symbolic.pddl import read_text
from sgdt.symbolic.problem import Problem, spec_from_layout
from sgdt.symbolic.problems import TaskSpec, canonical_plan
from sgdt.symbolic.validate import validate_steps

PAPER_THRESHOLD = 0.1
STALL_REACH = 0.12  # m: (RoCoBench's scene) how far short of its point a stalled PUT lets go
GRASP_REACH = 0.04  # m: a grasp holds an item whose top is this close to the tool
LOW = np.array([-1.6, -0.5, 0.0], np.float32)
HIGH = np.array([1.6, 1.6, 1.2], np.float32)


def _render_modes() -> list[str]:
    # PyBullet's GUI exits the process when there is no display: offer it only with one
    return ["rgb_array", "human"] if os.environ.get("DISPLAY") else ["rgb_array"]


class CollabEnv(gym.Env):
    metadata = {"render_modes": _render_modes(), "render_fps": 6}

    def __init__(self, task: str = "sandwich", items: int = 6, recipe: str | None = None,
                 change: int = 0, problem: Problem | TaskSpec | str | Path | None = None,
                 plan: Plan | Sequence[Step] | Sequence[str] | None = None,
                 seed: int | None = None,
                 render_mode: str | None = None, rules: str | Path | None = None,
                 h: int | None = None, tol: float = 0.02, check_plan: bool = True,
                 unseen: bool = False, obs: str = DEFAULT_OBS,
                 robustness: Robustness | None = None,
                 disturb: Disturb | str | None = None, parallel: bool = False,
                 sim: str = "pybullet", rocobench: str | Path | None = None):
        self.scene_task = scene_task(task)  # InputError for a task without a PyBullet scene
        # the simulator: sgdt's PyBullet scene, or RoCoBench's own MuJoCo scene from a RoCo
        # checkout (sgdt.sim.rocobench_env; ``rocobench``: its folder, else $SGDT_ROCOBENCH);
        # what the env asks of it beyond the scene is its EnvSim (sgdt.sim.backend)
        self.backend = env_sim(sim)
        self.sim, self.rocobench = sim, rocobench
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise InputError(f"render_mode must be one of {self.metadata['render_modes']}")
        self.task, self.items, self.recipe, self.change = task, items, recipe, change
        self.unseen = unseen  # changed items drawn from the foods no training episode has
        if obs not in OBSERVATIONS:
            raise InputError(f"obs must be one of {', '.join(OBSERVATIONS)}, not {obs!r}")
        self.obs = obs  # paper: the paper's state (the default); subgoal: the subgoal observation
        self.robustness = robustness or Robustness()  # pose noise, tracking, latency, physics
        self._draws, self._delay = None, None  # this episode's Draws and Delay, made at reset
        self._told: dict = {}  # subgoal index -> the subgoal as encoded from perceived poses
        self.disturb = Disturb.parse(disturb)  # drop, knock, move, block, remove (sim.disturb)
        self.disturb.check_task(task)
        self.backend.check(task, disturb=self.disturb.active, robustness=self.robustness.active,
                           gui=render_mode == "human", parallel=bool(parallel))
        # steps of different arms at once, where the plan's schedule lets them
        # (sgdt.symbolic.schedule): each arm carries out its next step as soon as the steps
        # that step waits for are done
        self.parallel = bool(parallel)
        self._disturber: Disturber | None = None
        # the closed loop's check before a grasp or a release: guard(env, subgoal) -> bool
        self.guard = None
        self.fixed_problem = self._problem_of(problem) if problem is not None else None
        if self.fixed_problem is not None and self.fixed_problem.family != task:
            raise InputError(f"the problem is a {self.fixed_problem.family} problem, not {task}")
        self.check_plan = check_plan
        # read once here when the problem is known; else at each reset, against its problem
        self.fixed_plan = (self._plan_from(plan, self.fixed_problem)
                           if plan is not None and self.fixed_problem is not None else plan)
        # the step budget: h control steps per subgoal (the backend's default)
        self.render_mode, self.tol = render_mode, tol
        self.h = self.backend.h if h is None else h
        self.robots = arm_names(task)
        self.rest = self.backend.rest(task)
        self.hover = self.backend.hover(task)  # where the scripted expert crosses over
        # how far off its point in xy the expert's tool still goes down onto it
        self.descend_within = self.backend.descend(task)
        self.approach = self.backend.approach(task)  # and where it stops over the point first
        self.rules = load_rules(task, rules or self.backend.rules(task), self.robots)
        if self.rules.collision and not self.backend.coal_collisions:
            raise InputError(f"the coal collision rule checks sgdt's PyBullet arms; on the "
                             f"{sim} scene set collision = false (its own contacts count the "
                             "collisions)", source=str(self.rules.source))
        self._joints: dict[int, list] = {}  # arm index -> joint waypoints for this step
        self._joint_targets: dict[int, np.ndarray] = {}  # ... and the target they reach for
        self.checker = ConstraintChecker(self.rules, self.robots, self._ik_check,
                                         self._collision_check)
        self._world = None  # the coal collision model, built at the first reset that needs it
        n = len(self.robots)  # 3 numbers per arm in the action, the subgoal and the state
        self.observation_space = spaces.Box(-2.0, 2.0, (obs_dim(obs, n),), np.float32)
        self.action_space = spaces.Box(np.tile(LOW, n), np.tile(HIGH, n), (goal_dim(n),),
                                       np.float32)
        self.scene = None
        self._seed = seed
        self.task_spec: TaskSpec | None = None

    @staticmethod
    def _problem_of(problem) -> Problem:
        """A Problem as given, or a spec's; a PDDL path or text must carry its ``sgdt-`` layout
        (only a generated problem pins the scene down), and its PDDL is the spec's own, parsed
        only if a plan is checked."""
        if isinstance(problem, (Problem, TaskSpec)):
            return Problem.of(problem)
        return Problem(spec_from_layout(*read_text(problem, "problem")))

    @staticmethod
    def _plan_from(plan, problem: Problem | None) -> Plan:
        """The plan as a Plan. A user's list of step texts (``"PICK dave ham"``) is read here,
        at the env's edge, against the problem's PDDL; sgdt itself passes Plans."""
        if isinstance(plan, Plan):
            return plan
        plan = list(plan)
        if all(isinstance(s, Step) for s in plan):
            return Plan(plan)
        if problem is None or not all(isinstance(s, str) for s in plan):
            raise InputError("plan must be a Plan (or a list of steps as text, with a problem)")
        return parse_plan("\n".join(plan), problem.pddl, "<plan>")

    # -- episode ------------------------------------------------------------------------------
    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        super().reset(seed=seed if seed is not None else self._seed)
        self._seed = None
        options = options or {}

        if self.fixed_problem is not None:
            problem = self.fixed_problem
        else:
            pseed = seed if seed is not None else int(self.np_random.integers(2**31 - 1))
            problem = Problem(self.scene_task.episode(pseed, items=self.items,
                                                      recipe=self.recipe, change=self.change,
                                                      unseen=self.unseen))
        spec = problem.spec
        given = options.get("plan", self.fixed_plan)
        plan = self._plan_from(given, problem) if given else canonical_plan(spec)
        if given and self.check_plan:
            self._check_plan(problem, plan)
        self.problem, self.task_spec, self.plan = problem, spec, plan
        if self.scene is not None:
            self.scene.close()
        scene_seed = int(self.np_random.integers(2**31 - 1))
        self.scene, self._geometry = self.backend.scene(
            spec, gui=self.render_mode == "human", seed=scene_seed, rocobench=self.rocobench)
        self.subgoals = encode_plan(spec, plan, geometry=self._geometry)
        # disturbances draw from children of the scene's seed (the problem and scene stay those
        # of the undisturbed episode of this seed); with all of them off, nothing is drawn
        rb = self.robustness
        self._draws = Draws(rb, scene_seed) if rb.active else None
        self._delay = Delay(rb.latency) if rb.latency else None
        if rb.randomize_physics:
            self._draws.randomize(self.scene)
        if self.checker.rules.collision:
            self._collision_shapes()  # set-up, not a cost of the first step
        self._scene_seed = scene_seed
        self._disturber = (Disturber(self.disturb, scene_seed, len(self.subgoals))
                           if self.disturb.active else None)
        self.k, self.t, self.flag = 0, 0, False
        self.guard = None  # an episode's monitor sets its own (Watcher.start), after reset
        self.subgoal_started = 0  # the step the current subgoal began at
        self.stopped: str | None = None  # why the episode was ended early (stop())
        self.replans: list[dict] = []  # the plan replaced mid-episode (replace_plan())
        self.min_d = [np.inf] * len(self.subgoals)
        self.completed_at: list[int] = []
        self.frames: list[np.ndarray] = []
        self._told = {}
        self.active: dict[int, int] = {}  # parallel: arm index -> the subgoal it carries out
        self.finished: list[int] = []  # parallel: the subgoals completed, in that order
        self.together = 0  # parallel: control steps in which two or more arms had a subgoal
        if self.parallel:
            from sgdt.symbolic.schedule import schedule

            plan_schedule = schedule(plan, problem.pddl)
            self.waits, self.rounds = plan_schedule.waits_for, plan_schedule.makespan
            self.completed_at = [None] * len(self.subgoals)
            self.started_at: list[int | None] = [None] * len(self.subgoals)
            self._start_ready()
        self._perceive()
        obs = self._obs()
        return obs, self._info([], self._d())

    @staticmethod
    def _check_plan(problem: Problem, plan: Plan) -> None:
        verdict = validate_steps(problem.pddl, plan)
        if not verdict.valid:
            raise InputError(f"the plan does not fit this scene's problem: {verdict.reason}: "
                             + "; ".join(verdict.unsatisfied[:3]))

    @property
    def subgoal(self):
        """The current subgoal, as the encoder made it from what it perceived (in parallel
        execution the earliest one under way)."""
        if self.parallel and self.active:
            k = min(self.active.values())
            return self._told.get(k, self.subgoals[k])
        k = min(self.k, len(self.subgoals) - 1)
        return self._told.get(k, self.subgoals[k])

    def goals(self) -> dict[int, "object"]:
        """The subgoal each arm is carrying out now, by arm index: one at a time, the current
        one's arm; in parallel execution every arm with a step under way."""
        if self.parallel:
            return {i: self._told.get(k, self.subgoals[k]) for i, k in self.active.items()}
        return {} if self.k >= len(self.subgoals) else {self.subgoal.arm_index: self.subgoal}

    def _goal_vector(self) -> np.ndarray:
        """g_t: the current subgoal's; in parallel execution each arm's block is its own
        step's point, or its rest pose while it has none."""
        if not self.parallel:
            return self.subgoal.g
        g = self.rest.copy()
        for i, sg in self.goals().items():
            g[i] = sg.point
        return g.reshape(-1)

    def _start_ready(self) -> None:
        """Parallel execution: give every free arm its next step, if the steps that step
        waits for are done (an arm's own steps wait for each other: its gripper) and its
        sweep along the row of the table keeps clear of every step under way. An arm's sweep
        runs from its tool to its step's point in x, widened by the arms' minimum distance
        (chosen on validation layouts: half of it, plus 2 cm, left arms stuck in a quarter of
        RoCo's layouts): two arms whose sweeps meet would stand in each other's way, the one
        that yields perhaps with no way to make, so the later step waits (the schedule's
        order is kept)."""
        busy = set(self.active)
        tools = self.tools()
        clear = self.rules.min_arm_distance

        def sweep(i: int, sg) -> tuple[float, float]:
            lo, hi = sorted((float(tools[i][0]), float(sg.point[0])))
            return lo - clear, hi + clear

        for k, sg in enumerate(self.subgoals):
            if k in self.done or k in self.active.values() or sg.arm_index in busy:
                continue
            busy.add(sg.arm_index)  # its earlier steps come first, started or not
            if not all(j in self.done for j in self.waits[k]):
                continue
            lo, hi = sweep(sg.arm_index, sg)
            if all(hi < a or b < lo for a, b in (sweep(i, self.subgoals[j])
                                                 for i, j in self.active.items())):
                self.active[sg.arm_index] = k
                self.started_at[k] = self.t
                self._look(k)

    def _perceive(self) -> None:
        """One step at a time: the subgoal beginning now, as h(.) encodes it from a fresh look
        (with pose noise). In parallel execution each step has its look when it starts."""
        if not self.parallel and self.k < len(self.subgoals):
            self._look(self.k)

    def _look(self, k: int) -> None:
        """With pose noise, subgoal ``k`` as h(.) encodes it from a fresh look at its item. On
        RoCoBench's scene a PICK's point is where its item lies as the step begins (a put
        cube there comes to rest where MuJoCo's physics leaves it, not exactly where the plan
        set it down), and a PUT's, where the scene re-aims one (``put_point``: a food onto
        the stack as it stands, the held food's centre over it), is that point."""
        if self.robustness.pose_noise:
            self._told[k] = self._draws.subgoal(self.subgoals[k])
        elif self.backend.settling and self.subgoals[k].verb == "PICK":
            sg = self.subgoals[k]
            self._told[k] = sg.at(self.scene.grasp_point(sg.obj))
        elif self.backend.settling and (point := self.scene.put_point(self.subgoals[k])) \
                is not None:
            self._told[k] = self.subgoals[k].at(point)

    def _follow_items(self) -> None:
        """Where items settle (RoCoBench's scene): a PICK under way whose item has moved by
        more than a centimetre since its look (still settling where the last arm let go of
        it, or nudged) looks again, and so does a re-aimed PUT whose point has moved as much
        (the held food swings on its soft weld)."""
        for k in self.under_way():
            sg = self._told.get(k)
            if sg is None:
                continue
            now = self.scene.grasp_point(sg.obj) if sg.verb == "PICK" \
                else self.scene.put_point(sg)
            if now is not None and float(np.linalg.norm(now - sg.point)) > 0.01:
                self._look(k)

    def tools(self) -> np.ndarray:
        return np.stack([self.scene.tool(r) for r in self.robots])

    def positions(self) -> dict[str, np.ndarray]:
        sg = self.subgoal
        out = {sg.obj: self.scene.top(sg.obj)}
        if sg.target:
            out[sg.target] = self.scene.top(sg.target)
        return out

    def _obs(self, tools: np.ndarray | None = None) -> np.ndarray:
        tools = self.tools() if tools is None else tools
        paper = self.obs == "paper"
        objects = self.task_spec.objects
        positions = {n: self.scene.top(n) for n in objects} if paper else self.positions()
        if self.robustness.pose_noise:  # what perception reports, drawn afresh each time
            positions = {n: self._draws.perceived(p) for n, p in positions.items()}
        if paper:
            return paper_state(tools, objects, positions, self.flag)
        return numeric_state(tools, self.subgoal, positions, self.flag)

    def _d(self) -> float:
        if self.parallel:
            return float(np.linalg.norm(self.tools().reshape(-1) - self._goal_vector()))
        return distance(self.tools(), self.subgoal)

    def _ik_check(self, i: int, target: np.ndarray) -> bool:
        path, ok = self.scene.solve(self.robots[i], target)
        if ok:
            self._joints[i] = path
            self._joint_targets[i] = np.array(target, float)
        return ok

    def _collision_shapes(self):
        """The scene, with the coal model of the arms and fixtures built (once per env)."""

        if self._world is None:
            self._world = CollisionWorld(self.scene_task.arms, self.scene.boxes)
        return self.scene

    def _collision_check(self, target: np.ndarray) -> list[tuple]:
        """What each arm's joint waypoints towards ``target`` (arms, 3) would hit (see
        :class:`sgdt.sim.collision.CollisionWorld`), as (kind, arm index, link, other)."""

        scene = self._collision_shapes()
        paths = []
        for i, robot in enumerate(self.robots):
            cached = self._joint_targets.get(i)
            if i in self._joints and cached is not None and close(cached, target[i]):
                paths.append(self._joints[i])
                continue
            path, ok = scene.solve(robot, target[i])
            self._joints[i], self._joint_targets[i] = path, np.array(target[i], float)
            paths.append(path)
        resolution = self.rules.collision_resolution
        if resolution:  # the joint path from where each arm is now, through its waypoints
            paths = [[scene.arms[r].q, *p] for r, p in zip(self.robots, paths)]
        c = scene.client
        items = {}
        for name, (shape, radius) in scene.coal_items().items():
            pos, orn = c.getBasePositionAndOrientation(scene.bodies[name])
            items[name] = (shape, radius, np.array(pos), orn)
        sg = self.subgoal
        skip = {r: {scene.holding(r)} for r in self.robots}
        # as the scene judges it: the hand may touch the item it picks, and the one it has just
        # put down while it is leaving it (a Panda's fingers still enclose it: refusing that
        # contact would pin the arm there); not the item it puts the held one on
        hand = {r: set() for r in self.robots}
        for step in (self.goals().values() if self.parallel else (sg,)):
            if step.verb == "PICK":
                hand[step.robot].add(step.obj)
        index = {r: i for i, r in enumerate(self.robots)}
        poses, hands = [], []
        for k in range(max(len(p) for p in paths)):
            configs = {r: p[min(k, len(p) - 1)] for r, p in zip(self.robots, paths)}
            now = {r: set(v) for r, v in hand.items()}
            for r, (item, at) in scene.released.items():
                if leaving(ik_for(scene.arms[r].spec).fk(configs[r]) - at):
                    now[r].add(item)
            poses.append(configs)
            hands.append(now)
        _, hits = self._world.check_path(poses, items, skip, hands, self.rules.collision_margin,
                                         resolution, check_first=not resolution)
        return [(h.kind, index[h.arm], h.link, h.other) for h in hits]

    def step(self, action):
        if self.scene is None:
            raise RuntimeError("call reset() before step()")
        if self.k >= len(self.subgoals):  # stepping a finished episode changes nothing
            return self._obs(), 0.0, True, False, {**self._info([], self._d()), **self.report()}
        fired = self._disturber.step(self) if self._disturber is not None else []
        # the item each arm's hand may touch this step (its PICK), known before any IK
        self.scene.picking = {sg.robot: sg.obj for sg in self.goals().values()
                              if sg.verb == "PICK"}
        if self.backend.settling:
            self._follow_items()
        if self.parallel:
            return self._step_parallel(action, fired)
        sg = self.subgoal
        tools = self.tools()
        if self._delay is not None:  # the action arrives K steps late, vetted then; arms hold
            action = self._delay(action, tools.reshape(-1))
        self._joints, self._joint_targets = {}, {}
        safe, changes = self.checker.check(action, tools, sg.arm_index)
        safe, changes = self._hold_lost_grasps(safe, changes, tools, {sg.arm_index: sg})
        self._drive(safe)
        tools = self.tools()
        d = distance(tools, sg)
        self.min_d[self.k] = min(self.min_d[self.k], d)
        acting_error = float(np.linalg.norm(tools[sg.arm_index] - sg.point))
        reward, self.flag = 0.0, False
        if self._at_point(sg, tools, acting_error) and d <= PAPER_THRESHOLD \
                and self._may_complete(sg):
            self._grasp_or_release([sg])
            self.completed_at.append(self.t)
            self.k += 1
            self.subgoal_started = self.t
            self._perceive()
            self.flag, reward = True, 1.0
        return self._end_step(self.k >= len(self.subgoals), reward, d, changes, fired,
                              None if self.flag else tools)

    def _grasp_or_release(self, subgoals) -> None:
        """Carry out the subgoals just reached: a PICK grasps, a PUT lets go; after a release
        the scene settles once."""
        for sg in subgoals:
            if sg.verb == "PICK":
                self.scene.attach(sg.robot, sg.obj)
            else:
                self.scene.release(sg.robot, square=self.scene_task.square_release)
        if any(sg.verb == "PUT" for sg in subgoals):
            self.scene.settle(16)

    def _end_step(self, terminated: bool, reward: float, d: float | None, changes: list[str],
                  fired: list[dict], tools: np.ndarray | None = None):
        """The step's (obs, reward, terminated, truncated, info): out of steps at h per
        subgoal; a finished episode's scene settles and its info carries the report (``d``:
        the step's distance, None: measured then)."""
        truncated = not terminated and self.t >= self.h * len(self.subgoals)
        if terminated:
            self.scene.settle(60)
        info = self._info(changes, self._d() if d is None else d)
        if fired:
            info["disturbances"] = fired
        if terminated or truncated:
            info.update(self.report())
        if self.render_mode == "rgb_array" and getattr(self, "record", False):
            self.frames.append(self.annotated_frame(changes))
        return self._obs(tools), reward, terminated, truncated, info

    def _hold_lost_grasps(self, safe, changes: list[str], tools: np.ndarray,
                          goals: dict) -> tuple[np.ndarray, list[str]]:
        """An arm whose PUT's item is gone from its hand (dropped) does not go on to put it
        down where it may have fallen: it holds still until the plan changes."""
        for i, sg in goals.items():
            if sg.verb == "PUT" and self.scene.holding(sg.robot) != sg.obj:
                safe = np.array(safe, float)
                safe[3 * i:3 * i + 3] = tools[i]
                changes = [*changes, f"grasp lost: {sg.robot} holds its position"]
        return safe, changes

    def _drive(self, safe: np.ndarray) -> None:
        """Move the arms to the vetted targets ``safe`` (off by the tracking error, if any);
        one control step."""
        aims = self._draws.tracked(safe) if self.robustness.tracking_noise else safe
        joints = {}
        for i, robot in enumerate(self.robots):
            path, aim = self._joints.get(i), self._joint_targets.get(i)
            if path is None or aim is None or not close(aim, aims[3 * i:3 * i + 3]):
                # IK rule off, or a rule (or the tracking error) moved the target: solve it
                path, _ = self.scene.solve(robot, aims[3 * i:3 * i + 3])
            joints[robot] = path
        self.scene.contacts.step = self.t + 1
        self.scene.drive(joints)
        self.t += 1

    def _step_parallel(self, action, fired: list[dict]):
        """One control step of parallel execution: every arm with a step under way moves for
        it, each step completes when its arm's tool is within ``tol`` of its point (the
        others' need not be at rest), and freed arms take their next steps. The paper's metric
        counts a step reached when its own arm came within 0.1 of its point (one at a time:
        d over every arm against g)."""
        tools = self.tools()
        if self._delay is not None:
            action = self._delay(action, tools.reshape(-1))
        self._joints, self._joint_targets = {}, {}
        goals = self.goals()
        # every arm with a step yields to those with earlier steps; the idle ones to all
        priority = [i for i, _ in sorted(goals.items(), key=lambda kv: kv[1].index)]
        safe, changes = self.checker.check(action, tools, priority)
        safe, changes = self._hold_lost_grasps(safe, changes, tools, goals)
        self._drive(safe)
        if len(goals) > 1:
            self.together += 1
        tools = self.tools()
        finished = []
        for i, sg in sorted(goals.items(), key=lambda kv: kv[1].index):
            error = float(np.linalg.norm(tools[i] - sg.point))
            k = self.active[i]
            self.min_d[k] = min(self.min_d[k], error)
            # (every arm's guard looks at the scene before any grasp or release of this step:
            # the facts it expects do not yet count the steps completing with it)
            if self._at_point(sg, tools, error) and self._may_complete(sg):
                finished.append(i)
        self._grasp_or_release([goals[i] for i in finished])
        for i in finished:
            k = self.active.pop(i)
            self.finished.append(k)
            self.completed_at[k] = self.t
        while self.k < len(self.subgoals) and self.k in self.done:
            self.k += 1
        if finished:
            self.subgoal_started = self.t
        self._start_ready()  # also a step held back by a sweep that has since cleared
        self.flag = bool(finished)
        return self._end_step(len(self.done) == len(self.subgoals), float(len(finished)),
                              None, changes, fired)

    def _at_point(self, sg, tools: np.ndarray, error: float) -> bool:
        """Whether the acting tool has reached its step's point: within ``tol`` of it. On
        RoCoBench's scene a PUT's held item may also come to rest on what it is put on a
        little before the tool gets there (a weld holds it softly, so how far it hangs below
        the tool varies by a centimetre or two): within ``tol`` in xy and the item touching
        something other than the arm will do. And an arm that carries a heavy item far out can
        stall short of its point (its servos' torque limits; the held weight is not
        compensated): stalled within ``STALL_REACH`` with its item over the place it is put
        on, it lets go there, as RoCo's own expert does when a waypoint is out of reach."""
        if error <= self.tol:
            return True
        if not self.backend.settling or sg.verb != "PUT":
            return False
        tool = tools[sg.arm_index]
        flat = float(np.linalg.norm(tool[:2] - sg.point[:2]))
        if flat <= self.tol and float(tool[2] - sg.point[2]) <= 0.05 \
                and self.scene.resting(sg.robot):
            return True
        return flat <= STALL_REACH and self.scene.stalled(sg.robot) \
            and self.scene.over(sg.obj, sg.target)

    def _may_complete(self, sg) -> bool:
        """Whether the subgoal the tool has reached may complete: a grasp needs its item at
        the tool (an item moved away is not picked from afar), and the closed loop's guard
        (:attr:`guard`, if set) may hold a grasp or a release back while the scene differs
        from what the plan expects there."""
        if sg.verb == "PICK" and float(np.linalg.norm(
                self.scene.top(sg.obj) - self.scene.tool(sg.robot))) > GRASP_REACH:
            return False
        return self.guard is None or bool(self.guard(self, sg))

    # -- progress, one step at a time or at once ---------------------------------------------
    @property
    def done(self) -> set[int]:
        """Parallel: the subgoals completed (:attr:`finished` as a set)."""
        return set(self.finished)

    def completed_steps(self) -> list[int]:
        """The subgoals completed, by index, in the order they completed (one at a time: the
        plan's first ``k``). Any order a parallel episode completes its steps in is an order
        of the plan's partial order, so it reaches the state the plan predicts."""
        return list(self.finished) if self.parallel else list(range(self.k))

    def completed_count(self) -> int:
        """How many subgoals are completed (without copying :meth:`completed_steps`)."""
        return len(self.finished) if self.parallel else self.k

    def under_way(self) -> list[int]:
        """The subgoals being carried out now, by index (one at a time: the current one)."""
        if self.parallel:
            return sorted(self.active.values())
        return [self.k] if self.k < len(self.subgoals) else []

    def remaining_steps(self) -> list[Step]:
        """The plan's steps not completed yet, in plan order."""
        done = set(self.completed_steps())
        return [s for k, s in enumerate(self.plan) if k not in done]

    def step_started(self, k: int) -> int:
        """The control step at which subgoal ``k`` (one under way) began."""
        return self.started_at[k] if self.parallel else self.subgoal_started

    # -- the closed loop's hooks (sgdt.monitor.watch) -------------------------------------
    def current(self) -> tuple[np.ndarray, dict[str, Any]]:
        """The observation and info of now (after :meth:`replace_plan`, the new subgoal's)."""
        return self._obs(), self._info([], self._d())

    def replace_plan(self, steps: Sequence[Step], tops: dict | None = None,
                     why: dict | None = None, task=None) -> None:
        """Replace the subgoals not yet completed with ``steps`` (a plan from the scene as it
        is now), encoded by h(·) from ``tops`` (each present item's top-face centre, as
        perceived; default: the scene's true ones). The completed subgoals stay in the
        report; the step budget grows with the plan (h per subgoal); ``why`` is recorded.
        In parallel execution ``task`` (the parsed PDDL task the steps start from) is needed
        for their schedule."""
        steps = list(steps)
        if tops is None:  # (h(.)'s own points)
            tops = {n: p for n in self.task_spec.objects
                    if (p := self.scene.grasp_point(n))[2] > 0}
        if self.parallel:
            rounds = self._replace_parallel(steps, tops, task)
            self.replans.append({"step": self.t, "subgoal": self.k, "steps": len(steps),
                                 "rounds": rounds, **(why or {})})
            return
        was = self.subgoals[self.k] if self.k < len(self.subgoals) else None
        new = encode_plan(self.task_spec, Plan(steps), tops, start=self.k,
                          geometry=self._geometry)
        self.plan = Plan(list(self.plan)[:self.k] + steps)
        self.subgoals = tuple(self.subgoals[:self.k]) + new
        self.min_d = self.min_d[:self.k] + [np.inf] * len(new)
        self._told = {k: v for k, v in self._told.items() if k < self.k}
        self.subgoal_started = self.t
        now = self.subgoals[self.k] if self.k < len(self.subgoals) else None
        if was is not None and was.verb == "PICK" and (
                now is None or (now.verb, now.robot, now.obj) != ("PICK", was.robot, was.obj)):
            self.scene.abandon(was.robot, was.obj)
        self._perceive()
        self.replans.append({"step": self.t, "subgoal": self.k, "steps": len(steps),
                             **(why or {})})

    def _replace_parallel(self, steps: list[Step], tops: dict, task) -> int:
        """Parallel execution's :meth:`replace_plan`: the completed steps first, in the order
        they completed (renumbered so), then ``steps`` with their own schedule; every arm
        drops the step it had under way and the free arms take their next steps (a hand
        about to grasp an item leaves it unless its arm's new step, started now, grasps the
        same). The new steps' makespan (rounds)."""
        from sgdt.symbolic.schedule import schedule

        if task is None:
            raise InputError("a plan replaced in parallel execution needs the PDDL task its "
                             "steps start from (their schedule)")
        kept, n = list(self.finished), len(self.finished)
        was = {i: self.subgoals[k] for i, k in self.active.items()}
        new = encode_plan(self.task_spec, Plan(steps), tops, start=n, geometry=self._geometry)
        plan_schedule = schedule(Plan(steps), task)
        waits = plan_schedule.waits_for
        self.subgoals = tuple(replace(self.subgoals[k], index=j)
                              for j, k in enumerate(kept)) + new
        self.plan = Plan([self.plan[k] for k in kept] + steps)
        self.min_d = [self.min_d[k] for k in kept] + [np.inf] * len(new)
        self.completed_at = [self.completed_at[k] for k in kept] + [None] * len(new)
        self.started_at = [self.started_at[k] for k in kept] + [None] * len(new)
        self.waits = tuple(() for _ in kept) + tuple(tuple(n + j for j in w) for w in waits)
        self.finished, self.k, self.active = list(range(n)), n, {}
        self._told = {}  # the steps under way were dropped; each new one looks as it starts
        self.subgoal_started = self.t
        self._start_ready()
        for i, sg in was.items():
            now = self.subgoals[self.active[i]] if i in self.active else None
            if sg.verb == "PICK" and (now is None or (now.verb, now.obj) != ("PICK", sg.obj)):
                self.scene.abandon(sg.robot, sg.obj)
        return plan_schedule.makespan

    def disturb_now(self, kind: str) -> dict | None:
        """Apply the disturbance ``kind`` (:mod:`sgdt.sim.disturb`) now, beside any the episode
        draws itself (an operator's demonstration): its event, or None when it does not apply
        at this moment (nothing carried to drop, nothing placed to knock, ...)."""
        if self.scene is None:
            raise RuntimeError("call reset() before disturb_now()")
        self.backend.check(self.task, disturb=True, robustness=False, gui=False, parallel=False)
        if self._disturber is None:
            self._disturber = Disturber(Disturb(), self._scene_seed, len(self.subgoals))
        return self._disturber.fire(self, kind)

    def stop(self, reason: str) -> None:
        """End the episode now, for ``reason`` (the goal can no longer be reached)."""
        self.stopped = reason

    def _info(self, changes: list[str], d: float) -> dict[str, Any]:
        sg = self.subgoal
        if self.parallel:
            return {"subgoal_index": sg.index if self.active else len(self.subgoals) - 1,
                    "subgoal": "; ".join(x.text for x in self.goals().values()) or sg.text,
                    "subgoals_completed": len(self.done),
                    "g": self._goal_vector().astype(np.float32), "d": d,
                    "constraints": changes, "t": self.t}
        return {"subgoal_index": min(self.k, len(self.subgoals) - 1), "subgoal": sg.text,
                "subgoals_completed": self.k,
                "g": sg.g.astype(np.float32), "d": d, "constraints": changes, "t": self.t}

    # -- judging ------------------------------------------------------------------------------
    def placement_faults(self) -> list[str]:
        """What keeps the items from being placed, by the strict check (the family's,
        through :mod:`sgdt.sim.success`; empty: placed)."""
        return placement_faults(self.scene, self.task_spec, self.robots)

    def physical_success(self) -> bool:
        """The items placed, by the strict check: each sandwich item resting on the one before
        it (its centre over it, above it, touching it), every grocery item in a slot of its
        own (the family's ``SceneTask.placement_faults``)."""
        return not self.placement_faults()

    def contact_success(self) -> bool:
        """The items placed, by RoCo's looser contact check: each sandwich item touching the
        one before it, every grocery item over the bin."""
        return not contact_faults(self.scene, self.task_spec, self.robots)

    def report(self) -> dict[str, Any]:
        """``success``: the items placed (the strict check, :meth:`physical_success`) and no
        collision of an arm; the placement alone is ``placement_success``, what keeps it from
        being right ``placement_faults``, and RoCo's looser contact check ``contact_success``;
        ``collisions`` counts them by kind."""
        reached = sum(1 for m in self.min_d if m <= PAPER_THRESHOLD)
        contacts = self.scene.contacts
        collisions = contacts.counts()
        faults = self.placement_faults()
        placed = not faults
        outcomes = [{"subgoal": sg.text, "reached": bool(self.min_d[k] <= PAPER_THRESHOLD),
                     "completed": k in self.done if self.parallel else k < self.k,
                     "step": self.completed_at[k] if k < len(self.completed_at) else None,
                     "min_distance": None if not np.isfinite(self.min_d[k])
                     else round(float(self.min_d[k]), 4)}
                    for k, sg in enumerate(self.subgoals)]
        return {"success": placed and not any(collisions.values()), "placement_success": placed,
                "contact_success": self.contact_success(), "placement_faults": faults,
                "collisions": collisions, "collision_events": contacts.events[:20],
                "drop_bounce_substeps": contacts.excused,
                "subgoal_rate": reached / len(self.subgoals),
                "subgoals_completed": len(self.done) if self.parallel else self.k,
                "subgoals": len(self.subgoals), "steps": self.t,
                # (the first plan's rounds; each replan's are in its entry of self.replans)
                **({"parallel": {"rounds": self.rounds,
                                 "steps_with_arms_together": self.together}}
                   if self.parallel else {}),
                **self.backend.report(self.scene),
                "outcomes": outcomes, "stopped": self.stopped,
                "disturbances": list(self._disturber.events) if self._disturber else [],
                "plan_steps": self.plan.verbs()}

    def render(self):
        if self.render_mode == "rgb_array" and self.scene is not None:
            return self.scene.render()
        return None

    def annotated_frame(self, changes: list[str] = (), frame: np.ndarray | None = None
                        ) -> np.ndarray | None:
        """:meth:`render` (or ``frame``, rendered already) with the step, the current subgoal
        and what the constraint checker changed in this step's action written across the top
        (for episode GIFs and the console's stream)."""

        frame = self.render() if frame is None else frame
        if frame is None:
            return None
        k = min(self.k, len(self.subgoals) - 1)
        if self.parallel:  # every step under way, by its number in the plan
            under_way = "; ".join(f"{sg.index + 1}: {sg.text}" for sg in sorted(
                self.goals().values(), key=lambda sg: sg.index))
            lines = [f"step {self.t}   subgoals {len(self.done)}/{len(self.subgoals)} done"
                     + (f"   under way {under_way}" if under_way else "")]
        else:
            lines = [f"step {self.t}   subgoal {k + 1}/{len(self.subgoals)}: "
                     f"{self.subgoals[k].text}" + ("   (done)" if self.k >= len(self.subgoals)
                                                    else "")]
        constraints = [f"constraint: {c}" for c in changes] or ["constraints: action unchanged"]
        recent = self.t - 15  # a disturbance or a replan stays on the frames for 1.5 s
        for d in (self._disturber.events if self._disturber else ()):
            if d["step"] >= recent:
                lines.append(f"DISTURBED at step {d['step']}: {d['kind']} "
                             f"{d.get('item') or d.get('slot')}")
        for r in self.replans:
            if r["step"] >= recent:
                lines.append(f"{'REPLANNED' if r.get('kind') == 'replan' else 'REGROUNDED'} at "
                             f"step {r['step']}: {r['steps']} new subgoals"
                             + (f" from {r['source']}" if r.get("source") else ""))
        if self.stopped:
            lines.append(f"STOPPED: {self.stopped}")
        return annotate(frame, lines + constraints)  # the closed loop's lines before the rules'


    def close(self):
        if self.scene is not None:
            self.scene.close()
            self.scene = None


def collision_summary(runs: list[dict]) -> dict[str, Any]:
    """Over episode reports: collisions per episode by kind (mean), episodes with any, and
    the share of episodes placed right regardless of collisions, by the strict check
    (``placement_success``) and by the looser contact check (``contact_success``)."""
    n = max(1, len(runs))
    return {"placement_success_rate": sum(bool(r["placement_success"]) for r in runs) / n,
            "contact_success_rate": sum(bool(r["contact_success"]) for r in runs) / n,
            "collisions_per_episode": {k: sum(r["collisions"][k] for r in runs) / n
                                       for k in Contacts.KINDS},
            "episodes_with_collisions": sum(any(r["collisions"].values()) for r in runs)}


class SandwichMakingEnv(CollabEnv):
    def __init__(self, **kwargs):
        super().__init__(task="sandwich", **kwargs)


class GroceryPackingEnv(CollabEnv):
    def __init__(self, **kwargs):
        kwargs.pop("items", None)
        super().__init__(task="grocery", items=6, **kwargs)


from sgdt.sim.registration import register_envs  # noqa: E402  (after the classes it names)

register_envs()
