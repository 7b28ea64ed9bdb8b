"""Atomic writes: a failure at any point leaves the old file whole and no temporary behind; a
file's sha256, hashed afresh or remembered until the file changes."""

from __future__ import annotations

import hashlib
import os

import pytest

from sgdt.io import atomic_write_bytes, sha256_file


@pytest.mark.parametrize("fail_at", ["fsync", "replace"])
def test_a_failed_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path, monkeypatch,
                                                                   fail_at):
    target = tmp_path / "report.json"
    target.write_bytes(b"old and complete")

    def boom(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, fail_at, boom)
    with pytest.raises(OSError, match="No space left"):
        atomic_write_bytes(target, b"new" * 1000)
    monkeypatch.undo()
    assert target.read_bytes() == b"old and complete"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report.json"]


def test_a_write_creates_folders_and_keeps_normal_permissions(tmp_path):
    target = tmp_path / "a" / "b" / "f.txt"
    atomic_write_bytes(target, b"x")
    assert target.read_bytes() == b"x"
    umask = os.umask(0)
    os.umask(umask)
    assert target.stat().st_mode & 0o777 == 0o666 & ~umask


def test_sha256_file_is_the_digest_of_the_bytes_and_remembers_until_the_file_changes(
        tmp_path, monkeypatch):
    monkeypatch.setenv("SGDT_CACHE", str(tmp_path / "cache"))
    target = tmp_path / "model.gguf"
    data = os.urandom(3 << 20) + b"tail"  # more than one 1 MB block, not a whole number of them
    target.write_bytes(data)
    want = hashlib.sha256(data).hexdigest()
    assert sha256_file(target) == want
    assert not (tmp_path / "cache").exists()  # hashed afresh: nothing remembered
    assert sha256_file(target, remember=True) == want
    (memo,) = (tmp_path / "cache" / "sha256").iterdir()
    memo.write_text("f" * 64 + "\n")  # the remembered value is what a second call returns
    assert sha256_file(target, remember=True) == "f" * 64
    memo.write_text("torn")  # a damaged memo is not believed
    assert sha256_file(target, remember=True) == want
    target.write_bytes(b"other")  # another size and mtime: another key, hashed again
    assert sha256_file(target, remember=True) == hashlib.sha256(b"other").hexdigest()
