"""Parts of the GCDT pipeline: rewards, data, model, training, checkpoints."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
import torch

from sgdt.gcdt.dataset import segment_rewards
from sgdt.errors import ResourceError
from sgdt.gcdt.model import GCDT, GCDTConfig
from sgdt.gcdt.rollout import InferenceReward


def test_training_reward_sums_to_one_per_subgoal_and_favours_closeness():
    d = np.array([0.9, 0.5, 0.1, 0.8, 0.2], np.float32)
    sub = np.array([0, 0, 0, 1, 1])
    r = segment_rewards(d, sub)
    assert np.isclose(r[:3].sum(), 1) and np.isclose(r[3:].sum(), 1)
    assert r[2] > r[1] > r[0] and r[4] > r[3]
    assert np.allclose(r[:3], np.exp(-d[:3]) / np.exp(-d[:3]).sum())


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


def test_causal_mask_hides_the_current_action():
    torch.manual_seed(0)
    model = GCDT(GCDTConfig(context=4, n_embd=32, n_layer=1, n_head=2, dropout=0.0)).eval()
    B, K = 2, 4
    args = [torch.randn(B, K, 1), torch.randn(B, K, model.cfg.state_dim), torch.randn(B, K, 6)]
    actions = torch.randn(B, K, 6)
    t = torch.arange(K).repeat(B, 1)
    p1, _ = model(*args, actions, t)
    changed = actions.clone()
    changed[:, -1] += 10  # the action being predicted must not leak into its prediction
    p2, _ = model(*args, changed, t)
    assert torch.allclose(p1[:, -1], p2[:, -1], atol=1e-6)
    assert not torch.allclose(p1[:, -1], model(*args, actions * 0, t)[0][:, -1])
    ablation = GCDT(GCDTConfig(context=4, n_embd=32, n_layer=1, n_head=2, use_goals=False))
    assert ablation.tokens_per_step() == 3 and model.tokens_per_step() == 4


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


@pytest.fixture(scope="module")
def one_episode(tmp_path_factory):
    from sgdt.gcdt.dataset import collect

    root = tmp_path_factory.mktemp("data") / "d"
    meta = collect("sandwich", 5, 1, 3, 0.0, root, workers=1)
    return root, meta


def _copy(src, dst):
    import shutil

    shutil.copytree(src, dst)
    return dst


@pytest.mark.sim
def test_corrupted_or_mismatched_datasets_are_named(one_episode, tmp_path):
    from sgdt.gcdt.dataset import load

    root, meta = one_episode
    assert load(root).steps == meta["steps"]
    bad = _copy(root, tmp_path / "truncated")
    hdf5 = bad / "sgdt" / "sandwich-5-v0" / "data" / "main_data.hdf5"
    hdf5.write_bytes(hdf5.read_bytes()[:500])
    with pytest.raises(ResourceError, match="cannot read the Minari dataset") as err:
        load(bad)
    assert str(bad) in str(err.value)
    bad = _copy(root, tmp_path / "badjson")
    (bad / "sgdt-dataset.json").write_text("{not json")
    with pytest.raises(ResourceError, match="corrupted sgdt-dataset.json"):
        load(bad)
    bad = _copy(root, tmp_path / "swapped")  # the side file of another dataset
    other = json.loads((bad / "sgdt-dataset.json").read_text())
    other["sha256"] = "0" * 64
    (bad / "sgdt-dataset.json").write_text(json.dumps(other))
    with pytest.raises(ResourceError, match="hashes differ"):
        load(bad)
    bad = _copy(root, tmp_path / "foreign")  # a Minari dataset that sgdt did not write
    minari_meta = bad / "sgdt" / "sandwich-5-v0" / "data" / "metadata.json"
    stripped = json.loads(minari_meta.read_text())
    del stripped["sgdt"]
    minari_meta.write_text(json.dumps(stripped))
    with pytest.raises(ResourceError, match="carries no sgdt metadata"):
        load(bad)


@pytest.mark.sim
@pytest.mark.filterwarnings("ignore::UserWarning")  # Minari's nags about optional fields
def test_dataset_with_wrong_shapes_is_refused(one_episode, tmp_path, monkeypatch):
    import minari
    from gymnasium import spaces
    from minari.data_collector import EpisodeBuffer

    from sgdt.gcdt.dataset import load

    _, meta = one_episode
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    obs = np.zeros((4, 12), np.float32)  # one number short of a state
    buf = EpisodeBuffer(id=0, seed=0, observations=list(obs), actions=list(np.zeros((3, 6),
                        np.float32)), rewards=[0.0] * 3, terminations=[False, False, True],
                        truncations=[False] * 3, infos={"g": np.zeros((3, 6), np.float32)})
    ds = minari.create_dataset_from_buffers(
        meta["dataset_id"], [buf], observation_space=spaces.Box(-2, 2, (12,), np.float32),
        action_space=spaces.Box(-2, 2, (6,), np.float32))
    ds.storage.update_metadata({"sgdt": meta})
    (tmp_path / "sgdt-dataset.json").write_text(json.dumps(meta))
    with pytest.raises(ResourceError, match=r"unexpected shapes obs \(4, 12\)"):
        load(tmp_path)


@pytest.mark.sim
def test_cli_train_on_a_broken_dataset_exits_6(one_episode, tmp_path):
    from conftest import run_sgdt

    root, _ = one_episode
    bad = _copy(root, tmp_path / "truncated")
    hdf5 = bad / "sgdt" / "sandwich-5-v0" / "data" / "main_data.hdf5"
    hdf5.write_bytes(b"")
    proc = run_sgdt("train", str(bad), "--out", str(tmp_path / "ck"), "--steps", "2")
    assert proc.returncode == 6 and "cannot read the Minari dataset" in proc.stderr
    assert not (tmp_path / "ck" / "model.safetensors").exists()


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
