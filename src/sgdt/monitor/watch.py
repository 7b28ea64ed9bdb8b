"""The execution monitor: the closed loop around the GCDT's episode.

After every subgoal completes, whenever a grasp is lost, and every few steps while a subgoal
runs (its time-out), the :class:`Watcher` perceives the scene (:func:`~sgdt.monitor.perceive.
perceive`, with the episode's pose noise, and the facts expected now as its prior: under
noise it keeps to them near a threshold) and compares the facts with those the validator
predicts for that point of the plan (:func:`~sgdt.monitor.expect.expected_states`). A
difference, seen on two looks in a row (so a fact flickering at a threshold is not taken for a
disturbance), is an execution replan: the planner plans from the perceived state (the state's
PDDL problem, :meth:`~sgdt.monitor.state.State.to_problem`), the reachability check judges
the new subgoals where the items lie now, and the new subgoals replace the rest of the old
ones in the same episode. A goal that can no longer be reached (an item the goal needs gone
from the scene, or where no arm reaches it, or no plan from the perceived state) ends the
episode at once with the reason.

When the facts agree but the current PICK's item lies away from where h(·) put its grasp
point (an item moved on its own side: the same facts, another place), the remaining
subgoals are encoded again from the scene: a regrounding, not a replan.

The planner is a :data:`Replanner`: :func:`fast_downward_replanner` or
:func:`llm_replanner` (the LLM with the adapter, the validator and Fast Downward's
fallback, as the first plan).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Optional

import numpy as np

from sgdt.errors import InputError, SgdtError, UnsolvableError
from sgdt.monitor.expect import expected_states
from sgdt.monitor.perceive import perceive
from sgdt.monitor.state import State
from sgdt.monitor.tasks import grounding
from sgdt.sim.layout import half_height
from sgdt.sim.reach import feasibility_check
from sgdt.symbolic.guidance import constrain, constrain_facts
from sgdt.symbolic.pddl import parse_task
from sgdt.symbolic.plan import Plan

if TYPE_CHECKING:
    from sgdt.symbolic.problem import Problem


@dataclass(frozen=True)
class MonitorConfig:
    """How the execution monitor watches an episode."""

    look_every: int = 5
    """Control steps (0.1 s each) between two looks at the scene while a subgoal runs: how
    soon a disturbance between subgoals is seen."""
    settle: int = 3
    """Control steps to wait after a grasp is lost before looking (the item falls)."""
    max_replans: int = 8
    """Execution replans per episode; one more difference ends the episode, with that
    reason."""
    reground: float = 0.03
    """Metres: when the facts agree but the current PICK's item lies this far from its
    encoded grasp point, the remaining subgoals are encoded again from the scene."""
    confirm_looks: int = 8
    """Perceptions averaged in the look that confirms a difference before a replan or a held
    back grasp (under pose noise a fact at its threshold is read from their mean: the noise
    over the square root; without noise every look is the same). Chosen on validation
    episodes: grocery drop at 5 mm of noise 92 % with 8, 89 % with 1."""
    hysteresis: float = 0.0
    """Deviations of the (averaged) pose noise by which perception keeps to the facts the plan
    expects near a threshold (sgdt.monitor.perceive; 0: none, the default: 3 measured 89 %
    against 92 % on the same validation episodes, hiding misplacements the loop mends)."""

    def __post_init__(self) -> None:
        for name in ("look_every", "settle", "max_replans", "confirm_looks"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1 - (
                    name not in ("look_every", "confirm_looks")):
                raise InputError(f"monitor {name} must be a whole number "
                                 f"({'1' if name in ('look_every', 'confirm_looks') else '0'}"
                                 " or more), "
                                 f"not {value!r}")
        if isinstance(self.hysteresis, bool) or not isinstance(self.hysteresis, (int, float)) \
                or not math.isfinite(self.hysteresis) or self.hysteresis < 0:
            raise InputError(f"monitor hysteresis must be a number of 0 or more, not "
                             f"{self.hysteresis!r}")
        if not isinstance(self.reground, (int, float)) or not self.reground > 0:
            raise InputError(f"monitor reground must be a distance above 0, not "
                             f"{self.reground!r}")


@dataclass
class Replan:
    """A replanner's answer: the plan from the perceived state and how it was found."""

    plan: Plan
    source: str  # "llm", "fallback" or "fast-downward-opt"
    seconds: float
    attempts: int = 1
    optimal_length: int | None = None
    first_attempt: bool = True  # the LLM's first draft was valid and optimal
    adapter: str | None = None  # the LLM's LoRA adapter file, if any


GUIDED = "operator guidance"  # the trigger of a replan that guidance asked for


@dataclass(frozen=True)
class Said:
    """Guidance during the episode that was compiled and confirmed already (the operator's
    console shows the edits before they apply): the words, and the edit lines they mean,
    which are applied and checked again against the problem as it stands, with no model."""

    words: str
    edits: str


# what the operator says during the episode: asked at every step, text, Said or None
GuidanceSource = Callable[[], "str | Said | None"]
# (the problem as it stands, the operator's words or a Said) -> (the changed problem, the
# edits' lines); raises GuidanceRefused (an SgdtError) for guidance that cannot be followed
GuidanceCompiler = Callable[["Problem", "str | Said"], tuple["Problem", list[str]]]
# (the perceived state's parsed PDDL task, a reachability hook) -> Replan; raises
# UnsolvableError when no plan reaches the goal
Replanner = Callable[..., Replan]


def fast_downward_replanner(task, feasibility) -> Replan:
    """Fast Downward's optimal plan from the perceived state, checked for reach."""
    from sgdt.symbolic.solve import solve

    start = time.perf_counter()
    solution = solve(task, "fast-downward-opt")
    reason = feasibility(solution.plan)
    if reason:
        raise UnsolvableError(reason)
    return Replan(solution.plan, "fast-downward-opt", time.perf_counter() - start, 1,
                  solution.length)


EXECUTION_REPLANS = 1  # the LLM's replans on an execution replan: the arms wait meanwhile


def llm_replanner(config=None, guidance: str | None = None,
                  max_replans: int = EXECUTION_REPLANS) -> Replanner:
    """The LLM planner from the perceived state (drafts, validator, replans with the reason,
    Fast Downward's fallback), with the operator's ``guidance`` if any; ``config``: a
    :class:`sgdt.planner.loop.PlannerConfig`, whose ``max_replans`` is capped at
    ``max_replans`` here: the arms hold still while it plans, and Fast Downward's optimal plan
    is ready after the first draft's check (the shipped adapter, trained on initial states,
    rarely writes a plan from a mid-task state: docs/closed-loop.md)."""
    from dataclasses import replace

    from sgdt.planner.loop import PlannerConfig

    config = config or PlannerConfig()
    config = replace(config, max_replans=min(config.max_replans, max_replans))
    adapter, default = replan_adapter(config)

    def replan(task, feasibility) -> Replan:
        from sgdt.planner.adapter import (DEFAULT_ADAPTER, DEFAULT_REPLAN_ADAPTER,
                                          family_adapter, family_replan_adapter)
        from sgdt.planner.backend import load_llm
        from sgdt.planner.loop import plan_with_llm

        # the shipped defaults stand for the task family's own (sorting has its own adapter)
        own = {DEFAULT_REPLAN_ADAPTER: family_replan_adapter,
               DEFAULT_ADAPTER: family_adapter}[default](task.problem_text)
        llm = load_llm(config.model, n_ctx=config.n_ctx, seed=config.seed, adapter=adapter,
                       default_adapter=own)
        result = plan_with_llm(task, config, guidance=guidance, feasibility=feasibility,
                               llm=llm)
        first = bool(result.attempts) and result.attempts[0].valid and result.source == "llm"
        return Replan(result.plan, result.source, result.seconds, len(result.attempts),
                      result.optimal_length, first, result.adapter)

    return replan


def guidance_source(source) -> GuidanceSource:
    """A :data:`GuidanceSource` from a callable (as it is) or a queue (``get_nowait``: each
    text put into it is read once, at the next step)."""
    import queue

    if hasattr(source, "get_nowait"):
        def poll() -> Optional[str]:
            try:
                return source.get_nowait()
            except queue.Empty:
                return None
        return poll
    if callable(source):
        return source
    raise InputError(f"guidance during execution comes from a callable or a queue, not "
                     f"{type(source).__name__}")


def replan_adapter(config) -> tuple[str | None, str]:
    """(adapter, the shipped default it stands for) of the execution replans of a
    :class:`~sgdt.planner.loop.PlannerConfig`: its ``replan_adapter``; by default the shipped
    mid-task adapter unless ``adapter`` names another; "same": ``adapter``."""
    from sgdt.planner.adapter import DEFAULT_ADAPTER, DEFAULT_REPLAN_ADAPTER

    chosen, first = config.replan_adapter, config.adapter
    default_first = first is None or str(first).lower() == "default"
    if chosen is not None and str(chosen).lower() == "same":
        return first, DEFAULT_ADAPTER
    if chosen is not None and str(chosen).lower() != "default":
        return chosen, DEFAULT_REPLAN_ADAPTER
    return (None, DEFAULT_REPLAN_ADAPTER) if default_first else (first, DEFAULT_ADAPTER)


def keep_going(task, steps: list, current, feasibility=None) -> tuple[list, list]:
    """(plan, the states it predicts): ``steps`` with ``current`` (the subgoal under way when
    the replan came) moved to the front when the new plan has it later and the reordered plan
    applies, reaches the same final state and passes ``feasibility``: an arm about to grasp an
    item goes on grasping it rather than letting go mid-grasp (same length, so still optimal);
    else ``steps`` as they are. ``steps`` must be a valid plan of ``task``."""
    states = expected_states(task, steps)
    if current is None or current not in steps or steps[0] == current:
        return steps, states
    k = steps.index(current)
    moved = [current, *steps[:k], *steps[k + 1:]]
    try:
        moved_states = expected_states(task, moved)
    except InputError:
        return steps, states
    if moved_states[-1] != states[-1] or (feasibility is not None
                                           and feasibility(Plan(moved))):
        return steps, states
    return moved, moved_states


class Watcher:
    """The monitor of one episode at a time (:func:`sgdt.gcdt.rollout.run_gcdt`'s ``watch``).

    ``replanner``: who plans from a perceived state (default Fast Downward); ``seed``: the
    pose noise's draws of the monitor's own looks."""

    def __init__(self, replanner: Replanner | None = None, config: MonitorConfig | None = None,
                 seed: int = 0, guidance: GuidanceSource | None = None,
                 compile_guidance: GuidanceCompiler | None = None):
        self.replanner = replanner or fast_downward_replanner
        self.config = config or MonitorConfig()
        self.seed = seed
        if guidance is not None and compile_guidance is None:
            raise InputError("guidance during execution needs a compiler of it")
        self.guidance, self.compile_guidance = guidance, compile_guidance

    # -- the rollout's hooks ------------------------------------------------------------------
    def start(self, env) -> None:
        """A new episode: its plan's expected states, from the problem's initial state."""
        if getattr(env, "sim", "pybullet") != "pybullet":
            raise InputError("the closed loop perceives sgdt's PyBullet scene only; on "
                             f"{env.sim} run open loop (--open-loop) for now (issue 31)")
        self.rng = np.random.default_rng(np.random.SeedSequence([self.seed, env.t, 0x3A7C]))
        self.events: list[dict] = []
        self.looks = 0
        self.look_seconds = 0.0
        self._task = env.problem.pddl  # the task the current plan starts from
        self._expected = expected_states(self._task, list(env.plan))
        self._domain = env.problem.pddl.domain_text
        self._base = 0  # the subgoals completed when the current plan began
        self._done = 0  # the subgoals completed at the last call
        self._followed = 0  # parallel: the completed subgoals the expected states follow
        self._last_look = env.t
        self._lost_at: int | None = None
        self._lost = ""
        self._held_back: str | None = None  # a grasp or release the guard held back
        env.guard = self._guard

    def __call__(self, env, info: dict, done: bool) -> str | None:
        if env.stopped:
            return "stop"
        if env.parallel and env.completed_count() != self._followed:
            self._follow(env)  # before anything compares with the expected states
        said = self.guidance() if self.guidance is not None and not done else None
        if isinstance(said, str):
            said = said.strip()
        if said:
            return self._guide(env, said)
        trigger = None
        completed = env.completed_count()
        if completed != self._done:
            self._done = completed
            trigger = "subgoal completed"
        if self._lost_at is None:
            lost = self._grasp_lost(env)
            if lost:
                self._lost_at, self._lost = env.t, lost
        if self._lost_at is not None:
            if env.t - self._lost_at < self.config.settle:
                return None  # the item is still falling
            trigger, self._lost_at = f"grasp lost ({self._lost})", None
        if trigger is None and self._held_back:
            trigger, self._held_back = self._held_back, None
        if trigger is None and (done or env.t - self._last_look >= self.config.look_every):
            trigger = "episode end" if done else "time-out look"
        if trigger is None:
            return None
        return self._look(env, trigger)

    def report(self) -> dict:
        """What the monitor saw and did in the episode, for its report."""
        replans = [e for e in self.events if e["kind"] == "replan"]
        return {"looks": self.looks, "look_ms": round(1000 * self.look_seconds
                                                       / max(self.looks, 1), 2),
                "execution_replans": len(replans),
                "regroundings": sum(e["kind"] == "reground" for e in self.events),
                "events": self.events}

    def _guard(self, env, sg) -> bool:
        """Before a grasp or a release: does the scene still hold what the plan expects at
        this point (the target still the top, the slot still free)? If not, hold it back;
        the next call looks and replans."""
        state = self._perceive(env)
        added, removed = self._difference(env, state)
        if (added or removed) and env.robustness.pose_noise:  # confirmed by a steadier look
            added, removed = self._difference(env, self._perceive(env, steady=True))
        if not added and not removed:
            return True
        self._held_back = f"before {sg.text}"
        return False

    # -- where the plan stands ---------------------------------------------------------------
    def _now(self, env) -> int:
        """The index into the expected states of now: the steps completed since the plan."""
        return env.completed_count() - self._base

    def _follow(self, env) -> None:
        """Parallel execution: the expected states along the order the steps run in, the
        steps completed since the plan began in the order they completed, then the rest in
        plan order (an order of the plan's partial order: it reaches the same state)."""
        done = env.completed_steps()
        self._followed = len(done)
        self._expected = expected_states(self._task, [env.plan[k] for k in done[self._base:]]
                                         + env.remaining_steps())

    # -- looking -----------------------------------------------------------------------------
    def _grasp_lost(self, env) -> str:
        """The arm and item of a grasp the plan expects but the scene no longer has."""
        for fact in self._expected[self._now(env)]:
            if fact[0] == "holding" and env.scene.holding(fact[1]) != fact[2]:
                return f"{fact[1]} let go of {fact[2]}"
        return ""

    def _perceive(self, env, steady: bool = False) -> State:
        start = time.perf_counter()
        state = perceive(env, pose_noise=env.robustness.pose_noise, rng=self.rng,
                         prior=self._expected[self._now(env)],
                         hysteresis=self.config.hysteresis,
                         looks=self.config.confirm_looks if steady else 1)
        if env.problem.edits:  # the operator's guidance: an avoided slot is not free, ...
            state = replace(state, facts=constrain_facts(state.facts, env.problem.edits))
        self.looks += 1
        self.look_seconds += time.perf_counter() - start
        return state

    def _difference(self, env, state: State) -> tuple[list, list]:
        """Facts perceived and not expected, and expected and not perceived. Ownership is
        compared for loose items only: only a pick asks for it, and perception gives a held
        or placed item the spec's owner where a replan's plan may have given it the arm that
        picked it up again."""
        expected = self._expected[self._now(env)]
        static = grounding(env.task_spec.task).static
        want = {f for f in expected if f[0] not in static}
        seen = set(state.dynamic)
        loose = {f[1] for f in want | seen if f[0] == "on-table"}
        want = {f for f in want if f[0] != "belongs-to" or f[1] in loose}
        seen = {f for f in seen if f[0] != "belongs-to" or f[1] in loose}
        return sorted(seen - want), sorted(want - seen)

    def _look(self, env, trigger: str) -> str | None:
        self._last_look = env.t
        state = self._perceive(env)
        added, removed = self._difference(env, state)
        if added or removed:  # look again: a fact at a threshold is not a disturbance
            again = self._perceive(env, steady=True)
            if self._difference(env, again) != (added, removed):
                return None
            state = again
        else:
            return self._reground(env, state, trigger)
        return self._replan(env, state, trigger, added, removed)

    def _tops(self, env, state: State) -> dict:
        return {n: np.array(p) + np.array([0.0, 0.0, half_height(n)])
                for n, p in state.positions.items()}

    def _reground(self, env, state: State, trigger: str) -> str | None:
        tops = None
        for k in env.under_way():
            sg = env.subgoals[k]
            if sg.verb != "PICK" or sg.obj not in state.positions:
                continue
            tops = tops or self._tops(env, state)
            off = float(np.linalg.norm(tops[sg.obj] - sg.point))
            if off >= self.config.reground:
                break
        else:
            return None
        steps = env.remaining_steps()
        event = {"kind": "reground", "trigger": trigger, "step": env.t,
                 "subgoal": env.completed_count(), "text": sg.text, "item": sg.obj,
                 "offset_m": round(off, 4)}
        if env.parallel:  # the rest of the plan from here, with its own schedule
            self._task = self._state_task(env, state)
            env.replace_plan(steps, tops, why={"kind": "reground"}, task=self._task)
            self._expected, self._base = expected_states(self._task, steps), env.k
        else:
            env.replace_plan(steps, tops, why={"kind": "reground"})
        self.events.append(event)
        return "replanned"

    def _state_task(self, env, state: State):
        """The parsed PDDL task of the perceived state, with the task's goal and the
        operator's guidance, which holds from here on too (but for a left-out item that has
        left the scene: no table to end on)."""
        text = state.to_problem(env.task_spec)
        if env.problem.edits:
            text = constrain(text, [e for e in env.problem.edits if not (
                e.kind == "OMIT" and e.args[0] in state.missing)])
        return parse_task(self._domain, text, "<domain>", "<perceived state>")

    def _guide(self, env, words: "str | Said") -> str | None:
        """Guidance while the arms move: compiled against the problem as it stands, then a
        replan from the perceived state of the changed problem. Refused guidance (it cannot
        be compiled, or no plan from here obeys it) changes nothing: the episode goes on."""
        start = time.perf_counter()
        event = {"kind": "guidance", "text": getattr(words, "words", words), "step": env.t,
                 "subgoal": env.k}
        try:
            changed, lines = self.compile_guidance(env.problem, words)
        except SgdtError as exc:  # GuidanceRefused, or words that are not guidance at all
            self.events.append({**event, "refused": exc.message,
                                "seconds": round(time.perf_counter() - start, 3)})
            return None
        before = env.problem, env.task_spec
        env.problem, env.task_spec = changed, changed.spec
        try:
            result = self._replan(env, self._perceive(env, steady=True), GUIDED, [], [],
                                  refusable=True)
        except SgdtError as exc:  # a planner that timed out, say: the old problem stands
            result, self._refusal = None, exc.message
        if result != "replanned":
            env.problem, env.task_spec = before
            self.events.append({**event, "refused": self._refusal,
                                "seconds": round(time.perf_counter() - start, 3)})
            return None
        self.events.append({**event, "edits": list(lines),
                            "seconds": round(time.perf_counter() - start, 3)})
        return result

    def _replan(self, env, state: State, trigger: str, added, removed,
                refusable: bool = False) -> str | None:
        """Plan from the perceived state and swap the rest of the plan; when no plan reaches
        the goal, end the episode with the reason (``refusable``: leave it running and keep
        the reason in ``self._refusal``; operator guidance is refused so, not obeyed)."""
        spec = env.task_spec
        event = {"kind": "replan", "trigger": trigger, "step": env.t,
                 "subgoal": env.completed_count(),
                 "added": [" ".join(f) for f in added],
                 "removed": [" ".join(f) for f in removed]}
        needed = set(spec.order)
        gone = [i for i in state.missing if i in needed]
        far = [i for i in state.unreachable if i in needed]
        # (replans the operator's guidance asked for do not count toward the monitor's limit)
        replans = sum(e["kind"] == "replan" and e["trigger"] != GUIDED for e in self.events)
        reason = None
        if gone:
            reason = (f"the goal cannot be reached: {', '.join(gone)} "
                      f"{'is' if len(gone) == 1 else 'are'} no longer in the scene")
        elif far:
            reason = f"the goal cannot be reached: no arm reaches {', '.join(far)} where it lies"
        elif replans >= self.config.max_replans:
            reason = (f"{replans} execution replans and the scene still differs from the plan "
                      "(the monitor's limit)")
        if reason is None:
            task = self._state_task(env, state)
            tops = self._tops(env, state)
            feasibility = feasibility_check(spec, tops)
            try:
                answer = self.replanner(task, feasibility)
            except UnsolvableError as exc:
                reason = f"the goal cannot be reached from the perceived state: {exc}"
            else:
                why = {"kind": "replan", "source": answer.source}
                if env.parallel:  # every arm drops its step; the new plan's schedule runs
                    steps = list(answer.plan)
                    self._expected = expected_states(task, steps)
                    env.replace_plan(steps, tops, why=why, task=task)
                else:
                    current = env.plan[env.k] if env.k < len(env.plan) else None
                    steps, self._expected = keep_going(task, list(answer.plan), current,
                                                       feasibility)
                    env.replace_plan(steps, tops, why=why)
                self._task, self._base = task, env.k
                self.events.append({**event, "plan": Plan(steps).verbs(),
                                    "kept_going": steps != list(answer.plan),
                                    "source": answer.source,
                                    "seconds": round(answer.seconds, 3),
                                    "attempts": answer.attempts,
                                    "optimal_length": answer.optimal_length,
                                    "first_attempt": answer.first_attempt,
                                    **({"adapter": answer.adapter} if answer.adapter else {})})
                return "replanned"
        if refusable:
            self._refusal = reason
            return None
        env.stop(reason)
        self.events.append({**event, "stopped": reason})
        return "stop"
