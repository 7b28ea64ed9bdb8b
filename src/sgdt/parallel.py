"""Where a command's independent jobs run: this process, local worker processes, or Ray.

A job is a module-level function ``fn(shared, job)`` and its argument. ``shared`` (settings and
the :class:`Folder` of a checkpoint or an adapter) reaches each worker once: through the
initializer of a local pool, or through Ray's object store. Every job runs with one torch and
one OpenMP thread whatever the backend, and results come back in job order, so a report is the
same, episode by episode, from one process, from ``--workers N`` and from a Ray cluster.

Ray is imported only when the Ray backend is used: ``sgdt --help`` and ``sgdt validate`` do not
pay for it.
"""

from __future__ import annotations

import hashlib
import logging
import multiprocessing
import os
import socket
import sys
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Optional, Sequence

from sgdt.data import cache_dir
from sgdt.errors import ResourceError, SgdtError
from sgdt.io import atomic_write_bytes

BACKENDS = ("local", "ray")
# Set in every worker before torch or llama.cpp start their thread pools.
ONE_THREAD = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
Job = Callable[[Any, Any], Any]


@dataclass(frozen=True)
class Backend:
    """How to run a command's jobs (the ``--backend``, ``--workers`` and ``--address`` options)."""

    kind: str = "local"
    """local: this process (workers 1) or a pool of local processes; ray: one Ray task per job."""
    workers: int = 1
    """Local: processes (1: this process). Ray without an address: the CPUs of the local Ray
    instance it starts. Ignored with an address (the cluster's CPUs count)."""
    address: Optional[str] = None
    """Ray: an existing cluster (``HOST:PORT`` of ``ray start --head``, or ``auto``); without it
    a local Ray instance is started for the command and stopped after it."""
    retries: int = 3
    """Ray: how often a job is run again when its worker process dies."""

    def __post_init__(self) -> None:
        if self.kind not in BACKENDS:
            raise SgdtError(f"unknown backend {self.kind!r}; choose from {', '.join(BACKENDS)}")
        if self.address and self.kind != "ray":
            raise SgdtError("--address needs --backend ray")
        if self.workers < 1:
            raise SgdtError("--workers must be at least 1")

    @property
    def parallel(self) -> bool:
        return self.kind == "ray" or self.workers > 1


@dataclass(frozen=True)
class Folder:
    """A small folder (a checkpoint, an adapter) that travels with the jobs: as a path to a
    local pool, as bytes through Ray's object store, so no node needs a shared filesystem."""

    path: str
    sha256: str
    files: Optional[dict] = None  # name -> bytes; None: read ``path`` where the job runs

    @classmethod
    def of(cls, path: str | os.PathLike, with_files: bool) -> "Folder":
        root = Path(path)
        names = sorted(p.name for p in root.iterdir() if p.is_file()) if root.is_dir() else []
        digest, files = hashlib.sha256(), {}
        for name in names:
            data = (root / name).read_bytes()
            digest.update(name.encode() + b"\0" + hashlib.sha256(data).digest())
            files[name] = data
        return cls(str(path), digest.hexdigest(), files if with_files else None)

    def local(self) -> Path:
        """A path to the folder on this node: the original, or a copy written from the bytes
        into the cache (once per node and content)."""
        if self.files is None:
            return Path(self.path)

        target = cache_dir() / "jobs" / self.sha256[:16]
        for name, data in self.files.items():
            if not (target / name).is_file():
                atomic_write_bytes(target / name, data)
        return target


def run_jobs(fn: Job, jobs: Sequence, shared: Any = None, backend: Backend = Backend(),
             progress: Optional[Callable[[], None]] = None) -> list:
    """``[fn(shared, job) for job in jobs]`` on ``backend``, in job order."""
    if backend.kind == "ray":
        return _ray_map(fn, list(jobs), shared, backend, progress)
    if backend.workers <= 1:
        out = []
        with one_thread():
            for job in jobs:
                out.append(fn(shared, job))
                if progress:
                    progress()
        return out
    return _pool_map(fn, list(jobs), shared, backend.workers, progress)


class one_thread:
    """torch at one thread for the block (restored after), as in every worker. Only the
    thread count of an imported torch is touched: the caller's environment stays as it was
    (the callers import torch before their jobs run)."""

    def __enter__(self):
        torch = sys.modules.get("torch")
        self.before = torch.get_num_threads() if torch else None
        _torch_one_thread()
        return self

    def __exit__(self, *exc) -> None:
        if self.before:
            sys.modules["torch"].set_num_threads(self.before)


# ---- local processes ---------------------------------------------------------------------

_shared: dict = {}


def _pool_start(shared: Any) -> None:
    os.environ.update(ONE_THREAD)
    _shared["value"] = shared
    _exit_with_parent(os.getppid())


def _exit_with_parent(parent: int, every: float = 1.0) -> None:
    """A pool worker ends itself once the process that started it is gone: killed or
    terminated (SIGTERM runs no cleanup), it would otherwise leave its workers running,
    each holding its model and scene, with no one to take their results."""
    import threading
    import time

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(every)
        os._exit(1)

    threading.Thread(target=watch, name="sgdt-parent-watch", daemon=True).start()


def _pool_call(item: tuple) -> Any:
    fn, job = item
    _torch_one_thread()
    return fn(_shared.get("value"), job)


def _torch_one_thread() -> None:
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)


def _pool_map(fn: Job, jobs: list, shared: Any, workers: int, progress) -> list:
    # spawn, not fork: a forked child of a process whose OpenMP pool has run can hang
    try:
        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"),
                                 initializer=_pool_start, initargs=(shared,)) as pool:
            out = []
            for result in pool.map(_pool_call, [(fn, job) for job in jobs]):
                out.append(result)
                if progress:
                    progress()
            return out
    except BrokenProcessPool:
        raise SgdtError("a worker process died (killed, or out of memory); rerun, or use "
                        "--backend ray, which runs a dead worker's job again") from None


# ---- Ray ---------------------------------------------------------------------------------

def _ray_call(fn: Job, shared: Any, job: Any) -> Any:
    _torch_one_thread()
    return fn(shared, job)


def ray_init(backend: Backend) -> bool:
    """Connect to ``backend.address`` or start a local Ray instance with ``backend.workers``
    CPUs; True when this call started it (the caller shuts it down)."""
    try:
        import ray
    except ImportError:
        raise ResourceError("--backend ray needs the ray package "
                            "(pip install 'ray>=2.40')") from None
    if ray.is_initialized():
        return False
    kwargs = dict(runtime_env={"env_vars": dict(ONE_THREAD)}, log_to_driver=False,
                  logging_level=logging.ERROR, include_dashboard=False)
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    if backend.address and backend.address != "auto":
        _check_listening(backend.address)
    try:
        if backend.address:
            kwargs.pop("include_dashboard")
            ray.init(address=backend.address, **kwargs)
        else:
            # the local instance's workers are the job, at the niceness of the command that
            # started them: Ray's default (15) lets any other busy process on the machine
            # starve them (the test suite's other worker made its Ray tests 10 times slower);
            # a cluster of `ray start` keeps its own setting.
            # "local": a new instance even when `ray start` left a cluster on this machine
            ray.init(address="local", num_cpus=backend.workers,
                     _system_config={"worker_niceness": 0}, **kwargs)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        where = backend.address or "a local instance"
        raise ResourceError(f"cannot start or reach Ray ({where}): {str(exc).splitlines()[0]}") \
            from None
    return True


def _check_listening(address: str, timeout: float = 5.0) -> None:
    """Fail fast when nothing listens at ``HOST:PORT`` (Ray itself waits minutes)."""

    host, _, port = address.removeprefix("ray://").rpartition(":")
    if not host or not port.isdigit():
        raise SgdtError(f"--address {address!r} is not HOST:PORT")
    try:
        socket.create_connection((host, int(port)), timeout=timeout).close()
    except OSError as exc:
        raise ResourceError(f"no Ray cluster at {address} ({exc.strerror or exc}); start one with "
                        f"'ray start --head --port {port}' or check the address") from None


def _ray_map(fn: Job, jobs: list, shared: Any, backend: Backend, progress) -> list:
    import ray
    from ray.exceptions import RayTaskError, WorkerCrashedError

    started = ray_init(backend)
    try:
        remote = ray.remote(num_cpus=1, max_retries=backend.retries)(_ray_call)
        ref = ray.put(shared)  # sent to each node once, not with every job
        pending = {remote.remote(fn, ref, job): k for k, job in enumerate(jobs)}
        out: list = [None] * len(jobs)
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for r in done:
                k = pending.pop(r)
                try:
                    out[k] = ray.get(r)
                except RayTaskError as exc:
                    cause = getattr(exc, "cause", None)
                    if isinstance(cause, SgdtError):
                        raise cause from None
                    raise SgdtError(f"job {k} failed on a Ray worker: {cause or exc}") from None
                except WorkerCrashedError:
                    raise SgdtError(f"job {k}: its Ray worker died {backend.retries + 1} times"
                                    ) from None
                if progress:
                    progress()
        return out
    finally:
        if started:
            ray.shutdown()
