"""The rollout (Algorithm 2) and its inference-time reward rules, against values worked out by
hand and with scripted stand-ins for the env and the model: what the rollout feeds the model
and the env. (The real simulator and the shipped model run in tests/test_pipeline.py.)"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from sgdt.gcdt.model import GCDTConfig
from sgdt.gcdt.rollout import InferenceReward, run_gcdt


def test_inference_reward_rules_match_hand_worked_values():
    """The shipped rules (alpha 1, beta 0.05, n 4) against values worked out by hand from the
    paper's equations: rule (1) with q = 0, 1, 2 (the carry of everything since N+1), (2a),
    (2b) inside a block (it re-paces the next step) and at a block's end (nothing to re-pace)."""
    rule = InferenceReward()
    assert (rule.alpha, rule.beta, rule.n) == (1.0, 0.05, 4)
    d = [1.0, 0.9, 0.8, 0.85, 0.7, 0.75, 0.6, 0.5, 0.4]
    hand = [0.25,     # t1 rule (1), q = 0: alpha / n
            0.25,     # t2 (2a) closer: r1
            0.25,     # t3 (2a)
            0.20,     # t4 (2b) away at the block's end: r3 - beta, no re-pacing
            0.0125,   # t5 rule (1), q = 1: (1 - 0.95) / 4
            -0.0375,  # t6 (2b): 0.0125 - 0.05; sets r7 = (1 - (0.0125 - 0.0375)) / (8 - 6)
            0.5125,   # t7 the re-paced value, whatever d7 is
            0.5125,   # t8 (2a): r7
            -0.2375]  # t9 rule (1), q = 2: (1 - 1.95) / 4
    assert [rule.step(x) for x in d] == pytest.approx(hand, abs=1e-12)
    rule.new_subgoal()  # N moves to the end of the last subgoal: a fresh block
    assert rule.step(5.0) == pytest.approx(0.25)
    assert rule.step(6.0) == pytest.approx(0.20)  # (2b) against this subgoal's d only


class ScriptedEnv:
    """Three subgoals; the episode moves to the next subgoal every ``per`` steps and ends
    after the last. Records the actions it gets."""

    def __init__(self, per=(2, 6, 3), dists=None):
        self.per, self.record, self.frames = per, False, []
        self.subgoals = list(range(len(per)))
        self.task_spec = type("Spec", (), {"name": "scripted"})()
        self.dists = dists
        self.actions = []

    def reset(self, seed=None):
        self.t, self.k, self.seed = 0, 0, seed
        return self._obs(), {"subgoal_index": 0, "g": self._g()}

    def _obs(self):
        return np.full(13, float(self.t), np.float32)

    def _g(self):
        return np.full(6, 10.0 * (self.k + 1), np.float32)

    def render(self):
        return np.zeros((4, 4, 3), np.uint8)

    def annotated_frame(self, changes=()):
        return self.render()

    def step(self, action):
        self.actions.append(np.array(action))
        self.t += 1
        if self.t >= sum(self.per[:self.k + 1]):
            self.k += 1
        done = self.k >= len(self.per)
        d = self.dists[self.t - 1] if self.dists else 1.0 / self.t
        if self.record:
            self.frames.append(self.render())
        return self._obs(), 0.0, done, False, {"subgoal_index": self.k, "g": self._g(), "d": d}

    def report(self):
        return {"success": self.k >= len(self.per), "steps": self.t, "subgoal_rate": 1.0}


class ScriptedModel:
    """Returns a fixed displacement; records what it is fed."""

    def __init__(self, cfg):
        self.cfg, self.calls = cfg, []

    def __call__(self, R, S, G, A, T):
        self.calls.append([x.clone() for x in (R, S, G, A, T)])
        return torch.full((1, R.shape[1], 6), 0.5), None


def test_rollout_feeds_the_model_its_context_and_the_env_the_waypoint():
    cfg = GCDTConfig(context=4, max_timestep=5, action_scale=0.2)
    env, model = ScriptedEnv(), ScriptedModel(cfg)
    dists = [0.9, 0.8, 0.7, 0.75, 0.6, 0.5, 0.4, 0.3, 0.2, 0.1, 0.05]
    env.dists = dists
    report = run_gcdt(env, model, seed=1, record=True)
    assert report["steps"] == 11 and len(model.calls) == 11 and report["spec"] == "scripted"
    assert env.seed == 1 and env.record
    assert 0 < report["seconds"] < 60
    assert 0 < report["inference_ms_per_step"] * 11 <= 1000 * report["seconds"]
    for call in model.calls:  # what the real model needs: float32 inputs, int64 timesteps
        assert [x.dtype for x in call] == [torch.float32] * 4 + [torch.int64]
    assert len(report["frames"]) == 12  # the reset frame and one per step
    for t, (R, S, G, A, T) in enumerate(model.calls):
        n = min(t + 1, 4)
        assert R.shape == (1, n, 1) and S.shape == (1, n, 13)
        assert T[0].tolist() == [min(x, 4) for x in range(t + 1 - n, t + 1)]  # clamped
        assert S[0, :, 0].tolist() == list(range(t + 1 - n, t + 1))  # the observations
        assert not A[0, -1].any()  # the action being predicted is a zero placeholder
        assert (A[0, :-1] == 0.5).all()  # earlier actions: the model's displacements
    # the env gets the tools plus the displacement in metres
    for t, action in enumerate(env.actions):
        assert np.allclose(action, np.full(6, float(t)) + 0.5 * 0.2)
    # the goal token changes with the subgoal index: after 2, then 6 more steps
    goals = [float(c[2][0, -1, 0]) for c in model.calls]
    assert goals == [10.0] * 2 + [20.0] * 6 + [30.0] * 3
    # the return-to-go: 3 subgoals' worth, lowered by the rules, fresh rules per subgoal
    rule, rtg, want = InferenceReward(), 3.0, []
    for t, d in enumerate(dists):
        want.append(rtg)
        rtg -= rule.step(d)
        if t + 1 in (2, 8):
            rule.new_subgoal()
    assert [float(c[0][0, -1, 0]) for c in model.calls] == pytest.approx(want)


def test_rollout_rtg_modes_hold_or_zero_the_token():
    for mode, value in (("constant", 3.0), ("zero", 0.0)):
        model = ScriptedModel(GCDTConfig(context=4))
        run_gcdt(ScriptedEnv(), model, seed=0, rtg_mode=mode)
        assert [float(c[0][0, -1, 0]) for c in model.calls] == [value] * 11, mode
    with pytest.raises(ValueError, match="rtg_mode must be one of rules, constant, zero"):
        run_gcdt(ScriptedEnv(), ScriptedModel(GCDTConfig()), rtg_mode="half")


def test_rollout_inverted_mode_feeds_the_opposite_of_the_rules():
    """inverted: α·L minus the rules' token, step by step: it starts at 0, rises as the rules'
    token falls, and the two sum to α·L = 3 throughout; every mode feeds a token of its own."""
    dists = [0.9, 0.8, 0.7, 0.75, 0.6, 0.5, 0.4, 0.3, 0.2, 0.1, 0.05]
    fed = {}
    for mode in ("rules", "constant", "zero", "inverted"):
        model = ScriptedModel(GCDTConfig(context=4))
        run_gcdt(ScriptedEnv(dists=dists), model, seed=0, rtg_mode=mode)
        fed[mode] = [float(c[0][0, -1, 0]) for c in model.calls]
    # by hand: subgoal 1 takes 0.25 twice; subgoal 2 0.25, then 0.20 (2b: d rises to 0.75)
    # and the re-paced (1 - 0.45) / 2 = 0.275, 0.275 (2a), then 0 twice (rule 1: nothing left);
    # subgoal 3 0.25 twice before its last step
    assert fed["rules"] == pytest.approx([3.0, 2.75, 2.5, 2.25, 2.05, 1.775, 1.5, 1.5, 1.5,
                                          1.25, 1.0])
    assert fed["inverted"] == pytest.approx([3.0 - x for x in fed["rules"]])
    assert fed["inverted"][0] == 0.0 and fed["inverted"][-1] > fed["inverted"][0]
    for a, tokens in fed.items():
        assert [b for b, other in fed.items() if other == pytest.approx(tokens)] == [a]


def test_the_model_reads_the_return_to_go_token():
    """An untrained GCDT's action moves with the token alone (everything else held), so a mode
    that changes the token can change what the model does."""
    from sgdt.gcdt.model import GCDT

    torch.manual_seed(0)
    model = GCDT(GCDTConfig(obs="subgoal")).eval()
    S, G = torch.rand(1, 3, 13), torch.rand(1, 3, 6)
    A, T = torch.zeros(1, 3, 6), torch.arange(3)[None]
    with torch.no_grad():
        high, _ = model(torch.full((1, 3, 1), 10.0), S, G, A, T)
        low, _ = model(torch.zeros(1, 3, 1), S, G, A, T)
    assert (high[0, -1] - low[0, -1]).abs().max() > 1e-3


def test_reward_rule_edges_worked_by_hand():
    """An unchanged distance counts as closer (2a: <=); moving away at a block's third step
    re-paces its last step (one step left); a new subgoal forgets the last distance."""
    rule = InferenceReward()
    assert rule.step(1.0) == pytest.approx(0.25)  # (1)
    assert rule.step(1.0) == pytest.approx(0.25)  # (2a), equal distance
    assert rule.step(1.2) == pytest.approx(0.20)  # (2b): 0.25 - 0.05; one step left
    assert rule.step(9.0) == pytest.approx(1 - (0.25 + 0.25 + 0.20))  # the re-paced 0.30
    rule.new_subgoal()
    assert rule.step(50.0) == pytest.approx(0.25)  # fresh: no earlier distance to compare
    assert rule.step(60.0) == pytest.approx(0.20)


def test_rtg_rules_constants_change_the_return_to_go_the_model_is_fed():
    """alpha 2, beta 0.2, n 2 on the scripted episode (subgoals of 2, 6 and 3 steps), worked
    by hand: the token starts at 2 x 3 subgoals; rule (1) gives alpha / n = 1 at each
    subgoal's first step; in the second subgoal the distance grows at its second step (2b:
    1 - 0.2, nothing left of the block to re-pace), then the blocks of two give
    (2 - 1.8) / 2 twice and (2 - 2) / 2 twice."""
    dists = [0.9, 0.8, 0.7, 0.75, 0.6, 0.5, 0.4, 0.3, 0.2, 0.1, 0.05]
    fed = {}
    for rules in (None, InferenceReward(alpha=2.0, beta=0.2, n=2)):
        model = ScriptedModel(GCDTConfig(context=4))
        run_gcdt(ScriptedEnv(dists=dists), model, seed=0, reward=rules)
        fed[rules is None] = [float(c[0][0, -1, 0]) for c in model.calls]
    assert fed[False] == pytest.approx([6.0, 5.0, 4.0, 3.0, 2.2, 2.1, 2.0, 2.0, 2.0, 1.0, 0.0])
    assert fed[True][0] == pytest.approx(3.0) and fed[True] != pytest.approx(fed[False])


def test_a_reward_given_again_starts_each_episode_afresh():
    """A reward whose last episode was cut short (here: two steps taken outside any episode)
    still holds that subgoal's steps; the rollout forgets them when the episode begins."""
    used = InferenceReward(n=3)
    used.step(1.0), used.step(2.0)
    fed = []
    for rules in (InferenceReward(n=3), used):
        model = ScriptedModel(GCDTConfig(context=4))
        run_gcdt(ScriptedEnv(dists=[0.5, 0.6] * 6), model, seed=0, reward=rules)
        fed.append([float(c[0][0, -1, 0]) for c in model.calls])
    assert fed[0] == fed[1]


@pytest.mark.parametrize("kwargs, message", [
    ({"alpha": 0.0}, "alpha (--rtg-alpha) must be a number above 0"),
    ({"alpha": float("inf")}, "alpha (--rtg-alpha) must be a number above 0"),
    ({"beta": -0.01}, "beta (--rtg-beta) must be a number of 0 or more"),
    ({"n": 0}, "n (--rtg-n) is a whole number of steps, 1 or more"),
    ({"n": 2.5}, "n (--rtg-n) is a whole number of steps"),
])
def test_bad_rtg_constants_are_refused(kwargs, message):
    from sgdt.errors import InputError

    with pytest.raises(InputError) as err:
        InferenceReward(**kwargs)
    assert message in str(err.value)
