"""Cube sorting in sgdt's PyBullet scene: three arms on the core that served two (the env's
sizes, the constraint rules between every pair of arms, the expert, the data, the GCDT), with
real PyBullet, Pinocchio and coal."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sgdt.errors import InputError
from sgdt.sim.constraints import ConstraintChecker, load_rules
from sgdt.sim.encoder import encode_plan, goal_dim, obs_dim
from sgdt.sim.tasks import scene_task
from sgdt.symbolic.plan import Plan
from sgdt.symbolic.problems import canonical_plan, generate
from sgdt.tasks.sort.symbolic import CUBES, PANEL_XY, TARGETS, handovers, start_panels
from conftest import run_sgdt


def spec_panel(spec, cube: str) -> str:
    return start_panels(spec)[cube]


def test_three_arms_size_the_env_and_a_sorting_episode_passes_gymnasiums_check():
    from gymnasium.utils.env_checker import check_env

    from sgdt.sim.env import CollabEnv

    env = CollabEnv(task="sort")
    assert env.robots == ("alice", "bob", "chad")
    assert env.action_space.shape == (9,) and env.observation_space.shape == (34,)
    assert obs_dim("paper", 3) == 34 and obs_dim("subgoal", 3) == 16 and goal_dim(3) == 9
    obs, info = env.reset(seed=20000)
    assert obs.shape == (34,) and info["g"].shape == (9,)
    check_env(env, skip_render_check=True)
    env.close()
    sub = CollabEnv(task="sort", obs="subgoal")
    obs, _ = sub.reset(seed=20000)
    assert obs.shape == (16,)
    sub.close()
    import gymnasium as gym

    made = gym.make("sgdt/CubeSorting-v0", recipe="roco")  # registered on import
    obs, _ = made.reset(seed=20000)
    assert obs.shape == (34,) and made.unwrapped.robots == ("alice", "bob", "chad")
    made.close()


def test_a_pick_that_names_its_panel_is_encoded_at_the_cube_and_a_put_on_the_panel():
    spec = generate("sort", seed=20001)
    plan = canonical_plan(spec)
    subgoals = encode_plan(spec, plan)
    first = subgoals[0]
    cube, panel = plan[0].args[1], plan[0].args[2]
    assert first.verb == "PICK" and first.obj == cube and first.target is None
    assert first.text == plan[0].verb() == f"PICK {first.robot} {cube} {panel}"
    assert np.allclose(first.point[:2], spec.positions[cube])
    put = subgoals[1]
    x, y, _ = put.point
    assert np.allclose((x, y), PANEL_XY[plan[1].args[2]])
    # the idle arms' blocks of g are their rest poses
    rest = scene_task("sort").rest
    for k in range(3):
        if k != first.arm_index:
            assert np.allclose(first.g[3 * k:3 * k + 3], rest[k])
    assert panel == spec_panel(spec, cube)


@pytest.mark.parametrize("layout,seeds", [("any", range(20000, 20006)),
                                          ("roco", range(20000, 20004))])
def test_the_expert_sorts_every_cube_with_handovers_and_no_collision(layout, seeds):
    from sgdt.sim.env import CollabEnv
    from sgdt.sim.expert import run_episode

    env = CollabEnv(task="sort", recipe=layout)
    handed = 0
    for seed in seeds:
        report = run_episode(env, seed=seed)
        assert report["success"] and report["contact_success"], (seed, report["placement_faults"])
        assert not any(report["collisions"].values()), (seed, report["collision_events"])
        for cube in CUBES:  # on its target panel, as the scene has it
            at = env.scene.position(cube)
            assert np.linalg.norm(at[:2] - env.scene.places[TARGETS[cube]][:2]) < 0.05
        handed += handovers(env.plan)
    env.close()
    if layout == "roco":  # RoCo's layouts need three handovers or more each
        assert handed >= 3 * len(seeds)


def test_a_cube_moved_off_its_panel_fails_both_checks():
    from sgdt.sim.env import CollabEnv
    from sgdt.sim.expert import run_episode

    env = CollabEnv(task="sort")
    run_episode(env, seed=20002)
    assert env.physical_success()
    env.scene.set_pose("pink_polygon", (0.2, 0.3, 0.21))
    env.scene.settle(60)
    faults = env.placement_faults()
    assert faults and all("pink_polygon" in f for f in faults)
    assert not env.contact_success()
    env.close()


def _checker():
    """The sorting rules with collisions and IK off: the pairwise distance rule alone."""
    rules = load_rules("sort", None, ("alice", "bob", "chad"))
    rules.ik = rules.collision = False
    return ConstraintChecker(rules, ("alice", "bob", "chad"))


def test_every_pair_of_the_three_arms_keeps_its_distance_the_idle_one_yielding():
    checker = _checker()
    # bob acts towards alice's tool: alice (idle) holds; chad is far from both, unchanged
    tools = np.array([[-0.6, 0.4, 0.4], [-0.35, 0.55, 0.4], [0.6, 0.4, 0.4]])
    action = tools.copy()
    action[1] = [-0.5, 0.45, 0.4]
    action[2] = [0.7, 0.45, 0.35]  # chad moves too, far from both: its move stands
    safe, changes = checker.check(action.reshape(-1), tools, acting=1)
    assert "min_arm_distance: alice holds its position" in changes, changes
    assert np.allclose(safe.reshape(3, 3)[2], action[2])
    assert "min_arm_distance: alice makes way" in changes  # bob must go where alice stands
    assert np.linalg.norm(safe.reshape(3, 3)[0] - action[1]) > np.linalg.norm(tools[0]
                                                                               - action[1])
    # two idle arms closing in on each other while the third acts: the later one yields
    tools = np.array([[-0.45, 0.4, 0.4], [-0.2, 0.6, 0.4], [0.9, 0.4, 0.4]])
    action = tools.copy()
    action[0] = [-0.3, 0.5, 0.4]  # alice, not acting, drifts towards bob
    safe, changes = checker.check(action.reshape(-1), tools, acting=2)
    assert changes[0] == "min_arm_distance: bob holds its position", changes
    # the acting arm's partner yields, whichever index it has: bob, standing where alice must
    # go, makes way (away and up), and alice waits while the way is not clear yet
    tools = np.array([[-0.6, 0.4, 0.4], [-0.3, 0.6, 0.4], [0.6, 0.4, 0.4]])
    action = tools.copy()
    action[0] = [-0.45, 0.5, 0.4]
    safe, changes = checker.check(action.reshape(-1), tools, acting=0)
    safe = safe.reshape(3, 3)
    assert changes[:2] == ["min_arm_distance: bob holds its position",
                           "min_arm_distance: bob makes way"], changes
    assert np.linalg.norm(safe[1] - tools[1]) > 0 and safe[1][2] > tools[1][2]  # away, up
    if "min_arm_distance: alice holds too" in changes:
        assert np.allclose(safe[0], tools[0])
    else:
        assert np.allclose(safe[0], action[0])
    assert np.linalg.norm(safe[0] - safe[1]) >= 0.2 - 1e-9
    # of two acting arms (parallel execution) the later in priority yields
    tools = np.array([[-0.45, 0.4, 0.4], [-0.2, 0.6, 0.4], [0.9, 0.4, 0.4]])
    action = tools.copy()
    action[0] = [-0.3, 0.5, 0.4]
    action[1] = [-0.25, 0.55, 0.4]
    _, changes = checker.check(action.reshape(-1), tools, acting=[1, 0])
    assert changes[0] == "min_arm_distance: alice holds its position", changes
    _, changes = checker.check(action.reshape(-1), tools, acting=np.int64(0))
    assert changes[0] == "min_arm_distance: bob holds its position", changes
    with pytest.raises(InputError, match="an action has 9 numbers \\(three tools' xyz\\), got 6"):
        checker.check(np.zeros(6), tools)


def test_sorting_data_train_a_three_arm_gcdt_that_drives_the_env(tmp_path):
    from sgdt.gcdt import dataset
    from sgdt.gcdt.model import GCDTConfig
    from sgdt.gcdt.rollout import run_gcdt
    from sgdt.gcdt.train import TrainConfig, load_model, train
    from sgdt.sim.env import CollabEnv

    meta = dataset.collect("sort", 3, 2, 0, 0.0, tmp_path / "data", workers=1)
    assert meta["arms"] == 3 and meta["kept"] == 2
    data = dataset.load(tmp_path / "data")
    assert data.states[0].shape[1] == 34 and data.actions[0].shape[1] == 9
    assert data.goals[0].shape[1] == 9
    tiny = GCDTConfig(context=3, n_embd=16, n_layer=1, n_head=2, dropout=0.0, max_timestep=256)
    train([str(tmp_path / "data")], tmp_path / "ckpt", TrainConfig(steps=5, batch_size=8,
                                                                   warmup=1), tiny)
    model = load_model(tmp_path / "ckpt")
    assert model.cfg.arms == 3 and model.cfg.goal_dim == 9
    env = CollabEnv(task="sort", h=2)
    report = run_gcdt(env, model, seed=20000)  # an untrained model: it runs, it need not sort
    assert report["steps"] >= 1 and report["subgoals"] == len(env.subgoals)
    env.close()
    # a two-arm checkpoint is refused on three arms, by name: before a step, and on the command
    # line before any episode or plan
    from conftest import run_sgdt

    proc = run_sgdt("evaluate", "sort", "--checkpoint", "checkpoints/default", "--episodes", "1",
                    "--open-loop", "--out", str(tmp_path / "ev"))
    assert proc.returncode == 2 and "acts for 2 arms and the sort task has 3" in proc.stderr
    problem = tmp_path / "s.pddl"
    assert run_sgdt("problem", "sort", "--seed", "20000", "-o", str(problem)).returncode == 0
    # before planning: the planner's missing adapter would be the first error after it
    proc = run_sgdt("run", str(problem), "--checkpoint", "checkpoints/default", "--open-loop",
                    "--adapter", str(tmp_path / "none.gguf"))
    assert proc.returncode == 2 and "acts for 2 arms and the sort task has 3" in proc.stderr
    from sgdt.pipeline import default_checkpoint

    two = load_model(default_checkpoint("sandwich"))
    env = CollabEnv(task="sort")
    with pytest.raises(InputError, match="acts for 2 arms and the sort task has 3"):
        run_gcdt(env, two, seed=20000)
    env.close()


def test_perception_reads_panels_grasps_and_a_cube_near_its_target_but_off_it():
    from sgdt.monitor.perceive import perceive
    from sgdt.sim.env import CollabEnv

    env = CollabEnv(task="sort")
    env.reset(seed=20003)
    state = perceive(env)
    start = start_panels(env.task_spec)
    assert set(state.of("on")) == {(c, start[c]) for c in CUBES}
    assert set(state.of("clear")) == {(p,) for p in PANEL_XY if p not in start.values()}
    assert set(state.of("gripper-free")) == {("alice",), ("bob",), ("chad",)}
    assert ("bob", "panel4") in state.of("reaches") and not state.of("belongs-to")
    assert not state.of("on-table")
    # the perceived state is the problem's own: the spec's plan is valid from it
    from sgdt.data import domain_path
    from sgdt.symbolic.pddl import parse_task
    from sgdt.symbolic.validate import validate_steps

    text = state.to_problem(env.task_spec)
    assert "(on-table" not in text and "(belongs-to" not in text
    task = parse_task(domain_path("cube-sorting").read_text(), text)
    assert validate_steps(task, canonical_plan(env.task_spec)).valid
    # a cube over its target's square is sorted; 18 cm off its centre, between two panels, it
    # is not: it lies on the nearest other free panel, and is picked where it lies
    env.scene.set_pose("pink_polygon", (0.1, 0.55, 0.21))
    env.scene.settle(60)
    assert ("pink_polygon", "panel4") in perceive(env).of("on")
    env.scene.set_pose("pink_polygon", (0.18, 0.5, 0.21))
    env.scene.settle(60)
    on = dict(perceive(env).of("on"))
    assert on["pink_polygon"] != "panel4" and on["pink_polygon"] in ("panel5", "panel3")
    assert any(f.startswith("pink_polygon: not over panel4") for f in env.placement_faults())
    # over its target's square but lying on another cube: not sorted either (the polygon lies
    # nearest panel 4's centre, so it is read before the square under it)
    env.scene.set_pose("blue_square", (0.015, 0.5, 0.2))
    env.scene.set_pose("pink_polygon", (0.0, 0.5, 0.3))
    env.scene.settle(30)
    assert env.scene.position("pink_polygon")[2] > 0.25  # it lies on the blue square
    on = dict(perceive(env).of("on"))
    assert on["blue_square"] == "panel4" and on["pink_polygon"] not in ("panel4",)
    assert "pink_polygon: not resting on panel4" in env.placement_faults()
    env.close()


def test_the_closed_loop_sorts_through_drops_moves_and_knocks():
    from sgdt.monitor.watch import MonitorConfig, Watcher
    from sgdt.sim.env import CollabEnv
    from sgdt.sim.expert import run_episode

    undisturbed = CollabEnv(task="sort")
    report = run_episode(undisturbed, seed=20004, watch=Watcher(config=MonitorConfig(),
                                                                seed=20004))
    # every look after a subgoal found what the plan expects there: nothing replanned
    assert report["success"] and report["monitor"]["execution_replans"] == 0
    undisturbed.close()
    for kind in ("drop", "move", "knock"):
        env = CollabEnv(task="sort", disturb=kind)
        for seed in (20000, 20001):
            report = run_episode(env, seed=seed, watch=Watcher(config=MonitorConfig(),
                                                               seed=seed))
            assert report["disturbances"], (kind, seed)
            assert report["monitor"]["execution_replans"] >= 1, (kind, seed)
            assert report["success"], (kind, seed, report["placement_faults"])
        env.close()
    env = CollabEnv(task="sort", disturb="remove")
    report = run_episode(env, seed=20000, watch=Watcher(config=MonitorConfig(), seed=20000))
    assert report["stopped"] and "no longer in the scene" in report["stopped"]
    env.close()


def test_parallel_execution_runs_independent_steps_at_once_in_fewer_steps():
    from sgdt.sim.env import CollabEnv
    from sgdt.sim.expert import run_episode

    one, many = CollabEnv(task="sort", recipe="roco"), CollabEnv(task="sort", recipe="roco",
                                                                 parallel=True)
    for seed in (20000, 20001, 20002):
        a, b = run_episode(one, seed=seed), run_episode(many, seed=seed)
        assert a["success"] and b["success"], (seed, b["placement_faults"])
        assert not any(b["collisions"].values())
        assert b["parallel"]["steps_with_arms_together"] > 0
        assert b["parallel"]["rounds"] < len(many.subgoals)  # the schedule overlaps steps
        assert b["steps"] < a["steps"], seed
        assert all(o["completed"] for o in b["outcomes"])
        # every step began only after the steps its schedule makes it wait for were done
        for k, waits in enumerate(many.waits):
            assert all(many.started_at[k] >= many.completed_at[j] for j in waits), k
        # and some step began before an earlier one of the plan was done: at once
        assert any(many.started_at[k] < many.completed_at[k - 1]
                   for k in range(1, len(many.subgoals)))
    one.close()
    many.close()


def test_steps_at_once_under_pose_noise_each_look_as_they_start_and_still_sort():
    from sgdt.sim.env import CollabEnv
    from sgdt.sim.expert import Expert
    from sgdt.sim.noise import Robustness

    env = CollabEnv(task="sort", recipe="roco", parallel=True,
                    robustness=Robustness(pose_noise=0.005))
    expert = Expert(env)
    for seed in (20000, 20001):
        env.reset(seed=seed)
        expert.new_episode()
        looked, together, told_away = set(), 0, []
        while True:
            goals = env.goals()
            for i, sg in goals.items():
                k = env.active[i]
                looked.add(k)
                # what the arm is sent for is its step's perceived point, not the true one
                assert np.array_equal(sg.point, env._told[k].point)
                told_away.append(float(np.linalg.norm(sg.point - env.subgoals[k].point)))
                assert np.array_equal(env._goal_vector()[3 * i:3 * i + 3], sg.point)
            together += len(goals) > 1
            *_, terminated, truncated, info = env.step(expert.act())
            if terminated or truncated:
                break
        report = env.report()
        assert report["success"], (seed, report["placement_faults"])
        assert looked == set(range(len(env.subgoals)))  # every step had its own look
        assert together > 0
        # 5 mm on each axis: off by about 8 mm in all, never the true point itself
        assert 0.004 < float(np.mean(told_away)) < 0.015 and min(told_away) > 0
    env.close()


def test_the_closed_loop_watches_steps_at_once_and_replans_through_disturbances():
    """Steps complete out of plan order: the monitor expects the state of the order they
    complete in, so an undisturbed episode replans nothing and runs as open loop; a drop, a
    move and a knock are replanned from the perceived state with the new plan's own schedule,
    its steps again at once, and the cubes end sorted."""
    from sgdt.monitor.watch import MonitorConfig, Watcher
    from sgdt.sim.env import CollabEnv
    from sgdt.sim.expert import run_episode

    env = CollabEnv(task="sort", recipe="roco", parallel=True)
    out_of_order = 0
    for seed in (20000, 20001):
        open_loop = run_episode(env, seed=seed)
        watched = run_episode(env, seed=seed, watch=Watcher(config=MonitorConfig(), seed=seed))
        assert watched["success"] and watched["monitor"]["execution_replans"] == 0, seed
        assert watched["monitor"]["looks"] > len(env.subgoals)
        assert watched["steps"] == open_loop["steps"], seed
        out_of_order += env.finished != sorted(env.finished)
    assert out_of_order  # (else this test would not show the order of completion matters)

    def scene_as_done(env, sg) -> bool:
        # every guard of a control step sees the grasps of the steps completed before it only
        # (two steps complete together at step 20 of seed 20000)
        holds = {}
        for k in env.finished:
            step = env.subgoals[k]
            holds[step.robot] = step.obj if step.verb == "PICK" else None
        seen.append(all(env.scene.holding(r) == holds.get(r) for r in env.robots))
        return True

    seen: list[bool] = []
    env.reset(seed=20000)
    env.guard = scene_as_done
    from sgdt.sim.expert import Expert

    expert = Expert(env)
    expert.new_episode()
    while not any(env.step(expert.act())[2:4]):
        pass
    assert seen and all(seen) and len(set(env.completed_at)) < len(env.completed_at)
    env.close()
    from sgdt.symbolic.schedule import schedule

    for kind in ("drop", "move", "knock"):
        env = CollabEnv(task="sort", parallel=True, disturb=kind)
        replans = together = 0
        for seed in (20000, 20001, 20002):  # (a knock may land a cube on its own panel)
            watch = Watcher(config=MonitorConfig(), seed=seed)
            report = run_episode(env, seed=seed, watch=watch)
            assert report["disturbances"], (kind, seed)
            replans += report["monitor"]["execution_replans"]
            assert report["success"], (kind, seed, report["placement_faults"])
            assert not any(report["collisions"].values()), (kind, seed)
            assert all(o["completed"] for o in report["outcomes"])
            if not env.replans:
                continue
            # the steps after the last replan run by their own plan's schedule, shifted past
            # the completed steps kept before them; some of them ran at once
            n = env.replans[-1]["subgoal"]
            rest = schedule(Plan(env.plan[n:]), watch._task)
            assert env.waits[n:] == tuple(tuple(n + j for j in w) for w in rest.waits_for)
            assert env.replans[-1]["rounds"] == rest.makespan
            for k, waits in enumerate(env.waits):
                assert all(env.started_at[k] >= env.completed_at[j] for j in waits), (kind, k)
            together += any(env.started_at[k] < env.completed_at[j]
                            and env.started_at[j] < env.completed_at[k]
                            for j in range(n, len(env.plan)) for k in range(j + 1, len(env.plan)))
        assert replans >= 1 and together >= 1, kind
        env.close()
    env = CollabEnv(task="sort", parallel=True, disturb="remove")
    report = run_episode(env, seed=20000, watch=Watcher(config=MonitorConfig(), seed=20000))
    assert report["stopped"] and "no longer in the scene" in report["stopped"]
    env.close()
    # the command line: steps at once, watched by the closed loop by default, through a drop
    proc = run_sgdt("simulate", "sort", "--parallel", "--seed", "20000", "--disturb", "drop",
                    "--json")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["monitor"] and out["execution_replans"] >= 1 and out["success_rate"] == 1.0
