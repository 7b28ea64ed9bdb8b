"""A dataset cannot be wrong silently: loading recomputes its content hashes from the arrays
read, and two collections into one folder do not interleave."""

from __future__ import annotations

import fcntl
import json

import h5py
import numpy as np
import pytest

from sgdt.errors import ResourceError
from sgdt.gcdt.dataset import META, collect, load

pytestmark = [pytest.mark.sim]


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("data")
    collect("sandwich", 5, 2, 7, 0.005, out, workers=1)
    return out


def _copy(src, dst):
    import shutil

    shutil.copytree(src, dst)
    return dst


def _flip(folder, key):
    """Change one stored value of the first episode in the HDF5 file, in place."""
    (path,) = folder.rglob("*.hdf5")
    with h5py.File(path, "r+") as f:
        group = f[sorted(f.keys(), key=lambda k: int(k.split("_")[-1]))[0]]
        data = group[key] if key in group else group["infos"][key]
        values = data[...]
        values.flat[3] = values.flat[3] + 1
        data[...] = values


def test_a_dataset_loads_with_the_hashes_it_was_written_with(dataset):
    meta = json.loads((dataset / META).read_text())
    assert {"sha256", "arrays_sha256"} <= set(meta)
    data = load(dataset)
    assert len(data.states) == meta["kept"] and data.meta["sha256"] == meta["sha256"]


@pytest.mark.parametrize("key", ["observations", "actions", "rewards", "d", "subgoal"])
def test_a_value_changed_in_the_hdf5_file_does_not_load(dataset, tmp_path, key):
    copy = _copy(dataset, tmp_path / "copy")
    _flip(copy, key)
    with pytest.raises(ResourceError, match="changed or damaged"):
        load(copy)


def test_a_second_collection_into_the_same_folder_is_refused_while_the_first_runs(tmp_path):
    out = tmp_path / "data"
    out.mkdir()
    with open(out / ".sgdt.lock", "a+") as held:  # what a running collection holds
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        held.write("sgdt (pid 12345)")
        held.flush()
        with pytest.raises(ResourceError, match=r"pid 12345\) is writing a dataset here"):
            collect("sandwich", 5, 1, 0, 0.005, out, workers=1)
    assert not (out / META).exists() and not list(out.rglob("*.hdf5"))
    collect("sandwich", 5, 1, 0, 0.005, out, workers=1)  # the lock ended with its holder
    assert load(out).meta["kept"] == 1 and not (out / ".sgdt.lock").exists()


def test_the_content_hash_is_the_one_reproduce_keys_on():
    # the committed runs key their jobs on this hash: its definition must not drift
    from sgdt.gcdt.dataset import content_sha256

    ep = {"observations": np.zeros((3, 2), np.float32), "actions": np.ones((2, 2), np.float32),
          "goals": np.full((2, 2), 0.5, np.float32)}
    import hashlib

    expected = hashlib.sha256(ep["observations"].tobytes() + ep["actions"].tobytes()
                              + ep["goals"].tobytes()).hexdigest()
    assert content_sha256([ep]) == expected
