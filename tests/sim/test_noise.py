"""The disturbances of sgdt.sim.noise in the real env and PyBullet: each changes what it says
it changes, by about as much as it says, and nothing else; all zero is the undisturbed episode
exactly; bad settings are refused."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium.utils import seeding

from sgdt.errors import InputError
from sgdt.sim.env import CollabEnv
from sgdt.sim.expert import Expert
from sgdt.sim.noise import Robustness

SEED = 20003


def episode(robustness=None, steps=6, seed=SEED, obs="paper"):
    """``steps`` expert steps: the observations, infos, tools after each step, and the env."""
    env = CollabEnv(task="sandwich", items=5, robustness=robustness, obs=obs)
    o, info = env.reset(seed=seed)
    expert = Expert(env)
    observations, infos, tools = [o], [info], [env.tools()]
    for _ in range(steps):
        o, _, _, _, info = env.step(expert.act())
        observations.append(o)
        infos.append(info)
        tools.append(env.tools())
    return np.array(observations), infos, np.array(tools), env


def hold(env, steps):
    """Observations while both arms are told to stay where they are."""
    return np.array([env.step(env.tools().reshape(-1))[0] for _ in range(steps)])


def test_all_zero_is_the_undisturbed_episode_exactly():
    plain, plain_infos, plain_tools, a = episode(None, steps=8)
    zero, zero_infos, zero_tools, b = episode(Robustness(), steps=8)
    assert np.array_equal(plain, zero) and np.array_equal(plain_tools, zero_tools)
    for x, y in zip(plain_infos, zero_infos):
        assert x["d"] == y["d"] and np.array_equal(x["g"], y["g"]) and x["t"] == y["t"]
    assert a.subgoals == b.subgoals and a.subgoal is a.subgoals[a.k]
    # the env draws what it drew before (the scene's seed) and nothing more
    reference, _ = seeding.np_random(SEED)
    reference.integers(2**31 - 1)
    for env in (a, b):
        assert env.np_random.bit_generator.state == reference.bit_generator.state
    a.close(), b.close()


def test_pose_noise_is_on_what_the_policy_is_told_never_on_the_scene():
    sigma = 0.005
    plain = CollabEnv(task="sandwich", items=5)
    noisy = CollabEnv(task="sandwich", items=5, robustness=Robustness(pose_noise=sigma))
    o0, info0 = plain.reset(seed=SEED)
    o1, info1 = noisy.reset(seed=SEED)
    # the same problem and the same scene: the items stand exactly where they do without noise
    assert noisy.task_spec == plain.task_spec
    for name in plain.task_spec.objects:
        assert np.array_equal(noisy.scene.position(name), plain.scene.position(name))
    # the tools and the flag are not poses of items: untouched
    assert np.array_equal(o0[:6], o1[:6]) and o0[-1] == o1[-1]
    n = 3 * len(plain.task_spec.objects)
    seen = [o1] + list(hold(noisy, 5))
    truth = [o0] + list(hold(plain, 5))
    errors = np.array([s[6:6 + n] - t[6:6 + n] for s, t in zip(seen, truth)])
    assert 0.6 * sigma < errors.std() < 1.4 * sigma and abs(errors.mean()) < sigma / 2
    assert not np.array_equal(errors[0], errors[1])  # drawn afresh at every observation
    # the subgoal the encoder makes: its point, and g_t's acting arm with it, are off by about
    # the noise; the other arm's rest pose is not
    sg, true = noisy.subgoal, plain.subgoal
    i = sg.arm_index
    assert 0 < np.abs(sg.point - true.point).max() < 5 * sigma
    assert np.array_equal(sg.g[3 * i:3 * i + 3], sg.point)
    assert np.array_equal(np.delete(sg.g, range(3 * i, 3 * i + 3)),
                          np.delete(true.g, range(3 * i, 3 * i + 3)))
    assert np.array_equal(info1["g"], sg.g.astype(np.float32))
    assert noisy.subgoals[0] == true  # the plan's own encoding is kept as it was
    # reproducible: the same seed, the same noisy observations
    again = CollabEnv(task="sandwich", items=5, robustness=Robustness(pose_noise=sigma))
    assert np.array_equal(again.reset(seed=SEED)[0], o1)
    for env in (plain, noisy, again):
        env.close()


def test_pose_noise_reaches_the_subgoal_observation_too():
    plain = episode(None, steps=0, obs="subgoal")[0]
    noisy = episode(Robustness(pose_noise=0.01), steps=0, obs="subgoal")[0]
    assert np.array_equal(plain[:, :6], noisy[:, :6])
    assert 0 < np.abs(plain[:, 6:12] - noisy[:, 6:12]).max() < 0.06


def test_tracking_noise_moves_the_tool_off_its_commanded_point():
    sigma = 0.005
    errors = {}
    for rb in (None, Robustness(tracking_noise=sigma)):
        env = CollabEnv(task="sandwich", items=5, robustness=rb)
        env.reset(seed=SEED)
        off = []
        for _ in range(4):  # both tools 2 cm up each step: inside every rule, no change
            target = env.tools() + np.array([0.0, 0.0, 0.02])
            info = env.step(target.reshape(-1))[-1]
            assert info["constraints"] == []
            off.append(env.tools() - target)
        errors[rb] = np.array(off)
        env.close()
    ideal, noisy = errors[None], errors[Robustness(tracking_noise=sigma)]
    assert np.abs(ideal).max() < 0.003  # the ideal arm lands on its point, as IK allows
    assert 0.5 * sigma < noisy.std() < 1.5 * sigma and noisy.std() > 4 * ideal.std()


def test_latency_delays_the_effect_of_an_action_by_k_steps():
    k = 2
    runs = {}
    for rb in (None, Robustness(latency=k)):
        env = CollabEnv(task="sandwich", items=5, robustness=rb)
        env.reset(seed=SEED)
        start = env.tools()
        tools = []
        for t in range(5):  # one move (both tools 2 cm up), then the same point again
            env.step((start + [0.0, 0.0, 0.02]).reshape(-1))
            tools.append(env.tools())
        runs[rb] = (start, np.array(tools))
        env.close()
    start, plain = runs[None]
    same_start, late = runs[Robustness(latency=k)]
    assert np.array_equal(start, same_start)
    assert np.abs(plain[0] - start).max() > 0.015  # without latency: moved at the first step
    for t in range(k):  # with it: the arms hold for K steps...
        assert np.allclose(late[t], start, atol=1e-9)
    assert np.allclose(late[k], plain[0], atol=1e-9)  # ...then do what the first action said


def test_physics_randomisation_scales_every_items_friction_and_mass():
    f = 0.3

    def dynamics(rb, seed=SEED):
        env = CollabEnv(task="sandwich", items=5, robustness=rb)
        env.reset(seed=seed)
        c = env.scene.client
        out = {n: c.getDynamicsInfo(b, -1)[:2] for n, b in env.scene.bodies.items()}
        env.close()
        return out

    nominal = dynamics(None)
    varied = dynamics(Robustness(randomize_physics=f))
    ratios = np.array([[varied[n][0] / nominal[n][0], varied[n][1] / nominal[n][1]]
                       for n in nominal])
    assert ((ratios >= 1 - f - 1e-9) & (ratios <= 1 + f + 1e-9)).all()
    assert (np.abs(ratios - 1) > 1e-3).all()  # every item's mass and friction changed
    assert len(set(np.round(ratios[:, 0], 6))) == len(nominal)  # a factor per item
    assert dynamics(Robustness(randomize_physics=f)) == varied  # drawn from the reset's seed
    assert dynamics(Robustness(randomize_physics=f), seed=SEED + 1) != varied


@pytest.mark.parametrize("kwargs, message", [
    ({"pose_noise": -0.001}, "pose_noise (--pose-noise) must be a number of 0 or more"),
    ({"tracking_noise": float("nan")}, "tracking_noise (--tracking-noise) must be a number"),
    ({"latency": -1}, "latency (--latency) is a whole number of steps, 0 or more"),
    ({"latency": 1.5}, "latency (--latency) is a whole number of steps"),
    ({"randomize_physics": 1.0}, "randomize_physics (--randomize-physics) is a fraction in "
                                 "[0, 1)"),
    ({"randomize_physics": -0.1}, "randomize_physics (--randomize-physics) must be a number"),
])
def test_bad_settings_are_refused(kwargs, message):
    with pytest.raises(InputError) as err:
        Robustness(**kwargs)
    assert message in str(err.value)


def test_settings_describe_themselves():
    rb = Robustness(pose_noise=0.005, tracking_noise=0.002, latency=1, randomize_physics=0.3)
    assert rb.active and not Robustness().active
    assert rb.to_dict() == {"pose_noise": 0.005, "tracking_noise": 0.002, "latency": 1,
                            "randomize_physics": 0.3}
    assert rb.describe() == ("pose noise 5 mm, tracking error 2 mm, latency 1 step, friction "
                             "and mass ±30 %")
    assert Robustness().describe() == "none"
