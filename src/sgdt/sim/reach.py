"""Reachability of a plan before it runs: every numeric subgoal's grasp or place point must
lie in the acting robot's workspace box and have a Pinocchio IK solution (tool pointing
down, within joint limits, several starts). Reasons are plain sentences the LLM planner
can take as a replan reason."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from sgdt.sim.constraints import load_rules
from sgdt.sim.encoder import arm_names, encode_plan
from sgdt.sim.tasks import scene_task
from sgdt.sim.robots import ik_for
from sgdt.symbolic.plan import Plan, Step
from sgdt.symbolic.problems import TaskSpec


@dataclass
class Unreachable:
    step: int  # 1-based plan step
    robot: str
    obj: str
    point: tuple[float, float, float]
    reason: str

    def sentence(self) -> str:
        x, y, z = self.point
        return (f"step {self.step}: {self.robot} cannot reach {self.obj} at ({x:.2f}, {y:.2f}, "
                f"{z:.2f}): {self.reason}")


def check_reach(spec: TaskSpec, plan: Plan, restarts: int = 6,
                tops: dict | None = None) -> list[Unreachable]:
    """Every subgoal of ``plan`` that the acting arm cannot reach; ``tops``: where the items'
    top faces are now, for a plan from a perceived mid-episode state (see
    :func:`sgdt.sim.encoder.encode_plan`). From perceived tops the box is asked of x and y
    alone and the height projected into it, as the constraint checker projects a target and
    perception judges ownership: a thin item's top lies 5 mm above the lowest the tool may go,
    which pose noise crosses at every other look."""

    robots = arm_names(spec.task)
    rules = load_rules(spec.task, None, robots)
    arms = {a.name: a for a in scene_task(spec.task).arms}
    out = []
    for k, sg in enumerate(encode_plan(spec, plan, tops)):
        box = rules.workspace[sg.robot]
        point = tuple(float(v) for v in sg.point)
        if tops is not None:
            point = (*point[:2], min(max(point[2], float(box[2][0])), float(box[2][1])))
        outside = [f"{axis}={v:.2f} not in [{lo:g}, {hi:g}]"
                   for axis, v, (lo, hi) in zip("xyz", point, box) if not lo <= v <= hi]
        if outside:
            out.append(Unreachable(k + 1, sg.robot, sg.obj, point,
                                   f"outside its workspace ({'; '.join(outside)})"))
            continue
        _, ok, err = ik_for(arms[sg.robot]).solve(np.array(point), None, restarts=restarts)
        if not ok:
            out.append(Unreachable(k + 1, sg.robot, sg.obj, point,
                                   f"no IK solution within joint limits (best error {err:.3f} m)"))
    return out


def feasibility_check(spec: TaskSpec, tops: dict | None = None):
    """A hook for the LLM planner: a replan reason for an unreachable plan, else None
    (``tops``: as :func:`check_reach`)."""
    def check(plan: Plan) -> str | None:
        problems = check_reach(spec, plan, tops=tops)
        if not problems:
            return None
        return "the plan is valid but not reachable: " + "; ".join(
            p.sentence() for p in problems[:3])
    return check


def to_dicts(problems: list[Unreachable]) -> list[dict]:
    return [asdict(p) for p in problems]


def item_reach(spec: TaskSpec, item: str, robot: str) -> str | None:
    """Why ``robot`` cannot grasp ``item`` where it lies (workspace box and IK), or None: the
    guidance language's check of an assignment (:data:`sgdt.symbolic.guidance.ReachCheck`)."""
    problems = check_reach(spec, Plan([Step("pick", (robot, item))]))
    if not problems:
        return None
    p = problems[0]
    x, y, z = p.point
    return f"the {item} lies at ({x:.2f}, {y:.2f}, {z:.2f}), {p.reason}"
