"""The reachability check of plans from perceived tops: the height is projected into the
workspace box (as the constraint checker projects a target), x and y are not."""

from __future__ import annotations

import numpy as np

from sgdt.sim.constraints import load_rules
from sgdt.sim.encoder import arm_names, encode_plan
from sgdt.sim.reach import check_reach
from sgdt.symbolic.problems import canonical_plan, generate


def test_a_perceived_top_a_few_mm_under_the_box_floor_is_reachable_one_outside_is_not():
    spec = generate("sandwich", items=5, seed=20000)
    plan = canonical_plan(spec)
    first = plan[0]  # PICK robot item
    robot, item = first.args
    tops = {sg.obj: np.array(sg.point, float) for sg in encode_plan(spec, plan)
            if sg.verb == "PICK"}
    assert check_reach(spec, plan, tops=tops) == []
    box = load_rules(spec.task, None, arm_names(spec.task)).workspace[robot]
    low = dict(tops)
    low[item] = np.array([*tops[item][:2], box[2][0] - 0.006])  # pose noise, say
    assert check_reach(spec, plan, tops=low) == []
    far = dict(tops)
    far[item] = np.array([box[0][1] + 0.05, *tops[item][1:]])  # past the box's x end
    out = check_reach(spec, plan, tops=far)
    assert [(u.step, u.robot, u.obj) for u in out] == [(1, robot, item)]
    assert "outside its workspace (x=" in out[0].reason
