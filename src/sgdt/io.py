"""Small file helpers shared by every layer: writes that are never left half-done, room and
process checks, and a file's sha256."""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
import re
import resource
import tempfile
import threading
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from sgdt.data import cache_dir
from sgdt.errors import ResourceError


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to a temporary file beside ``path``, fsync it, then rename over ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; give the file normal permissions
        os.replace(tmp, path)
    except BaseException as exc:
        if os.path.exists(tmp):
            os.unlink(tmp)
        if isinstance(exc, OSError) and exc.filename is None:  # say which file it was
            raise OSError(exc.errno, exc.strerror, str(path)) from None
        raise


def ensure_room(folder: str | os.PathLike, need: int, what: str = "the output") -> None:
    """Refuse (ResourceError, exit 6) before writing ``need`` bytes into ``folder`` if the
    file system has less free space, or this process may not write a file that large: some
    writers (HDF5 through h5py) crash outright when a disk fills under them."""
    st = os.statvfs(folder)
    free = st.f_bavail * st.f_frsize
    limit = resource.getrlimit(resource.RLIMIT_FSIZE)[0]
    if limit != resource.RLIM_INFINITY and limit < need:
        raise ResourceError(f"{what} needs about {need / 2**20:.1f} MB but this process may "
                            f"write files of at most {limit / 2**20:.1f} MB (file too large)",
                            source=str(folder))
    if free < need:
        raise ResourceError(f"no space left for {what}: it needs about {need / 2**20:.1f} MB "
                            f"and the device has {free / 2**20:.1f} MB free",
                            source=str(folder))


def temp_beside(path: str | os.PathLike, tag: str = "") -> Path:
    """A temporary name beside ``path`` that no other process or thread uses, for writers
    that need a path of their own (llama.cpp, gguf, safetensors); rename it over ``path``."""
    path = Path(path)
    return path.with_name(f".{path.name}{tag}.{os.getpid()}.{threading.get_ident()}.tmp")


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """``text`` as UTF-8, written as :func:`atomic_write_bytes` does."""
    atomic_write_bytes(path, text.encode("utf-8"))


def write_report_files(out_dir: str | os.PathLike, stem: str, report: dict, markdown: str
                       ) -> tuple[Path, Path]:
    """``stem.json`` (the report) and ``stem.md`` (its table) in ``out_dir``, atomically."""
    js, md = Path(out_dir) / f"{stem}.json", Path(out_dir) / f"{stem}.md"
    atomic_write_text(js, json.dumps(report, indent=2) + "\n")
    atomic_write_text(md, markdown)
    return js, md


def pid_alive(pid: str | int) -> bool:
    """Whether a process with this id runs (a staging folder named by it is still in use)."""
    try:
        os.kill(int(pid), 0)
    except (ValueError, ProcessLookupError):
        return False
    except PermissionError:
        return True
    return True


@contextmanager
def exclusive(folder: str | os.PathLike, what: str) -> Iterator[None]:
    """Hold ``folder``'s lock file for the block, or refuse at once (ResourceError naming the
    process that holds it) when another process is writing there. The lock is the kernel's
    (flock), so it ends with its process, however that ends; the file goes when the block does."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / ".sgdt.lock"
    while True:
        handle = open(path, "a+")
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.seek(0)
            holder = handle.read().strip() or "another process"
            handle.close()
            raise ResourceError(f"{holder} is writing {what} here; wait for it or choose "
                                "another folder", source=str(folder)) from None
        try:  # locked; but a holder that was just finishing may have removed this very file
            if os.fstat(handle.fileno()).st_ino == os.stat(path).st_ino:
                break
        except FileNotFoundError:
            pass
        handle.close()
    try:
        handle.seek(0)
        handle.truncate()
        handle.write(f"sgdt (pid {os.getpid()})")
        handle.flush()
        yield
    finally:
        try:
            os.unlink(path)  # while still holding it, so no one else holds this file
        except OSError:
            pass
        handle.close()


def sha256_file(path: str | os.PathLike, *, remember: bool = False) -> str:
    """The sha256 of a file's bytes (hex), read in 1 MB blocks. With ``remember``, the digest is
    kept in sgdt's cache under the file's resolved path, size and mtime, so a large model is
    hashed once; a file that changes gets a new key and is hashed again."""
    path = Path(path)
    if not remember:
        digest = hashlib.sha256()
        with path.open("rb") as handle:
            for block in iter(lambda: handle.read(1 << 20), b""):
                digest.update(block)
        return digest.hexdigest()
    path = path.resolve()
    st = path.stat()
    key = hashlib.sha256(f"{path} {st.st_size} {st.st_mtime_ns}".encode()).hexdigest()[:24]
    memo = cache_dir() / "sha256" / key
    try:
        value = memo.read_text().strip()
        if re.fullmatch(r"[0-9a-f]{64}", value):
            return value
    except OSError:
        pass
    value = sha256_file(path)
    try:
        atomic_write_text(memo, value + "\n")
    except OSError:
        pass
    return value
