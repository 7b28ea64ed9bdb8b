"""The llama.cpp crash probe: a library that dies by a signal gives one clear error (exit 6),
not a killed process; a working one passes once and is then remembered."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from conftest import run_sgdt
from sgdt.errors import ResourceError

ROOT = Path(__file__).resolve().parents[2]


def _fake_llama(tmp_path: Path, body: str) -> Path:
    pkg = tmp_path / "fake" / "llama_cpp"
    (pkg / "lib").mkdir(parents=True)
    (pkg / "__init__.py").write_text(body)
    (pkg / "lib" / "libggml-cpu.so").write_bytes(b"\x7fELF fake")
    return pkg.parent


def _fake_gguf(tmp_path: Path) -> Path:
    model = tmp_path / "tiny.gguf"
    model.write_bytes(b"GGUF" + bytes(64))
    return model


def _env(tmp_path: Path, fake: Path) -> dict:
    env = dict(os.environ, SGDT_CACHE=str(tmp_path / "cache"))
    env["PYTHONPATH"] = os.pathsep.join([str(fake), str(ROOT / "src"), env.get("PYTHONPATH", "")])
    env.pop("SGDT_SKIP_LLAMA_PROBE", None)
    return env


def test_a_crashing_library_exits_6_naming_signal_library_and_rebuild(tmp_path, monkeypatch):
    fake = _fake_llama(tmp_path, "import os, signal\nos.kill(os.getpid(), signal.SIGILL)\n")
    model = _fake_gguf(tmp_path)
    for key, value in _env(tmp_path, fake).items():
        monkeypatch.setenv(key, value)
    proc = run_sgdt("plan", str(ROOT / "domains" / "sandwich-making.pddl"),
                    str(ROOT / "examples" / "sandwich-6.pddl"), "--planner", "llm",
                    "--model", str(model), "--adapter", "none")
    assert proc.returncode == 6, proc.stderr
    assert "SIGILL" in proc.stderr and "libggml-cpu.so" in proc.stderr
    assert "scripts/build_llama.py --force" in proc.stderr
    assert proc.stderr.count("\n") == 1  # one message, no traceback
    # The verdict is not cached as a pass: the next run probes (and fails) again.
    assert not list((tmp_path / "cache" / "probe").glob("*.json"))


def test_probe_in_process_raises_resource_error(tmp_path, monkeypatch):
    from sgdt.planner import probe

    fake = _fake_llama(tmp_path, "import os, signal\nos.kill(os.getpid(), signal.SIGSEGV)\n")
    monkeypatch.setenv("SGDT_CACHE", str(tmp_path / "cache"))
    monkeypatch.delenv(probe.SKIP_ENV, raising=False)
    monkeypatch.syspath_prepend(str(fake))  # the parent finds the library folder here
    monkeypatch.setenv("PYTHONPATH", str(fake))  # and the child imports the fake
    monkeypatch.setattr(probe, "_checked", set())
    with pytest.raises(ResourceError) as err:
        probe.ensure_llama_runs(_fake_gguf(tmp_path))
    assert "SIGSEGV" in str(err.value) and err.value.exit_code == 6


def test_an_ordinary_child_error_is_left_to_the_loader(tmp_path, monkeypatch):
    # A child that fails without a signal (a bad model file, say) is not a crash: no error here,
    # and no cached pass either, so the in-process loader reports the real problem.
    from sgdt.planner import probe

    fake = _fake_llama(tmp_path, "raise SystemExit(3)\n")
    monkeypatch.setenv("SGDT_CACHE", str(tmp_path / "cache"))
    monkeypatch.delenv(probe.SKIP_ENV, raising=False)
    monkeypatch.syspath_prepend(str(fake))
    monkeypatch.setenv("PYTHONPATH", str(fake))
    monkeypatch.setattr(probe, "_checked", set())
    probe.ensure_llama_runs(_fake_gguf(tmp_path))
    assert not (tmp_path / "cache" / "probe").exists()


@pytest.mark.llm
@pytest.mark.slow
def test_the_installed_llama_cpp_passes_the_probe(tmp_path, monkeypatch):
    """A broken build shows up here as one readable failure."""
    from sgdt.planner import probe
    from sgdt.planner.backend import embedded_model_path

    model = embedded_model_path()
    monkeypatch.setenv("SGDT_CACHE", str(tmp_path / "cache"))
    monkeypatch.delenv(probe.SKIP_ENV, raising=False)
    monkeypatch.setattr(probe, "_checked", set())
    probe.ensure_llama_runs(model)  # raises ResourceError naming the signal if it crashes
    stamps = list((tmp_path / "cache" / "probe").glob("llama-*.json"))
    assert len(stamps) == 1
    # Cached per build: a second call in a new process state does not start a child.
    monkeypatch.setattr(probe, "_checked", set())
    monkeypatch.setattr(probe.subprocess, "run", lambda *a, **k: pytest.fail("probed again"))
    probe.ensure_llama_runs(model)
