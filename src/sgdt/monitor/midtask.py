"""Problems from perceived mid-task states, as the closed loop replans from them: what the
planner's distillation learns execution replans from.

:func:`perceived_problem` runs the scripted expert on a generated episode under one named
disturbance with the execution monitor watching, and returns the PDDL problem of the first
state the monitor replanned from (the spec's objects and goal, the perceived facts as
``:init``, no layout comments): the state a knocked, dropped or moved item leaves, mid-task.
"""

from __future__ import annotations

from sgdt.monitor.watch import Watcher, fast_downward_replanner
from sgdt.symbolic.problems import TaskSpec


def perceived_problem(spec: TaskSpec, kind: str, seed: int, held: bool = False) -> str | None:
    """The first perceived problem the monitor replans from in the expert's episode of
    ``spec`` under ``kind`` (episode seed ``seed``); None if it never replanned (a move on
    the arm's own side is regrounded, not replanned) or the goal became unreachable. With
    ``held``, the first in which an arm holds an item (the plan must put it or put it down
    before that arm picks again: the states the replan adapter most often got wrong); None if
    the episode has none."""
    from sgdt.sim.env import CollabEnv
    from sgdt.sim.expert import run_episode
    from sgdt.symbolic.problem import Problem

    seen: list[str] = []

    def replan(task, feasibility):
        answer = fast_downward_replanner(task, feasibility)  # raises if unreachable
        seen.append(task.problem_text)
        return answer

    env = CollabEnv(task=spec.task, problem=Problem(spec), disturb=kind)
    try:
        run_episode(env, seed=seed, watch=Watcher(replan, seed=seed))
    finally:
        env.close()
    if held:
        seen = [text for text in seen if "(holding " in text]
    return seen[0] if seen else None
