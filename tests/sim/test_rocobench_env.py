"""The env on RoCoBench's own MuJoCo scene (CollabEnv(sim="rocobench"), sgdt.sim.rocobench_env):
h(.) reads RoCo's geometry, the scripted waypoint expert sorts the cubes through the arms'
servos with a handover and stacks a sandwich with the suction cup and the humanoid's hand, each
with no collision and judged by RoCo's check, and what the backend does not do yet is refused
with a message."""

from __future__ import annotations

import numpy as np
import pytest

from sgdt.errors import InputError
from conftest import ROCO
from conftest import need_roco as _need_roco

pytestmark = pytest.mark.sim


def test_the_scripted_expert_sorts_through_the_servos_with_a_handover_and_no_collision():
    _need_roco()
    from sgdt.sim.env import CollabEnv
    from sgdt.sim.expert import run_episode
    from sgdt.sim.rocobench_env import rest_poses

    env = CollabEnv(task="sort", recipe="roco", sim="rocobench", rocobench=ROCO)
    # (a layout where alice carries the tall polygon to panel 3 and stalls short of its point
    # under its weight: the PUT lets go there, over the panel)
    obs, info = env.reset(seed=20025)
    assert obs.shape == env.observation_space.shape and obs.dtype == np.float32
    first = env.subgoals[0]
    # h(.) encodes RoCo's scene: the grasp point of the weld body, the arms' rest over their
    # own sides (sgdt's PyBullet scene has other heights and arms elsewhere)
    assert np.allclose(first.point, env.scene.grasp_point(first.obj), atol=1e-3)
    idle = [i for i in range(3) if i != first.arm_index]
    assert np.allclose(first.g.reshape(3, 3)[idle], rest_poses("sort")[idle])
    report = run_episode(env, seed=20025)
    assert report["success"], report["placement_faults"]
    assert not any(report["collisions"].values()), report["collision_events"]
    assert all(o["completed"] for o in report["outcomes"])
    # MuJoCo's own share of the episode's seconds (the cost benchmark's denominator)
    assert 0 < report["physics_seconds"] < report["seconds"]
    # a cube changed hands: put on a shared panel by one arm, picked from it by another
    steps = [s.split() for s in report["plan_steps"]]
    assert any(a[0] == "PUT" and a[3] in ("panel3", "panel5") and any(
        b[0] == "PICK" and b[2] == a[2] and b[1] != a[1] for b in steps[k + 1:])
        for k, a in enumerate(steps))
    env.close()


def test_the_scripted_expert_stacks_a_sandwich_with_the_suction_cup_and_the_humanoids_hand():
    _need_roco()
    from sgdt.sim.env import CollabEnv
    from sgdt.sim.expert import Expert

    env = CollabEnv(task="sandwich", items=5, sim="rocobench", rocobench=ROCO)
    env.reset(seed=20001)
    # h(.) reads RoCo's board: a PUT onto it sets the bottom slice over its centre, and the
    # foods' grasp points are their tops as they lie after the layout fell and settled
    places = dict(env._geometry.places)
    assert list(places) == ["cutting_board"]
    assert places["cutting_board"] == pytest.approx((0.0, 0.5, 0.18), abs=0.003)
    first_put = env.subgoals[1]
    assert first_put.target == "cutting_board"
    assert np.allclose(first_put.point[:2], places["cutting_board"][:2], atol=1e-6)
    assert {sg.robot for sg in env.subgoals} == {"chad", "dave"}
    # once the bottom slice is held, its PUT is aimed at the board as it stands with the
    # slice's centre (the weld holds it off the tool's point) over the board's
    expert = Expert(env)
    while env.k == 0:
        env.step(expert.act())
    r, robot, item = env.scene.roco, env.subgoal.robot, env.subgoal.obj
    assert r.holding(robot) == item and env.subgoal.verb == "PUT"
    held_off = r.position(item)[:2] - r.tool(robot)[:2]
    assert np.linalg.norm(held_off) > 0.002  # (so the aim below is not the board's own)
    assert np.allclose(env.subgoal.point[:2] + held_off, places["cutting_board"][:2],
                       atol=1e-6)
    while not any(env.step(expert.act())[2:4]):  # the same episode on to its end
        pass
    report = env.report()
    assert report["success"] and report["placement_faults"] == [], report["placement_faults"]
    assert not any(report["collisions"].values()), report["collision_events"]
    # RoCo's check reads the stack itself: a food taken off it breaks the chain at that food
    top, below = env.task_spec.order[-1], env.task_spec.order[-2]
    env.scene.set_pose(top, (0.3, 0.9, 0.25))
    env.scene.settle(100)
    assert env.scene.placement_faults(env.task_spec) == [f"{top} does not touch {below}"]
    env.close()


def test_a_pick_turns_the_humanoids_hand_to_keep_clear_of_the_other_foods():
    """A PICK's grip turn keeps the arm, posed by IK at the grasp point, 5 cm from every other
    food where a turn does: on this layout the hand turned a quarter the other way would lie
    2-3 cm from the bread slice waiting behind the ham (the servos' error then closed it)."""
    _need_roco()
    from sgdt.sim.rocobench_env import TUNING, RoCoEnvScene
    from sgdt.sim.rocobench_expert import TURNS
    from sgdt.symbolic.problems import generate

    scene = RoCoEnvScene(generate("sandwich", items=8, seed=20004), ROCO)
    r = scene.roco
    yaw = r.yaw(r.weld_body("ham"))
    posed = {}
    for turn in TURNS["sandwich"]:
        joints, left = r.solve("dave", scene.grasp_point("ham"), yaw=yaw + turn)
        if left < 0.005:
            posed[turn] = scene._clearance("dave", joints, "ham")
    clearance = TUNING["sandwich"].clearance
    assert min(posed.values()) < 0.03 < clearance <= max(posed.values()), posed
    turns = scene._pick_turns("dave", "ham", False)
    assert sorted(turns) == sorted(TURNS["sandwich"])
    assert posed[turns[0]] >= clearance
    # the choice is kept for the PICK, and made again once it is given up
    assert scene._pick_turns("dave", "ham", False) is turns
    scene.picking["dave"] = "ham"
    scene.abandon("dave", "ham")
    assert "dave" not in scene._turns
    scene.close()


def test_h_reads_the_panels_surfaces_and_how_each_arm_holds_each_cube():
    _need_roco()
    from sgdt.sim.rocobench_env import RoCoEnvScene
    from sgdt.symbolic.problems import generate

    scene = RoCoEnvScene(generate("sort", seed=20000, layout="roco"), ROCO)
    geometry = scene.geometry()
    places = dict(geometry.places)
    # the coloured panels stand 3 cm above the table's surface (z 0.15); the others are marks
    assert places["panel4"][2] == pytest.approx(0.18, abs=0.002)
    assert places["panel3"][2] == pytest.approx(0.15, abs=0.002)
    # on a shared panel each arm sets a cube down on its own side of it, as RoCo does
    by_arm = dict(geometry.place_by_arm)
    assert by_arm[("panel3", "alice")][:2] != pytest.approx(by_arm[("panel3", "bob")][:2])
    held = dict(geometry.held_by_arm)
    assert set(held) == {(c, r) for c in scene.spec.objects for r in ("alice", "bob", "chad")}
    assert all(0.05 < h < 0.16 for h in held.values()), held
    # the Panda's fingers hold a cube higher up than the suction cup does
    assert held[("blue_square", "bob")] < held[("blue_square", "chad")]
    scene.close()


def test_what_the_rocobench_env_does_not_do_yet_is_refused(tmp_path):
    _need_roco()
    from sgdt.sim.env import CollabEnv

    with pytest.raises(InputError, match="runs sort, sandwich on RoCoBench's scene so far, not "
                                         "grocery"):
        CollabEnv(task="grocery", sim="rocobench", rocobench=ROCO)
    with pytest.raises(InputError, match="without disturbances"):
        CollabEnv(task="sort", sim="rocobench", rocobench=ROCO, disturb="drop")
    with pytest.raises(InputError, match="one step at a time"):
        CollabEnv(task="sort", sim="rocobench", rocobench=ROCO, parallel=True)
    env = CollabEnv(task="sort", recipe="roco", sim="rocobench", rocobench=ROCO)
    env.reset(seed=20000)
    with pytest.raises(InputError, match="without disturbances"):
        env.disturb_now("knock")
    from sgdt.monitor.watch import Watcher

    with pytest.raises(InputError, match="PyBullet scene only"):
        Watcher().start(env)
    # the subgoal observation reads a PUT's panel as h(.) does
    panel = env.subgoals[1].target
    assert np.allclose(env.scene.top(panel), dict(env._geometry.places)[panel])
    env.close()
    with pytest.raises(InputError, match="sim must be pybullet or rocobench"):
        CollabEnv(task="sort", sim="gazebo")
    from sgdt.sim.rocobench_env import rules_path

    rules = tmp_path / "sort.toml"
    rules.write_text(rules_path("sort").read_text().replace("collision = false",
                                                            "collision = true"))
    with pytest.raises(InputError, match="coal collision rule"):
        CollabEnv(task="sort", sim="rocobench", rocobench=ROCO, rules=rules)


def test_collect_records_the_waypoint_expert_in_rocobenchs_scene(tmp_path):
    _need_roco()
    from sgdt.gcdt.dataset import collect
    from sgdt.sim.encoder import goal_dim, obs_dim

    from sgdt.eval.reproduce.profiles import PERTURB

    # perturbed as every recipe collects (on this seed the Panda's fingers, still shut as it
    # rose from a release, once dragged the cube it had put 23 cm off its panel)
    meta = collect("sort", 3, 1, 0, PERTURB["noise"], tmp_path / "data",
                   detour=PERTURB["detour"], hesitate=PERTURB["hesitate"],
                   miss=PERTURB["miss"], workers=1, sim="rocobench", rocobench=ROCO)
    assert meta["sim"] == "rocobench" and meta["arms"] == 3 and meta["kept"] == 1
    assert meta["episode_success"] == [True]
    import minari

    from sgdt.gcdt.dataset import minari_root

    with minari_root(tmp_path / "data"):
        episode = next(minari.load_dataset(meta["dataset_id"]).iterate_episodes())
    assert episode.observations.shape[1] == obs_dim("paper", 3)
    assert episode.actions.shape[1] == goal_dim(3)
    # the servo-driven arms: a good hundred control steps or more, not a kinematic dozen
    assert len(episode.actions) == meta["steps"] > 60
    with pytest.raises(InputError, match="runs sort, sandwich on RoCoBench"):
        collect("grocery", 6, 1, 0, 0.0, tmp_path / "other", workers=1, sim="rocobench",
                rocobench=ROCO)
    from sgdt.errors import ResourceError

    with pytest.raises(ResourceError, match="is not a RoCo checkout"):  # before any worker
        collect("sort", 3, 1, 0, 0.0, tmp_path / "third", workers=1, sim="rocobench",
                rocobench=str(tmp_path))


def test_each_simulator_gives_the_env_every_part_of_the_interface():
    import inspect

    from sgdt.sim.backend import ENV_SIMS, EnvSim, env_sim

    from sgdt.cli._common import Sim

    assert [s.value for s in Sim] == list(ENV_SIMS)  # the CLI's --sim choices
    fields = [n for n in EnvSim.__annotations__]
    methods = [n for n, f in inspect.getmembers(EnvSim, inspect.isfunction)]
    for name in ENV_SIMS:
        sim = env_sim(name)
        assert sim.name == name and all(hasattr(sim, f) for f in fields), name
        for m in ("rest", "hover", "scene"):  # the ones without a default
            assert getattr(type(sim), m) is not getattr(EnvSim, m), (name, m)
        assert set(methods) <= set(dir(sim))
    pb, roco = env_sim("pybullet"), env_sim("rocobench")
    assert (pb.h, pb.settling, pb.coal_collisions) == (20, False, True)
    assert (roco.h, roco.settling, roco.coal_collisions) == (60, True, False)
    assert roco.rest("sort").shape == pb.rest("sort").shape == (3, 3)
    with pytest.raises(InputError, match="runs sort, sandwich on RoCoBench's scene so far, not "
                                         "grocery"):
        roco.check("grocery", disturb=False, robustness=False, gui=False, parallel=False)
    roco.check("sandwich", disturb=False, robustness=False, gui=False, parallel=False)
    pb.check("sandwich", disturb=True, robustness=True, gui=False, parallel=True)


def test_a_trained_gcdt_is_evaluated_on_rocobenchs_scene_and_the_closed_loop_is_refused(tmp_path):
    """`sgdt evaluate --sim rocobench` and `sgdt run --sim rocobench`: the shipped sorting GCDT
    (trained in PyBullet) drives RoCo's servo arms for a short budget; what the scene cannot do
    yet is refused before anything runs."""
    _need_roco()
    from sgdt.eval.table2 import Column, close_worker, evaluate, gcdt_episode, to_markdown
    from sgdt.parallel import Folder
    from sgdt.symbolic.problems import generate
    from conftest import ROOT, run_sgdt

    ck = str(ROOT / "checkpoints" / "sort")
    n = generate("sort", seed=20000, layout="roco").optimal_length
    report = evaluate([ck], "sort", 3, 1, 20000, h=2, monitor=False, layout="roco",
                      sim="rocobench", rocobench=ROCO)
    assert report["sim"] == "rocobench" and report["h"] == 2
    [row] = report["columns"][0]["episodes"]
    assert row["steps"] == 2 * n and not row["success"]  # the servos are slower than h=2
    assert "on the rocobench scene (h 2, open loop)" in to_markdown(report)
    try:  # the job itself: MuJoCo stepped the arms
        run = gcdt_episode(Column(Folder.of(ck, False), "sort", 3, h=2, layout="roco",
                                  sim="rocobench", rocobench=ROCO), 20000)
    finally:
        close_worker()
    assert run["physics_seconds"] > 0 and run["steps"] == row["steps"]
    with pytest.raises(InputError, match="closed loop cannot read the scene"):
        evaluate([ck], "sort", 3, 1, 20000, monitor=True, sim="rocobench", rocobench=ROCO)
    with pytest.raises(InputError, match="without disturbances"):
        evaluate([ck], "sort", 3, 1, 20000, monitor=False, disturb="knock", sim="rocobench",
                 rocobench=ROCO)
    problem = tmp_path / "p.pddl"
    problem.write_text(generate("sort", seed=20000, layout="roco").to_pddl())
    for extra, said in ((), "add --open-loop"), (("--open-loop", "--disturb", "drop"),
                                                 "--disturb is not available"):
        proc = run_sgdt("run", str(problem), "--planner", "fast-downward-opt", "--sim",
                        "rocobench", "--rocobench", ROCO, *extra)
        assert proc.returncode == 2 and said in proc.stderr and "Traceback" not in proc.stderr
    from sgdt.pipeline import plan_and_execute

    with pytest.raises(InputError, match="closed loop cannot read the scene"):  # before loading
        plan_and_execute(str(problem), planner="fast-downward-opt", sim="rocobench",
                         rocobench=ROCO)
    proc = run_sgdt("evaluate", "sort", "--checkpoint", ck, "--sim", "rocobench",
                    "--rocobench", ROCO, "--episodes", "1")
    assert proc.returncode == 2 and "add --open-loop" in proc.stderr


def test_a_collision_on_rocobenchs_scene_is_recorded_with_its_depth():
    _need_roco()
    import mujoco

    from sgdt.sim.env import CollabEnv

    env = CollabEnv(task="sort", recipe="roco", sim="rocobench", rocobench=ROCO)
    try:
        env.reset(seed=20025)
        scene = env.scene
        # a cube thrust into bob's hand, which does not pick it: an arm-item collision
        scene.set_pose("pink_polygon", scene.roco.tool("bob"), 0.0)
        mujoco.mj_forward(scene.roco.model, scene.roco.data)
        scene._look()
        hits = [e for e in scene.contacts.events
                if (e["kind"], e["arm"], e["other"]) == ("arm-item", "bob", "pink_polygon")]
        assert hits and max(e["depth"] for e in hits) > 0.005  # MuJoCo's penetration, in m
    finally:
        env.close()
