"""The constraint checker rule by rule, against values worked out by hand (no simulator: the
IK rule gets a scripted feasibility check)."""

from __future__ import annotations

import re
import tomllib

import numpy as np
import pytest

from sgdt.errors import InputError
from sgdt.sim.constraints import ConstraintChecker, Rules, load_rules, rules_path

ROBOTS = ("chad", "dave")
BOXES = {"chad": np.array([[-1.0, 1.0], [-1.0, 1.0], [0.0, 1.0]]),
         "dave": np.array([[-1.0, 1.0], [-1.0, 1.0], [0.0, 1.0]])}


def rules(**kw) -> Rules:
    values = dict(max_step=0.25, min_height=0.155, min_arm_distance=0.2, ik=False)
    values.update(kw)
    return Rules("sandwich", workspace={k: v.copy() for k, v in BOXES.items()}, **values)


TOOLS = np.array([[0.5, 0.0, 0.4], [-0.5, 0.0, 0.4]])


def check(action, tools=TOOLS, acting=0, ik=None, **kw):
    safe, changes = ConstraintChecker(rules(**kw), ROBOTS, ik).check(action, tools, acting)
    return safe.reshape(2, 3), changes


def test_a_fine_action_passes_unchanged():
    action = [0.6, 0.1, 0.45, -0.55, 0.05, 0.35]
    safe, changes = check(action)
    assert changes == [] and np.array_equal(safe.reshape(-1), action)
    assert safe.dtype == np.float64


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_nonfinite_values_are_replaced_by_the_current_position(bad):
    safe, changes = check([bad, 0.0, 0.4, -0.5, bad, bad])
    assert changes == ["nonfinite: 3 value(s) replaced by the current position"]
    assert np.array_equal(safe, TOOLS)


def test_workspace_projects_each_tool_into_its_box():
    safe, changes = check([2.0, -3.0, 0.4, -0.5, 0.0, 0.4])
    # chad's target (2, -3, 0.4) is clipped to (1, -1, 0.4), then cut to a 0.25 step
    assert changes[0] == "workspace: chad target projected into its box"
    step = np.array([0.5, -1.0, 0.0])
    assert np.allclose(safe[0], TOOLS[0] + step * 0.25 / np.linalg.norm(step))
    assert changes[1] == f"max_step: chad step {np.linalg.norm(step):.3f} cut to 0.25"
    assert np.array_equal(safe[1], TOOLS[1]) and len(changes) == 2


def test_a_target_on_the_box_edge_is_not_a_change():
    box_edge = [1.0, 0.0, 0.4]
    safe, changes = check(box_edge + [-0.5, 0.0, 0.4], tools=np.array([box_edge, [-0.5, 0, 0.4]]))
    assert changes == [] and np.array_equal(safe[0], box_edge)


def test_min_height_raises_a_low_target():
    safe, changes = check([0.5, 0.0, 0.1, -0.5, 0.0, 0.155])
    assert changes == ["min_height: chad raised to 0.155"]
    assert np.allclose(safe[0], [0.5, 0.0, 0.155]) and safe[1, 2] == 0.155


def test_max_step_cuts_along_the_same_direction():
    safe, changes = check([0.5, 0.0, 0.4, -0.5, 0.3, 0.8])  # dave: step (0, 0.3, 0.4) = 0.5
    assert changes == ["max_step: dave step 0.500 cut to 0.25"]
    assert np.allclose(safe[1], [-0.5, 0.15, 0.6])
    safe, changes = check([0.75, 0.0, 0.4, -0.5, 0.0, 0.4])  # exactly 0.25: kept
    assert changes == [] and np.allclose(safe[0], [0.75, 0.0, 0.4])


@pytest.mark.parametrize("acting,holds", [(0, 1), (1, 0), (None, 1)])
def test_the_arm_that_is_not_acting_yields(acting, holds):
    tools = np.array([[0.2, 0.0, 0.4], [-0.2, 0.0, 0.4]])  # 0.4 apart
    safe, changes = check([0.05, 0.0, 0.4, -0.05, 0.0, 0.4], tools=tools, acting=acting)
    # together they would end 0.1 apart: the yielding arm holds, the other moves (0.25 apart)
    assert changes == [f"min_arm_distance: {ROBOTS[holds]} holds its position"]
    assert np.array_equal(safe[holds], tools[holds])
    mover = 1 - holds
    assert np.allclose(safe[mover], [0.05, 0, 0.4] if mover == 0 else [-0.05, 0, 0.4])


def test_the_idle_arm_makes_way_where_the_acting_one_must_go():
    """The acting arm's target lies too close to where the idle arm stands: holding both
    would hold for ever (nothing else moves), so the idle arm steps away and up, and the
    acting arm goes on once the way is clear."""
    tools = np.array([[0.3, 0.0, 0.4], [-0.3, 0.0, 0.4]])  # 0.6 apart
    safe, changes = check([-0.2, 0.0, 0.4, -0.3, 0.0, 0.4], tools=tools, acting=0,
                          max_step=1.0)
    assert changes == ["min_arm_distance: dave holds its position",
                       "min_arm_distance: dave makes way"]
    assert np.allclose(safe[0], [-0.2, 0.0, 0.4])  # chad goes where it must
    assert safe[1][0] < -0.3 and safe[1][2] > 0.4  # dave: away and up
    assert np.linalg.norm(safe[0] - safe[1]) >= 0.2
    # a way longer than a step: the idle arm goes a step, the acting one waits, then goes
    at = np.array([[0.3, 0.0, 0.4], [-0.3, 0.0, 0.4]])
    for k in range(20):
        safe, changes = check([-0.3, 0.0, 0.4, -0.3, 0.0, 0.4], tools=at, acting=0,
                              max_step=0.08)
        at = safe
        if np.allclose(at[0], [-0.3, 0.0, 0.4]):
            break
    assert np.allclose(at[0], [-0.3, 0.0, 0.4]) and k >= 7  # 0.6 m at 0.08 m a step
    assert np.linalg.norm(at[0] - at[1]) >= 0.2


def test_both_hold_when_the_idle_arm_has_no_way_to_make():
    tools = np.array([[0.3, 0.0, 0.4], [-0.3, 0.0, 0.4]])
    r = rules(max_step=1.0)
    r.workspace["dave"] = np.array([[-0.3, -0.29], [-0.01, 0.01], [0.39, 0.4]])
    safe, changes = ConstraintChecker(r, ROBOTS).check([-0.2, 0.0, 0.4, -0.3, 0.0, 0.4],
                                                       tools, 0)
    assert changes == ["min_arm_distance: dave holds its position",
                       "min_arm_distance: chad holds too"]
    assert np.array_equal(safe.reshape(2, 3), tools)


def test_tools_already_too_close_may_still_move():
    """If the tools are already closer than the minimum, holding would not help: the mover
    keeps its target (so the arms can separate)."""
    tools = np.array([[0.05, 0.0, 0.4], [-0.05, 0.0, 0.4]])
    safe, changes = check([0.1, 0.0, 0.4, -0.05, 0.0, 0.4], tools=tools, acting=0)
    assert changes == ["min_arm_distance: dave holds its position"]
    assert np.allclose(safe[0], [0.1, 0.0, 0.4])


def test_exactly_the_minimum_distance_is_allowed():
    tools = np.array([[0.1, 0.0, 0.4], [-0.1, 0.0, 0.4]])
    safe, changes = check(tools.reshape(-1), tools=tools)
    assert changes == [] and np.array_equal(safe, tools)


def test_ik_rule_holds_an_unreachable_target_and_can_be_switched_off():
    asked = []

    def ik(i, target):
        asked.append((i, tuple(np.round(target, 6))))
        return i == 0  # dave's target has no joint solution

    action = [0.6, 0.0, 0.4, -0.6, 0.0, 0.4]
    safe, changes = ConstraintChecker(rules(ik=True), ROBOTS, ik).check(action, TOOLS, 0)
    safe = safe.reshape(2, 3)
    assert changes == ["ik: no joint solution for dave; it holds its position"]
    assert np.allclose(safe[0], [0.6, 0, 0.4]) and np.array_equal(safe[1], TOOLS[1])
    assert asked == [(0, (0.6, 0.0, 0.4)), (1, (-0.6, 0.0, 0.4))]  # the vetted targets
    asked.clear()
    safe, changes = ConstraintChecker(rules(ik=False), ROBOTS, ik).check(action, TOOLS, 0)
    assert changes == [] and asked == []
    safe, changes = ConstraintChecker(rules(ik=True), ROBOTS, None).check(action, TOOLS, 0)
    assert changes == []


def test_rules_apply_in_order_and_each_says_what_it_did():
    action = [np.nan, 5.0, 0.0, -0.5, 0.0, 0.4]
    safe, changes = check(action)
    assert [c.split(":")[0] for c in changes] == ["nonfinite", "workspace", "min_height",
                                                  "max_step"]


@pytest.mark.parametrize("action,message", [
    ([1, 2, 3], "got 3"), ([[1, 2, 3], [4, 5, 6], [7, 8, 9]], "got 9"),
    ("up", "not str 'up'"), (None, "got 1"), ({"x": 1}, "not dict"),
])
def test_malformed_actions_are_refused_by_what_they_are(action, message):
    with pytest.raises(InputError, match=re.escape(message)):
        check(action)


@pytest.mark.parametrize("task,robots", [("sandwich", ("chad", "dave")),
                                         ("grocery", ("alice", "bob"))])
def test_shipped_rule_files_load_as_written(task, robots):
    data = tomllib.loads(rules_path(task).read_text())
    r = load_rules(task, robots=robots)
    assert r.task == task and r.source == str(rules_path(task))
    for key in ("max_step", "min_height", "min_arm_distance", "ik", "collision",
                "collision_margin", "collision_lift"):
        assert getattr(r, key) == data["rules"][key]
    assert r.collision is True
    for robot in robots:
        assert np.array_equal(r.workspace[robot], [data["workspace"][robot][a] for a in "xyz"])
    assert set(load_rules(task).workspace) == set(data["workspace"])  # robots from the file


GOOD = ('task = "sandwich"\n[rules]\nmax_step = 0.2\nmin_height = 0\nmin_arm_distance = 0.2\n'
        'ik = false\n[workspace.chad]\nx = [0, 1]\ny = [0, 1]\nz = [0, 1]\n'
        '[workspace.dave]\nx = [-1, 0]\ny = [0, 1]\nz = [0, 1]\n')


def _load(tmp_path, text, robots=ROBOTS):
    path = tmp_path / "rules.toml"
    path.write_text(text)
    return load_rules("sandwich", path, robots), path


def test_a_minimal_file_loads_with_ints_as_floats(tmp_path):
    r, _ = _load(tmp_path, GOOD)
    assert (r.max_step, r.min_height, r.min_arm_distance, r.ik) == (0.2, 0.0, 0.2, False)
    # rule files written before the collision rule load with it off
    assert (r.collision, r.collision_margin, r.collision_lift) == (False, 0.003, 0.05)
    assert isinstance(r.min_height, float)
    assert np.array_equal(r.workspace["dave"], [[-1, 0], [0, 1], [0, 1]])


@pytest.mark.parametrize("edit,message,line", [
    (("max_step = 0.2", "max_step = -0.2"), "rule 'max_step' must be a non-negative number, "
     "got -0.2", None),
    (("max_step = 0.2", "max_step = true"), "rule 'max_step' must be a non-negative number, "
     "got True", None),
    (("max_step = 0.2", "max_step = nan"), "rule 'max_step' must be a non-negative number, "
     "got nan", None),
    (("ik = false", "ik = 1"), "rule 'ik' must be true or false, got 1", None),
    (("ik = false\n", ""), "rule 'ik' is missing from [rules]", None),
    (("[rules]", "[rulez]"), "missing [rules] table", None),
    (('task = "sandwich"', 'task = "grocery"'), "task = 'grocery', expected 'sandwich'", None),
    (("ik = false", "ik = false\nfly = true\nswim = 1"), "unknown rule(s) fly, swim; known: "
     "max_step, min_height, min_arm_distance, ik, collision, collision_margin, collision_lift",
     None),
    (("ik = false", "ik = false\ncollision = 1"), "rule 'collision' must be true or false, "
     "got 1", None),
    (("ik = false", "ik = false\ncollision_lift = -0.05"), "rule 'collision_lift' must be a "
     "non-negative number, got -0.05", None),
    (("[workspace.dave]\nx = [-1, 0]\ny = [0, 1]\nz = [0, 1]\n", ""), "missing "
     "[workspace.dave]", None),
    (("x = [-1, 0]", "x = [-1, 0, 1]"), "workspace.dave.x must be [low, high] with low < high, "
     "got [-1, 0, 1]", None),
    (("y = [0, 1]\nz = [0, 1]\n[workspace.dave]", "y = [1, 1]\nz = [0, 1]\n[workspace.dave]"),
     "workspace.chad.y must be [low, high] with low < high, got [1, 1]", None),
    (("z = [0, 1]\n[workspace.dave]", 'z = [0, "top"]\n[workspace.dave]'),
     "workspace.chad.z must be [low, high]", None),
    (("x = [0, 1]", "x = 1"), "workspace.chad.x must be [low, high] with low < high, got 1",
     None),
    (("[rules]", "[rules"), "not valid TOML", 2),
])
def test_each_rule_file_mistake_is_named(tmp_path, edit, message, line):
    old, new = edit
    assert old in GOOD
    with pytest.raises(InputError) as err:
        _load(tmp_path, GOOD.replace(old, new, 1))
    assert message in str(err.value) and err.value.source == str(tmp_path / "rules.toml")
    assert err.value.line == line


def test_missing_and_unreadable_rule_files(tmp_path):
    with pytest.raises(InputError, match="constraint rule file not found") as err:
        load_rules("sandwich", tmp_path / "none.toml")
    assert err.value.source == str(tmp_path / "none.toml")
    (tmp_path / "bin.toml").write_bytes(b"\xff\xfe\x00task")
    with pytest.raises(InputError, match="cannot read the rule file"):
        load_rules("sandwich", tmp_path / "bin.toml")


def _collider(script):
    """A scripted collision check: ``script(target) -> hits``; records the targets it saw."""
    seen = []

    def check(target):
        seen.append(np.array(target, float).copy())
        return script(np.asarray(target, float))
    return check, seen


def test_collision_with_the_other_arm_makes_the_idle_arm_hold():
    action = [0.6, 0.0, 0.4, -0.6, 0.0, 0.4]
    collide, seen = _collider(lambda t: [("arm-arm", 0, "forearm", "dave.wrist1")]
                              if not np.allclose(t[1], TOOLS[1]) else [])
    checker = ConstraintChecker(rules(collision=True), ROBOTS, None, collide)
    safe, changes = checker.check(action, TOOLS, 0)
    safe = safe.reshape(2, 3)
    assert changes == ["collision: chad's forearm would hit dave.wrist1; dave holds its position"]
    assert np.allclose(safe[0], [0.6, 0, 0.4]) and np.array_equal(safe[1], TOOLS[1])
    assert len(seen) == 2  # checked, changed, checked again


def test_when_the_idle_arm_holds_and_it_still_collides_the_mover_holds_too():
    collide, _ = _collider(lambda t: [("arm-arm", 1, "wrist1", "chad.forearm")]
                           if not np.allclose(t[0], TOOLS[0]) else [])
    safe, changes = ConstraintChecker(rules(collision=True), ROBOTS, None, collide).check(
        [0.6, 0.0, 0.4, -0.6, 0.0, 0.4], TOOLS, 0)
    assert [c.rsplit("; ", 1)[1] for c in changes] == ["dave holds its position",
                                                       "chad holds its position"]
    assert np.array_equal(safe.reshape(2, 3), TOOLS)


def test_collision_with_a_fixture_lifts_the_tool_then_holds():
    lift = 0.05
    low = [0.6, 0.0, 0.2, -0.5, 0.0, 0.4]
    # the table is hit unless the tool is at least 4 cm above where it is
    collide, seen = _collider(lambda t: [("arm-fixture", 0, "upper_arm", "table")]
                              if t[0, 2] < TOOLS[0, 2] + 0.04 else [])
    checker = ConstraintChecker(rules(collision=True), ROBOTS, None, collide)
    safe, changes = checker.check(low, TOOLS, 0)
    safe = safe.reshape(2, 3)
    assert changes == ["collision: chad's upper_arm would hit table; its tool lifts 0.05 m"]
    assert np.allclose(safe[0], TOOLS[0] + [0, 0, lift]) and np.allclose(safe[1], low[3:])
    # hit even lifted: it holds, and the rest of the action stands
    collide, _ = _collider(lambda t: [("arm-item", 0, "wrist1", "milk")]
                           if not np.array_equal(t[0], TOOLS[0]) else [])
    safe, changes = ConstraintChecker(rules(collision=True), ROBOTS, None, collide).check(
        low, TOOLS, 0)
    assert changes[-1] == "collision: chad's wrist1 would hit milk even lifted; it holds its " \
                          "position"
    assert np.array_equal(safe.reshape(2, 3)[0], TOOLS[0])
    # switched off, the check is not even asked
    collide, seen = _collider(lambda t: [("arm-fixture", 0, "upper_arm", "table")])
    assert ConstraintChecker(rules(collision=False), ROBOTS, None, collide).check(
        low, TOOLS, 0)[1] == [] and seen == []


def test_an_arm_that_holds_and_still_touches_ends_the_search():
    collide, seen = _collider(lambda t: [("arm-fixture", 1, "forearm", "table")])
    safe, changes = ConstraintChecker(rules(collision=True), ROBOTS, None, collide).check(
        [0.6, 0.0, 0.4, -0.6, 0.0, 0.4], TOOLS, 0)
    assert len(changes) == 2 and changes[1].endswith("it holds its position")
    assert np.array_equal(safe.reshape(2, 3)[1], TOOLS[1]) and len(seen) == 3


# --- the shipped rule files -------------------------------------------------------------------

@pytest.mark.sim
def test_constraint_rules_change_bad_actions_and_say_so():
    rules = load_rules("sandwich", robots=("chad", "dave"))
    checker = ConstraintChecker(rules, ("chad", "dave"))
    tools = np.array([[0.5, 0.2, 0.4], [-0.5, 0.8, 0.4]])
    safe, changes = checker.check([np.nan, 0.2, 0.4, -0.5, 0.8, np.inf], tools, 0)
    assert np.all(np.isfinite(safe)) and any(c.startswith("nonfinite") for c in changes)
    safe, changes = checker.check([50, 50, -9, -0.5, 0.8, 0.4], tools, 0)
    assert any(c.startswith("workspace: chad") for c in changes)
    assert np.linalg.norm(safe[:3] - tools[0]) <= rules.max_step + 1e-9
    assert safe[2] >= rules.min_height
    safe, changes = checker.check([0.0, 0.5, 0.4, 0.0, 0.55, 0.4],
                                  np.array([[0.1, 0.5, 0.4], [-0.1, 0.6, 0.4]]), 0)
    assert any(c.startswith("min_arm_distance: dave holds") for c in changes)
    # chad's target is too close to where dave stands: dave makes way, away and up
    assert "min_arm_distance: dave makes way" in changes
    assert np.linalg.norm(safe[3:] - [0.0, 0.5, 0.4]) >= rules.min_arm_distance
    with pytest.raises(InputError, match="6 numbers"):
        checker.check([1, 2, 3], tools, 0)


@pytest.mark.sim
@pytest.mark.parametrize("text,message", [
    ('task = "sandwich"\n[rules]\nmax_step = 0.2\n', "missing from [rules]"),
    ('task = "sandwich"\n[rules]\nmax_step = "far"\nmin_height = 0.1\nmin_arm_distance = 0.2\n'
     'ik = true\n', "non-negative number"),
    ('task = "sandwich"\n[rules\n', "not valid TOML"),
    ('task = "grocery"\n', "expected 'sandwich'"),
    ('task = "sandwich"\n[rules]\nmax_step = 0.2\nmin_height = 0.1\nmin_arm_distance = 0.2\n'
     'ik = true\nteleport = 1\n', "unknown rule"),
    ('task = "sandwich"\n[rules]\nmax_step = 0.2\nmin_height = 0.1\nmin_arm_distance = 0.2\n'
     'ik = true\n[workspace.chad]\nx = [1, 0]\ny = [0, 1]\nz = [0, 1]\n', "low < high"),
])
def test_bad_rule_files_get_clear_errors(tmp_path, text, message):
    path = tmp_path / "rules.toml"
    path.write_text(text)
    with pytest.raises(InputError, match=re.escape(message)) as err:
        load_rules("sandwich", path, ("chad", "dave"))
    assert str(path) in str(err.value)
