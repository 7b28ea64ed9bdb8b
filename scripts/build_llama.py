"""Build and install llama-cpp-python for the instructions this machine really runs.

pip compiles llama.cpp with GGML_NATIVE (-march=native), which turns on every extension the CPU
advertises through CPUID. Inside a VM that leaves the AMX tile state disabled, that build dies
with SIGILL at its first tile instruction. So: compile scripts/cpu_probe.c with -march=native,
let it execute one instruction of each family (AVX2, AVX-512, AMX) in a child, and build with
-march=native plus -mno-<family> for each family that faults. AVX2 and AVX-512 stay on wherever
they run.

AMX is left out unless asked for (--amx), even where the probe runs it: on these machines
ggml's AMX matrix kernel dies with a general protection fault at its `ldtilecfg` although tile
instructions themselves run (seen on a VM whose CPU and kernel both enable AMX), and it speeds
up only some quantisation types. With --amx the runtime probe of sgdt.planner.probe still
catches a crash and names this script.

pip caches a built wheel by the sdist's name, whatever CMAKE_ARGS were, so this script never
uses pip's wheel cache for llama-cpp-python: it builds with --no-cache-dir into its own cache,
keyed by everything that shapes the binary (version, flags, compiler, Python), and installs
from there. A second set-up with the same key reuses the wheel; a different key rebuilds.

    python scripts/build_llama.py [--force] [--amx] [--print-flags]

Run it with the virtualenv's Python (the README's set-up command does).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
from pathlib import Path

VERSION = "0.3.36"
HERE = Path(__file__).resolve().parent
# -mno-* flags that switch a family off; only those gcc knows are passed (see gcc_knows).
FAMILY_FLAGS = {
    "avx2": ["-mno-avx2"],
    "avx512": ["-mno-avx512f"],  # implies every other AVX-512 subset
    "amx": ["-mno-amx-tile", "-mno-amx-int8", "-mno-amx-bf16", "-mno-amx-fp16", "-mno-amx-complex"],
}
# Parts of llama-cpp-python's build that sgdt never loads; skipping them saves build minutes.
CMAKE_BASE = ["-DGGML_NATIVE=ON", "-DLLAVA_BUILD=OFF", "-DLLAMA_BUILD_TESTS=OFF",
              "-DLLAMA_BUILD_EXAMPLES=OFF", "-DLLAMA_BUILD_TOOLS=OFF", "-DLLAMA_BUILD_SERVER=OFF"]


def cache_dir() -> Path:
    return Path(os.environ.get("SGDT_CACHE", Path.home() / ".cache" / "sgdt")) / "wheels"


def probe_families(cc: str = "gcc") -> dict[str, str]:
    """{family: "ok" | reason it is off} for the families -march=native enables."""
    with tempfile.TemporaryDirectory() as tmp:
        exe = Path(tmp) / "cpu_probe"
        subprocess.run([cc, "-march=native", "-O0", "-o", str(exe), str(HERE / "cpu_probe.c")],
                       check=True)
        out = subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout
    return parse_probe(out)


def parse_probe(text: str) -> dict[str, str]:
    verdicts = {}
    for line in text.splitlines():
        family, _, rest = line.partition(" ")
        if family:
            verdicts[family] = "ok" if rest == "ok" else rest.removeprefix("off ").strip()
    return verdicts


def gcc_knows(flag: str, cc: str = "gcc") -> bool:
    r = subprocess.run([cc, flag, "-x", "c", "-c", "-o", os.devnull, "-"], input="int x;",
                       capture_output=True, text=True)
    return r.returncode == 0


def disabled_flags(verdicts: dict[str, str], force_off: set[str], cc: str = "gcc") -> list[str]:
    off = [f for f, v in verdicts.items() if v != "ok"] + sorted(force_off)
    flags: list[str] = []
    for family in dict.fromkeys(off):
        flags += [fl for fl in FAMILY_FLAGS.get(family, []) if gcc_knows(fl, cc)]
    return flags


def build_env(no_flags: list[str]) -> dict[str, str]:
    """CMAKE_ARGS, and the -mno-* flags as CFLAGS/CXXFLAGS: CMake starts its compiler flags from
    those, and they need no quoting inside CMAKE_ARGS (which scikit-build-core splits)."""
    flags = " ".join(no_flags)
    return {"CMAKE_ARGS": " ".join(CMAKE_BASE), "CFLAGS": flags, "CXXFLAGS": flags}


def build_key(env: dict[str, str], cc: str = "gcc") -> str:
    version = subprocess.run([cc, "--version"], capture_output=True, text=True).stdout
    compiler = version.split("\n")[0]
    blob = json.dumps([VERSION, env, compiler, sysconfig.get_platform(),
                       sys.implementation.cache_tag, os.uname().machine])
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def installed_key() -> str | None:
    try:
        import importlib.metadata as md
        dist = md.distribution("llama_cpp_python")
    except Exception:
        return None
    stamp = Path(dist.locate_file("llama_cpp")) / "lib" / "sgdt-build.json"
    try:
        return json.loads(stamp.read_text())["key"]
    except (OSError, ValueError, KeyError):
        return None


def build_wheel(build: dict[str, str], dest: Path) -> Path:
    """Build into a temporary folder, then move the finished wheel into place atomically."""
    dest.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, **build, CMAKE_BUILD_PARALLEL_LEVEL=str(os.cpu_count() or 2))
    with tempfile.TemporaryDirectory(dir=dest.parent) as tmp:
        subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-cache-dir",
                        "--no-binary", "llama-cpp-python", "-w", tmp,
                        f"llama-cpp-python=={VERSION}"], check=True, env=env)
        (wheel,) = Path(tmp).glob("llama_cpp_python-*.whl")
        final = dest / wheel.name
        os.replace(wheel, final)
    return final


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--force", action="store_true", help="rebuild even if a matching wheel exists")
    ap.add_argument("--amx", action="store_true",
                    help="keep AMX where the probe runs it (ggml's AMX kernels crash on some VMs)")
    ap.add_argument("--print-flags", action="store_true", help="print CMAKE_ARGS and exit")
    opts = ap.parse_args(argv)

    force_off = set() if opts.amx or os.environ.get("SGDT_LLAMA_AMX") else {"amx"}
    verdicts = probe_families()
    for family, verdict in verdicts.items():
        print(f"build_llama: {family}: {'runs' if verdict == 'ok' else 'off: ' + verdict}")
    build = build_env(disabled_flags(verdicts, force_off))
    if opts.print_flags:
        print(" ".join(f"{k}={v!r}" for k, v in build.items()))
        return 0
    key = build_key(build)
    if installed_key() == key and not opts.force:
        print(f"build_llama: llama-cpp-python {VERSION} already built for this machine ({key})")
        return 0
    folder = cache_dir() / "llama-cpp-python" / key
    wheels = sorted(folder.glob("llama_cpp_python-*.whl"))
    if wheels and not opts.force:
        wheel = wheels[-1]
        print(f"build_llama: reusing {wheel}")
    else:
        print("build_llama: compiling llama.cpp (about 3 minutes on 2 cores) with "
              + " ".join(f"{k}={v!r}" for k, v in build.items()))
        shutil.rmtree(folder, ignore_errors=True)
        wheel = build_wheel(build, folder)
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "--force-reinstall",
                    "--no-cache-dir", str(wheel)], check=True)
    import importlib
    importlib.invalidate_caches()
    import importlib.metadata as md
    lib = Path(md.distribution("llama_cpp_python").locate_file("llama_cpp")) / "lib"
    stamp = {"key": key, "build": build, "families": verdicts, "wheel": str(wheel)}
    tmp = lib / "sgdt-build.json.tmp"
    tmp.write_text(json.dumps(stamp, indent=1))
    os.replace(tmp, lib / "sgdt-build.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
