"""The console's episode thread on the real pipeline (Fast Downward's plans, the shipped GCDT,
PyBullet, the closed loop): pause holds the arms still with the item in the gripper, stop ends
the episode where it stands, the operator's disturbances and confirmed guidance reach it."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from sgdt.console.episode import STOPPED_BY_OPERATOR, Episode, EpisodeConfig
from sgdt.errors import InputError
from sgdt.monitor.watch import Said

pytestmark = pytest.mark.sim


class Recorder:
    """What the episode publishes, and a hook called on each message."""

    def __init__(self):
        self.messages: list[dict] = []
        self.frames: list[tuple[bytes, float, int]] = []
        self.hook = None

    def publish(self, message: dict) -> None:
        self.messages.append(message)
        if self.hook is not None:
            self.hook(message)

    def frame(self, jpeg: bytes, rendered: float, step: int) -> None:
        self.frames.append((jpeg, rendered, step))

    def timeline(self, kind: str) -> list[dict]:
        return [m["entry"] for m in self.messages
                if m["type"] == "timeline" and m["entry"]["kind"] == kind]


def episode(patience: int = 20, **config) -> tuple[Episode, Recorder]:
    rec = Recorder()
    cfg = EpisodeConfig(**{"items": 5, "seed": 10001, "planner": "fast-downward-opt",
                           "pace": 0, **config})
    return Episode(cfg, rec.publish, rec.frame, disturb_patience=patience), rec


def finish(ep: Episode, timeout: float = 180) -> None:
    ep.thread.join(timeout)
    assert not ep.running, "the episode did not end"
    assert not ep.error, ep.error


def start_and_choose_a_late_item(ep: Episode) -> str:
    """Start the episode and, once it runs, an item of the recipe (not a bread) that its plan
    picks after the first three subgoals: still on the table when guidance about it comes."""
    ep.start()
    while ep.env is None or ep.env.t < 3:
        assert ep.running, ep.error
        time.sleep(0.01)
    steps = [p["subgoal"].split() for p in ep.plan]
    picked_late = [s[2] for s in steps[3:] if s[0] == "PICK"]
    return next(i for i in ep.problem.spec.order[1:-1] if i in picked_late)


def test_pause_holds_the_arms_still_and_stop_ends_there_with_the_item_held():
    ep, rec = episode()
    carrying = threading.Event()

    def on(message):  # pause once a PUT is under way: its item is in the gripper
        if message["type"] == "plan" and not carrying.is_set():
            active = [p for p in message["plan"] if p["status"] == "active"]
            if active and active[0]["subgoal"].startswith("PUT") and message["step"] > 0:
                ep.pause()
                carrying.set()
    rec.hook = on
    ep.start()
    assert carrying.wait(120)
    deadline = time.monotonic() + 30
    while ep.state != "paused" and time.monotonic() < deadline:
        time.sleep(0.01)
    assert ep.state == "paused"
    env = ep.env
    t, tools = env.t, np.array(env.tools())
    _, robot, item, _ = [p for p in ep.plan if p["status"] == "active"][0]["subgoal"].split()
    assert env.scene.holding(robot) == item
    time.sleep(0.6)
    assert env.t == t and np.array_equal(np.array(env.tools()), tools)  # no step, no motion
    assert env.scene.holding(robot) == item
    ep.resume()
    deadline = time.monotonic() + 30
    while env.t < t + 3 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert env.t >= t + 3  # it goes on
    ep.pause()
    while ep.state != "paused":
        time.sleep(0.01)
    held_at, paused_t = env.scene.holding(robot), env.t
    ep.stop()
    finish(ep)
    assert ep.state == "stopped" and ep.report["stopped"] == STOPPED_BY_OPERATOR
    assert ep.report["steps"] == paused_t  # not one action after the pause
    assert held_at == item or held_at is None  # still carrying, or it had already put it down
    assert any(p["status"] == "failed" for p in ep.plan)  # the one under way did not finish
    assert rec.timeline("stop")[0]["step"] == paused_t
    states = [m["state"] for m in rec.messages if m["type"] == "state"]
    assert states[:2] == ["planning", "running"] and "paused" in states \
        and states[-1] == "stopped"


def test_the_operators_disturbances_reach_the_scene_and_the_loop_replans():
    ep, rec = episode(patience=3)
    knocked = threading.Event()

    def on(message):  # knock the stack once two items are placed
        if message["type"] == "plan" and not knocked.is_set():
            done = [p for p in message["plan"] if p["status"] == "done"]
            if sum(p["subgoal"].startswith("PUT") for p in done) >= 2:
                ep.disturb("knock")
                knocked.set()
    rec.hook = on
    ep.disturb("knock")  # nothing is placed in the first 3 steps: said, and nothing happens
    with pytest.raises(InputError, match="grocery"):
        ep.disturb("block")  # the sandwich task has no slots
    with pytest.raises(InputError, match="unknown disturbance"):
        ep.disturb("earthquake")
    ep.start()
    finish(ep)
    skipped = [e for e in rec.timeline("disturbance") if e.get("skipped")]
    assert skipped and skipped[0]["disturbance"] == "knock" and \
        "nothing to knock within 3 steps" in skipped[0]["skipped"]
    knock = [e for e in rec.timeline("disturbance") if e.get("by") == "operator"]
    assert len(knock) == 1 and knock[0]["disturbance"] == "knock" and knock[0]["item"]
    replans = rec.timeline("monitor-replan")
    assert replans and replans[0]["step"] >= knock[0]["step"]
    assert ep.report["execution_replans"] >= 1 and ep.report["success"], ep.report


def test_confirmed_guidance_is_applied_mid_episode_and_obeyed():
    ep, rec = episode()
    item = start_and_choose_a_late_item(ep)
    ep.say(Said(f"leave out the {item}", f"OMIT {item}"))
    ep.say(Said("put the ham on the moon", "OMIT moon"))  # not an item: refused, goes on
    finish(ep)
    guided = rec.timeline("monitor-guidance")
    assert guided[0]["edits"] == [f"OMIT {item}"] and guided[0]["text"] == \
        f"leave out the {item}"
    assert guided[1]["refused"] and "moon" in guided[1]["refused"]
    assert not [p for p in ep.plan if item in p["subgoal"].split()]  # never picked
    assert [p["status"] for p in ep.plan] == ["done"] * len(ep.plan)
    assert ep.report["success"], ep.report
    assert rec.frames and all(f[0][:2] == b"\xff\xd8" for f in rec.frames[:5])
    assert [f[2] for f in rec.frames] == sorted(f[2] for f in rec.frames)


def test_episode_forms_are_checked():
    assert EpisodeConfig.from_json({"seed": 10002, "pace": 5}).pace == 5
    for bad, word in (({"task": "x"}, "task"), ({"items": 9}, "5, 6 or 8"),
                      ({"pace": -1}, "pace"), ({"pace": True}, "'pace'"),
                      ({"planner": "guess"}, "planner"), ({"seed": -3}, "seed"),
                      ({"colour": 1}, "'colour'"), ([], "JSON object")):
        with pytest.raises(InputError, match=word):
            EpisodeConfig.from_json(bad)


def test_stop_while_moving_ends_before_the_next_action_with_the_item_still_held():
    ep, rec = episode()
    stopped = threading.Event()
    queued = []

    def on(message):  # a PUT under way: its item in the gripper, the arm moving
        if message["type"] == "plan" and not stopped.is_set():
            active = [p for p in message["plan"] if p["status"] == "active"]
            if active and active[0]["subgoal"].startswith("PUT") and message["step"] > 0:
                queued.append(active[0]["subgoal"].split())
                ep.disturb("drop")  # pressed just before Stop: it must not open the gripper
                ep.stop()
                stopped.set()
    rec.hook = on
    ep.start()
    finish(ep)
    _, robot, item, _ = queued[0]
    stop = rec.timeline("stop")[0]
    assert stop["holding"][robot] == item  # carried still, not let go over the wrong place
    assert not [e for e in rec.timeline("disturbance") if e.get("by") == "operator"]
    assert ep.report["steps"] == stop["step"] and ep.report["stopped"] == STOPPED_BY_OPERATOR


def test_a_stop_while_planning_moves_nothing():
    ep, rec = episode()
    ep.start()
    ep.stop()  # Fast Downward takes a second or more: the stop is there before the plan
    finish(ep)
    assert ep.state == "stopped" and ep.report["steps"] == 0 and not rec.frames
    assert "before the arms moved" in ep.report["stopped"]
    assert all(m["episode"] == ep.ident for m in rec.messages)


def test_a_left_out_item_that_then_leaves_the_scene_does_not_block_the_episode():
    """After "leave out X", X falls off the table: the replan that follows has no table for X
    to end on, and must not make the episode unreachable for its sake. (Whether the episode
    then succeeds is the GCDT's business: an item far off the table is outside its data.)"""
    from sgdt.sim.disturb import GONE

    ep, rec = episode()
    item = start_and_choose_a_late_item(ep)
    gone = threading.Event()

    def on(message):  # in the episode thread, once the guidance is in: X leaves the table
        if message["type"] == "timeline" and message["entry"]["kind"] == "monitor-guidance" \
                and not gone.is_set():
            ep.env.scene.set_pose(item, GONE)
            gone.set()
    rec.hook = on
    ep.say(Said(f"leave out the {item}", f"OMIT {item}"))
    finish(ep)
    assert gone.is_set() and rec.timeline("monitor-guidance")[0]["edits"] == [f"OMIT {item}"]
    seen = [e for e in rec.timeline("monitor-replan") if f"on-table {item}" in e["removed"]]
    assert seen and seen[0]["plan"] and not seen[0].get("stopped"), seen
    assert ep.report["stopped"] is None, ep.report
