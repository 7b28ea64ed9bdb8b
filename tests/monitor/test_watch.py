"""The execution monitor in the real PyBullet scene with real Fast Downward (and, once, the
shipped GCDT): no false alarm in undisturbed episodes, pose noise included; a knocked, dropped
or moved item is picked up again after a replan from the perceived state; a release onto a
target that was knocked away is held back; a goal that became unreachable ends the episode
at once with the reason."""

from __future__ import annotations

import pytest

from sgdt.errors import InputError
from sgdt.monitor.watch import MonitorConfig, Watcher
from sgdt.sim.env import CollabEnv
from sgdt.sim.expert import run_episode
from sgdt.sim.noise import Robustness

pytestmark = pytest.mark.sim


def _episode(task, items, seed, disturb=None, watch=True, **env_kwargs):
    env = CollabEnv(task=task, items=items, disturb=disturb, **env_kwargs)
    try:
        return run_episode(env, seed=seed, watch=Watcher(seed=seed) if watch else None)
    finally:
        env.close()


@pytest.mark.parametrize("task,items,seed,noise", [
    ("sandwich", 5, 20010, 0.0), ("sandwich", 8, 20011, 0.005), ("grocery", 6, 20012, 0.0),
    ("grocery", 6, 20013, 0.005)])
def test_no_false_alarm_in_an_undisturbed_episode(task, items, seed, noise):
    report = _episode(task, items, seed, robustness=Robustness(pose_noise=noise))
    monitor = report["monitor"]
    assert monitor["looks"] > len(report["outcomes"])  # it did look, after every subgoal
    assert monitor["execution_replans"] == 0 and monitor["regroundings"] == 0
    assert report["success"] and report["stopped"] is None


@pytest.mark.parametrize("task,items,kind,seed", [
    ("sandwich", 5, "knock", 20000), ("sandwich", 6, "drop", 20000),
    ("grocery", 6, "knock", 20001), ("grocery", 6, "drop", 20002)])
def test_the_closed_loop_recovers_where_the_open_loop_fails(task, items, kind, seed):
    open_loop = _episode(task, items, seed, kind, watch=False)
    closed = _episode(task, items, seed, kind)
    assert open_loop["disturbances"] == closed["disturbances"]  # the same disturbance
    assert not open_loop["success"]
    assert closed["success"], closed["placement_faults"]
    events = [e for e in closed["monitor"]["events"] if e["kind"] == "replan"]
    assert events and all(e["source"] == "fast-downward-opt" for e in events)
    item = closed["disturbances"][0]["item"]
    first = events[0]
    assert f"on-table {item}" in first["added"]  # what perception saw: the item loose again
    assert any(step.startswith("PICK") and step.endswith(item) for step in first["plan"])
    if kind == "drop":
        assert first["trigger"].startswith("grasp lost")


def test_a_release_onto_a_knocked_away_target_is_held_back_and_replanned():
    # seed 20001: the tomato is knocked off while dave carries the beef patty onto it
    report = _episode("sandwich", 5, 20001, "knock")
    first = report["monitor"]["events"][0]
    assert first["trigger"].startswith("before PUT")
    assert report["success"]


def test_an_item_moved_on_its_own_side_is_regrounded_not_replanned():
    report = _episode("sandwich", 6, 20001, "move")
    kinds = [e["kind"] for e in report["monitor"]["events"]]
    assert kinds == ["reground"] and report["success"]


@pytest.mark.parametrize("task,kind,reason", [
    ("sandwich", "remove", "is no longer in the scene"),
    ("grocery", "block", "cannot be reached from the perceived state")])
def test_an_unreachable_goal_ends_the_episode_at_once(task, kind, reason):
    report = _episode(task, 6, 20003, kind)
    assert reason in report["stopped"]
    event = report["disturbances"][0]
    assert report["steps"] - event["step"] <= 20  # within 2 s of simulated time
    assert not any(report["collisions"].values())


def test_the_shipped_gcdt_picks_a_knocked_item_up_again():
    from sgdt.gcdt.rollout import run_gcdt
    from sgdt.gcdt.train import load_model
    from sgdt.pipeline import default_checkpoint

    net = load_model(default_checkpoint("sandwich"))
    env = CollabEnv(task="sandwich", items=5, obs=net.cfg.obs, disturb="knock")
    try:
        report = run_gcdt(env, net, seed=20003, watch=Watcher(seed=1))
    finally:
        env.close()
    assert report["success"] and report["monitor"]["execution_replans"] == 1
    item = report["disturbances"][0]["item"]
    assert sum(o["subgoal"].startswith("PICK") and o["subgoal"].endswith(item)
               and o["completed"] for o in report["outcomes"]) == 2  # picked twice


def test_monitor_config_refuses_bad_values():
    with pytest.raises(InputError, match="look_every"):
        MonitorConfig(look_every=0)
    with pytest.raises(InputError, match="reground"):
        MonitorConfig(reground=-1.0)
    with pytest.raises(InputError, match="confirm_looks"):
        MonitorConfig(confirm_looks=0)
    for bad in (-1.0, float("nan"), float("inf"), True):
        with pytest.raises(InputError, match="hysteresis"):
            MonitorConfig(hysteresis=bad)


def test_execution_replans_take_the_mid_task_adapter_unless_told_otherwise():
    """The first plan's adapter left at its default: replans default to the shipped mid-task
    adapter; an adapter named for the first plan is kept for replans (it may need its own
    prompts); "same" and an explicit replan adapter do what they say."""
    from sgdt.monitor.watch import replan_adapter
    from sgdt.planner.adapter import DEFAULT_ADAPTER, DEFAULT_REPLAN_ADAPTER
    from sgdt.planner.loop import PlannerConfig

    assert replan_adapter(PlannerConfig()) == (None, DEFAULT_REPLAN_ADAPTER)
    assert replan_adapter(PlannerConfig(adapter="default")) == (None, DEFAULT_REPLAN_ADAPTER)
    assert replan_adapter(PlannerConfig(adapter="x.gguf")) == ("x.gguf", DEFAULT_ADAPTER)
    assert replan_adapter(PlannerConfig(adapter="none")) == ("none", DEFAULT_ADAPTER)
    assert replan_adapter(PlannerConfig(replan_adapter="same")) == (None, DEFAULT_ADAPTER)
    assert replan_adapter(PlannerConfig(adapter="x.gguf", replan_adapter="y.gguf")) == (
        "y.gguf", DEFAULT_REPLAN_ADAPTER)


def test_a_difference_is_confirmed_by_a_steadier_look(monkeypatch):
    """Under pose noise every look is one perception, and the look that confirms a difference
    averages the config's confirm_looks of them, with the config's hysteresis."""
    import sgdt.monitor.watch as watch

    calls, real = [], watch.perceive

    def spy(env, **kwargs):
        calls.append((kwargs["looks"], kwargs["hysteresis"], bool(kwargs["prior"])))
        return real(env, **kwargs)

    monkeypatch.setattr(watch, "perceive", spy)
    env = CollabEnv(task="sandwich", items=5, disturb="knock",
                    robustness=Robustness(pose_noise=0.005))
    config = MonitorConfig(confirm_looks=6, hysteresis=1.5)
    try:
        report = run_episode(env, seed=20000, watch=Watcher(config=config, seed=20000))
    finally:
        env.close()
    assert report["monitor"]["execution_replans"] >= 1
    assert {looks for looks, _, _ in calls} == {1, 6}
    assert all(h == 1.5 and prior for _, h, prior in calls)


def test_without_noise_the_guard_does_not_look_twice(monkeypatch):
    """Every look is the same without noise: the guard acts on its first look."""
    import sgdt.monitor.watch as watch

    looks, real = [], watch.perceive

    def spy(env, **kwargs):
        looks.append(kwargs["looks"])
        return real(env, **kwargs)

    monkeypatch.setattr(watch, "perceive", spy)
    env = CollabEnv(task="sandwich", items=5, disturb="knock")
    try:
        report = run_episode(env, seed=20000, watch=Watcher(seed=20000))
    finally:
        env.close()
    assert report["monitor"]["execution_replans"] >= 1 and report["success"]
    assert len(looks) == report["monitor"]["looks"]
    # only a look that saw a difference confirms it: never more steady looks than replans
    # and held-back grasps
    held = sum(e["trigger"].startswith("before") for e in report["monitor"]["events"]
               if e["kind"] == "replan")
    assert looks.count(8) <= report["monitor"]["execution_replans"] + held


def test_operator_guidance_holds_in_every_execution_replan():
    """The guided problem's edits hold in each problem the monitor perceives: an avoided slot
    stays not free (else every look would see it free and replan), and after a knock the
    replanned rest of the episode still puts the guided item into its slot, avoids the slot
    and leaves the omitted item out; the episode ends placed."""
    from sgdt.symbolic.guidance import Vocabulary, apply, parse_edits, violations
    from sgdt.symbolic.problem import Problem
    from sgdt.symbolic.problems import generate
    from sgdt.symbolic.solve import solve

    spec = generate("grocery", seed=20001)  # the milk is knocked off the bin at step 22
    last, left_out = spec.order[-1], spec.order[-2]
    edits = parse_edits(f"PLACE {last} bin_back_left\nOMIT {left_out}\nAVOID bin_front_left",
                        Vocabulary.of(spec))
    problem = apply(Problem(spec), edits)
    env = CollabEnv(task="grocery", problem=problem, plan=solve(problem.pddl).plan,
                    disturb="knock")
    try:
        report = run_episode(env, seed=20001, watch=Watcher(seed=20001))
    finally:
        env.close()
    replans = [e for e in report["monitor"]["events"] if e["kind"] == "replan"]
    assert len(replans) == 1 and "plan" in replans[0], replans
    assert "slot-free bin_front_left" not in replans[0]["added"]
    assert f"PUT {spec.owners[last]} {last} bin_back_left" in replans[0]["plan"]
    assert violations(env.plan, edits) == []  # the plan as executed, replan included
    assert report["success"], report["placement_faults"]


def _live(words_at: dict):
    """A guidance source that says ``words_at[t]`` at the t-th call, and a compiler that reads
    the words as edit lines (the LLM compiler's job; tests/planner/test_compile.py)."""
    from sgdt.symbolic.guidance import Vocabulary, apply, check_solvable, parse_edits

    calls = []

    def source():
        calls.append(1)
        return words_at.get(len(calls))

    def compile_(problem, words):
        edits = parse_edits(words, Vocabulary.of(problem.spec))
        changed = apply(problem, edits)
        check_solvable(changed)
        return changed, [e.line() for e in edits]

    return source, compile_


def test_guidance_during_the_episode_is_replanned_and_obeyed_or_refused_without_a_stop():
    from sgdt.symbolic.guidance import Vocabulary, parse_edits, violations

    env = CollabEnv(task="grocery", seed=20003)
    try:
        env.reset(seed=20003)
        spec = env.task_spec
        first, last = spec.order[0], spec.order[-1]
        # at step 30 the first item is packed (into bin_front_left): moving it is refused;
        # at step 31 the last item is sent to the back left: replanned and obeyed
        source, compile_ = _live({30: f"PLACE {first} bin_back_right",
                                  31: f"PLACE {last} bin_back_left", 32: "   "})
        report = run_episode(env, seed=20003,
                             watch=Watcher(seed=20003, guidance=source,
                                           compile_guidance=compile_))
    finally:
        env.close()
    said = [e for e in report["monitor"]["events"] if e["kind"] == "guidance"]
    assert [e["text"] for e in said] == [f"PLACE {first} bin_back_right",
                                         f"PLACE {last} bin_back_left"]
    assert "cannot be reached" in said[0]["refused"] and "edits" not in said[0]
    assert said[1]["edits"] == [f"PLACE {last} bin_back_left"] and "refused" not in said[1]
    replans = [e for e in report["monitor"]["events"] if e["kind"] == "replan"]
    assert [e["trigger"] for e in replans] == ["operator guidance"]
    edits = parse_edits(f"PLACE {last} bin_back_left", Vocabulary.of(spec))
    assert violations(env.plan, edits) == []
    assert report["success"] and report["stopped"] is None, report["placement_faults"]


def test_guidance_during_execution_needs_a_compiler():
    with pytest.raises(InputError, match="compiler"):
        Watcher(guidance=lambda: None)
