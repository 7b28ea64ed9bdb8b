"""Does this process's llama.cpp library run on this machine? Ask a child first.

A llama.cpp built for instructions that the machine advertises but does not run (AMX inside a VM
that leaves the tile state off) dies with SIGILL at its first matrix product, taking the whole
process with it: no message, no exit code of ours. So before the first use of llama.cpp in a
process, a child process loads the model and generates a few tokens. If the child dies by a
signal, the parent raises a ResourceError (exit 6) that names the signal, the library and the
command that rebuilds it. A passing verdict is cached per library build (the shared libraries'
names, sizes and mtimes), so the probe costs about a second once.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

from sgdt.data import cache_dir
from sgdt.errors import ResourceError
from sgdt.io import atomic_write_text

REBUILD = ".venv/bin/python scripts/build_llama.py --force  (from the sgdt checkout)"
SKIP_ENV = "SGDT_SKIP_LLAMA_PROBE"
_CHILD = """
import sys
from llama_cpp import Llama
llm = Llama(model_path=sys.argv[1], n_ctx=256, n_threads=int(sys.argv[2]), verbose=False)
llm.create_completion("(define (problem p)", max_tokens=4, temperature=0.0)
"""
_checked: set[str] = set()
_lock = threading.Lock()


def library_dir() -> Path | None:
    """The folder of llama-cpp-python's shared libraries, found without importing it."""
    spec = importlib.util.find_spec("llama_cpp")
    if spec is None or not spec.submodule_search_locations:
        return None
    return Path(list(spec.submodule_search_locations)[0])


def build_key(folder: Path) -> str:
    """A fingerprint of the library build: every shared object's name, size and mtime."""
    parts = []
    for lib in sorted(folder.rglob("*.so*")) + sorted(folder.rglob("*.dylib")):
        st = lib.stat()
        parts.append(f"{lib.relative_to(folder)} {st.st_size} {st.st_mtime_ns}")
    parts.append(sys.executable)
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()[:20]


def _crashing_library(folder: Path) -> Path:
    for name in ("libggml-cpu.so", "libggml.so", "libllama.so"):
        found = sorted(folder.rglob(name))
        if found:
            return found[0]
    return folder


def ensure_llama_runs(model_path: Path, n_threads: int | None = None,
                      timeout: float = 120.0) -> None:
    """Raise ResourceError if llama.cpp dies by a signal in a child; cheap once it passed."""
    if os.environ.get(SKIP_ENV):
        return
    folder = library_dir()
    if folder is None:
        return  # not installed: LLM() reports that itself
    key = build_key(folder)
    with _lock:
        if key in _checked:
            return
        stamp = cache_dir() / "probe" / f"llama-{key}.json"
        if stamp.is_file():
            _checked.add(key)
            return
        threads = str(n_threads or min(os.cpu_count() or 1, 2))
        try:
            proc = subprocess.run([sys.executable, "-c", _CHILD, str(model_path), threads],
                                  capture_output=True, text=True, timeout=timeout,
                                  env=dict(os.environ, PYTHONFAULTHANDLER=""))
        except subprocess.TimeoutExpired:
            raise ResourceError(f"llama.cpp did not generate 4 tokens within {timeout:.0f} s in a "
                                f"probe process ({folder}); rebuild it with: {REBUILD}") from None
        if proc.returncode < 0:
            sig = -proc.returncode
            try:
                name = signal.Signals(sig).name
            except ValueError:
                name = f"signal {sig}"
            what = signal.strsignal(sig) or name
            raise ResourceError(
                f"llama.cpp crashed with {name} ({what}) in a probe process: the library "
                f"{_crashing_library(folder)} uses instructions this machine does not run. "
                f"Rebuild it for this machine with: {REBUILD}")
        if proc.returncode != 0:
            return  # an ordinary error (bad model file, ...): loading in-process reports it
        atomic_write_text(stamp, json.dumps({"library": str(folder), "model": str(model_path)})
                          + "\n")
        _checked.add(key)
