"""Atomic writes: a failure at any point leaves the old file whole and no temporary behind."""

from __future__ import annotations

import os

import pytest

from sgdt.io import atomic_write_bytes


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
