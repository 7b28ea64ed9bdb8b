"""Fault injection: long commands killed with SIGKILL halfway, and a full disk (distill-planner's
kill and resume is in tests/planner/test_distill.py). No half-written
file is ever read as complete, and a rerun (or --resume) ends where an uninterrupted run ends:
bit for bit where the run is deterministic."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = [pytest.mark.slow, pytest.mark.sim, pytest.mark.xdist_group("faults")]  # one dataset

SGDT = [sys.executable, "-m", "sgdt"]
ENV = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")


def _run(*args, check=True):
    proc = subprocess.run(SGDT + list(map(str, args)), capture_output=True, text=True, env=ENV,
                          timeout=600)
    if check:
        assert proc.returncode == 0, proc.stderr
    return proc


def _kill_when(args, ready, timeout=300) -> None:
    """Start ``sgdt args``, SIGKILL it as soon as ``ready(lines)`` holds (polled, with the
    stderr lines it has written so far: its progress); the run must not have finished by
    then."""
    import threading

    proc = subprocess.Popen(SGDT + list(map(str, args)), stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, env=ENV, text=True)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(proc.stderr), daemon=True)
    reader.start()
    start = time.monotonic()
    while not ready(lines):
        assert proc.poll() is None, f"finished before the fault: {''.join(lines)}"
        assert time.monotonic() - start < timeout
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL


def _reached(lines, text: str) -> bool:
    return any(line.startswith(text) for line in lines)


def _listing(folder: Path) -> set[str]:
    return {str(p.relative_to(folder)) for p in folder.rglob("*")}


COLLECT = ["collect", "sandwich", "--items", "5", "--episodes", "8", "--seed", "0",
           "--workers", "1"]


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    out = tmp_path_factory.mktemp("data")
    _run(*COLLECT, "--out", out)
    return out


def test_collect_killed_halfway_then_rerun_equals_an_uninterrupted_run(data, tmp_path):
    out = tmp_path / "d"
    args = COLLECT + ["--out", out]
    # halfway: four of the eight episodes done, none written yet
    _kill_when(args, lambda lines: _reached(lines, "collecting: 4/8"))
    # nothing that looks like a dataset is left behind
    assert not (out / "sgdt").exists() and not (out / "sgdt-dataset.json").exists()
    _run(*args)
    ours, straight = (json.loads((d / "sgdt-dataset.json").read_text()) for d in (out, data))
    assert ours == straight  # the content hash of every observation, action and goal included
    assert not any(p.name.startswith(".staging") for p in out.iterdir())
    from sgdt.gcdt.dataset import load

    assert load(out).steps == load(data).steps


def test_train_killed_after_a_checkpoint_resumes_to_the_same_weights(data, tmp_path):
    args = ["train", data, "--steps", "40", "--batch-size", "16", "--checkpoint-every", "10",
            "--seed", "1"]
    _run(*args, "--out", tmp_path / "straight")

    def checkpointed(lines):
        record = tmp_path / "cut" / "training.json"
        try:
            return json.loads(record.read_text())["step"] >= 10
        except (OSError, ValueError, KeyError):
            return False

    _kill_when(args + ["--out", tmp_path / "cut"], checkpointed)
    _run(*args, "--out", tmp_path / "cut", "--resume")
    for name in ("model.safetensors", "optimizer.safetensors"):
        assert (tmp_path / "cut" / name).read_bytes() == \
            (tmp_path / "straight" / name).read_bytes(), name
    cut, straight = (json.loads((tmp_path / d / "training.json").read_text())
                     for d in ("cut", "straight"))
    assert cut["losses"] == straight["losses"] and cut["step"] == 40


def test_evaluate_killed_halfway_leaves_no_report_and_a_rerun_equals_a_straight_one(tmp_path):
    from sgdt.pipeline import default_checkpoint

    args = ["evaluate", "sandwich", "--checkpoint", default_checkpoint(), "--items", "5",
            "--episodes", "4", "--seed", "10020"]
    _run(*args, "--out", tmp_path / "straight")
    out = tmp_path / "cut"
    out.mkdir()
    (out / "gcdt-sandwich-5.json").write_text('{"before": true}\n')  # an earlier report
    _kill_when(args + ["--out", out], lambda lines: _reached(lines, "evaluating: 2/4"))
    assert json.loads((out / "gcdt-sandwich-5.json").read_text()) == {"before": True}
    assert _listing(out) == {"gcdt-sandwich-5.json"}  # no temporary file left
    _run(*args, "--out", out)

    def episodes(d):
        return json.loads((d / "gcdt-sandwich-5.json").read_text())["columns"][0]["episodes"]

    assert episodes(out) == episodes(tmp_path / "straight")


@pytest.fixture
def small_disk(tmp_path):
    """A 2 MB tmpfs, or (where mounting is not allowed) a 2 MB limit on the size of any file
    the child writes; either way a write runs out of room."""
    mnt = tmp_path / "disk"
    mnt.mkdir()
    ok = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(mnt)],
                        capture_output=True).returncode == 0
    yield mnt, ok
    if ok:
        subprocess.run(["umount", str(mnt)], check=False)


def test_a_full_disk_gives_a_clear_error_and_keeps_what_was_there(small_disk):
    mnt, mounted = small_disk
    (mnt / "keep.txt").write_text("earlier results\n")
    earlier = mnt / "sgdt-dataset.json"
    earlier.write_text('{"earlier": true}\n')
    args = ["collect", "sandwich", "--items", "5", "--episodes", "8", "--seed", "0", "--out",
            mnt, "--workers", "1"]
    if mounted:
        with open(mnt / "filler", "wb") as f:  # leave about 64 kB free
            free = os.statvfs(mnt).f_bavail * os.statvfs(mnt).f_frsize
            f.write(b"\0" * max(0, free - 64 * 1024))
        proc = _run(*args, check=False)
    else:
        import resource

        def limit():
            signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
            resource.setrlimit(resource.RLIMIT_FSIZE, (64 * 1024, 64 * 1024))

        proc = subprocess.run(SGDT + list(map(str, args)), capture_output=True, text=True,
                              env=ENV, preexec_fn=limit, timeout=600)
    assert proc.returncode == 6, proc.stderr
    assert "no space left" in proc.stderr or "file too large" in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr and str(mnt) in proc.stderr
    assert (mnt / "keep.txt").read_text() == "earlier results\n"
    assert json.loads(earlier.read_text()) == {"earlier": True}
    assert not (mnt / "sgdt").exists()
    assert not [p for p in mnt.iterdir() if p.name.startswith(".")]  # no staging, no temp


def test_a_report_write_that_runs_out_of_room_keeps_the_earlier_report(small_disk):
    """The disk fills in the middle of the atomic write itself (not at a pre-check): the
    temporary file goes, the earlier report stays, and the error names the file."""
    from sgdt.pipeline import default_checkpoint

    mnt, mounted = small_disk
    earlier = mnt / "gcdt-sandwich-5.json"
    earlier.write_text('{"earlier": true}\n')
    args = ["evaluate", "sandwich", "--checkpoint", default_checkpoint(), "--items", "5",
            "--episodes", "1", "--seed", "10020", "--out", mnt]
    if mounted:
        with open(mnt / "filler", "wb", buffering=0) as f:  # every free block taken
            try:
                while True:
                    f.write(b"\0" * 4096)
            except OSError:
                pass
        proc = _run(*args, check=False)
    else:
        import resource

        def limit():
            signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
            resource.setrlimit(resource.RLIMIT_FSIZE, (200, 200))

        proc = subprocess.run(SGDT + list(map(str, args)), capture_output=True, text=True,
                              env=ENV, preexec_fn=limit, timeout=600)
    assert proc.returncode == 6, proc.stderr
    assert "Traceback" not in proc.stderr and "gcdt-sandwich-5.json" in proc.stderr, proc.stderr
    assert "nothing half-written was kept" in proc.stderr
    assert json.loads(earlier.read_text()) == {"earlier": True}
    assert not [p for p in mnt.iterdir() if p.name.startswith(".")]
