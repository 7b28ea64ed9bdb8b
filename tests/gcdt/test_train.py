"""Training the GCDT: window alignment, the learning-rate schedule, clipping, checkpoints,
resume and fine-tuning, on toy episodes standing in for the dataset; then on collected
episodes (resume, the paper observation, a fine-tune from the CLI) and a known function the
model must learn."""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest
import torch

import sgdt.gcdt.dataset as dataset
from sgdt.errors import InputError, ResourceError
from sgdt.gcdt.dataset import Trajectories
from sgdt.gcdt.model import GCDT, GCDTConfig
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


@pytest.mark.slow
@pytest.mark.sim
def test_collect_train_resume_load(tmp_path):
    from sgdt.gcdt.dataset import collect, load, minari_root
    from sgdt.gcdt.train import TrainConfig, load_model, train

    before = os.environ.get("MINARI_DATASETS_PATH")
    meta = collect("sandwich", 5, 2, 7, 0.0, tmp_path / "data", workers=1)
    assert meta["kept"] == 2 and meta["success_rate"] == 1.0
    data = load(tmp_path / "data")
    assert data.steps == meta["steps"]
    import minari  # the task, items, seed and noise travel inside the Minari dataset too

    assert os.environ.get("MINARI_DATASETS_PATH") == before  # collect and load restore it
    with minari_root(tmp_path / "data"):
        stored = minari.load_dataset(meta["dataset_id"]).storage.metadata["sgdt"]
    assert {k: stored[k] for k in ("task", "items", "seed", "noise")} == \
        {"task": "sandwich", "items": 5, "seed": 7, "noise": 0.0}
    assert all(np.isclose(r[0], 10.0, atol=1e-3) for r in data.rtg)  # one per subgoal
    cfg = TrainConfig(steps=20, batch_size=8, checkpoint_every=10, warmup=5)
    small = GCDTConfig(n_embd=32, n_layer=1, n_head=2)

    def interrupt(step, loss):
        if step == 13:  # after the step-10 checkpoint
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train([str(tmp_path / "data")], tmp_path / "ck", cfg, small, progress=interrupt)
    assert json.loads((tmp_path / "ck" / "training.json").read_text())["step"] == 10
    record = train([str(tmp_path / "data")], tmp_path / "ck", cfg, small, resume=True)
    assert record["step"] == 20
    # a resumed run ends where an uninterrupted one does: weights, optimizer and sampling RNG
    # restored (a restart from scratch, or a fresh optimizer, gives other weights and losses)
    train([str(tmp_path / "data")], tmp_path / "straight", cfg, small)
    from safetensors.torch import load_file

    resumed, straight = (load_file(str(tmp_path / d / "model.safetensors"))
                         for d in ("ck", "straight"))
    assert resumed.keys() == straight.keys()
    assert all(torch.equal(resumed[k], straight[k]) for k in resumed)
    saved = json.loads((tmp_path / "ck" / "training.json").read_text())
    assert saved["losses"] == json.loads(
        (tmp_path / "straight" / "training.json").read_text())["losses"]
    assert saved["losses"][0][0] == 0  # the resumed run kept the earlier record
    model = load_model(tmp_path / "ck")
    assert model.cfg.n_embd == 32
    (tmp_path / "ck" / "model.safetensors").write_bytes(b"not a checkpoint")
    with pytest.raises(ResourceError, match="model.safetensors: cannot read the weights"):
        load_model(tmp_path / "ck")
    with pytest.raises(ResourceError, match="not an sgdt dataset"):
        load(tmp_path)


@pytest.mark.slow
@pytest.mark.sim
def test_fine_tune_from_a_checkpoint_on_another_task(tmp_path):
    """--init starts from the checkpoint's weights (a near-zero learning rate keeps them)."""
    from conftest import run_sgdt
    from sgdt.pipeline import default_checkpoint
    from sgdt.gcdt.train import load_model

    proc = run_sgdt("collect", "grocery", "--episodes", "2", "--seed", "5", "--workers", "1",
                    "--out", str(tmp_path / "grocery"))
    assert proc.returncode == 0, proc.stderr
    base = default_checkpoint()
    proc = run_sgdt("train", str(tmp_path / "grocery"), "--init", str(base), "--steps", "2",
                    "--lr", "1e-12", "--out", str(tmp_path / "ft"))
    assert proc.returncode == 0, proc.stderr
    tuned, original = load_model(tmp_path / "ft"), load_model(base)
    assert tuned.cfg == original.cfg
    for (name, a), (_, b) in zip(tuned.state_dict().items(), original.state_dict().items()):
        assert torch.allclose(a, b, atol=1e-6), name
    record = json.loads((tmp_path / "ft" / "training.json").read_text())
    assert record["init"] == str(base) and record["step"] == 2
    proc = run_sgdt("train", str(tmp_path / "grocery"), "--init", str(base), "--no-subgoals",
                    "--steps", "2", "--out", str(tmp_path / "bad"))
    assert proc.returncode == 2 and "use_goals=True" in proc.stderr


@pytest.mark.slow
def test_training_learns_a_known_function_of_state_and_goal(tmp_path, monkeypatch):
    """Toy episodes whose action is a fixed function of the state and the subgoal
    (a = tools(s) + 0.25 tanh(2 (g - tools(s)))): training drives the loss far below its start
    and the trained model's actions on unseen episodes come within a tolerance of the function
    (predicting no motion is off by 0.5 on average in the model's units)."""
    import sgdt.gcdt.dataset as dataset
    from sgdt.gcdt.dataset import Trajectories
    from sgdt.gcdt.train import TrainConfig, _windows, load_model, train

    def episodes(seed, n, length=30):
        rng = np.random.default_rng(seed)
        S, G, A, R = [], [], [], []
        for _ in range(n):
            s = rng.uniform(-0.5, 0.5, (length, 13)).astype(np.float32)
            g = rng.uniform(-0.5, 0.5, (length, 6)).astype(np.float32)
            S.append(s)
            G.append(g)
            A.append((s[:, :6] + 0.25 * np.tanh(2 * (g - s[:, :6]))).astype(np.float32))
            R.append(np.linspace(5, 0, length, dtype=np.float32))
        return Trajectories(S, G, A, R, {"sha256": "toy"})

    toy = episodes(0, 40)
    monkeypatch.setattr(dataset, "load", lambda path: toy)
    cfg = TrainConfig(steps=150, batch_size=16, lr=1e-3, warmup=20, checkpoint_every=1000)
    record = train(["toy"], tmp_path / "ck", cfg,
                   GCDTConfig(n_embd=64, n_layer=2, n_head=2, dropout=0.0))
    first = record["losses"][0][1]
    assert record["final_loss"] < 0.1 * first
    model = load_model(tmp_path / "ck")
    R, S, G, A, T, _ = _windows(episodes(1, 20), model.cfg.context, model.cfg,
                                np.random.default_rng(5), 256)
    with torch.no_grad():
        pred, _ = model(R, S, G, A, T)
    error = (pred[:, -1] - A[:, -1]).abs().mean().item()
    assert A[:, -1].abs().mean().item() > 0.4 and error < 0.15


@pytest.mark.sim
def test_paper_state_data_train_a_model_that_reads_it_and_refuse_to_mix(tmp_path):
    from sgdt.errors import InputError
    from sgdt.gcdt.dataset import collect, load
    from sgdt.gcdt.model import GCDTConfig
    from sgdt.gcdt.train import TrainConfig, load_model, train

    collect("sandwich", 5, 2, 0, 0.005, tmp_path / "paper", workers=1, obs="paper")
    collect("sandwich", 5, 2, 0, 0.005, tmp_path / "subgoal", workers=1, obs="subgoal")
    data = load(tmp_path / "paper")
    assert data.meta["obs"] == "paper" and data.states[0].shape[1] == 31
    # the same episodes: both kinds share the tools and the flag, step by step
    other = load(tmp_path / "subgoal")
    assert np.array_equal(data.states[0][:, :6], other.states[0][:, :6])
    assert np.array_equal(data.states[0][:, -1], other.states[0][:, -1])
    cfg = TrainConfig(steps=3, checkpoint_every=3)
    train([str(tmp_path / "paper")], tmp_path / "m", cfg, GCDTConfig(use_goals=False))
    model = load_model(tmp_path / "m")
    assert model.cfg.obs == "paper" and model.embed_state.in_features == 31
    with pytest.raises(InputError, match="different observations"):
        train([str(tmp_path / "paper"), str(tmp_path / "subgoal")], tmp_path / "x", cfg)
    with pytest.raises(InputError, match="reads the 'paper' observation"):
        train([str(tmp_path / "subgoal")], tmp_path / "y", cfg, init=str(tmp_path / "m"))
    # a checkpoint written before config.json named its observation read the subgoal one
    legacy = tmp_path / "legacy"
    train([str(tmp_path / "subgoal")], legacy, cfg)
    config = json.loads((legacy / "config.json").read_text())
    del config["obs"]
    (legacy / "config.json").write_text(json.dumps(config))
    assert load_model(legacy).cfg.obs == "subgoal"
