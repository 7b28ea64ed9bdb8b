"""The set-up's llama.cpp build: the CPU probe, the flags it leads to, the wheel cache key, and
the installed library (issue: a -march=native build died on AMX inside a VM)."""

from __future__ import annotations

import importlib.util
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
spec = importlib.util.spec_from_file_location("build_llama", ROOT / "scripts" / "build_llama.py")
build_llama = importlib.util.module_from_spec(spec)
spec.loader.exec_module(build_llama)


def test_parse_probe_reads_each_family():
    text = ("avx2 ok\navx512 ok\n"
            "amx off executing it raised Illegal instruction\n")
    assert build_llama.parse_probe(text) == {
        "avx2": "ok", "avx512": "ok", "amx": "executing it raised Illegal instruction"}


def test_flags_switch_off_only_what_does_not_run():
    verdicts = {"avx2": "ok", "avx512": "the OS has not enabled the AVX-512 state (XCR0)",
                "amx": "ok"}
    flags = build_llama.disabled_flags(verdicts, set())
    assert "-mno-avx512f" in flags
    assert "-mno-avx2" not in flags and not any("amx" in f for f in flags)
    # AMX is switched off on request even where it runs; flags gcc does not know are dropped.
    flags = build_llama.disabled_flags({"avx2": "ok", "amx": "ok"}, {"amx"})
    assert "-mno-amx-tile" in flags and "-mno-amx-int8" in flags
    assert all(build_llama.gcc_knows(f) for f in flags)


def test_default_build_leaves_amx_out_and_keeps_native():
    env = build_llama.build_env(build_llama.disabled_flags({"amx": "ok"}, {"amx"}))
    assert "-DGGML_NATIVE=ON" in env["CMAKE_ARGS"]
    assert "-mno-amx-tile" in env["CFLAGS"] and env["CFLAGS"] == env["CXXFLAGS"]
    # scikit-build-core splits CMAKE_ARGS on spaces: no argument in it may contain one.
    assert all(" " not in a for a in env["CMAKE_ARGS"].split(" ") if a)


def test_cache_key_changes_with_the_flags():
    # pip's wheel cache ignores CMAKE_ARGS; ours must not reuse a wheel built with other flags.
    with_amx = build_llama.build_env([])
    without = build_llama.build_env(build_llama.disabled_flags({"amx": "ok"}, {"amx"}))
    assert build_llama.build_key(with_amx) != build_llama.build_key(without)
    assert build_llama.build_key(without) == build_llama.build_key(dict(without))


@pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")
def test_cpu_probe_runs_here():
    verdicts = build_llama.probe_families()
    assert verdicts, "the probe reported no family"
    flags = set(subprocess.run(["gcc", "-march=native", "-Q", "--help=target"],
                               capture_output=True, text=True).stdout.split())
    if "-mavx2" in flags:
        assert "avx2" in verdicts


@pytest.mark.skipif(shutil.which("objdump") is None, reason="needs objdump")
def test_installed_llama_has_no_amx_tile_instructions():
    import importlib.metadata as md

    try:
        dist = md.distribution("llama_cpp_python")
    except md.PackageNotFoundError:
        pytest.skip("llama-cpp-python is not installed")
    lib = Path(dist.locate_file("llama_cpp")) / "lib"
    stamp = lib / "sgdt-build.json"
    assert stamp.is_file(), "llama-cpp-python was not installed by scripts/build_llama.py"
    cpu = sorted(lib.glob("libggml-cpu.so*"))
    assert cpu, f"no libggml-cpu in {lib}"
    out = subprocess.run(["objdump", "-d", str(cpu[0])], capture_output=True, text=True).stdout
    assert "ldtilecfg" not in out and "tileloadd" not in out
    if "avx512" in build_llama.probe_families():
        assert "zmm" in out, "the build lost AVX-512 although this machine runs it"


def test_setup_script_is_the_readme_command():
    readme = (ROOT / "README.md").read_text()
    ci = (ROOT / ".ci" / "run").read_text()
    assert "bash scripts/setup" in readme and "bash scripts/setup" in ci
    setup = (ROOT / "scripts" / "setup").read_text()
    assert setup.index("build_llama.py") < setup.index('pip install -e ".[test]"')
