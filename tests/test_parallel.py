"""The job backends: one process, local processes and Ray give the same results, job by job;
a Ray worker killed mid-run is replaced and its job rerun; a `ray start` cluster is reachable
through --address."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from sgdt.errors import SgdtError
from sgdt.parallel import Backend, Folder, run_jobs
from conftest import run_sgdt

pytestmark = pytest.mark.xdist_group("ray")  # one local Ray for the module


def _square_plus(shared, job):
    return job * job + shared, os.getpid()


def test_jobs_come_back_in_order_from_this_process_and_a_pool():
    alone = run_jobs(_square_plus, range(7), 3, Backend())
    pooled = run_jobs(_square_plus, range(7), 3, Backend(workers=2))
    assert [r for r, _ in alone] == [k * k + 3 for k in range(7)]
    assert [r for r, _ in pooled] == [r for r, _ in alone]
    assert {pid for _, pid in alone} == {os.getpid()}
    assert os.getpid() not in {pid for _, pid in pooled}


@pytest.mark.parametrize("kwargs, message", [
    (dict(kind="slurm"), "unknown backend"), (dict(address="127.0.0.1:1"), "--address needs"),
    (dict(workers=0), "at least 1")])
def test_bad_backend_options_are_refused(kwargs, message):
    with pytest.raises(SgdtError, match=message):
        Backend(**kwargs)


def test_folder_travels_as_bytes(tmp_path, monkeypatch):
    monkeypatch.setenv("SGDT_CACHE", str(tmp_path / "cache"))
    src = tmp_path / "ck"
    src.mkdir()
    (src / "config.json").write_text('{"a": 1}')
    (src / "model.safetensors").write_bytes(bytes(range(256)) * 10)
    shipped = Folder.of(src, with_files=True)
    by_path = Folder.of(src, with_files=False)
    assert by_path.local() == src and by_path.sha256 == shipped.sha256
    shutil.rmtree(src)  # the worker's node does not have the original
    copy = shipped.local()
    assert copy != src and (copy / "model.safetensors").read_bytes() == bytes(range(256)) * 10
    (tmp_path / "ck").mkdir()
    (tmp_path / "ck" / "config.json").write_text('{"a": 2}')
    assert Folder.of(tmp_path / "ck", with_files=True).sha256 != shipped.sha256


def test_a_dead_pool_worker_is_a_clear_error():
    with pytest.raises(SgdtError, match="worker process died"):
        run_jobs(_die, [1, 2], None, Backend(workers=2))


def _die(shared, job):
    os.kill(os.getpid(), signal.SIGKILL)


def test_pool_workers_end_when_their_parent_is_terminated(tmp_path):
    """A command terminated by SIGTERM (no cleanup runs) takes its pool workers with it: each
    worker notices its parent is gone and ends, instead of idling on with its model."""
    from sgdt.io import pid_alive

    (tmp_path / "jobs.py").write_text(  # the job, importable by the spawned workers
        "import os, time\n"
        "from pathlib import Path\n\n"
        "def write_pid_and_wait(folder, job):\n"
        "    (Path(folder) / f'worker-{os.getpid()}').write_text('')\n"
        "    time.sleep(300)\n")
    script = tmp_path / "parent.py"
    script.write_text(
        "from sgdt.parallel import Backend, run_jobs\n"
        "from jobs import write_pid_and_wait\n"
        "if __name__ == '__main__':  # spawned workers import this file again\n"
        f"    run_jobs(write_pid_and_wait, [0, 1], {str(tmp_path)!r}, Backend(workers=2))\n")
    parent = subprocess.Popen([sys.executable, str(script)], cwd=str(tmp_path))
    pids: list[int] = []
    try:
        deadline = time.monotonic() + 120
        while len(list(tmp_path.glob("worker-*"))) < 2:
            assert parent.poll() is None and time.monotonic() < deadline, "no workers started"
            time.sleep(0.2)
        pids = [int(f.name.split("-")[1]) for f in tmp_path.glob("worker-*")]
        parent.send_signal(signal.SIGTERM)
        parent.wait(timeout=30)

        def alive(pid: int) -> bool:
            if not pid_alive(pid):
                return False
            with open(f"/proc/{pid}/stat") as stat:  # a zombie has ended
                return stat.read().split(")")[-1].split()[0] != "Z"

        deadline = time.monotonic() + 15
        while any(alive(p) for p in pids) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not [p for p in pids if alive(p)], "pool workers outlived their parent"
    finally:
        if parent.poll() is None:
            parent.kill()
        for pid in pids:  # none should be left; if the test failed, do not leave them
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


# ---- real Ray ----------------------------------------------------------------------------

@pytest.fixture(scope="module")
def local_ray():
    import ray

    from sgdt.parallel import ray_init

    assert ray_init(Backend(kind="ray", workers=2))
    yield ray
    ray.shutdown()


def test_local_ray_workers_run_at_the_drivers_niceness(local_ray):
    """Ray's default niceness (15) would let any busy process starve the job's workers."""
    from sgdt.parallel import ray_init

    if not local_ray.is_initialized():  # a test before shut the module's instance down
        ray_init(Backend(kind="ray", workers=2))

    @local_ray.remote
    def nice() -> int:
        return os.nice(0)

    assert local_ray.get([nice.remote() for _ in range(2)]) == [os.nice(0)] * 2


def _episodes(report):
    return [c["episodes"] for c in report["columns"]]


def _ray_task_pids() -> list[int]:
    """Ray worker processes that are running a job (Ray titles them ray::<function>)."""
    pids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                title = (entry / "cmdline").read_bytes()
            except OSError:
                continue
            if title.startswith(b"ray::_ray_call"):
                pids.append(int(entry.name))
    return pids


@pytest.mark.slow
@pytest.mark.sim
def test_evaluate_on_ray_with_a_worker_killed_equals_one_process(local_ray):
    from sgdt.eval.table2 import evaluate
    from sgdt.pipeline import default_checkpoint

    ck = [str(default_checkpoint())]
    box: dict = {}

    def run():
        box["report"] = evaluate(ck, "sandwich", 5, 6, 10020,
                                 backend=Backend(kind="ray", workers=2))

    thread = threading.Thread(target=run)
    thread.start()
    killed, deadline = None, time.time() + 120
    while killed is None and time.time() < deadline and thread.is_alive():
        pids = _ray_task_pids()
        if pids:
            time.sleep(0.5)  # let it get into the episode
            os.kill(pids[0], signal.SIGKILL)
            killed = pids[0]
        time.sleep(0.05)
    thread.join(600)
    assert killed is not None, "no Ray worker was seen running a job"
    assert not Path(f"/proc/{killed}").exists() or b"ray::" not in Path(
        f"/proc/{killed}/cmdline").read_bytes()
    # the report equals the one-process run seed for seed (a local pool's equals it too:
    # tests/test_pipeline.py::test_evaluate_in_worker_processes_matches_one_process)
    alone = evaluate(ck, "sandwich", 5, 6, 10020, backend=Backend())
    assert _episodes(box["report"]) == _episodes(alone)
    assert [e["seed"] for e in _episodes(alone)[0]] == list(range(10020, 10026))
    for key in ("success_rate", "subgoal_rate", "mean_steps"):
        assert alone["columns"][0][key] == box["report"]["columns"][0][key]


@pytest.mark.slow
@pytest.mark.llm
def test_evaluate_planner_on_ray_equals_one_process(local_ray):
    from sgdt.eval.table1 import evaluate_planner

    args = (["sandwich-5"], 2, 10030, ["free"])  # two problems: a job per Ray worker
    alone = evaluate_planner(*args, backend=Backend())
    on_ray = evaluate_planner(*args, backend=Backend(kind="ray", workers=2))
    assert [(r["problem"], r["plan"], r["source"], r["replans"]) for r in alone["runs"]] == \
           [(r["problem"], r["plan"], r["source"], r["replans"]) for r in on_ray["runs"]]
    assert len(on_ray["runs"]) == 2 and len(on_ray["rows"]) == 1


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
@pytest.mark.sim
def test_cli_reaches_a_ray_start_cluster_through_address(tmp_path, local_ray):
    from sgdt.pipeline import default_checkpoint

    local_ray.shutdown()  # the cluster below is the only Ray on the machine
    ray_exe = str(Path(sys.executable).parent / "ray")
    port = _free_port()
    # workers at the niceness of the suite (Ray's default, 15, lets the suite's other worker
    # starve them), as sgdt's own local instance runs them
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0", "RAY_worker_niceness": "0"}
    start = subprocess.run([ray_exe, "start", "--head", f"--port={port}",
                            "--node-ip-address=127.0.0.1", "--num-cpus=2",
                            "--include-dashboard=false", "--disable-usage-stats"],
                           capture_output=True, text=True, env=env, timeout=180)
    try:
        assert start.returncode == 0, start.stderr
        address = f"127.0.0.1:{port}"
        # one command through the cluster (every command's --address is the same option, and
        # evaluate on Ray equals one process: test_evaluate_on_ray_with_a_worker_killed_...)
        coll = run_sgdt("collect", "grocery", "--episodes", "2", "--seed", "5", "--backend",
                        "ray", "--address", address, "--out", str(tmp_path / "d-ray"))
        assert coll.returncode == 0, coll.stderr
    finally:
        subprocess.run([ray_exe, "stop", "--force"], capture_output=True, env=env, timeout=120)
    coll_local = run_sgdt("collect", "grocery", "--episodes", "2", "--seed", "5", "--workers",
                          "1", "--out", str(tmp_path / "d-local"))
    assert coll_local.returncode == 0, coll_local.stderr
    sha = lambda p: json.loads(p.stdout.strip().splitlines()[-1])["sha256"]  # noqa: E731
    assert sha(coll) == sha(coll_local)
    # an address nobody listens on: a clear error, no traceback
    common = ("evaluate", "sandwich", "--checkpoint", str(default_checkpoint()), "--items",
              "5", "--episodes", "2", "--seed", "10040")
    bad = run_sgdt(*common, "--backend", "ray", "--address", f"127.0.0.1:{_free_port()}",
                   "--out", str(tmp_path / "bad"), timeout=300)
    assert bad.returncode == 6 and "Traceback" not in bad.stderr  # EXIT_RESOURCE
    assert "no Ray cluster at 127.0.0.1:" in bad.stderr
