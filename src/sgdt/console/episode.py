"""One episode run for the console: ``plan_and_execute`` in a thread, watched and steered.

The :class:`Episode` is the pipeline's observer (:func:`sgdt.gcdt.rollout.run_gcdt`): after
every control step it renders the scene once (a JPEG for every watching tab; every second
one is kept, compressed, for the episode's GIF) and says what changed (the plan's subgoals
and their states, the planner's and the monitor's replans, guidance, disturbances); before
every step it applies the operator's controls. A pause blocks the episode thread before the
next action, so no step is taken and the arms hold still where they are, a held item still
in the gripper; a stop ends the episode the same way (the report says "stopped by the
operator"). Guidance reaches the episode through the pipeline's live guidance queue as a
:class:`~sgdt.monitor.watch.Said` (compiled and confirmed by the operator first, so no model
runs inside the episode for it).

Everything said goes to ``publish`` as one JSON-able dict (``{"type": ...}``), frames to
``publish_frame``; both are called from the episode thread and must not block.
"""

from __future__ import annotations

import io
import itertools
import queue
import threading
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any, Callable

import numpy as np

from sgdt.errors import InputError, SgdtError

TASKS = ("sandwich", "grocery")
_IDENTS = itertools.count(1)
PLANNERS = ("llm", "fast-downward-opt")
STOPPED_BY_OPERATOR = "stopped by the operator"
DISTURB_PATIENCE = 20  # control steps an operator's disturbance waits for something to act on


@dataclass(frozen=True)
class EpisodeConfig:
    """An episode the console starts: the page's form."""

    task: str = "sandwich"
    """sandwich or grocery."""
    items: int = 8
    """Sandwich size: 5, 6 or 8 (grocery packs its generator's items)."""
    seed: int = 10000
    """Problem seed; 10000-19999 are held out from training and from every choice (test)."""
    checkpoint: str = ""
    """GCDT checkpoint folder (empty: the shipped one for the task)."""
    planner: str = "llm"
    """llm (the LLM with its validator, replans and Fast Downward's fallback) or
    fast-downward-opt."""
    pace: float = 10.0
    """Control steps per second: 10 is real time (a control step is 0.1 s of the arms'
    motion); 0 runs as fast as the machine does."""
    disturb: str = ""
    """Disturbances the episode draws itself (e.g. knock,drop); the page's buttons add more."""

    def __post_init__(self) -> None:
        if self.task not in TASKS:
            raise InputError(f"task must be one of {', '.join(TASKS)}, not {self.task!r}")
        if self.task == "sandwich" and self.items not in (5, 6, 8):
            raise InputError(f"a sandwich has 5, 6 or 8 items, not {self.items!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise InputError(f"seed must be a whole number of 0 or more, not {self.seed!r}")
        if self.planner not in PLANNERS:
            raise InputError(f"planner must be one of {', '.join(PLANNERS)}, "
                             f"not {self.planner!r}")
        if isinstance(self.pace, bool) or not isinstance(self.pace, (int, float)) \
                or not 0 <= self.pace <= 1000:
            raise InputError(f"pace must be a number of steps per second from 0 to 1000, "
                             f"not {self.pace!r}")
        from sgdt.sim.disturb import Disturb

        Disturb.parse(self.disturb).check_task(self.task)  # a wrong name is refused here

    @classmethod
    def from_json(cls, data: Any) -> "EpisodeConfig":
        """From a request's JSON object; unknown keys and wrong types are named."""
        if not isinstance(data, dict):
            raise InputError("an episode is a JSON object of task, items, seed, checkpoint, "
                             "planner, pace and disturb")
        known = {f.name: f for f in fields(cls)}
        unknown = sorted(set(data) - set(known))
        if unknown:
            raise InputError(f"unknown episode field {unknown[0]!r}; known: "
                             f"{', '.join(known)}")
        for name, value in data.items():
            want = type(getattr(cls, name))
            ok = isinstance(value, want) or (want is float and isinstance(value, int))
            if not ok or isinstance(value, bool):
                raise InputError(f"episode field {name!r} must be a {want.__name__}, not "
                                 f"{value!r}")
        return cls(**data)

    def to_dict(self) -> dict:
        return asdict(self)


def problem_of(config: EpisodeConfig):
    """The generated problem of an episode's form."""
    from sgdt.symbolic.problem import Problem
    from sgdt.symbolic.problems import generate

    from sgdt.symbolic.tasks import family

    return Problem(generate(config.task, seed=config.seed,
                            **family(config.task).take(items=config.items)))


class Episode:
    """One episode of the console, run in its own thread (:meth:`start`)."""

    def __init__(self, config: EpisodeConfig, publish: Callable[[dict], None],
                 publish_frame: Callable[[bytes, float, int], None], *,
                 frame_size: tuple[int, int] = (480, 360), gif_every: int = 2,
                 gif_limit: int = 900, disturb_patience: int = DISTURB_PATIENCE):
        self.config = config
        self.problem = problem_of(config)
        self._publish, self._publish_frame = publish, publish_frame
        self.frame_size, self.gif_every, self.gif_limit = frame_size, gif_every, gif_limit
        self.disturb_patience = disturb_patience
        self.guidance: queue.Queue = queue.Queue()  # Said items for the watcher
        self.ident = next(_IDENTS)
        self._control = threading.Condition()
        self._notes = threading.Lock()  # a timeline entry is numbered, kept and sent at once
        self._paused = self._stop = False
        self._disturbances: list[str] = []  # asked for, not yet tried
        self._waiting: list[tuple[str, int]] = []  # tried, waiting to apply: (kind, since)
        self.state = "planning"
        self.plan: list[dict] = []
        self.recipe: list[str] = list(self.problem.spec.order)  # as guidance leaves it
        self.timeline: list[dict] = []
        self.report: dict = {}
        self.error = ""
        self.gif_frames: list = []
        self.env = None  # the episode's CollabEnv, once it runs (read by the guidance compiler)
        self._watch = None
        self._events_seen = 0
        self._last_plan: tuple = ()  # (subgoal texts and robots, index) last sent
        self._next_step = 0.0
        self.started = time.time()
        self.thread = threading.Thread(target=self._main, name="sgdt-episode", daemon=True)

    # -- the operator's controls (any thread) -----------------------------------------------
    def start(self) -> None:
        self.thread.start()

    def pause(self) -> None:
        with self._control:
            self._paused = True
            self._control.notify_all()

    def resume(self) -> None:
        with self._control:
            self._paused = False
            self._control.notify_all()

    def stop(self) -> None:
        with self._control:
            self._stop = True
            self._control.notify_all()

    def disturb(self, kind: str) -> None:
        """Apply ``kind`` before the next step (checked now: a wrong name is refused here)."""
        from sgdt.sim.disturb import Disturb

        Disturb((kind,)).check_task(self.config.task)
        with self._control:
            self._disturbances.append(kind)
            self._control.notify_all()

    def say(self, said) -> None:
        """Confirmed guidance (a :class:`~sgdt.monitor.watch.Said`) for the next step."""
        self.guidance.put(said)

    @property
    def running(self) -> bool:
        return self.thread.is_alive()

    def snapshot(self) -> dict:
        """Everything a tab that opens now needs to show the episode."""
        return {"type": "snapshot", "episode": self.ident,
                "config": self.config.to_dict(), "state": self.state,
                "plan": self.plan, "timeline": self.timeline, "report": self.report,
                "error": self.error, "robots": list(self.problem.spec.robots),
                "recipe": self.recipe, "started": self.started,
                "gif": bool(self.report) and bool(self.gif_frames)}

    # -- the episode thread -----------------------------------------------------------------
    def _say(self, message: dict) -> None:
        self._publish({**message, "episode": self.ident})

    def _set_state(self, state: str, **extra) -> None:
        self.state = state
        self._say({"type": "state", "state": state, "time": time.time(), **extra})

    def note(self, entry: dict) -> None:
        """A timeline entry (from any thread): numbered, so a tab that opens mid-episode
        shows each once, in order."""
        with self._notes:
            entry = {"n": len(self.timeline), "time": time.time(), **entry}
            self.timeline.append(entry)
            self._say({"type": "timeline", "entry": entry})

    def _main(self) -> None:
        from sgdt.pipeline import plan_and_execute

        self._set_state("planning")
        try:
            try:
                result = plan_and_execute(self.problem, planner=self.config.planner,
                                          checkpoint=self.config.checkpoint or None, seed=0,
                                          disturb=self.config.disturb or None,
                                          guidance=self.guidance, observer=self)
            except _StoppedEarly:
                self.report = {"success": False, "stopped": STOPPED_BY_OPERATOR + " before the "
                               "arms moved", "steps": 0}
                self.note({"kind": "stop", "step": 0})
                self._say({"type": "report", "report": self.report, "gif": False})
                self._set_state("stopped")
            else:
                self._finish(result)
        except SgdtError as exc:
            self._fail(str(exc))  # with the file it names
        except Exception as exc:  # shown on the page; the server goes on serving
            self._fail(f"internal error: {type(exc).__name__}: {exc}")

    def _fail(self, message: str) -> None:
        self.error = message
        try:
            self._mark_end(failed=True)
        finally:
            self._set_state("failed", error=message)

    def _finish(self, result) -> None:
        stopped = result.stopped == STOPPED_BY_OPERATOR
        self._mark_end(failed=not result.success)
        self.report = {"success": result.success,
                       "placement_success": result.placement_success,
                       "placement_faults": result.placement_faults,
                       "collisions": result.collisions, "steps": result.steps,
                       "subgoal_rate": result.subgoal_rate, "replans": result.replans,
                       "execution_replans": result.execution_replans,
                       "source": result.source, "stopped": result.stopped,
                       "seconds": round(result.seconds, 2),
                       "execute_seconds": result.timings.get("execute_seconds"),
                       "guidance": [e for e in result.monitor.get("events", ())
                                    if e["kind"] == "guidance"]}
        self._say({"type": "report", "report": self.report, "gif": bool(self.gif_frames)})
        self._set_state("stopped" if stopped else "finished")

    def _mark_end(self, failed: bool) -> None:
        """The subgoal under way when the episode ended is failed (done ones stay done)."""
        changed = False
        for entry in self.plan:
            if entry["status"] == "active" and failed:
                entry["status"], changed = "failed", True
        if changed:
            self._say({"type": "plan", "plan": self.plan})

    # -- the pipeline's observer hooks ------------------------------------------------------
    def planned(self, info: dict) -> None:
        if self._stop:  # asked while the planner planned: nothing moves
            raise _StoppedEarly()
        for i, attempt in enumerate(info["attempts"], 1):
            self.note({"kind": "planning", "attempt": i, "valid": attempt["valid"],
                        "reason": attempt["reason"], "seconds": attempt["seconds"]})
        self.note({"kind": "plan", "source": info["source"], "replans": info["replans"],
                    "steps": len(info["plan"]), "seconds": info["seconds"],
                    "optimal_length": info["optimal_length"]})

    def begin(self, env, watch) -> None:
        self.env, self._watch = env, watch
        self._next_step = time.perf_counter()
        self._update_plan(env)
        self._set_state("running", step=env.t)
        self._frame(env)

    def before_step(self, env) -> str | None:
        pace = self.config.pace
        while True:
            with self._control:
                stop, paused = self._stop, self._paused
                if paused and self.state == "paused" and not stop:
                    self._control.wait()  # holding still: no step, no motion
                    continue
            if stop:  # before anything else: a queued drop must not open a gripper now
                with self._control:
                    self._disturbances.clear()
                self._waiting = []
                env.stop(STOPPED_BY_OPERATOR)
                self.note({"kind": "stop", "step": env.t,
                           "holding": {r: env.scene.holding(r) for r in env.robots}})
                return "stop"
            if paused:  # the pause begins: said, and the still scene shown, outside the lock
                self._set_state("paused", step=env.t)
                self._frame(env)
                continue
            if self.state == "paused":
                self._set_state("running", step=env.t)
                self._next_step = time.perf_counter()
            wait = self._next_step - time.perf_counter() if pace else 0.0
            if wait <= 0:
                break
            with self._control:
                self._control.wait(wait)  # a pause or a stop wakes it at once
        self._inject_due(env)
        if pace:
            # a step late (a replan, a slow render) is not made up for by steps in a burst
            self._next_step = max(self._next_step + 1.0 / pace, time.perf_counter())
        return None

    def after_step(self, env, info: dict) -> None:
        for event in info.get("disturbances", ()):
            self.note(_disturbance(event))
        self._watcher_events(env)
        self._update_recipe(env)
        self._update_plan(env)
        self._frame(env, info.get("constraints", ()))

    # -- what the hooks say -------------------------------------------------------------------
    def _inject_due(self, env) -> None:
        """The operator's disturbances: each applied at the first step it applies to (an item
        placed a moment ago is knocked once the hand has left it), or said to be skipped
        after ``disturb_patience`` steps without one."""
        with self._control:
            asked, self._disturbances = self._disturbances, []
        self._waiting += [(kind, env.t) for kind in asked]
        still = []
        for kind, since in self._waiting:
            try:
                event = env.disturb_now(kind)
                why = f"nothing to {kind} within {self.disturb_patience} steps"
            except SgdtError as exc:
                event, why, since = None, exc.message, -1
            if event is not None:
                self.note({**_disturbance(event), "by": "operator"})
            elif env.t - since >= self.disturb_patience or since < 0:
                self.note({"kind": "disturbance", "disturbance": kind, "step": env.t,
                            "skipped": why})
            else:
                still.append((kind, since))
        self._waiting = still

    def _watcher_events(self, env) -> None:
        events = self._watch.events if self._watch is not None else []
        for event in events[self._events_seen:]:
            self.note({**event, "kind": f"monitor-{event['kind']}"})
        self._events_seen = len(events)

    def _update_recipe(self, env) -> None:
        order = list(env.task_spec.order)
        if order != self.recipe:  # guidance changed it
            self.recipe = order
            self._say({"type": "recipe", "recipe": order})

    def _update_plan(self, env) -> None:
        texts = [(sg.text, sg.robot) for sg in env.subgoals]
        k = env.k
        if (texts, k) == self._last_plan:
            return
        self._last_plan = (texts, k)
        self.plan = [{"subgoal": text, "robot": robot,
                      "status": "done" if i < k else "active" if i == k else "pending"}
                     for i, (text, robot) in enumerate(texts)]
        self._say({"type": "plan", "plan": self.plan, "step": env.t})

    def _frame(self, env, changes: list[str] = ()) -> None:
        """Render once: the stream's JPEG, every ``gif_every``-th kept for the GIF."""
        from PIL import Image

        start = time.time()
        width, height = self.frame_size
        pixels = env.annotated_frame(changes, frame=env.scene.render(width, height))
        image = Image.fromarray(pixels)
        _label_arms(image, env)
        buffer = io.BytesIO()
        image.save(buffer, format="JPEG", quality=80)
        jpeg = buffer.getvalue()
        self._publish_frame(jpeg, start, env.t)
        if env.t % self.gif_every == 0 and len(self.gif_frames) < self.gif_limit:
            self.gif_frames.append(jpeg)  # compressed: a long episode stays a few MB

    def write_gif(self, path: Path) -> Path:
        """The episode's GIF (its frames so far), written atomically."""
        from sgdt.sim.gif import write_gif

        from PIL import Image

        if not self.gif_frames:
            raise InputError("the episode has no frames yet")
        frames = [np.asarray(Image.open(io.BytesIO(jpeg)).convert("RGB"))
                  for jpeg in list(self.gif_frames)]
        return write_gif(path, frames, fps=max(1, round(10 / self.gif_every)))


def _disturbance(event: dict) -> dict:
    """A disturbance's event (sgdt.sim.disturb) as a timeline entry."""
    return {"kind": "disturbance", "disturbance": event["kind"],
            **{k: v for k, v in event.items() if k != "kind"}}


def _label_arms(image, env) -> None:
    """Each arm's name written just above its tool, where the arm is in the picture."""
    from PIL import ImageDraw

    draw = ImageDraw.Draw(image)
    for robot, tool in zip(env.robots, np.asarray(env.tools()).reshape(-1, 3)):
        x, y = env.scene.project(tool + np.array([0.0, 0.0, 0.12]), *image.size)
        if 0 <= x < image.width and 40 <= y < image.height:
            box = draw.textbbox((x, y), robot, anchor="mb")
            draw.rectangle((box[0] - 3, box[1] - 2, box[2] + 3, box[3] + 2), fill=(25, 25, 30))
            draw.text((x, y), robot, fill=(255, 230, 120), anchor="mb")


class _StoppedEarly(Exception):
    """The operator stopped the episode before its first action."""
