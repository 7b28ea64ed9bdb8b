"""Fast unit tests of the training loop's parts and of the rollout (Algorithm 2) with scripted
stand-ins for the dataset, the env and the model: window alignment, the learning-rate
schedule, clipping, checkpoints and resume, and what the rollout feeds the model and the env.
(The real simulator and the shipped model run in tests/test_pipeline.py.)"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

import sgdt.gcdt.dataset as dataset
from sgdt.errors import InputError, ResourceError
from sgdt.gcdt.dataset import Trajectories
from sgdt.gcdt.model import GCDT, GCDTConfig
from sgdt.gcdt.rollout import InferenceReward, run_gcdt
from sgdt.gcdt.train import TrainConfig, _windows, load_model, lr_at, save_checkpoint, train

# the toy episodes' states are 13 wide: the subgoal observation's (data without a recorded
# observation are read as that one)
TINY = GCDTConfig(context=3, n_embd=16, n_layer=1, n_head=2, dropout=0.0, max_timestep=64,
                  obs="subgoal")


def _episode(n: int, offset: float) -> tuple:
    t = np.arange(n, dtype=np.float32)[:, None]
    s = np.hstack([offset + t + 0.01 * k for k in range(13)]).astype(np.float32)  # (n, 13)
    g = np.hstack([-(offset + t) - 0.01 * k for k in range(6)]).astype(np.float32)
    a = (s[:, :6] + 0.05 * (t + 1)).astype(np.float32)
    r = (100 * offset + n - t[:, 0]).astype(np.float32)
    return s, g, a, r


def _toy(lengths=(5, 2, 9)) -> Trajectories:
    eps = [_episode(n, 1000.0 * (i + 1)) for i, n in enumerate(lengths)]
    return Trajectories(*[list(x) for x in zip(*eps)], {"sha256": "toy"})


def test_windows_end_at_a_sampled_step_right_aligned_and_zero_padded():
    data, K, scale = _toy(), 4, 0.25
    cfg = GCDTConfig(context=K, action_scale=scale, obs="subgoal")
    R, S, G, A, T, M = _windows(data, K, cfg, np.random.default_rng(3), 64)
    assert [x.shape for x in (R, S, G, A, T, M)] == [(64, K, 1), (64, K, 13), (64, K, 6),
                                                      (64, K, 6), (64, K), (64, K)]
    ends = set()
    for b in range(64):
        e = int(S[b, -1, 0].item() // 1000) - 1  # the episode, from its state values
        t = int(T[b, -1])
        s, g, a, r = (x[e] for x in (data.states, data.goals, data.actions, data.rtg))
        m = min(K, t + 1)
        assert M[b].tolist() == [0.0] * (K - m) + [1.0] * m
        assert T[b, -m:].tolist() == list(range(t - m + 1, t + 1))
        assert torch.equal(S[b, -m:], torch.from_numpy(s[t - m + 1:t + 1]))
        assert torch.equal(G[b, -m:], torch.from_numpy(g[t - m + 1:t + 1]))
        assert torch.equal(R[b, -m:, 0], torch.from_numpy(r[t - m + 1:t + 1]))
        want = (a[t - m + 1:t + 1] - s[t - m + 1:t + 1, :6]) / scale  # displacement, model units
        assert torch.allclose(A[b, -m:], torch.from_numpy(want))
        for x in (R, S, G, A):  # padding is zeros
            assert not x[b, :K - m].any()
        assert not T[b, :K - m].any()
        ends.add((e, t))
    assert {e for e, _ in ends} == {0, 1, 2} and len(ends) > 8  # every episode, many steps


def test_learning_rate_warms_up_then_decays_by_cosine_to_a_tenth():
    cfg = TrainConfig(steps=100, lr=1.0, warmup=10)
    assert lr_at(0, cfg) == pytest.approx(0.1 * (0.1 + 0.9 * 1.0))  # (0+1)/10 of the peak
    assert lr_at(4, cfg) == pytest.approx(0.5 * (0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * 0.04))))
    assert lr_at(9, cfg) == pytest.approx(0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * 0.09)))
    assert lr_at(50, cfg) == pytest.approx(0.1 + 0.9 * 0.5)
    assert lr_at(100, cfg) == pytest.approx(0.1) and lr_at(500, cfg) == pytest.approx(0.1)
    assert lr_at(0, TrainConfig(steps=10, lr=2.0, warmup=0)) == pytest.approx(2.0)


def _train(tmp_path, monkeypatch, name="ck", **kw):
    monkeypatch.setattr(dataset, "load", lambda path: _toy())
    cfg = TrainConfig(**{**dict(steps=12, batch_size=4, lr=1e-3, warmup=2, checkpoint_every=5,
                                seed=4, threads=1), **kw.pop("cfg", {})})
    return train(["toy"], tmp_path / name, cfg, kw.pop("model_cfg", TINY), **kw)


def test_training_steps_clip_and_record(tmp_path, monkeypatch):
    clips = []
    real_clip = torch.nn.utils.clip_grad_norm_
    monkeypatch.setattr(torch.nn.utils, "clip_grad_norm_",
                        lambda params, max_norm: clips.append(max_norm) or real_clip(params,
                                                                                      max_norm))
    seen = []
    record = _train(tmp_path, monkeypatch, cfg=dict(grad_clip=0.5),
                    progress=lambda k, loss: seen.append((k, loss)))
    assert clips == [0.5] * 12
    assert [k for k, _ in seen] == list(range(1, 13)) and all(x > 0 for _, x in seen)
    assert record["step"] == 12 and record["samples"] == 48
    assert [s for s, _ in record["losses"]] == [0, 11]  # every 50th step and the last
    assert record["final_loss"] == pytest.approx(seen[-1][1], rel=1e-5)
    saved = json.loads((tmp_path / "ck" / "training.json").read_text())
    assert saved["step"] == 12 and saved["train"]["grad_clip"] == 0.5
    assert json.loads((tmp_path / "ck" / "config.json").read_text()) == TINY.to_dict()
    model = load_model(tmp_path / "ck")
    assert model.cfg == TINY and not model.training


def test_resumed_training_equals_an_uninterrupted_run(tmp_path, monkeypatch):
    straight = _train(tmp_path, monkeypatch, "straight")

    def stop(k, loss):
        if k == 7:  # the step-5 checkpoint is on disk
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        _train(tmp_path, monkeypatch, "cut", progress=stop)
    assert json.loads((tmp_path / "cut" / "training.json").read_text())["step"] == 5
    resumed = _train(tmp_path, monkeypatch, "cut", resume=True)
    assert resumed["final_loss"] == straight["final_loss"]
    a, b = (load_model(tmp_path / d).state_dict() for d in ("straight", "cut"))
    assert all(torch.equal(a[k], b[k]) for k in a)
    from safetensors.torch import load_file

    oa, ob = (load_file(str(tmp_path / d / "optimizer.safetensors")) for d in ("straight", "cut"))
    assert oa.keys() == ob.keys() and all(torch.equal(oa[k], ob[k]) for k in oa)


def test_fine_tuning_keeps_the_architecture_and_checks_flags(tmp_path, monkeypatch):
    _train(tmp_path, monkeypatch, "base")
    tuned = _train(tmp_path, monkeypatch, "tuned", model_cfg=None, init=str(tmp_path / "base"),
                   cfg=dict(steps=3))
    assert load_model(tmp_path / "tuned").cfg == TINY and tuned["init"] == str(tmp_path / "base")
    with pytest.raises(InputError, match="use_goals"):
        _train(tmp_path, monkeypatch, "bad", model_cfg=GCDTConfig(context=3, use_goals=False),
               init=str(tmp_path / "base"))
    with pytest.raises(InputError, match="n_embd"):
        _train(tmp_path, monkeypatch, "odd", model_cfg=GCDTConfig(n_embd=15, n_head=2))


def test_checkpoint_round_trip_and_mismatched_weights(tmp_path):
    torch.manual_seed(0)
    model = GCDT(TINY)
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3)
    model(torch.zeros(1, 3, 1), torch.zeros(1, 3, 13), torch.zeros(1, 3, 6),
          torch.zeros(1, 3, 6), torch.zeros(1, 3, dtype=torch.long),
          targets=torch.ones(1, 3, 6))[1].backward()
    opt.step()
    save_checkpoint(tmp_path / "a", model, opt, {"step": 1, "losses": []})
    back = load_model(tmp_path / "a")
    assert all(torch.equal(v, back.state_dict()[k]) for k, v in model.state_dict().items())
    record = json.loads((tmp_path / "a" / "training.json").read_text())
    assert set(record["optimizer_steps"].values()) == {1.0}
    other = GCDTConfig(**{**TINY.to_dict(), "n_layer": 2})
    (tmp_path / "a" / "config.json").write_text(json.dumps(other.to_dict()))
    with pytest.raises(ResourceError, match="parameters; model.safetensors holds"):
        load_model(tmp_path / "a")


# --- the rollout --------------------------------------------------------------------------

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
    with pytest.raises(ValueError, match="rtg_mode must be one of paper, constant, zero"):
        run_gcdt(ScriptedEnv(), ScriptedModel(GCDTConfig()), rtg_mode="half")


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
