"""The GCDT's training data: the per-subgoal training reward, and datasets that are corrupted,
mismatched or of the wrong shapes refused with a message naming them (exit 6 from the CLI)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sgdt.errors import ResourceError
from sgdt.gcdt.dataset import segment_rewards


def test_training_reward_sums_to_one_per_subgoal_and_favours_closeness():
    d = np.array([0.9, 0.5, 0.1, 0.8, 0.2], np.float32)
    sub = np.array([0, 0, 0, 1, 1])
    r = segment_rewards(d, sub)
    assert np.isclose(r[:3].sum(), 1) and np.isclose(r[3:].sum(), 1)
    assert r[2] > r[1] > r[0] and r[4] > r[3]
    assert np.allclose(r[:3], np.exp(-d[:3]) / np.exp(-d[:3]).sum())
    # a subgoal never completed earns nothing: the return counts completed subgoals
    cut = segment_rewards(d, sub, completed=1)
    assert np.allclose(cut[:3], r[:3]) and not cut[3:].any()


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


# Perturbations so large that the expert runs out of its h·L steps on some seeds: at these,
# of seeds 2 and 3 the first is cut short after 8 of its 10 subgoals, the second finishes.
MIXED = {"noise": 0.06, "detour": 1.0, "hesitate": 0.6, "miss": 1.0}


@pytest.mark.sim
def test_keep_failed_keeps_a_truncated_episode_with_less_return(tmp_path):
    """With keep_failed the episode that ran out of steps is in the dataset, flagged (its last
    step a truncation, not a termination; the metadata counts it), and its return (the
    return-to-go at its first step) is below the finished episode's, which is L = 10."""
    import minari

    from sgdt.gcdt.dataset import collect, load, minari_root

    root = tmp_path / "mixed"
    meta = collect("sandwich", 5, 2, 2, out=root, workers=1, keep_failed=True, **MIXED)
    assert meta["recorded"] == meta["kept"] == 2 and meta["keep_failed"]
    assert meta["kept_failed"] == 1 and meta["episode_finished"] == [False, True]
    failed, finished = meta["episode_returns"]
    assert finished == pytest.approx(10.0) and failed < finished - 0.5
    assert failed == pytest.approx(round(failed), abs=1e-3)  # its completed subgoals
    assert not meta["episode_success"][0]
    data = load(root)
    assert len(data.rtg) == 2 and data.steps == meta["steps"]
    assert [float(r[0]) for r in data.rtg] == pytest.approx(meta["episode_returns"], abs=1e-3)
    assert len(data.actions[0]) == 200  # cut short at h·L = 20 x 10 steps
    with minari_root(root):
        first, second = minari.load_dataset(meta["dataset_id"]).iterate_episodes()
    assert first.truncations[-1] and not first.terminations.any()
    assert second.terminations[-1] and not second.truncations.any()
